"""Strict-feedback plants of the class (1) with their disturbance models.

    x_m' = x_{m+1} + f_m(x_1..x_m) + d_m(t)      m = 1..n-1
    x_n' = f_n(x_1..x_n) + b u + d_n(t)
    y    = x_1

Each plant is a validated, immutable object. ``rhs`` is the fast tier (no checks)
and broadcasts over leading batch axes of ``x``; the FMU, the monolithic engine
and the batch path all call it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np

from ftcf_fmu.core.loop import rk4_step
from ftcf_fmu.errors import ParameterError

__all__ = ["ParamSpec", "Disturbance", "Plant"]


class ParamSpec(NamedTuple):
    """Description of one plant parameter: default, open/closed range, unit, meaning."""

    default: float
    lo: float
    hi: float
    unit: str
    description: str
    lo_open: bool = True


def _number(label: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        raise ParameterError(f"{label} = {v!r} must be a number")
    return float(v)


@dataclass(frozen=True)
class Disturbance:
    """``d_m(t) = amplitude_m * sin(frequency_m * t + phase_m)``, one entry per channel.

    Frequencies are angular (rad/s), as in the paper's ``0.1 sin(0.1 t)``.
    """

    amplitude: tuple[float, ...]
    frequency: tuple[float, ...]
    phase: tuple[float, ...]

    @classmethod
    def create(cls, n: int, amplitude=0.0, frequency=0.1, phase=0.0) -> Disturbance:
        """Build and validate; scalars are broadcast to the ``n`` channels."""
        out = {}
        for name, value in (("amplitude", amplitude), ("frequency", frequency), ("phase", phase)):
            vals = list(value) if isinstance(value, (list, tuple, np.ndarray)) else [value] * n
            if len(vals) != n:
                raise ParameterError(
                    f"disturbance {name} has {len(vals)} values, "
                    f"expected 1 or {n} (one per channel)"
                )
            vals = [_number(f"disturbance {name}[{i + 1}]", v) for i, v in enumerate(vals)]
            for i, v in enumerate(vals):
                if not math.isfinite(v):
                    raise ParameterError(
                        f"disturbance {name}[{i + 1}] = {v!r} is outside (-inf, inf)"
                    )
                if name == "frequency" and v < 0:
                    raise ParameterError(
                        f"disturbance frequency[{i + 1}] = {v:g} is outside [0, inf)"
                    )
            out[name] = tuple(vals)
        return cls(**out)

    @property
    def n(self) -> int:
        return len(self.amplitude)

    def evaluate(self, t) -> np.ndarray:
        """``d(t)``, shape ``np.shape(t) + (n,)``."""
        a = np.asarray(self.amplitude)
        w = np.asarray(self.frequency)
        ph = np.asarray(self.phase)
        return a * np.sin(np.multiply.outer(t, w) + ph)


class Plant:
    """Base class of the plants. Subclasses set the class attributes and ``_f``.

    Parameters
    ----------
    disturbance : Disturbance, optional
        The disturbance model; zero if not given.
    **parameters
        Physical parameters named in ``PARAMETERS``; missing ones take their default.
    """

    #: Registry key used by scenario files (``[plant] model = ...``).
    key: ClassVar[str]
    #: Plant order.
    n: ClassVar[int]
    title: ClassVar[str]
    #: Where the model comes from.
    source: ClassVar[str]
    PARAMETERS: ClassVar[dict[str, ParamSpec]]
    #: Names, units and descriptions of the states.
    STATES: ClassVar[tuple[tuple[str, str, str], ...]]
    #: Unit of u and of the time axis.
    INPUT_UNIT: ClassVar[str] = ""
    #: The unit of the plant's time (the FMU's time axis and step are read in it).
    TIME_UNIT: ClassVar[str] = "s"

    @classmethod
    def disturbance_units(cls) -> list[str | None]:
        """Unit of each channel's disturbance ``d_m`` in the class (1): that of
        ``x_{m+1}`` (it is added to it in ``x_m'``) for ``m < n``, that of ``u`` for
        ``m = n``. ``None`` where the plant declares no unit."""
        units = [cls.STATES[m + 1][1] for m in range(cls.n - 1)] + [cls.INPUT_UNIT]
        return [u or None for u in units]

    def __init__(self, *, disturbance: Disturbance | None = None, **parameters) -> None:
        unknown = set(parameters) - set(self.PARAMETERS)
        if unknown:
            raise ParameterError(
                f"unknown parameter(s) {sorted(unknown)} for plant {self.key!r}; "
                f"allowed: {sorted(self.PARAMETERS)}"
            )
        values = {}
        for name, spec in self.PARAMETERS.items():
            v = _number(name, parameters.get(name, spec.default))
            ok_lo = v > spec.lo if spec.lo_open else v >= spec.lo
            if not (math.isfinite(v) and ok_lo and v < spec.hi):
                left = "(" if spec.lo_open else "["
                hi = "inf" if spec.hi == math.inf else f"{spec.hi:g}"
                raise ParameterError(
                    f"{self.key} parameter {name} = {v:g} is outside {left}{spec.lo:g}, {hi})"
                )
            values[name] = v
        self.parameters = values
        if disturbance is None:
            disturbance = Disturbance.create(self.n)
        if disturbance.n != self.n:
            raise ParameterError(
                f"disturbance has {disturbance.n} channels, plant {self.key!r} has n = {self.n}"
            )
        self.disturbance = disturbance
        self._d_amp = np.asarray(disturbance.amplitude)
        self._d_w = np.asarray(disturbance.frequency)
        self._d_ph = np.asarray(disturbance.phase)
        self._setup()

    def _setup(self) -> None:
        """Precompute constants from ``self.parameters`` (subclass hook)."""

    @classmethod
    def value_layout(cls) -> list[tuple[str, int]]:
        """``(name, size)`` of the plant's parameter vector in the generated C
        (``ftcf_fmu.compiled.codegen``): the physical parameters in ``PARAMETERS`` order,
        then ``d_amplitude``, ``d_frequency``, ``d_phase`` (``n`` each)."""
        n = cls.n
        return [(name, 1) for name in cls.PARAMETERS] + [
            ("d_amplitude", n),
            ("d_frequency", n),
            ("d_phase", n),
        ]

    def values(self) -> list[float]:
        """This plant's parameter vector in :meth:`value_layout` order."""
        d = self.disturbance
        return [self.parameters[name] for name in self.PARAMETERS] + [
            *d.amplitude,
            *d.frequency,
            *d.phase,
        ]

    # -------------------------------------------------------------- the model
    def f(self, x: np.ndarray) -> np.ndarray:
        """The unknown functions ``f_1..f_n`` at ``x`` (shape (..., n))."""
        return self._f(np.asarray(x, dtype=float))

    def _f(self, x: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    #: Gain ``b`` of the input in the last channel (1 for the class (1)).
    def input_gain(self) -> float:
        return 1.0

    def d(self, t) -> np.ndarray:
        """Disturbance ``d(t)`` of every channel, shape ``np.shape(t) + (n,)``."""
        return self._d_amp * np.sin(np.multiply.outer(t, self._d_w) + self._d_ph)

    def rhs(self, t, x, u, d_ext=0.0) -> np.ndarray:
        """``x'`` for state ``x`` (..., n), input ``u`` (...), extra disturbance ``d_ext``.

        Fast tier: no checks. ``d_ext`` (scalar or (..., n)) is added to ``d(t)``.
        """
        dx = self._f(x) + self.d(t) + d_ext
        dx[..., :-1] += x[..., 1:]
        dx[..., -1] += self.input_gain() * u
        return dx

    def rest(self, x1: float) -> tuple[np.ndarray, float]:
        """The state and input that hold ``x_1 = x1`` at rest with no disturbance:
        ``x' = 0`` solved channel by channel, ``x_{m+1} = -f_m / g_m`` and ``u = -f_n / b``,
        each channel's affine coefficient evaluated from :meth:`rhs` (so any plant of the
        class (1), a plant from equations too). What holding a reference needs at the
        least (the tuner's budget check)."""
        n = self.n
        x = np.zeros(n)
        x[0] = x1
        off = -self.d(0.0)  # the plant's own disturbance out of rhs
        for m in range(n - 1):
            lo = self.rhs(0.0, x, 0.0, off)[m]
            x[m + 1] = 1.0
            g = self.rhs(0.0, x, 0.0, off)[m] - lo
            x[m + 1] = -lo / g
        lo = self.rhs(0.0, x, 0.0, off)[-1]
        b = self.rhs(0.0, x, 1.0, off)[-1] - lo
        return x, float(-lo / b)

    def hold_step(self, t: float, x, u, h: float, substeps: int = 1, d_ext=0.0) -> np.ndarray:
        """Classical RK4 over ``[t, t + h]`` in ``substeps`` equal steps, ``u`` and ``d_ext``
        held, ``d(t)`` evaluated at the stage times (fast tier: no checks).

        The plant FMU's ``doStep`` and the in-process benchmark both call this.
        """
        dt = h / substeps
        for i in range(substeps):
            x = rk4_step(lambda ti, xi: self.rhs(ti, xi, u, d_ext), t + i * dt, x, dt)
        return x

    def output(self, x) -> np.ndarray:
        """``y = x_1``."""
        return np.asarray(x)[..., 0]

    def __repr__(self) -> str:
        ps = ", ".join(f"{k}={v:g}" for k, v in self.parameters.items())
        return f"{type(self).__name__}({ps}, {self.disturbance})"
