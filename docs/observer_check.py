"""An extended-state observer of y in front of the full-state law: the check of
docs/output-feedback.md ("Against the figure of the issue") and the reference of
tests/test_output_feedback.py (docs/law.md §9.2: the law on the output is this).

    python docs/observer_check.py

prints max |x1 - xd| after 25 s of 50 s on ex1_case1, ex2_case1 and ex2_case3 (sampled
engine, h = 1 ms, the paper's gains, no noise), the observer's poles at -100 (eps =
0.01), RK4 with 10 substeps a sample; beside it the law on y with its default
differentiator.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np

from ftcf_fmu.engines.sampled import LawSampled, simulate_sampled
from ftcf_fmu.errors import ConditionWarning
from ftcf_fmu.scenario import load_scenario


class ObserverInFront:
    """The independent reference: a linear extended-state observer of ``y`` in the
    plant's own coordinates, which uses the law's ``b u`` and its state gains,

        xh_m' = g_m xh_{m+1} + l_m e   (m < n),   xh_n' = b u + xh_{n+1} + l_n e,
        xh_{n+1}' = l_{n+1} e,          e = y - xh_1,

    every pole at ``-omega`` (``l_m = C(n+1, m) omega^m / G_{m-1}``), in front of the
    *full-state* law, which reads ``(y, xh_2, .., xh_n)``; one explicit Euler step a
    sample (as the law's own state takes) or RK4 in ``substeps``. Written from its
    equations: no code of the differentiator or of the law's output path."""

    kind = "observer in front of the full-state law"

    def __init__(self, params, omega: float, *, substeps: int = 0) -> None:
        self.law = LawSampled(params)
        self.substeps = substeps
        n = self.n = params.n
        self.g = np.asarray(params.state_gain, dtype=float)
        self.b = float(params.input_gain)
        G = np.concatenate([[1.0], np.cumprod(self.g)])
        self.l = np.array([math.comb(n + 1, m) * omega**m for m in range(1, n + 2)])
        self.l /= np.concatenate([G, G[-1:]])

    def init(self, x0, xd0, xd_dot0, h):
        xh = np.zeros(self.n + 1)
        xh[0] = x0[0]  # y measured, its derivatives not
        return np.concatenate([self.law.init(xh[: self.n], xd0, xd_dot0, h), xh])

    def output(self, s, x, xd, xd_dot, h):
        xh = s[-(self.n + 1) :]
        xm = np.concatenate([[x[0]], xh[1 : self.n]])
        u, (ds, sig) = self.law.output(s[: -(self.n + 1)], xm, xd, xd_dot, h)
        return u, (ds, sig, xm, u)

    def update(self, s, x, xd, xd_dot, h, aux):
        n, xh = self.n, s[-(self.n + 1) :]
        ds, _, xm, u = aux
        law = self.law.update(s[: -(n + 1)], xm, xd, xd_dot, h, (ds,))
        if not self.substeps:  # one explicit Euler step
            return np.concatenate([law, xh + h * self._f(xh, x[0], u)])
        dt = h / self.substeps
        for _ in range(self.substeps):  # classical RK4 with y and u held
            k1 = self._f(xh, x[0], u)
            k2 = self._f(xh + dt / 2 * k1, x[0], u)
            k3 = self._f(xh + dt / 2 * k2, x[0], u)
            k4 = self._f(xh + dt * k3, x[0], u)
            xh = xh + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return np.concatenate([law, xh])

    def _f(self, xh, y, u):
        n, e = self.n, y - xh[0]
        dxh = np.empty(n + 1)
        dxh[: n - 1] = self.g * xh[1:n] + self.l[: n - 1] * e
        dxh[n - 1] = self.b * u + xh[n] + self.l[n - 1] * e
        dxh[n] = self.l[n] * e
        return dxh


def main() -> None:
    warnings.simplefilter("ignore", ConditionWarning)
    for name in ("ex1_case1", "ex2_case1", "ex2_case3"):
        sc = load_scenario(name)
        sc = dataclasses.replace(sc, experiment=dataclasses.replace(sc.experiment, stop_time=50.0))
        obs = ObserverInFront(sc.controller, 100.0, substeps=10)
        a = simulate_sampled(sc, controller=obs, compiled=False)
        out = dataclasses.replace(sc.controller, measurement="output")
        b = simulate_sampled(dataclasses.replace(sc, controller=out))
        m = a.time >= 25.0
        ea, eb = (np.max(np.abs(r.x[m, 0] - r.xd[m])) for r in (a, b))
        print(f"{name}: observer in front {ea:.3g}, the law on y {eb:.3g}")


if __name__ == "__main__":
    main()
