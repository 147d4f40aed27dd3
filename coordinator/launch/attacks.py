"""The launcher's side of attacks: check a scenario's ``[[attack]]`` tables, start the attacker, merge its counts.

`gridswarm.coordinator.launch.launcher` calls these three when ``scenario.attack`` is non-empty: `check_attacks` before
anything starts, `start_attackers` after the coordinator and the recorder (so the attacker is on the bus before
any agent publishes) and `merge_attacks` once every process has stopped.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from gridswarm.config.scenario import Scenario
from gridswarm.coordinator.attack.attacker import READY
from gridswarm.errors import ConfigError
from gridswarm.family import family
from gridswarm.names import family_of

if TYPE_CHECKING:
    from gridswarm.coordinator.launch.launcher import Swarm

ATTACKER = "attacker"  # the child's name in the launcher (its log: logs/attacker.log)


def check_attacks(scenario: Scenario) -> None:
    """What `gridswarm.config.attack` cannot check alone: the run has a bus, and every attack names an agent, a
    channel and a float field of the scenario's family."""
    problems: list[tuple[str, str]] = []
    if scenario.attack and scenario.mode == "engine":
        problems.append(("attack", "an attacker is a process on the bus: use --mode lockstep or realtime"))
    fam = family(scenario.run.family)
    ids = set(fam.population(scenario).ids)
    for i, a in enumerate(scenario.attack):
        where = f"attack[{i}]"
        if a.victim not in ids:
            problems.append((f"{where}.victim", f"{a.victim!r} is not an agent of this run"))
        if a.channel not in fam.channels:
            problems.append((f"{where}.channel", f"{fam.name} channels are {', '.join(fam.channels)}"))
            continue
        fields = fam.channels[a.channel].fields
        floats = [f for f, spec in fields.items() if spec.kind == "float"]
        if a.field not in floats:
            problems.append((f"{where}.field", f"{fam.channels[a.channel].name} float fields are {', '.join(floats)}"))
        if a.key_of is not None and family_of(a.key_of) != fam.name:
            problems.append((f"{where}.key_of", f"no agent subscribes outside {fam.name}/…: {a.key_of!r} is unheard"))
        if a.kind == "replay" and a.lag < scenario.run.dt:
            problems.append((f"{where}.lag", f"shorter than one step ({scenario.run.dt} s)"))
    if problems:
        raise ConfigError(scenario.source, problems)


def start_attackers(swarm: Swarm) -> None:
    """Start the attacker process (every attack of the scenario) and wait until its subscriptions are declared."""
    from gridswarm.coordinator.launch.children import wait_file

    ready = swarm.out / READY
    ready.unlink(missing_ok=True)  # left by an earlier run into the same folder
    child = swarm.spawn(ATTACKER, "attack", "run", "--scenario", str(swarm.scenario_file), "--out", str(swarm.out))
    wait_file(child, ready, swarm.scenario.timing.join_timeout_s)


def merge_attacks(out: Path, summary: dict[str, Any]) -> dict[str, Any]:
    """``summary["attacks"]``: injected per kind, the receivers' detections, the recording's audit."""
    from gridswarm.coordinator.attack.audit import attack_section

    return {**summary, "attacks": attack_section(out, summary)}
