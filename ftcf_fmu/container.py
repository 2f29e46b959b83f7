"""Moved to :mod:`ftcf_fmu.interop.container` (docs/api.md); kept for the 0.x releases."""

from ftcf_fmu._moved import moved

moved(__name__, "ftcf_fmu.interop.container", globals())
