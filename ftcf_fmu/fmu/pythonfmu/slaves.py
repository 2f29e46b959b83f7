"""pythonfmu slaves: the controller, the plants and the reference as FMI 2.0 CS FMUs
(the plants' and the reference's classes in :mod:`ftcf_fmu.fmu.pythonfmu.plant_slaves`,
their common part in :mod:`~ftcf_fmu.fmu.pythonfmu.slave_base`; importable from here).

The classes are thin: they map FMI variables to the core (``ftcf_fmu.core``,
``plants``) and back. The builder (``ftcf_fmu.fmu.build``) writes one tiny script
per FMU that subclasses one of these with its order and start values, under a
module name of its own (pythonfmu issue #228: every FMU's script module name is
unique, so several FMUs share one interpreter without colliding).

Semantics (docs/law.md §7): the controller reads ``x, xd, xd_dot`` at ``t_k`` and
outputs ``u_k`` with direct feedthrough; ``do_step`` integrates its states over
``[t_k, t_k + h)`` with the inputs held. The plant holds ``u`` over the step.

Failures never produce a silent NaN: a parameter out of range fails
``exitInitializationMode`` with a log message (status error) naming it; a
non-finite input, a non-positive step or a non-finite state ends ``doStep`` with
fmi2Discard (``do_step`` returns False) after an error message.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ftcf_fmu.compiled.cache import fast_law_from
from ftcf_fmu.core.differentiator import ORDER_MAX
from ftcf_fmu.core.law import DIFFERENTIATOR_VALUES, SUBSTEPS_MAX, Law, hold_step, output_vector
from ftcf_fmu.core.params import LAW_SCALARS, PER_FILTER, ControllerParams
from ftcf_fmu.errors import ConditionWarning, ParameterError
from ftcf_fmu.fmu.names import controller_start_values
from ftcf_fmu.fmu.pythonfmu.plant_slaves import PlantSlave, ReferenceSlave
from ftcf_fmu.fmu.pythonfmu.slave_base import FmiUsageError, _Slave

__all__ = ["ControllerSlave", "FmiUsageError", "PlantSlave", "ReferenceSlave"]


class ControllerSlave(_Slave):
    """The paper's controller for a plant of order ``ORDER`` (set by the generated script).

    ``START`` maps parameter names of :class:`ControllerParams` to the default
    scenario's values; the FMU's parameters start from them.
    """

    ORDER: int = 2
    START: dict = {}
    DEFAULT_EXPERIMENT = (0.0, 50.0, 1e-3)

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        n = self.ORDER
        self.description = (
            f"Fixed-time command-filtered adaptive fuzzy controller (Wu, Zhang, Xing, Sun, "
            f"Mathematics 2024, 12(23), 3816) for a strict-feedback plant of order n = {n}. "
            "Direct feedthrough from x, xd, xd_dot to u; the internal states (command "
            "filters, compensation signals, observers, adaptive weights) are integrated "
            "over each communication step with the inputs held. The law is unit-free: its "
            "signals are in the units of the plant it is connected to, and its gains in "
            "those of the loop's time (1/s for a plant in seconds, 1/ns for one in ns), so "
            "no variable carries a unit."
        )
        start = controller_start_values(_quiet_params(dict(self.START), n))
        self._p: dict = {}
        self._x = [0.0] * n
        self._ref = [0.0, 0.0]  # xd, xd_dot
        self._law: Law | None = None
        self._s: np.ndarray | None = None
        self._started = False
        self._dirty = True
        self._out: list[float] = []
        self._ds: np.ndarray | None = None  # derivative at (state, inputs), reused by doStep

        self._register_signals(n)
        self._register_gains(n, start)
        self._register_options(n, start)

    def _register_signals(self, n: int) -> None:
        """The inputs x, xd, xd_dot and the outputs u and the signals of docs/law.md §2, in
        the order of their value references."""
        for m in range(n):
            desc = f"measured plant state x_{m + 1}"
            if m > 0:
                desc += " (not read when measurement_output = true: docs/law.md §9)"
            self._real_input(f"x[{m + 1}]", self._x, m, desc)
        self._real_input("xd", self._ref, 0, "reference x_d(t)")
        self._real_input("xd_dot", self._ref, 1, "derivative of the reference x_d'(t)")
        ins = list(self._in_names)

        names = ["u"]
        descs = ["control input u = vartheta_n, (52)"]
        for label, rng, what in (
            ("kappa", range(1, n + 1), "tracking error kappa_{m} (9)"),
            ("phi", range(1, n + 1), "compensated error phi_{m} = kappa_{m} - psi_{m}"),
            ("psi", range(1, n + 1), "compensation signal psi_{m} (22)"),
            ("vartheta", range(1, n), "virtual control vartheta_{m} (20)"),
            ("pi", range(2, n + 1), "command-filter output pi_{m} (10)"),
            ("pi_dot", range(2, n + 1), "command-filter derivative output pi_{m}' (10)"),
            ("A_hat", range(1, n + 1), "disturbance-observer estimate A_hat_{m} (19)"),
            ("h_hat", range(1, n + 1), "fuzzy approximation h_hat_{m} (16)"),
        ):
            for m in rng:
                names.append(f"{label}[{m}]")
                desc = what.replace("{m}", str(m))
                if label == "psi" and m == n:  # psi_n' = -l_{n,1} psi_n from psi_n(0) = 0
                    desc += (
                        ": identically 0 (psi_n' = -l_{n,1} psi_n from 0), an output for a "
                        "uniform interface"
                    )
                descs.append(desc)
        for m in range(1, n + 1):  # docs/law.md §9.1: what the law reads for x_m
            names.append(f"x_hat[{m}]")
            descs.append(
                f"the law's x_{m}: the input x[{m}] (measurement_output = false), or the "
                + ("measured y" if m == 1 else f"differentiator's estimate of y^({m - 1})")
                + " (true; docs/law.md §9.1)"
            )
        for j, (name, desc) in enumerate(zip(names, descs, strict=True)):
            self._real_output(name, j, desc, depends_on=ins)

    def _register_gains(self, n: int, start: dict) -> None:
        """The law's gains: per step, per command filter, and the scalars."""
        p = self._p
        per_step = {
            "l1": (
                "gain l_{m,1} of -l_{m,1} kappa_m (per unit of time); the proof asks for > 1",
                None,
                0.0,
            ),
            "l2": ("gain l_{m,2} of the sig^gamma1 (finite-time) term", None, 0.0),
            "l3": ("gain l_{m,3} of the sig^gamma2 (fixed-time) term", None, 0.0),
            "r1": ("adaptation gain r_{m,1} (21), per unit of time", None, 0.0),
            "varsigma": ("disturbance-observer gain varsigma_m (19), per unit of time", None, 0.0),
        }
        for key, (desc, unit, lo) in per_step.items():
            for m in range(n):
                self._real_param(
                    f"{key}[{m + 1}]",
                    p,
                    (key, m),
                    start[f"{key}[{m + 1}]"],
                    desc.replace("_m", f"_{m + 1}").replace("{m,", f"{{{m + 1},"),
                    unit,
                    lo,
                )
        per_filter = {
            "c1": ("command-filter gain c_{m,1} (10)", 0.0, None),
            "c2": ("command-filter gain c_{m,2} (10)", 0.0, None),
            "eta": ("command-filter weight eta_m, 0 < eta < 1 (10)", 0.0, 1.0),
            "alpha1": ("command-filter exponent alpha_{m,1}, 0.5 < alpha < 1 (10)", 0.5, 1.0),
            "alpha2": ("command-filter exponent alpha_{m,2}, 1 < alpha < 1 + p (10)", 1.0, None),
            "state_gain": (
                "the plant's state gain g_m > 0: x_m' = g_m times the next state "
                "+ f_m (1: the paper's law, docs/law.md section 1)",
                0.0,
                None,
            ),
        }
        for key, (desc, lo, hi) in per_filter.items():
            for m in range(n - 1):
                self._real_param(
                    f"{key}[{m + 1}]",
                    p,
                    (key, m),
                    start[f"{key}[{m + 1}]"],
                    desc.replace("_m", f"_{m + 1}").replace("{m,", f"{{{m + 1},"),
                    None,
                    lo,
                    hi,
                )
        self._register_scalars(start)

    def _register_scalars(self, start: dict) -> None:
        """The law's scalar parameters and the number of fuzzy rules."""
        p = self._p
        scalars = {
            "epsilon": ("smoothing constant epsilon > 0 of the cancellation term", 0.0, None),
            "gamma1": ("exponent gamma1, 0 < gamma1 < 1", 0.0, 1.0),
            "gamma2": ("exponent gamma2 > 1", 1.0, None),
            "p": ("bound p > 0 of alpha_{m,2} < 1 + p", 0.0, None),
            "theta_hat0": ("initial value of every adaptive weight theta_hat_m", None, None),
            "input_gain": (
                "input gain b > 0 of x_n' = f_n + b u: the output is u = vartheta_n / b "
                "(1: the paper's law)",
                0.0,
                None,
            ),
            "u_max": (
                "the actuator's limit |u| <= u_max told to the law: the output is sat(u), its "
                "excess drives the last compensation signal (inf: none, the paper's law)",
                0.0,
                None,
            ),
            "fuzzy_width": ("width b > 0 of the Gaussian memberships exp(-(x-c)^2/b^2)", 0.0, None),
            "fuzzy_centre_min": ("first fuzzy rule centre", None, None),
            "fuzzy_centre_max": ("last fuzzy rule centre (centres are evenly spaced)", None, None),
        }
        for key, (desc, lo, hi) in scalars.items():
            self._real_param(key, p, key, start[key], desc, None, lo, hi)
        self._int_param(
            "fuzzy_rules",
            p,
            "fuzzy_rules",
            start["fuzzy_rules"],
            "number g >= 1 of fuzzy rules (evenly spaced centres)",
            1,
            None,
        )

    def _register_options(self, n: int, start: dict) -> None:
        """The switches, the differentiator's parameters and the internal integrator."""
        p = self._p
        flags = {
            "observer_init_state": "true: xi(0) = x(0), so A_hat(0) = 0; false: xi(0) = 0",
            "filter_init_vartheta": "true: z_{m,1}(0) = vartheta_m(0), z_{m,2}(0) = 0; "
            "false: both 0",
            "observers": "true: disturbance observers (19) on (the paper's law); false: A_hat = 0",
            "compensation": "true: compensation signals psi (22) on (the paper's law); "
            "false: psi = 0",
        }
        for key, desc in flags.items():
            self._bool_param(key, p, key, start[key], desc)
        self._bool_param(
            "measurement_output",
            p,
            "measurement_output",
            start["measurement_output"],
            "false: the law reads x[1..n] (the paper's); true: it reads y = x[1] only and "
            "a fixed-time differentiator estimates y', .., y^(n-1) (docs/law.md §9)",
        )
        self._int_param(
            "differentiator_order",
            p,
            "differentiator_order",
            start["differentiator_order"],
            f"order r of the differentiator, n - 1 <= r <= {ORDER_MAX} (r >= n: it uses b u; "
            "docs/law.md §9.2)",
            n - 1,
            ORDER_MAX,
        )
        for key, desc, lo, hi in (
            ("lipschitz", "bound L > 0 of the differentiator's Levant terms (§9.2)", 0.0, None),
            ("bandwidth", "scale omega > 0 of the differentiator's uniform term (§9.2)", 0.0, None),
            (
                "degree",
                "degree d in [0, 0.5] of the differentiator's uniform term (§9.2)",
                0.0,
                0.5,
            ),
        ):
            name = f"differentiator_{key}"
            desc += " (docs/law.md §9.2)"
            self._real_param(name, p, name, start[name], desc, None, lo, hi)
        self._int_param(
            "substeps",
            p,
            "substeps",
            1,
            "internal integration steps per communication step (inputs held)",
            1,
            SUBSTEPS_MAX,
        )
        self._int_param(
            "integrator_order",
            p,
            "integrator_order",
            1,
            "internal integrator: 1 = explicit Euler (default), 4 = classical Runge-Kutta",
            1,
            4,
        )

    # ---------------------------------------------------------------- FMI calls
    def _exit_init(self) -> None:
        params = self._params()
        # The law's compiled C shipped in this FMU (the same Law.rhs, generated at build
        # time), else numpy's Law: identical interface, equal to rounding.
        self._law = self._load_compiled(lambda d: fast_law_from(d, params), "law")
        self._law = self._law or Law(params)
        self._method = "euler" if self._p["integrator_order"] == 1 else "rk4"
        self._started = False
        self._dirty = True

    def _do_step(self, current_time: float, step_size: float) -> bool:
        if not self._inputs_finite(self._x + self._ref, current_time):
            return False
        if self._dirty:
            self._evaluate()
        x = np.array(self._x)
        # numpy's overflow warnings stay inside: the state is checked below (a host that
        # turns warnings into errors would otherwise see an exception: fmi2Fatal)
        with np.errstate(all="ignore"):
            s1 = hold_step(
                self._law,
                self._s,
                x,
                self._ref[0],
                self._ref[1],
                step_size,
                self._p["substeps"],
                self._method,
                self._ds,
            )
        if not all(map(math.isfinite, s1.tolist())):
            hint = ""
            if not self._p["measurement_output"]:  # the likeliest cause in a host
                hint = (
                    f"; if x[2..{self.ORDER}] are not connected (y measured only), set "
                    "measurement_output = true (the law on the output, docs/law.md §9)"
                )
            self._error(
                f"the controller state became non-finite in the step from t = "
                f"{current_time:g}{hint}"
            )
            return False
        self._s = s1
        self._started = True
        self._dirty = True
        return True

    # ----------------------------------------------------------------- helpers
    def _params(self) -> ControllerParams:
        """The validated parameters; every bad one is named in one ParameterError."""
        p, n = self._p, self.ORDER
        problems = []
        if p["integrator_order"] not in (1, 4):
            problems.append(f"integrator_order = {p['integrator_order']} is not one of (1, 4)")
        if not 1 <= p["substeps"] <= SUBSTEPS_MAX:
            problems.append(f"substeps = {p['substeps']} is outside [1, {SUBSTEPS_MAX}]")
        kw = {}
        for key in ("l1", "l2", "l3", "r1", "varsigma"):
            kw[key] = [p[(key, m)] for m in range(n)]
        for key in PER_FILTER:
            kw[key] = [p[(key, m)] for m in range(n - 1)]
        for key in LAW_SCALARS:
            kw[key] = p[key]
        g = p["fuzzy_rules"]
        lo, hi = p["fuzzy_centre_min"], p["fuzzy_centre_max"]
        if g < 1:
            problems.append(f"fuzzy_rules = {g} is outside [1, inf)")
        elif g > 1 and not hi > lo:
            problems.append(
                f"fuzzy_centre_max = {hi:g} must be greater than fuzzy_centre_min = {lo:g}"
            )
        good_centres = g >= 1 and (g == 1 or hi > lo)
        kw["centres"] = np.linspace(lo, hi, g) if good_centres and g > 1 else [lo]
        kw["width"] = p["fuzzy_width"]
        kw["observer_init"] = "state" if p["observer_init_state"] else "zero"
        kw["filter_init"] = "vartheta" if p["filter_init_vartheta"] else "zero"
        kw["observers"] = bool(p["observers"])
        kw["compensation"] = bool(p["compensation"])
        if p["measurement_output"]:
            kw["measurement"] = "output"
            kw["differentiator"] = {"order": p["differentiator_order"]} | {
                key: p[f"differentiator_{key}"] for key in DIFFERENTIATOR_VALUES
            }
        try:
            params = _quiet_params(kw, n)
        except ParameterError as exc:
            problems.append(str(exc))
        if problems:
            raise ParameterError("; ".join(problems))
        return params

    def _evaluate(self) -> None:
        if self._law is None:  # before exitInitializationMode: outputs are 0
            self._out = [0.0] * len(self.output_deps)
            self._dirty = True
            return
        x = np.array(self._x)
        xd, xd_dot = self._ref
        if not self._started:
            # docs/law.md §6.6: the internal initial state follows the inputs until the
            # first step (numpy's warnings stay inside; a non-finite output is reported).
            with np.errstate(all="ignore"):
                self._s = self._law.initial_state(x, xd, xd_dot)
        flat = getattr(self._law, "rhs_flat", None)
        if flat is not None:  # the compiled law gives the outputs in this FMU's order
            out, self._ds = flat(self._s, x, xd, xd_dot)
            self._out = out.tolist()
        else:
            with np.errstate(all="ignore"):
                u, self._ds, sig = self._law.rhs(self._s, x, xd, xd_dot)
            self._out = [float(v) for v in output_vector(u, sig)]
        self._out += self._x_hat(x)
        self._dirty = False

    def _x_hat(self, x) -> list[float]:
        """The ``x_hat`` outputs: ``x``, or ``y`` and ``w_1..w_{n-1}`` (docs/law.md §9.1)."""
        w = self._law.s_w
        if w is None:
            return [float(v) for v in x]
        n = self.ORDER
        return [float(x[0])] + [float(v) for v in self._s[w.start + 1 : w.start + n]]

    def _output(self, index: int) -> float:
        return self._outputs([index])[0]

    def _outputs(self, indices: list[int]) -> list[float]:
        if self._dirty:
            if not all(math.isfinite(v) for v in self._x + self._ref):
                return [math.nan] * len(indices)  # the next doStep reports the bad input
            self._evaluate()
        out = self._out
        return [out[i] for i in indices]

    # -------------------------------------------------------------- FMU state
    def _state(self):
        return {
            "s": None if self._s is None else self._s.tolist(),
            "started": self._started,
            "x": list(self._x),
            "ref": list(self._ref),
        }

    def _restore(self, state):
        self._s = None if state["s"] is None else np.array(state["s"], dtype=float)
        self._started = bool(state["started"])
        self._x[:] = state["x"]
        self._ref[:] = state["ref"]
        self._dirty = True


# ---------------------------------------------------------------------- helpers
def _quiet_params(kw: dict, n: int) -> ControllerParams:
    """Build parameters without emitting ConditionWarnings into the host's stderr."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        return ControllerParams(n=n, **kw)
