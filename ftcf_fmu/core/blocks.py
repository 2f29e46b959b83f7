"""The building blocks of the law, each a fast function with no checks.

Every function broadcasts over leading batch axes, so the same code serves a
single controller (the FMU), the monolithic ODE and the vectorized batch path.
Shapes below use ``n`` for the order and ``g`` for the number of fuzzy rules;
arrays indexed by filter have length ``n - 1`` (filter ``m`` filters
``vartheta_m`` into ``pi_{m+1}``).
"""

from __future__ import annotations

import numpy as np

from ftcf_fmu.core.ops import NUMPY

__all__ = [
    "sig",
    "cancellation",
    "command_filter_rhs",
    "observer_estimate",
    "observer_rhs",
    "compensation_rhs",
    "adaptive_rhs",
]


def sig(s: np.ndarray, a) -> np.ndarray:
    """``sig^a(s) = sign(s) |s|^a`` (the paper's ``sgn^a``)."""
    return np.sign(s) * np.abs(s) ** a


def cancellation(phi: np.ndarray, h_hat: np.ndarray, epsilon: float) -> np.ndarray:
    """Smooth cancellation term of (20), (32), (42), (52).

    The paper writes ``-phi ĥ^2 / (eps_{m,1} + phi ĥ)`` with
    ``eps_{m,1} = eps * sign(phi ĥ)``; with ``a = phi ĥ`` this is exactly
    ``T = -ĥ |a| / (|a| + eps)``, which has no 0/0 at ``a = 0``. It satisfies
    ``|phi ĥ + phi T| <= eps`` (24).
    """
    a = np.abs(phi * h_hat)
    return -h_hat * a / (a + epsilon)


def command_filter_rhs(z1, z2, vartheta, c1, c2, eta, alpha1, alpha2, beta1, beta2, ops=NUMPY):
    """Fixed-time command filter (10), one per virtual control.

    ``sigma = z1 - vartheta``,
    ``z1' = -c1 lambda_1(sigma) + z2``, ``z2' = -c2 lambda_2(sigma)``, with
    ``lambda_1 = eta sig^alpha1 + (1 - eta) sig^alpha2`` and
    ``lambda_2 = eta sig^(2 alpha1 - 1) + (1 - eta) sig^(2 alpha2 - 1)``.
    ``beta1, beta2`` are ``2 alpha1 - 1`` and ``2 alpha2 - 1``, precomputed.
    The outputs are ``pi_{m+1} = z1`` and ``pi_{m+1}' = z2``.

    Returns
    -------
    (dz1, dz2) : tuple of ndarray
    """
    sigma = z1 - vartheta
    sgn = ops.sign(sigma)
    mag = np.abs(sigma)
    lam1 = sgn * (eta * mag**alpha1 + (1.0 - eta) * mag**alpha2)
    lam2 = sgn * (eta * mag**beta1 + (1.0 - eta) * mag**beta2)
    return z2 - c1 * lam1, -c2 * lam2


def observer_estimate(x: np.ndarray, xi: np.ndarray, varsigma) -> np.ndarray:
    """Disturbance estimate ``Â_m = varsigma_m (x_m - xi_m)`` of (19), (30), (41), (50).

    docs/law.md §6.2: the paper prints ``kappa_m`` for ``m >= 2``; the proof needs
    ``x_m``.
    """
    return varsigma * (x - xi)


def observer_rhs(x_next: np.ndarray, h_hat: np.ndarray, A_hat: np.ndarray) -> np.ndarray:
    """Observer state derivative ``xi_m' = x_{m+1} + ĥ_m + Â_m`` with ``x_{n+1} = u``."""
    return x_next + h_hat + A_hat


def compensation_rhs(psi, pi_next, vartheta_virtual, l1, excess=None) -> np.ndarray:
    """Filtering-error compensation signals (22), (34), (45), (54).

    ``psi_m' = (pi_{m+1} - vartheta_m) - l_{m,1} psi_m + psi_{m+1}`` for
    ``m = 1..n-1`` and ``psi_n' = -l_{n,1} psi_n + excess``: ``excess = b (sat(u) - u)``,
    the part of the control an actuator limit told to the law removes (docs/law.md §8;
    None without one: the paper's (54)).

    Parameters
    ----------
    psi : ndarray, shape (..., n)
    pi_next : ndarray, shape (..., n-1)
        ``pi_2 .. pi_n`` (filter outputs).
    vartheta_virtual : ndarray, shape (..., n-1)
        ``vartheta_1 .. vartheta_{n-1}``.
    l1 : ndarray, shape (n,)
    """
    dpsi = -l1 * psi
    dpsi[..., :-1] += pi_next - vartheta_virtual + psi[..., 1:]
    if excess is not None:
        dpsi[..., -1] += excess
    return dpsi


def adaptive_rhs(phi, basis, theta_hat, r1) -> np.ndarray:
    """Adaptive laws (21), (33), (43), (53): ``theta_hat_m' = r_m (phi_m basis_m - 2 theta_hat_m)``.

    Shapes: ``phi`` (..., n), ``basis`` and ``theta_hat`` (..., n, g), ``r1`` (n,) or (..., n).
    """
    return r1[..., None] * (phi[..., None] * basis - 2.0 * theta_hat)
