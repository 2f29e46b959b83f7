"""Plant models for ftcf-fmu: strict-feedback systems of the class (1).

Pure numpy; nothing here imports fmpy or pythonfmu.
"""

if __name__ == "plants":  # the checkout's folder imported by its own name: one module
    import importlib
    import pkgutil
    import sys

    # the package and each of its (light) modules, under both names
    sys.modules[__name__] = importlib.import_module("ftcf_fmu.plants")
    for _m in pkgutil.iter_modules(__path__):
        sys.modules[f"plants.{_m.name}"] = importlib.import_module(f"ftcf_fmu.plants.{_m.name}")
else:  # installed as ftcf_fmu.plants (pyproject.toml's package-dir)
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
