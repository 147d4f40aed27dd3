"""The report's statistics of angles: circular, so a wrap at 2π does not move the mean, and no mean direction at
all for angles spread evenly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gridswarm.coordinator.report.metrics import circular_mean, circular_means, circular_std


def test_the_mean_of_angles_either_side_of_the_wrap_is_the_wrap() -> None:
    angles = np.array([0.1, 2 * math.pi - 0.1])
    assert float(np.mean(angles)) == pytest.approx(math.pi)  # the arithmetic mean points the other way
    mean = circular_mean(angles)
    assert mean is not None and min(mean, 2 * math.pi - mean) == pytest.approx(0.0, abs=1e-12)
    assert circular_std(angles) == pytest.approx(math.sqrt(-2 * math.log(math.cos(0.1))))


def test_evenly_spread_angles_have_no_mean_direction() -> None:
    splay = np.arange(8) * 2 * math.pi / 8
    assert circular_mean(splay) is None and circular_std(splay) is None
    rows = circular_means(np.stack([splay, np.full(8, 1.0)]))
    assert math.isnan(rows[0]) and rows[1] == pytest.approx(1.0)
