"""The peers' own virtual environments, created and filled on first use (so one command works on a fresh machine).

Each peer gets a venv beside this file (``.venv-helics``, ``.venv-mosaik``; git-ignored). numpy is pinned to the
version this interpreter runs, so the peers evaluate the model with the very same numpy as the reference. A stamp
file holds the requirement list a venv was made with; a different list rebuilds it.
"""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class Peer:
    name: str
    requirements: tuple[str, ...]
    min_python: tuple[int, int]  # mosaik 3.7 needs Python ≥ 3.12

    @property
    def venv(self) -> Path:
        return HERE / f".venv-{self.name}"

    @property
    def python(self) -> Path:
        return self.venv / "bin" / "python"


PEERS = {
    "helics": Peer("helics", ("helics==3.6.1", f"numpy=={np.__version__}"), (3, 10)),
    "mosaik": Peer("mosaik", ("mosaik==3.7.1", "mosaik-api-v3==3.0.16", f"numpy=={np.__version__}"), (3, 12)),
}


def _version(python: str) -> tuple[int, int] | None:
    try:
        out = subprocess.run([python, "-c", "import sys; print(*sys.version_info[:2])"], capture_output=True,
                             text=True, timeout=30, check=True).stdout.split()
    except (OSError, subprocess.SubprocessError):
        return None
    return int(out[0]), int(out[1])


def find_python(minimum: tuple[int, int], given: str | None = None) -> str:
    """An interpreter of at least ``minimum``: ``given``, this one, pythonX.Y on PATH, then pyenv's versions."""
    if given:
        if (_version(given) or (0, 0)) < minimum:
            raise RuntimeError(f"{given} is not Python >= {minimum[0]}.{minimum[1]}")
        return given
    names = [f"python3.{m}" for m in range(20, minimum[1] - 1, -1)]
    candidates = [sys.executable, *filter(None, map(shutil.which, names))]
    pyenv = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"
    candidates += sorted(glob.glob(str(pyenv / "3.*" / "bin" / "python")), reverse=True)
    for python in candidates:
        if (_version(python) or (0, 0)) >= minimum:
            return python
    raise RuntimeError(f"no Python >= {minimum[0]}.{minimum[1]} found (PATH, {pyenv}); pass one with --python-312")


def ensure(peer: Peer, log: Callable[[str], None], python: str | None = None) -> Path:
    """The peer's venv interpreter, creating the venv and installing its requirements if needed."""
    stamp = peer.venv / "requirements.txt"
    wanted = "\n".join(peer.requirements)
    if peer.python.exists() and stamp.exists() and stamp.read_text() == wanted:
        return peer.python
    base = find_python(peer.min_python, python)
    log(f"{peer.name}: creating {peer.venv} with {base}, installing {' '.join(peer.requirements)}")
    shutil.rmtree(peer.venv, ignore_errors=True)
    subprocess.run([base, "-m", "venv", str(peer.venv)], check=True)
    pip = [str(peer.python), "-m", "pip", "install", "--quiet", "--disable-pip-version-check"]
    done = subprocess.run([*pip, *peer.requirements], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{peer.name}: pip install failed:\n{done.stderr[-2000:]}")
    stamp.write_text(wanted)
    return peer.python
