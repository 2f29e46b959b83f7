"""Comparisons: the paper's law, its ablations and two baselines on one scenario.

Controllers (names used by ``ftcf compare --controllers``):

==================  ==========================================================
``paper``           the paper's fixed-time law (52), the scenario's parameters
``finite_time``     the finite-time law (74): the same with every ``l3 = 0``
``asymptotic``      every ``l2 = l3 = 0`` (only the linear terms left)
``no_observer``     no disturbance observers, ``A_hat = 0``: the closest reading
                    of the paper's Ref. [49] (fixed-time command-filtered fuzzy
                    control without observers; Ref. [49] itself is not in the text)
``no_compensation`` no compensation signals, ``psi = 0``
``pid``             PID on simple-pid, bandwidth-tuned (:mod:`ftcf_fmu.baselines`)
``adrc``            linear ADRC on pyadrc, bandwidth-tuned
==================  ==========================================================

The variants of the law run in the controller FMU with other parameters; the
baselines in their own FMUs (FtcfPid2, FtcfAdrc2) with the same inputs and output.

Tuning of the baselines (:func:`tune_baseline`): one bandwidth ``w`` each (see
:mod:`ftcf_fmu.baselines`), the largest for which the peak ``|u|`` over the run
stays within the peak ``|u|`` of the paper's law on the same scenario, found by
bisection on ``log w``. The scenario files carry the result (``[baselines.pid]``,
``[baselines.adrc]``, written by ``ftcf tune``); a scenario without them is tuned
when compared.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ftcf_fmu import metrics
from ftcf_fmu.baselines import (
    AdrcController,
    PidController,
    PidParams,
    adrc_from_bandwidth,
    pid_from_bandwidth,
)
from ftcf_fmu.core.params import ControllerParams
from ftcf_fmu.engines.sampled import LawSampled, simulate_sampled
from ftcf_fmu.errors import ConditionWarning, FtcfError, ScenarioError, SimulationError
from ftcf_fmu.scenario import Scenario, replace_scenario_text
from ftcf_fmu.trajectory import Trajectory

__all__ = [
    "CONTROLLERS",
    "DEFAULT_CONTROLLERS",
    "controller_for",
    "tune_baseline",
    "compare",
    "Result",
    "metrics_table",
    "comparison_figures",
    "ENGINES",
    "sampled_controller",
    "final_window",
    "window_metrics",
]

#: name -> label of the controllers a comparison can run.
CONTROLLERS = {
    "paper": "fixed-time law (52)",
    "finite_time": "finite-time law (74), l3 = 0",
    "asymptotic": "asymptotic, l2 = l3 = 0",
    "no_observer": "no observers (reading of Ref. [49])",
    "no_compensation": "no compensation, psi = 0",
    "pid": "PID (simple-pid)",
    "adrc": "linear ADRC (pyadrc)",
}
DEFAULT_CONTROLLERS = ("paper", "finite_time", "no_observer", "no_compensation", "pid", "adrc")
ENGINES = ("cosim", "sampled")

_VARIANTS = {
    "paper": {},
    "finite_time": {"l3": 0.0},
    "asymptotic": {"l2": 0.0, "l3": 0.0},
    "no_observer": {"observers": False},
    "no_compensation": {"compensation": False},
}


def _quiet_replace(p: ControllerParams, **changes) -> ControllerParams:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        return p.replace(**changes)


def sampled_controller(params, n: int):
    """The sampled-controller object (:mod:`ftcf_fmu.engines.sampled`) for ControllerParams,
    PidParams or AdrcParams."""
    if isinstance(params, ControllerParams):
        return LawSampled(params)
    if isinstance(params, PidParams):
        return PidController(params, n=n)
    return AdrcController(params, n=n)


def _check_name(name: str) -> None:
    if name not in CONTROLLERS:
        raise ScenarioError(f"controller {name!r} is not one of {', '.join(CONTROLLERS)}")


def controller_for(sc: Scenario, name: str, *, tune: bool = True, log=None):
    """The parameters of controller ``name`` on scenario ``sc``: ControllerParams for the
    law and its variants, PidParams / AdrcParams for the baselines (from the scenario's
    ``[baselines]`` table, or tuned now when ``tune`` and the table is missing)."""
    _check_name(name)
    if name in _VARIANTS:
        return _quiet_replace(sc.controller, **_VARIANTS[name])
    if name in sc.baselines:
        return sc.baselines[name]
    if sc.n != 2:
        raise ScenarioError(
            f"{name}: the baselines are for plants of order n = 2 (scenario {sc.name!r} has "
            f"n = {sc.n}; pyadrc has first- and second-order ADRC only)"
        )
    if not tune:
        raise ScenarioError(
            f"scenario {sc.name!r} has no [baselines.{name}] table; run `ftcf tune` for it"
        )
    if log:
        log(f"{sc.name}: no [baselines.{name}]: tuning it (bandwidth method, same peak |u|)")
    return tune_baseline(sc, name).params


@dataclass(frozen=True)
class Tuning:
    """Result of :func:`tune_baseline`."""

    kind: str
    params: object
    bandwidth: float
    peak_u: float
    budget: float
    evaluations: int

    def toml(self) -> str:
        """The ``[baselines.<kind>]`` table for the scenario file."""
        p = self.params
        lines = [f"[baselines.{self.kind}]"]
        lines.append(
            f'note = "ftcf tune: bandwidth {self.bandwidth:.6g} rad/s, peak |u| '
            f"{self.peak_u:.4g} <= budget {self.budget:.4g} (the paper law's peak |u|)\""
        )
        lines.append(f"bandwidth = {self.bandwidth:.6g}")
        keys = ("kp", "ki", "kd") if self.kind == "pid" else ("b0", "w_cl", "k_eso")
        lines += [f"{k} = {getattr(p, k):.10g}" for k in keys]
        return "\n".join(lines) + "\n"


def tune_runs(iterations: int = 14) -> int:
    """The most closed-loop runs :func:`tune_baseline` makes: the law's own run for the
    budget, both ends of the bracket, the bisection and the rounded bandwidth."""
    return iterations + 4


def write_tuning(path, tunings: list[Tuning]) -> None:
    """Write ``[baselines.<kind>]`` tables into a scenario file in place.

    Each table replaces the file's table of the same name (its header line up to the
    next table header), or is appended; every other line, comments included, stays.
    The file is replaced atomically, and only after the new text loads as a scenario.
    """

    path = Path(path)
    text = path.read_text(encoding="utf-8")
    for t in tunings:
        header = re.compile(rf"^\[baselines\.{t.kind}\][ \t]*(#.*)?$", re.M)
        m = header.search(text)
        if m is None:
            text = text.rstrip("\n") + "\n\n" + t.toml()
            continue
        nxt = re.compile(r"^\[", re.M).search(text, m.end())
        end = nxt.start() if nxt else len(text)
        text = text[: m.start()] + t.toml() + ("\n" if nxt else "") + text[end:]
    replace_scenario_text(path, text, "the tuned tables")


def _peak(sc: Scenario, ctrl, limit: float | None) -> float:
    """Peak |u| of a sampled run (``inf`` if it diverges or passes ``limit``)."""
    try:
        tr = simulate_sampled(sc, controller=ctrl, abort_above=limit)
    except SimulationError:
        return math.inf
    return float(np.max(np.abs(tr.u)))


def tune_baseline(
    sc: Scenario,
    kind: str,
    *,
    budget: float | None = None,
    w_min: float = 0.05,
    w_max: float = 200.0,
    iterations: int = 14,
    progress=None,
) -> Tuning:
    """Largest bandwidth whose peak ``|u|`` stays within ``budget`` (default: the peak
    ``|u|`` of the paper's law on ``sc``), by bisection on ``log w`` (sampled engine).

    ``progress(done, total)``, if given, is called after each closed-loop run; at most
    ``iterations + 4`` runs are made (:func:`tune_runs`).

    Raises
    ------
    FtcfError
        Even ``w_min`` exceeds the budget.
    """
    if kind not in ("pid", "adrc"):  # worded as compare's check of a controller name
        raise ScenarioError(f"controller {kind!r} is not one of pid, adrc (the tunable ones)")
    if sc.n != 2:
        raise ScenarioError(f"the baselines are for n = 2, scenario {sc.name!r} has n = {sc.n}")
    # the nominal model, not the mismatched plant; a plant FMU's input gain cannot be read
    # from it: the one the controller is told, [controller] input_gain (docs/own-plant.md)
    b = sc.controller.input_gain if sc.plant_fmu is not None else sc.nominal_plant().input_gain()
    make = pid_from_bandwidth if kind == "pid" else adrc_from_bandwidth
    total = tune_runs(iterations)
    if budget is None:
        budget = float(np.max(np.abs(simulate_sampled(sc).u)))
    if progress is not None:
        progress(1, total)
    evals = 0

    def fits(w: float) -> tuple[bool, float]:
        nonlocal evals
        evals += 1
        pk = _peak(sc, sampled_controller(make(w, b), sc.n), budget * 1.0001)
        if progress is not None:
            progress(1 + evals, total)
        return pk <= budget, pk

    ok, pk = fits(w_min)
    if not ok:
        raise FtcfError(
            f"{kind} tuning on {sc.name!r}: even bandwidth {w_min:g} rad/s needs peak |u| "
            f"= {pk:.4g} > budget {budget:.4g}"
        )
    lo, hi, pk_lo = math.log(w_min), math.log(w_max), pk
    ok, pk = fits(w_max)
    if ok:
        lo, pk_lo = hi, pk
    else:
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            ok, pk = fits(math.exp(mid))
            if ok:
                lo, pk_lo = mid, pk
            else:
                hi = mid
    w = float(f"{math.exp(lo):.4g}")  # a round number a user can type
    ok, pk = fits(w)
    if not ok:  # rounding went over: take the bisection's value
        w, pk = math.exp(lo), pk_lo
    return Tuning(kind, make(w, b), w, pk, budget, evals)


@dataclass(frozen=True)
class Result:
    """One controller's run in a comparison."""

    name: str
    label: str
    params: object
    trajectory: Trajectory
    metrics: dict


def final_window(sc: Scenario, t_end: float | None = None) -> tuple[float, float]:
    """The settling band and the start of the final window of the metrics.

    The band is :attr:`Scenario.band`. The window runs from :attr:`Scenario.after` (the
    claim's time) to the run's end ``t_end`` (default: the scenario's stop time) when
    the run reaches past it, else over the run's second half: a short run never gets
    a "final" window that is the whole run, t = 0 included. Tables say which window.
    """
    exp = sc.experiment
    t_end = exp.stop_time if t_end is None else float(t_end)
    after = sc.after
    if exp.start_time < after < t_end:
        return sc.band, after
    return sc.band, exp.start_time + 0.5 * (t_end - exp.start_time)


def window_metrics(sc: Scenario, tr) -> dict:
    """:func:`metrics.tracking_metrics` of a run over :func:`final_window`, with the
    window's start as ``final_window_start``."""
    band, start = final_window(sc, tr.time[-1])
    m = metrics.tracking_metrics(tr.time, tr.error, tr.u, band=band, window=tr.time[-1] - start)
    return m | {"final_window_start": start}


def compare(
    sc: Scenario,
    controllers=DEFAULT_CONTROLLERS,
    *,
    engine: str = "cosim",
    stop_time: float | None = None,
    fmus: Path | None = None,
    log=None,
) -> list[Result]:
    """Run every controller on ``sc`` and compute the metrics of :mod:`ftcf_fmu.metrics`
    (band and final window: :func:`final_window`)."""
    if engine not in ENGINES:
        raise ScenarioError(f"engine = {engine!r} is not one of {ENGINES}")
    names = list(controllers)
    for name in names:
        _check_name(name)
    if not names:
        raise ScenarioError("no controllers to compare")
    chosen = [(name, controller_for(sc, name, log=log)) for name in names]
    if engine == "cosim" and sc.from_equations:  # its plant's FMUs, built on demand
        from ftcf_fmu.fmu.build import ensure_plant_fmus  # deferred: 12 ms at start-up

        ensure_plant_fmus(sc, fmus, log=log)
    out = []
    for name, params in chosen:
        if engine == "cosim":
            from ftcf_fmu.engines.cosim import simulate_cosim  # deferred: 4 ms at start-up

            tr = simulate_cosim(sc, stop_time=stop_time, fmus=fmus, controller=params, log=log)
        else:
            tr = simulate_sampled(
                sc, controller=sampled_controller(params, sc.n), stop_time=stop_time, name=sc.name
            )
        out.append(Result(name, CONTROLLERS[name], params, tr, window_metrics(sc, tr)))
    return out


_COLUMNS = (
    ("iae", "IAE", ".4g"),
    ("ise", "ISE", ".3g"),
    ("itae", "ITAE", ".4g"),
    ("rms", "RMS e", ".3g"),
    ("max_abs_error_final_window", "max abs e (final)", ".3g"),
    ("settling_time", "settling (s)", ".4g"),
    ("peak_u", "peak abs u", ".4g"),
    ("energy_u", "int u^2", ".4g"),
    ("total_variation_u", "TV(u)", ".4g"),
    ("chattering_u", "TV(u)/s", ".4g"),
)


def metrics_table(results: list[Result], *, band: float) -> str:
    """The comparison as a markdown table (one row per controller)."""
    tr = results[0].trajectory
    start, end = results[0].metrics["final_window_start"], tr.time[-1]
    head = "| controller | " + " | ".join(c[1] for c in _COLUMNS) + " |"
    rule = "|---|" + "---:|" * len(_COLUMNS)
    rows = [head, rule]
    for r in results:
        cells = [format(r.metrics[k], f) for k, _, f in _COLUMNS]
        rows.append(f"| {r.label} | " + " | ".join(cells) + " |")
    note = (
        f"\nBand for the settling time: {band:g}; final window (max abs e): "
        f"{start:g} s <= t <= {end:g} s. "
        "Integrals are trapezoidal over the samples.\n"
    )
    return "\n".join(rows) + "\n" + note


def comparison_figures(
    results: list[Result],
    out: Path,
    name: str,
    *,
    band: float | None = None,
    after: float | None = None,
) -> list[Path]:
    """Overlay figures as the paper's Figures 16-21: x1 against xd, the tracking error
    (linear and log scale) and u, one curve per controller; with ``band`` (and the
    claim's time ``after``) one figure per controller of its tracking error against the
    band (``<name>_<controller>_band.png``)."""
    import matplotlib  # deferred: matplotlib, 121 ms at start-up

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: matplotlib, 344 ms at start-up

    out = Path(out)
    paths = []
    tr0 = results[0].trajectory
    # Curves that coincide must stay visible: each controller gets its own dash pattern
    # and width, drawn widest first, so a curve on top of another leaves it showing.
    k = len(results)
    styles = [
        dict(lw=1.0 + 1.6 * (k - 1 - i) / max(k - 1, 1), ls=_DASHES[i % len(_DASHES)], zorder=2 + i)
        for i in range(k)
    ]
    zoom = min(3.0, 0.1 * (tr0.time[-1] - tr0.time[0]))
    fig, axs = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": (2, 1)})
    for ax in axs:
        ax.plot(tr0.time, tr0.xd, "k-", lw=0.8, label="$x_d$", zorder=10)
        for r, st in zip(results, styles, strict=True):
            ax.plot(r.trajectory.time, r.trajectory.x[:, 0], label=r.label, **st)
    axs[1].set_xlim(tr0.time[0], tr0.time[0] + zoom)
    axs[0].set(
        xlabel="t (s)",
        ylabel="$x_1$",
        title=f"{name}: $x_1$ and $x_d$ (cf. paper Figs. 16, 18, 20)",
    )
    axs[1].set(xlabel="t (s)", title=f"the first {zoom:g} s")
    axs[0].legend(fontsize=7)
    paths.append(_save(fig, out / f"{name}_x1.png"))
    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for r, st in zip(results, styles, strict=True):
        axs[0].plot(r.trajectory.time, r.trajectory.error, label=r.label, **st)
        axs[1].semilogy(r.trajectory.time, np.abs(r.trajectory.error) + 1e-12, **st)
    axs[0].set(ylabel="$x_1 - x_d$", title=f"{name}: tracking error (cf. paper Figs. 17, 19, 21)")
    axs[1].set(xlabel="t (s)", ylabel="$|x_1 - x_d|$")
    axs[0].legend(fontsize=7)
    paths.append(_save(fig, out / f"{name}_error.png"))
    paths.append(_u_figure(results, styles, out, name, zoom, after, plt))
    if band is not None:
        paths += [_band_figure(r, out, name, band, after, plt) for r in results]
    return paths


_DASHES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 1)))


def _u_figure(results, styles, out, name, zoom, after, plt) -> Path:
    """u on linear axes: the whole run with its scale set by u after the first
    ``zoom`` seconds (an initial peak is cut, its value said), and the claim's window
    (``t >= after``; without a claim the second half) where the curves are compared."""
    tr0 = results[0].trajectory
    t0, t1 = tr0.time[0], tr0.time[-1]
    start = after if after is not None and after < t1 else 0.5 * (t0 + t1)
    fig, axs = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": (2, 1)})
    for ax in axs:
        for r, st in zip(results, styles, strict=True):
            ax.plot(r.trajectory.time, r.trajectory.u, label=r.label, **st)
    late = [np.abs(r.trajectory.u[r.trajectory.time >= t0 + zoom]) for r in results]
    lim = max((float(np.max(v)) for v in late if v.size), default=1.0) * 1.15 or 1.0
    peak = max(float(np.max(np.abs(r.trajectory.u))) for r in results)
    axs[0].set_ylim(-lim, lim)
    cut = f" (cut at {lim:.3g}; peak {peak:.3g} in the first {zoom:g} s)" if peak > lim else ""
    axs[0].set(xlabel="t (s)", ylabel="u", title=f"{name}: control input{cut}")
    win = [np.abs(r.trajectory.u[r.trajectory.time >= start]) for r in results]
    wl = max((float(np.max(v)) for v in win if v.size), default=1.0) * 1.15 or 1.0
    axs[1].set_xlim(start, t1)
    axs[1].set_ylim(-wl, wl)
    axs[1].set(xlabel="t (s)", title=f"t >= {start:g} s (the claim's window)")
    axs[0].legend(fontsize=7)
    return _save(fig, out / f"{name}_u.png")


def _band_figure(r, out, name, band: float, after, plt) -> Path:
    """One controller's |x1 - xd| on a log axis with the claim's band and time drawn."""
    tr = r.trajectory
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.semilogy(tr.time, np.abs(tr.error) + 1e-16, "C0-", lw=0.9, label="$|x_1 - x_d|$")
    ax.axhline(band, color="C3", ls="--", lw=1.0, label=f"band {band:g}")
    if after is not None:
        ax.axvline(after, color="0.4", ls=":", lw=1.0, label=f"claim from t = {after:g} s")
        late = tr.time >= after
        if late.any():
            worst = float(np.max(np.abs(tr.error[late])))
            verdict = "inside" if worst < band else "OUTSIDE"
            ax.set_title(
                f"{name}, {r.label}: max after {after:g} s = {worst:.3g} ({verdict} the band)"
            )
    else:
        ax.set_title(f"{name}, {r.label}: tracking error and band")
    ax.set(xlabel="t (s)", ylabel="$|x_1 - x_d|$")
    ax.legend(fontsize=7, loc="upper right")
    return _save(fig, out / f"{name}_{r.name}_band.png")


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt  # deferred: matplotlib, 318 ms at start-up

    plt.close(fig)
    return path
