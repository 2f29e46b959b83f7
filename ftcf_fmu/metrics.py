"""Tracking metrics on sampled signals (trapezoidal integrals on the sample grid)."""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "max_abs_after",
    "last_time_outside",
    "iae",
    "summary",
]


def max_abs_after(t: np.ndarray, e: np.ndarray, after: float) -> float:
    """``max |e(t)|`` over the samples with ``t >= after`` (NaN if there are none)."""
    m = t >= after - 1e-12
    return float(np.max(np.abs(e[m]))) if np.any(m) else math.nan


def last_time_outside(t: np.ndarray, e: np.ndarray, band: float) -> float | None:
    """Last sample time with ``|e| >= band``; ``None`` if ``|e| < band`` throughout.

    This is the settling time into the band as seen on the sample grid: for every
    later sample ``|e| < band``.
    """
    out = np.nonzero(np.abs(e) >= band)[0]
    return float(t[out[-1]]) if out.size else None


def iae(t: np.ndarray, e: np.ndarray) -> float:
    """Integral of ``|e|`` (trapezoidal rule)."""
    return float(np.trapezoid(np.abs(e), t))


def summary(traj, *, band: float, after: float) -> dict:
    """The per-run figures written to ``<scenario>.json``."""
    t, e = traj.time, traj.error
    last = last_time_outside(t, e, band)
    max_after = max_abs_after(t, e, after)
    return {
        "scenario": traj.name,
        "engine": traj.engine,
        "band": band,
        "after": after,
        "max_abs_error_after": max_after,
        "last_time_outside_band": last,
        "claim_holds": bool(max_after < band),
        "max_abs_error": float(np.max(np.abs(e))),
        "iae": iae(t, e),
        "max_abs_u": float(np.max(np.abs(traj.u))),
        "final_abs_error": float(abs(e[-1])),
    }
