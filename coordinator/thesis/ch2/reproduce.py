"""`gridswarm reproduce ch2`: every ch. 2 scenario, Tables 2.1–2.4 beside ours, Figures like 2.5–2.7.

The tables' cells come from in-process engine runs (each writes its own ``run.mcap``; every number is computed
from the recording). Without ``--quick`` two distributed runs follow: the delayed scenario in real time (the
agents' link reports measure the 250 ms) and the communication fault in lockstep (the links' losses, and the
recording equal to the engine's bit for bit). See `ch2_experiments` for the readings and why the fair Net Gain is
small.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from gridswarm import scenarios
from gridswarm.agents.inverter.family import params_of
from gridswarm.agents.inverter.metrics import Window, gain_decay_rate, metrics
from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.launch.launcher import launch, resolve
from gridswarm.coordinator.thesis.ch2.experiments import (
    EXPERIMENTS,
    FIRST_STEP,
    STEP_PU,
    VARIANTS,
    Experiment,
    table_rows,
)
from gridswarm.coordinator.thesis.ch2.figures import figure_2_5, figure_rows, load_profile
from gridswarm.coordinator.thesis.ch2.trace import RecordedTrace, read_trace
from gridswarm.coordinator.thesis.rows import Row, Step

QUICK_DURATION = 45.0  # s: only the first load step
FAULT = (30.0, 60.0)  # s, the link-down window of ch2_comm_fault.toml
REALTIME_S = 4.0  # s of the real-time delayed run


class Runner:
    """Runs a scenario variant once (engine unless told) and keeps its trace."""

    def __init__(self, root: Path, quick: bool) -> None:
        self.root, self.quick = root, quick
        self._traces: dict[tuple, RecordedTrace] = {}
        self.summaries: dict[tuple, dict] = {}

    def trace(self, scenario: str, variant: str, mode: str = "engine", extra: tuple[str, ...] = ()) -> RecordedTrace:
        key = (scenario, variant, mode, extra)
        if key not in self._traces:
            sets = [*VARIANTS[variant], *extra]
            if self.quick:
                sets.append(f"run.duration={QUICK_DURATION}")
            out = self.root / "-".join([scenario, variant.replace("/", "-"), mode, *(e.split("=")[0] for e in extra)])
            t0 = time.perf_counter()
            self.summaries[key] = launch(resolve(scenarios.path(f"ch2_{scenario}"), mode, sets), out)
            self._traces[key] = read_trace(out / "run.mcap")
            print(f"  {scenario:12s} {variant:15s} {mode:9s} {time.perf_counter() - t0:6.1f} s", flush=True)
        return self._traces[key]


def _droop(scenario: str) -> np.ndarray:
    return params_of(load_scenario(scenarios.path(f"ch2_{scenario}"))).per_inverter("m")


def _nominal_extras(run: Runner, m: np.ndarray) -> list[Row]:
    rows = []
    for variant in ("capi", "none"):
        got = metrics(run.trace("nominal", variant), m, FIRST_STEP)
        for key, label in (("frequency_s", "metric 1"), ("consensus_s", "metric 2"), ("sharing_s", "metric 3")):
            v = got[key]
            note = ("CAPI: the coordinator's integral action, k = mean k_i" if variant == "capi" else
                    "droop only: Ω_i = 0 stay equal; ω keeps its droop deviation")
            ours = None if v is None else round(v, 3)
            rows.append(Row("Table 2.1 (extra)", f"{label}: {variant.upper()}", None, ours, "both", "s",
                            "never settled in the window" if v is None else note))
    tr = run.trace("nominal", "none")
    late = (tr.t >= 40.0) & (tr.t < 45.0)
    rows.append(Row("Table 2.1 (extra)", "droop only: ω − ω_0 at 0.67 pu", None, round(float(tr.omega[late].mean()), 4),
                    "both", "rad/s", f"(2.3b) predicts −P_L / Σ 1/m_i = {-0.67 / float(np.sum(1 / m)):.4f}"))
    ratio = tr.power[late, 0].mean() / tr.power[late, 1].mean()
    rows.append(Row("Table 2.1 (extra)", "droop only: P_1/P_2", None, round(float(ratio), 4), "both", "",
                    f"droop sharing predicts m_2/m_1 = {m[1] / m[0]:g}"))
    return rows


def _delta_extras(run: Runner, m: np.ndarray) -> list[Row]:
    rows = []
    for reading in ("literal", "fair"):
        tr = run.trace("delta", f"radapi/{reading}")
        got = metrics(tr, m, FIRST_STEP)
        rows.append(Row("Table 2.4 (Δ = 0.5, no floor)", "metric 2 (Ω consensus): RADAPI", "loses synchronization",
                        None if got["consensus_s"] is None else round(got["consensus_s"], 3), reading, "s",
                        "never settled in the window" if got["consensus_s"] is None else
                        "equal k_i = 1: the Ω_i never separate, so the lost coupling is not missed"))
        c_end = float(f"{tr.gains[tr.t < 45][-1, 0, 1]:.3g}")
        rows.append(Row("Table 2.4 (Δ = 0.5, no floor)", "c_12 at 45 s", None, c_end, reading, "",
                        "the gains decay towards 0 (no floor)"))
    lit = run.trace("delta", "radapi/literal")
    rows.append(Row("(2.26)", "c_12 decay rate while Ω agree, Δ = 0.5", 0.5, round(gain_decay_rate(lit, 0.0, 5.0), 5),
                    "literal", "1/s", "fit of c_12(t) = c_12(0) e^{−rt} on 0–5 s"))
    nom = run.trace("nominal", "radapi/literal")
    rows.append(Row("(2.26)", "c_12 decay rate while Ω agree, Δ = 0.0005", 0.0005,
                    round(gain_decay_rate(nom, 0.0, 45.0), 6), "literal", "1/s", "fit on 0–45 s"))
    return rows


def _cost_rows(run: Runner) -> list[Row]:
    rows = []
    for variant in ("dapi", "radapi/literal", "capi"):
        tr = run.trace("nominal", variant)
        span = float(tr.t[-1] - tr.t[0]) or 1.0
        a = tr.ids[0]
        note = ("Ω, y and the gain row c per step; c is for the record (no controller reads it)" if variant != "capi"
                else "uplink y to the coordinator; its broadcast (one ref per step) is not in an engine recording")
        rows.append(Row("communication cost", f"{variant}: cyber messages per controller", None,
                        round(tr.messages[a] / span, 2), "both", "1/s", note))
        rows.append(Row("communication cost", f"{variant}: cyber bytes per controller", None,
                        round(tr.bytes[a] / span, 1), "both", "B/s", "msgpack envelope + body"))
        agent = next(x for x in run.summaries[("nominal", variant, "engine", ())]["agents"] if x["id"] == a)
        rows.append(Row("communication cost", f"{variant}: messages received per controller", None,
                        round(agent["received"] / span, 2), "both", "1/s",
                        "summary.json, phys and cyber; CAPI inverters hear only phys"))
    return rows


def _fault_rows(run: Runner, m: np.ndarray) -> list[Row]:
    rows = []
    window = Window(FAULT[1], 85.0, STEP_PU)
    for variant in ("dapi", "radapi/literal", "radapi/fair"):
        got = metrics(run.trace("comm_fault", variant), m, window)
        for key, label in (("frequency_s", "metric 1"), ("consensus_s", "metric 2"), ("sharing_s", "metric 3")):
            v = got[key]
            rows.append(Row("comm fault 30–60 s", f"{label} after the links return: {variant}", None,
                            None if v is None else round(v, 3), variant.split("/")[-1] if "/" in variant else "both",
                            "s", "load steps down at 45 s, inside the fault; held stale Ω_j meanwhile"))
    return rows


def _distributed_rows(run: Runner) -> list[Row]:
    rows = []
    rt = run.trace("delay", "radapi/literal", "realtime", (f"run.duration={REALTIME_S}",))
    for (channel, dst, src), stats in sorted(rt.links.items()):
        if channel == "cyber":
            rows.append(Row("Table 2.2 (measured)", f"delay {src} → {dst} (p50, real time)", 250.0,
                            round(stats["delay_p50_ms"], 1), "both", "ms",
                            f"receive − publish at the receiver; p99 {stats['delay_p99_ms']:.0f} ms, "
                            f"{int(stats['lost'])} lost"))
    duration = FAULT[1] + 5.0
    ls = run.trace("comm_fault", "radapi/fair", "lockstep", (f"run.duration={duration}",))
    eng = run.trace("comm_fault", "radapi/fair")
    k = len(ls.t)
    ls_dt = float(ls.t[1] - ls.t[0])
    diff = max(float(np.max(np.abs(getattr(ls, f) - getattr(eng, f)[:k]))) for f in ("omega", "omega_sec", "gains"))
    rows.append(Row("comm fault 30–60 s (measured)", "max |lockstep − engine| over ω, Ω, c", 0.0, diff, "fair", "",
                    "the same pure model in separate processes over Zenoh"))
    for (channel, dst, src), stats in sorted(ls.links.items()):
        if channel == "cyber":
            rows.append(Row("comm fault 30–60 s (measured)", f"lost {src} → {dst}", None, int(stats["lost"]), "fair",
                            "messages", f"the fault drops {(FAULT[1] - FAULT[0]) / ls_dt:.0f} steps' messages"))
    return rows


def _figures(out: Path, run: Runner, m: np.ndarray, quick: bool) -> None:
    main = ("dapi", "radapi/literal", "radapi/fair")
    nominal = {v: run.trace("nominal", v) for v in main}
    tr = nominal["dapi"]
    figure_2_5(out / "fig2_5.png", nominal, load_profile(tr.t, 0.33, [(5.0, 0.67), (45.0, 0.33)]))
    delay = {v: run.trace("delay", v) for v in main}
    figure_rows(out / "fig2_6.png", [("nominal", nominal, (0.0, 45.0)), ("250 ms delay", delay, (0.0, 45.0))], m)
    malicious = {v: run.trace("malicious", v) for v in main}
    deltas = {"dapi": nominal["dapi"], "Δ = 0.0005 (fair)": nominal["radapi/fair"],
              "Δ = 0.5 (fair)": run.trace("delta", "radapi/fair"),
              "Δ = 0.5, c_min = 1 (fair)": run.trace("delta_floor", "radapi/fair")}
    figure_rows(out / "fig2_7.png", [("malicious data", malicious, (0.0, 45.0)), ("Δ_ij", deltas, (0.0, 45.0))], m)
    if not quick:
        fault = {v: run.trace("comm_fault", v) for v in main}
        figure_rows(out / "fig_comm_fault.png", [("comm fault 30–60 s", fault, None)], m)


def experiments(out: Path, quick: bool) -> list[Step]:
    """One step per thesis table, then the extras, the distributed runs (not with ``quick``) and the figures; the
    steps share one `Runner`, so a scenario variant runs once however many steps read it."""
    run = Runner(out / "runs", quick)
    m = _droop("nominal")

    def table(exp: Experiment) -> list[Row]:
        measured = {
            v: metrics(run.trace(exp.dapi_from if (v == "dapi" and exp.dapi_from) else exp.scenario, v), m, exp.window)
            for v in ("dapi", "radapi/literal", "radapi/fair")
        }
        (out / f"metrics_{exp.table.split()[-1]}.json").write_text(json.dumps(measured, indent=2))
        return table_rows(exp, measured)

    steps: list[Step] = [(exp.table, lambda exp=exp: table(exp)) for exp in EXPERIMENTS]
    steps.append(("nominal, Δ and cost extras",
                  lambda: _nominal_extras(run, m) + _delta_extras(run, m) + _cost_rows(run)))
    if not quick:
        steps.append(("communication fault, distributed runs", lambda: _fault_rows(run, m) + _distributed_rows(run)))
    def figures() -> list[Row]:
        _figures(out, run, m, quick)
        return []

    steps.append(("figures", figures))
    return steps


def reproduce(out: Path, quick: bool) -> list[Row]:
    t0 = time.perf_counter()
    rows = [r for _, step in experiments(out, quick) for r in step()]
    print(f"ch2: {len(rows)} rows in {time.perf_counter() - t0:.0f} s", flush=True)
    return rows
