"""The fair comparison: every controller tuned by one method
(:mod:`ftcf_fmu.studies.tuning`), then run on every scenario in every loop condition.

Controllers. ``gains``: the law (52) at the scenario's own gains (the paper's, for the
paper's cases): the reference of every ratio. Then every controller of the tuning
files (``ftcf fair-tune``'s ``fair_tuning.json``) whose tuning covered the scenario:
the law (52) tuned, the finite-time law (74) tuned, PID and ADRC tuned.

Conditions (:data:`CONDITIONS`). The controllers are tuned once, in the clean loop, and
then meet the loop as it is: measurement noise of standard deviation 0, ``1e-3`` and
``1e-2`` on every state (white, Gaussian, seed :data:`NOISE_SEED`; the states of the
six scenarios are of order 1, the references' amplitudes 0.2 to 0.5), each without and
with an actuator limit ``|u| <= u_max``, ``u_max`` = :data:`SATURATION` (10 %, and 5 % in
the last three conditions) times the peak
``|u|`` of ``gains`` in the clean loop on that scenario (the law's peak is its initial
kick; the steady tracking needs 2 % to 22 % of it, so every controller can track once
its transient is over). Tuning once and testing under the loop's defects is how a
controller meets a real loop: its designer tunes on a model; the plant adds the noise
and the actuator its limit.

In the saturated conditions every controller runs twice: untold (the limit is only in
the loop) and told it (``<kind>_told``: the law's ``u_max``, docs/law.md §8; the PID's
clamp of its output and integral, simple-pid's anti-windup; the ADRC's ``m_lim``,
pyadrc's limiter whose observer takes the limited input).

Runs. The in-process sampled engine (:mod:`ftcf_fmu.engines.sampled`: the co-simulation's
semantics, the master with the FMUs equals it to 1e-9 under noise and saturation,
``tests/test_loop.py``), the scenario's whole horizon; the metrics of
:func:`ftcf_fmu.studies.compare.window_metrics`. A run that diverges is a row with its status
and the time, not a gap.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ftcf_fmu import metrics
from ftcf_fmu.core.params import ControllerParams
from ftcf_fmu.engines.sampled import simulate_sampled
from ftcf_fmu.errors import InputError, ScenarioError, SimulationError
from ftcf_fmu.scenario import Loop, Scenario
from ftcf_fmu.studies.compare import _DASHES, sampled_controller, window_metrics

__all__ = [
    "CONDITIONS",
    "Condition",
    "FairRow",
    "condition_scenario",
    "fair_compare",
    "fair_controllers",
    "fair_figures",
    "fair_tables",
    "load_tunings",
    "told_params",
    "write_csv",
]

#: u_max as a fraction of the reference controller's peak |u| (clean loop)
SATURATION = 0.1
NOISE_SEED = 1
LABELS = {
    "gains": "law (52), scenario's gains",
    "gains_told": "law (52), scenario's gains, limit told",
    "paper": "law (52), tuned",
    "paper_told": "law (52), tuned, limit told",
    "finite_time": "finite-time law (74), tuned",
    "finite_time_told": "finite-time law (74), tuned, limit told",
    "pid": "PID, tuned",
    "pid_told": "PID, tuned, limit told (simple-pid's clamp)",
    "adrc": "ADRC, tuned",
    "adrc_told": "ADRC, tuned, limit told (pyadrc's m_lim)",
}
#: the controllers a tuning file may hold (the told variants are made here)
TUNED = ("paper", "finite_time", "pid", "adrc")
KEEP_EVERY = 10  # samples kept for the figures


@dataclass(frozen=True)
class Condition:
    """One loop condition of the comparison."""

    name: str
    noise_std: float
    saturated: bool
    #: u_max as a fraction of the reference controller's peak |u| (when saturated)
    fraction: float = SATURATION


CONDITIONS = (
    Condition("clean", 0.0, False),
    Condition("noise 1e-3", 1e-3, False),
    Condition("noise 1e-2", 1e-2, False),
    Condition("saturated", 0.0, True),
    Condition("noise 1e-3, saturated", 1e-3, True),
    Condition("noise 1e-2, saturated", 1e-2, True),
    Condition("saturated 5 %", 0.0, True, 0.05),
    Condition("noise 1e-3, saturated 5 %", 1e-3, True, 0.05),
    Condition("noise 1e-2, saturated 5 %", 1e-2, True, 0.05),
)


@dataclass(frozen=True, eq=False)
class FairRow:
    """One run of the comparison; ``metrics`` is empty when ``status`` is not ``ok``."""

    scenario: str
    condition: str
    controller: str
    noise_std: float
    u_max: float | None
    status: str
    metrics: dict
    #: every KEEP_EVERY-th sample of (time, error, u), for the figures
    samples: tuple | None = None


def load_tunings(paths) -> list[dict]:
    """The results of ``ftcf fair-tune`` (``fair_tuning.json`` files), as a list of
    ``{"kind", "values", "per_scenario"}`` dicts.

    Raises
    ------
    InputError
        A file is missing, not JSON, or not a tuning file (the message names it).
    """
    out = []
    for path in paths:
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise InputError(f"tuning file {path} does not exist") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"tuning file {path} is not readable JSON: {exc}") from None
        if not isinstance(data, dict) or not data:
            raise InputError(f"tuning file {path} is not a fair_tuning.json of `ftcf fair-tune`")
        for kind, r in data.items():
            ok = (
                kind in TUNED
                and isinstance(r, dict)
                and isinstance(r.get("values"), dict)
                and isinstance(r.get("per_scenario"), dict)
            )
            if not ok:
                raise InputError(
                    f"tuning file {path}: entry {kind!r} is not a tuning result (expected "
                    f"the keys of `ftcf fair-tune`'s JSON, a controller of "
                    f"{', '.join(TUNED)})"
                )
            bad = [k for k, v in r["values"].items() if not isinstance(v, (int, float))]
            if bad or not r["values"]:
                raise InputError(f"tuning file {path}: {kind}'s values are not numbers")
            scs = set(r["per_scenario"])
            out.append({"kind": kind, "values": dict(r["values"]), "scenarios": scs})
    return out


def fair_controllers(sc: Scenario, tunings) -> list[tuple[str, object]]:
    """``(key, params)`` of every controller compared on ``sc``: ``gains`` first, then
    each tuning result that covered ``sc`` (by its name), at most one per kind."""
    from ftcf_fmu.studies.tuning import _controller  # deferred: 7 ms at start-up

    out: list[tuple[str, object]] = [("gains", sc.controller)]
    for t in tunings:
        if sc.name in t["scenarios"] and t["kind"] not in dict(out):
            try:
                out.append((t["kind"], _controller(t["kind"], sc, t["values"])))
            except (KeyError, ValueError) as exc:
                raise InputError(
                    f"the {t['kind']} tuning does not fit scenario {sc.name!r}: {exc}"
                ) from None
    return out


def condition_scenario(sc: Scenario, cond: Condition, peak_u: float) -> Scenario:
    """``sc`` with the loop of ``cond`` (``peak_u``: the reference controller's peak |u|
    in the clean loop, which sets ``u_max``)."""
    std = (cond.noise_std,) * sc.n if cond.noise_std > 0 else ()
    u_max = cond.fraction * peak_u if cond.saturated else None
    loop = Loop(noise_std=std, noise_seed=NOISE_SEED, u_max=u_max)
    return dataclasses.replace(sc, loop=loop)


def fair_compare(
    scenarios,
    tunings,
    *,
    stop_time: float | None = None,
    conditions=CONDITIONS,
    progress: bool | None = None,
) -> list[FairRow]:
    """Run every controller of :func:`fair_controllers` on every scenario in every
    condition; one :class:`FairRow` per run, in that order.

    Raises
    ------
    ScenarioError
        A scenario has a ``[loop]`` of its own (the comparison sets the loop).
    """
    from tqdm import tqdm  # deferred: tqdm, 23 ms at start-up

    scenarios = list(scenarios)
    for sc in scenarios:
        if sc.loop != Loop():
            raise ScenarioError(
                f"scenario {sc.name!r} has a [loop] table; the fair comparison sets the loop "
                "itself (noise, saturation): give it the scenario without one"
            )
    plan = [(sc, fair_controllers(sc, tunings)) for sc in scenarios]
    total = sum(len(c) for _, c in plan) * len(conditions)
    rows = []
    with tqdm(total=total, unit="run", disable=True if progress is False else None) as bar:
        for sc, controllers in plan:
            ref = simulate_sampled(sc, stop_time=stop_time)
            peak = metrics.peak(ref.u)
            for cond in conditions:
                scc = condition_scenario(sc, cond, peak)
                for key, params in controllers:
                    rows.append(_run(scc, cond, key, params, stop_time, simulate_sampled))
                    if cond.saturated:  # the same controller told the actuator's limit
                        told = told_params(params, scc.loop.u_max)
                        rows.append(
                            _run(scc, cond, f"{key}_told", told, stop_time, simulate_sampled)
                        )
                    bar.update()
    return rows


def told_params(params, u_max: float):
    """``params`` with the actuator's limit told: the law's ``u_max`` (docs/law.md §8),
    the PID's clamp of u and its integral, the ADRC's ``m_lim``."""

    if isinstance(params, ControllerParams):
        return params.replace(u_max=u_max)
    return dataclasses.replace(params, u_max=u_max)


def _run(sc, cond, key, params, stop_time, simulate_sampled) -> FairRow:
    ctrl = sampled_controller(params, sc.n)
    head = dict(
        scenario=sc.name,
        condition=cond.name,
        controller=key,
        noise_std=cond.noise_std,
        u_max=sc.loop.u_max,
    )
    try:
        tr = simulate_sampled(sc, controller=ctrl, stop_time=stop_time, name=LABELS[key])
    except SimulationError as exc:
        return FairRow(**head, status=f"diverged: {exc}", metrics={})
    m = window_metrics(sc, tr)
    sl = slice(None, None, KEEP_EVERY)
    samples = (tr.time[sl].copy(), tr.error[sl].copy(), tr.u[sl].copy())
    return FairRow(**head, status="ok", metrics=m, samples=samples)


_CSV_METRICS = (
    "iae",
    "ise",
    "itae",
    "rms",
    "max_abs_error_final_window",
    "settling_time",
    "peak_u",
    "energy_u",
    "total_variation_u",
    "chattering_u",
)


def write_csv(rows: list[FairRow], path) -> None:
    """Every run as one CSV row: scenario, condition, controller, the loop, status and
    the metrics (empty for a run that diverged)."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            [
                "scenario",
                "condition",
                "controller",
                "noise_std",
                "u_max",
                "status",
                *_CSV_METRICS,
                "final_window_start",
            ]
        )
        for r in rows:
            vals = [r.metrics.get(k, "") for k in (*_CSV_METRICS, "final_window_start")]
            u_max = "" if r.u_max is None else repr(r.u_max)
            status = r.status if r.status == "ok" else r.status.replace("\n", " ")
            w.writerow([r.scenario, r.condition, r.controller, r.noise_std, u_max, status, *vals])


def _base(rows, key: str, condition: str) -> dict:
    """Metric ``key`` of the reference controller ``gains`` in ``condition``, per scenario."""
    sel = (r for r in rows if r.controller == "gains" and r.condition == condition)
    return {r.scenario: r.metrics.get(key) for r in sel if r.status == "ok"}


def _ratio_table(rows, scenarios, key: str, title: str) -> list[str]:
    """Mean over ``scenarios`` of metric ``key`` relative to ``gains`` in the clean loop."""
    conds = list(dict.fromkeys(r.condition for r in rows))
    kinds = [k for k in LABELS if any(r.controller == k for r in rows if r.scenario in scenarios)]
    base = _base(rows, key, conds[0])
    out = [title, "", "| controller | " + " | ".join(conds) + " |", "|---|" + "---:|" * len(conds)]
    for kind in kinds:
        cells = []
        for c in conds:
            sel = [
                r
                for r in rows
                if r.controller == kind and r.condition == c and r.scenario in scenarios
            ]
            bad = sum(r.status != "ok" for r in sel)
            vals = [
                r.metrics[key] / base[r.scenario]
                for r in sel
                if r.status == "ok" and base.get(r.scenario)
            ]
            cell = f"{np.mean(vals):.3g}" if vals and all(map(math.isfinite, vals)) else "-"
            if vals and not all(map(math.isfinite, vals)):
                cell = "inf"
            if bad:
                cell += f" ({bad} of {len(sel)} diverged)"
            cells.append(cell)
        out.append(f"| {LABELS[kind]} | " + " | ".join(cells) + " |")
    return out + [""]


_SUMMARY = (
    ("iae", "IAE"),
    ("max_abs_error_final_window", "max |e| over the final window"),
    ("chattering_u", "chattering of u, TV(u)/s"),
    ("peak_u", "peak |u|"),
)


def fair_tables(rows: list[FairRow], groups: dict[str, list[str]]) -> str:
    """The summary tables, one set per group of scenarios (``{title: [names]}``): each
    metric of :data:`_SUMMARY` as the mean over the group of its ratio to ``gains`` in
    the clean loop, one column per condition; then every run's figures."""
    out = []
    for title, names in groups.items():
        for key, what in _SUMMARY:
            out += _ratio_table(
                rows,
                set(names),
                key,
                f"**{title}: {what}**, mean over the cases of its ratio to "
                f"the law at the scenario's gains in the clean loop",
            )
    out += [
        "**Every run**",
        "",
        "| scenario | condition | controller | IAE | max abs e (final) | settling | "
        "peak abs u | TV(u)/s | status |",
        "|---|---|---|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        m = r.metrics
        cells = [
            format(m[k], ".4g") if k in m else "-"
            for k in (
                "iae",
                "max_abs_error_final_window",
                "settling_time",
                "peak_u",
                "chattering_u",
            )
        ]
        status = "ok" if r.status == "ok" else "diverged"
        out.append(
            f"| {r.scenario} | {r.condition} | {LABELS[r.controller]} | "
            + " | ".join(cells)
            + f" | {status} |"
        )
    return "\n".join(out) + "\n"


def fair_figures(
    rows: list[FairRow], out, groups: dict[str, list[str]], *, zoom: float = 3.0
) -> list[Path]:
    """Per scenario, one figure ``<name>_fair.png``: a row per condition, |e| (log
    scale) and u over the whole run and u over the first ``zoom`` time units, one curve
    per controller (the overlays of ``ftcf compare``); per group of scenarios, the
    summary figure ``fair_iae_<i>.png`` (the mean IAE ratio per condition and
    controller, as in :func:`fair_tables`)."""
    import matplotlib  # deferred: matplotlib, 93 ms at start-up

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: matplotlib, 317 ms at start-up

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in dict.fromkeys(r.scenario for r in rows):
        mine = [r for r in rows if r.scenario == name]
        conds = list(dict.fromkeys(r.condition for r in mine))
        kinds = list(dict.fromkeys(r.controller for r in mine))
        k = len(kinds)
        styles = {
            kd: dict(
                lw=1.0 + 1.4 * (k - 1 - i) / max(k - 1, 1),
                ls=_DASHES[i % len(_DASHES)],
                zorder=2 + i,
            )
            for i, kd in enumerate(kinds)
        }
        fig, axs = plt.subplots(
            len(conds),
            3,
            figsize=(15, 2.4 * len(conds)),
            squeeze=False,
            gridspec_kw={"width_ratios": (2, 2, 1)},
        )
        for i, c in enumerate(conds):
            for r in (r for r in mine if r.condition == c):
                if r.samples is None:
                    continue
                t, e, u = r.samples
                st = styles[r.controller]
                axs[i, 0].semilogy(t, np.abs(e) + 1e-12, label=LABELS[r.controller], **st)
                axs[i, 1].plot(t, u, **st)
                axs[i, 2].plot(t, u, **st)
            u_max = next((r.u_max for r in mine if r.condition == c), None)
            for ax in axs[i, 1:]:
                ax.set_yscale("symlog", linthresh=1.0)
                if u_max is not None:
                    ax.axhline(u_max, color="0.5", lw=0.6)
                    ax.axhline(-u_max, color="0.5", lw=0.6)
            t0 = mine[0].samples[0][0] if mine[0].samples else 0.0
            axs[i, 2].set_xlim(t0, t0 + zoom)
            axs[i, 0].set_ylim(1e-7, 2.0)
            axs[i, 0].set_ylabel(f"{c}\n$|x_1 - x_d|$", fontsize=8)
            axs[i, 1].set_ylabel("u (symlog)", fontsize=8)
        axs[0, 0].set_title(f"{name}: tracking error")
        axs[0, 1].set_title("control input (grey: $\\pm u_{max}$)")
        axs[0, 2].set_title(f"u, the first {zoom:g} time units")
        axs[-1, 0].set_xlabel("t")
        axs[0, 0].legend(fontsize=7, loc="upper right")
        fig.tight_layout()
        path = out / f"{name}_fair.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    for i, (title, names) in enumerate(groups.items(), start=1):
        sel = [r for r in rows if r.scenario in set(names)]
        if sel:
            paths.append(_summary_figure(sel, title, out / f"fair_iae_{i}.png", plt))
    return paths


def _summary_figure(rows, title, path, plt) -> Path:
    conds = list(dict.fromkeys(r.condition for r in rows))
    kinds = list(dict.fromkeys(r.controller for r in rows))
    base = _base(rows, "iae", conds[0])
    fig, ax = plt.subplots(figsize=(11, 4))
    width = 0.8 / len(kinds)
    for j, kind in enumerate(kinds):
        vals = []
        for c in conds:
            sel = [
                r.metrics["iae"] / base[r.scenario]
                for r in rows
                if r.controller == kind
                and r.condition == c
                and r.status == "ok"
                and base.get(r.scenario)
            ]
            vals.append(float(np.mean(sel)) if sel else np.nan)
        ax.bar(
            np.arange(len(conds)) + (j - (len(kinds) - 1) / 2) * width,
            vals,
            width,
            label=LABELS[kind],
            hatch=("", "//", "..", "xx", "\\\\")[j % 5],
        )
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(conds)), conds, fontsize=8)
    ax.axhline(1.0, color="k", lw=0.6)
    ax.set_ylabel("mean IAE / IAE of the law\nat its gains, clean loop")
    ax.set_title(
        f"{title}: every controller tuned once (clean loop), then under noise and saturation"
    )
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
