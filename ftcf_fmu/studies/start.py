"""A tuning's starting point from the plant: its time scale gives the law's gains and
the search box (docs/own-plant.md §7, docs/decisions.md row 56).

The package's defaults are the paper's gains for its own plants (time scale about 1 s,
``l_{m,1} = 0.15`` against the proof's ``> 1``); on a plant in physical units they
miss by orders of magnitude. A scenario that states no law gain is tuned from

    w  = max(1, rho(J), omega_r)

the loop's rate, where ``rho(J)`` is the spectral radius of the plant's Jacobian
``dx'/dx`` at rest at the reference's centre (:meth:`plants.base.Plant.rest`; a plant
FMU: the probe's Jacobian at its initial state, :func:`ftcf_fmu.engines.probe.
probe_plant_fmu`) and ``omega_r`` the reference's frequency. The spectral radius is the
plant's fastest own rate in any units of its states (it does not change when a state is
rescaled, so the chain's ``state_gain`` does not enter). The gains are the rates of
docs/law.md §3 at ``w``:

    l1 = 1 + w/2 (the proof's l1 > 1), l2 = 1, l3 = 0.5, varsigma = 5 w,
    c1 = 20 w, c2 = 100 w^2

(the observer five times and the command filter twenty times as fast as the loop; at
``w = 1`` the filter's gains are the package's). ``l2`` and ``l3`` weigh the fractional
powers of ``phi``, which are not rates: 1 and 0.5 are the third-order circuit's own,
the paper's 8 and 4 giving peaks of ``|u|`` ten times larger on the paper's plants.
The search box of :data:`ftcf_fmu.studies.tuning.SEARCH` is scaled the same way:
its rate gains' bounds by ``w``, ``c2``'s by ``w^2`` (unchanged at ``w = 1``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftcf_fmu.core.params import LAW_SCALARS, PER_FILTER, PER_STEP
from ftcf_fmu.scenario import Scenario

__all__ = ["Start", "law_gains_stated", "starting_point"]

#: how each tuned gain scales with the loop's rate w: its start is FACTOR * w**POWER
RULE: dict[str, tuple[float, int]] = {
    "l2": (1.0, 0),
    "l3": (0.5, 0),
    "varsigma": (5.0, 1),
    "c1": (20.0, 1),
    "c2": (100.0, 2),
}


@dataclass(frozen=True)
class Start:
    """The starting point of a tuning on one scenario (module docstring)."""

    rate: float  #: w, the loop's rate (1 / the scenario's time unit)
    plant_rate: float  #: rho(J), the plant's fastest own rate
    reference_rate: float  #: the reference's frequency (0 for a constant)
    gains: dict[str, float]  #: the law's gains at w

    def box(self, search: dict[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
        """``search`` (``{name: (lo, hi)}``) with the rate gains' bounds scaled by ``w``
        (``l1``'s upper bound only: its lower one is the proof's condition) and ``c2``'s
        by ``w**2``; other gains as they are."""
        out = dict(search)
        for name, (lo, hi) in search.items():
            if name == "l1":
                out[name] = (lo, hi * self.rate)
            elif name in RULE and RULE[name][1]:
                s = self.rate ** RULE[name][1]
                out[name] = (lo * s, hi * s)
        return out

    def said(self) -> str:
        """One line: the rate, where it comes from, and the gains."""
        gains = ", ".join(f"{k} = {v:.4g}" for k, v in self.gains.items())
        return (
            f"rate w = {self.rate:.4g} (the plant's own {self.plant_rate:.4g}, the "
            f"reference's {self.reference_rate:.4g}, at least 1): {gains}"
        )


def law_gains_stated(sc: Scenario) -> bool:
    """Whether the scenario's ``[controller]`` table states any of the law's gains (its
    plant's ``state_gain``, ``input_gain`` and an actuator limit are not gains)."""
    own = set(PER_STEP + PER_FILTER + LAW_SCALARS) - {"state_gain", "input_gain", "u_max"}
    return bool(own & set(sc.controller_table))


def starting_point(sc: Scenario, *, jacobian: np.ndarray | None = None) -> Start:
    """The starting point of module docstring for ``sc``.

    Parameters
    ----------
    sc : Scenario
        A plant of the law's class (built in, from equations, or an FMU).
    jacobian : ndarray, optional
        ``dx'/dx`` (n, n) where it is known already (a plant FMU's probe); else computed
        from the plant's equations at rest at the reference's centre.
    """
    J = _rest_jacobian(sc) if jacobian is None else np.asarray(jacobian, dtype=float)
    plant = float(np.max(np.abs(np.linalg.eigvals(J)))) if J.size else 0.0
    r = sc.reference
    ref = 0.0 if r.kind == "constant" else abs(float(r.frequency))
    w = max(1.0, plant, ref)
    gains = {"l1": 1.0 + w / 2}
    gains |= {k: f * w**p for k, (f, p) in RULE.items()}
    return Start(w, plant, ref, {k: float(f"{v:.6g}") for k, v in gains.items()})


def _rest_jacobian(sc: Scenario) -> np.ndarray:
    """``dx'/dx`` of the scenario's plant (from equations, or built in) by central
    differences at the state that holds the reference's centre at rest, without the
    plant's disturbance."""
    plant = sc.make_plant()
    x, u = plant.rest(sc.reference.offset)
    off = -plant.d(0.0)
    n = x.size
    J = np.empty((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1e-6 * (1.0 + abs(x[j]))
        J[:, j] = (plant.rhs(0.0, x + e, u, off) - plant.rhs(0.0, x - e, u, off)) / (2 * e[j])
    if not np.all(np.isfinite(J)):
        raise ArithmeticError(f"scenario {sc.name!r}: the plant's Jacobian at rest is not finite")
    return J
