"""FMI variable names of the controller FMU's parameters (no pythonfmu import).

One mapping from :class:`ControllerParams` to the FMU's flat parameter names, used
by the slave for its start values and by the co-simulation engine to set a
scenario's values.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from ftcf_fmu.core.differentiator import DifferentiatorParams
from ftcf_fmu.core.law import DIFFERENTIATOR_VALUES
from ftcf_fmu.core.params import LAW_SCALARS, PER_FILTER, PER_STEP, ControllerParams
from ftcf_fmu.errors import ParameterError

__all__ = ["controller_start_values", "baseline_start_values"]


def controller_start_values(p: ControllerParams) -> dict[str, float | int | bool]:
    """The controller FMU's parameter values for ``p`` (``"l1[1]"``, ``"fuzzy_rules"``...).

    Raises
    ------
    ParameterError
        The fuzzy centres are not evenly spaced (the FMU describes them by their count,
        first and last centre).
    """
    out: dict[str, float | int | bool] = {}
    for key in PER_STEP + PER_FILTER:
        for m, v in enumerate(getattr(p, key)):
            out[f"{key}[{m + 1}]"] = float(v)
    for key in LAW_SCALARS:
        out[key] = float(getattr(p, key))
    c = np.asarray(p.centres, dtype=float)
    if c.size > 2 and not np.allclose(np.diff(c), c[1] - c[0], rtol=1e-12, atol=0):
        raise ParameterError(
            f"fuzzy centres = {c.tolist()} are not evenly spaced; the controller FMU takes "
            "evenly spaced centres (fuzzy_rules, fuzzy_centre_min, fuzzy_centre_max)"
        )
    out["fuzzy_rules"] = int(c.size)
    out["fuzzy_centre_min"] = float(c[0])
    out["fuzzy_centre_max"] = float(c[-1])
    out["fuzzy_width"] = float(p.width)
    out["observer_init_state"] = p.observer_init == "state"
    out["filter_init_vartheta"] = p.filter_init == "vartheta"
    out["observers"] = bool(p.observers)
    out["compensation"] = bool(p.compensation)
    # docs/law.md §9: the law on the output (the defaults when it measures the state)
    d = p.differentiator or DifferentiatorParams(n=p.n)
    out["measurement_output"] = p.measurement == "output"
    out["differentiator_order"] = int(d.order)
    for key in DIFFERENTIATOR_VALUES:
        out[f"differentiator_{key}"] = float(getattr(d, key))
    return out


def baseline_start_values(params, sample_time: float) -> dict[str, float | bool]:
    """The baseline FMU's parameter values (FtcfPid2, FtcfAdrc2) for PidParams or
    AdrcParams (:mod:`ftcf_fmu.baselines`) and the communication step. ``u_max = None``
    (no limit) is the FMU's ``u_max = 0``."""
    out: dict[str, float | bool] = asdict(params)
    if "u_max" in out and out["u_max"] is None:
        out["u_max"] = 0.0
    out["sample_time"] = float(sample_time)
    return out


def _camel(key: str) -> str:
    return "".join(part.capitalize() for part in key.split("_"))
