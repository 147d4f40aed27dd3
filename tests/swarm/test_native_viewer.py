"""The native Rerun viewer, really started by `gridswarm replay` and `gridswarm run --view`, on an Xvfb screen.

The check is what a person would look at: a screenshot of the screen must show the run (coloured series and
phase-circle points, measured against the empty viewer on the same screen: tests/screens.py). Without a display
the commands say so in one line and exit 2.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest
from screens import KEEP, colours, free_port, keep, need, until_colours, x_screenshot, xvfb
from support import SCENARIOS, gridswarm

pytestmark = pytest.mark.timeout(240)


@pytest.fixture(scope="module")
def screen() -> Iterator[dict[str, str]]:
    with xvfb() as env:
        yield env


@pytest.fixture(scope="module")
def empty_colours(screen: dict[str, str], tmp_path_factory: pytest.TempPathFactory) -> int:
    """The empty viewer's colour count on this screen (its welcome page), the baseline of every check."""
    out = tmp_path_factory.mktemp("empty") / "empty.png"
    viewer = subprocess.Popen([need("rerun", "rerun-sdk"), "--port", str(free_port())], env=screen,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        count = until_colours(lambda p: x_screenshot(screen, p), out, 1, 60)  # the window is up and drawn
        for _ in range(2):  # and as it settles
            x_screenshot(screen, out)
            count = max(count, colours(out))
    finally:
        viewer.terminate()
        viewer.wait(10)
    assert count > 0, count
    return count


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("engine")
    gridswarm("run", str(SCENARIOS / "kuramoto.toml"), "--mode", "engine", "--out", str(out))
    return out / "run.mcap"


def _viewers_on(port: int) -> list[psutil.Process]:
    found = []
    for p in psutil.process_iter(["cmdline"]):
        try:
            if f"--port={port}" in (p.info["cmdline"] or []):
                found.append(p)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return found


def _shown(screen: dict[str, str], args: list[str], port: int, out: Path, empty: int, timeout: float) -> int:
    """Run a gridswarm command that spawns the viewer on ``port``; screenshot until the run shows; stop the viewer."""
    log = out.with_suffix(".log")
    with log.open("w") as f:  # not a pipe: the detached viewer inherits it and would hold it open
        proc = subprocess.run([sys.executable, "-m", "gridswarm", *args], env=screen, stdout=f, stderr=f,
                              timeout=timeout, check=False)
    viewers = _viewers_on(port)
    try:
        assert proc.returncode == 0, log.read_text()[-3000:]
        assert viewers, f"no viewer listens on {port}:\n{log.read_text()[-3000:]}"
        count = until_colours(lambda p: x_screenshot(screen, p), out, 2 * empty, 60)
        if KEEP:  # for docs/screenshots: the whole run, once the viewer has caught up
            time.sleep(8)
            x_screenshot(screen, out)
        return count
    finally:
        for v in viewers:
            v.kill()


def test_replay_starts_the_native_viewer_and_it_shows_the_run(screen: dict[str, str], empty_colours: int,
                                                              recording: Path, tmp_path: Path) -> None:
    port = free_port()
    shot = tmp_path / "replay.png"
    count = _shown(screen, ["replay", str(recording), "--grpc-port", str(port)], port, shot, empty_colours, 120)
    keep(shot, "native_viewer_replay.png")
    assert count >= 2 * empty_colours, (count, empty_colours)


def test_run_view_streams_a_live_run_into_the_native_viewer(screen: dict[str, str], empty_colours: int,
                                                           tmp_path: Path) -> None:
    """`run --view` starts the viewer process, which spawns the native viewer on its default port."""
    port = 9876  # `run --view` takes no port: the viewer's default
    assert not _viewers_on(port), "a viewer already listens on 9876"
    shot = tmp_path / "live.png"
    count = _shown(screen, ["run", str(SCENARIOS / "kuramoto.toml"), "--mode", "realtime", "--view",
                            "--out", str(tmp_path / "run")], port, shot, empty_colours, 150)
    keep(shot, "native_viewer_live.png")
    assert count >= 2 * empty_colours, (count, empty_colours)


@pytest.mark.parametrize("args", [["replay", "{mcap}"], ["view", "--run", "r1", "--family", "kuramoto"],
                                  ["run", str(SCENARIOS / "kuramoto.toml"), "--view", "--out", "{out}"]])
def test_without_a_display_the_commands_say_so_and_exit_2(args: list[str], recording: Path, tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    argv = [a.format(mcap=recording, out=tmp_path / "out") for a in args]
    proc = subprocess.run([sys.executable, "-m", "gridswarm", *argv], env=env, capture_output=True, text=True,
                          timeout=60, check=False)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert "no display" in proc.stderr and "--web" in proc.stderr
    assert not (tmp_path / "out").exists()  # `run --view` started nothing
