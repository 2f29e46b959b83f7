"""Where the project's files and its built FMUs live (no import of pythonfmu or fmpy).

``fmu_dir()`` is the folder the engines run FMUs from: ``$FTCF_FMU_DIR`` or
``build/fmus`` in the checkout.
"""

from __future__ import annotations

import os
from pathlib import Path

import ftcf_fmu
import plants
from ftcf_fmu.errors import FmuFileError

__all__ = ["PACKAGE_DIR", "PLANTS_DIR", "REPO_ROOT", "SCENARIO_DIR", "fmu_dir"]

PACKAGE_DIR = Path(ftcf_fmu.__file__).resolve().parent
PLANTS_DIR = Path(plants.__file__).resolve().parent
REPO_ROOT = PACKAGE_DIR.parent
SCENARIO_DIR = REPO_ROOT / "scenarios"


def fmu_dir() -> Path:
    """Where the engine keeps its FMUs: ``$FTCF_FMU_DIR`` or ``build/fmus`` in the checkout."""
    env = os.environ.get("FTCF_FMU_DIR")
    if env and os.path.exists(env) and not os.path.isdir(env):
        raise FmuFileError(
            f"FTCF_FMU_DIR = {env} is a file, not a folder: point it at a folder (it is "
            "created if missing), or unset it for build/fmus"
        )
    return Path(env) if env else REPO_ROOT / "build" / "fmus"
