"""The serial protocol of the TCL LED board, version 1 — the Python side of ``firmware/tcl_leds/protocol.h``.

Pure and total: `encode_*` build wire bytes, `StreamDecoder.feed` turns any byte string into frames and counts
what it had to skip. A frame on the wire is ``COBS(body) 0x00``; ``body = version u8 | type u8 | payload |
crc16 u16le`` with CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over version, type and payload. COBS keeps
0x00 out of the encoded bytes, so a receiver resynchronises at the next zero whatever came before it.
The byte layout of every frame is in ``hardware/README.md``.
"""

from __future__ import annotations

import binascii
import math
import struct
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum, StrEnum
from typing import Any

VERSION = 1
MAX_BODY = 96  # decoded bytes, crc included (the firmware's buffer)
MAX_WIRE = MAX_BODY + MAX_BODY // 254 + 2
N_LED = 4


class FrameType(IntEnum):
    REPORT = 0x01  # board → host, every REPORT_MS
    HELLO = 0x02  # board → host, at boot and on QUERY
    ACK = 0x03  # board → host, one per SET
    SET = 0x10  # host → board
    QUERY = 0x11  # host → board


class Param(IntEnum):
    """Board parameters a SET changes (units and ranges as the firmware checks them)."""

    ALPHA = 1  # rad, |α| ≤ 2π: phase step between successive LEDs when de-synchronized
    W = 2  # 1/s of board time, [0, 100]: consensus weight of (3.14)
    MODE = 3  # 0 random, 1 synchronized, 2 de-synchronized, 3 the thesis timeline
    SCALE = 4  # board seconds per wall second, [0.01, 1000]
    F_REF = 5  # Hz of board time, [0, 20]: a frequency reference as one more consensus neighbour; 0 = none
    READING = 6  # 0: phase 2π f(t) t + α (literal (3.15)); 1: ∫ 2π f dt + α
    DUTY = 7  # (0, 1): ON fraction, sets the bias s0 = sin((π − 2π·duty)/2)
    TIME = 8  # board seconds ≥ 0: set the board clock (0 restarts the timeline)


class Mode(IntEnum):
    RANDOM = 0
    SYNCHRONIZED = 1
    DESYNCHRONIZED = 2
    TIMELINE = 3


class AckStatus(IntEnum):
    OK = 0
    UNKNOWN = 1
    RANGE = 2


class Skip(StrEnum):
    """Why the decoder skipped bytes; the value is what the bridge's counters print."""

    COBS = "bad_cobs"
    OVERSIZE = "oversize"
    SHORT = "short"
    CRC = "bad_crc"
    VERSION = "version"
    TYPE = "unknown_type"
    LENGTH = "bad_length"
    VALUE = "bad_value"
    PARTIAL = "partial"  # cut off by a lost port


class FrameError(Exception):
    """Internal: a frame that cannot be decoded, with the reason; `StreamDecoder` counts it."""

    def __init__(self, reason: Skip, detail: str = "") -> None:
        super().__init__(f"{reason.value}: {detail}")
        self.reason = reason


@dataclass(frozen=True, slots=True)
class Led:
    f: float  # Hz of board time
    phase: float  # rad in [0, 2π): the argument of sin in (3.15), offset included
    T: float  # °C, (3.15) with Table 3.1 and one board second per hour
    s: int  # 0/1, the LED (= the TCL's switch)


@dataclass(frozen=True, slots=True)
class Report:
    seq: int  # board's report counter, wraps at 2¹⁶
    uptime_ms: int  # millis() on the board: wall time since reset (simulated time under simavr)
    t_board: float  # s of board time
    mode: Mode  # as commanded
    effective: Mode  # in force now (differs from mode on the timeline)
    reading: int
    alpha: float
    w: float
    scale: float
    f_ref: float
    duty: float
    rx_ok: int  # commands the board accepted the framing of
    rx_bad: int  # frames the board rejected
    leds: tuple[Led, ...]

    def offset(self, i: int) -> float:
        """α_i of LED i (0-based) in the mode in force; NaN in random mode, whose offsets the board keeps."""
        if self.effective == Mode.SYNCHRONIZED:
            return 0.0
        if self.effective == Mode.DESYNCHRONIZED:
            return i * self.alpha
        return math.nan


@dataclass(frozen=True, slots=True)
class Hello:
    version: int
    firmware: str
    n_led: int
    report_ms: int
    step_ms: int
    pins: tuple[int, ...]
    f_natural: tuple[float, ...]  # Hz of board time


@dataclass(frozen=True, slots=True)
class Ack:
    seq: int
    param: int
    status: AckStatus
    value: float


@dataclass(frozen=True, slots=True)
class SetCommand:
    seq: int
    param: int
    value: float


@dataclass(frozen=True, slots=True)
class Query:
    pass


Frame = Report | Hello | Ack
Command = SetCommand | Query

_REPORT_HEAD = struct.Struct("<HIfBBBB5fHH")
_LED = struct.Struct("<3f")
_HELLO_HEAD = struct.Struct("<BBBBHH")
_ACK = struct.Struct("<BBBf")
_SET = struct.Struct("<BBf")


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE, the firmware's ``_crc_xmodem_update`` chain from 0xFFFF."""
    return binascii.crc_hqx(data, 0xFFFF)


def cobs_encode(data: bytes) -> bytes:
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out += bytes([len(block) + 1]) + block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out += b"\xff" + block
                block.clear()
    out += bytes([len(block) + 1]) + block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of `cobs_encode`; raises `FrameError` for bytes no encoder makes."""
    out = bytearray()
    i = 0
    while i < len(data):
        code = data[i]
        if code == 0 or i + code > len(data):
            raise FrameError(Skip.COBS, f"code {code} at {i}")
        out += data[i + 1 : i + code]
        i += code
        if code != 0xFF and i < len(data):
            out.append(0)
    return bytes(out)


def _frame(type_: int, payload: bytes) -> bytes:
    body = bytes([VERSION, type_]) + payload
    return cobs_encode(body + struct.pack("<H", crc16(body))) + b"\x00"


def encode_set(seq: int, param: Param, value: float) -> bytes:
    """A SET command on the wire (``seq`` wraps at 256; the ACK echoes it)."""
    return _frame(FrameType.SET, _SET.pack(seq & 0xFF, int(param), value))


def encode_query() -> bytes:
    return _frame(FrameType.QUERY, b"")


def encode_report(r: Report) -> bytes:
    """What the firmware sends (used by tests and the fuzzer to make valid frames)."""
    bits = sum(led.s << i for i, led in enumerate(r.leds))
    head = _REPORT_HEAD.pack(r.seq, r.uptime_ms, r.t_board, r.mode, r.effective, r.reading, bits,
                             r.alpha, r.w, r.scale, r.f_ref, r.duty, r.rx_ok, r.rx_bad)
    return _frame(FrameType.REPORT, head + b"".join(_LED.pack(led.f, led.phase, led.T) for led in r.leds))


def _enum(cls: type[IntEnum], value: int) -> IntEnum:
    try:
        return cls(value)
    except ValueError:
        raise FrameError(Skip.VALUE, f"{cls.__name__} {value}") from None


def _report(p: bytes) -> Report:
    if len(p) != _REPORT_HEAD.size + N_LED * _LED.size:
        raise FrameError(Skip.LENGTH, f"report of {len(p)} bytes")
    seq, up, t, mode, eff, reading, bits, alpha, w, scale, f_ref, duty, ok, bad = _REPORT_HEAD.unpack_from(p)
    leds = tuple(
        Led(*_LED.unpack_from(p, _REPORT_HEAD.size + i * _LED.size), s=(bits >> i) & 1) for i in range(N_LED)
    )
    return Report(seq, up, t, _enum(Mode, mode), _enum(Mode, eff), reading, alpha, w, scale, f_ref, duty,
                  ok, bad, leds)


def _hello(p: bytes) -> Hello:
    if len(p) < _HELLO_HEAD.size:
        raise FrameError(Skip.LENGTH, f"hello of {len(p)} bytes")
    version, major, minor, n, report_ms, step_ms = _HELLO_HEAD.unpack_from(p)
    if len(p) != _HELLO_HEAD.size + 5 * n:
        raise FrameError(Skip.LENGTH, f"hello of {len(p)} bytes for {n} LEDs")
    pins = tuple(p[_HELLO_HEAD.size : _HELLO_HEAD.size + n])
    f_nat = struct.unpack_from(f"<{n}f", p, _HELLO_HEAD.size + n)
    return Hello(version, f"{major}.{minor}", n, report_ms, step_ms, pins, f_nat)


def _ack(p: bytes) -> Ack:
    if len(p) != _ACK.size:
        raise FrameError(Skip.LENGTH, f"ack of {len(p)} bytes")
    seq, param, status, value = _ACK.unpack(p)
    return Ack(seq, param, _enum(AckStatus, status), value)


def _set(p: bytes) -> SetCommand:
    if len(p) != _SET.size:
        raise FrameError(Skip.LENGTH, f"set of {len(p)} bytes")
    return SetCommand(*_SET.unpack(p))


def _query(p: bytes) -> Query:
    if p:
        raise FrameError(Skip.LENGTH, f"query of {len(p)} bytes")
    return Query()


_BOARD_FRAMES = {FrameType.REPORT: _report, FrameType.HELLO: _hello, FrameType.ACK: _ack}
_HOST_FRAMES = {FrameType.SET: _set, FrameType.QUERY: _query}


def decode_frame(encoded: bytes) -> Frame:
    """One board → host frame's COBS bytes (delimiter removed) → its record; raises `FrameError`."""
    return _decode(encoded, _BOARD_FRAMES)


def decode_command(encoded: bytes) -> Command:
    """One host → board frame (what the firmware parses), for a board stand-in; raises `FrameError`."""
    return _decode(encoded, _HOST_FRAMES)


def _decode(encoded: bytes, decoders: dict) -> Any:
    if len(encoded) > MAX_WIRE:
        raise FrameError(Skip.OVERSIZE, f"{len(encoded)} bytes")
    body = cobs_decode(encoded)
    if len(body) < 4:
        raise FrameError(Skip.SHORT, f"{len(body)} bytes")
    if crc16(body[:-2]) != int.from_bytes(body[-2:], "little"):
        raise FrameError(Skip.CRC)
    if body[0] != VERSION:
        raise FrameError(Skip.VERSION, str(body[0]))
    decoder = decoders.get(body[1])
    if decoder is None:
        raise FrameError(Skip.TYPE, hex(body[1]))
    return decoder(body[2:-2])


class StreamDecoder:
    """Bytes in any chunking → frames. Counts every skipped frame by reason, and the bytes it skipped.
    ``decode`` is `decode_frame` (the host reading a board) or `decode_command` (a board reading the host)."""

    def __init__(self, decode: Callable[[bytes], Any] = decode_frame) -> None:
        self._decode = decode
        self._buf = bytearray()
        self._dropping = 0  # > 0: bytes of an overlong frame dropped so far, until the next delimiter
        self.frames = 0
        self.skipped: Counter[str] = Counter()
        self.skipped_bytes = 0

    def feed(self, data: bytes) -> list[Any]:
        out: list[Any] = []
        pieces = data.split(b"\x00")
        for i, part in enumerate(pieces):
            self._append(part)
            if i == len(pieces) - 1:
                break  # no delimiter after the last piece: the frame continues in the next feed
            encoded, dropped = bytes(self._buf), self._dropping
            self._buf.clear()
            self._dropping = 0
            if dropped:
                self._skip(Skip.OVERSIZE, dropped + 1)
            elif encoded:
                try:
                    out.append(self._decode(encoded))
                    self.frames += 1
                except FrameError as exc:
                    self._skip(exc.reason, len(encoded) + 1)
        return out

    def drop_partial(self) -> None:
        """Forget a frame left unfinished (the port was lost mid-frame), counting it."""
        if self._buf or self._dropping:
            self._skip(Skip.PARTIAL, len(self._buf) + self._dropping)
        self._buf.clear()
        self._dropping = 0

    def _append(self, part: bytes) -> None:
        if self._dropping:
            self._dropping += len(part)
            return
        self._buf += part
        if len(self._buf) > MAX_WIRE:  # no frame is this long: drop it without buffering more
            self._dropping = len(self._buf)
            self._buf.clear()

    def _skip(self, reason: Skip, n_bytes: int) -> None:
        self.skipped[reason.value] += 1
        self.skipped_bytes += n_bytes
