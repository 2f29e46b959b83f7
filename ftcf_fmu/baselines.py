"""Baselines a control engineer tries first: a PID (simple-pid) and a linear ADRC (pyadrc).

Both are discrete-time controllers sampled at the communication step ``h``, with
the paper's controller's inputs (``x``, ``xd``, ``xd_dot``) and output (``u``),
so that every engine and every FMU host runs them in the same place. They read
only what their structure uses: the PID the output error ``xd - x1``, the ADRC
the measured output ``x1`` and the reference ``xd``.

Explicit state, as for the law: ``init`` returns a flat state vector, ``output``
computes ``u_k`` from the state and the inputs at ``t_k`` without changing
anything, and ``update`` returns the state for ``t_{k+1}``. The packages' own
objects are stateful; each controller keeps one private instance, loads the state
into it before a call and reads the new state out after it, so the arithmetic is
the packages' own (tested against plain use of the packages in
``tests/test_baselines.py``).

Tuning (``ftcf tune``, :func:`ftcf_fmu.studies.compare.tune_baseline`, docs/comparison.md):
both are parameterized by one closed-loop bandwidth ``w`` on the nominal model
``x1'' = b u`` (``b`` = the plant's input gain): the PID places the three poles of
PID + double integrator at ``-w`` (``kp = 3 w^2 / b``, ``ki = w^3 / b``,
``kd = 3 w / b``), the ADRC takes ``w_cl = w``, ``b0 = b`` and an observer
``k_eso = 5`` times faster; ``w`` is then the largest value whose peak ``|u|`` on
the scenario stays within the peak ``|u|`` of the paper's law (the same control
budget).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ftcf_fmu.errors import InputError, ParameterError

__all__ = [
    "PidParams",
    "AdrcParams",
    "PidController",
    "AdrcController",
    "pid_from_bandwidth",
    "adrc_from_bandwidth",
    "ADRC_K_ESO",
]

#: Observer bandwidth of the ADRC relative to the closed loop (Herbst's 3..10).
ADRC_K_ESO = 5.0


def _positive(name: str, v, *, zero_ok: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        raise ParameterError(f"{name} = {v!r} must be a number")
    v = float(v)
    ok = v >= 0 if zero_ok else v > 0
    if not (math.isfinite(v) and ok):
        raise ParameterError(f"{name} = {v:g} is outside {'[0' if zero_ok else '(0'}, inf)")
    return v


@dataclass(frozen=True)
class PidParams:
    """Gains of ``u = kp e + ki int(e) + kd e'`` with ``e = xd - x1`` (simple-pid's form).

    The derivative acts on the error (``differential_on_measurement=False``): the
    reference moves, and a derivative on the measurement alone would lag it.
    ``u_max`` (optional, > 0) clamps ``u`` and the integral (simple-pid's
    ``output_limits``, its anti-windup).
    """

    kp: float
    ki: float
    kd: float
    u_max: float | None = None

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            object.__setattr__(self, name, _positive(name, getattr(self, name), zero_ok=True))
        if self.u_max is not None:
            object.__setattr__(self, "u_max", _positive("u_max", self.u_max))


@dataclass(frozen=True)
class AdrcParams:
    """Second-order linear ADRC of pyadrc (``StateSpace(order=2, ...)``).

    ``b0`` the input gain of the nominal model, ``w_cl`` the closed-loop bandwidth
    (rad/s), ``k_eso`` the observer bandwidth relative to it. pyadrc's law
    ``u = (Kp (r - xhat_1) - Kd xhat_2 - xhat_3) / b0`` has no reference
    derivative; with ``feedforward`` (default) the reference passed to it is
    ``r = xd + (Kd / Kp) xd_dot``, so the derivative term acts on the velocity
    error ``xd_dot - xhat_2`` (without it the ADRC lags a moving reference by
    about ``Kd xd_dot / Kp``: a straw man for tracking).
    """

    b0: float
    w_cl: float
    k_eso: float = ADRC_K_ESO
    feedforward: bool = True
    #: optional limit |u| <= u_max: pyadrc's magnitude limiter ``m_lim`` (its observer
    #: takes the limited u, its anti-windup)
    u_max: float | None = None

    def __post_init__(self) -> None:
        for name in ("b0", "w_cl", "k_eso"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        if self.u_max is not None:
            object.__setattr__(self, "u_max", _positive("u_max", self.u_max))


def pid_from_bandwidth(w: float, b: float) -> PidParams:
    """PID gains placing the poles of PID + ``b/s^2`` at ``-w`` (triple)."""
    w, b = _positive("bandwidth", w), _positive("input gain b", b)
    return PidParams(kp=3 * w**2 / b, ki=w**3 / b, kd=3 * w / b)


def adrc_from_bandwidth(w: float, b: float) -> AdrcParams:
    """ADRC with closed-loop bandwidth ``w``, ``b0 = b`` and ``k_eso = ADRC_K_ESO``."""
    return AdrcParams(b0=_positive("input gain b", b), w_cl=_positive("bandwidth", w))


def _check_h(h) -> float:
    if not (isinstance(h, (int, float, np.floating)) and math.isfinite(h) and h > 0):
        raise InputError(f"h = {h!r} is outside (0, inf)")
    return float(h)


class PidController:
    """simple-pid's ``PID`` as a sampled controller with an explicit state.

    State vector: ``[started, integral, last_error, last_input]``.
    """

    kind = "pid"
    n_required = 1

    def __init__(self, params: PidParams, *, n: int = 2) -> None:
        from simple_pid import PID  # deferred: simple_pid, 1 ms at start-up

        if not isinstance(params, PidParams):
            raise ParameterError(f"params must be a PidParams, got {type(params).__name__}")
        self.params, self.n = params, int(n)
        lim = (None, None) if params.u_max is None else (-params.u_max, params.u_max)
        self._pid = PID(
            params.kp,
            params.ki,
            params.kd,
            setpoint=0.0,
            sample_time=None,
            output_limits=lim,
            differential_on_measurement=False,
            time_fn=lambda: 0.0,
        )

    def init(self, x0, xd0, xd_dot0, h: float) -> np.ndarray:
        _check_h(h)
        return np.array([0.0, 0.0, 0.0, 0.0])

    def _load(self, s) -> None:
        pid = self._pid
        started = s[0] != 0.0
        pid._integral = float(s[1])
        pid._last_error = float(s[2]) if started else None
        pid._last_input = float(s[3]) if started else None
        pid._last_output = None

    def output(self, s, x, xd, xd_dot, h):
        """``u_k`` and the state after the call (``aux``, taken by :meth:`update`)."""
        self._load(s)
        pid = self._pid
        pid.setpoint = float(xd)
        u = pid(float(x[0]), dt=h)
        return float(u), np.array([1.0, pid._integral, pid._last_error, pid._last_input])

    def update(self, s, x, xd, xd_dot, h, aux) -> np.ndarray:
        return aux


class AdrcController:
    """pyadrc's second-order ``StateSpace`` ADRC as a sampled controller.

    Its discrete model is built for one sampling time: ``init`` fixes ``h`` and a
    later call with another ``h`` is an :class:`~ftcf_fmu.errors.InputError`.
    State vector: ``[xhat_1, xhat_2, xhat_3, u_prev]``; the observer starts at
    ``(x1(0), 0, 0)`` (bumpless: no jump of the output estimate at ``t0``).
    """

    kind = "adrc"

    def __init__(self, params: AdrcParams, *, n: int = 2) -> None:
        if not isinstance(params, AdrcParams):
            raise ParameterError(f"params must be an AdrcParams, got {type(params).__name__}")
        if n != 2:
            raise ParameterError(
                f"the ADRC baseline is for plants of order n = 2, got n = {n} "
                "(pyadrc implements first- and second-order ADRC only)"
            )
        self.params, self.n = params, int(n)
        self._adrc = None
        self._h: float | None = None

    def _make(self, h: float) -> None:
        import pyadrc  # deferred: pyadrc, 846 ms at start-up

        p = self.params
        lim = (None, None) if p.u_max is None else (-p.u_max, p.u_max)
        self._adrc = pyadrc.StateSpace(
            order=2, delta=h, b0=p.b0, w_cl=p.w_cl, k_eso=p.k_eso, m_lim=lim
        )
        # Reference feedforward: r = xd + (Kd / Kp) xd_dot turns pyadrc's
        # Kp (r - xhat_1) - Kd xhat_2 into Kp (xd - xhat_1) + Kd (xd_dot - xhat_2).
        self._ff = self._adrc.Kd / self._adrc.Kp if p.feedforward else 0.0
        self._h = h

    def init(self, x0, xd0, xd_dot0, h: float) -> np.ndarray:
        h = _check_h(h)
        if self._h != h:
            self._make(h)
        return np.array([float(x0[0]), 0.0, 0.0, 0.0])

    def output(self, s, x, xd, xd_dot, h):
        if self._adrc is None or abs(h - self._h) > 1e-12 * self._h:
            raise InputError(
                f"step h = {h!r} differs from the step {self._h!r} the ADRC was built for "
                "(pyadrc's discrete model is fixed at init)"
            )
        a = self._adrc
        a.xhat = np.array(s[:3], dtype=float).reshape(-1, 1)
        a.ukm1 = float(s[3])
        r = float(xd) + self._ff * float(xd_dot)
        u = float(a(float(x[0]), float(s[3]), r))
        return u, np.concatenate((a.xhat.ravel(), [u]))

    def update(self, s, x, xd, xd_dot, h, aux) -> np.ndarray:
        return aux
