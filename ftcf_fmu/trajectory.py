"""Sampled closed-loop results, shared by every engine, and their CSV and JSON files."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ftcf_fmu.core.law import Signals

__all__ = ["Trajectory", "signal_columns", "nan_signals"]


def signal_columns(n: int) -> list[str]:
    """Column names of the diagnostics (docs/law.md §2), in file order."""
    cols = [f"kappa[{m}]" for m in range(1, n + 1)]
    cols += [f"phi[{m}]" for m in range(1, n + 1)]
    cols += [f"psi[{m}]" for m in range(1, n + 1)]
    cols += [f"vartheta[{m}]" for m in range(1, n)]
    cols += [f"pi[{m}]" for m in range(2, n + 1)]
    cols += [f"pi_dot[{m}]" for m in range(2, n + 1)]
    cols += [f"A_hat[{m}]" for m in range(1, n + 1)]
    cols += [f"h_hat[{m}]" for m in range(1, n + 1)]
    return cols


def nan_signals(N: int, n: int, e: np.ndarray) -> Signals:
    """Diagnostics of a controller that has none but the tracking error: ``kappa[1] = e``,
    everything else NaN (a CSV column of NaN means "this controller has no such signal")."""
    full = lambda k: np.full((N, k), math.nan)  # noqa: E731
    kappa = full(n)
    kappa[:, 0] = e
    return Signals(kappa, full(n), full(n), full(n - 1), full(n - 1), full(n - 1), full(n), full(n))


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A closed-loop run sampled at the communication points ``t_k = t0 + k h``.

    Attributes
    ----------
    time : ndarray, shape (N,)
    x : ndarray, shape (N, n)
    xd, xd_dot, u : ndarray, shape (N,)
    signals : Signals
        Diagnostics at the samples, each of shape (N, ...).
    engine : str
        The engine that ran it (``"monolithic"``, ``"sampled"``, ...).
    method : str
        How it was integrated or evaluated, as the run's JSON records it (the monolithic
        oracle's solver and whether its graph was compiled; the sampled engine's compiled
        or numpy loop); empty where the engine has one way only.
    fallback : str or None
        Why the engine ran another method than the one asked for (the monolithic engine
        when CVODE stops: solve_ivp's RK45 result then), else None.
    events : int or None
        The events of a user's Model Exchange plant FMU the me engine handled (state
        events its integrator located, time events, events the FMU asked for), else None.
    """

    name: str
    time: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    xd_dot: np.ndarray
    u: np.ndarray
    signals: Signals
    engine: str = ""
    method: str = ""
    fallback: str | None = None
    events: int | None = None

    @property
    def n(self) -> int:
        return int(self.x.shape[1])

    @property
    def error(self) -> np.ndarray:
        """Tracking error ``x1 - xd``."""
        return self.x[:, 0] - self.xd

    def columns(self) -> dict[str, np.ndarray]:
        """Every column of the CSV file, in order."""
        n = self.n
        cols: dict[str, np.ndarray] = {"time": self.time}
        for m in range(n):
            cols[f"x[{m + 1}]"] = self.x[:, m]
        cols["xd"] = self.xd
        cols["xd_dot"] = self.xd_dot
        cols["u"] = self.u
        s = self.signals
        blocks = [s.kappa, s.phi, s.psi, s.vartheta, s.pi, s.pi_dot, s.A_hat, s.h_hat]
        names = signal_columns(n)
        flat = np.concatenate([b.reshape(len(self.time), -1) for b in blocks], axis=1)
        for j, name in enumerate(names):
            cols[name] = flat[:, j]
        return cols

    def to_structured(self) -> np.ndarray:
        """The columns as a numpy structured array (usable with ``fmpy.util.write_csv``)."""
        cols = self.columns()
        arr = np.empty(len(self.time), dtype=[(k, "f8") for k in cols])
        for k, v in cols.items():
            arr[k] = v
        return arr

    def to_fmpy(self) -> np.ndarray:
        """The run as fmpy's result: a structured array with a field ``time`` and one per
        column of :meth:`columns` (``fmpy.util.plot_result`` plots it, as fmpy's
        ``simulate_fmu`` results)."""
        cols = self.columns()
        out = np.empty(len(self.time), dtype=[(k, "f8") for k in cols])
        for k, v in cols.items():
            out[k] = v
        return out

    def to_control(self):
        """The run as python-control's ``TimeResponseData`` (python-control 0.10): the
        closed loop's input is the reference ``xd``, its outputs ``x1..xn`` and ``u``
        (``response.plot()`` plots them; :mod:`ftcf_fmu.control`)."""
        import control  # deferred: control, 1126 ms at start-up

        n = self.n
        outputs = np.vstack([self.x.T, self.u[None, :]])
        return control.TimeResponseData(
            self.time,
            outputs,
            inputs=self.xd[None, :],
            sysname=self.name,
            output_labels=[f"x{m + 1}" for m in range(n)] + ["u"],
            input_labels=["xd"],
        )

    def write_csv(self, path: Path, *, every: int = 1) -> None:
        """Header row of column names, then one row per communication point (``every``:
        one row every that many points, the first and those at whole multiples)."""
        cols = self.columns()
        data = np.column_stack(list(cols.values()))[::every]
        header = ",".join(f'"{k}"' if "," in k else k for k in cols)
        np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.12g")

    @staticmethod
    def write_json(path: Path, summary: dict) -> None:
        """Strict JSON: a NaN or infinite number (a metric over an empty window, say)
        is written as ``null``, which every JSON parser reads."""

        def clean(v):
            if isinstance(v, float) and not math.isfinite(v):
                return None
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, (list, tuple)):
                return [clean(x) for x in v]
            return v

        text = json.dumps(clean(summary), indent=2, sort_keys=False, allow_nan=False)
        Path(path).write_text(text + "\n")
