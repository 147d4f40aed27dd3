"""PNG figures of the ch. 4 reproduction, laid out like thesis Figures 4.3–4.9 (matplotlib, Agg backend).

Each function takes the result objects of the ``ch4_*`` experiment modules and writes one file; none of them
computes a number that appears in ``ch4.json``.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from gridswarm.agents.generator.model import wrap
from gridswarm.coordinator.thesis.ch4.bifurcation import Chimera, Sweep
from gridswarm.coordinator.thesis.ch4.kundur import KundurRun, mode_shapes
from gridswarm.coordinator.thesis.ch4.systems import ClusterRun

COLORS = ("tab:blue", "tab:cyan", "tab:red", "tab:orange", "tab:green", "tab:olive")
AREA_COLORS = ("tab:blue", "tab:red", "tab:green")


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _circle(ax: plt.Axes, angles: np.ndarray, areas: np.ndarray, title: str) -> None:
    th = np.linspace(0, 2 * np.pi, 200)
    ax.plot(np.cos(th), np.sin(th), color="0.8", lw=1)
    labels = list(np.unique(areas))
    for i, (a, ar) in enumerate(zip(angles, areas, strict=True)):
        ax.plot([0, np.cos(a)], [0, np.sin(a)], color="0.85", lw=0.6)
        ax.scatter(np.cos(a), np.sin(a), s=60, color=AREA_COLORS[labels.index(ar) % 3], zorder=3,
                   label=f"area {ar}" if i == list(areas).index(ar) else None)
    ax.set_aspect("equal")
    ax.set_xlim(-1.2, 1.2)
    ax.set_ylim(-1.2, 1.2)
    ax.set_title(title)
    ax.legend(loc="lower right", fontsize=7)


def _continuous(diff: np.ndarray) -> np.ndarray:
    """A phase difference unwrapped in time and shifted by whole turns so that it ends in (−π, π]."""
    d = np.unwrap(diff)
    return d - (d[-1] - wrap(d[-1]))


def fig_4_3(runs: list[KundurRun], path: Path) -> Path:
    """Per case (rows): (a) compass plot of the normalized inter-area mode, (b) circle plot of δ_i − δ_1,
    (c) time series of the phase differences."""
    fig = plt.figure(figsize=(13, 4 * len(runs)))
    for row, run in enumerate(runs):
        ax = fig.add_subplot(len(runs), 3, 3 * row + 1, projection="polar")
        if run.equilibrium is not None:
            freqs, shapes = mode_shapes(run)
            for i, c in enumerate(shapes[0]):  # coherent machines overlap: thinner arrows on top
                ax.annotate("", xy=(np.angle(c), abs(c)), xytext=(0, 0),
                            arrowprops={"arrowstyle": "->", "color": COLORS[i], "lw": 5 - 1.8 * (i % 2)})
                ax.plot([], [], color=COLORS[i], label=f"G{i + 1}")
            ax.set_title(f"Case {run.case}: inter-area mode {freqs[0]:.3f} Hz", fontsize=9)
            ax.set_rmax(1.05)
            ax.legend(loc="lower left", fontsize=7, bbox_to_anchor=(-0.25, -0.15))
        else:
            ax.set_title(f"Case {run.case}: no locked state to linearize", fontsize=9)
        final = run.delta[-1] - run.delta[-1, 0]
        _circle(fig.add_subplot(len(runs), 3, 3 * row + 2), final, np.array([1, 1, 2, 2]),
                f"Case {run.case}, {run.reading}")
        ax = fig.add_subplot(len(runs), 3, 3 * row + 3)
        for i, (a, b) in enumerate(((1, 0), (2, 0), (3, 2))):
            ax.plot(run.t, _continuous(run.delta[:, a] - run.delta[:, b]), color=COLORS[i + 1], lw=1,
                    label=f"δ{a + 1} − δ{b + 1}")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("rad")
        ax.set_title(f"inter {run.inter:.3f} rad, intra {run.intra:.3f} rad" if run.locked else
                     f"drifting: slip {run.slip:.2f} rad/s", fontsize=9)
        ax.legend(fontsize=7)
    return _save(fig, path)


def fig_clusters(run: ClusterRun, path: Path, title: str) -> Path:
    """Figures 4.4–4.6: phase PDF (or circle plot for few machines) and order parameters over time."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    ref = np.angle(np.exp(1j * run.delta[-1][run.areas == run.areas[0]]).mean())
    rel = np.mod(run.delta[-1] - ref + np.pi / 2, 2 * np.pi) - np.pi / 2  # in [−π/2, 3π/2): π stays whole
    labels = list(np.unique(run.areas))
    if len(rel) > 12:
        for a in labels:
            axes[0].hist(rel[run.areas == a], bins=np.linspace(-np.pi / 2, 1.5 * np.pi, 73), density=True, alpha=0.7,
                         color=AREA_COLORS[labels.index(a) % 3], label=f"area {a}")
        axes[0].set_xlabel("δ − ψ_1 [rad]")
        axes[0].set_ylabel("PDF")
        axes[0].legend()
        axes[0].set_title(title)
    else:
        _circle(axes[0], rel, run.areas, title)
    for i, a in enumerate(labels):
        axes[1].plot(run.t, run.r_area[:, i], color=AREA_COLORS[i % 3], label=f"R area {a}")
    axes[1].plot(run.t, run.r_global, color="k", lw=1, label="R global")
    axes[1].set_xlabel("t [s]")
    axes[1].set_ylim(-0.02, 1.05)
    axes[1].legend(fontsize=8)
    return _save(fig, path)


def fig_4_8(r1: Sweep, r2: list[Sweep], path: Path) -> Path:
    """(a) equilibria over r1 (filled: stable) with the simulated order parameters; (b) the same over r2."""
    fig, axes = plt.subplots(1, 1 + len(r2), figsize=(6 * (1 + len(r2)), 4.5))
    for ax, sw in zip(axes, [r1, *r2], strict=True):
        for v, eqs in zip(sw.values, sw.equilibria, strict=True):
            for e in eqs:
                y = float(wrap(e.delta[2] - e.delta[0]))
                ax.scatter(v, y, s=18, facecolors="k" if e.stable else "none", edgecolors="k")
        ax.set_xlabel(sw.name.split("_")[0])
        ax.set_ylabel("equilibrium δ3 − δ1 [rad] (filled: stable)")
        tw = ax.twinx()
        tw.plot(sw.values, sw.r_area[:, 0], color="tab:blue", label="R area 1 (simulated)")
        tw.plot(sw.values, sw.r_area[:, 1], color="tab:red", label="R area 2 (simulated)")
        tw.plot(sw.values, sw.r_global, color="0.4", ls="--", label="R global")
        tw.set_ylim(-0.02, 1.05)
        tw.legend(fontsize=7, loc="lower left")
        ax.set_title(sw.name)
    return _save(fig, path)


def fig_4_9(ch: Chimera, path: Path) -> Path:
    """(a) phase differences over time, (b) per-area order parameter with ω_4, (c) polar path of R_a e^{iψ_a}."""
    fig = plt.figure(figsize=(14, 4))
    ax = fig.add_subplot(1, 3, 1)
    ax.plot(ch.t, wrap(ch.delta[:, 1] - ch.delta[:, 0]), lw=0.6, label="δ2 − δ1 (area 1)")
    ax.plot(ch.t, wrap(ch.delta[:, 3] - ch.delta[:, 2]), lw=0.6, label="δ4 − δ3 (area 2)")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 3, 2)
    ax.plot(ch.t, ch.r_area[:, 0], color="tab:blue", label="R area 1")
    ax.plot(ch.t, ch.r_area[:, 1], color="tab:red", lw=0.6, label="R area 2")
    if ch.t_inter is not None:
        ax.axvline(ch.t_inter, color="0.5", ls=":", label=f"area 2 slips vs area 1, t = {ch.t_inter:.0f} s")
    if ch.t_break is not None:
        ax.axvline(ch.t_break, color="k", ls=":", label=f"area 2 falls apart, t = {ch.t_break:.0f} s")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=7, loc="lower left")
    tw = ax.twinx()
    tw.plot(ch.t, ch.omega4, color="0.5", ls="--")
    tw.set_ylabel("ω4 [rad/s]")
    ax = fig.add_subplot(1, 3, 3, projection="polar")
    for i, (a, b) in reversed(list(enumerate(((0, 1), (2, 3))))):  # R_a e^{iψ_a} in area 1's own frame
        z = np.exp(1j * ch.delta[:, [a, b]]).mean(axis=1) * np.exp(-1j * ch.delta[:, 0])
        ax.plot(np.angle(z), np.abs(z), lw=0.3, alpha=0.6, color=AREA_COLORS[i], label=f"area {i + 1}")
    ax.set_title("R_a e^{iψ_a} relative to δ1", fontsize=9)
    ax.legend(fontsize=7, loc="lower left", bbox_to_anchor=(-0.2, -0.15))
    return _save(fig, path)


def fig_andes(result: dict, path: Path) -> Path:
    """ANDES GENCLS vs the importer's model: δ_i − δ_1 over time and the error of each form."""
    t = result["t"]
    rel = {k: result[k] - result[k][:, :1] for k in ("andes_delta", "exact_delta", "lossless_delta")}
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for i in range(1, rel["andes_delta"].shape[1]):
        axes[0].plot(t, np.degrees(rel["andes_delta"][:, i]), color=COLORS[i], lw=2, alpha=0.5,
                     label=f"ANDES δ{i + 1} − δ1")
        axes[0].plot(t, np.degrees(rel["exact_delta"][:, i]), color="k", lw=0.7, ls="--")
        axes[0].plot(t, np.degrees(rel["lossless_delta"][:, i]), color=COLORS[i], lw=0.7, ls=":")
    axes[0].axvline(result["run"].t_trip, color="0.5", ls=":")
    axes[0].set_xlabel("t [s]")
    axes[0].set_ylabel("deg (dashed: ours lossy, dotted: ours lossless)")
    axes[0].legend(fontsize=7)
    for key, label in (("exact_delta", "lossy (Kuramoto–Sakaguchi)"), ("lossless_delta", "lossless (thesis)")):
        err = np.abs(rel[key] - rel["andes_delta"]).max(axis=1)
        axes[1].semilogy(t[1:], np.degrees(err[1:]) + 1e-12, label=label)
    axes[1].set_xlabel("t [s]")
    axes[1].set_ylabel("max |error| [deg]")
    axes[1].legend(fontsize=8)
    return _save(fig, path)
