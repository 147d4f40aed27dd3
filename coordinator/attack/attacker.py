"""The attacker: an outsider process with its own Zenoh session that injects false data on victims' links.

It runs every ``[[attack]]`` of a scenario (`gridswarm.config.attack`), holds no keys and no transport login, and
works from what it overhears: it subscribes to each victim's key and, for every genuine message in an attack's
window, publishes one forged message at once (express, so it is not held in a batch). Every injected message is
logged to ``OUT/attack.jsonl`` (wall time, key, seq, src, the genuine and the false value, a digest of the bytes
sent) and counted in ``OUT/attack.json``; the run's recorder records them too, as they travel on the bus.

What a receiver (`gridswarm.runtime.neighbours.NeighbourTable`) sees, per kind:

- bias / noise, ``lead = 1`` (default): the forged copy of seq k+1 (carrying the genuine value of step k, falsified)
  is sent as soon as the genuine k is heard, a whole step before the genuine k+1; the receiver keeps the first
  copy of each seq, so it steers with the forgery and counts the genuine k+1 as ``duplicate``. ``lead = 0``: the
  copy of seq k can only follow the genuine k it was made from, so it is the ``duplicate`` and changes nothing.
  Either way the conflict is visible, not which copy is genuine. In real time a step is 20 ms and the forgery wins;
  a lockstep run goes as fast as the cores allow, so the forgery races the barrier: one that comes after the
  receiver has moved past its seq is ignored and counted only as ``reordered`` in the link statistics.
- with ``security.hmac``: a forgery has no valid MAC and is ``bad_mac`` (checked first); the genuine one is used.
- replay: the old message is sent verbatim, MAC included, so a signature does not stop it — its seq does: within
  the receiver's last few seqs it is a ``duplicate``; older than the newest − `REPLAY_WINDOW` it is a ``replay``;
  in between it is ignored (lockstep reads exactly step k−1, real time only newer seqs) and shows only as
  ``reordered`` in the link statistics. On the lockstep state board the coordinator is the only receiver of
  states and counts duplicates and older seqs (``replay``) itself.
- spoof: on the victim's key but claiming another src, ``src_mismatch``; on a key outside the population (the
  attacker's own), ``unknown_source`` — both checked by every subscriber, listener or not.
- a false value outside the bounds its message type declares (e.g. a Kuramoto phase outside [0, 2π)) is
  ``out_of_range``; a field without declared bounds (an inverter's y) has no plausibility check to trip.
- with ``security.transport = "usrpwd"`` the router refuses the attacker's session: it hears and injects nothing.
"""

from __future__ import annotations

import hashlib
import json
import math
import signal
import threading
import time
from collections import Counter, deque
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np
import zenoh

from gridswarm import messages
from gridswarm.config.attack import KINDS, Attack
from gridswarm.config.scenario import Scenario
from gridswarm.errors import GridswarmError
from gridswarm.impair import uniform
from gridswarm.names import COORDINATOR, coord_key, key
from gridswarm.participants import Presence
from gridswarm.security.auth import mac_of
from gridswarm.wire import Envelope, Rejected, decode, encode

LOG, REPORT, READY = "attack.jsonl", "attack.json", "attack.ready"
_STREAM = 113  # counter-hash stream of the attack noise (impairments use channel indices, disturbances 97)


def gaussian(seed: int, attack: int, seq: int) -> float:
    """z ~ N(0, 1) for one attack and seq: a pure function, so a rerun forges the same values."""
    u = uniform(seed, _STREAM, np.asarray(attack), np.asarray(0), np.asarray(seq), np.array([1, 2]))
    return float(np.sqrt(-2.0 * np.log1p(-u[0])) * np.cos(2.0 * math.pi * u[1]))


def false_value(attack: Attack, genuine: float, seed: int, index: int, seq: int) -> float:
    """``genuine + bias + noise · z`` (z drawn for the forged seq)."""
    noise = attack.noise * gaussian(seed, index, seq) if attack.noise > 0 else 0.0
    return float(genuine + attack.bias + noise)


def digest(payload: bytes) -> str:
    """What the log and the recording are matched on."""
    return hashlib.blake2b(payload, digest_size=16).hexdigest()


class ReplayMemory:
    """A replay's memory: the genuine messages of the last ``lag`` s (and a little more), oldest first."""

    def __init__(self, lag: float, dt: float) -> None:
        self.lag = lag
        self._items: deque[tuple[Envelope, bytes, bytes | None]] = deque(maxlen=math.ceil(lag / dt) + 64)

    def push(self, env: Envelope, payload: bytes, mac: bytes | None) -> None:
        self._items.append((env, payload, mac))

    def take(self, t_sim: float) -> tuple[Envelope, bytes, bytes | None] | None:
        """The newest message at least ``lag`` older than ``t_sim``, once."""
        target = t_sim - self.lag + 1e-9
        found = None
        while self._items and self._items[0][0].t_sim <= target:
            found = self._items.popleft()
        return found


class Attacker:
    """Every attack of a scenario in one session. Enter to declare, leave to undeclare."""

    def __init__(self, session: zenoh.Session, scenario: Scenario, out: Path, indices: Sequence[int]) -> None:
        self.session = session
        self.run = scenario.run.name
        self.dt = scenario.run.dt
        self.attacks = {i: scenario.attack[i] for i in indices}
        self.seeds = {i: a.seed if a.seed is not None else scenario.run.seed for i, a in self.attacks.items()}
        self.memory = {i: ReplayMemory(a.lag, scenario.run.dt) for i, a in self.attacks.items() if a.kind == "replay"}
        self.injected: Counter[int] = Counter()
        self.heard: Counter[int] = Counter()
        self.span: dict[int, list[float]] = {}  # attack → [first, last] t_sim injected
        self.ended = threading.Event()
        self.end_state = ""
        self._log: IO[str] = (out / LOG).open("w")
        self._lock = threading.Lock()
        self._closing = False  # set under the lock: from then on no callback puts (its publisher is going)
        self._declared: list[Any] = []

    def __enter__(self) -> Attacker:
        s = self.session
        by_key: dict[str, list[int]] = {}
        for i, a in self.attacks.items():
            by_key.setdefault(key(self.run, a.victim, a.channel), []).append(i)
        block = zenoh.CongestionControl.BLOCK  # a forgery is never shed: each one is counted as sent
        self.pubs = {k: s.declare_publisher(k, congestion_control=block, express=True,
                                            allowed_destination=zenoh.Locality.REMOTE)
                     for k in {key(self.run, a.key, a.channel) for a in self.attacks.values()}}
        self._declared += list(self.pubs.values())
        for k, attacks in by_key.items():  # REMOTE: the attacker must not hear its own forgeries as genuine
            self._declared.append(s.declare_subscriber(
                k, lambda smp, ids=attacks: self._on_genuine(smp, ids), allowed_origin=zenoh.Locality.REMOTE))
        self._declared.append(s.declare_subscriber(coord_key(self.run, "status"), self._on_status))
        self.coordinator = Presence(s, self.run, [COORDINATOR], on_leave=lambda *_: self._end("coordinator gone"))
        return self

    def __exit__(self, *exc: object) -> None:
        with self._lock:  # a forgery being put finishes first; the states still arriving are forged no more
            self._closing = True
        self.coordinator.close()
        for entity in reversed(self._declared):
            entity.undeclare()
        self._declared.clear()
        with self._lock:
            self._log.close()

    # -- callbacks (Zenoh threads) ------------------------------------------------------------------------
    def _on_genuine(self, sample: zenoh.Sample, ids: list[int]) -> None:
        payload, mac = sample.payload.to_bytes(), mac_of(sample)
        try:
            env = decode(payload)
        except Rejected:
            return  # someone else's garbage
        for i in ids:
            a = self.attacks[i]
            if env.src != a.victim:
                continue
            with self._lock:
                self.heard[i] += 1
            if a.kind == "replay":
                self._replay(i, a, env, payload, mac)
            elif a.active(env.t_sim + a.lead * self.dt):
                self._forge(i, a, env)

    def _forge(self, i: int, a: Attack, env: Envelope) -> None:
        genuine = env.body.get(a.field)
        if type(genuine) is not float and type(genuine) is not int:
            return
        seq, t_sim = env.seq + a.lead, env.t_sim + a.lead * self.dt
        false = false_value(a, genuine, self.seeds[i], i, seq)
        payload = encode(env.type, a.source, seq, t_sim, {**env.body, a.field: false})
        self._send(i, a, payload, None, (seq, t_sim), env, float(genuine), false)

    def _replay(self, i: int, a: Attack, env: Envelope, payload: bytes, mac: bytes | None) -> None:
        memory = self.memory[i]
        memory.push(env, payload, mac)
        if not a.active(env.t_sim):
            return
        old = memory.take(env.t_sim)
        if old is not None:
            old_env, old_payload, old_mac = old
            self._send(i, a, old_payload, old_mac, (old_env.seq, old_env.t_sim), env, _number(env.body.get(a.field)),
                       _number(old_env.body.get(a.field)))

    def _send(self, i: int, a: Attack, payload: bytes, mac: bytes | None, stamp: tuple[int, float],
              genuine_env: Envelope, genuine: float | None, false: float | None) -> None:
        """Put, then log: ``stamp`` is the injected message's (seq, t_sim); ``genuine`` the value it displaces."""
        k = key(self.run, a.key, a.channel)
        with self._lock:
            if self._closing:
                return
            self.pubs[k].put(payload, attachment=mac)
            line = json.dumps({
                "t_wall_ns": time.time_ns(), "attack": i, "kind": a.kind, "key": k, "src": a.source, "seq": stamp[0],
                "t_sim": stamp[1], "genuine_key": key(self.run, a.victim, a.channel), "genuine_seq": genuine_env.seq,
                "genuine_t_sim": genuine_env.t_sim, "field": a.field, "genuine": genuine, "false": false,
                "signed": mac is not None, "digest": digest(payload),
            })
            self.injected[i] += 1
            self.span.setdefault(i, [genuine_env.t_sim, genuine_env.t_sim])[1] = genuine_env.t_sim
            self._log.write(line + "\n")

    def _on_status(self, sample: zenoh.Sample) -> None:
        try:
            env = decode(sample.payload.to_bytes())  # an outsider cannot verify, and need not
        except Rejected:
            return
        if env.type == messages.STATUS.name and env.body.get("state") in ("end", "abort"):
            self._end(str(env.body["state"]))

    def _end(self, why: str) -> None:
        self.end_state = self.end_state or why
        self.ended.set()

    def report(self) -> dict[str, Any]:
        with self._lock:
            per = [{
                "index": i, "kind": a.kind, "victim": a.victim, "channel": a.channel, "field": a.field,
                "key": key(self.run, a.key, a.channel), "src": a.source, "lead": a.lead,
                "heard": self.heard[i], "injected": self.injected[i], "t_sim": self.span.get(i),
            } for i, a in self.attacks.items()]
        return {"session": "open", "ended_by": self.end_state, "attacks": per, "injected": by_kind(per)}


def _number(value: Any) -> float | None:
    return float(value) if type(value) in (float, int) else None


def by_kind(per_attack: list[dict[str, Any]]) -> dict[str, int]:
    counts = Counter({k: 0 for k in KINDS})
    for a in per_attack:
        counts[a["kind"]] += a["injected"]
    return dict(counts)


def run_attacker(scenario: Scenario, out: Path, indices: Sequence[int] | None = None) -> dict[str, Any]:
    """Program of the attacker process: attack until the run ends (or SIGINT/SIGTERM); writes ``OUT/attack.json``.

    A refused session (the run authenticates its transport) is an outcome, not an error: it is reported."""
    from gridswarm.bus import open_session

    out.mkdir(parents=True, exist_ok=True)
    chosen = list(range(len(scenario.attack))) if indices is None else list(indices)
    if not chosen or any(not 0 <= i < len(scenario.attack) for i in chosen):
        raise GridswarmError(f"attack indices {chosen} do not name [[attack]] entries (0…{len(scenario.attack) - 1})")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        with open_session(scenario.bus) as session, Attacker(session, scenario, out, chosen) as attacker:
            (out / READY).touch()
            while not (attacker.ended.wait(0.2) or stop.is_set()):
                pass
            attacker.end_state = attacker.end_state or "signal"
            report = attacker.report()
    except GridswarmError as exc:  # a BusError: the transport refused us
        (out / READY).touch()
        per = [{"index": i, "kind": scenario.attack[i].kind, "victim": scenario.attack[i].victim, "heard": 0,
                "injected": 0} for i in chosen]
        report = {"session": "refused", "error": str(exc), "attacks": per, "injected": by_kind(per)}
    (out / REPORT).write_text(json.dumps(report, indent=2))
    return report
