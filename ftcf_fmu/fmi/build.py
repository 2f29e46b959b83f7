"""Moved to :mod:`ftcf_fmu.fmu.build` (docs/api.md); kept for the 0.x releases."""

from ftcf_fmu._moved import moved

moved(
    __name__,
    "ftcf_fmu.fmu.build",
    globals(),
    REPO_ROOT="ftcf_fmu.fmu.paths:REPO_ROOT",
    PACKAGE_DIR="ftcf_fmu.fmu.paths:PACKAGE_DIR",
    SCENARIO_DIR="ftcf_fmu.fmu.paths:SCENARIO_DIR",
)
