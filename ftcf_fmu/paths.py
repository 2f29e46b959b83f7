"""Where the project's files and its built FMUs live (no import of pythonfmu or fmpy).

``fmu_dir()`` is the folder the engines run FMUs from: ``$FTCF_FMU_DIR``; else, in a
source checkout (an editable install), ``build/fmus`` of the checkout; else, installed
from a wheel, ``fmus`` in the user's cache folder
(``platformdirs.user_cache_dir("ftcf-fmu")``). Nothing is ever written inside the
installed package (docs/decisions.md). The packaged scenarios are package data,
``ftcf_fmu.scenarios`` (the checkout's ``scenarios/``, mapped by pyproject.toml).
"""

from __future__ import annotations

import os
from pathlib import Path

import ftcf_fmu
from ftcf_fmu import plants
from ftcf_fmu.errors import FmuFileError
from ftcf_fmu.scenario import SCENARIO_DIR, packaged_scenario, packaged_scenarios

__all__ = [
    "PACKAGE_DIR",
    "PLANTS_DIR",
    "SCENARIO_DIR",
    "cache_dir",
    "fmu_dir",
    "packaged_scenario",
    "packaged_scenarios",
    "source_checkout",
]

PACKAGE_DIR = Path(ftcf_fmu.__file__).resolve().parent
PLANTS_DIR = Path(plants.__file__).resolve().parent


def source_checkout() -> Path | None:
    """The repository's root when the package runs from its source checkout (the folder
    above the package holds this project's pyproject.toml and ``plants/``), else None."""
    root = PACKAGE_DIR.parent
    toml = root / "pyproject.toml"
    if not (toml.is_file() and (root / "plants").is_dir()):
        return None
    try:
        head = toml.read_text(encoding="utf-8")[:2000]
    except OSError:
        return None
    return root if 'name = "ftcf-fmu"' in head else None


def cache_dir() -> Path:
    """The user's cache folder of ftcf-fmu (``platformdirs.user_cache_dir("ftcf-fmu")``)."""
    import platformdirs  # deferred: platformdirs, 3 ms at start-up

    return Path(platformdirs.user_cache_dir("ftcf-fmu", appauthor=False))


def fmu_dir() -> Path:
    """Where the engines keep their FMUs: ``$FTCF_FMU_DIR``; ``build/fmus`` of a source
    checkout; else ``fmus`` in the user's cache folder (:func:`cache_dir`)."""
    env = os.environ.get("FTCF_FMU_DIR")
    if env and os.path.exists(env) and not os.path.isdir(env):
        raise FmuFileError(
            f"FTCF_FMU_DIR = {env} is a file, not a folder: point it at a folder (it is "
            "created if missing), or unset it for the default folder"
        )
    if env:
        return Path(env)
    root = source_checkout()
    return root / "build" / "fmus" if root is not None else cache_dir() / "fmus"
