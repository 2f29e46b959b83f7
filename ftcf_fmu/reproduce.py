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

import numpy as np

from .errors import ConditionWarning, ScenarioError
from .metrics import summary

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


def _plot(traj, sc, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = traj.time
    band = sc.claim.band if sc.claim else None
    names = []
    for panel in PANELS:
        fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=100)
        num = PAPER_FIGURES[sc.name].get(panel)
        where = f"paper's Figure {num}" if num else "not shown in the paper"
        if panel == "x1":
            ax.plot(t, traj.x[:, 0], label="$x_1$")
            ax.plot(t, traj.xd, "--", label="$x_d$")
            ax.set_ylabel("$x_1$, $x_d$")
            ax.legend()
        elif panel == "x2":
            ax.plot(t, traj.x[:, 1], label="$x_2$")
            ax.set_ylabel("$x_2$")
        elif panel == "error":
            e = np.abs(traj.error)
            ax.semilogy(t, np.maximum(e, 1e-12), label="$|x_1 - x_d|$")
            if band:
                ax.axhline(band, color="k", ls=":", label=f"paper's band {band:g}")
            if sc.claim:
                ax.axvline(sc.claim.after, color="grey", ls=":", lw=0.8)
            ax.set_ylabel("$|x_1 - x_d|$")
            ax.legend()
        else:
            ax.plot(t, traj.u, label="$u$")
            ax.set_ylabel("$u$")
        ax.set_xlabel("t (s)")
        ax.set_title(f"{sc.name}: {panel} ({where})", fontsize=10)
        ax.grid(True, alpha=0.3)
        fig.tight_layout()
        name = _figure_name(sc.name, panel)
        fig.savefig(out / name)
        plt.close(fig)
        names.append(name)
    return names


def reproduce(
    out_dir,
    *,
    scenario_dir: Path | None = None,
    engine: str = "cosim",
    cases=PAPER_CASES,
    log=print,
) -> Path:
    """Run the paper's cases, write the figures and ``report.md``; returns its path."""
    from .cosim import ensure_fmus, simulate_cosim
    from .fmi.build import SCENARIO_DIR
    from .monolithic import simulate_monolithic
    from .scenario import load_scenario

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
    report.write_text(_report(rows, figures, engine, scenarios[0].experiment.step))
    log(f"wrote {report}")
    return report


def _fmt_time(v) -> str:
    return "never outside" if v is None else f"{v:.3f}"


def _report(rows, figures, engine, h) -> str:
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
    lines += ["", "## Figures", ""]
    for sc, _ in rows:
        lines.append(f"### {sc.name}")
        lines.append("")
        for name in figures[sc.name]:
            lines.append(f"![{name}]({name})")
        lines.append("")
    return "\n".join(lines)
