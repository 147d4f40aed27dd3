"""The README and docs/ name files that exist: after a move, a stale path is a failing test, not a reader lost."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from support import ROOT

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
# A path in backticks: folders and a file name with one of the project's extensions; globs (`ch2_*.toml`) and
# placeholders in capitals (`OUT/scenario.toml`) are patterns, not files.
PATH = re.compile(r"`((?:[\w.-]+/)*[\w.*-]+\.(?:py|toml|md|yml|yaml|sh|ino|c))`")
PLACEHOLDER = re.compile(r"(^|/)[A-Z]+(/|$)")


def named_paths(doc: Path) -> list[str]:
    return [m for m in PATH.findall(doc.read_text()) if "*" not in m and not PLACEHOLDER.search(m)]


def exists(name: str) -> bool:
    """A name with a folder is relative to the checkout; a bare file name exists somewhere in it."""
    if "/" in name:
        return (ROOT / name).exists()
    return any(ROOT.glob(f"**/{name}"))


@pytest.mark.parametrize("doc", DOCS, ids=lambda d: d.name)
def test_every_named_file_exists(doc: Path) -> None:
    missing = sorted({name for name in named_paths(doc) if not exists(name)})
    assert not missing, f"{doc.relative_to(ROOT)} names files that do not exist: {missing}"


def test_globs_match_something() -> None:
    for doc in DOCS:
        for name in PATH.findall(doc.read_text()):
            if "*" in name and "/" in name:
                assert list(ROOT.glob(name)), f"{doc.relative_to(ROOT)}: `{name}` matches no file"


# In code and scenario files only paths with a folder count: a bare `run.py` in a comment may be anyone's.
SOURCE_PATH = re.compile(r"(?<![\w/.])((?:[\w.-]+/)+[\w-]+\.(?:py|toml|md|yml|sh|ino|c))\b")
# Paths that code builds at run time or that a test feeds in, not references to the checkout.
NOT_REFERENCES = re.compile(r"^(OUT|run|peers|tests/test_compose\.py$|gridswarm/(coordinator|scenarios)/)")


def test_comments_and_docstrings_name_files_that_exist() -> None:
    # the project's own files: not git's, not build output, not a hidden folder (the peers benchmark's venvs,
    # benchmarks/peers/.venv-*, hold third-party code whose comments name its own files)
    sources = [p for pattern in ("*.py", "*.toml", "*.sh") for p in ROOT.glob(f"**/{pattern}")
               if "build" not in p.relative_to(ROOT).parts
               and not any(part.startswith(".") for part in p.relative_to(ROOT).parts)]
    stale = [f"{src.relative_to(ROOT)}:{i}: {name}"
             for src in sources
             for i, line in enumerate(src.read_text(errors="replace").splitlines(), 1)
             for name in SOURCE_PATH.findall(line)
             if "*" not in name and not NOT_REFERENCES.match(name) and not (ROOT / name).exists()]
    assert not stale, "comments name files that do not exist:\n" + "\n".join(stale)
