"""`gridswarm attack ch2`: DAPI vs RADAPI under a real attacker's bias on inverter 1's output channel (§2.4.3).

Per controller (`ch2_experiments.VARIANTS`: DAPI, RADAPI literal, RADAPI fair) four runs of
``scenarios/attack_ch2.toml``:

- *attacked*: every inverter its own process, the attacker process forging inverter 1's ``cyber`` — in lockstep by
  default, where the physics does not depend on the machine's load, but the forgery of seq k+1 races the barrier
  (run as fast as the cores allow) and is too late when the attacker is descheduled: the table says how often the
  recorder heard it first. In real time (``--mode realtime``) a step lasts 20 ms and the forgery wins, but a
  loaded machine makes agents start steps late (``overruns``), which moves the frequency too;
- *signed*: the same with ``security.hmac``: every forgery should be ``bad_mac`` and the frequency untouched —
  bit-equal to *no attack*;
- *no attack*: the in-process engine without the attack (lockstep equals it bit for bit);
- *emulated*: the engine with the same bias as an emulated corruption of the link (``net.links.corrupt``), the
  receiver-side stand-in the real attacker is held against.

Written: ``OUT/attack_ch2.json`` (every number) and ``OUT/attack_ch2.md`` (the table), each run in its folder.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from gridswarm import scenarios
from gridswarm.agents.inverter.family import params_of
from gridswarm.config.attack import Attack
from gridswarm.coordinator.launch.launcher import launch, resolve
from gridswarm.coordinator.thesis.ch2.attack_response import deviation, response
from gridswarm.coordinator.thesis.ch2.experiments import VARIANTS
from gridswarm.coordinator.thesis.ch2.trace import RecordedTrace, read_trace

SCENARIO = "attack_ch2"
CONTROLLERS = ("dapi", "radapi/literal", "radapi/fair")


def emulated(attack: Attack) -> list[str]:
    """Overrides that replace the attacker by an emulated corruption of the victim's own output link."""
    rule = (f'{{channel = "{attack.channel}", src = "{attack.victim}", dst = "{attack.victim}", corrupt = '
            f'{{field = "{attack.field}", bias = {attack.bias!r}, noise = {attack.noise!r}, start = {attack.start!r}, '
            f'end = {attack.end!r}}}}}')
    return ["attack=[]", "net.mode=emulated", f"net.links=[{rule}]"]


def _run(out: Path, mode: str, sets: list[str]) -> tuple[dict[str, Any], RecordedTrace]:
    summary = launch(resolve(scenarios.path(SCENARIO), mode, sets), out)  # type: ignore[arg-type]
    return summary, read_trace(out / "run.mcap")


def _per_agent(summary: dict[str, Any], reason: str) -> dict[str, int]:
    return {a["id"]: a["dropped"].get(reason, 0) for a in summary["agents"]}


def measure(out: Path, controller: str, sets: list[str], attacked_mode: str = "lockstep") -> dict[str, Any]:
    """The four runs of one controller and what they show."""
    base_sets = [*VARIANTS[controller], *sets]
    scenario = resolve(scenarios.path(SCENARIO), None, base_sets)
    attack, m, duration = scenario.attack[0], params_of(scenario).per_inverter("m"), scenario.run.duration
    folder = out / controller.replace("/", "-")
    _, none = _run(folder / "no-attack", "engine", [*base_sets, "attack=[]"])
    _, emu = _run(folder / "emulated", "engine", [*base_sets, *emulated(attack)])
    attacked_summary, attacked = _run(folder / "attacked", attacked_mode, base_sets)
    signed_summary, signed = _run(folder / "signed", "lockstep", [*base_sets, "security.hmac=true"])
    rec = attacked_summary["attacks"]["recording"]
    return {
        "controller": controller,
        "attack": attack.model_dump(mode="json"),
        "no_attack": response(none, attack, m, duration),
        "emulated": response(emu, attack, m, duration),
        "attacked": {
            **response(attacked, attack, m, duration),
            "mode": attacked_mode,
            "overruns": sum(a["overruns"] for a in attacked_summary["agents"]),  # real time: steps started late
            "injected": attacked_summary["attacks"]["injected"][attack.kind],
            "won_at_recorder": rec["first_copy"], "contested": rec["contested"],
            "send_delay_ms": rec["send_delay_ms"],
            "duplicates": _per_agent(attacked_summary, "duplicate"),
            "vs_no_attack_rad_s": deviation(attacked, none),
            "vs_emulated_rad_s": deviation(attacked, emu),
        },
        "signed": {
            **response(signed, attack, m, duration),
            "injected": signed_summary["attacks"]["injected"][attack.kind],
            "bad_mac": _per_agent(signed_summary, "bad_mac"),
            "vs_no_attack_rad_s": deviation(signed, none),
        },
    }


def table(results: list[dict[str, Any]]) -> str:
    """The Markdown table of `run_experiment`."""
    head = ("| controller | run | ω − ω₀ at end of attack (pred.) | peak \\|ω\\| during | peak after | recovery | "
            "max \\|Δω\\| vs no attack | detections |")
    lines = [head, "|" + " --- |" * 8]
    for r in results:
        pred = r["attacked"]["predicted_rad_s"]
        for run in ("no_attack", "emulated", "attacked", "signed"):
            x = r[run]
            rec = "—" if x["recovery_s"] is None else f"{x['recovery_s']:.2f} s"
            vs = {"attacked": x.get("vs_no_attack_rad_s"), "signed": x.get("vs_no_attack_rad_s")}.get(run)
            if run == "attacked":
                found = (f"{x['injected']} forged, won {x['won_at_recorder']}/{x['contested']} at the recorder; "
                         f"duplicates {x['duplicates']}; vs emulated {x['vs_emulated_rad_s']:.2g} rad/s; "
                         f"{x['overruns']} overruns")
            elif run == "signed":
                found = f"{x['injected']} forged; bad_mac {x['bad_mac']}"
            else:
                found = ""
            name = f"attacked ({x['mode']})" if run == "attacked" else run.replace("_", " ")
            lines.append(f"| {r['controller']} | {name} | {x['end_of_attack_rad_s']:+.4f} "
                         f"({pred:+.4f}) | {x['peak_during_rad_s']:.4f} | {x['peak_after_rad_s']:.4f} | {rec} | "
                         f"{'—' if vs is None else f'{vs:.3g}'} | {found} |")
    return "\n".join(lines)


def run_experiment(out: Path, sets: list[str], controllers: tuple[str, ...] = CONTROLLERS,
                   attacked_mode: str = "lockstep") -> str:
    """Every controller's four runs; returns the table (also written to ``OUT/attack_ch2.md``)."""
    out.mkdir(parents=True, exist_ok=True)
    results = [measure(out, c, sets, attacked_mode) for c in controllers]
    (out / "attack_ch2.json").write_text(json.dumps(results, indent=2))
    text = table(results)
    (out / "attack_ch2.md").write_text(text + "\n")
    return text
