"""A command whose optional dependency is missing says, in one line, which extra brings it and how to install it;
the extras are read from the installed package's metadata, so they follow pyproject.toml."""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

import pytest
from support import ROOT

from gridswarm import extras
from gridswarm.coordinator import cli


def _missing(name: str) -> ModuleNotFoundError:
    return ModuleNotFoundError(f"No module named {name!r}", name=name)


@pytest.mark.parametrize(("module", "extra"), [("rerun", "view"), ("rerun.blueprint", "view"),
                                               ("matplotlib.pyplot", "report"), ("andes", "thesis")])
def test_an_optional_module_names_its_extra_and_the_install_command(module: str, extra: str,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(extras, "DOCKER_MARK", Path("/nonexistent/.dockerenv"))
    hint = extras.missing_extra(_missing(module))
    assert hint is not None and "\n" not in hint
    assert hint.endswith(f"pip install 'gridswarm[{extra}]'")


def test_inside_a_container_it_says_how_to_build_the_image(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (mark := tmp_path / ".dockerenv").touch()
    monkeypatch.setattr(extras, "DOCKER_MARK", mark)
    assert "--build-arg EXTRAS=view" in (extras.missing_extra(_missing("rerun")) or "")


@pytest.mark.parametrize("module", ["numpy", "zenoh", "no_such_module_anywhere", ""])
def test_a_core_or_unknown_module_is_no_extra_and_the_error_stands(module: str) -> None:
    assert extras.missing_extra(_missing(module)) is None


def test_every_requirement_of_an_extra_is_found_in_that_extra() -> None:
    optional = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for extra in ("view", "report", "thesis"):
        for req in optional[extra]:
            name = re.match(r"[A-Za-z0-9._-]+", req).group(0)  # type: ignore[union-attr]
            if name != "gridswarm":
                assert extras.extra_for(name) == extra, (req, extra)


def test_the_cli_prints_the_hint_in_one_line_and_exits_1(monkeypatch: pytest.MonkeyPatch,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    for name in [m for m in sys.modules if m == "rerun" or m.startswith(("rerun.", "gridswarm.coordinator.view."))]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "rerun", None)  # `import rerun` now fails as if it were not installed
    monkeypatch.setattr(extras, "DOCKER_MARK", Path("/nonexistent/.dockerenv"))
    monkeypatch.setattr(sys, "argv", ["gridswarm", "view", "--web", "--run", "r", "--family", "kuramoto"])
    with pytest.raises(SystemExit) as exit_:
        cli.main()
    assert exit_.value.code == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'gridswarm[view]'" in err, err
