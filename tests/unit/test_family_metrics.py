"""Each family's run metrics on small hand-made series, where the right number is known by construction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gridswarm.agents.generator.family import run_metrics as generator_metrics
from gridswarm.agents.inverter.metrics import run_metrics as inverter_metrics
from gridswarm.agents.kuramoto import FAMILY as KURAMOTO
from gridswarm.agents.tcl.metrics import run_metrics as tcl_metrics
from gridswarm.agents.tcl.metrics import run_phases as tcl_phases
from gridswarm.agents.tcl.params import TclSettings
from gridswarm.family import Population
from gridswarm.series import Series, SeriesError

pytestmark = pytest.mark.timeout(30)


def series(t: np.ndarray, values: dict[str, dict[str, np.ndarray]], **refs: np.ndarray) -> Series:
    n = next(iter(next(iter(values.values())).values())).shape[1]
    return Series(tuple(f"a/{i + 1}" for i in range(n)), t, values, refs)


# -- kuramoto ----------------------------------------------------------------------------------------------------
def test_kuramoto_order_parameter_at_the_end_and_over_the_last_tenth() -> None:
    t = np.arange(20) * 0.1
    phase = np.tile([0.0, math.pi / 2, math.pi, 3 * math.pi / 2], (20, 1))  # splay: R = 0
    phase[19] = 1.0  # the last sample in phase: R = 1
    pop = Population(tuple(f"kuramoto/{i}" for i in range(1, 5)), {}, np.zeros(4), {})
    got = KURAMOTO.metrics(series(t, {"state": {"phase": phase}}), pop)
    assert got["R_final"] == pytest.approx(1.0)
    assert got["R_last_tenth"] == pytest.approx(0.5)  # samples 18 (R = 0) and 19 (R = 1)


# -- inverter ----------------------------------------------------------------------------------------------------
M = np.array([2.5, 5.0])  # droop coefficients: the scale of a 0.34 pu step is 0.34 / (1/2.5 + 1/5) rad/s


def inverter_series(load: np.ndarray) -> Series:
    """Two inverters, 0.5 s samples over 10 s: the frequency 0.1 rad/s off from 2 s until 4 s, the sharing off
    until 3 s, both Ω stepping by 0.2 rad/s at 2.5 s, a 0.001 rad/s residue in the last second."""
    t = np.arange(21) * 0.5
    omega = np.where(((t >= 2.0) & (t < 4.0))[:, None], 0.1, 0.0) * np.ones((1, 2))
    omega[t >= 9.5] = 0.001
    power = np.tile(1.0 / M, (21, 1)) * 0.4  # m_i P_i equal: shared as the droops ask
    power[(t >= 2.0) & (t < 3.0), 0] *= 1.5
    omega_sec = np.where((t >= 2.5)[:, None], 0.2, 0.0) * np.ones((1, 2))
    zeros = np.zeros((21, 2))
    return series(t, {"phys": {"omega": omega, "P": power, "theta": zeros},
                      "cyber": {"Omega": omega_sec, "y": omega, "c": np.zeros((21, 2, 2))}}, P_load=load)


def test_inverter_settling_on_the_first_load_step_window() -> None:
    t = np.arange(21) * 0.5
    got = inverter_metrics(inverter_series(np.where(t >= 2.0, 0.67, 0.33)), M, 0.33)
    assert got["frequency_s"] == pytest.approx(2.0)  # inside the band from the 4.0 s sample on
    assert got["sharing_s"] == pytest.approx(1.0)
    assert got["consensus_s"] == 0.0  # both Ω move together
    assert got["effort"] == pytest.approx(0.4)  # Σ_i |ΔΩ_i|
    assert got["frequency_final"] == pytest.approx(0.001)
    assert got["sharing_final"] == pytest.approx(0.0, abs=1e-12)


def test_inverter_window_closes_at_the_next_load_change_and_without_a_step_spans_the_run() -> None:
    t = np.arange(21) * 0.5
    back = inverter_metrics(inverter_series(np.where((t >= 2.0) & (t < 3.5), 0.67, 0.33)), M, 0.33)
    assert math.isnan(back["frequency_s"])  # still outside its band when the window closes at 3.5 s
    flat = inverter_metrics(inverter_series(np.full(21, 0.67)), M, 0.33)
    assert flat["frequency_s"] == pytest.approx(4.0)  # measured from 0 s: the last exit is at 3.5 s
    default = inverter_metrics(inverter_series(np.full(21, np.nan)), M, 0.67)  # no P_load reference at all
    assert default == flat


# -- tcl ---------------------------------------------------------------------------------------------------------
def tcl_settings(**kw: object) -> TclSettings:
    base = {"model": "averaging", "n": 2, "coupling": 0.0, "alpha": 0.0, "fallback_alpha": 0.0, "weight": 0.0,
            "spacing": math.pi, "integrated": False, "track": "peak", "window_s": 2.0}
    return TclSettings(**{**base, **kw})  # type: ignore[arg-type]


TCL_P = {"power": np.ones(2), "eta": np.ones(2), "duty": np.full(2, 0.5), "s0": np.zeros(2)}  # duty ½: s_0 = 0


def test_tcl_anti_phase_pair_draws_its_mean_and_an_in_phase_pair_swings() -> None:
    t = np.arange(20.0)
    on_off = np.arange(20) % 2
    anti = tcl_metrics(series(t, {"state": {"s": np.stack([on_off, 1 - on_off], axis=1).astype(float)}}), TCL_P,
                       tcl_settings())
    assert anti["tracking_rms_pct"] == 0.0 and anti["fluctuation_pct"] == 0.0 and anti["duty"] == 0.5
    same = tcl_metrics(series(t, {"state": {"s": np.stack([on_off, on_off], axis=1).astype(float)}}), TCL_P,
                       tcl_settings())
    # P_agg alternates 0 and 2 kW around the 1 kW mean draw: ±1 kW is 50 % of the 2 kW synchronized peak
    assert same["tracking_rms_pct"] == pytest.approx(50.0) and same["tracking_worst_pct"] == pytest.approx(50.0)
    assert same["fluctuation_pct"] == pytest.approx(100.0)


def test_tcl_demand_is_tracked_once_the_window_has_filled_and_only_while_the_utility_is_online() -> None:
    t = np.arange(20.0)
    on_off = (np.arange(20) % 2).astype(float)
    s = np.stack([on_off, 1 - on_off], axis=1)  # peak over any 2-sample window: 1 kW, half the synchronized 2 kW
    s[12:] = on_off[12:, None]  # in phase from sample 12 on: the windowed peak is 2 kW
    half = np.full(20, 0.5)
    got = tcl_metrics(series(t, {"state": {"s": s}}, demand=half), TCL_P, tcl_settings())
    assert got["tracking_worst_pct"] == pytest.approx(50.0)  # (2 − 1) kW of the 2 kW peak
    assert got["tracking_rms_pct"] == pytest.approx(50.0 * math.sqrt(7 / 19))  # samples 13…19 of the 19 compared
    lost = np.where(t >= 12, 0.0, 1.0)  # the utility falls silent when the pair falls in phase
    assert tcl_metrics(series(t, {"state": {"s": s}}, demand=half, utility=lost), TCL_P,
                       tcl_settings())["tracking_worst_pct"] == 0.0
    full = np.where(t >= 12, 1.0, 0.5)  # the demand rises to 100 % exactly then: in phase is what it asks
    assert tcl_metrics(series(t, {"state": {"s": s}}, demand=full), TCL_P, tcl_settings())["tracking_worst_pct"] == 0.0


# -- generator ---------------------------------------------------------------------------------------------------
AREAS = np.array([1.0, 1.0, 2.0, 2.0])


def test_generator_pi_state_locked_areas_and_a_drifting_one() -> None:
    t = np.arange(50) * 0.1
    pi_state = np.tile([0.1, 0.1, 0.1 + math.pi, 0.1 + math.pi], (50, 1)) + 140.0 * t[:, None]  # rigid rotation
    got = generator_metrics(series(t, {"phys": {"delta": np.mod(pi_state, 2 * math.pi)}}), AREAS)
    assert got["R_final"] == pytest.approx(0.0, abs=1e-12) and got["R_area_min"] == pytest.approx(1.0)
    assert got["inter_area_angle_final"] == pytest.approx(math.pi) and got["inter_area_drift"] == pytest.approx(0.0)
    drifting = pi_state + np.array([0.0, 0.0, 0.5, 0.5]) * t[:, None]  # area 2 slips 0.5 rad/s ahead
    drifting[:, 3] += 0.6  # and is spread inside: R_2 = |cos 0.3|
    got = generator_metrics(series(t, {"phys": {"delta": np.mod(drifting, 2 * math.pi)}}), AREAS)
    assert got["inter_area_drift"] == pytest.approx(0.5) and got["R_area_min"] == pytest.approx(math.cos(0.3))
    drifting[-1, 3] += 0.6  # twice the spread at the last of the 5 samples of the last tenth: R_2 = |cos 0.6|
    got = generator_metrics(series(t, {"phys": {"delta": np.mod(drifting, 2 * math.pi)}}), AREAS)
    assert got["R_area_min"] == pytest.approx((4 * math.cos(0.3) + math.cos(0.6)) / 5)


def test_a_metric_asking_for_an_unrecorded_field_says_what_there_is() -> None:
    s = series(np.arange(3.0), {"state": {"phase": np.zeros((3, 2))}})
    with pytest.raises(SeriesError, match=r"no series phys\.delta .*have: state\.phase"):
        generator_metrics(s, np.array([1.0, 2.0]))
    with pytest.raises(SeriesError, match="series of 2 agents over 3 samples"):
        Series(("a/1", "a/2"), np.arange(3.0), {"state": {"phase": np.zeros((4, 2))}})


def test_tcl_phases_say_requested_delivered_settling_and_what_the_fallback_did() -> None:
    t = np.arange(20.0)
    on_off = (np.arange(20) % 2).astype(float)
    s = np.stack([on_off, 1 - on_off], axis=1)  # anti-phase: P_agg = 1 kW flat, the 50 % asked for
    s[12:] = on_off[12:, None]  # in phase once the utility is silent: P_agg swings 0 … 2 kW
    lost = np.where(t >= 12, 0.0, 1.0)
    following, fallback = tcl_phases(series(t, {"state": {"s": s}}, demand=np.full(20, 0.5), utility=lost), TCL_P,
                                     tcl_settings())
    assert following == {"t_start_s": 0.0, "t_end_s": 12.0, "phase": "demand 50%", "requested_peak_kw": 1.0,
                         "delivered_peak_kw": 1.0, "rms_error_pct": 0.0, "worst_error_pct": 0.0, "settling_s": 0.0}
    assert fallback == {"t_start_s": 12.0, "t_end_s": 19.0, "phase": "utility signal lost", "requested_peak_kw": None,
                        "delivered_peak_kw": 2.0, "fallback": "minimizing load (α = 2π/N)", "mean_kw": 1.0,
                        "mean_draw_kw": 1.0, "fluctuation_pct": 100.0}


def test_tcl_settling_is_the_last_exit_from_the_band() -> None:
    t = np.arange(20.0)
    on_off = (np.arange(20) % 2).astype(float)
    s = np.stack([on_off, on_off], axis=1)  # in phase: the windowed peak is 2 kW, 50 % above the 1 kW asked for
    s[6:] = np.stack([on_off[6:], 1 - on_off[6:]], axis=1)  # anti-phase from sample 6: 1 kW
    (phase,) = tcl_phases(series(t, {"state": {"s": s}}, demand=np.full(20, 0.5)), TCL_P, tcl_settings())
    # sample 6's window still holds sample 5's 2 kW; from sample 7 on the peak is the 1 kW asked for
    assert phase["settling_s"] == 7.0 and phase["worst_error_pct"] == 50.0
    never = tcl_phases(series(t, {"state": {"s": np.stack([on_off, on_off], axis=1)}}, demand=np.full(20, 0.5)),
                       TCL_P, tcl_settings())
    assert never[0]["settling_s"] is None
