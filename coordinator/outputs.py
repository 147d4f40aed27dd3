"""Where commands write: checked before any work, so a bad ``--out`` or ``--save`` is one line, not a traceback
after the run. A folder that already holds a run is not replaced unless asked (``--force``), as ``ros2 bag
record`` refuses an existing bag."""

from __future__ import annotations

import json
import os
from pathlib import Path

from gridswarm.errors import UsageError

RUN_FILES = ("run.mcap", "summary.json")  # what makes a folder a run's: the recording and its summary
REFUSED = "refused"  # a summary's state when the launcher refused the run up front: no run is in its folder
REPLACED = (*RUN_FILES, "recorder.json", "run.rrd", "attack.jsonl", "attack.json")  # a run's own files, by --force


class OutputError(UsageError):
    def __init__(self, flag: str, path: Path, what: str) -> None:
        self.path = path
        super().__init__(f"{flag} {path}: {what}")


def _folder_problem(path: Path) -> str | None:
    """Why ``path`` cannot be a folder this process writes into (it is created if need be); None if it can."""
    if path.exists() and not path.is_dir():
        return "is a file, not a folder"
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return f"cannot be created ({exc.strerror})"
    return None if os.access(path, os.W_OK | os.X_OK) else "is not writable"


def writable_dir(path: Path, flag: str) -> Path:
    """``path`` as a folder this process can write into, created if need be."""
    if (problem := _folder_problem(path)) is not None:
        raise OutputError(flag, path, problem)
    return path


def writable_file(path: Path, flag: str) -> Path:
    """``path`` as a file this process can create or replace (its folder created if need be)."""
    if path.is_dir():
        raise OutputError(flag, path, "is a folder, not a file name")
    if (problem := _folder_problem(path.parent)) is not None:
        raise OutputError(flag, path, f"its folder {path.parent} {problem}")
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(flag, path, "is not writable")
    return path


def _refused(file: Path) -> bool:
    """A summary of a run the launcher refused (nothing ran: a new run may take the folder)."""
    try:
        return file.name == "summary.json" and json.loads(file.read_text()).get("state") == REFUSED
    except (OSError, ValueError, AttributeError):
        return False


def run_folder(path: Path, flag: str, force: bool) -> Path:
    """A folder for a new run: refused if it holds a run already, unless ``force`` (then that run's files go)."""
    held = [name for name in RUN_FILES if (path / name).exists() and not _refused(path / name)] if path.is_dir() else []
    if held and not force:
        raise OutputError(flag, path, f"already holds a run ({', '.join(held)}); name another folder, or pass "
                                      "--force to replace it")
    writable_dir(path, flag)
    for name in REPLACED if held or (path / "summary.json").exists() else ():
        (path / name).unlink(missing_ok=True)
    return path
