"""ftcf-fmu: the fixed-time command-filtered controller of Wu, Zhang, Xing and Sun
(Mathematics 2024, 12(23), 3816) as FMI co-simulation and Model Exchange FMUs.

The public API is what this module exports (docs/api.md). It imports nothing but the
FMI-free core and the errors when it is imported, so that it can be shipped inside an
FMU; the engines, the builder and the scenario reader are imported when one of their
names is first used (``ftcf_fmu.simulate_cosim`` imports ``ftcf_fmu.engines.cosim``).
"""

from ftcf_fmu.core import Controller, ControllerParams, ControllerState, Law, Reference
from ftcf_fmu.errors import (
    ConditionWarning,
    FmuFileError,
    FtcfError,
    InputError,
    ParameterError,
    ScenarioError,
    SimulationError,
)

__version__ = "0.2.0"

#: The rest of the public API, imported on first use: name -> "module:attribute".
_LAZY = {
    "Scenario": "ftcf_fmu.scenario:Scenario",
    "load_scenario": "ftcf_fmu.scenario:load_scenario",
    "scenario_from_dict": "ftcf_fmu.scenario:scenario_from_dict",
    "simulate_batch": "ftcf_fmu.engines.batch:simulate_batch",
    "Trajectory": "ftcf_fmu.trajectory:Trajectory",
    "summary": "ftcf_fmu.metrics:summary",
    "simulate_cosim": "ftcf_fmu.engines.cosim:simulate_cosim",
    "simulate_monolithic": "ftcf_fmu.engines.monolithic:simulate_monolithic",
    "simulate_me": "ftcf_fmu.engines.modelexchange:simulate_me",
    "simulate_sampled": "ftcf_fmu.engines.sampled:simulate_sampled",
    "probe_plant_fmu": "ftcf_fmu.engines.probe:probe_plant_fmu",
    "Master": "ftcf_fmu.engines.master:Master",
    "Component": "ftcf_fmu.engines.master:Component",
    "Connection": "ftcf_fmu.engines.master:Connection",
    "build_all": "ftcf_fmu.fmu.build:build_all",
    "ensure_fmus": "ftcf_fmu.fmu.build:ensure_fmus",
    "fmu_dir": "ftcf_fmu.paths:fmu_dir",
}

__all__ = [
    "ConditionWarning",
    "Controller",
    "ControllerParams",
    "ControllerState",
    "FmuFileError",
    "FtcfError",
    "InputError",
    "Law",
    "ParameterError",
    "Reference",
    "ScenarioError",
    "SimulationError",
    "__version__",
    *_LAZY,
]


def __getattr__(name: str):
    if name in _LAZY:
        module, _, attr = _LAZY[name].partition(":")
        value = getattr(__import__(module, fromlist=[attr]), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'ftcf_fmu' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
