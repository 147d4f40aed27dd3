"""The ch. 2 experiments: which scenario, which controllers, which window — and the thesis's Tables 2.1–2.4.

Each table compares RADAPI with DAPI on three metrics (`gridswarm.agents.inverter.metrics`), under two readings
of RADAPI:

- ``literal`` — (2.27) as printed: Ω̇_i = ω_0 − ω_i − Σ c_ij (Ω_i − Ω_j), i.e. an integrator time constant of 1 s,
  against DAPI (2.4) with its k_i (4 and 6 s here);
- ``fair`` — RADAPI with the same k_i as DAPI, so that only the adaptive gains differ.

Why the fair gains are small: with symmetric coupling, Σ_i k_i Ω̇_i = −Σ_i y_i — the coupling terms cancel — so
how fast the average frequency is restored does not depend on c at all; c only speeds up the consensus of the Ω_i
(and with it the power sharing, since P_i m_i = Ω_i − ω in steady state). The literal reading's large gains come
from its unit integrator time constant, not from the adaptation.
"""

from __future__ import annotations

from dataclasses import dataclass

from gridswarm.agents.inverter.metrics import Window, net_gain
from gridswarm.coordinator.thesis.rows import Row

VARIANTS: dict[str, list[str]] = {
    "dapi": ["inverter.control=dapi"],
    "radapi/literal": ["inverter.control=radapi", "inverter.reading=literal"],
    "radapi/fair": ["inverter.control=radapi", "inverter.reading=fair"],
    "capi": ["inverter.control=capi"],
    "none": ["inverter.control=none"],
}
METRICS = {"metric 1": ("frequency_s", "output frequency → ω_0"),
           "metric 2": ("consensus_s", "Ω_i consensus (control effort)"),
           "metric 3": ("sharing_s", "power sharing P_i/P_j → m_j/m_i")}
STEP_PU = 0.34  # |ΔP_L| of both load steps of Figure 2.5(a), pu
FIRST_STEP = Window(5.0, 45.0, STEP_PU)  # the 0.33 → 0.67 pu step at 5 s until the step back at 45 s


@dataclass(frozen=True)
class Experiment:
    """One thesis table: the scenario run for each variant and the window its cells are measured on."""

    table: str
    scenario: str  # stem of a shipped scenario file
    window: Window
    thesis: dict[str, tuple[float | str, float | str, float | str]]  # metric → (RADAPI, DAPI, Net Gain %)
    what: str
    dapi_from: str | None = None  # take DAPI from another experiment's scenario (Table 2.4 reuses nominal)
    dapi_note: str = ""  # why our DAPI cell differs from the thesis's, where it does


def _same(radapi: float, dapi: float, gain: float) -> dict[str, tuple[float | str, float | str, float | str]]:
    return {m: (radapi, dapi, gain) for m in METRICS}


EXPERIMENTS = (
    Experiment("Table 2.1", "nominal", FIRST_STEP, _same(20.0, 30.0, 33.0),
               "nominal; settling after the 0.33 → 0.67 pu step at 5 s"),
    Experiment("Table 2.2", "delay", FIRST_STEP, _same(18.0, 40.0, 55.0),
               "200–300 ms random delay on every cyber link (output and Ω); settling after the 5 s step",
               dapi_note="thesis 30 → 40 s with delay; ours barely moves: a 250 ms delay is small against DAPI's "
                         "integrator time constants k = 4–6 s"),
    Experiment("Table 2.3", "malicious", Window(30.0, 45.0, STEP_PU),
               {"metric 1": (0.0, 3.0, "-"), "metric 2": (0.0, 3.0, "-"), "metric 3": (20.0, 35.0, 43.0)},
               "y_1 spoofed 10–30 s (bias + noise, ch2_malicious.toml); recovery after the attack ends at 30 s"),
    Experiment("Table 2.4", "delta_floor", FIRST_STEP, _same(25.0, 30.0, 17.0),
               "Δ = 0.5 with the floor c_min = 1; DAPI as in Table 2.1", dapi_from="nominal"),
)

FAIR_NOTE = "symmetric c cancels from Σ k_i Ω̇_i, so restoration speed is k's, not the adaptation's"
LITERAL_NOTE = "(2.27) has no k_i: RADAPI integrates 4–6× faster than DAPI; the gain is the k, not the adaptation"


def reading_of(variant: str) -> str:
    """The reading a variant of `VARIANTS` runs under: ``fair`` / ``literal`` for RADAPI, ``both`` otherwise."""
    return variant.split("/")[1] if "/" in variant else "both"


def _value(v: float | None) -> float | None:
    return None if v is None else round(float(v), 3)


def table_rows(exp: Experiment, measured: dict[str, dict[str, float | None]]) -> list[Row]:
    """Every cell of one thesis table under both readings; ``measured`` maps a variant of `VARIANTS` to its
    `gridswarm.agents.inverter.metrics.metrics`. A settling time of None means it never entered its band within
    the window."""
    rows = []
    for metric, (key, label) in METRICS.items():
        thesis_radapi, thesis_dapi, thesis_gain = exp.thesis[metric]
        dapi = measured["dapi"][key]
        for reading in ("fair", "literal"):
            radapi = measured[f"radapi/{reading}"][key]
            quantity = f"{metric} ({label})"
            unsettled = "never settled in the window"
            rows += [
                Row(exp.table, f"{quantity}: RADAPI", thesis_radapi, _value(radapi), reading, "s",
                    unsettled if radapi is None else exp.what),
                Row(exp.table, f"{quantity}: DAPI", thesis_dapi, _value(dapi), reading, "s",
                    unsettled if dapi is None else exp.dapi_note or "DAPI is the same under both readings"),
                Row(exp.table, f"{quantity}: Net Gain (2.29)", thesis_gain, _value(net_gain(dapi, radapi)), reading,
                    "%", _gain_note(dapi, radapi, reading)),
            ]
    for variant, got in measured.items():
        rows.append(Row(f"{exp.table} (extra)", f"control effort Σ_i ∫|Ω̇_i| dt: {variant}", None,
                        _value(got["effort"]), reading_of(variant), "rad/s",
                        "total variation of the secondary inputs over the window; the thesis gives no number"))
    return rows


def _gain_note(dapi: float | None, radapi: float | None, reading: str) -> str:
    if dapi is None or radapi is None:
        return "undefined: a side never settled"
    if dapi == 0:
        return "undefined: DAPI settles at once (0 s)"
    return FAIR_NOTE if reading == "fair" else LITERAL_NOTE
