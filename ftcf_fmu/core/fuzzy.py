"""Fuzzy logic system of Lemma 4 and (16): normalized Gaussian basis.

The paper does not give its fuzzy sets (docs/law.md §6.4). We use ``g`` rules with
shared centres: rule ``i`` has centre ``c_i`` in every coordinate, so for
``x̄_m = (x_1, ..., x_m)``

    mu_i(x̄_m)  = prod_{j<=m} exp(-(x_j - c_i)^2 / b^2)
    phi_i(x̄_m) = mu_i / sum_k mu_k                              (Lemma 4)

and the approximation of step ``m`` is ``ĥ_m = phi_m(x̄_m)^T theta_hat_m`` (16).

Because the centres are shared, the exponent of step ``m`` is the cumulative sum
over ``j <= m`` of the exponent of coordinate ``j``: all ``n`` basis vectors come
out of one ``cumsum`` and one normalisation, with no loop over ``m``. The
normalisation subtracts the largest exponent before ``exp`` (log-sum-exp), so it
never gives 0/0 however far ``x`` is from the centres: the basis is finite and
sums to 1 for every finite ``x`` whose squared distance to the centres is finite
(``|x| < 1e150``).
"""

from __future__ import annotations

import numpy as np

from ftcf_fmu.core.ops import NUMPY
from ftcf_fmu.errors import InputError, ParameterError

__all__ = ["FuzzySystem", "basis_all"]


def basis_all(x: np.ndarray, centres: np.ndarray, inv_width2: float, ops=NUMPY) -> np.ndarray:
    """Normalized fuzzy basis of every step at once (fast tier, no checks).

    Parameters
    ----------
    x : ndarray, shape (..., n)
        Measured state, leading axes are batch axes.
    centres : ndarray, shape (g,)
        Rule centres ``c_i``.
    inv_width2 : float
        ``1 / b**2``.
    ops : NumpyOps
        Array backend (:mod:`ftcf_fmu.core.ops`); numpy unless the law is traced.

    Returns
    -------
    ndarray, shape (..., n, g)
        Row ``m - 1`` is ``phi_m(x̄_m)``; every row is non-negative and sums to 1.
    """
    d = x[..., :, None] - centres
    e = np.cumsum(d * d, axis=-2)
    e *= -inv_width2
    e -= ops.max_last(e)
    w = np.exp(e, out=e)
    w /= w.sum(axis=-1, keepdims=True)
    return w


class FuzzySystem:
    """Validated fuzzy logic system with Gaussian memberships and shared centres.

    Parameters
    ----------
    centres : array_like, shape (g,)
        Strictly increasing, finite rule centres.
    width : float
        Width ``b > 0`` of the Gaussian memberships ``exp(-(x - c)^2 / b^2)``.
    """

    def __init__(self, centres, width: float) -> None:
        c = np.asarray(centres, dtype=float)
        if c.ndim != 1 or c.size < 1:
            raise ParameterError(
                f"fuzzy centres must be a non-empty 1-D list of numbers, got shape {c.shape}"
            )
        if not np.all(np.isfinite(c)):
            raise ParameterError(f"fuzzy centres = {c.tolist()} must all be finite")
        if c.size > 1 and not np.all(np.diff(c) > 0):
            raise ParameterError(f"fuzzy centres = {c.tolist()} must be strictly increasing")
        w = float(width)
        if not (np.isfinite(w) and w > 0):
            raise ParameterError(f"fuzzy width = {width!r} is outside (0, inf)")
        c.setflags(write=False)
        self.centres = c
        self.width = w
        self.inv_width2 = 1.0 / (w * w)

    @property
    def g(self) -> int:
        """Number of rules."""
        return int(self.centres.size)

    def basis(self, x) -> np.ndarray:
        """Basis ``phi_m(x̄_m)`` for ``m = 1..n`` (validated tier of :func:`basis_all`).

        Parameters
        ----------
        x : array_like, shape (..., n)

        Returns
        -------
        ndarray, shape (..., n, g)
        """
        x = np.asarray(x, dtype=float)
        if x.ndim < 1 or x.shape[-1] < 1:
            raise InputError(f"x must have a last axis of length n >= 1, got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            raise InputError(f"x = {x.tolist()} must be finite")
        return basis_all(x, self.centres, self.inv_width2)

    def __repr__(self) -> str:
        return f"FuzzySystem(centres={self.centres.tolist()}, width={self.width})"
