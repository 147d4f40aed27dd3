"""``python -m gridswarm`` is the ``gridswarm`` command (the launcher starts every child process this way)."""

import importlib

# by name: the kernel imports nothing of the layers above it
importlib.import_module("gridswarm.coordinator.cli").main()
