"""The plants: the paper's two examples (docs/law.md §5) and a third-order circuit."""

from __future__ import annotations

import math

import numpy as np

from .base import ParamSpec, Plant

__all__ = ["VanDerPol", "PulledCar", "TunnelDiodeCircuit", "PLANTS"]


class VanDerPol(Plant):
    """Example 1 of the paper (Van der Pol type oscillator).

    ``x1' = x2 + d1``, ``x2' = -x1 + mu x2 (1 - x1^2) + u + d2`` with ``mu = 1`` in
    the paper. So ``f1 = 0``, ``f2 = -x1 + mu x2 (1 - x1^2)``.
    """

    key = "van_der_pol"
    n = 2
    title = "Van der Pol type oscillator (the paper's Example 1)"
    source = "Wu et al., Mathematics 2024, 12(23), 3816, Example 1, eq. (72)"
    PARAMETERS = {
        "mu": ParamSpec(1.0, 0.0, math.inf, "", "damping parameter of the Van der Pol term", False),
    }
    STATES = (("x[1]", "", "position"), ("x[2]", "", "velocity"))

    def _setup(self) -> None:
        self._mu = self.parameters["mu"]

    def _f(self, x):
        x1 = x[..., 0]
        x2 = x[..., 1]
        f = np.zeros_like(x)  # the element type of x (floats, or symbols when traced)
        f[..., 1] = -x1 + self._mu * x2 * (1.0 - x1 * x1)
        return f


class PulledCar(Plant):
    """Example 2 of the paper: a car pulled by a nonlinear spring, ``K = k0 exp(-x1)``.

    ``x1' = x2 + d1``, ``x2' = (1/M)(-k0 exp(-x1) x1 - Fd x2 + u + d2)``: ``x1`` the
    displacement from rest (m), ``x2`` the speed (m/s). ``f2 = -(k0 e^{-x1} x1 + Fd x2)/M``
    and the input (and ``d2``) enter with gain ``1/M``; the paper has ``M = 1 kg``,
    which is the class (1) exactly.
    """

    key = "pulled_car"
    n = 2
    title = "Pulled car with a nonlinear spring (the paper's Example 2)"
    source = "Wu et al., Mathematics 2024, 12(23), 3816, Example 2, eq. (73)"
    PARAMETERS = {
        "k0": ParamSpec(0.33, 0.0, math.inf, "N/m", "stiffness at rest, K = k0 e^-x1", False),
        "Fd": ParamSpec(1.1, 0.0, math.inf, "N.s/m", "damping factor", False),
        "M": ParamSpec(1.0, 0.0, math.inf, "kg", "mass of the car"),
    }
    STATES = (("x[1]", "m", "displacement from the rest position"), ("x[2]", "m/s", "speed"))
    INPUT_UNIT = "N"

    def _setup(self) -> None:
        p = self.parameters
        self._k0, self._Fd, self._invM = p["k0"], p["Fd"], 1.0 / p["M"]

    def input_gain(self) -> float:
        return self._invM

    def _f(self, x):
        x1 = x[..., 0]
        x2 = x[..., 1]
        f = np.zeros_like(x)  # the element type of x (floats, or symbols when traced)
        f[..., 1] = -self._invM * (self._k0 * np.exp(-x1) * x1 + self._Fd * x2)
        return f

    def rhs(self, t, x, u, d_ext=0.0):
        # d2 enters through 1/M as well: x2' = (1/M)(... + u + d2).
        d = self.d(t) + d_ext
        dx = self._f(x)
        dx[..., 0] += x[..., 1] + d[..., 0]
        dx[..., 1] += self._invM * (u + d[..., 1])
        return dx


class TunnelDiodeCircuit(Plant):
    """Third-order plant: Khalil's tunnel-diode circuit fed through an RC stage.

    The tunnel-diode circuit of Khalil, *Nonlinear Systems*, 3rd ed. (2002),
    section 1.2.2 (eq. 1.12 and Fig. 1.2): a capacitor ``C1`` in parallel with a
    tunnel diode of characteristic ``i = h(v)``, fed through an inductor ``L``
    with series resistance ``R``. Here the voltage that drives the inductor is that
    of a second capacitor ``C2`` charged by a controlled current source ``i_s``:

        C1 v1' = i_L - h(v1)
        L i_L' = v2 - v1 - R i_L
        C2 v2' = i_s - i_L

    With ``x1 = v1``, ``x2 = i_L / C1``, ``x3 = v2 / (L C1)`` and
    ``u = i_s / (L C1 C2)`` this is strict-feedback of the class (1):

        x1' = x2 - h(x1) / C1                         f1 = -h(x1)/C1
        x2' = x3 - x1 / (L C1) - (R / L) x2           f2 = -x1/(L C1) - (R/L) x2
        x3' = u  - x2 / (L C2)                        f3 = -x2/(L C2)

    Units are Khalil's: V, mA, pF, uH, kOhm and time in ns (then ``L i' = v`` and
    ``C v' = i`` hold without factors). ``h(v) = 17.76 v - 103.79 v^2 + 229.62 v^3
    - 226.31 v^4 + 83.72 v^5`` (mA, v in V) is Khalil's fit, non-monotonic, with a
    negative-resistance region around 0.2-0.5 V.
    """

    key = "tunnel_diode"
    n = 3
    title = "Tunnel-diode circuit fed through an RC stage (third order)"
    source = (
        "H. K. Khalil, Nonlinear Systems, 3rd ed., Prentice Hall 2002, section 1.2.2 "
        "(tunnel-diode circuit), extended with a current-fed capacitor stage"
    )
    PARAMETERS = {
        "C1": ParamSpec(2.0, 0.0, math.inf, "pF", "capacitance in parallel with the diode"),
        "L": ParamSpec(5.0, 0.0, math.inf, "uH", "inductance"),
        "R": ParamSpec(1.5, 0.0, math.inf, "kOhm", "series resistance", False),
        "C2": ParamSpec(2.0, 0.0, math.inf, "pF", "capacitance of the driving stage"),
    }
    #: Coefficients of h(v) = sum_k H[k] v^(k+1), mA (Khalil 2002, section 1.2.2).
    H = (17.76, -103.79, 229.62, -226.31, 83.72)
    STATES = (
        ("x[1]", "V", "diode voltage v1"),
        ("x[2]", "V/ns", "inductor current over C1, i_L/C1"),
        ("x[3]", "V/ns2", "driving voltage over L C1, v2/(L C1)"),
    )
    INPUT_UNIT = "V/ns3"  # u = i_s / (L C1 C2)
    TIME_UNIT = "ns"

    def _setup(self) -> None:
        p = self.parameters
        self._inv_C1 = 1.0 / p["C1"]
        self._inv_LC1 = 1.0 / (p["L"] * p["C1"])
        self._R_L = p["R"] / p["L"]
        self._inv_LC2 = 1.0 / (p["L"] * p["C2"])

    @classmethod
    def diode_current(cls, v):
        """Tunnel-diode characteristic ``h(v)`` in mA."""
        h1, h2, h3, h4, h5 = cls.H
        return v * (h1 + v * (h2 + v * (h3 + v * (h4 + v * h5))))

    def _f(self, x):
        x1 = x[..., 0]
        x2 = x[..., 1]
        f = np.empty_like(x)  # the element type of x (floats, or symbols when traced)
        f[..., 0] = -self._inv_C1 * self.diode_current(x1)
        f[..., 1] = -self._inv_LC1 * x1 - self._R_L * x2
        f[..., 2] = -self._inv_LC2 * x2
        return f


#: Registry of the plants by scenario key.
PLANTS: dict[str, type[Plant]] = {
    cls.key: cls for cls in (VanDerPol, PulledCar, TunnelDiodeCircuit)
}
