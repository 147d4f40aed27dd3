"""`gridswarm reproduce ch2`: every ch. 2 scenario, Tables 2.1–2.4 beside ours, Figures like 2.5–2.7.

Runners (``--runner``): ``engine`` — the tables' cells from in-process engine runs (each writes its own
``run.mcap``; every number is computed from the recording); without ``--quick`` two distributed runs follow (the
delayed scenario in real time, whose link reports measure the 250 ms, and the communication fault in lockstep).
``lockstep`` — every table and extra from runs of agent processes over Zenoh through the launcher, each checked
against its engine run (a ``check`` row per experiment: max |lockstep − engine|, which must be 0). ``realtime`` —
the delay (Table 2.2) and fault experiments on the wall clock with what the network really does, beside the same
cells in lockstep. See `ch2_experiments` for the readings and why the fair Net Gain is small.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from gridswarm import scenarios
from gridswarm.agents.inverter.family import params_of
from gridswarm.agents.inverter.metrics import Window, gain_decay_rate, metrics
from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.thesis.ch2.experiments import (
    EXPERIMENTS,
    FIRST_STEP,
    STEP_PU,
    VARIANTS,
    Experiment,
    reading_of,
    table_rows,
)
from gridswarm.coordinator.thesis.ch2.figures import figure_2_5, figure_rows, load_profile
from gridswarm.coordinator.thesis.ch2.trace import RecordedTrace, read_trace
from gridswarm.coordinator.thesis.launched import launch_all
from gridswarm.coordinator.thesis.rows import Row, Step, beside_engine, check, with_runner

RUNNERS = ("engine", "lockstep", "realtime")
STATE_FIELDS = ("omega", "power", "theta", "omega_sec", "gains")  # the Trace arrays a check compares
QUICK_DURATION = 45.0  # s: only the first load step
FAULT = (30.0, 60.0)  # s, the link-down window of ch2_comm_fault.toml
REALTIME_S = 4.0  # s of the real-time delayed run


class Runner:
    """Runs a scenario variant once (in ``mode`` unless told) and keeps its trace; in lockstep it remembers which
    variants it ran, so `checks` can set each beside its engine run."""

    def __init__(self, root: Path, quick: bool, mode: str = "engine") -> None:
        self.root, self.quick, self.mode = root, quick, mode
        self._traces: dict[tuple, RecordedTrace] = {}
        self.summaries: dict[tuple, dict] = {}

    def trace(self, scenario: str, variant: str, mode: str | None = None,
              extra: tuple[str, ...] = ()) -> RecordedTrace:
        key = (scenario, variant, mode or self.mode, extra)
        self.prefetch([key])
        return self._traces[key]

    def prefetch(self, keys: list[tuple[str, str, str, tuple[str, ...]]]) -> None:
        """Run every (scenario, variant, mode, extra overrides) not run yet — process modes several at once."""
        todo = [k for k in dict.fromkeys(keys) if k not in self._traces]
        for mode in dict.fromkeys(k[2] for k in todo):
            keys_m = [k for k in todo if k[2] == mode]
            jobs = [(f"ch2_{scenario}", [*VARIANTS[variant], *extra, *self._quick(extra)],
                     self.root / "-".join([scenario, variant.replace("/", "-"), mode, *(e.split("=")[0] for e in extra)
                                           ])) for scenario, variant, _, extra in keys_m]
            t0 = time.perf_counter()
            for key, (_, summary), (_, _, out) in zip(keys_m, launch_all(jobs, mode), jobs, strict=True):
                self.summaries[key] = summary
                self._traces[key] = read_trace(out / "run.mcap")
                print(f"  {key[0]:12s} {key[1]:15s} {mode:9s}", flush=True)
            print(f"  {len(jobs)} {mode} run(s) in {time.perf_counter() - t0:6.1f} s", flush=True)

    def _quick(self, extra: tuple[str, ...]) -> list[str]:
        chosen = any(e.startswith("run.duration=") for e in extra)
        return [f"run.duration={QUICK_DURATION}"] if self.quick and not chosen else []

    def checks(self, experiment: str, runs: list[tuple[str, str]]) -> list[Row]:
        """In a process mode, one ``check`` row for the experiment: max |that run − engine| over ω, P, θ, Ω and c
        on every step both have, over every (scenario, variant) it ran; none in the engine."""
        if self.mode == "engine":
            return []
        self.prefetch([(s, v, m, ()) for s, v in runs for m in (self.mode, "engine")])
        diffs, steps = [], 0
        for scenario, variant in runs:
            got, eng = self.trace(scenario, variant), self.trace(scenario, variant, "engine")
            k = min(len(got.t), len(eng.t))
            steps += k
            diffs.append(max(float(np.max(np.abs(getattr(got, f)[:k] - getattr(eng, f)[:k]))) for f in STATE_FIELDS))
        names = ", ".join(f"{s} {v}" for s, v in runs)
        return [beside_engine(experiment, self.mode, "ω, P, θ, Ω, c", max(diffs), "",  # type: ignore[arg-type]
                              f"{len(runs)} runs of agent processes over Zenoh ({names}), {steps} steps in all")]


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
    rows.append(check("(2.26)", "c_12 decay rate while Ω agree, Δ = 0.5", round(gain_decay_rate(lit, 0.0, 5.0), 5),
                      "literal", "1/s", "the run's own Δ, not a thesis result; fit of c_12(t) = c_12(0) e^{−rt} on "
                      "0–5 s", expected=0.5))
    nom = run.trace("nominal", "radapi/literal")
    rows.append(check("(2.26)", "c_12 decay rate while Ω agree, Δ = 0.0005", round(gain_decay_rate(nom, 0.0, 45.0), 6),
                      "literal", "1/s", "the run's own Δ; fit on 0–45 s", expected=0.0005))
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
        agent = next(x for x in run.summaries[("nominal", variant, run.mode, ())]["agents"] if x["id"] == a)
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
                            None if v is None else round(v, 3), reading_of(variant),
                            "s", "load steps down at 45 s, inside the fault; held stale Ω_j meanwhile"))
    return rows


def _delay_rows(tr: RecordedTrace) -> list[Row]:
    """The delay every cyber link of a real-time run measured, against the 200–300 ms it was given."""
    return [check("Table 2.2 (measured)", f"delay {src} → {dst} (p50, real time)", round(st["delay_p50_ms"], 1),
                  "literal", "ms", f"the configured 200–300 ms, measured: receive − publish at the receiver; p99 "
                  f"{st['delay_p99_ms']:.0f} ms, {int(st['lost'])} lost", runner="realtime", expected="≈ 250")
            for (channel, dst, src), st in sorted(tr.links.items()) if channel == "cyber"]


def _distributed_rows(run: Runner) -> list[Row]:
    rows = _delay_rows(run.trace("delay", "radapi/literal", "realtime", (f"run.duration={REALTIME_S}",)))
    duration = FAULT[1] + 5.0
    ls = run.trace("comm_fault", "radapi/fair", "lockstep", (f"run.duration={duration}",))
    eng = run.trace("comm_fault", "radapi/fair", "engine")
    k = len(ls.t)
    ls_dt = float(ls.t[1] - ls.t[0])
    diff = max(float(np.max(np.abs(getattr(ls, f) - getattr(eng, f)[:k]))) for f in ("omega", "omega_sec", "gains"))
    rows.append(check("comm fault 30–60 s (measured)", "max |lockstep − engine| over ω, Ω, c", diff, "fair", "",
                      "the same pure model in separate processes over Zenoh", runner="lockstep", expected=0))
    for (channel, dst, src), stats in sorted(ls.links.items()):
        if channel == "cyber":
            rows.append(check("comm fault 30–60 s (measured)", f"lost {src} → {dst}", int(stats["lost"]), "fair",
                              "messages", "the links' own loss count", runner="lockstep",
                              expected=f"{(FAULT[1] - FAULT[0]) / ls_dt:.0f} (the fault's steps)"))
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


def _table(out: Path, run: Runner, m: np.ndarray, exp: Experiment, suffix: str = "") -> list[Row]:
    """One thesis table's cells from ``run``'s traces (metrics from each run's recording), then — in a process
    mode — each run beside its engine twin."""
    sources = [(exp.dapi_from or exp.scenario, "dapi"), (exp.scenario, "radapi/literal"), (exp.scenario, "radapi/fair")]
    run.prefetch([(scenario, v, run.mode, ()) for scenario, v in sources])
    measured = {v: metrics(run.trace(scenario, v), m, exp.window) for scenario, v in sources}
    (out / f"metrics_{exp.table.split()[-1]}{suffix}.json").write_text(json.dumps(measured, indent=2))
    rows = [dataclasses.replace(r, experiment=r.experiment + suffix) for r in table_rows(exp, measured)]
    return with_runner(rows, run.mode) + run.checks(exp.table + suffix, sources)


def _realtime_steps(out: Path, quick: bool, m: np.ndarray) -> list[Step]:
    """Table 2.2 (and, without ``quick``, the communication fault) in lockstep and on the wall clock: the same
    cells twice, so the reader sees what real delay and loss do to each."""
    lockstep, realtime = Runner(out / "runs", quick, "lockstep"), Runner(out / "runs", quick, "realtime")
    delay = next(exp for exp in EXPERIMENTS if exp.scenario == "delay")

    steps = [Step("Table 2.2 in lockstep", lambda: _table(out, lockstep, m, delay), "lockstep"),
             Step("Table 2.2 in real time", lambda: _table(out, realtime, m, delay, " (real time)")
                  + _delay_rows(realtime.trace("delay", "radapi/literal")), "realtime")]
    if not quick:
        steps += [Step("communication fault in lockstep", lambda: _fault_rows(lockstep, m), "lockstep"),
                  Step("communication fault in real time", lambda: [
                      dataclasses.replace(r, experiment=r.experiment + " (real time)")
                      for r in _fault_rows(realtime, m)], "realtime")]
    return steps


def experiments(out: Path, quick: bool, runner: str = "engine") -> list[Step]:
    """One step per thesis table, then the extras, the distributed runs (not with ``quick``) and the figures; the
    steps share one `Runner`, so a scenario variant runs once however many steps read it. ``runner`` realtime
    runs `_realtime_steps` only."""
    m = _droop("nominal")
    if runner == "realtime":
        return _realtime_steps(out, quick, m)
    run = Runner(out / "runs", quick, runner)
    steps = [Step(exp.table, lambda exp=exp: _table(out, run, m, exp), runner) for exp in EXPERIMENTS]

    def extras() -> list[Row]:
        return (_nominal_extras(run, m) + _delta_extras(run, m) + _cost_rows(run)
                + run.checks("nominal, Δ and cost extras", [("nominal", "capi"), ("nominal", "none"),
                                                            ("delta", "radapi/literal"), ("delta", "radapi/fair")]))

    steps.append(Step("nominal, Δ and cost extras", extras, runner))
    if not quick:
        steps.append(Step("communication fault, distributed runs",
                          lambda: _fault_rows(run, m) + _distributed_rows(run), runner))

    def figures() -> list[Row]:
        _figures(out, run, m, quick)
        return []

    steps.append(Step("figures", figures, runner))
    return steps


def reproduce(out: Path, quick: bool, runner: str = "engine") -> list[Row]:
    t0 = time.perf_counter()
    rows = [r for step in experiments(out, quick, runner) for r in step.rows()]
    print(f"ch2: {len(rows)} rows in {time.perf_counter() - t0:.0f} s", flush=True)
    return rows
