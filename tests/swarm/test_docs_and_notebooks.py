"""The documentation builds with no warning (``mkdocs build --strict``: the API reference from the docstrings),
and the example notebooks run end to end in a real Jupyter kernel, as a reader runs them — so neither rots."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient
from support import ROOT

NOTEBOOKS = sorted((ROOT / "examples").glob("*.ipynb"))


def test_the_docs_build_with_no_warning(tmp_path: Path) -> None:
    built = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path)],
                           cwd=ROOT, capture_output=True, text=True, timeout=300,
                           env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert built.returncode == 0, built.stderr
    assert "WARNING" not in built.stderr, built.stderr
    reference = (tmp_path / "api" / "index.html").read_text()
    for name in ("gridswarm.api.runs.run", "gridswarm.api.recording.Run.series", "gridswarm.api.sweeps.sweep",
                 "gridswarm.api.scenario.Scenario.set"):
        assert f'id="{name}"' in reference, name  # each documented from its docstring


def test_there_are_the_two_example_notebooks() -> None:
    assert [p.name for p in NOTEBOOKS] == ["kundur_case1.ipynb", "tcl_load_following_sweep.ipynb"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_a_notebook_runs_end_to_end(path: Path, tmp_path: Path) -> None:
    nb = nbformat.read(path, as_version=4)
    assert not any(cell.get("outputs") for cell in nb.cells if cell.cell_type == "code"), "stored with outputs"
    NotebookClient(nb, timeout=240, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    assert any("image/png" in o.get("data", {}) for o in outputs), "no figure drawn"
