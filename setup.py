"""Package discovery for the folders that map into the one ``gridswarm`` namespace.

``[tool.setuptools] package-dir`` in pyproject.toml maps each top-level folder to a subpackage (``agents/`` →
``gridswarm.agents``); here `find_packages` lists the subpackages of each folder, so a package moved or added
under a folder is installed without a list kept by hand.
"""

import tomllib
from pathlib import Path

from setuptools import find_packages, setup

FOLDERS = tomllib.loads((Path(__file__).parent / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]

setup(
    packages=[f"{name}.{sub}" if sub else name for name, folder in FOLDERS.items()
              for sub in ["", *find_packages(folder)]],
)
