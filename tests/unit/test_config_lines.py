"""Scenario errors name the file, the line and column, and the field — or the ``--set`` a bad value came from.

Each case plants one mistake in an otherwise valid scenario on a line marked ``# <-``; the expected position is
found from that marker (never typed in), so the test checks the locator against the text itself.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

import pytest
from support import SCENARIOS

from gridswarm.config.locate import locate, nearest
from gridswarm.config.scenario import load_scenario
from gridswarm.errors import ConfigError

pytestmark = pytest.mark.timeout(30)

HEAD = """# a scenario with one mistake
[run]
name = "lines"
family = "kuramoto"
dt = 0.01
duration = 1.0
"""
KURAMOTO = """
[kuramoto]
n = 4
graph = "all"
"""

CASES: dict[str, tuple[str, str, str]] = {
    # name: (scenario text, field path, words of the message)
    "unknown field": (HEAD + 'colour = "red"  # <-\n' + KURAMOTO, "run.colour", "unknown field"),
    "wrong type": (HEAD.replace("dt = 0.01", 'dt = "fast"  # <-') + KURAMOTO, "run.dt", "valid number"),
    "out of range": (HEAD + "seed = -4  # <-\n" + KURAMOTO, "run.seed", "greater than or equal to 0"),
    "bad literal": (HEAD + 'mode = "warp"  # <-\n' + KURAMOTO, "run.mode", "'lockstep'"),
    "family table, out of range": (HEAD + "\n[kuramoto]\n  n = 1  # <-\n", "kuramoto.n", "greater than or equal to 2"),
    "family table, unknown field": (HEAD + KURAMOTO + "wobble = 2  # <-\n", "kuramoto.wobble", "unknown field"),
    "family table, not a table": (HEAD.replace("[run]", "kuramoto = 5  # <-\n[run]"), "kuramoto", "must be a table"),
    "unknown family": (HEAD.replace('family = "kuramoto"', 'family = "ufo"  # <-'), "run.family", "'ufo'"),
    "missing field: the table header": (
        HEAD.replace("[run]", "[run]  # <-").replace("dt = 0.01\n", "") + KURAMOTO, "run.dt", "missing required",
    ),
    "missing table: line 1": ("# <-\n" + KURAMOTO, "run", "missing required"),
    "dotted key": (HEAD + KURAMOTO + "[timing]\n   join_timeout_s = 0  # <-\n", "timing.join_timeout_s",
                   "greater than 0"),
    "second array-of-tables entry": (
        HEAD + KURAMOTO + '[[timeline]]\nt = 1.0\nset = { K = 1.0 }\n[[timeline]]\nt = -1.0  # <-\n',
        "timeline.1.t", "greater than or equal to 0",
    ),
    "inline table": (HEAD + KURAMOTO + "[[timeline]]\nt = 1.0\nset = { K = nan }  # <-\n", "timeline.0.set",
                     "finite"),
    "nested table in a table array": (
        HEAD + KURAMOTO + '[net]\nmode = "emulated"\n[[net.links]]\nloss = 0.1\n[[net.links]]\n'
        "burst = { p_enter = 0.1, p_leave = 7 }  # <- p_leave\n",
        "net.links.1.burst.p_leave", "less than or equal to 1",
    ),
    "multi-line string before the error": (
        HEAD.replace('name = "lines"', 'name = """lines"""') + '[bus]\njson5 = """\n{ mode: "peer",\n}"""\n'
        'mode = "mesh"  # <-\n' + KURAMOTO, "bus.mode", "'peer'",
    ),
}


def _marked(text: str) -> tuple[int, int]:
    """(line, column) of the line marked ``# <-``: of the key named after the marker, else its first non-blank
    character (a comment-only line stands for the whole file: column 1)."""
    for n, line in enumerate(text.splitlines(), start=1):
        if "# <-" in line:
            named = line.partition("# <-")[2].split()
            if named:
                return n, line.index(named[0]) + 1
            return n, 1 if line.lstrip().startswith("#") else len(line) - len(line.lstrip()) + 1
    raise AssertionError("no marked line")


def _error(path: Path, overrides: list[str] | None = None) -> str:
    with pytest.raises(ConfigError) as caught:
        load_scenario(path, overrides)
    return str(caught.value)


@pytest.mark.parametrize("case", list(CASES))
def test_each_error_names_file_line_column_and_field(tmp_path: Path, case: str) -> None:
    text, field, words = CASES[case]
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    message = _error(path)
    line, col = _marked(text)
    assert f"{path}:{line}:{col}: {field}: " in message, message
    assert words in message, message


def test_an_array_element_is_placed_at_its_own_column(tmp_path: Path) -> None:
    text = HEAD + KURAMOTO + '[net]\nmode = "emulated"\n[[net.links]]\ndown = [[0.0, 1.0], [2.0, "x"]]\n'
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    row = 'down = [[0.0, 1.0], [2.0, "x"]]'
    line, col = text.splitlines().index(row) + 1, row.index('"x"') + 1
    assert f"{path}:{line}:{col}: net.links.0.down.1.1: " in _error(path)


def test_several_errors_each_get_their_line(tmp_path: Path) -> None:
    text = HEAD.replace("dt = 0.01", "dt = -1") + "seed = -2\n" + KURAMOTO.replace("n = 4", "n = 0")
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    message = _error(path)
    lines = text.splitlines()
    # run's problems are reported together; the family's table is checked once the run validates
    assert f"{path}:{lines.index('dt = -1') + 1}:1: run.dt: " in message
    assert f"{path}:{lines.index('seed = -2') + 1}:1: run.seed: " in message
    fixed = tmp_path / "fixed.toml"
    fixed.write_text(HEAD + KURAMOTO.replace("n = 4", "n = 0"))
    assert f"{fixed}:{HEAD.count(chr(10)) + 3}:1: kuramoto.n: " in _error(fixed)


@pytest.mark.parametrize(
    ("override", "field", "words"),
    [
        ("run.dt=abc", "run.dt", "valid number"),
        ("kuramoto.n=1", "kuramoto.n", "greater than or equal to 2"),
        ("run.colour=1", "run.colour", "unknown field"),
        ("net.links=[{ loss = 2.0 }]", "net.links.0.loss", "less than or equal to 1"),
    ],
)
def test_a_bad_override_says_it_came_from_set(tmp_path: Path, override: str, field: str, words: str) -> None:
    path = tmp_path / "scenario.toml"
    path.write_text(HEAD + KURAMOTO)
    message = _error(path, ["run.seed=3", override])
    assert f"--set {override}: {field}: " in message and words in message, message
    assert message.startswith(f"{path}: --set {override}: ")  # one line: the file as the source, no line blamed
    assert "\n" not in message and not re.search(rf"{re.escape(str(path))}:\d", message)


def test_an_override_and_a_file_error_are_told_apart(tmp_path: Path) -> None:
    path = tmp_path / "scenario.toml"
    path.write_text(HEAD + "seed = -1\n" + KURAMOTO)
    message = _error(path, ["run.speed=-2"])
    assert f"{path}:{HEAD.count(chr(10)) + 1}:1: run.seed: " in message
    assert "--set run.speed=-2: run.speed: " in message


def test_malformed_override_and_bad_toml(tmp_path: Path) -> None:
    path = tmp_path / "scenario.toml"
    path.write_text(HEAD + KURAMOTO)
    assert "--set run.name.x=1: run.name.x: 'name' is not a table" in _error(path, ["run.name.x=1"])
    assert "--set run.dt: run.dt: expected dotted.key=value" in _error(path, ["run.dt"])
    path.write_text(HEAD + "seed = = 3\n")
    assert f"{path}:{HEAD.count(chr(10)) + 1}:8: not valid TOML" in _error(path)


def _leaves(node: Any, path: str = "") -> list[tuple[str, str]]:
    """(dotted path, last key) of every table key in ``node``, through arrays of tables."""
    out: list[tuple[str, str]] = []
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else []
    for k, v in items:
        p = f"{path}.{k}" if path else str(k)
        if isinstance(k, str):
            out.append((p, k))
        out += _leaves(v, p)
    return out


@pytest.mark.parametrize("scenario", sorted((SCENARIOS).glob("*.toml")),
                         ids=lambda p: p.name)
def test_every_key_of_every_shipped_scenario_is_located_at_its_name(scenario: Path) -> None:
    text = scenario.read_text()
    spots = locate(text)
    lines = text.splitlines()
    leaves = _leaves(tomllib.loads(text))
    assert leaves
    for path, key in leaves:
        assert path in spots, path
        line, col = spots[path]
        at = lines[line - 1][col - 1:]
        # the key itself, the start of its dotted key, or the header of the table it names
        assert at.startswith(key) or at.startswith("[") or re.match(r"[\w\"'-]+\s*\.", at), (path, line, at)
    assert nearest(spots, "run.no.such.field") == spots["run"]
