"""Thesis §3.5.4 on the board: the LED run of Figures 3.24–3.26 by the real firmware in simavr, through
``gridswarm hardware-figures`` (the hardware layer is not the coordinator's to import), beside the thesis's words."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from gridswarm.coordinator.launch.children import gridswarm_command
from gridswarm.coordinator.thesis.rows import Row
from gridswarm.errors import GridswarmError

EXPERIMENT = "§3.5.4 hardware (4 LEDs), firmware in simavr (Figures 3.24–3.26)"


def simavr_rows(out: Path) -> list[Row]:
    """Run the firmware's 18 s timeline, draw its figures into ``out`` and read the three phases off its pins."""
    proc = subprocess.run(gridswarm_command("hardware-figures", "--out", str(out)), capture_output=True, text=True,
                          timeout=300, check=False)
    if proc.returncode != 0:
        raise GridswarmError(f"gridswarm hardware-figures failed ({proc.returncode}): "
                             f"{(proc.stderr or proc.stdout).strip().splitlines()[-1:]}")
    phases = json.loads((out / "hardware.json").read_text())["phases"]
    rnd, sync, desync = phases["random"], phases["synchronized"], phases["desynchronized"]
    leads = " / ".join(f"{x:.3f}" for x in desync["leads_rad"])
    return [
        Row(EXPERIMENT, "random period 0–6.25 s: spread of LED frequencies", "random", rnd["frequency_spread_pct"],
            "(max − min) / mean of the pins' frequencies", "%", f"{rnd['frequency_hz']} Hz"),
        Row(EXPERIMENT, "synchronized 6.25–12 s: spread of LED frequencies", "settle at their mean frequency",
            sync["frequency_spread_pct"], "8.5–12 s (settled)", "%",
            f"leads over LED 1 {sync['leads_rad']} rad (≡ 0): no phase difference, as the thesis says"),
        Row(EXPERIMENT, "de-synchronized after 12 s: phase leads of LEDs 2–4 over LED 1", "α = π/2", leads,
            "12.5–18 s", "rad", "π/2, π, 3π/2 = 1.571 / 3.142 / 4.712"),
        Row(EXPERIMENT, "most LEDs ON at once: synchronized → de-synchronized", "output minimized",
            f"{sync['max_on']} → {desync['max_on']}", "pin levels, 20 001 samples per phase", "LEDs",
            f"mean ON {sync['mean_on']:.2f} → {desync['mean_on']:.2f}: the peak drops, the mean (the duty) stays"),
    ]
