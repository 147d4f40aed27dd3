"""The command line as a user meets it, mistakes included: every bad input is one line on stderr naming the
culprit, exit 2 for usage errors and 1 for failures, never a traceback (``--debug`` shows one).

Each case runs ``python -m gridswarm`` as a subprocess on real files; the files are made without project code
(plain text, the official ``mcap`` writer, one real engine run for a recording). Cases run four at a time: each
is an interpreter start of ~1 s, and they share nothing but read-only inputs.
"""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from support import ROOT, SCENARIOS, gridswarm

pytestmark = pytest.mark.timeout(300)
KURAMOTO = SCENARIOS / "kuramoto.toml"


def _inputs(d: Path) -> dict[str, Path]:
    """The files a user gets wrong: not a recording, an empty one, one with no message, misspelt scenarios."""
    (d / "notmcap.mcap").write_text("hello\n")
    (d / "empty.mcap").write_bytes(b"")
    with (d / "hollow.mcap").open("wb") as f:  # a valid MCAP that holds nothing
        writer = Writer(f)
        writer.start()
        writer.finish()
    (d / "afile").write_text("a file, not a folder\n")
    text = KURAMOTO.read_text()
    assert "\n[kuramoto]\n" in text and "\n[refs]\n" in text
    (d / "typo.toml").write_text(text.replace("\n[kuramoto]\n", "\n[kuramato]\n"))
    (d / "ref.toml").write_text(text.replace("\n[refs]\n", "\n[ref]\n"))
    (d / "bogus.toml").write_text(text + "\n[bogus_section]\nx = 1\n")
    return {"typo_line": _line_of(d / "typo.toml", "[kuramato]"), "ref_line": _line_of(d / "ref.toml", "[ref]"),
            "bogus_line": _line_of(d / "bogus.toml", "[bogus_section]")}


def _line_of(path: Path, text: str) -> int:
    return path.read_text().splitlines().index(text) + 1


def _span_s(mcap: Path) -> float:
    """First to last log time of a recording, s, by the official reader."""
    with mcap.open("rb") as f:
        stats = make_reader(f).get_summary().statistics
    return (stats.message_end_time - stats.message_start_time) / 1e9


SECTIONS = "run, bus, timing, record, launch, net, faults, security, refs, timeline, attack, kuramoto"


def _cases(d: Path, lines: dict, span: float) -> list[tuple[list[str], int, str]]:
    """(arguments, exit code, the one line on stderr)."""
    k1 = d / "k1"
    not_mcap = [(["info", f"{d}/notmcap.mcap"]), (["report", f"{d}/notmcap.mcap", "-o", f"{d}/r"]),
                (["replay", f"{d}/notmcap.mcap", "--save", f"{d}/x.rrd"]), (["recover", f"{d}/notmcap.mcap"])]
    empty = "is empty (0 bytes); expected a recording such as OUT/run.mcap"
    return [
        *((args, 2, f"error: {d}/notmcap.mcap: not an MCAP file") for args in not_mcap),
        (["info", f"{d}/empty.mcap"], 2, f"error: {d}/empty.mcap: {empty}"),
        (["report", f"{d}/empty.mcap", "-o", f"{d}/r"], 2, f"error: {d}/empty.mcap: {empty}"),
        (["recover", f"{d}/empty.mcap"], 2, f"error: {d}/empty.mcap: {empty}"),
        (["info", f"{d}/hollow.mcap"], 2, f"error: {d}/hollow.mcap: holds no messages"),
        (["replay", f"{d}/hollow.mcap", "--save", f"{d}/x.rrd"], 2, f"error: {d}/hollow.mcap: holds no messages"),
        (["info", f"{d}/missing.mcap"], 2,
         f"error: Invalid value for 'mcap': file '{d}/missing.mcap' does not exist (see gridswarm info --help)"),
        (["run", str(KURAMOTO), "--mode", "bogus"], 2, "error: Invalid value for '--mode': 'bogus' is not one of "
         "'engine', 'lockstep', 'realtime' (see gridswarm run --help)"),
        (["demo", "--mode", "fast"], 2, "error: Invalid value for '--mode': 'fast' is not one of "
         "'engine', 'lockstep', 'realtime' (see gridswarm demo --help)"),
        (["run", f"{d}/typo.toml", "--out", f"{d}/t"], 2,
         f"error: {d}/typo.toml:{lines['typo_line']}:1: kuramato: unknown section; did you mean [kuramoto]?"),
        (["run", f"{d}/ref.toml", "--out", f"{d}/t"], 2,
         f"error: {d}/ref.toml:{lines['ref_line']}:1: ref: unknown section; did you mean [refs]?"),
        (["run", f"{d}/bogus.toml", "--out", f"{d}/t"], 2, f"error: {d}/bogus.toml:{lines['bogus_line']}:1: "
         f"bogus_section: unknown section; known sections: {SECTIONS}"),
        (["run", str(KURAMOTO), "--set", "tcl.n=3", "--out", f"{d}/t"], 2,
         f"error: {KURAMOTO}: --set tcl.n=3: tcl: the 'tcl' family's table, but run.family is 'kuramoto'"),
        (["run", str(KURAMOTO), "--set", "kuramoto.n=x", "--out", f"{d}/t"], 2, f"error: {KURAMOTO}: --set "
         "kuramoto.n=x: kuramoto.n: Input should be a valid integer, unable to parse string as an integer (got 'x')"),
        (["run", f"{d}/missing.toml", "--out", f"{d}/t"], 2,
         f"error: {d}/missing.toml: cannot read: No such file or directory"),
        (["run", str(KURAMOTO), "--mode", "engine", "--out", str(k1)], 2, f"error: --out {k1}: already holds a run "
         "(run.mcap, summary.json); name another folder, or pass --force to replace it"),
        (["run", str(KURAMOTO), "--mode", "engine", "--out", f"{d}/afile"], 2,
         f"error: --out {d}/afile: is a file, not a folder"),
        (["report", f"{k1}/run.mcap", "-o", f"{d}/afile"], 2, f"error: --out {d}/afile: is a file, not a folder"),
        (["replay", f"{k1}/run.mcap", "--save", f"{d}/afile/x.rrd"], 2,
         f"error: --save {d}/afile/x.rrd: its folder {d}/afile is a file, not a folder"),
        (["replay", f"{k1}/run.mcap", "--save", f"{d}/w.rrd", "--start", "100"], 2,
         f"error: --start 100: expected an offset in [0, {span:.3g}) s, the span of {k1}/run.mcap"),
        (["replay", f"{k1}/run.mcap", "--save", f"{d}/w.rrd", "--start", f"{span / 2:g}", "--end", f"{span / 4:g}"],
         2, f"error: --end {span / 4:g}: expected an offset after --start ({span / 2:g} s)"),
        (["recover", f"{k1}/run.mcap", "--out", str(k1)], 2, f"error: --out {k1}: is a folder, not a file name"),
        (["sweep", str(KURAMOTO), "--grid", "foo=1,2", "--out", f"{d}/sw"], 2,
         f"error: grid axis 'foo': unknown section; known sections: {SECTIONS}"),
        (["sweep", str(KURAMOTO), "--grid", "kuramato.coupling=1,2", "--out", f"{d}/sw"], 2,
         "error: grid axis 'kuramato.coupling': unknown section; did you mean [kuramoto]?"),
        (["sweep", str(KURAMOTO), "--grid", "delay=fast", "--out", f"{d}/sw"], 2,
         "error: grid axis delay: cannot read value 'fast' (e.g. 250ms, 10%, 0.5)"),
        (["compose", str(KURAMOTO), "--out", f"{d}/dc.yml", "--context", "nowhere"], 2,
         f"error: --context nowhere: {d}/nowhere/docker/Dockerfile does not exist; pass --context with the "
         "gridswarm checkout (the folder holding docker/Dockerfile), relative to the compose file"),
        (["reproduce", "ch9"], 2, "error: Invalid value for 'chapter': 'ch9' is not one of 'ch2', 'ch3', 'ch4' "
         "(see gridswarm reproduce --help)"),
        (["attack", "run", "--index", "first"], 2, "error: Invalid value for '--index': Input should be a valid "
         "integer, unable to parse string as an integer (see gridswarm attack run --help)"),
        (["run", str(KURAMOTO), "--froce"], 2,
         "error: No such option: --froce (Possible options: --force, --mode) (see gridswarm run --help)"),
    ]


def _run(args: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "gridswarm", *args], capture_output=True, text=True, timeout=120,
                          check=False, cwd=ROOT, env={**os.environ, "COLUMNS": "200"})


def test_every_bad_input_is_one_line_naming_the_culprit(tmp_path: Path) -> None:
    lines = _inputs(tmp_path)
    first = gridswarm("run", str(KURAMOTO), "--mode", "engine", "--out", str(tmp_path / "k1"))  # a real recording
    assert "Traceback" not in first.stderr
    cases = _cases(tmp_path, lines, _span_s(tmp_path / "k1" / "run.mcap"))
    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(_run, [args for args, _, _ in cases]))
    wrong = []
    for (args, code, line), proc in zip(cases, results, strict=True):
        said = proc.stderr.strip()
        if (proc.returncode, said) != (code, line) or "Traceback" in proc.stderr:
            wrong.append(f"gridswarm {' '.join(args)}\n  expected {code}: {line}\n  got      {proc.returncode}: {said}")
    assert not wrong, "\n".join(wrong)
    assert not (tmp_path / "t").exists() and not (tmp_path / "sw").exists()  # refused before any work


def test_force_replaces_a_run_and_debug_shows_the_traceback(tmp_path: Path) -> None:
    out = tmp_path / "k1"
    gridswarm("run", str(KURAMOTO), "--mode", "engine", "--out", str(out))
    before = (out / "summary.json").read_text()
    again = gridswarm("run", str(KURAMOTO), "--mode", "engine", "--out", str(out), "--force")
    assert "Traceback" not in again.stderr and (out / "summary.json").read_text() != before  # a new run id
    (tmp_path / "notmcap.mcap").write_text("hello\n")
    debug = _run(["--debug", "info", str(tmp_path / "notmcap.mcap")])
    assert debug.returncode == 2 and "Traceback" in debug.stderr
    assert debug.stderr.strip().splitlines()[-1] == f"error: {tmp_path}/notmcap.mcap: not an MCAP file"


def test_compose_elsewhere_builds_from_the_checkout(tmp_path: Path) -> None:
    """A compose file written outside the checkout points its build context back at it, so `docker compose build`
    finds docker/Dockerfile."""
    import yaml

    out = tmp_path / "deploy" / "dc.yml"
    gridswarm("compose", str(KURAMOTO), "--out", str(out))
    services = yaml.safe_load(out.read_text())["services"]
    contexts = {s["build"]["context"] for s in services.values() if "build" in s}
    assert len(contexts) == 1
    assert (out.parent / contexts.pop() / "docker" / "Dockerfile").is_file()


def test_a_read_only_output_folder_is_one_line(tmp_path: Path) -> None:
    """--out / --save on a read-only file system (a tmpfs mounted ro): refused before any work."""
    ro = tmp_path / "ro"
    ro.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(ro)], capture_output=True,
                             text=True, check=False)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a read-only tmpfs here: {mounted.stderr.strip()}")
    try:
        gridswarm("run", str(KURAMOTO), "--mode", "engine", "--out", str(tmp_path / "k1"))
        cases = [
            (["run", str(KURAMOTO), "--mode", "engine", "--out", f"{ro}/run"],
             f"error: --out {ro}/run: cannot be created (Read-only file system)"),
            (["report", f"{tmp_path}/k1/run.mcap", "-o", f"{ro}/report"],
             f"error: --out {ro}/report: cannot be created (Read-only file system)"),
            (["replay", f"{tmp_path}/k1/run.mcap", "--save", f"{ro}/k1.rrd"],
             f"error: --save {ro}/k1.rrd: its folder {ro} is not writable"),
            (["compose", str(KURAMOTO), "--out", f"{ro}/dc.yml"],
             f"error: --out {ro}/dc.yml: its folder {ro} is not writable"),
        ]
        with ThreadPoolExecutor(4) as pool:
            results = list(pool.map(_run, [args for args, _ in cases]))
        for (args, line), proc in zip(cases, results, strict=True):
            assert (proc.returncode, proc.stderr.strip()) == (2, line), (args, proc.stderr)
    finally:
        subprocess.run(["umount", str(ro)], check=True)
