"""Figures like the thesis's 2.5–2.7, drawn from recordings (matplotlib, Agg backend, PNG).

Every panel row shows the four things the thesis plots per case: output frequencies, secondary inputs Ω_i, power
sharing P_1/P_2 against m_2/m_1, and the coupling gain c_12. Solid lines are inverter 1, dashed inverter 2.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never a display
import matplotlib.pyplot as plt
import numpy as np

from gridswarm.agents.inverter.metrics import Trace

COLOURS = {"dapi": "tab:blue", "radapi/literal": "tab:red", "radapi/fair": "tab:green", "capi": "tab:purple",
           "none": "tab:gray"}


def _colour(label: str, i: int) -> str:
    for key, colour in COLOURS.items():
        if label.startswith(key):
            return colour
    return f"C{i % 10}"


def load_profile(t: np.ndarray, initial: float, steps: Sequence[tuple[float, float]]) -> np.ndarray:
    """P_L(t) from the initial load and the timeline's (t, P_L) entries."""
    out = np.full(t.shape, initial)
    for when, value in sorted(steps):
        out[t >= when] = value
    return out


def panel_row(axes: Sequence[plt.Axes], traces: Mapping[str, Trace], m: np.ndarray, letters: str,
              title: str, xlim: tuple[float, float] | None = None) -> None:
    """Frequency, Ω, sharing and c_12 of several runs on four axes."""
    for i, (label, tr) in enumerate(traces.items()):
        colour = _colour(label, i)
        for j, style in zip(range(tr.omega.shape[1]), ("-", "--", ":", "-."), strict=False):
            name = label if j == 0 else None
            axes[0].plot(tr.t, tr.omega[:, j] / (2 * math.pi) * 1e3, style, color=colour, lw=1, label=name)
            axes[1].plot(tr.t, tr.omega_sec[:, j], style, color=colour, lw=1, label=name)
        with np.errstate(divide="ignore", invalid="ignore"):
            axes[2].plot(tr.t, tr.power[:, 0] / tr.power[:, 1], color=colour, lw=1, label=label)
        axes[3].plot(tr.t, tr.gains[:, 0, 1], color=colour, lw=1, label=label)
    axes[2].axhline(m[1] / m[0], color="k", lw=0.6, ls=":")
    labels = ("f_i − f_0 (mHz)", "Ω_i (rad/s)", "P_1 / P_2", "c_12")
    for ax, letter, ylabel in zip(axes, letters, labels, strict=True):
        ax.set_title(f"({letter}) {title}", fontsize=9)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.set_xlabel("t (s)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        if xlim:
            ax.set_xlim(*xlim)
    ratio = m[1] / m[0]
    axes[2].set_ylim(ratio * 0.9, ratio * 1.1)
    axes[0].legend(fontsize=6, loc="lower right")


def figure_2_5(path: Path, traces: Mapping[str, Trace], load: np.ndarray) -> None:
    """(a) the switching load, (b) output frequencies with RADAPI and DAPI."""
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    first = next(iter(traces.values()))
    a.step(first.t, load, where="post", color="k")
    a.set_ylabel("P_load (pu)")
    a.set_title("(a) load variations", fontsize=9)
    for i, (label, tr) in enumerate(traces.items()):
        for j, style in zip(range(tr.omega.shape[1]), ("-", "--"), strict=False):
            b.plot(tr.t, tr.omega[:, j] / (2 * math.pi) * 1e3, style, color=_colour(label, i), lw=1,
                   label=f"{label}, inverter {j + 1}")
    b.set_ylabel("f_i − f_0 (mHz)")
    b.set_xlabel("t (s)")
    b.set_title("(b) frequency outputs of the inverters with RADAPI and DAPI", fontsize=9)
    b.legend(fontsize=6)
    for ax in (a, b):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def figure_rows(path: Path, rows: Sequence[tuple[str, Mapping[str, Trace], tuple[float, float] | None]],
                m: np.ndarray) -> None:
    """Rows of four panels (Figures 2.6 and 2.7): (title, runs, x-limits) per row, lettered a, b, c, …"""
    fig, axes = plt.subplots(len(rows), 4, figsize=(14, 3.2 * len(rows)), squeeze=False)
    letters = "abcdefghijklmnop"
    for r, (title, traces, xlim) in enumerate(rows):
        panel_row(axes[r], traces, m, letters[4 * r : 4 * r + 4], title, xlim)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
