"""Lockstep ms/step: gridswarm against a bare-Zenoh floor running the same Kuramoto workload, in one run.

For each N (all-to-all Kuramoto, scenarios/kuramoto.toml): one step = the coordinator publishes tick k, each of
N agent processes takes one RK4 step from the others' phases of step k−1 and publishes its phase, the
coordinator waits for all N. Measured over the stepping phase only (ticks 0…steps), not start-up or join:

* framework — `gridswarm.coordinator.launch.launcher` runs the scenario; the coordinator's ``duration_s`` (stepping,
  plus the closing reports, a few ms) over ``steps``;
* floor — `_floor_agent.py` processes and a coordinator in this process: plain peer sessions on loopback
  (one listening hub, multicast off, like `gridswarm.bus`), msgpack maps, the model's own `rk4_step`; no
  envelope, validation, link statistics or supervision. Its final phases are checked against a vectorised
  run of the same steps, so the floor provably does the same work. Two floors, one per exchange design: *mesh*
  (each agent subscribes to the others) and *hub* (the tick carries all N phases); gridswarm is compared with the
  floor of the design it runs (its lockstep default is the state board, i.e. the hub).

The recorder is an observer off the barrier's critical path and the floor has none, so it is left out unless
``--record`` (then it competes for the same 2 cores, and the figure includes MCAP writing).
"""

from __future__ import annotations

import secrets
import shutil
import statistics
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import zenoh
from _common import HERE, Roll, bare_config, busy, children, free_endpoint, machine, read_json_line, spawn, table

from gridswarm.agents.kuramoto import rk4_step
from gridswarm.config.scenario import Scenario, load_scenario
from gridswarm.family import family
from gridswarm.timeline import step_refs

SCENARIO = HERE.parent / "scenarios" / "kuramoto.toml"
STEPS = {4: 300, 16: 300, 64: 300}  # per N, the same for every side
REPEAT = {4: 3, 16: 2, 64: 1}  # interleaved runs per side; small N are cheap, so more of them damp the noise
GOAL = 1.5  # framework / floor, at most
TIMEOUT_S = 120.0


@dataclass(frozen=True)
class Workload:
    """One N of the benchmark, taken from the scenario so both sides run identical numbers."""

    n: int
    steps: int
    dt: float
    omega: np.ndarray  # (n,) rad/s
    phase0: np.ndarray  # (n,) rad
    weight: np.ndarray  # (n, n) a_ij
    coupling: list[float]  # K of tick k, rad/s, k = 0…steps

    @classmethod
    def of(cls, n: int, steps: int, overrides: list[str]) -> tuple[Workload, Scenario]:
        scenario = load_scenario(SCENARIO, overrides)
        pop = family("kuramoto").population(scenario)
        k0 = pop.settings.coupling
        coupling = [step_refs(scenario, k).get("K", k0) for k in range(steps + 1)]
        return cls(n, steps, scenario.run.dt, pop.params["omega"], pop.x0,
                   pop.listens["state"].dense().astype(float), coupling), scenario

    def agent_args(self, hub: str, run: str, i: int) -> list[str]:
        """Command line of a floor agent taking row ``i`` (`_common.agent_parser`)."""
        return ["--hub", hub, "--run", run, "--index", str(i), "--n", str(self.n), "--steps", str(self.steps),
                "--dt", repr(self.dt), "--omega", repr(float(self.omega[i])), "--phase0", repr(float(self.phase0[i]))]

    def reference(self) -> np.ndarray:
        """Final phases of all N rows stepped at once (what the in-process engine does)."""
        x = self.phase0.copy()
        for k in range(1, self.steps + 1):
            u = np.broadcast_to(x, (self.n, self.n))
            x = rk4_step(x, u, self.weight, self.omega, self.coupling[k] / self.n, self.dt)
        return x


def overrides(n: int, steps: int, dt: float, record: bool, exchange: str = "auto", sched: str = "auto") -> list[str]:
    return [f"kuramoto.n={n}", f"run.duration={steps * dt!r}", f"record.enabled={str(record).lower()}",
            f"launch.exchange={exchange}", f"launch.sched={sched}",
            "launch.over_capacity=run"]  # N = 64 and more is measured where the launcher would refuse it


# -- framework -----------------------------------------------------------------------------------------------
def run_framework(n: int, steps: int, dt: float, record: bool, exchange: str, sched: str) -> dict[str, Any]:
    from gridswarm.coordinator.launch.launcher import launch, resolve

    scenario = resolve(SCENARIO, "lockstep", overrides(n, steps, dt, record, exchange, sched))
    assert scenario.run.steps == steps
    out = Path(tempfile.mkdtemp(prefix=f"gs-bench-{n}-"))
    t0 = time.perf_counter()
    try:
        summary = launch(scenario, out, timeout_s=TIMEOUT_S * 3)
    except Exception as exc:
        log = out / "logs" / "coordinator.log"
        tail = "\n".join(log.read_text(errors="replace").splitlines()[-15:]) if log.exists() else ""
        raise RuntimeError(f"gridswarm run failed ({exc}); logs kept in {out}\ncoordinator:\n{tail}") from exc
    total = time.perf_counter() - t0
    bad = [a["id"] for a in summary["agents"] if a["state"] != "done" or a["steps"] != steps]
    if summary["state"] != "done" or bad:
        raise RuntimeError(f"gridswarm run failed: {summary['state']} {summary.get('reason', '')} {bad}; see {out}")
    shutil.rmtree(out, ignore_errors=True)
    dropped = sum(sum(a["dropped"].values()) for a in summary["agents"])
    return {"ms_per_step": 1e3 * summary["duration_s"] / steps, "stepping_s": summary["duration_s"],
            "total_s": round(total, 2), "dropped": dropped, "exchange": summary["exchange"]}


# -- floor ---------------------------------------------------------------------------------------------------
class FloorCoordinator:
    """Counts the N states of each step (and keeps their phases, for the hub's tick); the loop publishes the
    next tick when one is complete."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.count: dict[int, int] = {}
        self.phases = np.zeros(n)
        self._cond = threading.Condition()

    def on_state(self, sample: zenoh.Sample) -> None:
        msg = msgpack.unpackb(sample.payload.to_bytes())
        k = msg["k"]
        with self._cond:
            self.phases[msg["i"]] = msg["phase"]
            self.count[k] = self.count.get(k, 0) + 1
            if self.count[k] == self.n:
                self._cond.notify_all()

    def wait(self, k: int, timeout_s: float) -> None:
        with self._cond:
            if not self._cond.wait_for(lambda: self.count.get(k, 0) == self.n, timeout_s):
                raise TimeoutError(f"floor: step {k} incomplete after {timeout_s:g} s")


def run_floor(w: Workload, exchange: str) -> dict[str, Any]:
    hub, run = free_endpoint(), f"floor{w.n}-{secrets.token_hex(3)}"
    coord = FloorCoordinator(w.n)
    t_start = time.perf_counter()
    with children() as procs, zenoh.open(bare_config(hub, listening=True)) as session:
        sub = session.declare_subscriber(f"bench/{run}/state/*", coord.on_state)
        tick, end = session.declare_publisher(f"bench/{run}/tick"), session.declare_publisher(f"bench/{run}/end")
        ready = Roll(session, f"bench/{run}/ready")
        token = session.liveliness().declare_token(f"bench/{run}/alive/coord")
        for i in range(w.n):
            args = [*w.agent_args(hub, run, i), "--timeout", str(TIMEOUT_S), "--exchange", exchange]
            procs.append(spawn("_floor_agent.py", args))
        ready.wait({str(i) for i in range(w.n)}, TIMEOUT_S)
        t0 = time.perf_counter()
        for k in range(w.steps + 1):
            msg: dict[str, Any] = {"k": k, "K": w.coupling[k]}
            if exchange == "hub":
                msg["phases"] = coord.phases.astype("<f8").tobytes()
            tick.put(msgpack.packb(msg))
            coord.wait(k, TIMEOUT_S)
        stepping = time.perf_counter() - t0
        end.put(b"")
        finals = [read_json_line(p.stdout, f"floor agent {i}") for i, p in enumerate(procs)]
        for p in procs:
            p.wait(TIMEOUT_S)
        for entity in (ready, token, end, tick, sub):
            (entity.close if isinstance(entity, Roll) else entity.undeclare)()
    phases = np.array([f["phase"] for f in sorted(finals, key=lambda f: f["index"])])
    error = float(np.max(np.abs(np.angle(np.exp(1j * (phases - w.reference()))))))
    if error > 1e-9:
        raise RuntimeError(f"floor diverged from the reference run: max phase error {error:.3g} rad")
    return {"ms_per_step": 1e3 * stepping / w.steps, "stepping_s": round(stepping, 4),
            "total_s": round(time.perf_counter() - t_start, 2), "max_phase_error_rad": error}


# -- the benchmark -------------------------------------------------------------------------------------------
def benchmark(sizes: list[int], steps: dict[int, int], record: bool, repeats: dict[int, int], exchange: str,
              sched: str, log) -> dict[str, Any]:
    env, results = machine(), []
    dt = load_scenario(SCENARIO).run.dt
    for n in sizes:
        w, _ = Workload.of(n, steps[n], overrides(n, steps[n], dt, record))
        floors: dict[str, list[dict[str, Any]]] = {"hub": [], "mesh": []}
        frames, failures = [], []
        repeat, busy_before = repeats[n], busy()
        for r in range(repeat):  # interleaved so drift in machine load hits every side alike
            for design in ("hub", "mesh") if r == 0 else ("hub",):  # the mesh floor once: context, and slow
                floors[design].append(run_floor(w, design))
                log(f"N={n} run {r + 1}/{repeat}: {design} floor {floors[design][-1]['ms_per_step']:.2f} ms/step")
            try:
                frames.append(run_framework(n, w.steps, w.dt, record, exchange, sched))
            except RuntimeError as exc:  # not a figure; counted and shown, then one more try
                failures.append(str(exc).splitlines()[0])
                log(f"N={n}: gridswarm run failed, retrying once: {failures[-1]}")
                frames.append(run_framework(n, w.steps, w.dt, record, exchange, sched))
            log(f"N={n} run {r + 1}/{repeat}: gridswarm ({frames[-1]['exchange']}) "
                f"{frames[-1]['ms_per_step']:.2f} ms/step")
        # the floor of the design gridswarm ran: the board is a hub, the mesh a mesh
        same = floors["hub" if frames[0]["exchange"] == "board" else "mesh"]
        # Best of the runs: on a shared machine the least disturbed run is the closest to the code's own cost.
        fw, fl = min(f["ms_per_step"] for f in frames), min(f["ms_per_step"] for f in same)
        results.append({
            "n": n, "steps": w.steps, "runs": repeat, "cpu_busy_before_pct": busy_before,
            "exchange": frames[0]["exchange"],
            "framework_ms_per_step": round(fw, 3), "floor_ms_per_step": round(fl, 3),
            "floor_hub_ms_per_step": round(min(f["ms_per_step"] for f in floors["hub"]), 3),
            "floor_mesh_ms_per_step": round(min(f["ms_per_step"] for f in floors["mesh"]), 3),
            "ratio": round(fw / fl, 3), "meets_goal": fw / fl <= GOAL,
            "median_ratio": round(statistics.median(f["ms_per_step"] for f in frames)
                                  / statistics.median(f["ms_per_step"] for f in same), 3),
            "framework_runs_ms": [round(f["ms_per_step"], 3) for f in frames],
            "floor_runs_ms": [round(f["ms_per_step"], 3) for f in same],
            "framework_dropped": sum(f["dropped"] for f in frames),
            "framework_failed_runs": failures,
            "floor_max_phase_error_rad": max(f["max_phase_error_rad"] for fs in floors.values() for f in fs),
            "wall_s": round(sum(f["total_s"] for f in frames + floors["hub"] + floors["mesh"]), 1),
        })
    return {
        "benchmark": "lockstep", "unit": "ms/step", "sched": sched, "goal": f"framework/floor <= {GOAL}",
        "recorder": record,
        "statistic": "min over interleaved runs (median_ratio also given)", "machine": env, "results": results,
        "ratios": {str(r["n"]): r["ratio"] for r in results},
    }


def print_report(rep: dict[str, Any]) -> None:
    headers = ["N", "steps", "runs", "CPU busy before", "gridswarm ms/step", "exchange", "bare hub ms/step",
               "bare mesh ms/step", "ratio (same design)", f"<= {GOAL}x"]
    rows = [(r["n"], r["steps"], r["runs"], f"{r['cpu_busy_before_pct']:.0f} %", f"{r['framework_ms_per_step']:.2f}",
             r["exchange"], f"{r['floor_hub_ms_per_step']:.2f}", f"{r['floor_mesh_ms_per_step']:.2f}",
             f"{r['ratio']:.2f}x", "yes" if r["meets_goal"] else "NO")
            for r in rep["results"]]
    print(f"lockstep Kuramoto, all-to-all; recorder {'included' if rep['recorder'] else 'excluded'}; "
          f"stepping phase only, best of the runs; {rep['machine']['cpus']} CPUs "
          "('busy before' = others' load, sampled 1 s before each N)")
    print(table(headers, rows))
    for r in rep["results"]:
        for failure in r["framework_failed_runs"]:
            print(f"warning: N={r['n']}: a gridswarm run failed and was retried: {failure}")


if __name__ == "__main__":
    import argparse
    import json
    import sys

    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--sizes", type=int, nargs="+", default=list(STEPS), help="agent counts N (default 4 16 64)")
    ap.add_argument("--steps", type=int, help="steps for every N (default 300)")
    ap.add_argument("--repeat", type=int, help="runs per side and N, best reported (default 3/2/1 for 4/16/64)")
    ap.add_argument("--record", action="store_true", help="run gridswarm with its recorder (default: without)")
    ap.add_argument("--quick", action="store_true", help="N = 4 only, 30 steps (smoke test)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    ap.add_argument("--exchange", choices=["auto", "board", "mesh"], default="auto",
                    help="gridswarm's lockstep exchange (launch.exchange; auto = the board)")
    ap.add_argument("--sched", choices=["auto", "normal"], default="auto",
                    help="gridswarm's CPU scheduling (launch.sched; auto = SCHED_BATCH in lockstep)")
    a = ap.parse_args()
    sizes = [4] if a.quick else a.sizes
    n_steps = {n: a.steps or (30 if a.quick else STEPS.get(n, 300)) for n in sizes}
    repeats = {n: a.repeat or (1 if a.quick else REPEAT.get(n, 1)) for n in sizes}
    quiet = a.json

    def log(text: str) -> None:
        if not quiet:
            print(text, file=sys.stderr, flush=True)

    report = benchmark(sizes, n_steps, a.record, repeats, a.exchange, a.sched, log)
    if a.json:
        print(json.dumps(report))
    else:
        print_report(report)
