"""How a Model Exchange plant FMU is integrated between communication points: the
scenario's ``[plant.integrator]`` (docs/scenarios.md), validated once. The integrators
themselves are :mod:`ftcf_fmu.engines.me_slave`'s."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ftcf_fmu.errors import ScenarioError

__all__ = ["INTEGRATORS", "Integrator"]

#: The methods of :class:`Integrator`.
INTEGRATORS = ("cvode", "rk4")


@dataclass(frozen=True)
class Integrator:
    """How a Model Exchange plant FMU is integrated between communication points.

    Parameters
    ----------
    method : {"cvode", "rk4"}
    rtol, atol : float
        CVODE's relative and absolute tolerances (``0 < rtol < 1``, ``atol > 0``);
        not used by ``"rk4"``.
    substeps : int
        RK4 steps per communication step (``>= 1``); not used by ``"cvode"``.
    """

    method: str = "cvode"
    rtol: float = 1e-8
    atol: float = 1e-10
    substeps: int = 1

    def __post_init__(self) -> None:
        if self.method not in INTEGRATORS:
            raise ScenarioError(
                f"integrator method = {self.method!r} is not one of {', '.join(INTEGRATORS)}"
            )
        if not (isinstance(self.rtol, (int, float)) and 0 < self.rtol < 1):
            raise ScenarioError(f"integrator rtol = {self.rtol!r} is outside (0, 1)")
        if not (isinstance(self.atol, (int, float)) and math.isfinite(self.atol) and self.atol > 0):
            raise ScenarioError(f"integrator atol = {self.atol!r} is outside (0, inf)")
        if (
            isinstance(self.substeps, bool)
            or not isinstance(self.substeps, int)
            or (self.substeps < 1)
        ):
            raise ScenarioError(
                f"integrator substeps = {self.substeps!r} is not a whole number >= 1"
            )

    def as_dict(self) -> dict:
        """What a run's JSON records of it."""
        if self.method == "rk4":
            return {"method": "rk4", "substeps": self.substeps}
        return {"method": "cvode", "rtol": self.rtol, "atol": self.atol}
