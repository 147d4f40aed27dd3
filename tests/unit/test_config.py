"""Scenario loading: overrides, and errors that name the file, the field path and what was expected."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gridswarm.bus import zenoh_config
from gridswarm.config.scenario import load_scenario
from gridswarm.errors import ConfigError
from gridswarm.timeline import refs_at, step_refs

pytestmark = pytest.mark.timeout(30)


def test_shipped_scenario_loads(kuramoto: Path) -> None:
    sc = load_scenario(kuramoto)
    assert sc.run.family == "kuramoto" and sc.run.steps == 400 and sc.bus.mode == "peer"
    assert "[kuramoto]" in sc.text


def test_overrides_take_toml_values_and_bare_words(kuramoto: Path) -> None:
    sc = load_scenario(kuramoto, ["run.seed=11", "run.mode=engine", "kuramoto.n=5", "timing.join_timeout_s=3.5"])
    assert (sc.run.seed, sc.run.mode, sc.family_params()["n"], sc.timing.join_timeout_s) == (11, "engine", 5, 3.5)


@pytest.mark.parametrize(
    ("override", "path", "words"),
    [
        ("run.dt=-1", "run.dt", "greater than 0"),
        ("run.mode=warp", "run.mode", "lockstep"),
        ("run.colour=1", "run.colour", "unknown field"),
        ("kuramoto.n=1", "kuramoto.n", "greater than or equal to 2"),
        ("kuramoto.graph=star", "kuramoto.graph", "all"),
        ("bus.mode=mesh", "bus.mode", "peer"),
    ],
)
def test_errors_name_file_path_and_expectation(kuramoto: Path, override: str, path: str, words: str) -> None:
    with pytest.raises(ConfigError) as caught:
        load_scenario(kuramoto, [override])
    text = str(caught.value)
    assert str(kuramoto) in text and path in text and words in text


def test_unknown_family_and_bad_toml(tmp_path: Path, kuramoto: Path) -> None:
    with pytest.raises(Exception, match="unknown device family 'ufo'"):
        load_scenario(kuramoto, ["run.family=ufo"])
    bad = tmp_path / "bad.toml"
    bad.write_text("[run\nname=")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_scenario(tmp_path / "absent.toml")


def test_timeline_references(kuramoto: Path) -> None:
    sc = load_scenario(kuramoto)
    assert refs_at(sc, 1.99) == {"K": 0.5} and refs_at(sc, 2.0) == {"K": 4.0}
    # the step from k-1 to k uses the references in force at t_{k-1}
    assert step_refs(sc, 200) == {"K": 0.5} and step_refs(sc, 201) == {"K": 4.0}


def test_sessions_run_without_zenohs_shared_memory_unless_a_json5_config_is_given(kuramoto: Path) -> None:
    """Shared memory maps a pool per process and one per peer it hears: RSS that buys no speed here."""
    plain = load_scenario(kuramoto)
    assert json.loads(zenoh_config(plain.bus, "member").get_json("transport/shared_memory/enabled")) is False
    given = load_scenario(kuramoto, ['bus.json5={mode: "peer"}'])
    assert json.loads(zenoh_config(given.bus, "member").get_json("transport/shared_memory/enabled")) is True


def test_the_rendezvous_port_is_drawn_below_the_kernels_ephemeral_ports() -> None:
    """A port the kernel hands out (``bind(0)``, any outgoing connection) can be taken between the draw and the
    coordinator's listen: the launcher's endpoint comes from below that range, free when drawn."""
    import socket

    from gridswarm.bus import LISTEN_PORTS_FROM, free_tcp_endpoint

    low = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    ports = {int(free_tcp_endpoint().rsplit(":", 1)[1]) for _ in range(20)}
    assert all(LISTEN_PORTS_FROM <= p < low for p in ports) and len(ports) > 10  # drawn, not one fixed port
    held = socket.socket()
    held.bind(("127.0.0.1", min(ports)))  # still free: nothing listens there yet
    held.close()
