"""Plant models for ftcf-fmu: strict-feedback systems of the class (1).

Pure numpy; nothing here imports fmpy or pythonfmu.
"""

from .base import Disturbance, ParamSpec, Plant
from .models import PLANTS, PulledCar, TunnelDiodeCircuit, VanDerPol

__all__ = [
    "Disturbance",
    "PLANTS",
    "ParamSpec",
    "Plant",
    "PulledCar",
    "TunnelDiodeCircuit",
    "VanDerPol",
]
