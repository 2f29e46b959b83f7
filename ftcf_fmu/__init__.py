"""ftcf-fmu: the fixed-time command-filtered controller of Wu, Zhang, Xing and Sun
(Mathematics 2024, 12(23), 3816) as FMI 2.0 co-simulation FMUs.

This top-level module imports nothing but the FMI-free core, so that it can be
shipped inside an FMU; the engines and the CLI live in submodules.
"""

from ftcf_fmu.core import Controller, ControllerParams, ControllerState, Reference
from ftcf_fmu.errors import (
    ConditionWarning,
    FtcfError,
    InputError,
    ParameterError,
    ScenarioError,
    SimulationError,
)

__version__ = "0.1.0"

__all__ = [
    "ConditionWarning",
    "Controller",
    "ControllerParams",
    "ControllerState",
    "FtcfError",
    "InputError",
    "ParameterError",
    "Reference",
    "ScenarioError",
    "SimulationError",
    "__version__",
]
