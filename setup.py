"""Package discovery for the folder-to-import-name mapping in pyproject.toml.

setuptools cannot discover sub-packages under a `package-dir` mapping by itself, so every
folder with an `__init__.py` below a mapped root is listed here under its import name.
"""


from setuptools import find_packages, setup

ROOTS = {
    "microvib": "microvib",
    "microvib.proto": "proto",
    "microvib.driver": "driver",  # the plant driver kit (driver/__init__.py)
    "microvib.controller": "services/controller",
    "microvib.plant_sim": "services/plant_sim",
    "microvib.daq": "services/daq",
    "microvib.master_ui": "services/master_ui",
    "microvib.ads": "services/ads",
}


def _packages() -> list[str]:
    names = []
    for name, folder in ROOTS.items():
        names.append(name)
        names += [f"{name}.{sub}" for sub in find_packages(where=folder)]
    return names


setup(packages=_packages(), package_dir=ROOTS)
