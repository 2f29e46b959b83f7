"""The law of the paper composed from its blocks (docs/law.md §3).

Two tiers, as in FMPy's ``fmi2.py`` and python-control's ``_rhs``/``dynamics``:

* :meth:`Law.rhs` (fast tier) takes the flat state vector and plain arrays and
  does no checking. It broadcasts over leading batch axes: the FMU, the
  monolithic ODE and the batch path all call it.
* :class:`~ftcf_fmu.core.controller.Controller` (public tier, in
  :mod:`ftcf_fmu.core.controller`) validates its inputs once and works with the explicit
  :class:`~ftcf_fmu.core.controller.ControllerState` (diffrax-style ``init``/``step``: a
  state in, a new state out).

Flat controller-state layout, for ``n`` steps and ``g`` fuzzy rules::

    [ z1[1..n-1] | z2[1..n-1] | psi[1..n] | xi[1..n] | theta_hat[1..n, 1..g] | w[0..r] ]

``w`` only with ``measurement = "output"``: the differentiator's states (docs/law.md §9).

``z1[m], z2[m]`` are the states of command filter ``m`` (10): ``pi[m+1] = z1[m]``,
``pi_dot[m+1] = z2[m]``; ``psi`` the compensation signals (22), (34), (45), (54);
``xi`` the observer states (19), (30), (41), (50); ``theta_hat`` the adaptive
weights (21), (33), (43), (53), row-major.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ftcf_fmu.core.blocks import (
    adaptive_rhs,
    cancellation,
    command_filter_rhs,
    compensation_rhs,
    observer_estimate,
    observer_rhs,
)
from ftcf_fmu.core.differentiator import differentiator_gains, differentiator_rhs
from ftcf_fmu.core.fuzzy import basis_all
from ftcf_fmu.core.loop import rk4_step
from ftcf_fmu.core.ops import NUMPY
from ftcf_fmu.core.params import PER_FILTER, PER_STEP, ControllerParams, law_size
from ftcf_fmu.errors import ParameterError

__all__ = [
    "Law",
    "Signals",
    "INTEGRATORS",
    "VALUE_NAMES",
    "SUBSTEPS_MAX",
    "hold_step",
    "law_size",
    "output_vector",
    "value_layout",
]

#: Internal integrators of ``Controller.step`` (inputs held over the step).
INTEGRATORS = ("euler", "rk4")
#: The most internal steps per communication step (the controller and plant FMUs'
#: ``substeps`` maximum): 10,000 keeps one step of a C host's FMU under a few ms and
#: a legal call from hanging (2^31 substeps would).
SUBSTEPS_MAX = 10_000

#: The law's parameter values, in the order of :func:`value_layout`.
VALUE_NAMES = (
    *PER_STEP,
    *PER_FILTER,
    "epsilon",
    "gamma1",
    "gamma2",
    "theta_hat0",
    "width",
    "centres",
    "observers",
    "compensation",
    "observer_init_state",
    "filter_init_vartheta",
    "input_gain",
    "u_max",
)


#: The differentiator's values after :data:`VALUE_NAMES` (``order`` is structural).
DIFFERENTIATOR_VALUES = ("lipschitz", "bandwidth", "degree")


def signal_sizes(n: int) -> tuple[int, ...]:
    """The lengths of :class:`Signals`' fields for order ``n``, in their order."""
    return (n, n, n, n - 1, n - 1, n - 1, n, n)


def output_size(n: int) -> int:
    """How many values :func:`output_vector` gives: ``u`` and every signal."""
    return 1 + sum(signal_sizes(n))


def split_outputs(out, n: int) -> tuple:
    """``(u, Signals)`` of an :func:`output_vector` ``out`` (its last axis: a vector, or
    records of them)."""
    edges = np.cumsum((1, *signal_sizes(n))).tolist()
    sig = [out[..., a:b] for a, b in zip(edges[:-1], edges[1:], strict=True)]
    return (out[0] if np.ndim(out) == 1 else out[..., 0]), Signals(*sig)


def output_vector(u, sig: Signals) -> list:
    """``u`` then every signal, in :class:`Signals` order: the controller FMU's outputs
    ``u, kappa, phi, psi, vartheta, pi, pi_dot, A_hat, h_hat`` (one definition for the
    slave, the generated C and its checks; works on floats and on traced symbols)."""
    out = [u]
    for part in sig:
        out.extend(part)
    return out


def value_layout(n: int, g: int, order: int | None = None) -> list[tuple[str, int]]:
    """``(name, size)`` of every parameter value of the law for order ``n`` and ``g``
    fuzzy rules, in :data:`VALUE_NAMES` order: per-step values have ``n`` entries,
    per-filter values ``n - 1``, ``centres`` ``g``, the rest 1. The native FMU's
    generated function takes them as one flat vector in this order. With a
    differentiator ``order`` (the law on the output, docs/law.md §9), its
    :data:`DIFFERENTIATOR_VALUES` follow."""
    size = {**dict.fromkeys(PER_STEP, n), **dict.fromkeys(PER_FILTER, n - 1), "centres": g}
    names = VALUE_NAMES + (DIFFERENTIATOR_VALUES if order is not None else ())
    return [(name, size.get(name, 1)) for name in names]


class Signals(NamedTuple):
    """Diagnostic signals of docs/law.md §2 (arrays, batch axes first).

    ``kappa, phi, psi, A_hat, h_hat`` have length ``n`` (index ``m - 1``);
    ``vartheta`` (virtual controls ``vartheta_1..vartheta_{n-1}``), ``pi`` and
    ``pi_dot`` (``pi_2..pi_n``) have length ``n - 1``.
    """

    kappa: np.ndarray
    phi: np.ndarray
    psi: np.ndarray
    vartheta: np.ndarray
    pi: np.ndarray
    pi_dot: np.ndarray
    A_hat: np.ndarray
    h_hat: np.ndarray


class Law:
    """Fast tier of the law for one validated :class:`ControllerParams`.

    Holds the precomputed constants and the slices of the flat state vector.
    """

    __slots__ = (
        "params",
        "ops",
        "n",
        "g",
        "size",
        "s_z1",
        "s_z2",
        "s_psi",
        "s_xi",
        "s_th",
        "centres",
        "inv_w2",
        "eps",
        "gamma1",
        "gamma2",
        "l1",
        "l2",
        "l3",
        "r1",
        "varsigma",
        "c1",
        "c2",
        "eta",
        "alpha1",
        "alpha2",
        "beta1",
        "beta2",
        "k_obs",
        "k_comp",
        "k_xi0",
        "k_z0",
        "theta_hat0",
        "input_gain",
        "u_max",
        "told",
        "_width",
        "state_gain",
        "x_scale",
        "b_eff",
        "s_w",
        "diff",
    )

    def __init__(self, params: ControllerParams, *, ops=NUMPY) -> None:
        if not isinstance(params, ControllerParams):
            raise ParameterError(f"params must be a ControllerParams, got {type(params).__name__}")
        values = {name: getattr(params, name) for name in VALUE_NAMES if hasattr(params, name)}
        values["width"] = params.fuzzy.width
        values["observers"] = 1.0 if params.observers else 0.0
        values["compensation"] = 1.0 if params.compensation else 0.0
        values["observer_init_state"] = 1.0 if params.observer_init == "state" else 0.0
        values["filter_init_vartheta"] = 1.0 if params.filter_init == "vartheta" else 0.0
        order = None
        if params.measurement == "output":
            d = params.differentiator
            order = d.order
            values |= {"lipschitz": d.lipschitz, "bandwidth": d.bandwidth, "degree": d.degree}
        self._setup(params.n, params.g, values, ops, order)
        self.inv_w2 = params.fuzzy.inv_width2
        self.params = params

    @classmethod
    def from_values(cls, n: int, g: int, values, *, ops, order: int | None = None) -> Law:
        """A law whose parameters are given as arrays of any element type (no checks).

        ``values`` maps every name of :data:`VALUE_NAMES` to an array of the size that
        :func:`value_layout` gives; the switches (``observers``, ``compensation``,
        ``observer_init_state``, ``filter_init_vartheta``) are 1 for on and 0 for off.
        ``ftcf_fmu.compiled.codegen`` builds the law from symbols this way, so the
        generated C takes every parameter at run time. ``params`` is None. ``order``: the
        law on the output, with a differentiator of that order (docs/law.md §9), whose
        ``lipschitz``, ``bandwidth`` and ``degree`` are in ``values`` too.
        """
        law = cls.__new__(cls)
        law._setup(n, g, values, ops, order)
        law.inv_w2 = 1.0 / (law.width2())
        law.params = None
        return law

    def _setup(self, n: int, g: int, v, ops, order: int | None = None) -> None:
        self.ops = ops
        self.n, self.g = n, g
        k = n - 1
        self.size = law_size(n, g)
        # docs/law.md §9: the law on the output; diff = (k_levant, p_levant, k_uniform,
        # p_uniform) of the differentiator, whose states w_0..w_r follow theta_hat
        self.diff = None
        self.s_w = None
        if order is not None:
            gains = differentiator_gains(order, v["lipschitz"], v["bandwidth"], v["degree"], ops)
            self.diff = gains
            self.s_w = slice(self.size, law_size(n, g, order))
            self.size = law_size(n, g, order)
        self.s_z1 = slice(0, k)
        self.s_z2 = slice(k, 2 * k)
        self.s_psi = slice(2 * k, 2 * k + n)
        self.s_xi = slice(2 * k + n, 2 * k + 2 * n)
        self.s_th = slice(2 * k + 2 * n, 2 * k + 2 * n + n * g)
        self.centres = v["centres"]
        self.eps = v["epsilon"]
        self.gamma1, self.gamma2 = v["gamma1"], v["gamma2"]
        self.l1, self.l2, self.l3 = v["l1"], v["l2"], v["l3"]
        self.r1, self.varsigma = v["r1"], v["varsigma"]
        self.c1, self.c2, self.eta = v["c1"], v["c2"], v["eta"]
        self.alpha1, self.alpha2 = v["alpha1"], v["alpha2"]
        self.beta1 = 2.0 * self.alpha1 - 1.0
        self.beta2 = 2.0 * self.alpha2 - 1.0
        self.theta_hat0 = v["theta_hat0"]
        self.input_gain = v["input_gain"]
        # docs/law.md §1: x_m' = g_m x_{m+1} + f_m runs the law in z_m = G_{m-1} x_m,
        # G_m = g_1 ... g_m (G_0 = 1), with the input gain b G_{n-1}. All g_m = 1: the
        # factors are 1.0 and change no bit.
        self.state_gain = v["state_gain"]
        G = np.cumprod(self.state_gain, axis=-1)
        self.x_scale = np.concatenate((np.ones(np.shape(G)[:-1] + (1,)), G), axis=-1)
        self.b_eff = self.input_gain * self.x_scale[..., -1]
        self.u_max = v["u_max"]
        # told a limit (docs/law.md §8): a finite one, or one traced as a symbol; decided
        # once here, not in every evaluation
        self.told = not (isinstance(self.u_max, (float, np.floating)) and self.u_max == math.inf)
        # The ablation and initial-state switches are gains 1 or 0 (not Python ifs), so
        # the traced law takes them at run time. Multiplying by 1.0 changes no bit.
        self.k_obs, self.k_comp = v["observers"], v["compensation"]
        self.k_xi0, self.k_z0 = v["observer_init_state"], v["filter_init_vartheta"]
        self._width = v["width"]

    def width2(self):
        return self._width * self._width

    def rhs(self, s, x, xd, xd_dot):
        """Evaluate the law: control, state derivative and signals (no checks).

        Parameters
        ----------
        s : ndarray, shape (..., size)
            Flat controller state.
        x : ndarray, shape (..., n)
            Measured plant state.
        xd, xd_dot : float or ndarray, shape (...)
            Reference and its derivative.

        Returns
        -------
        u : ndarray, shape (...)
            ``u = vartheta_n`` (52).
        ds : ndarray, shape (..., size)
            Derivative of the flat controller state.
        signals : Signals
        """
        n, ops = self.n, self.ops
        y = w = None  # the law on the output's y and differentiator state (§9)
        if self.diff is None:
            x = x * self.x_scale  # the scaled states z of docs/law.md §1 (x itself when g = 1)
        else:  # docs/law.md §9.1: y and the estimates of y', .., y^(n-1); x_2..x_n unread
            y = x[..., 0]
            w = s[..., self.s_w]
            x = np.concatenate((np.asarray(y)[..., None], w[..., 1:n]), axis=-1)
        z1 = s[..., self.s_z1]
        z2 = s[..., self.s_z2]
        psi = s[..., self.s_psi] * self.k_comp  # ablation k_comp = 0: psi = 0 (state held)
        xi = s[..., self.s_xi]
        th = s[..., self.s_th].reshape(s.shape[:-1] + (n, self.g))

        kappa, phi, basis, h_hat, A_hat, vartheta = self._controls(
            x, z1, z2, psi, xi, th, xd, xd_dot
        )
        # (52): the last virtual control is b u; the actuator gets u = vartheta_n / b (b = 1
        # in the paper's class (1), docs/law.md §1) and the observer sees b u.
        bu = vartheta[..., -1]
        u_c = bu / self.b_eff
        # docs/law.md §8: the actuator's limit told to the law. The output is sat(u_c); the
        # excess b (sat(u_c) - u_c) drives the last compensation signal (command-filtered
        # backstepping, Farrell et al. 2009) and the observer sees the input applied,
        # b sat(u_c). u_max = inf (a number): none of it, the paper's law as it was; a
        # traced u_max (the generated C) clips with inf to u_c itself, bit for bit.
        u, excess = u_c, None
        if self.told:
            u = ops.clip(u_c, self.u_max)
            excess = self.b_eff * (u - u_c)
        vartheta_v = vartheta[..., :-1]

        ds = self._derivatives(
            s, x, y, w, bu, excess, z1, z2, psi, th, phi, basis, h_hat, A_hat, vartheta_v
        )
        sig = Signals(kappa, phi, psi, vartheta_v, z1, z2, A_hat, h_hat)
        return u, ds, sig

    def _controls(self, x, z1, z2, psi, xi, th, xd, xd_dot):
        """The errors (9), the fuzzy approximation (16), the observers' estimates (19) and
        the virtual controls (20), (32), (42), (52): ``kappa, phi, basis, h_hat, A_hat,
        vartheta`` (the last ``vartheta`` is ``b u``)."""
        ops = self.ops
        # (9): kappa_1 = x_1 - xd, kappa_m = x_m - pi_m.
        kappa = ops.float_array(x)
        kappa[..., 0] -= xd
        kappa[..., 1:] -= z1
        phi = kappa - psi  # compensated errors
        # Fuzzy approximation (16) and cancellation term of (20)/(32)/(42)/(52).
        basis = basis_all(x, self.centres, self.inv_w2, ops)
        h_hat = np.einsum("...ng,...ng->...n", basis, th)
        T = cancellation(phi, h_hat, self.eps)
        # Observers (19), (30), (41), (50).
        # Ablation k_obs = 0: no disturbance estimate (the observer state is held).
        A_hat = observer_estimate(x, xi, self.varsigma) * self.k_obs
        # Virtual controls (20), (32), (42) and the control (52), all m at once.
        sgn = ops.sign(phi)
        mag = np.abs(phi)
        vartheta = (
            T
            - self.l1 * kappa
            - 0.25 * phi
            - sgn * (self.l2 * mag**self.gamma1 + self.l3 * mag**self.gamma2)
            - A_hat
        )
        vartheta[..., 0] += xd_dot
        vartheta[..., 1:] += z2 - phi[..., :-1]
        return kappa, phi, basis, h_hat, A_hat, vartheta

    def _derivatives(
        self, s, x, y, w, bu, excess, z1, z2, psi, th, phi, basis, h_hat, A_hat, vartheta_v
    ):
        """The flat state's derivative: the differentiator (§9.2), the command filters (10),
        the compensation signals (22), the observers (19) and the adaptive laws (21)."""
        n, ops = self.n, self.ops
        ds = ops.empty(np.shape(s))
        if self.diff is not None:  # the differentiator (docs/law.md §9.2), sees b sat(u_c)
            ds[..., self.s_w] = differentiator_rhs(
                w, y, bu if excess is None else bu + excess, n, *self.diff, ops
            )
        # Command filters (10).
        ds[..., self.s_z1], ds[..., self.s_z2] = command_filter_rhs(
            z1,
            z2,
            vartheta_v,
            self.c1,
            self.c2,
            self.eta,
            self.alpha1,
            self.alpha2,
            self.beta1,
            self.beta2,
            ops,
        )
        # Compensation signals (22), (34), (45), (54).
        ds[..., self.s_psi] = compensation_rhs(psi, z1, vartheta_v, self.l1, excess) * self.k_comp
        # Observer states: xi_m' = x_{m+1} + h_m + A_m, x_{n+1} = b u (the input applied).
        applied = bu if excess is None else bu + excess
        x_next = np.concatenate((x[..., 1:], np.asarray(applied)[..., None]), axis=-1)
        ds[..., self.s_xi] = observer_rhs(x_next, h_hat, A_hat) * self.k_obs
        # Adaptive laws (21), (33), (43), (53).
        dth = adaptive_rhs(phi, basis, th, self.r1)
        ds[..., self.s_th] = dth.reshape(dth.shape[:-2] + (n * self.g,))
        return ds

    def initial_state(self, x0, xd0, xd_dot0) -> np.ndarray:
        """Flat initial state (docs/law.md §6.6); broadcasts over batch axes of ``x0``.

        ``psi(0) = 0``; ``xi(0) = x(0)`` (``observer_init="state"``) or 0;
        ``theta_hat(0) = theta_hat0``; ``z1[m](0) = vartheta_m(0)`` and
        ``z2[m](0) = 0`` (``filter_init="vartheta"``) or both 0. ``vartheta_m``
        depends on filter ``m - 1``, so the filters are set one after the other.
        """
        ops = self.ops
        x0 = ops.float_array(x0)
        s = ops.zeros(x0.shape[:-1] + (self.size,))
        if self.diff is None:
            s[..., self.s_xi] = x0 * self.x_scale * self.k_xi0  # xi(0) = z(0)
        else:  # docs/law.md §9.3: w(0) = (y(0), 0, .., 0); xi(0) the law's x(0) likewise
            s[..., self.s_w.start] = x0[..., 0]
            s[..., self.s_xi.start] = x0[..., 0] * self.k_xi0
        s[..., self.s_th] = self.theta_hat0
        for m in range(self.n - 1):
            _, _, sig = self.rhs(s, x0, xd0, xd_dot0)
            s[..., m] = sig.vartheta[..., m] * self.k_z0
        return s


def hold_step(law: Law, s, x, xd, xd_dot, h: float, substeps: int, method: str, ds0=None):
    """Fast tier of ``Controller.step``: integrate ``s`` over ``h`` with inputs held.

    ``ds0``, if given, is the derivative at ``s`` (already computed with the output):
    it is the first stage of either method, so it is not evaluated twice.
    """
    dt = h / substeps

    def f(_, si):  # the inputs held: no time dependence
        return law.rhs(si, x, xd, xd_dot)[1]

    for i in range(substeps):
        k1 = ds0 if i == 0 and ds0 is not None else f(0.0, s)
        s = s + dt * k1 if method == "euler" else rk4_step(f, 0.0, s, dt, k1)
    return s
