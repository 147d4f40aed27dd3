"""TCL scale: 10 000 TCL agents over Zenoh in shard hosts, and the in-process engine on 10 000 TCLs × 24 h.

Scenario scenarios/ch3_scale.toml: Boolean Kuramoto (3.8), Table 3.1, all-to-all in mean-field form (the
utility publishes the count of H(sin φ_j) = 1), dt = 36 s; 10 processes of 1 000 agents, one batch per step.

* zenoh — `gridswarm.coordinator.launch.launcher` runs it in lockstep (coordinator, recorder, shard hosts); speed =
  simulated time / wall time of the stepping phase (the coordinator's ``duration_s``; if a process fails after
  the last step, the recorded ticks' receive times). Goal ≥ 100× real time. Baseline in the same run: the
  engine stepping the same scenario for the same steps in this process (``overhead`` = zenoh wall / engine wall).
* engine — `gridswarm.coordinator.launch.engine.simulate` for 24 h (2 400 steps). Goal ≤ 10 s. Baseline in the same
  run: a plain numpy loop of the same equations (no family, utility or trajectory), checked to end in the same
  phases, so ``ratio`` = engine / loop is the framework's cost.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import HERE, machine, table

from gridswarm.agents.tcl.params import PHASE, S, T, TclSettings
from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.launch.engine import simulate
from gridswarm.coordinator.launch.launcher import launch, resolve
from gridswarm.coordinator.record.reader import iter_messages
from gridswarm.errors import GridswarmError
from gridswarm.family import family

SCENARIO = HERE.parent / "scenarios" / "ch3_scale.toml"
ZENOH_GOAL, ENGINE_GOAL_S = 100.0, 10.0


def numpy_loop(
    p: dict[str, np.ndarray], settings: TclSettings, x0: np.ndarray, steps: int, dt: float
) -> np.ndarray:
    """(3.8) all-to-all by hand: the work of one engine step without the framework around it."""
    phi, temp, s = x0[:, PHASE].copy(), x0[:, T].copy(), x0[:, S].copy()
    n, lag, decay = len(phi), settings.alpha + p["alpha_offset"], np.exp(-dt / p["rc"])
    for _ in range(steps):
        h = (np.sin(phi) >= 0.0).astype(float)
        up = h.sum() - h
        count = np.where(np.sin(phi + lag) >= 0.0, (n - 1.0) - up, up)
        target = p["t_a"] - s * p["pr"]
        temp = target + (temp - target) * decay
        phi = np.mod(phi + dt * (p["omega"] + settings.coupling * count), 2 * math.pi)
        s = (np.sin(phi) - p["s0"] >= 0.0).astype(float)
    return phi


def engine_bench(overrides: list[str], hours: float) -> dict[str, Any]:
    sc = load_scenario(SCENARIO, [*overrides, f"run.duration={hours * 3600}", "run.mode=engine"])
    pop = family("tcl").population(sc)
    t0, c0 = time.perf_counter(), time.process_time()
    _, traj = simulate(sc)
    engine_s, engine_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    t0 = time.perf_counter()
    phi = numpy_loop(pop.params, pop.settings, pop.x0, sc.run.steps, sc.run.dt)
    loop_s = time.perf_counter() - t0
    return {"agents": pop.n, "steps": sc.run.steps, "sim_hours": hours, "engine_s": round(engine_s, 3),
            "engine_cpu_s": round(engine_cpu_s, 3),
            "numpy_loop_s": round(loop_s, 3), "ratio": round(engine_s / loop_s, 2),
            "max_phase_difference_rad": float(np.abs(np.angle(np.exp(1j * (traj[-1, :, PHASE] - phi)))).max()),
            "goal_s": ENGINE_GOAL_S, "meets_goal": engine_s <= ENGINE_GOAL_S}


def _ticks_wall_s(mcap: Path) -> tuple[int, float] | None:
    """(steps, wall s) between the first and last recorded tick; None without two ticks."""
    ticks = sorted((m.envelope.seq, m.log_time_ns) for m in iter_messages(mcap, topics="*/coord/tick") if m.envelope)
    if len(ticks) < 2:
        return None
    return ticks[-1][0] - ticks[0][0], (ticks[-1][1] - ticks[0][1]) / 1e9


def zenoh_bench(overrides: list[str], steps: int, record: bool) -> dict[str, Any]:
    base = load_scenario(SCENARIO, overrides)
    dt = base.run.dt
    overrides = [*overrides, f"run.duration={steps * dt}", f"record.enabled={'true' if record else 'false'}"]
    with tempfile.TemporaryDirectory(prefix="tcl-scale-") as tmp:
        out = Path(tmp)
        scenario = resolve(SCENARIO, "lockstep", overrides)
        t0 = time.perf_counter()
        error = ""
        try:
            summary = launch(scenario, out, timeout_s=1800)
            stepping_s, stepped = summary["duration_s"], summary["steps"]
        except GridswarmError as exc:  # e.g. a shard host that fails to close after the last step
            lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
            error = f"{lines[0][:120]} … {' | '.join(lines[-2:])[:400]}"  # who failed, and the exception itself
            ticks = _ticks_wall_s(out / "run.mcap") if record and (out / "run.mcap").exists() else None
            if ticks is None or ticks[0] < steps:
                return {"agents": scenario.family_params()["n"], "completed": False, "error": error}
            stepped, stepping_s = ticks
        total_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    simulate(load_scenario(SCENARIO, [*overrides, "run.mode=engine"]))
    engine_s = time.perf_counter() - t0
    speed = stepped * dt / stepping_s
    return {"agents": scenario.family_params()["n"], "completed": True,
            "per_process": scenario.launch.agents_per_process,
            "processes": math.ceil(scenario.family_params()["n"] / scenario.launch.agents_per_process),
            "steps": stepped, "dt_s": dt, "recorder": record, "stepping_wall_s": round(stepping_s, 3),
            "total_wall_s": round(total_s, 1), "speed_x_real_time": round(speed, 1), "goal_x": ZENOH_GOAL,
            "meets_goal": speed >= ZENOH_GOAL, "engine_same_steps_s": round(engine_s, 3),
            "overhead_vs_engine": round(stepping_s / engine_s, 1), "clean_exit": not error, "error": error}


def benchmark(agents: int, per_process: int, steps: int, hours: float, record: bool, zenoh: bool,
              client: bool = False) -> dict[str, Any]:
    overrides = [f"tcl.n={agents}", f"launch.agents_per_process={per_process}"]
    overrides += ["bus.mode=client"] if client else []
    report: dict[str, Any] = {"benchmark": "tcl_scale", "machine": {**machine(), "load_1min": os.getloadavg()[0]}}
    report["engine"] = engine_bench(overrides, hours)
    if zenoh:
        report["zenoh"] = zenoh_bench(overrides, steps, record)
    return report


def print_report(rep: dict[str, Any]) -> None:
    e = rep["engine"]
    print(f"engine: {e['agents']} TCLs × {e['sim_hours']:g} h ({e['steps']} steps): {e['engine_s']:.2f} s "
          f"(CPU {e['engine_cpu_s']:.2f} s) "
          f"(goal ≤ {e['goal_s']:g} s: {'yes' if e['meets_goal'] else 'NO'}); "
          f"plain numpy loop {e['numpy_loop_s']:.2f} s "
          f"→ ratio {e['ratio']:.2f}×")
    if "zenoh" in rep and not rep["zenoh"]["completed"]:
        print(f"zenoh: {rep['zenoh']['agents']} agents did not complete: {rep['zenoh']['error']}")
    elif "zenoh" in rep:
        z = rep["zenoh"]
        print(table(["agents", "processes", "steps", "recorder", "stepping s", "sim/wall", f"≥ {z['goal_x']:g}×",
                     "engine s", "overhead", "clean exit"],
                    [(z["agents"], z["processes"], z["steps"], z["recorder"], z["stepping_wall_s"],
                      f"{z['speed_x_real_time']:.0f}×", "yes" if z["meets_goal"] else "NO", z["engine_same_steps_s"],
                      f"{z['overhead_vs_engine']:.0f}×", z["clean_exit"])]))
        if z["error"]:
            print(f"note: {z['error']}")
    print(f"load average (1 min) at start: {rep['machine']['load_1min']:.1f} on {rep['machine']['cpus']} CPUs")


if __name__ == "__main__":
    import argparse
    import json

    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--agents", type=int, default=10_000, help="TCL agents (default 10 000)")
    ap.add_argument("--per-process", type=int, default=1000, help="agents per shard host (default 1 000)")
    ap.add_argument("--steps", type=int, default=200, help="lockstep steps over Zenoh (default 200 = 2 h)")
    ap.add_argument("--hours", type=float, default=24.0, help="simulated hours of the engine run (default 24)")
    ap.add_argument("--no-record", action="store_true", help="run without the recorder")
    ap.add_argument("--engine-only", action="store_true", help="skip the Zenoh run")
    ap.add_argument("--client", action="store_true", help="client mode through a Zenoh router (default: peer mode)")
    ap.add_argument("--quick", action="store_true", help="1 000 agents in 2 shards, 30 steps, engine 2 h (smoke)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    a = ap.parse_args()
    if a.quick:
        a.agents, a.per_process, a.steps, a.hours = 1000, 500, 30, 2.0
    rep = benchmark(a.agents, a.per_process, a.steps, a.hours, not a.no_record, not a.engine_only, a.client)
    print(json.dumps(rep) if a.json else "", end="\n" if a.json else "")
    if not a.json:
        print_report(rep)
