"""A viewer that attaches mid-run shows the run from t = 0; one on a run that has ended says so and exits.

Black box, as users do it: `gridswarm run` of a 20 s real-time run, `gridswarm view --save` started about 4 s in
(it attaches when its --ready-file appears, a little later still). Everything before that can only have come
from its catch-up. The reading side is no gridswarm code: the .rrd through Rerun's own reader, the run's MCAP
through the official mcap reader and msgpack, the coordinator's references through a plain zenoh-python query.
A 20 Hz step keeps the run lean; K is published at t = 0 and raised at t = 2 s, both before the viewer comes.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader
from rerun.chunk import RrdReader
from support import SCENARIOS, start_run, wait_stepping

pytestmark = pytest.mark.timeout(240)

DURATION_S, DT = 20.0, 0.05
AGENTS = 8
ATTACH_AFTER_S = 4.0  # after the run's epoch the viewer is started


def _open(scenario: Path) -> zenoh.Session:
    bus = tomllib.loads(scenario.read_text())["bus"]
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([bus["rendezvous"]]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def _refs_in_force(session: zenoh.Session, run: str) -> dict[str, Any]:
    """The coordinator's answer on its references key, decoded with msgpack alone."""
    for _ in range(30):  # a fresh session learns the coordinator's queryable a little after opening
        replies = [r.ok.payload.to_bytes() for r in session.get(f"gs/{run}/coord/ref", timeout=5) if r.ok]
        if replies:
            return msgpack.unpackb(replies[0])
        time.sleep(0.1)
    raise AssertionError("the coordinator never answered for its references")


def _recorded(mcap: Path) -> dict[str, list[dict[str, Any]]]:
    """Every msgpack message of the recording by topic, in receive order."""
    out: dict[str, list[dict[str, Any]]] = {}
    with mcap.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding == "msgpack":
                out.setdefault(channel.topic, []).append(msgpack.unpackb(message.data))
    return out


def _series(rrd: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Scalar series of the .rrd, entity → (sim_time s, value), in time order."""
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for chunk in RrdReader(rrd).stream():
        batch = chunk.to_record_batch()
        if "Scalars:scalars" in batch.schema.names and "sim_time" in batch.schema.names:
            t = batch.column("sim_time").cast("int64").to_numpy() / 1e9
            parts.setdefault(chunk.entity_path, []).append((t, batch.column("Scalars:scalars").flatten().to_numpy()))
    out = {}
    for entity, pieces in parts.items():
        t, v = np.concatenate([p[0] for p in pieces]), np.concatenate([p[1] for p in pieces])
        order = np.argsort(t, kind="stable")
        out[entity] = (t[order], v[order])
    return out


def _view(scenario: Path, rrd: Path, report: Path, *extra: str) -> subprocess.Popen[str]:
    """`gridswarm view` of the run, saving what it shows to ``rrd``, as a user would start it."""
    return subprocess.Popen([sys.executable, "-m", "gridswarm", "view", "-s", str(scenario), "--save", str(rrd),
                             "--report", str(report), *extra],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _kill_left(*procs: subprocess.Popen[str] | None) -> None:
    for proc in procs:
        if proc is not None and proc.poll() is None:
            proc.kill()


@pytest.fixture(scope="module")
def late(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("late")
    out = tmp / "run"
    run = start_run(out, SCENARIOS / "kuramoto.toml", 'run.mode="realtime"', f"run.duration={DURATION_S}",
                    f"run.dt={DT}")
    viewer = None
    try:
        wait_stepping(out, 60)
        t_ready = time.monotonic()  # the coordinator announces the epoch 0.5 s ahead of this
        scenario = out / "scenario.toml"
        run_id = tomllib.loads(scenario.read_text())["run"]["name"]
        with _open(scenario) as session:
            time.sleep(max(0.0, t_ready + 1.5 - time.monotonic()))
            early_refs = _refs_in_force(session, run_id)  # ~1 s in: K as the scenario starts, never published
        time.sleep(max(0.0, t_ready + 0.5 + ATTACH_AFTER_S - time.monotonic()))
        viewer = _view(scenario, tmp / "late.rrd", tmp / "viewer.json", "--ready-file", str(tmp / "viewer.ready"))
        _, err = viewer.communicate(timeout=120)
        run.communicate(timeout=60)
    finally:
        _kill_left(viewer, run)
    assert run.returncode == 0 and viewer.returncode == 0, err
    return {"out": out, "run": run_id, "tmp": tmp, "stderr": err, "early_refs": early_refs,
            "report": json.loads((tmp / "viewer.json").read_text()), "recorded": _recorded(out / "run.mcap")}


def test_a_late_viewer_shows_the_run_from_t0(late: dict[str, Any]) -> None:
    run, recorded = late["run"], late["recorded"]
    epoch_ns = recorded[f"gs/{run}/coord/run"][0]["body"]["epoch_ns"]
    attached_s = ((late["tmp"] / "viewer.ready").stat().st_mtime_ns - epoch_ns) / 1e9
    assert ATTACH_AFTER_S <= attached_s < DURATION_S - 1, f"the viewer attached {attached_s:.1f} s into the run"
    assert "caught up on" in late["stderr"], late["stderr"]
    report = late["report"]
    assert report["ended"] and report["dropped"] == {} and report["caught_up"] > 0, report
    series = _series(late["tmp"] / "late.rrd")
    for i in range(1, AGENTS + 1):
        states = recorded[f"gs/{run}/kuramoto/{i}/state"]
        t, phase = series[f"/kuramoto/{i}/state/phase"]
        # every recorded step once, from t = 0: nothing missed before the viewer came, nothing shown twice
        assert t[0] == 0.0 and len(t) == len(states) == round(DURATION_S / DT) + 1, (i, t[:3], len(t))
        assert np.allclose(t, [m["t_sim"] for m in states], atol=1e-9)
        assert np.array_equal(phase, [m["body"]["phase"] for m in states])
    t_k, k = series["/coord/refs/K"]
    assert set(k[t_k == 0.0]) == {0.5} and set(k[np.isclose(t_k, 2.0)]) == {4.0}  # both before the viewer came
    assert t_k[-1] == pytest.approx(DURATION_S) and k[-1] == 4.0  # held to the run's end


def test_the_coordinator_answers_for_the_references_in_force(late: dict[str, Any]) -> None:
    """Real time publishes references at t = 0 and when they change; asked at ~1 s, K is still the first one."""
    refs = late["early_refs"]
    assert refs["type"] == "coord.ref" and refs["t_sim"] == 0.0 and refs["body"]["refs"] == {"K": 0.5}
    published = [(m["t_sim"], m["body"]["refs"]) for m in late["recorded"][f"gs/{late['run']}/coord/ref"]]
    assert published == [(0.0, {"K": 0.5}), (2.0, {"K": 4.0})]


def test_a_viewer_on_an_ended_run_says_so_and_exits(late: dict[str, Any]) -> None:
    scenario, mcap = late["out"] / "scenario.toml", late["out"] / "run.mcap"
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "gridswarm", "view", "-s", str(scenario), "--save",
                           str(late["tmp"] / "ended.rrd"), "--wait-start", "3"],
                          capture_output=True, text=True, timeout=90, check=False)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert "no coordinator on the bus" in lines[0] and f"gridswarm replay {mcap}" in lines[0], lines
    assert lines[-1].startswith("error:") and "did not show up within 3 s" in lines[-1], lines
    assert time.monotonic() - t0 < 60


FORGED_PHASE, FORGED_K = 99.0, 123.0  # impossible values: a phase is in [0, 2π), K is 0.5 then 4.0


def _sniff(session: zenoh.Session, key: str) -> dict[str, Any]:
    """One genuine message off the bus, decoded with msgpack alone — what an attacker on the bus starts from."""
    got: list[bytes] = []
    sub = session.declare_subscriber(key, lambda s: got.append(s.payload.to_bytes()))
    deadline = time.monotonic() + 20
    while not got and time.monotonic() < deadline:
        time.sleep(0.05)
    sub.undeclare()
    assert got, f"nothing heard on {key}"
    return msgpack.unpackb(got[0])


def test_in_a_signed_run_a_late_viewer_takes_its_catch_up_only_from_the_run(tmp_path: Path) -> None:
    """An outsider on the bus answers both catch-up queries (history and references) with forgeries built from
    sniffed messages; the viewer of a signed run takes the recorder's and the coordinator's signed answers only."""
    out = tmp_path / "run"
    run = start_run(out, SCENARIOS / "kuramoto.toml", 'run.mode="realtime"', "run.duration=15", f"run.dt={DT}",
                    "security.hmac=true")
    viewer = None
    try:
        wait_stepping(out, 60)
        scenario = out / "scenario.toml"
        run_id = tomllib.loads(scenario.read_text())["run"]["name"]
        with _open(scenario) as attacker:
            state = _sniff(attacker, f"gs/{run_id}/kuramoto/1/state")
            fake_state = msgpack.packb({**state, "body": {**state["body"], "phase": FORGED_PHASE}})
            refs = _refs_in_force(attacker, run_id)
            fake_refs = msgpack.packb({**refs, "body": {"refs": {**refs["body"]["refs"], "K": FORGED_K}}})

            def history(query: zenoh.Query) -> None:
                query.reply(query.key_expr, msgpack.packb([[f"gs/{run_id}/kuramoto/1/state", time.time_ns(),
                                                           fake_state]]))
                query.drop()

            def references(query: zenoh.Query) -> None:
                query.reply(query.key_expr, fake_refs)
                query.drop()

            answerers = [attacker.declare_queryable(f"gs/{run_id}/recorder/0/history", history),
                         attacker.declare_queryable(f"gs/{run_id}/coord/ref", references)]
            time.sleep(1.0)
            viewer = _view(scenario, tmp_path / "v.rrd", tmp_path / "viewer.json")
            _, err = viewer.communicate(timeout=120)
            for a in answerers:
                a.undeclare()
        run.communicate(timeout=60)
    finally:
        _kill_left(viewer, run)
    assert run.returncode == 0 and viewer.returncode == 0, err
    assert "caught up on" in err, err
    series = _series(tmp_path / "v.rrd")
    t, phase = series["/kuramoto/1/state/phase"]
    assert t[0] == 0.0 and FORGED_PHASE not in phase  # the recorder's history, and only it
    _, k = series["/coord/refs/K"]
    assert FORGED_K not in k and set(k) <= {0.5, 4.0}
    report = json.loads((tmp_path / "viewer.json").read_text())
    assert report["dropped"].get("bad_mac", 0) >= 1, report  # the forged references, counted
