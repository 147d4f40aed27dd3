"""A screenshot of the web viewer showing a live run, taken with headless Chromium (Debian ``chromium``).

    python benchmarks/viewer_screenshot.py --out docs/screenshots/web_viewer_live.png

Starts a real-time Kuramoto run (one process per agent) with ``gridswarm view --web`` attached to the same run
id and rendezvous, opens the printed URL in headless Chromium, waits while the run streams in, and captures
the page over the DevTools protocol (a minimal WebSocket client below: nothing to install but Chromium).
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import re
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--enable-unsafe-swiftshader", "--use-angle=swiftshader"]


class DevTools:
    """Just enough of RFC 6455 to send CDP commands and read their replies."""

    def __init__(self, ws_url: str) -> None:
        host, port, path = re.match(r"ws://([^:/]+):(\d+)(/.*)", ws_url).groups()  # type: ignore[union-attr]
        self.sock = socket.create_connection((host, int(port)), timeout=300)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
                          f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
                          .encode())
        response = b""
        while b"\r\n\r\n" not in response:
            response += self.sock.recv(4096)
        self._buf = response.split(b"\r\n\r\n", 1)[1]
        self._id = 0

    def _read(self, n: int) -> bytes:
        while len(self._buf) < n:
            self._buf += self.sock.recv(1 << 20)
        out, self._buf = self._buf[:n], self._buf[n:]
        return out

    def _frame(self) -> bytes:
        payload = b""
        while True:
            b0, b1 = self._read(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._read(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._read(8))[0]
            payload += self._read(n)
            if b0 & 0x80:
                return payload

    def call(self, method: str, **params: object) -> dict:
        self._id += 1
        data = json.dumps({"id": self._id, "method": method, "params": params}).encode()
        mask = os.urandom(4)
        head = bytes([0x81]) + (bytes([0x80 | len(data)]) if len(data) < 126 else
                                bytes([0x80 | 126]) + struct.pack(">H", len(data)))
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))
        while True:
            msg = json.loads(self._frame())
            if msg.get("id") == self._id:
                return msg.get("result", {})


def main(out: Path, wait_s: float, duration: float) -> None:
    from gridswarm.coordinator.launch.launcher import launch, resolve

    work = Path(tempfile.mkdtemp(prefix="gs-shot-"))
    scenario = resolve(ROOT / "scenarios" / "kuramoto.toml", "realtime",
                       [f"run.duration={duration}", "kuramoto.n=8", "timeline=[{t=4.0, name='raise coupling', "
                        "set={K=4.0}}]"])
    view_toml = work / "view.toml"
    view_toml.write_text(scenario.text)
    ready = work / "viewer.ready"
    viewer = subprocess.Popen([sys.executable, "-m", "gridswarm", "view", "--scenario", str(view_toml), "--web",
                               "--grpc-port", "9877", "--web-port", "9092", "--duration", str(duration + 60),
                               "--ready-file", str(ready)],
                              stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    line = viewer.stderr.readline() if viewer.stderr else ""
    url = line.split("web viewer: ", 1)[1].strip()
    while not ready.exists() and viewer.poll() is None:
        time.sleep(0.05)
    run = threading.Thread(target=launch, args=(scenario, work / "run"), daemon=True)
    run.start()
    profile = tempfile.mkdtemp(prefix="gs-chromium-")
    browser = subprocess.Popen(["chromium", *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--window-size=1600,1000",
                                "--remote-debugging-port=9333", url],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        targets: list[dict] = []
        for _ in range(100):
            try:
                targets = json.load(urllib.request.urlopen("http://127.0.0.1:9333/json/list"))
                if any(t["type"] == "page" for t in targets):
                    break
            except OSError:
                pass
            time.sleep(0.2)
        page = next(t for t in targets if t["type"] == "page")
        tools = DevTools(page["webSocketDebuggerUrl"])
        time.sleep(wait_s)  # the wasm viewer loads, connects, and the run streams in
        shot = tools.call("Page.captureScreenshot", format="png")
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(base64.b64decode(shot["data"]))
        print(json.dumps({"screenshot": str(out), "url": url, "bytes": out.stat().st_size}))
    finally:
        browser.terminate()
        browser.wait(10)
        run.join(duration + 60)
        viewer.terminate()
        viewer.wait(20)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "screenshots" / "web_viewer_live.png")
    parser.add_argument("--wait", type=float, default=25.0, help="seconds between opening the page and the shot")
    parser.add_argument("--duration", type=float, default=40.0, help="simulated (= wall) seconds of the run")
    args = parser.parse_args()
    main(args.out, args.wait, args.duration)
