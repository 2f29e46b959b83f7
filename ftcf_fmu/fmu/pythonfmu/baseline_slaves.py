"""The baseline controllers (PID, linear ADRC) as pythonfmu slaves with the controller
FMU's inputs and output (FtcfPid2, FtcfAdrc2).

A module of its own because it imports the baselines' packages (simple-pid, pyadrc,
and with pyadrc scipy), which the controller, plant and reference FMUs do not need.
"""

from __future__ import annotations

import math

import numpy as np

from ftcf_fmu.baselines import AdrcController, AdrcParams, PidController, PidParams
from ftcf_fmu.errors import ParameterError
from ftcf_fmu.fmu.pythonfmu.slave_base import FmiUsageError, _Slave

__all__ = ["BaselineSlave"]


class BaselineSlave(_Slave):
    """A baseline controller of :mod:`ftcf_fmu.baselines` (PID or ADRC) with the
    controller FMU's inputs ``x[1..n], xd, xd_dot`` and output ``u``.

    ``KIND`` (``"pid"`` or ``"adrc"``), ``ORDER`` and ``START`` are set by the
    generated script. ``u_k`` is computed from the state and the inputs at ``t_k``
    (direct feedthrough); ``do_step`` commits the controller's state update.
    """

    KIND: str = "pid"
    ORDER: int = 2
    START: dict = {}
    DEFAULT_EXPERIMENT = (0.0, 50.0, 1e-3)
    _PARAMS = {
        "pid": (
            ("kp", "proportional gain kp of u = kp e + ki int(e) + kd e', e = xd - x1", 0.0),
            ("ki", "integral gain ki", 0.0),
            ("kd", "derivative gain kd (on the error)", 0.0),
            ("u_max", "limit |u| <= u_max (and anti-windup); 0 = no limit", 0.0),
        ),
        "adrc": (
            ("b0", "input gain b0 of the nominal model x1'' = b0 u", 0.0),
            ("w_cl", "closed-loop bandwidth in rad/s", 0.0),
            ("k_eso", "observer bandwidth relative to w_cl", 0.0),
            (
                "u_max",
                "limit |u| <= u_max (pyadrc's m_lim; its observer takes the limited u); "
                "0 = no limit",
                0.0,
            ),
        ),
    }

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        n, kind = self.ORDER, self.KIND
        what = {
            "pid": "PID controller (simple-pid) on the output error e = xd - x1",
            "adrc": "second-order linear ADRC (pyadrc StateSpace) on the output x1, with "
            "reference feedforward r = xd + (Kd/Kp) xd_dot",
        }[kind]
        self.description = (
            f"Baseline for comparison with the fixed-time controller: {what}. Same inputs "
            f"and output as FtcfController{n}; sampled at the communication step."
        )
        self._p: dict = {}
        self._x = [0.0] * n
        self._ref = [0.0, 0.0]
        self._ctrl = None
        self._s: np.ndarray | None = None
        self._aux = None
        self._u = 0.0
        self._dirty = True
        for m in range(n):
            self._real_input(f"x[{m + 1}]", self._x, m, f"measured plant state x_{m + 1}")
        self._real_input("xd", self._ref, 0, "reference x_d(t)")
        self._real_input("xd_dot", self._ref, 1, "derivative of the reference x_d'(t)")
        self._real_output("u", 0, "control input u", depends_on=list(self._in_names))
        for key, desc, lo in self._PARAMS[kind]:
            self._real_param(key, self._p, key, float(self.START.get(key, 0.0)), desc, None, lo)
        self._real_param(
            "sample_time",
            self._p,
            "sample_time",
            float(self.START.get("sample_time", self.DEFAULT_EXPERIMENT[2])),
            "sample time h of the discrete controller = the communication step",
            "s",
            0.0,
        )
        if kind == "adrc":
            self._bool_param(
                "feedforward",
                self._p,
                "feedforward",
                bool(self.START.get("feedforward", True)),
                "reference feedforward r = xd + (Kd/Kp) xd_dot",
            )

    def _exit_init(self) -> None:
        p = self._p
        if not (math.isfinite(p["sample_time"]) and p["sample_time"] > 0):
            raise ParameterError(f"sample_time = {p['sample_time']!r} is outside (0, inf)")
        if self.KIND == "pid":
            u_max = p["u_max"] if p["u_max"] > 0 else None
            self._ctrl = PidController(PidParams(p["kp"], p["ki"], p["kd"], u_max), n=self.ORDER)
        else:
            self._ctrl = AdrcController(
                AdrcParams(
                    p["b0"],
                    p["w_cl"],
                    p["k_eso"],
                    bool(p["feedforward"]),
                    p["u_max"] if p["u_max"] > 0 else None,
                ),
                n=self.ORDER,
            )
        self._s = None
        self._dirty = True

    def _evaluate(self) -> None:
        x = np.array(self._x)
        xd, xd_dot = self._ref
        h = self._p["sample_time"]
        if self._s is None:
            self._s = self._ctrl.init(x, xd, xd_dot, h)
        self._u, self._aux = self._ctrl.output(self._s, x, xd, xd_dot, h)
        self._dirty = False

    def _do_step(self, current_time: float, step_size: float) -> bool:
        h = self._p["sample_time"]
        if abs(step_size - h) > 1e-9 * h:
            # A configuration error no retry can mend: fmi2Fatal (an exception), so that a
            # host such as fmpy's simulate_fmu, which ends quietly on fmi2Discard, says so.
            msg = (
                f"step size {step_size:g} at t = {current_time:g} differs from sample_time = "
                f"{h:g}: this discrete controller steps at its sample time only (fmpy: "
                f"simulate_fmu(..., output_interval={h:g}))"
            )
            self._error(msg)
            raise FmiUsageError(f"{self.instance_name}: {msg}")
        if not self._inputs_finite(self._x + self._ref, current_time):
            return False
        if self._dirty:
            self._evaluate()
        s1 = self._ctrl.update(self._s, np.array(self._x), self._ref[0], self._ref[1], h, self._aux)
        if not all(map(math.isfinite, np.asarray(s1, dtype=float).tolist())):
            self._error(f"the controller state became non-finite at t = {current_time:g}")
            return False
        self._s = s1
        self._dirty = True
        return True

    def _output(self, index: int) -> float:
        if self._ctrl is None:
            return 0.0
        if self._dirty:
            if not all(math.isfinite(v) for v in self._x + self._ref):
                return math.nan  # the next doStep reports the bad input
            self._evaluate()
        return float(self._u)

    def _state(self):
        return {
            "s": None if self._s is None else self._s.tolist(),
            "x": list(self._x),
            "ref": list(self._ref),
        }

    def _restore(self, state):
        self._s = None if state["s"] is None else np.array(state["s"], dtype=float)
        self._x[:] = state["x"]
        self._ref[:] = state["ref"]
        self._dirty = True
