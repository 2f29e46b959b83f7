"""The fixed-time study: settling time of phi_1 and kappa_1 against the initial error.

The paper claims (Theorem 1, Lemma 3) that the compensated errors phi_m reach a
residual set within a time bounded independently of the initial conditions. Spec
section 4: the tracking error ``kappa_1 = phi_1 + psi_1`` is not covered, because
``psi_1`` is driven by the filtering error and decays only at about ``l_{1,1}``.

The study runs, on the batch path (one call for every run), the initial
errors ``e0 = x1(0) - xd(0)`` over four decades for

* the paper's fixed-time law, the finite-time law (74) (``l3 = 0``) and an
  asymptotic law (``l2 = l3 = 0``), all with the scenario's ``l_{1,1}``;
* the paper's law with larger ``l_{m,1}`` (1.5, which meets the proof's
  ``l_{m,1} > 1``, and 5),

and compares the settling times of ``phi_1`` with two bounds for the scalar
comparison system ``phi' = -l2 sig^g1(phi) - l3 sig^g2(phi)`` (the step-1 terms
of the law that make it fixed-time, coupling and residual left out):

* Lemma 3 in Polyakov's form, for ``V = phi^2 / 2``:
  ``V' <= -(a V^b3 + b V^b4)`` with ``a = l2 2^((1+g1)/2)``, ``b3 = (1+g1)/2``,
  ``b = l3 2^((1+g2)/2)``, ``b4 = (1+g2)/2``, ``k = 1``, ``o = 1`` (no residual):
  ``T <= 1/(a (1 - b3)) + 1/(b (b4 - 1))``;
* the least upper bound of Aldana-Lopez et al. (2019) for
  ``x' = -(alpha x^p + beta x^q)^k``, ``kp < 1 < kq``:
  ``T = Gamma(m_p) Gamma(m_q) / (alpha^k Gamma(k) (q - p)) (alpha/beta)^m_p``,
  ``m_p = (1 - kp) / (q - p)``, ``m_q = (kq - 1) / (q - p)``, here with
  ``alpha = l2, p = g1, beta = l3, q = g2, k = 1``;

and with the comparison system's own settling time into the band from ``e0``
(with the linear term ``(l_{1,1} + 1/4) phi``), by quadrature.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import re
import sys
import warnings
from pathlib import Path

import numpy as np

from ftcf_fmu.errors import ConditionWarning, FallbackWarning, InputError, SimulationError
from ftcf_fmu.scenario import Scenario, load_scenario

__all__ = [
    "lemma3_bound",
    "aldana_lopez_bound",
    "comparison_settling_time",
    "settling_times",
    "study",
    "run_study",
    "STUDY_ENGINES",
    "STUDY_LAWS",
]

#: name -> (label, changes to the scenario's controller).
STUDY_LAWS = {
    "fixed_time": ("fixed-time (52)", {}),
    "finite_time": ("finite-time (74), l3 = 0", {"l3": 0.0}),
    "asymptotic": ("asymptotic, l2 = l3 = 0", {"l2": 0.0, "l3": 0.0}),
    "fixed_time_l1_1.5": ("fixed-time, l_{m,1} = 1.5", {"l1": 1.5}),
    "fixed_time_l1_5": ("fixed-time, l_{m,1} = 5", {"l1": 5.0}),
}


def lemma3_bound(a: float, b: float, b3: float, b4: float, k: float = 1.0, o: float = 1.0):
    """Lemma 3 (Polyakov's form): ``T <= 1/(a^k o^k (1 - b3 k)) + 1/(b^k o^k (b4 k - 1))``
    for ``V' <= -(a V^b3 + b V^b4)^k + Delta``; needs ``b3 k < 1 < b4 k``, ``0 < o <= 1``."""
    if not (a > 0 and b > 0 and k > 0 and 0 < o <= 1 and b3 * k < 1 < b4 * k):
        raise InputError(
            f"lemma3_bound needs a, b, k > 0, 0 < o <= 1 and b3 k < 1 < b4 k; got a = {a:g}, "
            f"b = {b:g}, b3 = {b3:g}, b4 = {b4:g}, k = {k:g}, o = {o:g}"
        )
    return 1.0 / ((a * o) ** k * (1 - b3 * k)) + 1.0 / ((b * o) ** k * (b4 * k - 1))


def aldana_lopez_bound(alpha: float, beta: float, p: float, q: float, k: float = 1.0):
    """Least upper bound of the settling time of ``x' = -(alpha |x|^p + beta |x|^q)^k sign(x)``
    (Aldana-Lopez, Gomez-Gutierrez, Jimenez-Rodriguez, Sanchez-Torres, Defoort, IJRNC 2019):
    the supremum over ``x(0)`` of ``int_0^x(0) dx / (alpha x^p + beta x^q)^k``."""
    if not (alpha > 0 and beta > 0 and k > 0 and k * p < 1 < k * q):
        raise InputError(
            f"aldana_lopez_bound needs alpha, beta, k > 0 and kp < 1 < kq; got alpha = "
            f"{alpha:g}, beta = {beta:g}, p = {p:g}, q = {q:g}, k = {k:g}"
        )
    mp = (1 - k * p) / (q - p)
    mq = (k * q - 1) / (q - p)
    return (
        math.gamma(mp)
        * math.gamma(mq)
        / (alpha**k * math.gamma(k) * (q - p))
        * (alpha / beta) ** mp
    )


def comparison_settling_time(phi0, band, *, c, l2, l3, gamma1, gamma2) -> float:
    """Time for ``phi' = -c phi - l2 sig^g1(phi) - l3 sig^g2(phi)`` to go from ``|phi0|``
    to ``band`` (0 if it starts inside); ``inf`` if it never gets there (all gains 0)."""
    from scipy.integrate import quad  # deferred: scipy, 317 ms at start-up

    x0 = abs(float(phi0))
    if x0 <= band:
        return 0.0

    def rate(x):
        return c * x + l2 * x**gamma1 + l3 * x**gamma2

    if rate(x0) <= 0:
        return math.inf
    # Substitute x = exp(s): dt = x ds / rate(x), smooth on a log scale.
    val, _ = quad(
        lambda s: math.exp(s) / rate(math.exp(s)), math.log(band), math.log(x0), limit=200
    )
    return float(val)


def _quiet(p, **changes):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        return p.replace(**changes)


#: How :func:`study` integrates: ``"batch"`` (every run in one call of the batch path,
#: classical RK4 at the scenario's step) or ``"monolithic"`` (each run on the oracle,
#: adaptive CVODE, one run after another; a run that diverges is a row).
STUDY_ENGINES = ("batch", "monolithic")


def study(
    sc: Scenario,
    *,
    e0=None,
    laws=tuple(STUDY_LAWS),
    stop_time: float | None = None,
    step: float | None = None,
    bands=None,
    engine: str = "batch",
    progress: bool = False,
) -> list[dict]:
    """Run the study; one row (dict) per (law, e0).

    ``x1(0) = xd(0) + e0``, the other initial states as in ``sc``. Columns: law,
    label, l1, l2, l3, e0, for each band ``settle_phi1_<band>``,
    ``settle_kappa1_<band>`` (``inf``: not settled within the horizon), then
    ``peak_u``, ``peak_psi1``, the comparison system's ``nominal_phi1_<band>``,
    ``status`` (``ok``, or ``diverged at t = ...`` where the state became non-finite)
    and ``method`` (how the run was integrated).

    Parameters
    ----------
    engine : {"batch", "monolithic"}
        ``"batch"``: RK4 at the fixed step ``step``, every run in one call; fast, and
        a run that diverges stops the study (:class:`SimulationError`). Its fixed step
        does not resolve the transients of large initial errors (from ``e0`` about
        1e4 on ex2_case1 at 1 ms the state overflows). ``"monolithic"``: each run on
        the oracle's adaptive integrator, sampled every ``step``; a run that diverges
        is a row with ``status = diverged at t = ...`` and infinite settling times.
    progress : bool
        A progress bar over the runs (monolithic engine).
    """
    if engine not in STUDY_ENGINES:
        raise InputError(f"engine {engine!r} is not one of {', '.join(STUDY_ENGINES)}")
    e0 = np.logspace(-3, 1, 13) if e0 is None else np.asarray(e0, dtype=float)
    if e0.ndim != 1 or e0.size == 0 or not np.all(np.isfinite(e0)):
        raise InputError("e0 must be a non-empty 1-D array of finite initial errors")
    for name in laws:
        if name not in STUDY_LAWS:
            raise InputError(f"law {name!r} is not one of {', '.join(STUDY_LAWS)}")
    if bands is None:
        bands = (sc.band, 0.05)
    bands = tuple(float(b) for b in bands)
    xd0 = sc.reference.scalar(sc.experiment.start_time)[0]
    runs = []  # (law name, its parameters, e0, x0)
    for name in laws:
        p = _quiet(sc.controller, **STUDY_LAWS[name][1])
        for e in e0:
            x0 = np.array(sc.x0, dtype=float)
            x0[0] = xd0 + e
            runs.append((name, p, float(e), x0))
    if engine == "batch":
        measured = _batch_runs(sc, runs, stop_time=stop_time, step=step, bands=bands)
    else:
        measured = _monolithic_runs(
            sc, runs, stop_time=stop_time, step=step, bands=bands, progress=progress
        )
    return [_row(name, p, e, m, bands) for (name, p, e, _), m in zip(runs, measured, strict=True)]


def _row(name: str, p, e: float, m: dict, bands) -> dict:
    """One row of the study's table: the run's law and e0, what was measured (``m``), the
    comparison system's settling times."""
    row = {
        "law": name,
        "label": STUDY_LAWS[name][0],
        "l1": float(p.l1[0]),
        "l2": float(p.l2[0]),
        "l3": float(p.l3[0]),
        "e0": e,
    }
    for j, b in enumerate(bands):
        row[f"settle_phi1_{b:g}"] = float(m["settle_phi1"][j])
        row[f"settle_kappa1_{b:g}"] = float(m["settle_kappa1"][j])
    row["peak_u"] = m["peak_u"]
    row["peak_psi1"] = m["peak_psi1"]
    for b in bands:
        row[f"nominal_phi1_{b:g}"] = comparison_settling_time(
            e, b, c=row["l1"] + 0.25, l2=row["l2"], l3=row["l3"], gamma1=p.gamma1, gamma2=p.gamma2
        )
    row["status"] = m["status"]
    row["method"] = m["method"]
    return row


def _batch_runs(sc, runs, *, stop_time, step, bands) -> list[dict]:
    """Every run in one call of the batch path."""
    from ftcf_fmu.engines.batch import simulate_batch  # deferred: 7 ms at start-up

    r = simulate_batch(
        sc,
        np.array([x0 for *_, x0 in runs]),
        controller=[p for _, p, *_ in runs],
        stop_time=stop_time,
        step=step,
        bands=bands,
        decimate=10,
    )
    h = step if step is not None else sc.experiment.step
    return [
        {
            "settle_phi1": r.settle_phi1[i],
            "settle_kappa1": r.settle_kappa1[i],
            "peak_u": float(np.max(np.abs(r.u[:, i]))),
            "peak_psi1": float(np.max(np.abs(r.psi[:, i, 0]))),
            "status": "ok",
            "method": f"batch: RK4 at h = {h:g} s",
        }
        for i in range(len(runs))
    ]


def settling_times(time: np.ndarray, signal: np.ndarray, bands) -> np.ndarray:
    """From ``time[0]``, the sample after the last one with ``|signal| >= band``, for
    each band (0 if it never is; ``inf`` if the last sample is): the batch path's rule,
    on the samples."""
    out = []
    for b in bands:
        above = np.flatnonzero(~(np.abs(signal) < b))  # a NaN counts as outside
        if above.size == 0:
            out.append(0.0)
        elif above[-1] + 1 >= time.size:
            out.append(math.inf)
        else:
            out.append(float(time[above[-1] + 1] - time[0]))
    return np.array(out)


def _monolithic_runs(sc, runs, *, stop_time, step, bands, progress) -> list[dict]:
    """Each run on the oracle, one after another; a diverged run is a row."""
    from ftcf_fmu.engines.monolithic import simulate_monolithic  # deferred: 5 ms at start-up

    bar = None
    if progress:
        from tqdm import tqdm  # deferred: tqdm, 18 ms at start-up

        bar = tqdm(total=len(runs), desc=f"fixed-time {sc.name}", unit="run")
    out = []
    never = np.full(len(bands), math.inf)
    for _, p, _, x0 in runs:
        run = dataclasses.replace(sc, x0=tuple(float(v) for v in x0), controller=p)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", FallbackWarning)  # recorded in `method`
            try:
                tr = simulate_monolithic(run, stop_time=stop_time, step=step)
            except SimulationError as exc:
                tr, status = exc.partial, _diverged(str(exc))
            else:
                status = "ok"
        fell = []
        for w in caught:
            if issubclass(w.category, FallbackWarning):
                fell.append(str(w.message).rsplit("not CVODE: ", 1)[-1])
            else:  # the others as they came
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        if bar is not None:
            bar.update()
        if tr is None:  # diverged before its first samples: no record to say how it ran
            method = f"RK45 (scipy solve_ivp); {fell[0]}" if fell else "cvode"
            m = {"peak_u": math.inf, "peak_psi1": math.inf, "method": method}
            out.append({"settle_phi1": never, "settle_kappa1": never, "status": status, **m})
            continue
        ok, phi1 = status == "ok", tr.signals.phi[:, 0]
        out.append(
            {
                "settle_phi1": settling_times(tr.time, phi1, bands) if ok else never,
                "settle_kappa1": settling_times(tr.time, tr.error, bands) if ok else never,
                "peak_u": float(np.max(np.abs(tr.u))),
                "peak_psi1": float(np.max(np.abs(tr.signals.psi[:, 0]))),
                "status": status,
                "method": tr.method + (f"; {tr.fallback}" if tr.fallback else ""),
            }
        )
    if bar is not None:
        bar.close()
    return out


def _diverged(message: str) -> str:
    """``diverged at t = ...`` from an engine's message (the time it names), else the
    message itself."""
    m = re.search(r"at t = ([-+0-9.eE]+)", message)
    return f"diverged at t = {m.group(1)} s" if m else message


def bounds_for(sc: Scenario) -> dict:
    """Lemma 3 and Aldana-Lopez bounds for step 1 of the scenario's law."""
    p = sc.controller
    l2, l3, g1, g2 = float(p.l2[0]), float(p.l3[0]), p.gamma1, p.gamma2
    return {
        "lemma3": lemma3_bound(
            l2 * 2 ** ((1 + g1) / 2), l3 * 2 ** ((1 + g2) / 2), (1 + g1) / 2, (1 + g2) / 2
        ),
        "aldana_lopez": aldana_lopez_bound(l2, l3, g1, g2),
    }


def write_table(rows: list[dict], path: Path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for row in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})


_TEXT_COLUMNS = ("law", "label", "status", "method")


def read_table(path: Path) -> list[dict]:
    """The rows of a ``fixed_time.csv`` (raises InputError naming the file if it is not
    one)."""
    try:
        with open(path, newline="") as fh:
            out = []
            for row in csv.DictReader(fh):
                out.append({k: (v if k in _TEXT_COLUMNS else float(v)) for k, v in row.items()})
    except (ValueError, TypeError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(
            f"--table {path}: not a table written by ftcf fixed-time ({exc})"
        ) from None
    need = {"law", "e0"}
    if not out or not need <= set(out[0]) or not any(k.startswith("settle_") for k in out[0]):
        raise InputError(
            f"--table {path}: not a table written by ftcf fixed-time (it needs the columns "
            "law, e0 and settle_*)"
        )
    return out


def figure(rows: list[dict], bounds: dict, path: Path, *, band: float, horizon: float) -> Path:
    """Settling times against e0 (log x): phi_1 (left) and kappa_1 (right), from the table."""
    import matplotlib  # deferred: matplotlib, 90 ms at start-up

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: matplotlib, 309 ms at start-up

    fig, axs = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    names = list(dict.fromkeys(r["law"] for r in rows))
    for name in names:
        sel = [r for r in rows if r["law"] == name]
        e0 = [r["e0"] for r in sel]
        label = sel[0]["label"]
        for ax, key in ((axs[0], "phi1"), (axs[1], "kappa1")):
            y = [min(r[f"settle_{key}_{band:g}"], horizon * 1.05) for r in sel]
            ax.semilogx(e0, y, "o-", ms=3, lw=1, label=_math_label(label))
    ref = [r for r in rows if r["law"] == names[0]]
    axs[0].semilogx(
        [r["e0"] for r in ref],
        [r[f"nominal_phi1_{band:g}"] for r in ref],
        "k:",
        lw=1,
        label="comparison system, fixed-time",
    )
    axs[0].axhline(bounds["lemma3"], color="r", ls="--", lw=1, label="Lemma 3 bound")
    axs[0].axhline(bounds["aldana_lopez"], color="m", ls="-.", lw=1, label="Aldana-Lopez bound")
    for ax in axs:
        ax.set_yscale("symlog", linthresh=0.1)
        ax.set_ylim(bottom=0.0)  # a settling time is never negative
        ax.axhline(horizon, color="grey", lw=0.5)
        ax.set_xlabel("initial error e0 = x1(0) - xd(0)")
        ax.grid(True, which="both", lw=0.3)
    axs[0].set_ylabel(f"settling time into |.| < {band:g} (s)")
    axs[0].set_title(r"$\phi_1$ (compensated error)")
    axs[1].set_title(r"$\kappa_1 = x_1 - x_d$ (tracking error)")
    axs[0].legend(fontsize=7)
    fig.suptitle(
        "Settling time against the initial error (runs at the top: not settled in "
        f"{horizon:g} s, or diverged)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _math_label(label: str) -> str:
    """A study label for a legend: ``l_{m,1}``, ``l3`` and the like as mathtext."""
    for raw, tex in (("l_{m,1}", "$l_{m,1}$"), ("l2 = l3", "$l_2 = l_3$"), ("l3", "$l_3$")):
        label = label.replace(raw, tex)
    return label


def _columns(e0s: list[float]) -> list[float]:
    """The initial errors a report's table shows: every power of ten among them (when
    there are three or more), else five spread over the range."""
    decades = [e for e in e0s if abs(math.log10(e) - round(math.log10(e))) < 1e-9]
    if len(decades) >= 3:
        return decades
    n = len(e0s)
    return [e0s[i] for i in sorted({0, n // 4, n // 2, 3 * n // 4, n - 1})]


def markdown(rows: list[dict], bounds: dict, *, band: float, horizon: float) -> str:
    def fmt(row, key):
        v = row[key]
        if row.get("status", "ok") != "ok":
            return "diverged"
        return f"> {horizon:g}" if math.isinf(v) else f"{v:.6g}"

    laws = list(dict.fromkeys(r["law"] for r in rows))
    pick = _columns(sorted({r["e0"] for r in rows}))
    head = "| law | signal | " + " | ".join(f"e0 = {e:.6g}" for e in pick) + " |"
    lines = [head, "|---|---|" + "---:|" * len(pick)]
    for name in laws:
        sel = {r["e0"]: r for r in rows if r["law"] == name}
        for key in ("phi1", "kappa1"):
            cells = [fmt(sel[e], f"settle_{key}_{band:g}") for e in pick]
            lines.append(f"| {sel[pick[0]]['label']} | {key} | " + " | ".join(cells) + " |")
    ref = {r["e0"]: r for r in rows if r["law"] == laws[0]}
    cells = [f"{ref[e][f'nominal_phi1_{band:g}']:.6g}" for e in pick]
    lines.append("| comparison system (fixed-time) | phi1 | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(
        f'Settling times in seconds into |.| < {band:g} ("diverged": the state became '
        f"non-finite, column `status` of the table). Bounds for step 1 of the paper's law: "
        f"Lemma 3 (Polyakov) {bounds['lemma3']:.6g} s, Aldana-Lopez et al. (least) "
        f"{bounds['aldana_lopez']:.6g} s."
    )
    methods = _methods_line(rows)
    if methods:
        lines += ["", methods]
    return "\n".join(lines) + "\n"


def _methods_line(rows: list[dict]) -> str:
    """How the runs were integrated, one count per method and reason for a fallback (a
    fallback's time is left out here: the column ``method`` gives each run's)."""
    methods: dict[tuple[str, str], int] = {}
    for r in rows:
        if r.get("method"):
            head, _, why = r["method"].partition("; ")
            key = (head, re.sub(r" at t = [^)]*\)", ")", why))
            methods[key] = methods.get(key, 0) + 1
    if not methods:
        return ""
    parts = [
        f"`{m}` ({k} run{'s' * (k != 1)}{f', after {why}' if why else ''})"
        for (m, why), k in methods.items()
    ]
    return "Integrated with (column `method`): " + "; ".join(parts) + "."


def _bands_of(rows: list[dict]) -> list[float]:
    return [float(k.split("_")[-1]) for k in rows[0] if k.startswith("settle_phi1_")]


def report(rows: list[dict], sc: Scenario, out: Path, *, horizon: float) -> str:
    """The markdown tables and one figure per band, made from the study's table."""
    b = bounds_for(sc)
    parts = []
    for band in _bands_of(rows):
        parts.append(f"## Band {band:g}\n\n" + markdown(rows, b, band=band, horizon=horizon))
        figure(rows, b, out / f"fixed_time_{band:g}.png", band=band, horizon=horizon)
    md = "\n".join(parts)
    (out / "fixed_time.md").write_text(
        f"# Fixed-time study on {sc.name} (horizon {horizon:g} s)\n\n{md}"
    )
    return md


def run_study(
    scenario=None,
    out="out/fixed-time",
    *,
    points: int = 13,
    e0_max: float = 10.0,
    engine: str = "batch",
    laws=tuple(STUDY_LAWS),
    stop_time=None,
    table=None,
) -> Path:
    """``ftcf fixed-time``: run :func:`study` over ``points`` initial errors log-spaced
    from 1e-3 to ``e0_max`` (or read ``table``, a CSV it wrote), write
    ``fixed_time.csv``, ``fixed_time.md`` and ``fixed_time_<band>.png``."""
    from ftcf_fmu.fmu.build import SCENARIO_DIR  # deferred: 10 ms at start-up

    if isinstance(points, bool) or not isinstance(points, int) or points < 2:
        raise InputError(f"--points {points!r} must be an integer >= 2")
    if not (isinstance(e0_max, int | float) and math.isfinite(e0_max) and e0_max > 1e-3):
        raise InputError(f"--e0-max {e0_max!r} must be a number greater than 0.001")
    if engine not in STUDY_ENGINES:
        raise InputError(f"--engine {engine!r} is not one of {', '.join(STUDY_ENGINES)}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        sc = load_scenario(scenario or SCENARIO_DIR / "ex2_case1.toml")
    t0 = sc.experiment.start_time
    if stop_time is not None and not (math.isfinite(stop_time) and stop_time > t0):
        raise InputError(f"--stop-time {stop_time!r} must be a number greater than {t0:g}")
    horizon = (stop_time or sc.experiment.stop_time) - t0
    if table is not None:
        if not Path(table).is_file():
            raise InputError(f"--table {table}: no such file")
        rows = read_table(Path(table))
        if "horizon" in rows[0]:  # the table's own horizon
            if stop_time is not None and abs(stop_time - t0 - rows[0]["horizon"]) > 1e-9:
                raise InputError(
                    f"--stop-time {stop_time:g} disagrees with the horizon "
                    f"{rows[0]['horizon']:g} s that {table} was made with (leave it out)"
                )
            horizon = rows[0]["horizon"]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    wrote = []
    if table is None:
        e0 = np.logspace(-3, math.log10(e0_max), points)
        rows = study(
            sc, e0=e0, laws=laws, stop_time=stop_time, engine=engine, progress=sys.stderr.isatty()
        )
    if table is None or "horizon" not in rows[0]:  # a table made before it stored one
        for r in rows:
            r["horizon"] = horizon
        write_table(rows, out / "fixed_time.csv")
        wrote.append(str(out / "fixed_time.csv"))
    md = report(rows, sc, out, horizon=horizon)
    print(md)
    print(f"wrote {', '.join([*wrote, str(out / 'fixed_time.md')])} and the figures")
    return out
