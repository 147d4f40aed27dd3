"""GRIDSWARM_* variables: what each maps to, how bad values are reported, the precedence against the scenario and
the command line, the documented table, and the same variables driving `gridswarm run`."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support import ROOT, SCENARIOS, summary

from gridswarm.bus import free_tcp_endpoint
from gridswarm.config.environ import EnvConfig, child_environ, load, markdown_table, out_dir, scenario_args
from gridswarm.errors import ConfigError

pytestmark = pytest.mark.timeout(120)  # a cap for a loaded machine


def test_each_variable_maps_to_its_override() -> None:
    env = EnvConfig.from_environ({
        "GRIDSWARM_ROUTER": "tcp/router:7447", "GRIDSWARM_RUN_ID": "exp-1", "GRIDSWARM_MODE": "realtime",
        "GRIDSWARM_SET": "kuramoto.n=12; run.duration=0.5;", "GRIDSWARM_OUT": "/data/exp-1", "HOME": "/root",
    })
    assert env.overrides() == ['bus.mode=client', 'bus.rendezvous="tcp/router:7447"', 'run.name="exp-1"',
                               "run.mode=realtime", "kuramoto.n=12", "run.duration=0.5"]
    assert out_dir(None, Path("gridswarm-run"), {"GRIDSWARM_OUT": "/data/x"}) == Path("/data/x")
    assert out_dir(Path("mine"), None, {"GRIDSWARM_OUT": "/data/x"}) == Path("mine")
    assert EnvConfig.from_environ({"GRIDSWARM_ROUTER": " ", "GRIDSWARM_SET": ""}).overrides() == []  # empty = unset


@pytest.mark.parametrize(
    ("variable", "value", "complaint"),
    [
        ("GRIDSWARM_ROUTER", "router:7447", "tcp/router:7447"),
        ("GRIDSWARM_RUN_ID", "my run", "letters, digits"),
        ("GRIDSWARM_MODE", "fast", "lockstep"),
        ("GRIDSWARM_SET", "kuramoto.n", "dotted.key=value"),
        ("GRIDSWARM_SCENARIO", "no-such-scenario", "no shipped scenario"),
    ],
)
def test_a_bad_value_names_its_variable(variable: str, value: str, complaint: str) -> None:
    with pytest.raises(ConfigError) as err:
        scenario_args(None, None, {"GRIDSWARM_SCENARIO": "demo", variable: value})
    assert variable in str(err.value) and complaint in str(err.value)


def test_scenario_file_then_environment_then_command_line() -> None:
    environ = {"GRIDSWARM_SCENARIO": "demo", "GRIDSWARM_SET": "kuramoto.n=9;kuramoto.coupling=0.7",
               "GRIDSWARM_RUN_ID": "env-run", "GRIDSWARM_ROUTER": "tcp/127.0.0.1:7999"}
    sc = load(None, ["kuramoto.n=3"], environ)
    assert Path(sc.source).name == "demo.toml"  # the shipped scenario, by name
    assert sc.family_params()["n"] == 3  # the command line wins
    assert sc.family_params()["coupling"] == 0.7  # the environment beats the file (0.2)
    assert sc.family_params()["omega_std"] == 0.4  # the file where nobody overrides
    assert (sc.run.name, sc.bus.mode, sc.bus.rendezvous) == ("env-run", "client", "tcp/127.0.0.1:7999")
    assert scenario_args(SCENARIOS / "kuramoto.toml", None, environ)[0] == SCENARIOS / "kuramoto.toml"
    with pytest.raises(ConfigError, match="GRIDSWARM_SCENARIO"):
        scenario_args(None, None, {})


def test_children_of_the_launcher_see_no_gridswarm_variables() -> None:
    env = child_environ({"GRIDSWARM_RUN_ID": "x", "GRIDSWARM_SET": "a=1", "PATH": "/bin", "GRIDSWARMX": "kept"})
    assert env == {"PATH": "/bin", "GRIDSWARMX": "kept"}


def test_the_documented_table_is_the_code() -> None:
    assert markdown_table() in (ROOT / "docs" / "docker.md").read_text()


# -- the launcher reads the same variables --------------------------------------------------------------------------


@pytest.fixture
def integrated() -> None:
    """`gridswarm run` documents the GRIDSWARM_* variables it reads (coordinator/cli.py)."""
    import typer

    from gridswarm.coordinator import cli

    helps = " ".join(str(getattr(p, "help", "") or "") for p in typer.main.get_command(cli.app).commands["run"].params)
    if "GRIDSWARM_SCENARIO" not in helps:
        pytest.fail("`gridswarm run` no longer documents GRIDSWARM_SCENARIO")


def _run_with(environ: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    base = {k: v for k, v in os.environ.items() if not k.startswith("GRIDSWARM_")}
    return subprocess.run([sys.executable, "-m", "gridswarm", "run", *args], env={**base, **environ},
                          capture_output=True, text=True, timeout=80, check=False)


@pytest.mark.usefixtures("integrated")
def test_the_launcher_takes_scenario_out_and_overrides_from_the_environment(tmp_path: Path) -> None:
    out = tmp_path / "engine"
    proc = _run_with({"GRIDSWARM_SCENARIO": "demo", "GRIDSWARM_OUT": str(out), "GRIDSWARM_MODE": "engine",
                      "GRIDSWARM_SET": "kuramoto.n=3;run.duration=0.2", "GRIDSWARM_RUN_ID": "envrun"})
    assert proc.returncode == 0, proc.stderr
    s = summary(out)
    assert s["mode"] == "engine" and len(s["agents"]) == 3 and s["steps"] == 20
    assert s["run_id"].startswith("envrun-")  # the launcher keeps run ids unique


@pytest.mark.usefixtures("integrated")
def test_the_launcher_joins_a_router_named_by_gridswarm_router(tmp_path: Path) -> None:
    endpoint = free_tcp_endpoint()
    router = subprocess.Popen([sys.executable, "-m", "gridswarm", "router", "--listen", endpoint],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert router.stdout is not None and "listening on" in router.stdout.readline()
        out = tmp_path / "client"
        t0 = time.monotonic()
        proc = _run_with({"GRIDSWARM_ROUTER": endpoint, "GRIDSWARM_SET": "kuramoto.n=3;run.duration=0.2"},
                         str(SCENARIOS / "demo.toml"), "--out", str(out))
        assert proc.returncode == 0, proc.stderr
        s = summary(out)
        assert s["state"] == "done" and all(a["steps"] == 20 for a in s["agents"])
        assert "router" not in s["processes"]  # it used ours instead of starting its own
        assert router.poll() is None and time.monotonic() - t0 < 80
    finally:
        router.send_signal(signal.SIGINT)
        router.wait(timeout=10)
