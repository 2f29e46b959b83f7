"""pythonfmu slaves of the plants and the reference signal as FMI 2.0 co-simulation FMUs
(the controller's: :mod:`ftcf_fmu.fmu.pythonfmu.slaves`)."""

from __future__ import annotations

import math

import numpy as np

from ftcf_fmu.compiled.cache import fast_plant_from
from ftcf_fmu.core.law import SUBSTEPS_MAX
from ftcf_fmu.core.reference import (
    REFERENCE_CODES,
    REFERENCE_CODES_TEXT,
    Reference,
    reference_code,
    reference_kind,
)
from ftcf_fmu.errors import ParameterError
from ftcf_fmu.fmu.pythonfmu.slave_base import _TIME_WORDS, _Slave
from ftcf_fmu.plants import Disturbance

__all__ = ["PlantSlave", "ReferenceSlave"]


class PlantSlave(_Slave):
    """A plant of ``plants/`` (``PLANT`` is set by the generated script).

    RK4 with ``substeps`` internal steps per communication step; ``u`` and ``d_ext``
    are held over the step, ``d(t)`` is evaluated at the RK4 stage times.
    """

    PLANT: type = None  # a plants.Plant subclass
    START_X0: tuple = ()
    START_PARAMETERS: dict = {}
    START_DISTURBANCE: dict = {}
    DEFAULT_EXPERIMENT = (0.0, 50.0, 1e-3)

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        cls = self.PLANT
        n = cls.n
        self.description = (
            f"{cls.title}: strict-feedback plant of order {n} with sinusoidal disturbances "
            f"d_m(t) = amplitude_m sin(frequency_m t + phase_m) plus inputs d_ext[m]. "
            f"Source: {cls.source}. Integrated with classical RK4, `substeps` steps per "
            "communication step, u and d_ext held over the step. "
            f"Time is in {_TIME_WORDS.get(cls.TIME_UNIT, cls.TIME_UNIT)}: the host's time "
            f"axis and the communication step of this FMU are read in {cls.TIME_UNIT}."
        )
        self._u = [0.0] + [0.0] * n  # u, d_ext[1..n]
        self._p: dict = {}
        self._x = np.zeros(n)
        self._plant = None
        self._dirty = False
        x0 = self.START_X0 or (0.0,) * n
        dist = {"amplitude": (0.0,) * n, "frequency": (0.1,) * n, "phase": (0.0,) * n}
        dist.update(self.START_DISTURBANCE)

        self._real_input("u", self._u, 0, "control input u", cls.INPUT_UNIT or None)
        d_units = cls.disturbance_units()
        for m in range(n):
            self._real_input(
                f"d_ext[{m + 1}]",
                self._u,
                m + 1,
                f"extra additive disturbance of channel {m + 1}",
                d_units[m],
            )
        for m in range(n):
            name, unit, what = cls.STATES[m]
            self._real_output(name, m, f"state x_{m + 1}: {what}", unit or None)
        self._real_output("y", n, "output y = x_1", cls.STATES[0][1] or None)
        for m in range(n):
            unit = cls.STATES[m][1] or None
            self._real_param(
                f"x0[{m + 1}]", self._p, ("x0", m), x0[m], f"initial state x_{m + 1}(0)", unit
            )
        for pname, spec in cls.PARAMETERS.items():
            self._real_param(
                pname,
                self._p,
                pname,
                self.START_PARAMETERS.get(pname, spec.default),
                spec.description,
                spec.unit or None,
                spec.lo,
                spec.hi,
            )
        for m in range(n):  # d_m(t) = amplitude_m sin(frequency_m t + phase_m)
            for key, what, unit, lo in (
                ("amplitude", "amplitude", d_units[m], None),
                ("frequency", "angular frequency", f"rad/{cls.TIME_UNIT}", 0.0),
                ("phase", "phase", "rad", None),
            ):
                desc = f"{what} of the disturbance d_{m + 1}(t)"
                self._real_param(
                    f"d_{key}[{m + 1}]", self._p, (key, m), dist[key][m], desc, unit, lo
                )
        self._int_param(
            "substeps",
            self._p,
            "substeps",
            1,
            "RK4 steps per communication step (u and d_ext held)",
            1,
            SUBSTEPS_MAX,
        )

    def _exit_init(self) -> None:
        n = self.PLANT.n
        p = self._p
        problems = []
        try:
            dist = Disturbance.create(
                n,
                [p[("amplitude", m)] for m in range(n)],
                [p[("frequency", m)] for m in range(n)],
                [p[("phase", m)] for m in range(n)],
            )
        except ParameterError as exc:
            problems.append(str(exc))
            dist = None
        try:
            plant = self.PLANT(
                disturbance=dist or Disturbance.create(n),
                **{k: p[k] for k in self.PLANT.PARAMETERS},
            )
        except ParameterError as exc:
            problems.append(str(exc))
        x0 = [p[("x0", m)] for m in range(n)]
        for m, v in enumerate(x0):
            if not math.isfinite(v):
                problems.append(f"x0[{m + 1}] = {v!r} is not finite")
        if not 1 <= p["substeps"] <= SUBSTEPS_MAX:
            problems.append(f"substeps = {p['substeps']} is outside [1, {SUBSTEPS_MAX}]")
        if problems:
            raise ParameterError("; ".join(problems))
        self._plant = plant
        # The plant's compiled RK4 step shipped in this FMU, else numpy's.
        self._stepper = self._load_compiled(lambda d: fast_plant_from(d, plant), "plant")
        self._stepper = self._stepper or plant
        self._x = np.array(x0, dtype=float)

    def _do_step(self, current_time: float, step_size: float) -> bool:
        if not self._inputs_finite(self._u, current_time):
            return False
        t = current_time
        with np.errstate(over="ignore", invalid="ignore"):
            x = self._stepper.hold_step(
                t, self._x, self._u[0], step_size, self._p["substeps"], np.array(self._u[1:])
            )
        if not all(map(math.isfinite, x.tolist())):
            self._error(f"the plant state became non-finite in the step from t = {t:g}")
            return False
        self._x = x
        return True

    def _output(self, index: int) -> float:
        if self._plant is None:
            x0 = [self._p[("x0", m)] for m in range(self.PLANT.n)]
            return x0[index] if index < len(x0) else x0[0]
        n = self.PLANT.n
        return float(self._x[index] if index < n else self._x[0])

    def _state(self):
        return {"x": self._x.tolist(), "u": list(self._u)}

    def _restore(self, state):
        self._x = np.array(state["x"], dtype=float)
        self._u[:] = state["u"]


class ReferenceSlave(_Slave):
    """Reference-signal source: outputs ``xd`` and ``xd_dot`` at the current time."""

    START: dict = {}
    DEFAULT_EXPERIMENT = (0.0, 50.0, 1e-3)

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.description = (
            "Reference signal x_d(t) and its exact derivative: kind 1 = sine, "
            "x_d = offset + amplitude sin(frequency t + phase); 2 = cosine; 3 = constant "
            "(x_d = offset). Unit-free: x_d is in the unit of the plant's x_1 and time "
            "in the loop's."
        )
        start = {"kind": "sine", "amplitude": 0.5, "frequency": 0.1, "phase": 0.0, "offset": 0.0}
        start.update(self.START)
        self._p: dict = {}
        self._time = 0.0
        self._ref: Reference | None = None
        self._int_param(
            "kind",
            self._p,
            "kind",
            reference_code(start["kind"]),
            REFERENCE_CODES_TEXT,
            min(REFERENCE_CODES.values()),
            max(REFERENCE_CODES.values()),
        )
        self._real_param("amplitude", self._p, "amplitude", start["amplitude"], "amplitude")
        self._real_param(
            "frequency",
            self._p,
            "frequency",
            start["frequency"],
            "angular frequency, in rad per unit of the loop's time",
            None,
            0.0,
        )
        self._real_param("phase", self._p, "phase", start["phase"], "phase", "rad")
        self._real_param("offset", self._p, "offset", start["offset"], "offset")
        self._real_output("xd", 0, "reference x_d(t)")
        self._real_output("xd_dot", 1, "derivative x_d'(t)")

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        super().setup_experiment(start_time, stop_time, tolerance)
        self._time = float(start_time)

    def _exit_init(self) -> None:
        p = self._p
        self._ref = Reference(
            reference_kind(p["kind"]),  # ParameterError: not one of the codes
            p["amplitude"],
            p["frequency"],
            p["phase"],
            p["offset"],
        )

    def _do_step(self, current_time: float, step_size: float) -> bool:
        self._time = current_time + step_size
        return True

    def _output(self, index: int) -> float:
        ref = self._ref
        if ref is None:  # before the initialization ends: as the native FMU does, a
            p = self._p  # code the table lacks reads NaN (logged), refused at its end
            if p["kind"] not in REFERENCE_CODES.values():
                return math.nan
            ref = Reference(
                reference_kind(p["kind"]),
                p["amplitude"],
                p["frequency"],
                p["phase"],
                p["offset"],
            )
        return ref.scalar(self._time)[index]

    def _state(self):
        return {"time": self._time}

    def _restore(self, state):
        self._time = float(state["time"])
