"""Moved to :mod:`ftcf_fmu.studies.fairness` (docs/api.md); kept for the 0.x releases."""

from ftcf_fmu._moved import moved

moved(__name__, "ftcf_fmu.studies.fairness", globals())
