"""The web viewer as a user opens it: `gridswarm replay RUN.mcap --web` serves it, headless Chromium loads the
printed URL, and the page must render the run — compared against the same viewer's empty page (tests/screens.py)."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
from screens import KEEP, chromium, colours, free_port, keep, until_colours
from support import SCENARIOS, gridswarm

pytestmark = pytest.mark.timeout(240)


def _url(log: Path, proc: subprocess.Popen, timeout_s: float = 60) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        for line in log.read_text().splitlines():
            if line.startswith("web viewer: "):
                return line.split()[2]
        time.sleep(0.1)
    raise AssertionError(f"no web viewer URL:\n{log.read_text()[-2000:]}")


def test_replay_web_renders_the_run_in_chromium(tmp_path: Path) -> None:
    gridswarm("run", str(SCENARIOS / "kuramoto.toml"), "--mode", "engine", "--out", str(tmp_path / "run"))
    log = tmp_path / "replay.log"
    with log.open("w") as f:
        replay = subprocess.Popen([sys.executable, "-m", "gridswarm", "replay", str(tmp_path / "run" / "run.mcap"),
                                   "--web", "--grpc-port", str(free_port()), "--web-port", str(free_port())],
                                  stdout=f, stderr=f)
    try:
        url = _url(log, replay)
        empty, shown = tmp_path / "empty.png", tmp_path / "web.png"
        with chromium(url.split("?", 1)[0]) as page:  # the viewer's own page, no recording to show
            until_colours(page.screenshot, empty, 1, 90)  # loaded: its welcome page has a little colour
            time.sleep(1)
            page.screenshot(empty)
        baseline = colours(empty)
        assert baseline > 0, baseline
        with chromium(url) as page:
            count = until_colours(page.screenshot, shown, 2 * baseline, 90)
            if KEEP:
                time.sleep(5)
                page.screenshot(shown)
        keep(shown, "web_viewer_replay.png")
        assert count >= 2 * baseline, (count, baseline)
    finally:
        replay.terminate()
        replay.wait(20)
