"""FMI-free core of ftcf-fmu: the law, its blocks and the reference signal.

Nothing in this package imports fmpy or pythonfmu; it needs numpy only, so it can
be shipped inside an FMU's resources.
"""

from ftcf_fmu.core.controller import Controller, ControllerState, LawOutput
from ftcf_fmu.core.fuzzy import FuzzySystem, basis_all
from ftcf_fmu.core.law import INTEGRATORS, Law, Signals, hold_step
from ftcf_fmu.core.params import DEFAULTS, ControllerParams
from ftcf_fmu.core.reference import Reference

__all__ = [
    "Controller",
    "ControllerParams",
    "ControllerState",
    "DEFAULTS",
    "FuzzySystem",
    "INTEGRATORS",
    "Law",
    "LawOutput",
    "Reference",
    "Signals",
    "basis_all",
    "hold_step",
]
