"""The bridge's two mappings: a board report → the TCL family's ``tcl.state`` bodies, references → board values."""

from __future__ import annotations

import math
import struct

import pytest

from gridswarm.family import family
from gridswarm.hardware import protocol as p
from gridswarm.hardware.bridge import SIM_PER_BOARD_S, board_values, tcl_bodies
from gridswarm.wire import decode, encode

pytestmark = pytest.mark.timeout(30)
F32_TWO_PI = struct.unpack("<f", struct.pack("<f", 2 * math.pi))[0]  # 6.2831855 > 2π


def board_report(effective: p.Mode) -> p.Report:
    leds = (p.Led(0.686, F32_TWO_PI, 20.1, 1), p.Led(0.7, 1.0, 19.9, 0), p.Led(0.65, 3.5, 20.0, 1),
            p.Led(0.69, 5.0, 20.2, 0))
    return p.Report(3, 1000, 1.0, effective, effective, 0, 1.5, 1.0, 1.0, 0.0, 0.429, 0, 0, leds)


@pytest.mark.parametrize("effective", list(p.Mode)[:3])
def test_bodies_are_valid_tcl_states(effective: p.Mode) -> None:
    state = family("tcl").channels["state"]
    bodies = tcl_bodies(board_report(effective))
    for i, body in enumerate(bodies):
        env = decode(encode(state.name, f"tcl/{i + 1}", 5, 900.0, body))  # the wire's own validation
        assert env.body["f"] == pytest.approx(board_report(effective).leds[i].f / SIM_PER_BOARD_S)
        assert env.body["h"] == (1.0 if math.sin(body["phase"]) >= 0 else 0.0)
    assert bodies[0]["phase"] < 2 * math.pi and bodies[0]["s"] == 1.0
    offsets = [b.get("offset") for b in bodies]
    expected = {p.Mode.RANDOM: [None] * 4, p.Mode.SYNCHRONIZED: [0.0] * 4,
                p.Mode.DESYNCHRONIZED: [0.0, 1.5, 3.0, 4.5]}[effective]
    assert offsets == expected


def test_references_become_board_values() -> None:
    refs = {"alpha": 0.5, "mode": 1.0, "W": 0.001, "f_mean": 1.9e-4, "P_agg": 28.0, "n_up": 2.0}
    assert board_values(refs) == {p.Param.ALPHA: 0.5, p.Param.MODE: 1.0, p.Param.W: pytest.approx(3.6),
                                  p.Param.F_REF: pytest.approx(0.684)}
    assert board_values({"f_mean": 0.0, "demand": 0.5}) == {}  # no mean yet: no reference for the board
