"""Circular statistics: one order parameter for models, reports and the viewer."""

from __future__ import annotations

import numpy as np

from gridswarm.circular import mean_phase, order_parameter


def test_rows_at_once_equal_row_by_row_to_the_last_bit() -> None:
    phi = np.random.default_rng(3).uniform(0, 6, (5, 7))
    assert np.array_equal(order_parameter(phi), [order_parameter(row) for row in phi])
    assert np.array_equal(order_parameter(phi), np.abs(np.exp(1j * phi).mean(axis=-1)))  # the textbook form


def test_synchrony_splay_and_anti_phase_pairs() -> None:
    assert order_parameter(np.full(6, 2.0)) == 1.0
    splay = 2 * np.pi * np.arange(4) / 4
    assert order_parameter(splay) < 1e-15
    pairs = np.array([0.3, 0.3, 0.3 + np.pi, 0.3 + np.pi])
    assert order_parameter(pairs) < 1e-15 and np.isclose(order_parameter(pairs, harmonic=2), 1.0)


def test_the_mean_phase_does_not_jump_at_the_wrap() -> None:
    around_zero = np.array([-0.1, 0.1, 2 * np.pi - 0.05, 0.05])
    assert abs(mean_phase(around_zero)) < 1e-12  # the arithmetic mean would say ≈ 1.55 rad
    assert np.isclose(mean_phase(np.array([np.pi - 0.1, -np.pi + 0.1])) % (2 * np.pi), np.pi)


def test_unheard_angles_are_left_out_and_nothing_heard_is_zero() -> None:
    partial = np.array([[0.5, np.nan, 0.5], [np.nan, np.nan, np.nan]])
    assert np.array_equal(order_parameter(partial), [1.0, 0.0])
    assert np.isclose(mean_phase(partial[0]), 0.5)
