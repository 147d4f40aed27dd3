"""Can the native Rerun viewer open a window here? Asked before anything starts, so a headless machine gets one
line and exit code 2 instead of a viewer that dies unseen and a gRPC traceback (no Rerun import: cheap)."""

from __future__ import annotations

import os
import sys

from gridswarm.errors import UsageError


class NoDisplayError(UsageError):  # exit 2, like a bad option: nothing was started
    def __init__(self, instead: str = "--web") -> None:
        super().__init__(f"no display for the native Rerun viewer (neither DISPLAY nor WAYLAND_DISPLAY is set); "
                         f"use {instead} to serve the web viewer and open its URL in a browser")


def has_display() -> bool:
    """On Linux a window needs an X or Wayland display; macOS and Windows always have their desktop."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def require_display(instead: str = "--web") -> None:
    if not has_display():
        raise NoDisplayError(instead)
