"""The images as built by a real engine: made from the base alone (no registry needed), the runtime image lean —
the viewer, figures and thesis importers left to extras — and a command that needs an extra saying so in one
line; without a command the runtime image runs the README's demo inside one container."""

from __future__ import annotations

import json

import pytest
from docker_engine import Images, docker, image_size_mb

pytestmark = pytest.mark.timeout(1500)
LEAN_MB = 500  # the aim for the runtime image (it was 1.9 GB with every dependency)
OPTIONAL = {"rerun": "view", "matplotlib": "report", "andes": "thesis"}  # a module of each extra


def _layers(image: str) -> list[str]:
    return json.loads(docker("image", "inspect", "--format", "{{json .RootFS.Layers}}", image).stdout)


def _in(image: str, script: str) -> tuple[int, str, str]:
    proc = docker("run", "--rm", "--entrypoint", "sh", image, "-c", script, check=False, timeout=300)
    return proc.returncode, proc.stdout, proc.stderr


def test_both_images_are_built_on_the_base_alone(images: Images) -> None:
    base = _layers(images.base)
    for image in (images.runtime, images.viewer):
        assert _layers(image)[: len(base)] == base, f"{image} is not built on {images.base}"
    runtime, viewer = _layers(images.runtime), _layers(images.viewer)
    shared = next(i for i, (a, b) in enumerate(zip(runtime, viewer, strict=False)) if a != b)
    assert shared >= len(base) + 4  # the viewer image reuses apt, the user and the core dependencies' layers


def test_the_runtime_image_is_lean_and_extras_come_with_the_viewer_image(images: Images) -> None:
    assert image_size_mb(images.runtime) <= LEAN_MB
    probe = "import importlib.util as u; print(' '.join(m for m in {mods} if u.find_spec(m)))"
    mods = sorted(OPTIONAL)
    _, runtime_has, _ = _in(images.runtime, f'python3 -c "{probe.format(mods=mods)}"')
    _, viewer_has, _ = _in(images.viewer, f'python3 -c "{probe.format(mods=mods)}"')
    assert runtime_has.split() == []
    assert viewer_has.split() == ["rerun"]


@pytest.mark.parametrize(("command", "extra"), [
    ("gridswarm view --web --run r --family kuramoto", "view"),
    ("gridswarm replay /tmp/e/run.mcap --save /tmp/e/run.rrd", "view"),
    ("gridswarm report /tmp/e/run.mcap --out /tmp/report", "report"),
    ("gridswarm reproduce ch2", "report"),
])
def test_a_command_that_needs_an_extra_says_which_in_one_line(images: Images, command: str, extra: str) -> None:
    code, _, err = _in(images.runtime, f"gridswarm run --mode engine --out /tmp/e >/dev/null && {command}")
    assert code == 1
    assert err.count("\n") == 1 and f"pip install 'gridswarm[{extra}]'" in err, err
    assert f"--build-arg EXTRAS={extra}" in err  # inside a container it says how to build the image instead


def test_without_a_command_the_runtime_image_runs_the_demo(images: Images) -> None:
    proc = docker("run", "--rm", images.runtime, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "8 agents, 8 processes" in proc.stdout
