"""The image, checked without building it: docker/Dockerfile read by Docker's own parser (the `dockerfile` wheel
wraps buildkit's), its policy (a slim base by default, non-root user, healthcheck, nothing an Engine 20.10 builder
without a registry cannot build), its build context against .dockerignore and the package layout, and the two
scripts it installs — the entrypoint (netem, dropping root) and the healthcheck — run for real.
test_engine_image.py builds it."""

from __future__ import annotations

import fnmatch
import os
import shutil
import socket
import subprocess
import tomllib
from pathlib import Path

import dockerfile
import pytest
import yaml
from support import ROOT

pytestmark = pytest.mark.timeout(60)

DOCKERFILE = ROOT / "docker" / "Dockerfile"
STAND_IN = ROOT / "docker" / "stand-in" / "Dockerfile"
ENTRYPOINT = ROOT / "docker" / "entrypoint.sh"
HEALTHCHECK = ROOT / "docker" / "healthcheck.py"
as_root = pytest.mark.skipif(os.geteuid() != 0, reason="needs root (as in CI)")


def _final_stage() -> list[dockerfile.Command]:
    commands = dockerfile.parse_file(str(DOCKERFILE))
    last_from = max(i for i, c in enumerate(commands) if c.cmd == "FROM")
    return list(commands[last_from:])


def _ignored(path: str, patterns: list[str]) -> bool:
    """Docker's .dockerignore rule, for the plain patterns used here: a match on the path or any parent."""
    parts = Path(path).parts
    prefixes = ["/".join(parts[: i + 1]) for i in range(len(parts))]
    for pattern in patterns:
        bare = pattern.removeprefix("**/")
        for prefix in prefixes:
            anywhere = bare != pattern and fnmatch.fnmatchcase(Path(prefix).name, bare)
            if fnmatch.fnmatchcase(prefix, pattern) or anywhere:
                return True
    return False


def test_the_final_stage_is_slim_unprivileged_and_health_checked() -> None:
    stage = _final_stage()
    base = next(c for c in dockerfile.parse_file(str(DOCKERFILE)) if c.cmd == "ARG" and c.value[0].startswith("BASE="))
    assert stage[0].value[0] == "${BASE}" and "-slim" in base.value[0]  # the official slim image unless told
    by_cmd = {c.cmd: c for c in stage}
    user = by_cmd["USER"].value[0]
    assert user not in ("root", "0")
    assert [c.cmd for c in stage].index("USER") < [c.cmd for c in stage].index("ENTRYPOINT")
    health = by_cmd["HEALTHCHECK"]
    assert health.value[0] == "CMD" and any(f.startswith("--interval=") for f in health.flags)
    installed = {c.value[-1]: c.value[0] for c in stage
                 if c.cmd == "COPY" and not any(f.startswith("--from") for f in c.flags)}
    assert installed[f"/usr/local/bin/{health.value[1]}"] == "docker/healthcheck.py"
    assert installed[f"/usr/local/bin/{by_cmd['ENTRYPOINT'].value[0]}"] == "docker/entrypoint.sh"
    assert any(f"--groups dialout {user}" in c.value[0] for c in stage if c.cmd == "RUN")  # the serial port


def test_the_build_context_holds_every_copied_path_and_every_package_folder() -> None:
    patterns = [line.strip() for line in (ROOT / ".dockerignore").read_text().splitlines()
                if line.strip() and not line.startswith("#")]
    copies = [c for c in dockerfile.parse_file(str(DOCKERFILE))
              if c.cmd == "COPY" and not any(f.startswith("--from") for f in c.flags)]
    sources = [s for c in copies for s in c.value[:-1]]
    for source in sources:
        assert (ROOT / source).exists(), source
        assert not _ignored(source, patterns), f"{source} is excluded by .dockerignore"
    package_dirs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    assert set(package_dirs.values()) <= set(sources), "a package folder is not copied into the image"
    assert _ignored("tests/test_compose.py", patterns) and _ignored("gridswarm/__pycache__/x.pyc", patterns)


def test_compose_checks_the_router_with_the_images_healthcheck_on_its_own_port() -> None:
    model = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    health = next(c for c in _final_stage() if c.cmd == "HEALTHCHECK")
    assert model["services"]["router"]["healthcheck"]["test"] == ["CMD", *health.value[1:], "tcp/127.0.0.1:7447"]


@pytest.mark.parametrize("path", [DOCKERFILE, STAND_IN], ids=["image", "stand-in"])
def test_an_engine_20_10_builder_with_no_registry_builds_it(path: Path) -> None:
    text = path.read_text()
    assert not text.lstrip().startswith("# syntax="), "a frontend image pulled from a registry"
    commands = dockerfile.parse_file(str(path))
    flags = [f for c in commands for f in c.flags]
    assert not [f for f in flags if f.startswith(("--start-interval", "--chmod", "--link", "--mount"))], flags
    froms = [c.value[0] for c in commands if c.cmd == "FROM"]
    assert all(f.startswith("${") for f in froms), froms  # every base is named by an ARG: none is pulled by force


def _healthcheck(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    base = {k: v for k, v in os.environ.items() if k != "GRIDSWARM_ROUTER"}
    return subprocess.run([str(HEALTHCHECK), *args], capture_output=True, text=True, timeout=10,
                          env={**base, **(env or {})}, check=False)


def test_the_healthcheck_is_healthy_only_while_the_router_port_accepts() -> None:
    with socket.create_server(("127.0.0.1", 0)) as server:
        endpoint = f"tcp/127.0.0.1:{server.getsockname()[1]}"
        assert _healthcheck(env={"GRIDSWARM_ROUTER": endpoint}).returncode == 0
        assert _healthcheck(endpoint).returncode == 0
    closed = _healthcheck(endpoint)
    assert closed.returncode == 1 and "refused" in closed.stderr.lower()
    assert _healthcheck("router:7447").returncode == 1


def _entrypoint(*command: str, env: dict[str, str], netns: bool = False) -> subprocess.CompletedProcess[str]:
    args = [str(ENTRYPOINT), *command]
    if netns:  # a fresh network namespace: the impairment cannot touch this machine's interfaces
        args = ["unshare", "--net", "sh", "-c", 'ip link set lo up && exec "$@"', "netns", *args]
    return subprocess.run(args, capture_output=True, text=True, timeout=20, env={**os.environ, **env}, check=False)


@as_root
@pytest.mark.skipif(shutil.which("unshare") is None or shutil.which("tc") is None, reason="needs unshare and tc")
def test_netem_is_applied_or_the_container_refuses_to_start() -> None:
    proc = _entrypoint("tc", "qdisc", "show", "dev", "lo", env={"NETEM": "delay 20ms loss 1%", "NETEM_DEV": "lo"},
                       netns=True)
    if proc.returncode == 0:  # a kernel with sch_netem: the command ran behind the impairment
        assert "netem" in proc.stdout and "delay 20ms" in proc.stdout
    else:  # this kernel has no netem (docs/architecture.md §5): no unimpaired run pretending to be impaired
        assert proc.returncode == 3 and "cannot apply netem" in proc.stderr, proc.stderr
        assert proc.stdout == ""


@as_root
def test_the_command_runs_without_root_and_without_capabilities() -> None:
    proc = _entrypoint("sh", "-c", "id -u; grep CapEff /proc/self/status", env={"GRIDSWARM_USER": "nobody"})
    assert proc.returncode == 0, proc.stderr
    uid, caps = proc.stdout.split("\n", 1)
    assert int(uid) == int(subprocess.run(["id", "-u", "nobody"], capture_output=True, text=True).stdout)
    assert caps.split()[1] == "0000000000000000"
    as_is = _entrypoint("id", "-u", env={"GRIDSWARM_USER": "no-such-user"})  # no such user: the command as given
    assert as_is.returncode == 0 and as_is.stdout.strip() == "0"
