"""A numerical probe of a plant FMU's structure (``ftcf check --probe``).

The law is for strict-feedback plants (docs/law.md §1),

    x_m' = g_m x_{m+1} + f_m(x_1..x_m) + d_m  m = 1..n-1, g_m > 0 constant
    x_n' = f_n(x) + b u + d_n                 b > 0 constant,

and the structure of an FMU cannot be read from it. The probe estimates the Jacobian of
``x' = F(x, u)`` at a few states around the scenario's ``x0`` by stepping the FMU
itself: for each state ``p`` and input ``u`` its one instance (``fmi2Reset`` between
probes) starts at ``x(t0) = p`` (through the start values that set ``x0``), holds ``u``
for one short step ``h`` (1 % of the scenario's) and
``(x(h) - p) / h`` estimates ``F(p, u)``, with Richardson extrapolation over ``h`` and
``h/2`` removing the O(h) part; central differences in each ``x_j`` and in ``u`` give the
Jacobian. It then says where the estimates disagree with the structure: an ``x_m'``
that depends on ``x_j`` for ``j > m + 1`` or on ``u`` (m < n), a coefficient of
``x_{m+1}`` that is not the ``state_gain`` the controller is told (1 by default), a
gain of ``u`` that is not positive or not constant, and an input gain that differs from
``[controller] input_gain``. Where x are a Model Exchange FMU's continuous states, the
probe sets them directly (no start values needed); without ``x0`` it probes around the
FMU's own x(0).

What it cannot see: a dependence that is absent near the probed states, and the
disturbance's part (the FMU's own); it is a check, not a proof.
"""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np

from ftcf_fmu.errors import ScenarioError, SimulationError
from ftcf_fmu.scenario import Scenario
from ftcf_fmu.scenario.integrators import Integrator

__all__ = ["ProbeResult", "probe_plant_fmu"]


@dataclasses.dataclass(frozen=True)
class ProbeResult:
    """What :func:`probe_plant_fmu` found.

    Attributes
    ----------
    states : ndarray, shape (points, n)
        The probed states ``p``.
    jacobian : ndarray, shape (points, n, n + 1)
        ``d x_m' / d (x_1..x_n, u)`` at each state.
    gain : float
        The median estimate of ``b`` (``d x_n' / du``).
    warnings : tuple of str
        Each disagreement with the structure, in words; empty when it looks right.
    """

    states: np.ndarray
    jacobian: np.ndarray
    gain: float
    warnings: tuple[str, ...]

    def gains(self, digits: int = 6) -> tuple[tuple[float, ...], float]:
        """``(state_gain, input_gain)`` as estimated (the medians over the probed states,
        to ``digits`` significant digits): the coefficient of ``x_{m+1}`` in ``x_m'`` and
        the gain of ``u`` in ``x_n'``."""
        J = np.median(self.jacobian, axis=0)
        n = J.shape[0]
        g = tuple(float(f"{J[m, m + 1]:.{digits}g}") for m in range(n - 1))
        return g, float(f"{self.gain:.{digits}g}")

    def summary(self) -> str:
        """One line per equation: the coefficients the structure fixes, as estimated."""
        n = self.jacobian.shape[1]
        J = np.median(self.jacobian, axis=0)
        lines = []
        for m in range(n - 1):
            lines.append(f"x{m + 1}' = {J[m, m + 1]:.4g} x{m + 2} + f{m + 1}")
        lines.append(f"x{n}' = f{n} + {self.gain:.6g} u")
        return "; ".join(lines)


def probe_plant_fmu(
    sc: Scenario, *, points: int = 4, seed: int = 1, spread: float = 0.1, tol: float = 1e-3
) -> ProbeResult:
    """Estimate the structure of the scenario's plant FMU (module docstring).

    Parameters
    ----------
    sc : Scenario
        With ``[plant] fmu`` whose states can be set (``plant.variables.x0``).
    points : int
        States probed: ``x0`` and ``points - 1`` random ones around it
        (``x0 + spread * (1 + |x0|) * N(0, 1)``, seeded).
    tol : float
        A coefficient that should be 0 (or 1) is reported when it is farther than
        ``tol * (1 + max |row|)``; the gain when it varies by more than ``tol * |b|``.

    Raises
    ------
    ScenarioError
        The plant is not an FMU, or its states cannot be set through start values.
    SimulationError
        An FMU call failed (the message names it and the state).
    """
    spec = sc.plant_fmu
    if spec is None:
        raise ScenarioError(f"scenario {sc.name!r}: the probe is for a plant FMU")
    n = sc.n
    rng = np.random.default_rng(seed)
    h = sc.experiment.step * 1e-2
    with _Stepper(sc) as step:
        x0 = step.initial() if sc.x0 is None else np.array(sc.x0, dtype=float)
        states = [x0] + [
            x0 + spread * (1 + np.abs(x0)) * rng.standard_normal(n) for _ in range(points - 1)
        ]

        def F(p, u):  # x' at (p, u), O(h^2) by Richardson over h and h/2
            return 2 * step(p, u, h / 2) - step(p, u, h)

        jac, affine = [], []
        for p in states:
            J = np.empty((n, n + 1))
            for j in range(n):
                e = np.zeros(n)
                e[j] = 1e-4 * (1 + abs(p[j]))
                J[:, j] = (F(p + e, 0.0) - F(p - e, 0.0)) / (2 * e[j])
            up, mid, down = F(p, 1.0), F(p, 0.0), F(p, -1.0)
            J[:, n] = (up - down) / 2
            jac.append(J)
            affine.append((up - mid)[-1] - (mid - down)[-1])  # 0 when x_n' is affine in u
    jac = np.array(jac)
    gain = float(np.median(jac[:, -1, n]))
    warnings = _disagreements(sc, np.array(states), jac, gain, tol, np.array(affine))
    return ProbeResult(states=np.array(states), jacobian=jac, gain=gain, warnings=warnings)


def _disagreements(sc, states, jac, gain, tol, affine) -> tuple[str, ...]:
    """Each kind of disagreement once, at the probed state where it is largest."""
    n = sc.n
    out: list[str] = []
    scale = tol * (1 + np.max(np.abs(jac), axis=2))  # (points, n): each row's tolerance
    told_g = np.broadcast_to(np.asarray(sc.controller.state_gain, dtype=float), (n - 1,))
    est_g = np.median(jac[:, np.arange(n - 1), np.arange(1, n)], axis=0)
    est = ", ".join(f"{v:.6g}" for v in est_g)

    def worst(values, limits):
        k = int(np.argmax(np.abs(values) - limits))
        at = ", ".join(f"{v:.4g}" for v in states[k])
        return (abs(values[k]) > limits[k]), values[k], f"at x = [{at}]"

    for m in range(n - 1):
        args = "x1" if m == 0 else f"x1..x{m + 1}"
        for j in range(m + 2, n):
            bad, v, at = worst(jac[:, m, j], scale[:, m])
            if bad:
                out.append(
                    f"x{m + 1}' depends on x{j + 1} (d/dx{j + 1} = {v:.4g} {at}); the law "
                    f"needs x{m + 1}' = g{m + 1} x{m + 2} + f{m + 1}({args}): check the "
                    "order of plant.variables.x"
                )
        g = float(told_g[m])
        bad, v, at = worst(jac[:, m, m + 1] - g, scale[:, m])
        if bad:
            c = v + g
            fix = (
                f"set [controller] state_gain = [{est}]"
                if np.all(est_g > 0)
                else f"the law needs a constant g{m + 1} > 0 (docs/law.md §1)"
            )
            out.append(
                f"the coefficient of x{m + 2} in x{m + 1}' is {c:.4g} {at}, and the "
                f"controller is told state_gain[{m + 1}] = {g:g}: {fix}"
            )
        bad, v, at = worst(jac[:, m, n], scale[:, m])
        if bad:
            out.append(
                f"x{m + 1}' depends on u (d/du = {v:.4g} {at}); the law needs u in x{n}' only"
            )
    b = jac[:, -1, n]
    if gain <= 0:
        out.append(
            f"the gain of u in x{n}' is {gain:.4g}, not > 0 (reverse the sign of the "
            "input, or of the states)"
        )
    elif np.max(np.abs(b - gain)) > tol * abs(gain) or np.max(np.abs(affine)) > tol * abs(gain):
        out.append(
            f"the gain of u in x{n}' is not constant: {b.min():.4g} to {b.max():.4g} "
            f"over the probed states (the law needs x{n}' = f{n}(x) + b u, b "
            "constant)"
        )
    told = sc.controller.input_gain
    if gain > 0 and abs(gain - told) > 1e-2 * abs(gain):
        out.append(
            f"the gain of u is {gain:.6g} and the controller is told input_gain = {told:g}: "
            f"set [controller] input_gain = {gain:.6g}"
        )
    return tuple(out)


class _Stepper:
    """The plant FMU's one instance, reset, started at a state and stepped once per call."""

    def __init__(self, sc: Scenario) -> None:
        self.sc = sc

    def __enter__(self):
        from ftcf_fmu.engines.me_slave import open_plant  # deferred: 6 ms at start-up

        spec = self.sc.plant_fmu
        # FMI 2.0 or 3.0; co-simulation, or Model Exchange integrated here (me_slave.py)
        if spec.x0_names is None and spec.interface != "me":
            raise ScenarioError(
                f"scenario {self.sc.name!r}: the probe sets the plant FMU's state through "
                f"start values and {spec.path.name} has none for x: name the parameters that "
                "set x(0) in plant.variables.x0 (a Model Exchange FMU whose x are its states "
                'needs none: interface = "me")'
            )
        if spec.interface == "me":  # the probe's steps are 1e-5 s: RK4 is exact enough
            spec = dataclasses.replace(spec, integrator=Integrator(method="rk4"))
        md, self.fmu, self._dir = open_plant(spec, "probe", t0=self.sc.experiment.start_time)
        self.var = {v.name: v for v in md.modelVariables}
        self.positions = None
        if spec.x0_names is None:
            self.positions = self.fmu.state_positions(spec.x)
            if self.positions is None:
                raise ScenarioError(
                    f"scenario {self.sc.name!r}: the probe sets x, and {spec.path.name} has "
                    "neither start values for x (plant.variables.x0) nor x among its "
                    "continuous states"
                )
        self.spec = spec
        # One instance, reset between the probes (fmi2Reset): a plain pythonfmu 0.7
        # binary instantiated a second time crashes the process at the next load
        # (docs/pythonfmu-faults.md, findClass), and a reset is what FMI 2.0 offers.
        self.fmu.instantiate()
        self.used = False
        return self

    def _set(self, name, value) -> None:
        from ftcf_fmu.engines.fmi3 import set_value  # deferred: 1 ms at start-up

        set_value(self.fmu, self.var[name], value)

    def _start(self, p, u: float) -> None:
        """The FMU initialized (reset first) with ``u``, at the state ``p`` when given:
        through the start values that set x(0), or a Model Exchange FMU's continuous
        states where x are its states."""
        spec, t0 = self.spec, self.sc.experiment.start_time
        if self.used:  # back to the instantiated state, start values as built
            self.fmu.reset()
        self.used = True
        self.fmu.setupExperiment(startTime=t0)
        self.fmu.enterInitializationMode()
        for name, value in spec.start_values.items():
            self._set(name, value)
        if p is not None and spec.x0_names is not None:
            for name, value in zip(spec.x0_names, p, strict=True):
                self._set(name, value)
        self._set(spec.u, u)
        self.fmu.exitInitializationMode()
        if p is not None and spec.x0_names is None:
            self.fmu.set_states(self.positions, p)

    def initial(self) -> np.ndarray:
        """The FMU's own x(0), after its initialization."""
        from fmpy.fmi1 import FMICallException  # deferred: fmpy, 34 ms at start-up

        try:
            self._start(None, 0.0)
            return np.array(self.fmu.getReal([self.var[x].valueReference for x in self.spec.x]))
        except FMICallException as exc:
            name = self.spec.path.name
            raise SimulationError(f"plant FMU {name}: {exc} (initializing)") from None

    def __call__(self, p, u: float, h: float) -> np.ndarray:
        from fmpy.fmi1 import FMICallException  # deferred: fmpy, 33 ms at start-up

        spec, t0 = self.spec, self.sc.experiment.start_time
        xs = [self.var[x].valueReference for x in spec.x]
        try:
            self._start(p, u)
            start = np.array(self.fmu.getReal(xs))
            self.fmu.doStep(currentCommunicationPoint=t0, communicationStepSize=h)
            end = np.array(self.fmu.getReal(xs))
        except FMICallException as exc:
            raise SimulationError(
                f"plant FMU {spec.path.name}: {exc} (probing x = {list(p)}, u = {u:g})"
            ) from None
        if not np.allclose(start, p, rtol=1e-12, atol=1e-12):
            raise SimulationError(
                f"plant FMU {spec.path.name}: after setting {list(spec.x0_names)} to "
                f"{list(p)} its x is {start.tolist()}: plant.variables.x0 does not name "
                "what sets x(0)"
            )
        return (end - p) / h

    def __exit__(self, *exc) -> None:
        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
        finally:  # the library stays loaded, as the master and the sampled engine leave it
            if self._dir is not None:
                shutil.rmtree(self._dir, ignore_errors=True)
