"""PNG figures of the ch. 3 reproduction (like thesis Figures 3.1–3.27), drawn with matplotlib's Agg backend.

Each function writes one file and returns its path; none of them computes a result.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

Series = Mapping[str, tuple[np.ndarray, np.ndarray]]  # label → (x, y)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def lines(path: Path, panels: Sequence[tuple[str, str, Series]], title: str, xlabel: str = "t (h)",
          step: bool = False) -> Path:
    """Stacked panels sharing x; each panel is (y label, panel title, series)."""
    plt = _plt()
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.6 * len(panels)), sharex=True, squeeze=False)
    for ax, (ylabel, sub, series) in zip(axes[:, 0], panels, strict=True):
        for label, (x, y) in series.items():
            (ax.step(x, y, where="post", label=label, lw=1) if step else ax.plot(x, y, label=label, lw=1))
        ax.set_ylabel(ylabel)
        ax.set_title(sub, fontsize=9)
        if len(series) > 1:
            ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel(xlabel)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def circles(path: Path, cases: Mapping[str, np.ndarray], title: str) -> Path:
    """Phases on the unit circle, one panel per case (Figures 3.7a / 3.8a)."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(cases), figsize=(3.2 * len(cases), 3.4), squeeze=False)
    ring = np.linspace(0, 2 * np.pi, 200)
    for ax, (label, phi) in zip(axes[0], cases.items(), strict=True):
        ax.plot(np.cos(ring), np.sin(ring), color="0.7", lw=1)
        ax.scatter(np.cos(phi), np.sin(phi), s=40, zorder=3)
        for i, p in enumerate(phi[:12]):
            ax.annotate(str(i + 1), (1.12 * np.cos(p), 1.12 * np.sin(p)), fontsize=7, ha="center", va="center")
        ax.set_aspect("equal")
        ax.set_xlim(-1.3, 1.3)
        ax.set_ylim(-1.3, 1.3)
        ax.set_title(label, fontsize=8)
        ax.axis("off")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def spectra(path: Path, series: Series, title: str, fmax: float) -> Path:
    """|FFT| against frequency (Figures 3.9, 3.10, 3.14)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for label, (f, mag) in series.items():
        keep = f <= fmax
        ax.plot(f[keep], mag[keep], label=label, lw=1)
    ax.set_xlabel("frequency (1/h)")
    ax.set_ylabel("|S(f)|")
    ax.legend(fontsize=7)
    return _save_panel(plt, fig, ax, title, path)


def xy(path: Path, series: Series, title: str, xlabel: str, ylabel: str, marker: str = "") -> Path:
    """One panel of y against x (the DelayC map of Figure 3.12, phase portraits of Figures 3.1b / 3.18)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for label, (x, y) in series.items():
        ax.plot(x, y, marker or "-", label=label, lw=1, ms=2)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if len(series) > 1:
        ax.legend(fontsize=7)
    return _save_panel(plt, fig, ax, title, path)


def _save_panel(plt, fig, ax, title: str, path: Path) -> Path:
    """The common finish of a one-panel figure: grid, title, tight layout, PNG, close."""
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
