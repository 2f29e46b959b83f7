"""A fixed-time arbitrary-order differentiator of the output (docs/law.md §9).

When only ``y = x_1`` is measured, the law is fed ``(y, w_1, ..., w_{n-1})``, the
estimates of ``y, y', ..., y^(n-1)`` (the output's derivative coordinates, docs/law.md
§9.1). They come from the differentiator of order ``r >= n - 1``, states ``w_0..w_r``,
error ``e = w_0 - y``::

    w_i' = w_{i+1} + [i = n-1] b u - k_i ⌈e⌋^((r-i)/(r+1)) - m_i ⌈e⌋^(1+(i+1)d),   w_{r+1} = 0

``⌈e⌋^p = |e|^p sign(e)``. The first correction is Levant's arbitrary-order robust exact
differentiator in its non-recursive form (Levant 2003, Int. J. Control 76(9/10)),
``k_i = lambda~_{r-i} L^((i+1)/(r+1))``: exact in finite time when ``|phi^(r+1-n)| <= L``
(``phi = y^(n) - b u``; with ``r = n - 1`` no input is used and ``|y^(n)| <= L``). The
second, of positive homogeneous degree ``d``, makes the convergence uniform in the
initial error (bi-limit homogeneity, Andrieu, Praly and Astolfi 2008, SIAM J. Control
Optim. 47(4); the fixed-time differentiators of Cruz-Zavala, Moreno and Fridman 2011,
IEEE TAC 56(11), and Moreno 2022, IEEE TAC 67(3)): ``m_i = C(r+1, i+1) omega^(i+1)``,
the gains of a linear observer with every pole at ``-omega``, to which it reduces at
``d = 0``. The input term ``b u`` (``r >= n``) puts the known part of ``y^(n)`` in the
chain, so ``w_n`` estimates the unknown rest ``phi``.

Two tiers as in :mod:`ftcf_fmu.core.law`: :class:`DifferentiatorParams` validates once;
:func:`differentiator_rhs` (fast tier) does no checks and runs on floats and on traced
symbols (``ops``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ftcf_fmu.core.ops import NUMPY
from ftcf_fmu.errors import ParameterError

__all__ = [
    "DIFFERENTIATOR_DEFAULTS",
    "DifferentiatorParams",
    "LEVANT_LAMBDA",
    "MEASUREMENTS",
    "ORDER_MAX",
    "differentiator_gains",
    "differentiator_rhs",
    "levant_gains",
]

#: What the controller measures: the whole state, or the output y = x_1 only.
MEASUREMENTS = ("state", "output")
#: Levant's recursive gains lambda_0..lambda_5 (Levant 2003, the values that work for
#: orders up to 5); :func:`levant_gains` turns them into the non-recursive form's.
LEVANT_LAMBDA = (1.1, 1.5, 2.0, 3.0, 5.0, 8.0)
#: The highest order with published gains.
ORDER_MAX = len(LEVANT_LAMBDA) - 1

#: Defaults (docs/law.md §9.3); ``order`` None means ``n`` (the input term on).
DIFFERENTIATOR_DEFAULTS: dict[str, object] = {
    "order": None,
    "lipschitz": 10.0,
    "bandwidth": 50.0,
    "degree": 0.1,
}


def levant_gains(r: int) -> tuple[float, ...]:
    """``lambda~_r, ..., lambda~_0``: the non-recursive gains of order ``r`` from the
    recursive ones, ``lambda~_r = lambda_r``, ``lambda~_j = lambda_j lambda~_{j+1}^(j/(j+1))``
    (r = 1: 1.5, 1.1; r = 2: 2, 2.12, 1.1; r = 3: 3, 4.16, 3.06, 1.1). Entry ``i`` is the
    gain of ``w_i'``."""
    lam = [0.0] * (r + 1)
    lam[r] = LEVANT_LAMBDA[r]
    for j in range(r - 1, -1, -1):
        lam[j] = LEVANT_LAMBDA[j] * lam[j + 1] ** (j / (j + 1))
    return tuple(lam[r - i] for i in range(r + 1))


@dataclass(frozen=True, eq=False)
class DifferentiatorParams:
    """Validated parameters of the differentiator for a plant of order ``n``.

    Parameters
    ----------
    n : int
        The plant's order.
    order : int or None
        ``r``, ``n - 1 <= r <= 5``; None: ``n`` (the input term on, docs/law.md §9.2).
    lipschitz : float
        ``L > 0``, the bound on ``|phi^(r+1-n)|`` (``r >= n``) or ``|y^(n)|`` (``r = n-1``).
    bandwidth : float
        ``omega > 0`` (1/s), the uniform term's gain scale.
    degree : float
        ``d``, ``0 <= d <= 0.5``, the uniform term's homogeneous degree (0: linear).
    """

    n: int
    order: int | None = None
    lipschitz: float = DIFFERENTIATOR_DEFAULTS["lipschitz"]
    bandwidth: float = DIFFERENTIATOR_DEFAULTS["bandwidth"]
    degree: float = DIFFERENTIATOR_DEFAULTS["degree"]
    k_levant: np.ndarray = field(init=False, repr=False)
    p_levant: np.ndarray = field(init=False, repr=False)
    k_uniform: np.ndarray = field(init=False, repr=False)
    p_uniform: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        n = self.n
        r = n if self.order is None else self.order
        if (
            isinstance(r, bool)
            or not isinstance(r, (int, np.integer))
            or not (n - 1 <= r <= ORDER_MAX)
        ):
            raise ParameterError(
                f"differentiator order = {r!r} must be an integer in [{n - 1}, {ORDER_MAX}] "
                f"(n - 1 = {n - 1}: y' .. y^(n-1) are needed; {ORDER_MAX}: Levant's gains)"
            )
        set_(self, "order", int(r))
        problems = []
        for name, lo, hi, lo_open in (
            ("lipschitz", 0.0, math.inf, True),
            ("bandwidth", 0.0, math.inf, True),
            ("degree", 0.0, 0.5, False),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                problems.append(f"differentiator {name} = {v!r} must be a number")
                continue
            v = float(v)
            ok = (v > lo if lo_open else v >= lo) and v <= hi and math.isfinite(v)
            if not ok:
                left = "(" if lo_open else "["
                problems.append(f"differentiator {name} = {v:g} is outside {left}{lo:g}, {hi:g}]")
            set_(self, name, v)
        if problems:
            raise ParameterError("; ".join(problems))
        gains = differentiator_gains(self.order, self.lipschitz, self.bandwidth, self.degree)
        for name, a in zip(("k_levant", "p_levant", "k_uniform", "p_uniform"), gains, strict=True):
            a = np.asarray(a, dtype=float)
            a.setflags(write=False)
            set_(self, name, a)

    @property
    def size(self) -> int:
        """Number of states ``w_0..w_r``."""
        return self.order + 1

    @property
    def uses_input(self) -> bool:
        """``r >= n``: ``b u`` enters ``w_{n-1}'`` (docs/law.md §9.2)."""
        return self.order >= self.n

    def as_dict(self) -> dict[str, object]:
        return {
            "order": self.order,
            "lipschitz": self.lipschitz,
            "bandwidth": self.bandwidth,
            "degree": self.degree,
        }


def differentiator_gains(r: int, lipschitz, bandwidth, degree, ops=NUMPY):
    """``(k_levant, p_levant, k_uniform, p_uniform)`` of order ``r`` (module docstring):
    arrays of ``r + 1``, of floats or of traced symbols (``lipschitz``, ``bandwidth``,
    ``degree`` may be symbols: the generated C takes them at run time)."""
    lam = levant_gains(r)
    k_lev = [lam[i] * lipschitz ** ((i + 1) / (r + 1)) for i in range(r + 1)]
    p_lev = [(r - i) / (r + 1) for i in range(r + 1)]
    k_uni = [math.comb(r + 1, i + 1) * bandwidth ** float(i + 1) for i in range(r + 1)]
    p_uni = [1.0 + (i + 1) * degree for i in range(r + 1)]
    return (
        ops.float_array(k_lev),
        np.array(p_lev),
        ops.float_array(k_uni),
        ops.float_array(p_uni),
    )


def differentiator_rhs(w, y, bu, n: int, k_levant, p_levant, k_uniform, p_uniform, ops=NUMPY):
    """``w'`` of the differentiator (fast tier, no checks; batch axes first).

    Parameters
    ----------
    w : ndarray, shape (..., r + 1)
        The states ``w_0..w_r``.
    y : ndarray, shape (...)
        The measured output.
    bu : ndarray, shape (...)
        ``b u``, the input applied times its gain; enters ``w_{n-1}'`` when ``r >= n``.
    n : int
        The plant's order.
    """
    r = np.shape(k_levant)[-1] - 1
    e = np.asarray(w[..., 0] - y)[..., None]
    mag = np.abs(e)
    corr = ops.sign(e) * (k_levant * mag**p_levant + k_uniform * mag**p_uniform)
    dw = -corr
    dw[..., :-1] += w[..., 1:]
    if r >= n:
        dw[..., n - 1] += bu
    return dw
