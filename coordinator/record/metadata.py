"""Run metadata stored in every recording: versions, seed, git revision, how Zenoh was configured."""

from __future__ import annotations

import json
import platform
import subprocess
from importlib import metadata as importlib_metadata
from pathlib import Path

from gridswarm.config.scenario import Scenario


def _version(dist: str) -> str:
    try:
        return importlib_metadata.version(dist)
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def git_revision() -> str:
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=False
        )
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 else "unknown"


def run_metadata(scenario: Scenario) -> dict[str, dict[str, str]]:
    """MCAP metadata records (name → str map)."""
    run = scenario.run
    return {
        "gridswarm.run": {
            "run_id": run.name, "family": run.family, "mode": run.mode, "seed": str(run.seed),
            "dt": repr(run.dt), "steps": str(run.steps), "speed": repr(run.speed), "scenario": scenario.source,
        },
        "gridswarm.versions": {
            "gridswarm": _version("gridswarm"), "eclipse-zenoh": _version("eclipse-zenoh"), "mcap": _version("mcap"),
            "numpy": _version("numpy"), "python": platform.python_version(), "git_revision": git_revision(),
        },
        "gridswarm.zenoh": {"bus": json.dumps(scenario.bus.model_dump(mode="json"))},
    }


def scenario_attachment(scenario: Scenario) -> tuple[str, str, bytes]:
    return ("scenario.toml", "application/toml", scenario.text.encode())
