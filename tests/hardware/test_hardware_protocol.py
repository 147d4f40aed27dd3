"""The board's serial protocol (hardware/protocol.py): layout, COBS, CRC, and a decoder that takes any bytes.

The firmware side is checked against the same layout in tests/hardware/test_firmware_sim.py (real frames from
simavr)."""

from __future__ import annotations

import math
import random
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gridswarm.hardware import protocol as p

pytestmark = pytest.mark.timeout(60)
CASES = settings(max_examples=150, deadline=None)


def report(seq: int = 7, **changes: object) -> p.Report:
    leds = tuple(p.Led(f=0.6 + 0.05 * i, phase=1.0 + i, T=20.0 + 0.1 * i, s=i % 2) for i in range(4))
    fields = dict(seq=seq, uptime_ms=123456, t_board=12.5, mode=p.Mode.DESYNCHRONIZED,
                  effective=p.Mode.DESYNCHRONIZED, reading=0, alpha=1.5, w=1.0, scale=1.0, f_ref=0.0, duty=0.429,
                  rx_ok=3, rx_bad=1, leds=leds)
    fields.update(changes)
    return p.Report(**fields)  # type: ignore[arg-type]


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def same(a: p.Report, b: p.Report) -> bool:
    """Equal after the wire's float32 rounding."""
    floats = ("t_board", "alpha", "w", "scale", "f_ref", "duty")
    if any(f32(getattr(a, f)) != getattr(b, f) for f in floats):
        return False
    rest = [f for f in a.__slots__ if f not in (*floats, "leds")]
    leds = all(f32(x.f) == y.f and f32(x.phase) == y.phase and f32(x.T) == y.T and x.s == y.s
               for x, y in zip(a.leds, b.leds, strict=True))
    return leds and all(getattr(a, f) == getattr(b, f) for f in rest)


def test_crc_is_ccitt_false() -> None:
    assert p.crc16(b"123456789") == 0x29B1  # the catalogue check value of CRC-16/CCITT-FALSE


@CASES
@given(st.binary(max_size=600))
def test_cobs_round_trip_has_no_zero(data: bytes) -> None:
    encoded = p.cobs_encode(data)
    assert 0 not in encoded
    assert p.cobs_decode(encoded) == data
    assert len(encoded) <= len(data) + len(data) // 254 + 1


def test_report_round_trip_and_size() -> None:
    wire = p.encode_report(report())
    assert wire.endswith(b"\x00") and 0 not in wire[:-1]
    assert len(p.cobs_decode(wire[:-1])) == 90  # the firmware's 2 + 86 + 2 bytes, within MAX_BODY
    (frame,) = p.StreamDecoder().feed(wire)
    assert isinstance(frame, p.Report) and same(report(), frame)
    assert frame.offset(2) == pytest.approx(3.0) and math.isnan(report(effective=p.Mode.RANDOM).offset(1))


def test_set_layout_is_what_the_firmware_parses() -> None:
    body = p.cobs_decode(p.encode_set(300, p.Param.ALPHA, 1.25)[:-1])
    assert body[:2] == bytes([p.VERSION, p.FrameType.SET])
    assert body[2] == 300 & 0xFF and body[3] == p.Param.ALPHA
    assert struct.unpack("<f", body[4:8])[0] == 1.25
    assert int.from_bytes(body[8:], "little") == p.crc16(body[:8])


@CASES
@given(st.lists(st.integers(0, 2**16 - 1), min_size=1, max_size=6), st.lists(st.integers(1, 400), max_size=8))
def test_any_chunking_gives_the_same_frames(seqs: list[int], cuts: list[int]) -> None:
    stream = b"".join(p.encode_report(report(seq=s)) for s in seqs)
    points = sorted({c % len(stream) for c in cuts})
    dec = p.StreamDecoder()
    frames = []
    for a, b in zip([0, *points], [*points, len(stream)], strict=True):
        frames += dec.feed(stream[a:b])
    assert [f.seq for f in frames] == seqs and not dec.skipped


@CASES
@given(st.binary(max_size=400))
def test_random_bytes_never_raise_and_resync(junk: bytes) -> None:
    dec = p.StreamDecoder()
    frames = dec.feed(junk)
    frames += dec.feed(b"\x00" + p.encode_report(report(seq=42)))
    assert frames[-1].seq == 42  # whatever came before, the next whole frame decodes
    assert dec.frames == len(frames)


def test_every_single_byte_substitution_is_caught() -> None:
    good = p.encode_report(report())
    dec = p.StreamDecoder()
    tried = 0
    for i in range(len(good) - 1):
        for v in range(256):
            if v != good[i]:
                for frame in dec.feed(good[:i] + bytes([v]) + good[i + 1 :]):
                    assert same(report(), frame), f"byte {i} -> {v} decoded as a different report"
                tried += 1
    assert dec.frames == 0 and sum(dec.skipped.values()) >= tried
    assert set(dec.skipped) <= {s.value for s in p.Skip}


def test_counts_by_reason() -> None:
    good = p.encode_report(report())
    body = bytearray(p.cobs_decode(good[:-1]))
    body[10] ^= 0x01  # payload bit flip, crc kept → bad_crc
    wrong_version = bytes([2]) + bytes(body[1:-2])
    unknown_type = bytes([p.VERSION, 0x7F])
    cases = {
        "bad_crc": p.cobs_encode(bytes(body)) + b"\x00",
        "version": p.cobs_encode(wrong_version + struct.pack("<H", p.crc16(wrong_version))) + b"\x00",
        "unknown_type": p.cobs_encode(unknown_type + struct.pack("<H", p.crc16(unknown_type))) + b"\x00",
        "short": p.cobs_encode(b"\x01\x02") + b"\x00",
        "bad_cobs": b"\x09\x01\x00",
        "oversize": bytes(range(1, 201)) * 2 + b"\x00",
    }
    for reason, wire in cases.items():
        dec = p.StreamDecoder()
        assert dec.feed(wire) == [] and dict(dec.skipped) == {reason: 1}, reason
    dec = p.StreamDecoder()
    dec.feed(good[: len(good) // 2])
    dec.drop_partial()  # the port went away mid-frame
    assert dict(dec.skipped) == {"partial": 1} and dec.feed(good)[0].seq == 7


def test_seeded_garbage_stream_keeps_every_good_frame() -> None:
    rng = random.Random(8)
    dec = p.StreamDecoder()
    got = []
    for seq in range(200):
        got += dec.feed(bytes(rng.randrange(256) for _ in range(rng.randrange(0, 120))) + b"\x00")
        got += dec.feed(p.encode_report(report(seq=seq)))
    assert [f.seq for f in got if isinstance(f, p.Report)] == list(range(200))
    assert dec.skipped_bytes > 0
