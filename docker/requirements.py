#!/usr/bin/env python3
"""Print requirements of pyproject.toml, one a line: the core dependencies, or what the given extras add.

    python3 docker/requirements.py pyproject.toml              the core dependencies
    python3 docker/requirements.py pyproject.toml EXTRA[,...]  what the extras add (self-references resolved)

The image installs these before it copies the code, so a change to the code does not reinstall the dependencies
(those layers are rebuilt only when pyproject.toml or the extras change), and images with and without extras
share the core's layer. Standard library only: it runs in the base image.
"""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

SELF = re.compile(r"^\s*([A-Za-z0-9._-]+)\s*\[([^\]]*)\]\s*$")


def requirements(project: dict, extras: list[str]) -> list[str]:
    """The core dependencies without extras; else what the extras add to them, an extra naming the package
    itself expanded in place."""
    core = list(project.get("dependencies", []))
    if not extras:
        return core
    optional = project.get("optional-dependencies", {})
    out: list[str] = []
    todo, seen = list(extras), set()
    while todo:
        extra = todo.pop(0)
        if extra in seen:
            continue
        if extra not in optional:
            raise SystemExit(f"requirements: no extra {extra!r} in pyproject.toml; known: {', '.join(optional)}")
        seen.add(extra)
        for req in optional[extra]:
            match = SELF.match(req)
            if match and match.group(1) == project["name"]:
                todo += [e.strip() for e in match.group(2).split(",") if e.strip()]
            elif req not in out and req not in core:
                out.append(req)
    return out


def main(argv: list[str]) -> int:
    if len(argv) not in (2, 3):
        print("\n".join(line.strip() for line in __doc__.strip().splitlines()[2:4]), file=sys.stderr)
        return 2
    project = tomllib.loads(Path(argv[1]).read_text())["project"]
    extras = [e.strip() for e in (argv[2] if len(argv) > 2 else "").split(",") if e.strip()]
    print("\n".join(requirements(project, extras)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
