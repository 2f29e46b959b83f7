"""Moved to :mod:`ftcf_fmu.engines.cosim` (docs/api.md); kept for the 0.x releases."""

from ftcf_fmu._moved import moved

moved(
    __name__,
    "ftcf_fmu.engines.cosim",
    globals(),
    ensure_fmus="ftcf_fmu.fmu.build:ensure_fmus",
    fmu_dir="ftcf_fmu.fmu.paths:fmu_dir",
)
