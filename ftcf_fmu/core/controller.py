"""The public tier of the law: an explicit controller state and a stepper.

:class:`Controller` validates once and calls the fast tier (:class:`~ftcf_fmu.core.law.
Law` and :func:`~ftcf_fmu.core.law.hold_step`) without checks; :class:`ControllerState`
is the state object in and a new one out (``init`` / ``evaluate`` / ``step``), which
makes an FMU's get/set state, a reset and tests plain (docs/law.md §7).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ftcf_fmu.core.law import INTEGRATORS, SUBSTEPS_MAX, Law, Signals, hold_step
from ftcf_fmu.core.params import ControllerParams
from ftcf_fmu.errors import InputError

__all__ = ["Controller", "ControllerState", "LawOutput", "check_integrator"]


@dataclass(frozen=True, eq=False)
class ControllerState:
    """Explicit controller state: a read-only flat vector with named views.

    Build it with :meth:`Controller.init`; :meth:`Controller.step` returns a new
    one. ``vector`` is what an FMU saves for get/set FMU state.
    """

    vector: np.ndarray
    n: int
    g: int

    def __post_init__(self) -> None:
        v = np.array(self.vector, dtype=float, copy=True)
        v.setflags(write=False)
        object.__setattr__(self, "vector", v)

    @property
    def z1(self) -> np.ndarray:
        """Command-filter states ``z_{m,1} = pi_{m+1}``, m = 1..n-1."""
        return self.vector[..., : self.n - 1]

    @property
    def z2(self) -> np.ndarray:
        """Command-filter states ``z_{m,2} = pi_{m+1}'``, m = 1..n-1."""
        return self.vector[..., self.n - 1 : 2 * (self.n - 1)]

    @property
    def psi(self) -> np.ndarray:
        """Compensation signals ``psi_m``, m = 1..n."""
        k = 2 * (self.n - 1)
        return self.vector[..., k : k + self.n]

    @property
    def xi(self) -> np.ndarray:
        """Observer states ``xi_m``, m = 1..n."""
        k = 2 * (self.n - 1) + self.n
        return self.vector[..., k : k + self.n]

    @property
    def theta_hat(self) -> np.ndarray:
        """Adaptive weights, shape (..., n, g)."""
        k = 2 * (self.n - 1) + 2 * self.n
        v = self.vector[..., k : k + self.n * self.g]
        return v.reshape(v.shape[:-1] + (self.n, self.g))

    @property
    def w(self) -> np.ndarray:
        """The differentiator's states ``w_0..w_r`` (measurement ``"output"``; else empty):
        the estimates of ``y, y', ..., y^(r)`` (docs/law.md §9)."""
        k = 2 * (self.n - 1) + 2 * self.n + self.n * self.g
        return self.vector[..., k:]


class LawOutput(NamedTuple):
    """What :meth:`Controller.evaluate` returns."""

    u: np.ndarray
    derivative: np.ndarray
    signals: Signals


class Controller:
    """Public tier: the law with validated inputs and an explicit state.

    Parameters
    ----------
    params : ControllerParams
        Validated parameters (build them with ``ControllerParams(...)``).

    Examples
    --------
    >>> c = Controller(ControllerParams(n=2))
    >>> s = c.init([0.2, 0.5], 0.0, 0.05)
    >>> out = c.evaluate(s, [0.2, 0.5], 0.0, 0.05)
    >>> s1 = c.step(s, [0.2, 0.5], 0.0, 0.05, h=1e-3)
    """

    def __init__(self, params: ControllerParams | None = None) -> None:
        self.params = ControllerParams() if params is None else params
        self.law = Law(self.params)

    # -------------------------------------------------------------- validation
    def _x(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape[-1:] != (self.law.n,):
            raise InputError(
                f"x has shape {x.shape}, expected a last axis of length n = {self.law.n}"
            )
        if not np.all(np.isfinite(x)):
            raise InputError(f"x = {np.array2string(x)} is not finite")
        return x

    @staticmethod
    def _ref(name: str, v) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(v)):
            raise InputError(f"{name} = {np.array2string(v)} is not finite")
        return v

    def _state(self, state: ControllerState) -> np.ndarray:
        if not isinstance(state, ControllerState):
            raise InputError(f"state must be a ControllerState, got {type(state).__name__}")
        if state.vector.shape[-1] != self.law.size or state.n != self.law.n:
            raise InputError(
                f"state has {state.vector.shape[-1]} entries for n = {state.n}, "
                f"this controller needs {self.law.size} for n = {self.law.n}"
            )
        return state.vector

    def _wrap(self, v: np.ndarray) -> ControllerState:
        return ControllerState(v, self.law.n, self.law.g)

    # ------------------------------------------------------------------ public
    def init(self, x0, xd0, xd_dot0) -> ControllerState:
        """Initial state for the measured ``x(0)`` and reference at ``t0`` (docs/law.md §6.6)."""
        x0 = self._x(x0)
        return self._wrap(
            self.law.initial_state(x0, self._ref("xd", xd0), self._ref("xd_dot", xd_dot0))
        )

    def evaluate(self, state: ControllerState, x, xd, xd_dot, *, t: float = 0.0) -> LawOutput:
        """``u``, the state derivative and the diagnostic signals at one instant.

        The law is time-invariant; ``t`` is accepted for the signature
        ``(t, state, x, xd, xd_dot)`` and not used.
        """
        s = self._state(state)
        u, ds, sig = self.law.rhs(s, self._x(x), self._ref("xd", xd), self._ref("xd_dot", xd_dot))
        return LawOutput(u, ds, sig)

    def step(
        self,
        state: ControllerState,
        x,
        xd,
        xd_dot,
        *,
        h: float,
        substeps: int = 1,
        method: str = "rk4",
    ) -> ControllerState:
        """Integrate the controller state over ``h`` with the inputs held (docs/law.md §7).

        Parameters
        ----------
        h : float
            Step length, ``> 0``.
        substeps : int
            Number of equal internal steps, ``>= 1``.
        method : {"rk4", "euler"}
            Internal integrator.
        """
        if not (np.isfinite(h) and h > 0):
            raise InputError(f"h = {h!r} is outside (0, inf)")
        check_integrator(method, substeps)
        s = self._state(state)
        s1 = hold_step(
            self.law,
            s,
            self._x(x),
            self._ref("xd", xd),
            self._ref("xd_dot", xd_dot),
            float(h),
            int(substeps),
            method,
        )
        if not np.all(np.isfinite(s1)):
            raise InputError("the controller state became non-finite during the step")
        return self._wrap(s1)


def check_integrator(method: str, substeps: int) -> None:
    """Validate the options of :func:`hold_step` (raises InputError naming the value)."""
    if (
        isinstance(substeps, bool)
        or not isinstance(substeps, (int, np.integer))
        or not 1 <= substeps <= SUBSTEPS_MAX
    ):
        raise InputError(f"substeps = {substeps!r} must be an integer in [1, {SUBSTEPS_MAX}]")
    if method not in INTEGRATORS:
        raise InputError(f"method = {method!r} is not one of {INTEGRATORS}")
