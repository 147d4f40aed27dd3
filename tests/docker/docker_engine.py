"""The real Docker engine as the tests drive it: the `docker` CLI, Docker Compose v2 (the compose-go wheel's
binary), projects torn down with ``down -v`` however a test ends, and recordings read back with the official
mcap reader and msgpack only — no gridswarm code on the reading side."""

from __future__ import annotations

import contextlib
import importlib.metadata
import json
import os
import shutil
import subprocess
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
from mcap.reader import make_reader
from support import ROOT

INSTALL = ("apt-get install docker.io debootstrap && dockerd &   "
           "(Debian's Docker Engine; the tests build their own base image, see docs/docker.md)")
IMAGE = "gridswarm-test:latest"  # test images: a developer's own gridswarm:latest stays as it is
VIEWER_IMAGE = "gridswarm-test-viewer:latest"
STAND_IN = ROOT / "docker" / "stand-in" / "make-base.sh"


@dataclass(frozen=True)
class Images:
    """The session's images: the base they were built on, the runtime image and the viewer image."""

    base: str
    runtime: str
    viewer: str


def compose_binary() -> Path:
    """The Docker Compose v2 binary inside the compose-go wheel. Its `docker-compose` console script wraps the
    binary but drops the exit code (always 0), so tests call the binary itself."""
    dist = importlib.metadata.distribution("compose-go")
    found = next(f for f in dist.files or [] if f.name == "docker-compose" and f.parent.name == "compose")
    return Path(dist.locate_file(found))


def clean_environ() -> dict[str, str]:
    """This environment less what compose would interpolate: a developer's own GRIDSWARM_* or NETEM exports
    must not change the files under test."""
    return {k: v for k, v in os.environ.items() if not k.startswith(("GRIDSWARM_", "NETEM", "COMPOSE_"))}


def docker(*args: str, timeout: float = 120, check: bool = True, text: bool = True,
           ) -> subprocess.CompletedProcess[Any]:
    proc = subprocess.run(["docker", *args], capture_output=True, text=text, timeout=timeout, check=False)
    if check and proc.returncode != 0:
        raise AssertionError(f"docker {' '.join(args)} exited {proc.returncode}: {proc.stderr}")
    return proc


def engine_version() -> str:
    """The engine's version, or an AssertionError saying how to install one (a missing engine fails)."""
    if shutil.which("docker") is None:
        raise AssertionError(f"no docker command: {INSTALL}")
    proc = docker("version", "--format", "{{.Server.Version}}", timeout=30, check=False)
    if proc.returncode != 0:
        raise AssertionError(f"no Docker engine answers ({proc.stderr.strip()}): {INSTALL}")
    return proc.stdout.strip()


def image_size_mb(image: str) -> float:
    return int(docker("image", "inspect", "--format", "{{.Size}}", image).stdout) / 1e6


def hostnames(containers: list[str]) -> set[str]:
    return {docker("inspect", "--format", "{{.Config.Hostname}}", c).stdout.strip() for c in containers}


class Project:
    """One compose project of docker-compose.yml (its own name, so a user's `gridswarm` project is untouched)."""

    def __init__(self, name: str, env: dict[str, str], profiles: tuple[str, ...] = ()) -> None:
        self.name = name
        self.env = {**clean_environ(), "GRIDSWARM_IMAGE": IMAGE, "GRIDSWARM_VIEWER_IMAGE": VIEWER_IMAGE, **env}
        self.profiles = [arg for p in profiles for arg in ("--profile", p)]

    def compose(self, *args: str, timeout: float = 300, check: bool = True) -> subprocess.CompletedProcess[str]:
        argv = [str(compose_binary()), "-f", str(ROOT / "docker-compose.yml"), "--project-directory", str(ROOT),
                "-p", self.name, *self.profiles, *args]
        proc = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, env=self.env, check=False)
        if check and proc.returncode != 0:
            raise AssertionError(f"docker compose {' '.join(args)} exited {proc.returncode}:\n{proc.stderr[-3000:]}")
        return proc

    def containers(self, service: str) -> list[str]:
        return self.compose("ps", "-a", "-q", service).stdout.split()

    def logs(self, service: str) -> str:
        return self.compose("logs", "--no-color", service, check=False).stdout

    def exit_code(self, service: str) -> int:
        (container,) = self.containers(service)
        return int(docker("inspect", "--format", "{{.State.ExitCode}}", container).stdout)


@contextlib.contextmanager
def project(name: str, env: dict[str, str], profiles: tuple[str, ...] = ()) -> Iterator[Project]:
    """A compose project, removed with its volumes (``down -v``) however the block ends."""
    proj = Project(name, env, profiles)
    try:
        yield proj
    finally:
        proj.compose("down", "-v", "--remove-orphans", "--timeout", "5", check=False)


def engine_recording(image: str, dest: Path, *sets: str) -> Path:
    """The image's in-process engine on its default scenario with ``sets``; its run.mcap copied to ``dest``."""
    overrides = " ".join(f"--set {s}" for s in sets)
    script = f"gridswarm run --mode engine --out /tmp/engine {overrides} >/dev/null && cat /tmp/engine/run.mcap"
    proc = docker("run", "--rm", "--entrypoint", "sh", image, "-c", script, text=False, timeout=120)
    dest.write_bytes(proc.stdout)
    return dest


def assert_complete(run: Path) -> None:
    """The recorder's report says nothing is missing, and the MCAP file is finished (it has its summary)."""
    report = json.loads((run / "recorder.json").read_text())
    assert report["missing"] == {} and report["end"] == "end", report
    with (run / "run.mcap").open("rb") as f:
        assert make_reader(f).get_summary() is not None, "run.mcap has no summary: the recorder never finished"


def agent_states(mcap: Path) -> dict[str, list[dict[str, Any]]]:
    """Every agent's state messages, keyed ``<family>/<id>/state`` (the run id left out), each envelope as
    decoded without its wall-clock publish stamp ``t_pub`` — what differs between runs by nature."""
    out: dict[str, list[dict[str, Any]]] = defaultdict(list)
    with mcap.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            parts = channel.topic.split("/")
            if len(parts) == 5 and parts[0] == "gs" and parts[4] == "state":
                envelope = msgpack.unpackb(message.data)
                envelope.pop("t_pub")
                out["/".join(parts[2:])].append(envelope)
    return dict(out)
