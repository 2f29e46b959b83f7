"""Moved to :mod:`ftcf_fmu.fmu.pythonfmu.baseline_slaves` (docs/api.md); kept for 0.x."""

from ftcf_fmu._moved import moved

moved(__name__, "ftcf_fmu.fmu.pythonfmu.baseline_slaves", globals())
