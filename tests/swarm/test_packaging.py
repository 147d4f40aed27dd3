"""The package as a user gets it: a built wheel and an editable install, each in its own venv, imported and run.

The outer environment (the one running pytest) has gridswarm installed editable, and its site-packages holds
``__editable__.gridswarm-*.pth``, whose meta-path finder maps ``gridswarm.*`` onto the source tree. A venv made
with ``--system-site-packages`` would process that ``.pth`` and the finder would quietly supply any module the
wheel forgot. So each venv here is made *without* system site-packages and instead sees the outer
site-packages through a folder of symlinks to every entry there except gridswarm's own (added by a plain-path
``.pth``, so none of the outer ``.pth`` files run): the dependencies (eclipse-zenoh, numpy, ...) come from the
outer environment, nothing is downloaded for them, and the only gridswarm a venv can import is the one
installed into it. The checks below assert exactly that, module by module.

Builds use ``--no-isolation`` when the outer environment satisfies ``[build-system].requires``; otherwise
they use build isolation, which fetches setuptools and wheel from the package index.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import shutil
import site
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path
from typing import Any

import pytest
from support import ROOT

pytestmark = pytest.mark.timeout(600)

COMMANDS = {"run", "demo", "agent", "coordinator", "router", "record"}
ENGINE_STEPS = 20  # run.duration = 0.2 s at the shipped dt = 0.01 s

# Names in the outer site-packages that belong to the outer gridswarm install and must stay invisible.
_OUTER_GRIDSWARM = re.compile(r"^(__editable__[._]+)?gridswarm([-_.].*)?$", re.IGNORECASE)
# Left out of the copy the wheel is built from: VCS data, caches and earlier build output.
_NOT_SOURCE = shutil.ignore_patterns(
    ".git", "build", "dist", "*.egg-info", "__pycache__", ".*_cache", ".venv", "venv", "gridswarm-run", "gridswarm-demo"
)

# Run by each venv's interpreter from a folder outside the source tree; prints what it imported and from where.
_PROBE = r"""
import importlib.metadata, importlib.util, json, sys
import gridswarm, gridswarm.coordinator.cli, gridswarm.agents.kuramoto, gridswarm.scenarios
import gridswarm.coordinator.launch.launcher
import gridswarm.hardware

def origin(name):
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    if spec is None:
        return None
    return spec.origin or next(iter(spec.submodule_search_locations or []), None)

print(json.dumps({
    "prefix": sys.prefix,
    "sys_path": sys.path,
    "modules": {n: getattr(m, "__file__", None) for n, m in sys.modules.items()
                if n == "gridswarm" or n.startswith("gridswarm.")},
    "editable_finders": {n: getattr(m, "__file__", None) for n, m in sys.modules.items()
                         if n.startswith("__editable__") and "gridswarm" in n},
    "dists": [str(d.locate_file("")) for d in importlib.metadata.distributions()
              if (d.metadata["Name"] or "").lower() == "gridswarm"],
    "scenario": str(gridswarm.scenarios.path("kuramoto")),
    "top_level": {n: origin(n) for n in ("agents", "coordinator", "hardware", "scenarios")},
}))
"""


def _env() -> dict[str, str]:
    """The caller's environment, less anything that would put other code on a venv's sys.path."""
    env = {k: v for k, v in os.environ.items() if k not in {"PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "VIRTUAL_ENV"}}
    env.update(PYTHONNOUSERSITE="1", COLUMNS="200", NO_COLOR="1", TERM="dumb", PIP_NO_INPUT="1")
    return env


def _run(cmd: list[str | Path], cwd: Path, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(
        [str(c) for c in cmd], cwd=cwd, env=_env(), capture_output=True, text=True, timeout=timeout, check=False
    )
    if proc.returncode != 0:
        raise AssertionError(
            f"{' '.join(map(str, cmd))} exited {proc.returncode} (cwd {cwd})\n"
            f"--- stdout ---\n{proc.stdout[-6000:]}\n--- stderr ---\n{proc.stderr[-6000:]}"
        )
    return proc


def _inside(path: str | Path | None, folder: Path) -> bool:
    return path is not None and Path(path).resolve().is_relative_to(folder.resolve())


def _outer_meets_build_requires() -> bool:
    """Whether the outer environment can build gridswarm with ``--no-isolation``."""
    from packaging.requirements import Requirement

    requires = tomllib.loads((ROOT / "pyproject.toml").read_text())["build-system"]["requires"]
    for text in requires:
        req = Requirement(text)
        try:
            have = importlib.metadata.version(req.name)
        except importlib.metadata.PackageNotFoundError:
            return False
        if not req.specifier.contains(have, prereleases=True):
            return False
    return True


NO_ISOLATION = _outer_meets_build_requires()


def _outer_site_dirs() -> list[Path]:
    dirs = [*site.getsitepackages()]
    if site.ENABLE_USER_SITE:
        dirs.append(site.getusersitepackages())
    return [Path(d) for d in dict.fromkeys(dirs) if Path(d).is_dir()]


def _make_venv(where: Path) -> Path:
    """A venv that sees the outer site-packages' dependencies but no outer gridswarm. Returns its python."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(where)], check=True, timeout=120)
    python = where / "bin" / "python"
    purelib = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
        env=_env(),
    ).stdout.strip()
    farm = where / "outer-site-packages"
    farm.mkdir()
    for site_dir in _outer_site_dirs():
        for entry in site_dir.iterdir():
            if _OUTER_GRIDSWARM.match(entry.name) or entry.name == "__pycache__" or os.path.lexists(farm / entry.name):
                continue
            (farm / entry.name).symlink_to(entry, target_is_directory=entry.is_dir())
    # A plain path line: the folder is appended to sys.path after the venv's own site-packages, and the outer
    # .pth files (among them the outer editable finder) are never executed.
    (Path(purelib) / "zz_outer_site_packages.pth").write_text(f"{farm}\n")
    return python


def _pip_install(python: Path, *args: str | Path, cwd: Path) -> None:
    """pip (the outer one, run by the venv's interpreter via --python) into a venv that has no pip of its own."""
    _run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", *args], cwd=cwd)


def _probe(python: Path, cwd: Path) -> dict[str, Any]:
    return json.loads(_run([python, "-c", _PROBE], cwd=cwd).stdout)


def _engine_run(gridswarm: Path, scenario: str, out: Path, cwd: Path) -> dict[str, Any]:
    _run([gridswarm, "run", scenario, "--mode", "engine", "--out", out, "--set", "run.duration=0.2"], cwd=cwd)
    assert (out / "run.mcap").is_file(), f"no run.mcap in {out}"
    assert (out / "summary.json").is_file(), f"no summary.json in {out}"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["state"] == "done", summary
    assert summary["mode"] == "engine"
    assert summary["steps"] == ENGINE_STEPS
    assert Path(summary["scenario"]).resolve() == Path(scenario).resolve()
    return summary


def _help_commands(gridswarm: Path, cwd: Path) -> set[str]:
    """The command names in the Commands panel of ``gridswarm --help`` (first word of each row)."""
    text = _run([gridswarm, "--help"], cwd=cwd).stdout
    panel = text[text.index("Commands") :]
    names = set()
    for line in panel.splitlines()[1:]:
        match = re.match(r"^[\s│|]*([a-z][a-z0-9-]*)\s{2,}\S", line)
        if match:
            names.add(match.group(1))
    return names


# ---------------------------------------------------------------------------------------------------- the wheel


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel, built from a copy of the source tree (so no build/ or stale build/lib/ in the tree is involved)."""
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"
    shutil.copytree(ROOT, src, ignore=_NOT_SOURCE, symlinks=True)
    isolation = ["--no-isolation"] if NO_ISOLATION else []
    _run([sys.executable, "-m", "build", "--wheel", *isolation, "--outdir", base / "dist", src], cwd=base, timeout=300)
    wheels = sorted((base / "dist").glob("gridswarm-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


@pytest.fixture(scope="module")
def wheel_venv(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    venv = tmp_path_factory.mktemp("wheel-venv")
    python = _make_venv(venv)
    _pip_install(python, wheel, cwd=venv)
    return venv


def test_wheel_contents(wheel: Path) -> None:
    """Every module and scenario of every mapped folder is in the wheel, under its package's path: a module moved
    or added anywhere below a folder cannot go missing (packages are found by find_packages, not listed)."""
    names = set(zipfile.ZipFile(wheel).namelist())
    package_dirs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    required = []
    for package, folder in package_dirs.items():
        prefix = package.replace(".", "/")
        suffixes = (".py", ".toml") if package == "gridswarm.scenarios" else (".py",)
        for source in sorted((ROOT / folder).rglob("*")):
            rel = source.relative_to(ROOT / folder)
            if source.suffix in suffixes and not {"build", "__pycache__"} & set(rel.parts):
                required.append(f"{prefix}/{rel.as_posix()}")
    assert "gridswarm/coordinator/launch/launcher.py" in required and "gridswarm/scenarios/demo.toml" in required
    for name in required:
        assert name in names, f"{name} missing from {wheel.name}"
    top = {n.split("/", 1)[0] for n in names}
    dist_info = {t for t in top if t.endswith(".dist-info")}
    assert top - dist_info == {"gridswarm"}, f"top-level entries besides gridswarm/: {sorted(top - dist_info)}"
    assert len(dist_info) == 1
    (info,) = dist_info
    entry_points = zipfile.ZipFile(wheel).read(f"{info}/entry_points.txt").decode()
    assert re.search(r"^gridswarm\s*=\s*gridswarm\.coordinator\.cli:main\s*$", entry_points, re.MULTILINE), entry_points


def test_wheel_imports_from_the_venv(wheel_venv: Path, tmp_path: Path) -> None:
    seen = _probe(wheel_venv / "bin" / "python", cwd=tmp_path)
    assert _inside(seen["prefix"], wheel_venv)
    assert not any(_inside(p, ROOT) for p in seen["sys_path"] if p), f"source tree on sys.path: {seen['sys_path']}"
    assert seen["editable_finders"] == {}, f"an editable finder leaked in: {seen['editable_finders']}"
    assert len(seen["dists"]) == 1 and _inside(seen["dists"][0], wheel_venv), seen["dists"]
    for name, file in seen["modules"].items():
        assert _inside(file, wheel_venv), f"{name} imported from {file}, not from the venv"
    package = Path(seen["modules"]["gridswarm"]).parent
    assert package.parent.name == "site-packages", package
    assert Path(seen["modules"]["gridswarm.agents.kuramoto"]) == package / "agents/kuramoto.py"
    assert Path(seen["modules"]["gridswarm.coordinator.launch.launcher"]) == package / "coordinator/launch/launcher.py"
    assert Path(seen["scenario"]) == package / "scenarios/kuramoto.toml"
    for name, where in seen["top_level"].items():
        assert where is None or not _inside(where, wheel_venv), (
            f"the wheel installed a top-level {name!r} package: {where}"
        )


def test_wheel_cli_help(wheel_venv: Path, tmp_path: Path) -> None:
    assert _help_commands(wheel_venv / "bin" / "gridswarm", cwd=tmp_path) >= COMMANDS


def test_wheel_engine_run(wheel_venv: Path, tmp_path: Path) -> None:
    scenario = _probe(wheel_venv / "bin" / "python", cwd=tmp_path)["scenario"]
    assert _inside(scenario, wheel_venv)
    _engine_run(wheel_venv / "bin" / "gridswarm", scenario, tmp_path / "out", cwd=tmp_path)


def test_wheel_multiprocess_run(wheel_venv: Path, tmp_path: Path) -> None:
    """Lockstep starts each agent as ``python -m gridswarm agent``: those processes must find the wheel too."""
    scenario = _probe(wheel_venv / "bin" / "python", cwd=tmp_path)["scenario"]
    out = tmp_path / "out"
    _run(
        [
            wheel_venv / "bin" / "gridswarm",
            "run",
            scenario,
            "--mode",
            "lockstep",
            "--out",
            out,
            "--set",
            "run.duration=0.2",
            "--set",
            "kuramoto.n=2",
        ],
        cwd=tmp_path,
        timeout=180,
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["state"] == "done", summary
    assert len(summary["agents"]) == 2
    assert (out / "run.mcap").is_file()


# ------------------------------------------------------------------------------------------------- editable


@pytest.fixture(scope="module")
def editable_venv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    venv = tmp_path_factory.mktemp("editable-venv")
    python = _make_venv(venv)
    isolation = ["--no-build-isolation"] if NO_ISOLATION else []
    _pip_install(python, *isolation, "-e", ROOT, cwd=venv)
    return venv


def test_editable_imports_from_the_source_tree(editable_venv: Path, tmp_path: Path) -> None:
    seen = _probe(editable_venv / "bin" / "python", cwd=tmp_path)
    assert _inside(seen["prefix"], editable_venv)
    assert not any(_inside(p, ROOT) for p in seen["sys_path"] if p), f"source tree on sys.path: {seen['sys_path']}"
    # The mapping comes from the venv's own editable finder, not the outer environment's.
    assert len(seen["editable_finders"]) == 1, seen["editable_finders"]
    assert all(_inside(f, editable_venv) for f in seen["editable_finders"].values()), seen["editable_finders"]
    assert len(seen["dists"]) == 1 and _inside(seen["dists"][0], editable_venv), seen["dists"]
    modules = {name: Path(file).resolve() for name, file in seen["modules"].items()}
    assert modules["gridswarm"] == ROOT / "gridswarm/__init__.py"
    assert modules["gridswarm.agents.kuramoto"] == ROOT / "agents/kuramoto.py"
    assert modules["gridswarm.coordinator.launch.launcher"] == ROOT / "coordinator/launch/launcher.py"
    assert modules["gridswarm.hardware"] == ROOT / "hardware/__init__.py"
    assert modules["gridswarm.scenarios"] == ROOT / "scenarios/__init__.py"
    assert Path(seen["scenario"]).resolve() == ROOT / "scenarios/kuramoto.toml"
    for name, file in modules.items():
        assert file.is_relative_to(ROOT), f"{name} imported from {file}, outside the source tree"
    # The folders are mapped as gridswarm.*; they must not become importable as top-level packages.
    for name, where in seen["top_level"].items():
        assert where is None or not _inside(where, ROOT), f"the editable install exposes top-level {name!r}: {where}"


def test_editable_cli(editable_venv: Path, tmp_path: Path) -> None:
    gridswarm = editable_venv / "bin" / "gridswarm"
    assert _help_commands(gridswarm, cwd=tmp_path) >= COMMANDS
    _engine_run(gridswarm, str(ROOT / "scenarios" / "kuramoto.toml"), tmp_path / "out", cwd=tmp_path)
