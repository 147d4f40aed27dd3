"""The real engine's fixtures, built once per session: the base image (the stand-in from Debian packages unless
GRIDSWARM_BASE names one), then the runtime and viewer images as `docker compose build` makes them. Engine and
image sizes go to the end of the test report."""

from __future__ import annotations

import os
import subprocess

import pytest
from docker_engine import IMAGE, STAND_IN, VIEWER_IMAGE, Images, Project, docker, engine_version, image_size_mb

_SEEN: dict[str, str] = {}  # what the report's summary shows: engine version, images and their sizes


@pytest.fixture(scope="session")
def engine() -> str:
    try:
        version = engine_version()
    except AssertionError as exc:  # fails, never skips: CI always has an engine
        raise pytest.fail.Exception(str(exc), pytrace=False) from None
    client = docker("version", "--format", "{{.Client.Version}}", check=False).stdout.strip()
    _SEEN["engine"] = f"Docker Engine {version} (client {client})"
    return version


@pytest.fixture(scope="session")
def base_image(engine: str) -> str:
    """GRIDSWARM_BASE, else the stand-in for python:3.11-slim-bookworm (made once per machine, then cached)."""
    if named := os.environ.get("GRIDSWARM_BASE"):
        return named
    proc = subprocess.run([str(STAND_IN)], capture_output=True, text=True, timeout=900, check=False)
    if proc.returncode != 0:
        pytest.fail(f"{STAND_IN.name} exited {proc.returncode}: {proc.stderr.strip()[-1500:]}")
    return proc.stdout.split()[-1]


@pytest.fixture(scope="session")
def images(base_image: str) -> Images:
    """Both images, as a user builds them: `docker compose build` (the router builds the runtime image)."""
    Project("gs-build", {"GRIDSWARM_BASE": base_image}, ("viewer",)).compose("build", "router", "viewer", timeout=1200)
    built = Images(base_image, IMAGE, VIEWER_IMAGE)
    for name in (built.base, built.runtime, built.viewer):
        _SEEN[name] = f"{image_size_mb(name):.0f} MB"
    return built


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if _SEEN:
        terminalreporter.section("docker")
        for what, value in _SEEN.items():
            terminalreporter.write_line(f"{what}: {value}" if what != "engine" else value)
