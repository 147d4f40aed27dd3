"""A serial port that stays open: pyserial on a path, a reader thread, reconnection after an unplug.

The reader decodes frames with `protocol.StreamDecoder` (garbage, partial frames and checksum failures are counted
and skipped, never raised) and calls ``on_frame`` for each one; ``on_link(True/False)`` when the port opens or
is lost. A lost port (USB unplugged, simavr gone) is retried every ``retry_s`` until `close`. Opening by path
means a udev name or a symlink that is re-pointed at a new pseudo-terminal works like a re-plugged board.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from gridswarm.hardware.protocol import Frame, StreamDecoder

if TYPE_CHECKING:
    import serial

BAUD = 115200


class SerialLink:
    def __init__(
        self,
        port: str,
        on_frame: Callable[[Frame], None],
        on_link: Callable[[bool], None] = lambda up: None,
        baud: int = BAUD,
        retry_s: float = 0.5,
    ) -> None:
        self.port = port
        self.baud = baud
        self.retry_s = retry_s
        self.on_frame = on_frame
        self.on_link = on_link
        self.decoder = StreamDecoder()
        self.connects = 0  # successful opens (1 + reconnections)
        self.losses = 0  # times an open port was lost
        self.last_error = ""
        self._serial: serial.Serial | None = None  # while connected
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self._up = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"serial {port}", daemon=True)

    # -- lifecycle ----------------------------------------------------------------------------------------
    def __enter__(self) -> SerialLink:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    @property
    def closing(self) -> bool:
        return self._stop.is_set()

    @property
    def connected(self) -> bool:
        return self._up.is_set()

    def wait_connected(self, timeout_s: float) -> bool:
        return self._up.wait(timeout_s)

    # -- writing ------------------------------------------------------------------------------------------
    def send(self, data: bytes) -> bool:
        """Write a frame; False (and nothing sent) while the port is down."""
        with self._write_lock:
            ser = self._serial
            if ser is None:
                return False
            try:
                ser.write(data)
                return True
            except (OSError, ValueError) as exc:  # serial.SerialException is an OSError
                self.last_error = str(exc)
                return False

    # -- the reader thread --------------------------------------------------------------------------------
    def _run(self) -> None:
        import serial  # pyserial: imported here so the CLI starts without it

        while not self._stop.is_set():
            try:
                ser = serial.Serial(self.port, self.baud, timeout=0.05)
                ser.reset_input_buffer()  # what the board said before we listened is stale
            except (OSError, ValueError) as exc:
                self.last_error = str(exc)
                self._stop.wait(self.retry_s)
                continue
            self.connects += 1
            with self._write_lock:
                self._serial = ser
            self._up.set()
            self.on_link(True)
            try:
                self._read(ser)
            except (OSError, ValueError) as exc:  # unplugged: EIO, "returned no data", closed fd
                self.last_error = str(exc)
                self.losses += 1
            finally:
                with self._write_lock:
                    self._serial = None
                self._up.clear()
                ser.close()
                self.decoder.drop_partial()
                self.on_link(False)
            if not self._stop.is_set():
                time.sleep(min(self.retry_s, 0.1))

    def _read(self, ser: serial.Serial) -> None:
        while not self._stop.is_set():
            data = ser.read(max(1, ser.in_waiting))
            if data:
                for frame in self.decoder.feed(data):
                    self.on_frame(frame)
