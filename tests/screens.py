"""Screenshots of the real viewers: the native Rerun viewer on an Xvfb screen, the web viewer in headless Chromium.

Debian packages (`.ci/run` installs them): ``xvfb x11-apps mesa-vulkan-drivers`` for the native viewer (the
screen is dumped with ``xwd``), ``chromium`` for the web viewer (driven over the DevTools protocol with
``websocket-client``). A missing one fails the test with the install command.

What "shows the run" means, measured on the screenshots: how many distinct strong colours it holds (pixels whose
channels differ by more than 80 of 255, counted at 4 bits per channel). Each plotted series and each point of the
phase circle has a colour of its own; the empty viewer (its welcome page) is grey and white but for a button and
a warning badge. At 1280×800: 38–42 colours empty, 140–157 with a Kuramoto run, native and web alike. A test asks
for twice the empty viewer's count, measured in the same test on the same screen.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import shutil
import socket
import subprocess
import tempfile
import time
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

SCREEN = (1280, 800)  # the viewer renders on the CPU: fewer pixels, faster frames
# docs/screenshots/ is refreshed by running these tests with GRIDSWARM_SCREENSHOTS=docs/screenshots
KEEP = os.environ.get("GRIDSWARM_SCREENSHOTS")
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--enable-unsafe-swiftshader"]  # WebGL on the CPU: without it Chromium refuses SwiftShader


def need(tool: str, package: str) -> str:
    path = shutil.which(tool)
    if path is None:
        raise AssertionError(f"{tool} is missing: apt-get install {package}")
    return path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def colours(png: Path) -> int:
    """Distinct strong colours (4 bits per channel) of a screenshot: plotted series, not the UI's greys."""
    from PIL import Image

    rgb = np.asarray(Image.open(png).convert("RGB")).astype(np.int16)
    strong = rgb[(rgb.max(axis=-1) - rgb.min(axis=-1)) > 80] // 16
    return len(np.unique(strong @ np.array([256, 16, 1])))


def keep(png: Path, name: str) -> None:
    if KEEP:
        Path(KEEP).mkdir(parents=True, exist_ok=True)
        shutil.copyfile(png, Path(KEEP) / name)


def until_colours(shoot: Callable[[Path], None], out: Path, at_least: int, timeout_s: float) -> int:
    """Screenshots every second until one holds at least ``at_least`` colours; returns the last count."""
    deadline = time.monotonic() + timeout_s
    count = 0
    while time.monotonic() < deadline:
        shoot(out)
        count = colours(out)
        if count >= at_least:
            break
        time.sleep(1.0)
    return count


# -- the native viewer on Xvfb ------------------------------------------------------------------------------------
@contextlib.contextmanager
def xvfb() -> Iterator[dict[str, str]]:
    """An Xvfb screen; yields the environment a viewer on it needs.

    ``-extension Composite``: with it, Xvfb redirects the viewer's 32-bit (transparent) window offscreen and a
    capture of the screen reads black. The viewer draws with Mesa's Vulkan driver on the CPU (lavapipe,
    ``mesa-vulkan-drivers``); Mesa's GL driver cannot render to the R32Float textures it needs.
    """
    need("Xvfb", "xvfb")
    need("xwd", "x11-apps")
    if not list(Path("/usr/share/vulkan/icd.d").glob("lvp_icd*.json")):
        raise AssertionError("Mesa's Vulkan driver is missing: apt-get install mesa-vulkan-drivers")
    read, write = os.pipe()
    proc = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-screen", "0", f"{SCREEN[0]}x{SCREEN[1]}x24",
                             "-nolisten", "tcp", "-extension", "Composite"], pass_fds=(write,),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write)
    with os.fdopen(read) as f:
        number = f.readline().strip()
    runtime = tempfile.mkdtemp(prefix="gs-xdg-")
    os.chmod(runtime, 0o700)
    try:
        assert number, "Xvfb did not start"
        yield {**os.environ, "DISPLAY": f":{number}", "XDG_RUNTIME_DIR": runtime}
    finally:
        proc.terminate()
        proc.wait(10)
        shutil.rmtree(runtime, ignore_errors=True)


def x_screenshot(env: dict[str, str], out: Path) -> None:
    """The whole screen as a PNG: ``xwd`` (x11-apps) dumps it, numpy reads the dump, Pillow writes the PNG."""
    from PIL import Image

    dump = subprocess.run(["xwd", "-root", "-silent"], env=env, capture_output=True, check=True, timeout=60).stdout
    head = np.frombuffer(dump, ">u4", count=25)  # XWDFileHeader: 25 big-endian CARD32
    size, width, height, byte_order, bpp, line, ncolors = (int(head[i]) for i in (0, 4, 5, 7, 11, 12, 19))
    assert bpp == 32, f"a {bpp}-bit screen; Xvfb was started 24-bit (32 bits per pixel)"
    start = size + 12 * ncolors  # after the header (with the window name) and the colour map
    pixels = np.frombuffer(dump, "<u4" if byte_order == 0 else ">u4", count=height * line // 4, offset=start)
    pixels = pixels.reshape(height, line // 4)[:, :width]
    rgb = np.stack([(pixels >> 16) & 0xFF, (pixels >> 8) & 0xFF, pixels & 0xFF], axis=-1).astype(np.uint8)
    Image.fromarray(rgb).save(out)


# -- the web viewer in headless Chromium ----------------------------------------------------------------------------
class Page:
    """One Chromium tab on ``url``, screenshots over the DevTools protocol."""

    def __init__(self, ws_url: str) -> None:
        import websocket

        self.ws = websocket.create_connection(ws_url, timeout=60)
        self._id = 0

    def call(self, method: str, **params: object) -> dict:
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self._id:
                return msg.get("result", {})

    def screenshot(self, out: Path) -> None:
        out.write_bytes(base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"]))


@contextlib.contextmanager
def chromium(url: str) -> Iterator[Page]:
    need("chromium", "chromium")
    profile = tempfile.mkdtemp(prefix="gs-chromium-")  # a fresh profile: nothing remembered between tests
    port = free_port()
    proc = subprocess.Popen(["chromium", *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                             f"--window-size={SCREEN[0]},{SCREEN[1]}", f"--remote-debugging-port={port}", url],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline, targets = time.monotonic() + 60, []
        while not any(t["type"] == "page" for t in targets):
            assert time.monotonic() < deadline and proc.poll() is None, "Chromium did not open the page"
            with contextlib.suppress(OSError):
                targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5))
            time.sleep(0.2)
        page = Page(next(t for t in targets if t["type"] == "page")["webSocketDebuggerUrl"])
        yield page
        page.ws.close()
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        shutil.rmtree(profile, ignore_errors=True)
