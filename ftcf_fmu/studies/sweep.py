"""Sweeps: a grid or a random sample over scenario values, run on Dask.

A sweep file (TOML, format in ``docs/sweeps.md``)::

    name = "ex2_x0"
    scenario = "../ex2_case1.toml"      # relative to the sweep file
    engine = "cosim"                    # cosim | sampled | monolithic
    controller = "paper"                # a name of ftcf_fmu.studies.compare.CONTROLLERS
    stop_time = 10.0                    # optional: shorter than the scenario's
    samples = 0                         # random draws per grid point (with [random])
    seed = 1

    [grid]                              # key path -> list of values (cartesian product)
    "plant.x0[1]" = [0.1, 1.0, 10.0]
    "controller.l3" = [0.0, 4.0]

    [random]                            # key path -> {low, high, log = false}
    "disturbance.amplitude[2]" = { low = 0.0, high = 0.5 }

Key paths address the scenario file's tables (``plant.x0[1]``: the first entry,
1-based); every changed scenario is validated as a scenario file is, so a bad
value names the run and the key. The runs go to a Dask cluster: a
``LocalCluster`` with one single-threaded worker process per core by default, or
an existing scheduler (``--scheduler tcp://host:8786``). Each run returns one row:
the swept values, the metrics of :func:`ftcf_fmu.metrics.tracking_metrics` with
``max_abs_error_final_window`` over the window of
:func:`ftcf_fmu.studies.compare.final_window` (its start in ``final_window_start``), the
settling times into the band of ``phi_1`` and ``kappa_1`` (``settle_phi1``, the law's
controllers only; ``settle_kappa1``), ``within_band`` (the final window's max error
below the band), the wall time, and ``status`` (``ok``: the run reached its stop
time, whatever its numbers; else the error message: a failed run does not stop the
sweep). The rows are written to ``results.csv``, with a figure per metric.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import itertools
import json
import math
import os
import re
import sys
import time
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ftcf_fmu import metrics
from ftcf_fmu.errors import ConditionWarning, FtcfError, ParameterError, ScenarioError
from ftcf_fmu.studies.journal import open_journal, read_journal, sweep_identity

__all__ = ["Sweep", "load_sweep", "expand", "run_one", "run_sweep", "run_sweep_file"]

ENGINES = ("cosim", "sampled", "monolithic")
_KEY = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*)(?:\[(\d+)\])?$")


@dataclass(frozen=True)
class Sweep:
    name: str
    path: Path
    scenario_path: Path
    scenario_data: dict
    engine: str = "cosim"
    controller: str = "paper"
    stop_time: float | None = None
    grid: dict = field(default_factory=dict)
    random: dict = field(default_factory=dict)
    samples: int = 0
    seed: int = 1
    #: Plant order of the scenario (from its first run, validated when the file is read).
    n: int = 2


def _err(where, key, msg) -> ScenarioError:
    return ScenarioError(f"{where}: {key}: {msg}" if key else f"{where}: {msg}")


def _check_key(where: str, key: str) -> None:
    if not _KEY.match(key):
        raise _err(where, key, "is not a key path like 'plant.x0[1]' or 'controller.l3'")


def load_sweep(path) -> Sweep:
    """Read and validate a sweep file (the scenario itself is validated too).

    Raises
    ------
    ScenarioError
        Missing file, bad TOML, unknown key, bad value, or a key path that the
        scenario rejects.
    """
    from ftcf_fmu.scenario import scenario_path  # deferred: 5 ms at start-up
    from ftcf_fmu.studies.compare import CONTROLLERS  # deferred: 27 ms at start-up

    p = scenario_path(path, sweep=True)
    where = str(p)
    if not p.is_file():
        raise ScenarioError(f"{where}: no such sweep file")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{where}: not valid TOML: {exc}") from None
    allowed = {
        "name",
        "scenario",
        "engine",
        "controller",
        "stop_time",
        "grid",
        "random",
        "samples",
        "seed",
        "description",
    }
    for k in data:
        if k not in allowed:
            raise _err(where, k, f"unknown key (allowed: {', '.join(sorted(allowed))})")
    if not isinstance(data.get("scenario"), str):
        raise _err(where, "scenario", "is required (a path to a scenario file)")
    sc_path = (p.parent / data["scenario"]).resolve()
    if not sc_path.is_file():
        raise _err(where, "scenario", f"no such scenario file {sc_path}")
    try:
        sc_data = tomllib.loads(sc_path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{sc_path}: not valid TOML: {exc}") from None
    engine = data.get("engine", "cosim")
    if engine not in ENGINES:
        raise _err(where, "engine", f"{engine!r} is not one of {ENGINES}")
    controller = data.get("controller", "paper")
    if controller not in CONTROLLERS:
        raise _err(where, "controller", f"{controller!r} is not one of {', '.join(CONTROLLERS)}")
    if engine == "monolithic" and controller in ("pid", "adrc"):
        raise _err(where, "engine", "the baselines are discrete: use cosim or sampled")
    stop = data.get("stop_time")
    if stop is not None and (isinstance(stop, bool) or not isinstance(stop, (int, float))):
        raise _err(where, "stop_time", f"expected a number, got {stop!r}")
    grid = data.get("grid", {})
    rand = data.get("random", {})
    if not isinstance(grid, dict) or not isinstance(rand, dict):
        raise _err(where, None, "[grid] and [random] must be tables")
    samples = _check_tables(where, grid, rand, data.get("samples", 0))
    sw = Sweep(
        name=str(data.get("name", p.stem)),
        path=p,
        scenario_path=sc_path,
        scenario_data=sc_data,
        engine=engine,
        controller=controller,
        stop_time=None if stop is None else float(stop),
        grid=grid,
        random=rand,
        samples=samples,
        seed=int(data.get("seed", 1)),
    )
    sc0 = _first_run(sw, where, sc_data, sc_path)
    _check_stop_time(sw, where, sc0.experiment)
    return dataclasses.replace(sw, n=sc0.n)


def _check_tables(where: str, grid: dict, rand: dict, samples) -> int:
    """``[grid]``, ``[random]`` and ``samples`` of a sweep file; the number of samples."""
    for key, vals in grid.items():
        _check_key(where, key)
        if not isinstance(vals, list) or not vals:
            raise _err(where, f"grid.{key}", "expected a non-empty list of values")
    for key, spec in rand.items():
        _check_key(where, key)
        if (
            not isinstance(spec, dict)
            or not {"low", "high"} <= set(spec)
            or set(spec) - {"low", "high", "log"}
        ):
            raise _err(where, f"random.{key}", "expected { low = ..., high = ..., log = false }")
        lo, hi = spec["low"], spec["high"]
        if not (isinstance(lo, (int, float)) and isinstance(hi, (int, float)) and hi > lo):
            raise _err(where, f"random.{key}", f"needs low < high, got {lo!r}, {hi!r}")
        if spec.get("log") and lo <= 0:
            raise _err(where, f"random.{key}", "log sampling needs low > 0")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 0:
        raise _err(where, "samples", f"expected an integer >= 0, got {samples!r}")
    if rand and samples == 0:
        raise _err(where, "samples", "must be >= 1 when [random] is given")
    if not grid and not rand:
        raise _err(where, None, "needs a [grid] or a [random] table")
    return samples


def _first_run(sw: Sweep, where: str, sc_data: dict, sc_path: Path):
    """The sweep's first run as a scenario: every key path must give a valid one."""
    from ftcf_fmu.scenario import scenario_from_dict  # deferred: 5 ms at start-up

    first = expand(sw)[0]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConditionWarning)
            sc0 = scenario_from_dict(
                apply_changes(sc_data, first), where=f"{where} (run 0)", name=sw.name, path=sc_path
            )
    except ScenarioError as exc:
        msg = str(exc)
        raise ScenarioError(msg if msg.startswith(where) else f"{where}: {msg}") from None
    except ParameterError as exc:
        raise ScenarioError(f"{where} (run 0): {exc}") from None
    return sc0


def _check_stop_time(sw: Sweep, where: str, exp) -> None:
    """The sweep's ``stop_time``: after the start, within the scenario's run, a whole
    number of its steps (checked here, not found when every run fails)."""
    if sw.stop_time is not None:
        k = (sw.stop_time - exp.start_time) / exp.step
        if not sw.stop_time > exp.start_time or not math.isfinite(k):
            raise _err(
                where,
                "stop_time",
                f"{sw.stop_time:g} must be greater than the "
                f"scenario's start_time = {exp.start_time:g}",
            )
        if sw.stop_time > exp.stop_time:
            raise _err(
                where,
                "stop_time",
                f"{sw.stop_time:g} is past the scenario's stop_time "
                f"= {exp.stop_time:g} (a sweep can only shorten the runs)",
            )
        if k < 1 - 1e-9 or abs(k - round(k)) > 1e-6 * max(1.0, k):
            raise _err(
                where,
                "stop_time",
                f"{sw.stop_time:g} is not a whole number (>= 1) of "
                f"the scenario's steps {exp.step:g} after {exp.start_time:g}",
            )


def expand(sw: Sweep) -> list[dict]:
    """Every run's changes: the grid's cartesian product, times ``samples`` random draws."""
    keys = list(sw.grid)
    points = (
        [
            dict(zip(keys, combo, strict=True))
            for combo in itertools.product(*(sw.grid[k] for k in keys))
        ]
        if keys
        else [{}]
    )
    if not sw.random:
        return points
    rng = np.random.default_rng(sw.seed)
    out = []
    for pt in points:
        for _ in range(sw.samples):
            run = dict(pt)
            for key, spec in sw.random.items():
                lo, hi = float(spec["low"]), float(spec["high"])
                if spec.get("log"):
                    run[key] = float(np.exp(rng.uniform(math.log(lo), math.log(hi))))
                else:
                    run[key] = float(rng.uniform(lo, hi))
            out.append(run)
    return out


def apply_changes(data: dict, changes: dict) -> dict:
    """A deep copy of the scenario's TOML data with the key paths set."""
    d = copy.deepcopy(data)
    for key, value in changes.items():
        path, index = _KEY.match(key).groups()
        parts = path.split(".")
        node = d
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ScenarioError(f"{key}: {part} is not a table")
        last = parts[-1]
        if index is None:
            node[last] = value
            continue
        i = int(index) - 1
        cur = node.get(last)
        if cur is None:
            raise ScenarioError(f"{key}: the scenario has no {path} to index")
        if not isinstance(cur, list):
            size = len(d.get("plant", {}).get("x0", [cur]))
            cur = [cur] * size
        if not 0 <= i < len(cur):
            raise ScenarioError(f"{key}: index {i + 1} is outside 1..{len(cur)}")
        cur = list(cur)
        cur[i] = value
        node[last] = cur
    return d


def run_one(
    sc_data: dict,
    where: str,
    changes: dict,
    engine: str,
    controller: str,
    stop_time,
    fmus,
    *,
    scenario_path=None,
) -> dict:
    """One run of a sweep (a Dask task): the row of the results table. Never raises:
    a failure is the row's ``status``. ``scenario_path``: the scenario file, against
    which a relative ``plant.fmu`` resolves."""
    from ftcf_fmu.scenario import scenario_from_dict  # deferred: 5 ms at start-up
    from ftcf_fmu.studies.compare import (  # deferred: 27 ms at start-up
        controller_for,
        final_window,
        sampled_controller,
        window_metrics,
    )

    row = {k: v for k, v in changes.items()}
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConditionWarning)
            sc = scenario_from_dict(
                apply_changes(sc_data, changes), where=where, path=scenario_path
            )
            params = controller_for(sc, controller, tune=False)
        if engine == "cosim":
            from ftcf_fmu.engines.cosim import simulate_cosim  # deferred: 15 ms at start-up

            tr = simulate_cosim(
                sc,
                stop_time=stop_time,
                fmus=Path(fmus),
                controller=params,
                log=lambda m: None,
                progress=False,
            )
        elif engine == "sampled":
            from ftcf_fmu.engines.sampled import simulate_sampled  # deferred: 21 ms at start-up

            tr = simulate_sampled(
                sc, controller=sampled_controller(params, sc.n), stop_time=stop_time
            )
        else:
            from ftcf_fmu.engines.monolithic import (
                simulate_monolithic,  # deferred: 12 ms at start-up
            )

            tr = simulate_monolithic(
                dataclasses.replace(sc, controller=params), stop_time=stop_time
            )
        band, _ = final_window(sc, tr.time[-1])
        m = window_metrics(sc, tr)
        del m["settling_time"]  # it is settle_kappa1 below
        row.update(m)
        row["within_band"] = bool(m["max_abs_error_final_window"] < band)
        phi1 = tr.signals.phi[:, 0]
        row["settle_phi1"] = (
            metrics.settling_time(tr.time, phi1, band) if np.all(np.isfinite(phi1)) else math.nan
        )  # the baselines have no phi
        row["settle_kappa1"] = metrics.settling_time(tr.time, tr.error, band)
        row["status"] = "ok"
    except (FtcfError, ValueError, ArithmeticError) as exc:
        row["status"] = f"error: {exc}"
    row["wall_time"] = time.perf_counter() - t0
    return row


def _client(scheduler: str | None, workers: int | None):
    from dask.distributed import Client, LocalCluster  # deferred: dask, 248 ms at start-up

    if scheduler:
        return Client(scheduler), None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=40,
    )
    return Client(cluster), cluster


def _sweep_fmus(sw: Sweep) -> str | None:
    """The FMU folder of a co-simulation sweep, its FMUs built where missing (a plant from
    equations: its own, on demand); None for the in-process engines."""
    if sw.engine != "cosim":
        return None
    from ftcf_fmu.fmu.build import ensure_fmus, ensure_plant_fmus  # deferred: 16 ms at start-up
    from ftcf_fmu.scenario import scenario_from_dict  # deferred: 5 ms at start-up

    fmus = str(ensure_fmus((sw.n,)))
    if "equations" in sw.scenario_data.get("plant", {}):
        where, path = str(sw.scenario_path), sw.scenario_path
        ensure_plant_fmus(scenario_from_dict(sw.scenario_data, where=where, path=path), fmus)
    return fmus


def run_sweep(
    sw: Sweep,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    journal: Path | None = None,
    resume: bool = False,
) -> tuple[list[dict], float]:
    """Run every point of ``sw`` on Dask; returns the rows (in run order) and the wall time.

    ``journal``: every finished run's row is appended there as it comes (one JSON line,
    flushed), after a first line naming the sweep; with ``resume`` the runs it holds are
    not run again (:func:`read_journal`), so a sweep stopped at any point and resumed
    gives the rows of the uninterrupted one (each run is a function of its point only).
    """
    from dask.distributed import as_completed  # deferred: dask, 253 ms at start-up
    from tqdm import tqdm  # deferred: tqdm, 21 ms at start-up

    if workers is not None and (isinstance(workers, bool) or workers < 1):
        raise ScenarioError(f"--workers {workers!r} must be an integer >= 1")
    runs = expand(sw)
    ident = sweep_identity(sw) if journal is not None else {}
    done = read_journal(journal, ident) if journal is not None and resume else {}
    fmus = _sweep_fmus(sw)
    rows: list = [None] * len(runs)
    for i, row in done.items():
        rows[i] = row
    log = None if journal is None else open_journal(journal, ident, done)
    client, cluster = _client(scheduler, workers)
    try:
        t0 = time.perf_counter()
        futures = [
            client.submit(
                run_one,
                sw.scenario_data,
                f"{sw.path} (run {i})",
                ch,
                sw.engine,
                sw.controller,
                sw.stop_time,
                fmus,
                scenario_path=sw.scenario_path,
                key=f"{sw.name}-run-{i}",
                pure=False,
            )
            for i, ch in enumerate(runs)
            if i not in done
        ]
        index = {f.key: int(f.key.rsplit("-", 1)[1]) for f in futures}
        # a bar on a terminal only (disable=None), never in a log or a pipe
        off = None if progress else True
        bar = tqdm(total=len(runs), initial=len(done), desc=sw.name, unit="run", disable=off)
        for fut in as_completed(futures):
            # A run on a worker that dies is re-run by the scheduler on another (up to
            # its allowed-failures); one it gives up on, or any other failure to get a
            # result, is a row with the error: nothing is dropped.
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - any failure becomes the row's status
                row = {**runs[index[fut.key]], "status": f"error: {type(exc).__name__}: {exc}"}
            rows[index[fut.key]] = {"run": index[fut.key], **row}
            if log is not None:
                log.write(json.dumps(rows[index[fut.key]]) + "\n")
                log.flush()
            bar.update(1)
        bar.close()
        wall = time.perf_counter() - t0
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
        if log is not None:
            log.close()
    return rows, wall


def write_results(rows: list[dict], path: Path) -> Path:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.8g}" if isinstance(v, float) else v) for k, v in r.items()})
    return path


def read_results(path: Path) -> list[dict]:
    """Rows of a ``results.csv`` written by :func:`write_results` (numbers as floats)."""

    def num(v: str):
        try:
            return float(v)
        except ValueError:
            return v

    try:
        with open(path, newline="") as fh:
            rows = [{k: num(v) for k, v in r.items()} for r in csv.DictReader(fh)]
        for r in rows:
            r["run"] = int(r["run"])
    except (KeyError, ValueError, TypeError, UnicodeDecodeError, csv.Error):
        rows = []
    if not rows or "status" not in rows[0]:
        raise ScenarioError(
            f"--table {path}: not a results.csv written by ftcf sweep (it needs the columns "
            "run and status, and one row per run)"
        )
    return rows


def figures(rows: list[dict], sw: Sweep, out: Path) -> list[Path]:
    """One figure per metric against the first swept key (log x if it spans two decades),
    one line per combination of the other grid keys."""
    import matplotlib  # deferred: matplotlib, 100 ms at start-up

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: matplotlib, 313 ms at start-up

    keys = list(sw.grid) + list(sw.random)
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok or not keys:
        return []
    xk = keys[0]
    others = [k for k in sw.grid if k != xk]  # one line per combination of the other grid keys

    def label(r):
        return ", ".join(
            f"{k} = {r[k]:g}" if isinstance(r[k], float) else f"{k} = {r[k]}" for k in others
        )

    xs = np.array([float(r[xk]) for r in ok])
    logx = xs.min() > 0 and xs.max() / xs.min() >= 100
    paths = []
    for metric in ("settle_phi1", "settle_kappa1", "iae", "peak_u", "max_abs_error_final_window"):
        fig, ax = plt.subplots(figsize=(7, 4))
        groups = list(dict.fromkeys(label(r) for r in ok))
        for g in groups:
            sel = sorted((r for r in ok if label(r) == g), key=lambda r: r[xk])
            x = [float(r[xk]) for r in sel]
            y = [float(r[metric]) for r in sel]
            style = "o-" if not sw.random else "o"
            ax.plot(x, y, style, ms=3, lw=1, label=g or None)
        if logx:
            ax.set_xscale("log")
        ax.set(
            xlabel=xk, ylabel=metric, title=f"{sw.name}: {metric} ({sw.controller}, {sw.engine})"
        )
        if others:
            ax.legend(fontsize=6, ncol=2)
        ax.grid(True, which="both", lw=0.3)
        fig.tight_layout()
        p = out / f"{metric}.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        paths.append(p)
    return paths


def run_sweep_file(
    path, *, out=None, scheduler=None, workers=None, table=None, resume: bool = False
) -> int:
    """``ftcf sweep``: run, write ``results.csv`` and the figures; returns the exit code
    (1 if any run failed). With ``table`` (a results.csv of this sweep) only the
    figures are made again, from it. Every finished run goes into ``OUT/runs.jsonl`` as
    it comes; ``resume`` runs only those it does not hold (:func:`run_sweep`)."""
    sw = load_sweep(path)
    out = Path(out) if out else Path("out") / "sweep" / sw.name
    out.mkdir(parents=True, exist_ok=True)
    if table is not None:
        if not Path(table).is_file():
            raise ScenarioError(f"--table {table}: no such file")
        figs = figures(read_results(Path(table)), sw, out)
        print(f"{sw.name}: wrote {len(figs)} figures from {table} into {out}")
        return 0
    journal = out / "runs.jsonl"
    if resume:
        had = len(read_journal(journal, sweep_identity(sw)))
        print(f"ftcf: sweep {sw.name}: resuming from {journal} ({had} runs done)", file=sys.stderr)
    rows, wall = run_sweep(sw, scheduler=scheduler, workers=workers, journal=journal, resume=resume)
    csv_path = write_results(rows, out / "results.csv")
    figs = figures(rows, sw, out)
    bad = [r for r in rows if r.get("status") != "ok"]
    print(
        f"{sw.name}: {len(rows)} runs ({len(bad)} failed) in {wall:.1f} s on "
        f"{'scheduler ' + scheduler if scheduler else f'{workers or os.cpu_count()} local workers'}"
        f"; wrote {csv_path}" + (f" and {len(figs)} figures" if figs else "")
    )
    for r in bad[:5]:
        print(f"ftcf: run {r['run']}: {r['status']}")
    return 1 if bad else 0
