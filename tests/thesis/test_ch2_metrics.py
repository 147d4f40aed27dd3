"""Ch. 2 metrics on known signals, and the shape of the reproduction's table (every thesis cell, both readings)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from gridswarm.agents.inverter.metrics import Trace, Window, metrics, net_gain, settling_time
from gridswarm.coordinator.thesis.ch2.experiments import EXPERIMENTS, METRICS, table_rows

pytestmark = pytest.mark.timeout(30)


def test_settling_time_is_the_last_exit_from_the_band() -> None:
    t = np.arange(0.0, 10.0, 0.1)
    err = np.exp(-(t - 2.0)) * (t >= 2.0)  # a step at 2 s decaying with time constant 1 s
    err[np.isclose(t, 6.0)] = 0.5  # one late excursion outside the band
    assert settling_time(t, err, 0.05, 2.0, 10.0) == pytest.approx(4.1)  # the sample after 6.0 s
    assert settling_time(t, err, 0.55, 2.0, 10.0) == pytest.approx(0.6)  # e^{−0.6} = 0.549; the blip is inside
    assert settling_time(t, err, 2.0, 2.0, 10.0) == 0.0  # never outside
    assert settling_time(t, np.ones_like(t), 0.5, 2.0, 10.0) is None  # still outside when the window closes


def test_net_gain_follows_2_29() -> None:
    assert net_gain(30.0, 20.0) == pytest.approx(33.333, rel=1e-4)
    assert net_gain(3.0, 0.0) == 100.0
    assert net_gain(0.0, 0.0) is None and net_gain(None, 1.0) is None


def test_metrics_of_a_synthetic_restoration() -> None:
    """Two inverters whose frequency and Ω gap decay with 2 s and 1 s time constants after a step at 5 s."""
    t = np.arange(0.0, 40.0, 0.02)
    after = np.clip(t - 5.0, 0.0, None)
    decay = np.where(t >= 5.0, np.exp(-after / 2.0), 0.0)
    m = np.array([2.5, 5.0])
    scale = 0.34 / np.sum(1 / m)
    omega = -scale * np.stack([decay, decay], axis=1)
    gap = scale * np.where(t >= 5.0, np.exp(-after), 0.0)
    omega_sec = np.stack([1.0 + gap, np.ones_like(t)], axis=1)
    power = np.stack([(omega_sec[:, 0] - omega[:, 0]) / m[0], (omega_sec[:, 1] - omega[:, 1]) / m[1]], axis=1)
    tr = Trace(("inverter/1", "inverter/2"), t, omega, power, np.zeros_like(omega), omega_sec,
               np.ones((len(t), 2, 2)))
    got = metrics(tr, m, Window(5.0, 40.0, 0.34))
    assert got["frequency_s"] == pytest.approx(2.0 * np.log(1 / 0.02), abs=0.03)
    assert got["consensus_s"] == pytest.approx(np.log(1 / 0.02), abs=0.03)
    # sharing: m_1 P_1 / (m_2 P_2) − 1 = gap / (1 − ω) = s e^{−τ} / (1 + s e^{−τ/2}), s the step's scale
    expected = brentq(lambda tau: scale * np.exp(-tau) / (1 + scale * np.exp(-tau / 2)) - 0.01, 0.0, 20.0)
    assert got["sharing_s"] == pytest.approx(expected, abs=0.03)


def test_the_table_has_every_thesis_cell_under_both_readings() -> None:
    fake = {v: {"frequency_s": 10.0, "consensus_s": 5.0, "sharing_s": None, "effort": 1.0}
            for v in ("dapi", "radapi/literal", "radapi/fair")}
    rows = [r for exp in EXPERIMENTS for r in table_rows(exp, fake) if r.thesis is not None]
    assert len(rows) == 4 * len(METRICS) * 3 * 2  # tables × metrics × (RADAPI, DAPI, gain) × readings
    assert {r.experiment for r in rows} == {"Table 2.1", "Table 2.2", "Table 2.3", "Table 2.4"}
    thesis_21 = {(r.quantity.split(":")[-1].strip(), r.thesis) for r in rows if r.experiment == "Table 2.1"}
    assert thesis_21 == {("RADAPI", 20.0), ("DAPI", 30.0), ("Net Gain (2.29)", 33.0)}
    gains = [r for r in rows if "Net Gain" in r.quantity]
    assert all(r.ours is None for r in gains if "metric 3" in r.quantity)  # a side never settled: no gain
    assert all(r.ours == 0.0 for r in gains if "metric 1" in r.quantity)
