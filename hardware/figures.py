"""The thesis's LED run (§3.5.4, Figures 3.24–3.26) from the real firmware in simavr: the pin trace of its 18 s
timeline drawn as the thesis's oscilloscope figures, and the numbers read off it.

Figure 3.22 (the circuit) is the wiring of ``hardware/README.md``; Figure 3.23 is a photograph of the bench and
has no analogue. The firmware runs its power-up timeline: random until 6.25 s, synchronized until 12 s,
de-synchronized with α = π/2 after.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gridswarm.hardware.simavr import PinTrace, SimBoard, phase_lead, read_trace

RANDOM, SYNC, DESYNC = (0.3, 6.25), (8.5, 12.0), (12.5, 18.0)  # s: each phase, settled
DURATION = 18.0
THESIS = {
    "3.24": "Oscilloscope output for N = 4 depicting random, synchronized and de-synchronized period of LEDs",
    "3.25": "Transition of LEDs from the random period to synchronized state",
    "3.26": "Transition of LEDs from the synchronized period to de-synchronized state",
}


def _on_count(pins: list[PinTrace], t: np.ndarray) -> np.ndarray:
    return np.sum([p.level_at(t) for p in pins], axis=0)


def measure(pins: list[PinTrace]) -> dict[str, object]:
    """Per phase: the LEDs' frequencies, the phase leads over LED 1, and the most LEDs ON at once."""
    out: dict[str, object] = {}
    for name, (t0, t1) in (("random", RANDOM), ("synchronized", SYNC), ("desynchronized", DESYNC)):
        f = np.array([p.frequency(t0, t1) for p in pins])
        t = np.linspace(t0, t1, 20_001)
        out[name] = {
            "frequency_hz": f.round(4).tolist(),
            "frequency_spread_pct": float(100 * np.ptp(f) / f.mean()),
            "leads_rad": [round(phase_lead(pins[0], p, t0, t1), 3) for p in pins[1:]],
            "max_on": int(_on_count(pins, t).max()),
            "mean_on": float(_on_count(pins, t).mean()),
        }
    return out


def _plot(path: Path, pins: list[PinTrace], t0: float, t1: float, number: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")  # files only
    import matplotlib.pyplot as plt

    t = np.linspace(t0, t1, 8_001)
    fig, (leds, total) = plt.subplots(2, 1, figsize=(9, 5), sharex=True, height_ratios=(3, 1.3))
    for i, p in enumerate(pins):
        leds.plot(t, p.level_at(t) * 0.8 + 1.2 * (len(pins) - 1 - i), lw=1, label=f"LED {i + 1} (D{8 + i})")
    leds.set_yticks([1.2 * (len(pins) - 1 - i) + 0.4 for i in range(len(pins))],
                    [f"LED {i + 1}" for i in range(len(pins))])
    total.step(t, _on_count(pins, t), where="post", color="k", lw=1)
    total.set_ylabel("LEDs ON")
    total.set_ylim(-0.3, len(pins) + 0.3)
    total.set_xlabel("t (s, simulated board time)")
    for ax in (leds, total):
        for switch in (6.25, 12.0):
            if t0 < switch < t1:
                ax.axvline(switch, color="tab:red", ls=":", lw=1)
        ax.grid(alpha=0.3)
    leds.set_title(f"Figure {number} (thesis: {THESIS[number]})\nours: the firmware's pins in simavr; switches at "
                   "6.25 s (synchronize) and 12 s (α = π/2)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def led_run(out: Path) -> dict[str, object]:
    """Run the firmware's 18 s timeline in simavr, draw Figures 3.24–3.26 into ``out`` and return the numbers."""
    out.mkdir(parents=True, exist_ok=True)
    trace = out / "hardware_pins.txt"
    with SimBoard(trace=trace, duration=DURATION, fast=True) as board:
        board.wait(120)
    pins = read_trace(trace)
    figures = [_plot(out / "fig3_24_leds.png", pins, 0.0, DURATION, "3.24"),
               _plot(out / "fig3_25_random_to_sync.png", pins, 4.0, 9.0, "3.25"),
               _plot(out / "fig3_26_sync_to_desync.png", pins, 10.0, 15.0, "3.26")]
    return {"phases": measure(pins), "figures": [str(f) for f in figures], "trace": str(trace)}
