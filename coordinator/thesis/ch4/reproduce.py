"""`gridswarm reproduce ch4`: every number of thesis chapter 4 beside ours, figures like 4.3–4.9, and the
validation of the network-case importer against ANDES.

Readings (docs/architecture.md §6): ``contrarian_gain`` 1 (literal 4.18) or 2 (a reading fitted to the thesis's
Case 2); the r2 sweep's ω_1..3 either 7 rad/s (``homogeneous``) or Table 4.2 Case 1 (``literal``); the importer's
lossy (Kuramoto–Sakaguchi) or lossless (thesis) coupling. ``quick`` shortens runs and sweeps (the numbers move a
little; the story does not).

Runners: the Kundur cases are runs of the generator family through the launcher — the engine, or (``--runner
lockstep``) four agent processes over Zenoh, each run checked against its engine twin, or (``realtime``) on the
wall clock beside lockstep. The three-area system, the N = 500 populations, the sweeps and the chimera call the
agents' model functions directly (``numpy-direct``: hundreds of runs, or an O(N) mean field); the eigenvalue signs
are closed-form; the ANDES validation runs ANDES beside our integrator.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from gridswarm.agents.generator.systems import KUNDUR_K
from gridswarm.coordinator.thesis.ch4 import andes as ch4_andes
from gridswarm.coordinator.thesis.ch4 import bifurcation as ch4_bifurcation
from gridswarm.coordinator.thesis.ch4 import figures as ch4_figures
from gridswarm.coordinator.thesis.ch4 import kundur as ch4_kundur
from gridswarm.coordinator.thesis.ch4 import systems as ch4_systems
from gridswarm.coordinator.thesis.launched import engine_difference
from gridswarm.coordinator.thesis.rows import Row, Step, beside_engine, with_runner

RUNNERS = ("engine", "lockstep", "realtime")
Array = np.ndarray
KAPPA_2 = "κ = 2 is a reading fitted to the thesis's Case 2 ((4.18) as printed is κ = 1)"
THESIS_KUNDUR = {1: (-3.12, 0.06), 2: (-2.60, 0.05)}  # §4.1.3: inter-area, intra-area phase difference, rad


def _kundur_rows(runs: list[ch4_kundur.KundurRun]) -> list[Row]:
    rows = []
    for r in runs:
        exp = f"Kundur two-area, Case {r.case}"
        inter_t, intra_t = THESIS_KUNDUR[r.case]
        eq = r.equilibrium
        if r.locked:
            note = f"equilibrium solver: {eq.delta[2]:.4f} / {eq.delta[1]:.4f} rad" if eq else "solver found none"
            fitted = f"; {KAPPA_2}" if r.gain == 2.0 else ""
            rows.append(Row(exp, "inter-area δ3 − δ1", inter_t, round(r.inter, 4), r.reading, "rad", note + fitted))
            rows.append(Row(exp, "intra-area δ2 − δ1", intra_t, round(r.intra, 4), r.reading, "rad",
                            f"δ4 − δ3 = {r.intra2:.4f} rad{fitted}"))
        else:
            if r.demand > r.capacity:
                why = (f"no locked state: |Σ_area1(ω_i − αΩ)| = {r.demand:.3f} > Σ inter-area |W| = "
                       f"{r.capacity:.3f}; area 2 slips at {r.slip:.2f} rad/s; equilibrium solver: "
                       f"{'none found' if eq is None else 'found one (?)'}")
            else:  # a lock exists, this run did not reach it (in real time: the neighbour values the network gave)
                why = (f"not locked by the end: area 2 still slips at {r.slip:.3f} rad/s although a locked state "
                       f"exists (demand {r.demand:.3f} ≤ capacity {r.capacity:.3f}"
                       + (f", solver: {eq.delta[2]:.4f} rad)" if eq is not None else ")"))
            rows.append(Row(exp, "inter-area δ3 − δ1", inter_t, None, r.reading, "rad", why))
            rows.append(Row(exp, "intra-area δ2 − δ1", intra_t, None, r.reading, "rad",
                            f"areas drift apart; time-mean δ2 − δ1 = {r.intra:.4f} rad"))
        rows.append(Row(exp, "tie-line demand |Σ_area1(ω_i − αΩ)|", None, round(r.demand, 4), r.reading, "rad/s²",
                        f"capacity Σ inter-area |W| = {r.capacity:.4f}; lock needs demand ≤ capacity"))
    return rows


def _cluster_rows(three: ch4_systems.ClusterRun, pi: ch4_systems.ClusterRun, tw: ch4_systems.ClusterRun,
                  n: int) -> list[Row]:
    r3 = three.final_r()
    seps = [three.separation(a, b) for a, b in ((0, 1), (0, 2), (1, 2))]
    return [
        Row("three-area six-machine", "min per-area R", "clusters per area", round(float(r3.min()), 4),
            "literal κ = 1, our data", "", "the thesis gives no data; ours in generator_systems.three_area"),
        Row("three-area six-machine", "inter-cluster separations", "clusters (PSAT heat map)",
            " / ".join(f"{s:.3f}" for s in seps), "literal κ = 1, our data", "rad", "2π/3 = 2.094"),
        Row(f"N = {n} π-state", "min per-area R", None, round(float(pi.final_r().min()), 4), "our parameters", "",
            f"global R = {pi.r_global[-50:].mean():.4f}"),
        Row(f"N = {n} π-state", "cluster separation |ψ2 − ψ1|", round(np.pi, 4), round(pi.separation(0, 1), 4),
            "our parameters", "rad", "thesis: clusters π apart"),
        Row(f"N = {n} travelling wave", "cluster separation |ψ2 − ψ1|", "< π", round(tw.separation(0, 1), 4),
            "area 2 ω shifted by 0.35 rad/s", "rad", f"min per-area R = {tw.final_r().min():.4f}"),
    ]


def _bifurcation_rows(r1: ch4_bifurcation.Sweep, r2: dict[str, ch4_bifurcation.Sweep],
                      chim: ch4_bifurcation.Chimera) -> list[Row]:
    def stable_inter(i: int) -> str:
        st = [e for e in r1.equilibria[i] if e.stable]
        return " / ".join(f"{abs(float(np.angle(np.exp(1j * (e.delta[2] - e.delta[0]))))):.3f}" for e in st) or "none"

    exp = "bifurcation r1 (4.22)"
    read = "homogeneous ω = mean Table 4.2 Case 1"
    rows = [
        Row(exp, "behaviour over r1 ∈ [−1, 1]", "period doubling |r1| ≤ 0.5, chaos beyond",
            f"every run settles (max final wobble {r1.wobble.max():.2e} rad)", read, "",
            "damped, symmetric W: an energy function decreases, so no chaos is possible"),
        Row(exp, "stable |δ3 − δ1| at r1 = −1", None, stable_inter(0), read, "rad", "in-phase for r1 < 0"),
        Row(exp, "stable |δ3 − δ1| at r1 = +1", None, stable_inter(len(r1.values) - 1), read, "rad",
            "π-state for r1 > 0; at r1 = 0 the areas decouple (neutral)"),
    ]
    fixed_break = None
    for reading, sw in r2.items():
        s = ch4_bifurcation.summary_r2(sw)
        read = "ω_1..3 = 7 rad/s" if reading == "homogeneous" else "ω_1..3 from Table 4.2 Case 1"
        exp = f"bifurcation r2 = ω_4 (4.23), {reading}"
        lock = f"{s['locked_min']:.1f}–{s['locked_max']:.1f}" if s["locked_min"] is not None else None
        if reading == "homogeneous":
            fixed_break = s["area2_break"]
        rows += [
            Row(exp, "r2 where all four machines lock", 7.0, lock, read, "rad/s",
                "" if lock else "no r2 in [5, 12] locks: ω_4 stays far below ω_3"),
            Row(exp, "r2 where area 2 loses synchrony", 10.0, None if s["area2_never"] else s["area2_break"], read,
                "rad/s", "area 2 is never synchronized in [5, 12]" if s["area2_never"] else
                "fixed start: δ4 − δ3 slips; area 1 " + ("stays locked" if s["area1_always"] else "breaks too")),
            Row(exp, "r2 where area 2 slips against area 1 (whole)", None, s["inter_break"], read, "rad/s",
                "tie-line budget (r2 − 7)/2 = Σ inter k = 0.717 at r2 = 8.43" if reading == "homogeneous" else ""),
            Row(exp, "largest r2 with a locked equilibrium", None, s["equilibrium_max"], read, "rad/s",
                "continuation in r2 from the π-state"),
        ]
    ramp = f"ω_4 ramp 7 → 12 rad/s over {chim.t[-1]:.0f} s"
    rows += [
        Row("chimera (Figure 4.9)", "time area 2 loses synchrony", 250.0, chim.t_break, ramp, "s",
            "first full slip of δ4 − δ3; depends on the ramp we chose, its ω_4 does not"),
        Row("chimera (Figure 4.9)", "ω_4 when area 2 loses synchrony", 10.0,
            None if chim.omega4_break is None else round(chim.omega4_break, 3), "homogeneous, up-ramp", "rad/s",
            f"the fixed-start sweep breaks at {fixed_break}: inertia makes the break hysteretic"),
        Row("chimera (Figure 4.9)", "ω_4 when area 2 slips against area 1", None,
            None if chim.omega4_inter is None else round(chim.omega4_inter, 3), "homogeneous, up-ramp", "rad/s",
            f"t = {chim.t_inter} s"),
        Row("chimera (Figure 4.9)", "min R of area 1 after start-up", "stays synchronized", round(chim.r1_min, 5),
            "homogeneous, up-ramp", "", ""),
    ]
    signs = ch4_bifurcation.eigen_signs()
    for name, thesis in (("anti-phase (π)", "< 0"), ("in-phase (0)", "> 0"), ("incoherent (π/2)", "= 0")):
        rows.append(Row("eigenvalue signs (4.24)", f"λ at {name}", thesis, round(signs["contrarian"][name], 6),
                        "contrarian pair σ = −1, k = 1", "1/s²", f"conformist pair: {signs['conformist'][name]:.3g}",
                        runner="closed-form"))
    return rows


def _andes_rows(v: dict, fine: dict | None) -> list[Row]:
    exp = "ANDES validation (kundur GENCLS)"
    eb, ea = v["error_exact_deg"]
    ab, aa = v["error_agents_deg"]
    lb, la = v["error_lossless_deg"]
    k1 = np.array(KUNDUR_K[1])
    thesis_ratio = float((k1[0, 1] + k1[2, 3]) / 2 / k1[:2, 2:].mean())
    target = "issue target < 0.01 (ANDES tstep 2 ms, tol 1e-9)"
    rows = [
        Row(exp, "max |Δ(δ_i − δ_1)| before the trip", None, float(f"{eb:.3g}"), "lossy, DOP853", "deg", target),
        Row(exp, "max |Δ(δ_i − δ_1)| after the trip", None, float(f"{ea:.3g}"), "lossy, DOP853", "deg", target),
        Row(exp, "max |Δ(δ_i − δ_1)| after the trip, ours tripped at 2 s + 50 µs", None,
            float(f"{v['error_event_deg'][1]:.3g}"), "lossy, DOP853", "deg",
            "ANDES's trapezoid step over its 0.1 ms event step acts as a trip at its midpoint"),
        *([Row(exp, "max |Δ(δ_i − δ_1)| after the trip, ANDES tstep 1 ms", None,
               float(f"{fine['error_exact_deg'][1]:.3g}"), "lossy, DOP853", "deg",
               f"{ea / fine['error_exact_deg'][1]:.2f}× smaller than at 2 ms; tripped at 2 s + 50 µs: "
               f"{fine['error_event_deg'][1]:.2g} ({v['error_event_deg'][1] / fine['error_event_deg'][1]:.1f}× "
               "smaller): the step error shrinks, the event-step part does not")]
          if fine else []),
        Row(exp, "max |Δ(δ_i − δ_1)| after the trip, agents' step", None, float(f"{max(ab, aa):.3g}"),
            "lossy, RK4 + first-order hold, dt = 2 ms", "deg", ""),
        Row(exp, "max |Δ(δ_i − δ_1)| after the trip", None, float(f"{max(lb, la):.3g}"), "lossless (thesis)",
            "deg", "what dropping the transfer conductances costs"),
    ]
    for name, a, o in zip(("inter-area", "local 1", "local 2"), v["andes_hz"], v["ours_hz"], strict=True):
        rows.append(Row(exp, f"{name} mode", None, round(float(o), 6), "lossy", "Hz",
                        f"ANDES ss.EIG {a:.6f} Hz, relative difference {abs(o - a) / a:.1e}"))
    rows.append(Row(exp, "inter-area mode", None, round(float(v["lossless_hz"][0]), 4), "lossless (thesis)", "Hz",
                    f"ANDES {v['andes_hz'][0]:.4f} Hz"))
    rows.append(Row(exp, "intra/inter coupling ratio", round(thesis_ratio, 2), round(v["k_ratio"], 2),
                    "K (4.19) vs k_ij = E_iE_j|Y_ij| of the case", "", "same block structure"))
    return rows


def _andes_table(v: dict, path: Path) -> None:
    lines = ["| quantity | ANDES | ours (lossy) | ours (lossless) |", "| --- | --- | --- | --- |"]
    for name, a, o, lo in zip(("inter-area mode [Hz]", "local mode 1 [Hz]", "local mode 2 [Hz]"), v["andes_hz"],
                              v["ours_hz"], v["lossless_hz"], strict=True):
        lines.append(f"| {name} | {a:.6f} | {o:.6f} | {lo:.6f} |")
    eb, ea = v["error_exact_deg"]
    lb, la = v["error_lossless_deg"]
    lines.append(f"| max angle-difference error before / after trip [deg] | — | {eb:.2e} / {ea:.2e} | "
                 f"{lb:.2f} / {la:.2f} |")
    lines.append(f"| intra/inter coupling ratio | — | {v['k_ratio']:.2f} | (thesis K 4.19: 10.95) |")
    path.write_text("\n".join(lines) + "\n")


def _kundur(out: Path, quick: bool, mode: str) -> list[Row]:
    """Figure 4.3's four runs through the launcher in ``mode`` (metrics from their recordings); in a process mode
    each beside its engine run."""
    dur = 30.0 if quick else 60.0
    got = ch4_kundur.kundur_runs(dur, mode, out / "runs")
    runs = ch4_kundur.measured(got)
    ch4_figures.fig_4_3([r for r in runs if r.gain == 1.0], out / "fig4_3_literal.png")
    ch4_figures.fig_4_3([r for r in runs if r.gain == 2.0], out / "fig4_3_gain2.png")
    rows = with_runner(_kundur_rows(runs), mode)  # type: ignore[arg-type]
    if mode == "engine":
        return rows
    diffs = [engine_difference(run) for run in got]
    rows.append(beside_engine("Kundur two-area, Cases 1 and 2", mode, "δ, δ̇",  # type: ignore[arg-type]
                              max(d for d, _ in diffs), "rad, rad/s",
                              f"4 runs of 4 agent processes over Zenoh, {sum(k for _, k in diffs)} steps in all"))
    if mode == "realtime":
        lock = ch4_kundur.measured(ch4_kundur.kundur_runs(dur, "lockstep", out / "runs"))
        rows += [dataclasses.replace(r, experiment=r.experiment + " (lockstep)")
                 for r in with_runner(_kundur_rows(lock), "lockstep")]
    return rows


def _systems(out: Path, quick: bool) -> list[Row]:
    n = 500
    three = ch4_systems.three_area_run(duration=40.0 if quick else 80.0)
    pi = ch4_systems.population_run(n, 0.0, duration=20.0 if quick else 60.0)
    tw = ch4_systems.population_run(n, 0.35, duration=20.0 if quick else 60.0)
    ch4_figures.fig_clusters(three, out / "fig4_4_three_area.png", "three areas (circle plot)")
    ch4_figures.fig_clusters(pi, out / "fig4_5_pi_state.png", f"π-state, N = {n}")
    ch4_figures.fig_clusters(tw, out / "fig4_6_travelling_wave.png", f"travelling wave, N = {n}")
    return _cluster_rows(three, pi, tw, n)


def _bifurcations(out: Path, quick: bool) -> list[Row]:
    r1 = ch4_bifurcation.r1_sweep(np.linspace(-1, 1, 11 if quick else 41), duration=60.0 if quick else 150.0)
    r2 = {reading: ch4_bifurcation.r2_sweep(np.linspace(5, 12, 15 if quick else 36), reading,
                                            duration=80.0 if quick else 150.0)
          for reading in ("homogeneous", "literal")}
    chim = ch4_bifurcation.chimera(duration=400.0, dt=0.02 if quick else 0.01)
    ch4_figures.fig_4_8(r1, list(r2.values()), out / "fig4_8_bifurcation.png")
    ch4_figures.fig_4_9(chim, out / "fig4_9_chimera.png")
    return _bifurcation_rows(r1, r2, chim)


def _andes(out: Path, quick: bool) -> list[Row]:
    v = ch4_andes.validate(None, tf=5.0 if quick else 20.0)
    fine = None if quick else ch4_andes.validate(None, tf=20.0, tstep=1e-3)
    ch4_figures.fig_andes(v, out / "andes_validation.png")
    _andes_table(v, out / "andes_validation.md")
    (out / "andes_validation.json").write_text(json.dumps({
        "andes_hz": list(map(float, v["andes_hz"])), "ours_hz": list(map(float, v["ours_hz"])),
        "lossless_hz": list(map(float, v["lossless_hz"])), "error_exact_deg": v["error_exact_deg"],
        "error_agents_deg": v["error_agents_deg"], "error_lossless_deg": v["error_lossless_deg"],
        "error_event_deg": v["error_event_deg"],
        "k_ratio": v["k_ratio"], "andes_seconds": v["run"].seconds, "tf": float(v["t"][-1]),
    }, indent=2))
    return _andes_rows(v, fine)


def experiments(out: Path, quick: bool, runner: str = "engine") -> list[Step]:
    """Kundur's cases in the chosen runner; the rest (numpy-direct, ANDES) only beside the engine, since no
    process runner runs them."""
    out.mkdir(parents=True, exist_ok=True)
    kundur = Step("Kundur two-area (Figure 4.3)", lambda: _kundur(out, quick, runner), runner)  # type: ignore[arg-type]
    if runner != "engine":
        return [kundur]
    return [kundur,
            Step("three areas and N = 500 populations (Figures 4.4–4.6)", lambda: _systems(out, quick),
                 "numpy-direct"),
            Step("bifurcations and chimera (Figures 4.8–4.9, (4.24))", lambda: _bifurcations(out, quick),
                 "numpy-direct"),
            Step("ANDES validation", lambda: _andes(out, quick), "andes")]


def reproduce(out: Path, quick: bool, runner: str = "engine") -> list[Row]:
    return [r for step in experiments(out, quick, runner) for r in step.rows()]
