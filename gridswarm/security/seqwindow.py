"""The seq window: which seqs of a sender a receiver takes, so that replays are caught and — on an unsigned bus —
one forged seq cannot silence the sender.

A signed message's seq is the sender's own (a forger cannot sign), so the window follows the newest seq heard
and rejects anything older than it by more than `REPLAY_WINDOW` (``replay``).

Unsigned, anyone can put any seq. Taking the newest blindly would let one forged message with a seq far ahead
(10⁶) turn every genuine message after it into a "replay". So a seq counts only inside the window around the
newest taken one — at most `REPLAY_WINDOW` behind or ahead (which is why one message inside it cannot push the
window past the sender's next genuine seq); one outside is dropped (``seq_jump`` ahead, ``replay`` behind) and
leaves the window where it is. A sender's stream may really move (its first message after an outage, a restart
from a checkpoint): the window moves with it when a *second* message outside the window follows the first one
held there within the window's width — the receiver then forgets what it took of that sender before
(`Seq.RESTART`). So moving the window takes two consistent messages, never one; a forger who keeps sending can
still steer an unsigned run (that is what ``security.hmac`` is for), but cannot mute a sender with one packet.

`judge` is the rule on plain integers, for receivers that keep their newest seqs in arrays (the coordinator's
intake); `SeqWindow` keeps them per sender (the neighbour tables, the recorder). Both run under their caller's
lock.
"""

from __future__ import annotations

from collections.abc import Iterable
from enum import StrEnum

from gridswarm.wire import Drop

__all__ = ["NOTHING", "REPLAY_WINDOW", "Seq", "SeqWindow", "judge"]

REPLAY_WINDOW = 64  # steps: older seqs are replays; unsigned, also the farthest one message may move the window
NOTHING = -1  # no seq yet (seqs are >= 0)


class Seq(StrEnum):
    """What a receiver does with a seq the window lets through."""

    TAKE = "take"
    RESTART = "restart"  # the sender's stream moved (unsigned): forget what it said before, take this


_TAKE = Seq.TAKE  # a module constant: reading an enum member off its class costs a lookup per message


def judge(seq: int, newest: int, held: int, signed: bool, horizon: int | None = None) -> tuple[Drop | Seq, int, int]:
    """The verdict on ``seq`` from a sender whose newest taken seq is ``newest`` and whose last seq outside the
    window was ``held`` (`NOTHING` for none), with the new (newest, held). ``horizon``: the highest seq a genuine
    sender can have sent yet, where the receiver knows it (the lockstep barrier's step); beyond it, a seq jump."""
    if signed:
        if newest != NOTHING and seq + REPLAY_WINDOW < newest:
            return Drop.REPLAY, newest, held
        return Seq.TAKE, max(newest, seq), held
    if horizon is not None and seq > horizon:
        return Drop.SEQ_JUMP, newest, held
    if newest - REPLAY_WINDOW <= seq <= newest + REPLAY_WINDOW:
        return Seq.TAKE, max(newest, seq), held
    if held != NOTHING and held < seq <= held + REPLAY_WINDOW:
        return Seq.RESTART, seq, NOTHING
    return (Drop.SEQ_JUMP if seq > newest else Drop.REPLAY), newest, seq


class SeqWindow:
    """The window of every sender one receiver hears. Callers check the sender is one they know first: the table
    grows by one entry per sender."""

    def __init__(self, signed: bool) -> None:
        self.signed = signed
        self._newest: dict[str, int] = {}
        self._held: dict[str, int] = {}

    def take_next(self, source: str, seq: int) -> bool:
        """Take ``seq`` if it is ahead of the sender's newest, inside the window — nearly every message, and a seq
        `judge` takes, signed or not, where no horizon applies — and say so; else change nothing (then `admit`
        judges it)."""
        newest = self._newest.get(source, NOTHING)
        if NOTHING < newest < seq <= newest + REPLAY_WINDOW:
            self._newest[source] = seq
            return True
        return False

    def admit(self, source: str, seq: int, horizon: int | None = None) -> Drop | Seq:
        if horizon is None and self.take_next(source, seq):
            return _TAKE  # what `judge` says of it, without building its tuple
        verdict, self._newest[source], self._held[source] = judge(
            seq, self._newest.get(source, NOTHING), self._held.get(source, NOTHING), self.signed, horizon)
        return verdict

    def newest(self, source: str) -> int:
        return self._newest.get(source, NOTHING)

    def anchor(self, sources: Iterable[str], seq: int) -> None:
        """A receiver that joins a run already at step ``seq`` (a resumed process): its senders' windows start there."""
        for source in sources:
            self._newest[source] = max(self._newest.get(source, NOTHING), seq)
            self._held.pop(source, None)
