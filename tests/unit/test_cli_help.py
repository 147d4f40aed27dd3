"""Every command's help as a user reads it: plain text with an example, flags without type tags, markup left as
written; and the root's --version / -h. Help needs no process, so typer's runner reads it in this one."""

from __future__ import annotations

from importlib.metadata import version

import pytest
from typer.main import get_command
from typer.testing import CliRunner

from gridswarm.coordinator.cli import app


def _paths(command: object, path: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    subs = getattr(command, "commands", None)
    if subs is None:
        return [path]
    return [p for name, sub in subs.items() for p in _paths(sub, (*path, name))]


COMMANDS = _paths(get_command(app))


def test_every_command_is_listed() -> None:
    assert {p[0] for p in COMMANDS} >= {"run", "demo", "replay", "report", "info", "reproduce", "sweep", "recover",
                                        "compose", "view", "attack", "net", "bridge"}


@pytest.mark.parametrize("path", COMMANDS, ids=" ".join)
def test_help_has_an_example_and_no_type_tags(path: tuple[str, ...]) -> None:
    result = CliRunner().invoke(app, [*path, "-h"])
    assert result.exit_code == 0, result.output
    example = result.output.split("Example:", 1)
    assert len(example) == 2 and f"gridswarm {' '.join(path)}" in example[1], result.output
    assert "<bool>" not in result.output and "<list[" not in result.output


def test_help_keeps_brackets_and_the_root_says_its_version() -> None:
    assert "[[attack]] entry N" in CliRunner().invoke(app, ["attack", "run", "--help"]).output
    got = CliRunner().invoke(app, ["--version"])
    assert got.exit_code == 0 and got.output.strip() == f"gridswarm {version('gridswarm')}"
