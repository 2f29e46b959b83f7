"""Exceptions and warnings of ftcf-fmu.

Every error subclasses a built-in exception so that callers can catch it the
usual way (``except ValueError``), and every message names the offending value
and what is allowed, in the style of python-control and diffrax.
"""

from __future__ import annotations

__all__ = [
    "FtcfError",
    "ParameterError",
    "ScenarioError",
    "InputError",
    "SimulationError",
    "FmuFileError",
    "ConditionWarning",
    "FallbackWarning",
]


class FtcfError(Exception):
    """Base class of every error raised on purpose by ftcf-fmu."""


class ParameterError(FtcfError, ValueError):
    """A controller, plant or reference parameter is outside its allowed range."""


class ScenarioError(FtcfError, ValueError):
    """A scenario file is missing, unreadable or malformed (names file and key path)."""


class InputError(FtcfError, ValueError):
    """A signal handed to the law (x, xd, xd_dot) is not finite or has the wrong shape."""


class SimulationError(FtcfError, RuntimeError):
    """A simulation failed: the integrator gave up or a state became non-finite.

    ``partial`` holds what was computed before the failure where the engine could keep
    it (a :class:`~ftcf_fmu.trajectory.Trajectory` of the rows up to the last complete
    communication point), else ``None``; ``ftcf run`` writes it, marked partial.
    """

    def __init__(self, message: str, *, partial=None) -> None:
        super().__init__(message)
        self.partial = partial


class FmuFileError(FtcfError, OSError):
    """An FMU file (or the folder of FMUs) cannot be used: missing, not a zip archive,
    without its modelDescription or without a binary for this platform. The message
    names the file (and FTCF_FMU_DIR where it chose the folder) and how to rebuild."""


class ConditionWarning(UserWarning):
    """A parameter breaks a condition of the paper's proof but the law still runs.

    The paper's own examples do this (``l_{m,1} = 0.15`` where the proof asks for
    ``l_{m,1} > 1``, docs/law.md §6.7), so it is a warning and not an error.
    """


class FallbackWarning(UserWarning):
    """An engine ran another method than the one asked for (the monolithic oracle's
    solve_ivp when CVODE stopped): the result is that method's, and the run's record
    (``Trajectory.method``, ``fallback``, the JSON) says so."""
