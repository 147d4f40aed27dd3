"""Scenario files shipped with gridswarm, one per experiment; `path` finds one by name."""

from __future__ import annotations

from pathlib import Path

HERE = Path(__file__).parent


def path(name: str) -> Path:
    """``path("kuramoto")`` → the shipped ``kuramoto.toml``."""
    found = HERE / (name if name.endswith(".toml") else f"{name}.toml")
    if not found.is_file():
        known = ", ".join(sorted(p.stem for p in HERE.glob("*.toml")))
        raise FileNotFoundError(f"no shipped scenario {name!r}; shipped: {known}")
    return found
