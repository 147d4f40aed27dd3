"""Optional dependencies: which extra of the package brings a module that is missing, and how to install it.

The runtime (router, coordinator, recorder, agents) installs only the package's core dependencies; the viewer,
figures and the thesis importers come as extras (``pip install 'gridswarm[view]'``). The extras are read from the
installed package's own metadata, so pyproject.toml stays the one place that says what each extra holds.
"""

from __future__ import annotations

import re
from importlib import metadata
from pathlib import Path

DISTRIBUTION = "gridswarm"
# Import names whose distribution is called otherwise; every other module is its own distribution's name.
DISTRIBUTION_OF = {"rerun": "rerun-sdk", "serial": "pyserial", "yaml": "pyyaml", "PIL": "pillow"}
_REQUIREMENT = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)[^;]*;\s*extra\s*==\s*['\"]([^'\"]+)['\"]")
DOCKER_MARK = Path("/.dockerenv")  # the engine puts it in every container


def _normal(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def extra_for(distribution: str) -> str | None:
    """The first extra of the installed package that requires ``distribution`` directly, or None."""
    try:
        requires = metadata.requires(DISTRIBUTION) or []
    except metadata.PackageNotFoundError:
        return None
    wanted = _normal(distribution)
    for line in requires:
        match = _REQUIREMENT.match(line)
        if match and _normal(match.group(1)) == wanted:
            return match.group(2)
    return None


def missing_extra(exc: ModuleNotFoundError) -> str | None:
    """One line saying which extra brings the missing module and how to install it; None when the module is
    not an optional dependency (a broken install, or a typo in the code: the error stands as it is)."""
    module = (exc.name or "").partition(".")[0]
    distribution = DISTRIBUTION_OF.get(module, module)
    extra = extra_for(distribution) if module else None
    if extra is None:
        return None
    where = f" (in a Docker image: build it with --build-arg EXTRAS={extra})" if DOCKER_MARK.exists() else ""
    return f"this command needs {distribution}, in gridswarm's '{extra}' extra: pip install 'gridswarm[{extra}]'{where}"
