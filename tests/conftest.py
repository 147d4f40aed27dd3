"""Fixtures for every test folder, and the markers each folder's tests carry.

Tests in ``swarm/``, ``hardware/`` and ``docker/`` start real Zenoh sessions or OS processes (marker ``swarm``);
``unit/`` and ``thesis/`` run in-process — the quick subset, ``pytest -m "not swarm"``, is everything else.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from support import SCENARIOS

# A test run started in the background by a non-interactive shell inherits SIGINT *ignored*, and so would every
# process the tests start — the tests that stop a swarm with SIGINT would then wait for nothing. A handler (not
# an ignore) is reset to the default on exec, so children get the default disposition back.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

FOLDER_MARKERS = {"unit": (), "thesis": ("thesis",), "swarm": ("swarm",), "hardware": ("hardware", "swarm"),
                  "docker": ("docker", "swarm")}


def pytest_configure(config: pytest.Config) -> None:
    """The quick subset says so to the tests that scale their work with it (the wire fuzz)."""
    if "not swarm" in (config.option.markexpr or ""):
        os.environ["GRIDSWARM_QUICK_TESTS"] = "1"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        folder = Path(str(item.path)).relative_to(Path(__file__).parent).parts[0]
        if folder not in FOLDER_MARKERS:
            raise pytest.UsageError(f"{item.nodeid}: tests live in one of {sorted(FOLDER_MARKERS)}/")
        for marker in FOLDER_MARKERS[folder]:
            item.add_marker(marker)


@pytest.fixture
def kuramoto() -> Path:
    return SCENARIOS / "kuramoto.toml"


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> object:
    """Outside the ``swarm`` marker a test runs in this process, its fixtures included: it may not open a Zenoh
    session or start a program (``git``, for a recording's revision, and ``fc-list``, which matplotlib runs
    once per machine to build its font cache, excepted) — so the quick subset stays quick and honest."""
    if item.get_closest_marker("swarm") is not None:
        return (yield)
    import subprocess

    import zenoh

    def refuse(what: str) -> None:
        raise AssertionError(f"{item.nodeid} {what}: move it to tests/swarm/ (marker swarm)")

    popen_init = subprocess.Popen.__init__

    def guarded_popen(self: subprocess.Popen, args: object, *a: object, **kw: object) -> None:
        argv = [args] if isinstance(args, str | bytes) else list(args)  # type: ignore[call-overload]
        if Path(str(argv[0])).name not in ("git", "fc-list"):
            refuse(f"starts a process ({argv[0]})")
        popen_init(self, args, *a, **kw)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(subprocess.Popen, "__init__", guarded_popen)
        mp.setattr(zenoh, "open", lambda *a, **kw: refuse("opens a Zenoh session"))
        return (yield)
