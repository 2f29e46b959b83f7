"""Tracking metrics on sampled signals (trapezoidal integrals on the sample grid)."""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "max_abs_after",
    "iae",
    "ise",
    "itae",
    "rms",
    "peak",
    "energy",
    "total_variation",
    "chattering",
    "settling_time",
    "tracking_metrics",
    "summary",
]


def max_abs_after(t: np.ndarray, e: np.ndarray, after: float) -> float:
    """``max |e(t)|`` over the samples with ``t >= after`` (NaN if there are none)."""
    m = t >= after - 1e-12
    return float(np.max(np.abs(e[m]))) if np.any(m) else math.nan


def iae(t: np.ndarray, e: np.ndarray) -> float:
    """Integral of ``|e|`` (trapezoidal rule)."""
    return float(np.trapezoid(np.abs(e), t))


def ise(t: np.ndarray, e: np.ndarray) -> float:
    """Integral of ``e^2`` (trapezoidal rule)."""
    return float(np.trapezoid(np.square(e), t))


def itae(t: np.ndarray, e: np.ndarray) -> float:
    """Integral of ``(t - t0) |e|`` (trapezoidal rule), time measured from the first sample."""
    return float(np.trapezoid((t - t[0]) * np.abs(e), t))


def rms(t: np.ndarray, e: np.ndarray) -> float:
    """Root mean square of ``e`` over the run: ``sqrt(ISE / (t_end - t0))``."""
    return math.sqrt(ise(t, e) / (t[-1] - t[0]))


def peak(u: np.ndarray) -> float:
    """``max |u|``."""
    return float(np.max(np.abs(u)))


def energy(t: np.ndarray, u: np.ndarray) -> float:
    """Control energy, the integral of ``u^2`` (trapezoidal rule)."""
    return ise(t, u)


def total_variation(u: np.ndarray) -> float:
    """Total variation of the sampled ``u``: ``sum |u_{k+1} - u_k|``."""
    return float(np.sum(np.abs(np.diff(u))))


def chattering(t: np.ndarray, u: np.ndarray) -> float:
    """Chattering of ``u``: its total variation per unit of time, ``TV(u) / (t_end - t0)``
    (noise turns a law with fractional powers into a switching one)."""
    return total_variation(u) / (t[-1] - t[0])


def settling_time(t: np.ndarray, e: np.ndarray, band: float) -> float:
    """Time from the first sample until ``|e|`` stays below ``band``: the sample after the
    last one with ``|e| >= band`` (0 if ``|e| < band`` throughout, ``inf`` if it never
    settles within the samples).

    The project's one definition of settling time: ``ftcf run``'s summary and
    ``report.md``, ``ftcf compare``, the sweeps and the batch path (``batch.py``, which
    counts the same samples while it integrates) all use it.
    """
    out = np.nonzero(np.abs(e) >= band)[0]
    if out.size == 0:
        return 0.0
    if out[-1] == len(t) - 1:
        return math.inf
    return float(t[out[-1] + 1] - t[0])


def tracking_metrics(t, e, u, *, band: float, window: float) -> dict:
    """Every comparison metric of one run: IAE, ISE, ITAE, RMS error, max |e| over the
    final ``window`` seconds, settling time into ``band``, peak |u|, control energy and
    the total variation of ``u`` and its chattering (the variation per unit of time)."""
    return {
        "iae": iae(t, e),
        "ise": ise(t, e),
        "itae": itae(t, e),
        "rms": rms(t, e),
        "max_abs_error_final_window": max_abs_after(t, e, t[-1] - window),
        "settling_time": settling_time(t, e, band),
        "peak_u": peak(u),
        "energy_u": energy(t, u),
        "total_variation_u": total_variation(u),
        "chattering_u": chattering(t, u),
    }


def summary(traj, *, band: float, after: float) -> dict:
    """The per-run figures written to ``<scenario>.json``."""
    t, e = traj.time, traj.error
    max_after = max_abs_after(t, e, after)
    return {
        "scenario": traj.name,
        "engine": traj.engine,
        "band": band,
        "after": after,
        "max_abs_error_after": max_after,
        "settling_time": settling_time(t, e, band),
        "claim_holds": bool(max_after < band),
        "max_abs_error": float(np.max(np.abs(e))),
        "iae": iae(t, e),
        "max_abs_u": float(np.max(np.abs(traj.u))),
        "final_abs_error": float(abs(e[-1])),
    }
