"""``ftcf reproduce``: the paper's five cases through the co-simulation master.

Writes, into the output folder, the paper's Figures 2-15 as PNG files (x1 with xd,
x2, the tracking error and the control signal per case; where the paper shows only
x1 and the error, as for Example 2, the other two are written too, without a paper
figure number), each run's CSV and JSON, and ``report.md`` with one table row per
case: the paper's claim, the measured max |x1 - xd| for t >= 25 s, the settling
time into the paper's band, the IAE, the max |u| and pass or fail.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ftcf_fmu.errors import ConditionWarning, ScenarioError
from ftcf_fmu.metrics import summary

__all__ = ["PAPER_CASES", "PAPER_FIGURES", "reproduce"]

PAPER_CASES = ("ex1_case1", "ex1_case2", "ex2_case1", "ex2_case2", "ex2_case3")
#: The paper's figure number of each panel (section 3).
PAPER_FIGURES = {
    "ex1_case1": {"x1": 2, "x2": 3, "error": 4, "u": 5},
    "ex1_case2": {"x1": 6, "x2": 7, "error": 8, "u": 9},
    "ex2_case1": {"x1": 10, "error": 11},
    "ex2_case2": {"x1": 12, "error": 13},
    "ex2_case3": {"x1": 14, "error": 15},
}
PANELS = ("x1", "x2", "error", "u")


def _figure_name(case: str, panel: str) -> str:
    num = PAPER_FIGURES[case].get(panel)
    return f"fig{num:02d}_{case}_{panel}.png" if num else f"{case}_{panel}.png"


#: Length of the zoomed panel: the transient of every paper case is over by then.
ZOOM = 3.0


#: The error panels' envelope: the max of |x1 - xd| over this fraction of the panel's span.
ENVELOPE = 0.01


def envelope(t: np.ndarray, e: np.ndarray, width: float) -> np.ndarray:
    """The upper envelope of ``e >= 0``: at each sample the max of ``e`` over the
    samples within ``width / 2`` on either side (``width = 0``: ``e`` itself)."""
    e = np.asarray(e, dtype=float)
    if width <= 0 or len(e) < 2:
        return e.copy()
    lo = np.searchsorted(t, t - width / 2, side="left")
    hi = np.searchsorted(t, t + width / 2, side="right")
    out = np.empty_like(e)
    for k in range(len(e)):  # a few thousand samples a panel
        out[k] = e[lo[k] : hi[k]].max()
    return out


def _unit(u: str) -> str:
    return f" ({u})" if u else ""


def _plot(traj, sc, out: Path) -> list[str]:
    """One figure per panel: the whole run on the left, the first :data:`ZOOM` seconds
    (where the transient happens) on the right."""
    import matplotlib  # deferred: matplotlib, 95 ms at start-up

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: matplotlib, 306 ms at start-up

    from ftcf_fmu.plants import PLANTS  # deferred: 1 ms at start-up

    plant = PLANTS[sc.plant_model]
    tu = plant.TIME_UNIT
    x_units = [s[1] for s in plant.STATES]
    band = sc.claim.band if sc.claim else None
    names = []
    for panel in PANELS:
        fig, axs = plt.subplots(
            1, 2, figsize=(10, 3.8), dpi=120, gridspec_kw={"width_ratios": (2, 1)}
        )
        num = PAPER_FIGURES[sc.name].get(panel)
        where = f"the paper's Figure {num}" if num else "not shown in the paper"
        near = slice(0, int(np.searchsorted(traj.time, traj.time[0] + ZOOM, side="right")))
        for ax, sl in ((axs[0], slice(None)), (axs[1], near)):  # the zoom draws its samples only
            t = traj.time[sl]
            if panel == "x1":
                ax.plot(t, traj.x[sl, 0], label="$x_1$")
                ax.plot(t, traj.xd[sl], "--", label="$x_d$")
                ax.set_ylabel("$x_1$, $x_d$" + _unit(x_units[0]))
            elif panel == "x2":
                ax.plot(t, traj.x[sl, 1], label="$x_2$")
                ax.set_ylabel("$x_2$" + _unit(x_units[1]))
            elif panel == "error":
                # |e| on a log axis dives towards 0 at every zero crossing of x1 - xd; the
                # upper envelope is what the claim is about, the raw trace stays faint.
                e = np.abs(traj.error[sl])
                width = ENVELOPE * (t[-1] - t[0]) if len(t) > 1 else 0.0
                env = np.maximum(envelope(t, e, width), 1e-12)
                ax.semilogy(t, np.maximum(e, 1e-12), lw=0.5, alpha=0.35, color="C0")
                ax.semilogy(t, env, color="C0", label=f"$|x_1 - x_d|$, max over {width:.2g} {tu}")
                ax.set_ylim(bottom=env.min() / 5)  # the raw dives to 0 do not set the scale
                if band:
                    ax.axhline(band, color="k", ls=":", label=f"paper's band {band:g}")
                if sc.claim and ax is axs[0]:
                    ax.axvline(
                        sc.claim.after,
                        color="grey",
                        ls="-.",
                        lw=0.8,
                        label=f"claim from t = {sc.claim.after:g} {tu}",
                    )
                ax.set_ylabel("$|x_1 - x_d|$" + _unit(x_units[0]))
            else:
                ax.plot(t, traj.u[sl], label="$u$")
                ax.set_ylabel("$u$" + _unit(plant.INPUT_UNIT))
            ax.set_xlabel(f"t ({tu})")
            ax.grid(True, alpha=0.3)
        axs[1].set_xlim(traj.time[0], traj.time[0] + ZOOM)
        axs[1].set_title(f"the first {ZOOM:g} {tu}", fontsize=9)
        if panel in ("x1", "error"):
            axs[0].legend(fontsize=8)
        axs[0].set_title(f"{sc.name}: {panel} ({where})", fontsize=10)
        fig.tight_layout()
        name = _figure_name(sc.name, panel)
        fig.savefig(out / name)
        plt.close(fig)
        names.append(name)
    return names


class Reproduction(NamedTuple):
    """What :func:`reproduce` wrote and found."""

    report: Path
    #: case name -> whether the paper's claim holds (max |x1 - xd| after the claim's time
    #: inside its band)
    holds: dict[str, bool]


def reproduce(
    out_dir,
    *,
    scenario_dir: Path | None = None,
    engine: str = "cosim",
    cases=PAPER_CASES,
    log=print,
) -> Reproduction:
    """Run the paper's cases, write the figures and ``report.md``; returns its path and
    whether each case's claim holds."""
    from ftcf_fmu.engines.cosim import simulate_cosim  # deferred: 19 ms at start-up
    from ftcf_fmu.engines.monolithic import simulate_monolithic  # deferred: 12 ms at start-up
    from ftcf_fmu.fmu.build import SCENARIO_DIR, ensure_fmus  # deferred: 18 ms at start-up
    from ftcf_fmu.scenario import load_scenario  # deferred: 7 ms at start-up

    sdir = Path(scenario_dir) if scenario_dir else SCENARIO_DIR
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        scenarios = [load_scenario(sdir / f"{c}.toml") for c in cases]
    for sc in scenarios:
        if sc.claim is None:
            raise ScenarioError(f"{sc.path}: the paper's cases need a [claim] table")
    fmus = ensure_fmus((2,)) if engine == "cosim" else None
    rows, figures = [], {}
    for sc in scenarios:
        if engine == "cosim":
            traj = simulate_cosim(sc, fmus=fmus)
        else:
            traj = simulate_monolithic(sc, progress=None)
        s = summary(traj, band=sc.claim.band, after=sc.claim.after)
        traj.write_csv(out / f"{sc.name}.csv")
        traj.write_json(out / f"{sc.name}.json", s)
        figures[sc.name] = _plot(traj, sc, out)
        rows.append((sc, s))
        log(
            f"{sc.name}: max |x1 - xd| for t >= {sc.claim.after:g} s = "
            f"{s['max_abs_error_after']:.3e} (band {sc.claim.band:g}: "
            f"{'pass' if s['claim_holds'] else 'FAIL'})"
        )
    report = out / "report.md"
    holds = {sc.name: bool(s["claim_holds"]) for sc, s in rows}
    csv_mb = sum((out / f"{sc.name}.csv").stat().st_size for sc in scenarios) / 1e6
    report.write_text(_report(rows, figures, engine, scenarios[0].experiment.step, csv_mb))
    log(f"wrote {report}")
    return Reproduction(report, holds)


def _fmt_time(v) -> str:
    return "never outside" if v is None else f"{v:.3f}"


def _report(rows, figures, engine, h, csv_mb: float) -> str:
    lines = [
        "# Reproduction of the paper's section 3",
        "",
        "Wu, Zhang, Xing, Sun, *Fixed-Time Command-Filtered Control for Nonlinear Systems",
        "with Mismatched Disturbances*, Mathematics 2024, 12(23), 3816.",
        "",
        f"Made by `ftcf reproduce` (engine `{engine}`, communication step h = {h:g} s, the",
        "FMUs of `build_fmus.py` on the fmpy master; each scenario file holds the paper's",
        "values; the command-filter gains c1 = 20, c2 = 100 are ours, docs/filter-gains.md).",
        "The settling time is the time of the first sample from which every later sample",
        "has |x1 - xd| < band (the definition of `ftcf compare` and the sweeps).",
        f"Next to this file: each case's `<case>.csv` (every signal at every step, {csv_mb:.0f} MB",
        "in all) and `<case>.json` (the row's figures).",
        "",
        "| case | paper's claim | max abs(x1 - xd), t >= 25 s | settling time into the band (s) "
        "| IAE | max abs(u) | result |",
        "|---|---|---|---|---|---|---|",
    ]
    for sc, s in rows:
        m = s["max_abs_error_after"]
        result = "pass" if s["claim_holds"] else "fail"
        if math.isnan(m):
            result = "not reached (run shorter than 25 s)"
        lines.append(
            f"| {sc.name} | abs(e) < {sc.claim.band:g} for t >= {sc.claim.after:g} s "
            f"| {m:.3e} | {_fmt_time(s['settling_time'])} | {s['iae']:.4f} "
            f"| {s['max_abs_u']:.2f} | {result} |"
        )
    lines += [
        "",
        "## Figures",
        "",
        "Each figure shows the whole run and, on the right, the first "
        f"{ZOOM:g} s. A figure of the paper keeps its number (`figNN_` in the file name);",
        "the panels the paper does not show (x2 and u of Example 2) have none.",
        "",
    ]
    for sc, _ in rows:
        lines.append(f"### {sc.name}")
        lines.append("")
        for panel, name in zip(PANELS, figures[sc.name], strict=True):
            num = PAPER_FIGURES[sc.name].get(panel)
            caption = (
                f"Figure {num} of the paper: {panel}" if num else f"{panel} (not in the paper)"
            )
            lines += [f"**{caption}**", "", f"![{caption}]({name})", ""]
    return "\n".join(lines)
