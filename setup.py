"""Package discovery for the folders that map into the one ``gridswarm`` namespace.

Each top-level folder is a subpackage (``agents/`` → ``gridswarm.agents``); `find_packages` lists its
subpackages, so a package moved or added under a folder is installed without touching a list by hand.
"""

from setuptools import find_packages, setup

FOLDERS = {
    "gridswarm": "gridswarm",
    "gridswarm.agents": "agents",
    "gridswarm.coordinator": "coordinator",
    "gridswarm.hardware": "hardware",
    "gridswarm.scenarios": "scenarios",
}

setup(
    package_dir=FOLDERS,
    packages=[f"{name}.{sub}" if sub else name for name, folder in FOLDERS.items()
              for sub in ["", *find_packages(folder)]],
)
