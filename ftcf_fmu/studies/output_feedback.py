"""The law on the output against the law on the whole state (docs/output-feedback.md).

``ftcf output-feedback [SCENARIO ...] --out DIR``: every scenario (default: the paper's
five cases and the worked examples) on the sampled engine, with measurement noise on y
of :data:`NOISE` (standard deviations relative to the reference's amplitude), for the
law on the whole state, the law on the output (docs/law.md §9), and the PID and ADRC
baselines where the scenario has them (they read y = x_1 only already). Per run: the
claim (max |x1 - xd| after the claim's time against its band), the settling time, the
IAE and TV(u). Writes ``output_feedback.md``, ``.csv`` and two figures.

The noise is on y only, in every run: the full-state law then reads x_2..x_n exactly,
which no sensor gives; its row is the best a full-state measurement could do.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ftcf_fmu import metrics
from ftcf_fmu.errors import ConditionWarning, ScenarioError, SimulationError

__all__ = ["NOISE", "PAPER", "WORKED", "Row", "run_study", "study_rows", "with_noise"]

#: The paper's cases and the worked examples (docs/own-plant.md).
PAPER = ("ex1_case1", "ex1_case2", "ex2_case1", "ex2_case2", "ex2_case3")
WORKED = (
    "third_order_diode",
    "pendulum_equations",
    "dc_motor_equations",
    "flexible_joint_equations",
)
#: Noise on y: standard deviation relative to the reference's amplitude.
NOISE = (0.0, 1e-4, 1e-3)
#: The controllers of a row: label of each.
LABELS = {
    "state": "law, whole state",
    "output": "law, y only (§9)",
    "pid": "PID (y only)",
    "adrc": "ADRC (y only)",
}


@dataclass(frozen=True)
class Row:
    """One run of the study."""

    scenario: str
    controller: str
    noise: float
    band: float
    after: float
    max_after: float
    settling: float
    iae: float
    tv_u: float
    note: str = ""

    @property
    def holds(self) -> bool:
        return math.isfinite(self.max_after) and self.max_after < self.band


def _amplitude(sc) -> float:
    """The reference's amplitude (its offset for a constant one; 1 if both are 0)."""
    r = sc.reference
    return abs(r.amplitude) or abs(r.offset) or 1.0


def with_noise(sc, level: float):
    """``sc`` with white noise on y of ``level`` times the reference's amplitude (std)."""
    std = (level * _amplitude(sc),) + (0.0,) * (sc.n - 1)
    return dataclasses.replace(sc, loop=dataclasses.replace(sc.loop, noise_std=std))


def _controllers(sc):
    """``(name, sampled controller)`` of the study on ``sc``."""
    from ftcf_fmu.studies.compare import (  # deferred: 31 ms at start-up
        controller_for,
        sampled_controller,
    )

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        out = [
            ("state", sampled_controller(sc.controller.replace(measurement="state"), sc.n)),
            ("output", sampled_controller(sc.controller.replace(measurement="output"), sc.n)),
        ]
    for name in ("pid", "adrc"):
        try:
            params = controller_for(sc, name, tune=False)
        except ScenarioError:  # n != 2, or no [baselines] table: not in the study
            continue
        out.append((name, sampled_controller(params, sc.n)))
    return out


def study_rows(sc, *, noise=NOISE, stop_time: float | None = None, keep=None) -> list[Row]:
    """The rows of one scenario; ``keep(name, level, trajectory)`` sees every run."""
    from ftcf_fmu.engines.sampled import simulate_sampled  # deferred: 26 ms at start-up

    rows = []
    for level in noise:
        run = with_noise(sc, level)
        for name, ctrl in _controllers(sc):
            try:
                tr = simulate_sampled(run, controller=ctrl, stop_time=stop_time, name=sc.name)
            except SimulationError as exc:
                nan = math.nan
                rows.append(
                    Row(sc.name, name, level, sc.band, sc.after, nan, nan, nan, nan, str(exc))
                )
                continue
            if keep is not None:
                keep(name, level, tr)
            t, e, u = tr.time, tr.error, tr.u
            rows.append(
                Row(
                    sc.name,
                    name,
                    level,
                    sc.band,
                    sc.after,
                    metrics.max_abs_after(t, e, sc.after),
                    metrics.settling_time(t, e, sc.band),
                    metrics.iae(t, e),
                    metrics.total_variation(u),
                )
            )
    return rows


def _table(rows: list[Row]) -> str:
    lines = [
        "| scenario | noise on y | controller | max abs e after | band | claim | settling (s) "
        "| IAE | TV(u) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        claim = "holds" if r.holds else ("diverged" if r.note else "misses")
        lines.append(
            f"| {r.scenario} | {r.noise:g} | {LABELS[r.controller]} | {r.max_after:.3g} "
            f"(after {r.after:g} s) | {r.band:g} | {claim} | {r.settling:.4g} | {r.iae:.4g} "
            f"| {r.tv_u:.4g} |"
        )
    return "\n".join(lines)


def _figures(rows: list[Row], traces: dict, out: Path) -> list[Path]:
    import matplotlib  # deferred: matplotlib, 91 ms at start-up

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: matplotlib, 324 ms at start-up

    paths = []
    names = list(dict.fromkeys(r.scenario for r in rows))
    levels = list(dict.fromkeys(r.noise for r in rows))
    fig, axes = plt.subplots(1, len(levels), figsize=(4.2 * len(levels), 3.8), sharey=True)
    axes = np.atleast_1d(axes)
    for ax, level in zip(axes, levels, strict=True):
        for j, ctrl in enumerate(("state", "output", "pid", "adrc")):
            ys = [
                next(
                    (r.max_after for r in rows if (r.scenario, r.controller, r.noise) == key),
                    np.nan,
                )
                for key in ((s, ctrl, level) for s in names)
            ]
            ax.bar(np.arange(len(names)) + 0.2 * (j - 1.5), ys, 0.2, label=LABELS[ctrl])
        ax.set_yscale("log")
        ax.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=7)
        ax.set_title(f"noise on y: {level:g} x amplitude", fontsize=9)
    axes[0].set_ylabel("max |x1 - xd| after the claim's time")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    p = out / "output_feedback_claims.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    if traces:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        for (ctrl, level), tr in sorted(traces.items()):
            ax.semilogy(
                tr.time, np.abs(tr.error) + 1e-12, lw=0.7, label=f"{LABELS[ctrl]}, {level:g}"
            )
        ax.set_xlabel("t")
        ax.set_ylabel("|x1 - xd|")
        ax.set_title(f"{next(iter(traces.values())).name}: the law on y and on the whole state")
        ax.legend(fontsize=7)
        fig.tight_layout()
        p = out / "output_feedback_error.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def run_study(
    scenarios=None, out="out/output-feedback", *, noise=NOISE, stop_time=None, log=print
) -> tuple[list[Row], list[Path]]:
    """Run the study and write its files into ``out`` (module docstring)."""
    from ftcf_fmu.scenario import load_scenario  # deferred: 8 ms at start-up

    names = list(scenarios) if scenarios else [*PAPER, *WORKED]
    with warnings.catch_warnings():  # every scenario read before anything is written
        warnings.simplefilter("ignore", ConditionWarning)
        loaded = [load_scenario(name) for name in names]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows, traces = [], {}
    for sc in loaded:
        first = not traces

        def keep(ctrl, level, tr, first=first):
            if first and ctrl in ("state", "output") and level in (0.0, max(noise)):
                traces[(ctrl, level)] = tr

        got = study_rows(sc, noise=noise, stop_time=stop_time, keep=keep)
        rows += got
        for r in got:
            log(
                f"{r.scenario}: noise {r.noise:g}, {LABELS[r.controller]}: max |e| after "
                f"{r.after:g} s = {r.max_after:.3g} ({'holds' if r.holds else 'misses'})"
            )
    md = out / "output_feedback.md"
    md.write_text(_table(rows) + "\n")
    with open(out / "output_feedback.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([fl.name for fl in dataclasses.fields(Row)] + ["holds"])
        for r in rows:
            w.writerow([*dataclasses.astuple(r), r.holds])
    paths = [md, out / "output_feedback.csv", *_figures(rows, traces, out)]
    log("wrote " + ", ".join(str(p) for p in paths))
    return rows, paths
