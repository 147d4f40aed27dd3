"""One exception base for the project; each subclass formats its own message.

Errors are raised, not counted — except bad network input, which `gridswarm.wire` counts by design.
"""

from __future__ import annotations

from collections.abc import Iterable


class GridswarmError(Exception):
    """Base of every error gridswarm raises on purpose. ``exit_code`` is what the command line exits with: 1, the
    work failed; a `UsageError` says 2, the command or its inputs are wrong."""

    exit_code = 1


class UsageError(GridswarmError):
    """What a user gave is wrong — a flag, a file, a field — and no work was done: exit code 2. The message names
    the culprit and what was expected."""

    exit_code = 2


class ConfigError(UsageError):
    """A scenario file or override does not validate. Each problem is (field path, what is wrong, where), where
    is ``file:line:col`` or the ``--set`` it came from (or "" if unknown); a problem may omit where."""

    def __init__(self, source: str, problems: Iterable[tuple[str, str] | tuple[str, str, str]]) -> None:
        self.source = source
        self.problems = [(p[0], p[1], p[2] if len(p) > 2 else "") for p in problems]
        # one problem is one line, placed (file:line:col, or the file and the --set); several: a heading, then each
        lines = [f"{_placed(source, where)}: {path + ': ' if path else ''}{what}"
                 for path, what, where in self.problems]
        super().__init__(lines[0] if len(lines) == 1 else "\n  ".join([f"{source}: invalid scenario", *lines]))


def _placed(source: str, where: str) -> str:
    return where if where.startswith(source) else f"{source}: {where}" if where else source


class UnknownAgentError(UsageError):
    def __init__(self, agent_id: str, known: Iterable[str]) -> None:
        known = list(known)
        shown = ", ".join(known[:8]) + (" …" if len(known) > 8 else "")
        super().__init__(f"unknown agent {agent_id!r}; this scenario has: {shown}")


class UnknownFamilyError(UsageError):
    def __init__(self, family: str, known: Iterable[str]) -> None:
        super().__init__(f"unknown device family {family!r}; known: {', '.join(sorted(known))}")


class MissingAgentsError(GridswarmError):
    """The coordinator (or an agent) waited for participants that never showed up."""

    def __init__(self, what: str, missing: Iterable[str], timeout_s: float, processes: Iterable[str] = ()) -> None:
        """``processes``: the shard hosts (and bridges) among the missing, by name, whose one token never came."""
        self.missing = sorted(missing)
        shown = ", ".join(self.missing[:12]) + (" …" if len(self.missing) > 12 else "")
        hosts = sorted(processes)
        of = f" (in the processes {', '.join(hosts[:6])}{' …' if len(hosts) > 6 else ''})" if hosts else ""
        super().__init__(f"{what}: {len(self.missing)} missing after {timeout_s:g} s{of}: {shown}")


class StepTimeoutError(GridswarmError):
    def __init__(self, step: int, waiting_for: Iterable[str], timeout_s: float) -> None:
        self.waiting_for = sorted(waiting_for)
        shown = ", ".join(self.waiting_for[:12])
        super().__init__(f"step {step}: no input within {timeout_s:g} s from {shown}")


class FellBehindError(GridswarmError):
    """Real time: agents publish their states this late; the machine cannot carry the swarm at this pace."""

    def __init__(self, behind: Iterable[str], agents: int, worst_s: float, lag_s: float) -> None:
        self.behind = sorted(behind)
        shown = ", ".join(self.behind[:6]) + (" …" if len(self.behind) > 6 else "")
        super().__init__(f"real time fell behind: {len(self.behind)} of {agents} agents published states more than "
                         f"timing.max_lag_s = {lag_s:g} s after they were due (up to {worst_s:.1f} s: {shown}); "
                         "this machine cannot carry the swarm at this pace — use shard hosts "
                         "(launch.agents_per_process with launch.batch), fewer agents, a longer run.dt or a lower "
                         "run.speed")


class ProcessFailedError(GridswarmError):
    """A process of a launched run exited badly; carries the tail of its stderr."""

    def __init__(self, name: str, returncode: int | None, stderr_tail: str) -> None:
        self.name = name
        self.returncode = returncode
        self.stderr_tail = stderr_tail
        tail = "\n".join("    " + line for line in stderr_tail.rstrip().splitlines())
        super().__init__(f"{name} exited with code {returncode}; last stderr lines:\n{tail}")


class RunAborted(GridswarmError):
    def __init__(self, reason: str) -> None:
        super().__init__(f"run aborted: {reason}")


class CoordinatorAborted(RunAborted):
    """An agent stops because the coordinator aborted the run; the reason is the coordinator's (its summary).
    Its own exit code tells the launcher to report that reason rather than blame the agent."""

    exit_code = 4  # 3 is the router image's (netem could not be applied)

    def __init__(self) -> None:
        super().__init__("the coordinator aborted the run")
