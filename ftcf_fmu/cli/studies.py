"""``ftcf compare``, ``tune``, ``fair-compare`` and ``fair-tune``."""

from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path

from ftcf_fmu.cli.common import EXIT_RUN_FAILED, _load_quiet
from ftcf_fmu.errors import (
    ParameterError,
)


def _compare(args) -> int:
    from ftcf_fmu.studies.compare import (
        DEFAULT_CONTROLLERS,
        compare,
        comparison_figures,
        metrics_table,
    )

    sc = _load_quiet(args.scenario, args)
    names = args.controllers or list(DEFAULT_CONTROLLERS)
    if not args.controllers and sc.n != 2:
        names = [c for c in names if c not in ("pid", "adrc")]
        print(
            f"ftcf: note: {sc.name} has n = {sc.n}: the PID and ADRC baselines are for "
            "n = 2, comparing the law's variants only",
            file=sys.stderr,
        )
    out = Path(args.out)
    log = lambda m: print(f"ftcf: {m}", file=sys.stderr)  # noqa: E731
    results = compare(sc, names, engine=args.engine, log=log)
    out.mkdir(parents=True, exist_ok=True)  # only once there is something to write
    table = metrics_table(results, band=sc.band)
    md = out / f"{sc.name}_compare.md"
    md.write_text(f"# {sc.name}: comparison ({args.engine} engine)\n\n{table}")
    csv = out / f"{sc.name}_compare.csv"
    keys = list(results[0].metrics)
    lines = ["controller," + ",".join(keys)]
    lines += [r.name + "," + ",".join(f"{r.metrics[k]:.10g}" for k in keys) for r in results]
    csv.write_text("\n".join(lines) + "\n")
    figs = comparison_figures(results, out, sc.name, band=sc.band, after=sc.after)
    print(table)
    print(f"wrote {md}, {csv} and " + ", ".join(str(f) for f in figs))
    return 0


def _tune(args) -> int:
    from tqdm import tqdm

    from ftcf_fmu.studies.compare import tune_baseline, tune_runs, write_tuning

    sc = _load_quiet(args.scenario, args)
    results = []
    for kind in args.controllers:
        # disable=None: a bar on a terminal only, never in a log or a pipe
        with tqdm(
            total=tune_runs(), desc=f"tune {kind}", unit="run", leave=False, disable=None
        ) as bar:

            def progress(done, total, bar=bar):
                bar.update(done - bar.n)

            results.append(tune_baseline(sc, kind, progress=progress))
    if args.write:
        write_tuning(args.scenario, results)
        for r in results:
            print(
                f"{args.scenario}: [baselines.{r.kind}] written (bandwidth {r.bandwidth:.6g} "
                f"rad/s, peak |u| {r.peak_u:.4g}, {r.evaluations} runs)"
            )
        return 0
    for r in results:
        print(r.toml())
    print(f"# paste into {args.scenario}, or run again with --write")
    return 0


def _fair_compare(args) -> int:
    from ftcf_fmu.studies.fairness import (
        fair_compare,
        fair_figures,
        fair_tables,
        load_tunings,
        write_csv,
    )

    tunings = load_tunings(args.tuning)
    scenarios = [_load_quiet(s) for s in args.scenarios]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = fair_compare(scenarios, tunings, stop_time=args.stop_time)
    groups: dict[str, list[str]] = {}
    for sc in scenarios:
        groups.setdefault(f"n = {sc.n}", []).append(sc.name)
    groups = {f"{k} ({', '.join(v)})": v for k, v in groups.items()}
    write_csv(rows, out / "fair_compare.csv")
    (out / "fair_compare.md").write_text(
        "# Every controller tuned by one method, under noise and saturation\n\n"
        f"`ftcf fair-compare` on {', '.join(sc.name for sc in scenarios)} with "
        f"{', '.join(str(p) for p in args.tuning)} (docs/comparison.md).\n\n"
        + fair_tables(rows, groups)
    )
    fair_figures(rows, out, groups)
    bad = sum(r.status != "ok" for r in rows)
    print(
        f"{len(rows)} runs, {bad} diverged; wrote {out / 'fair_compare.md'}, "
        f"{out / 'fair_compare.csv'} and the figures"
    )
    return EXIT_RUN_FAILED if bad else 0


def _fair_tune_options(args) -> tuple[list, int, int]:
    """fair-tune's checked options: ``(scenarios, workers, jobs)``; a ParameterError names
    the option and what it allows."""
    from ftcf_fmu.studies.tuning import SEARCH

    for name in args.controllers:
        if name not in SEARCH:
            raise ParameterError(f"controller {name!r} is not one of {', '.join(SEARCH)}")
    for key in ("maxiter", "popsize"):
        if getattr(args, key) < 1:
            raise ParameterError(f"--{key} {getattr(args, key)} must be an integer >= 1")
    # the controllers are tuned side by side, one process each (the results do not
    # depend on how many: tests/test_tuning.py)
    workers = os.cpu_count() or 1
    if args.write and len(args.scenarios) != 1:
        raise ParameterError(f"--write takes one SCENARIO, got {len(args.scenarios)}")
    scenarios = [_load_quiet(s) for s in args.scenarios]
    fmu_plant = any(sc.plant_fmu is not None for sc in scenarios)
    jobs = args.workers if args.workers is not None else (workers if fmu_plant else 1)
    if jobs < 1:
        raise ParameterError(f"--workers {jobs} must be an integer >= 1")
    if fmu_plant:
        workers = 1  # a user's plant FMU stays in this process (its binary's one interpreter)
    return scenarios, workers, jobs


def _fair_tune_evaluator(args, jobs: int):
    """Where fair-tune's runs go: a Dask scheduler, a process pool, or None (here)."""
    if args.scheduler:
        from ftcf_fmu.studies.tuning import dask_map

        return dask_map(args.scheduler)
    if jobs > 1:
        from ftcf_fmu.studies.tuning import process_map

        return process_map(jobs)
    return None


def _say_resume(args, out: Path) -> None:
    """``--resume``: which generation and file each controller's search goes on from (a
    checkpoint that is not whole is refused when its search starts, naming it)."""
    from ftcf_fmu.studies.tuning import read_checkpoint

    for kind in args.controllers:
        cp = out / f"checkpoint_{kind}.json"
        state = read_checkpoint(cp)
        if state is None:
            line = f"no checkpoint {cp}: its search starts at generation 1"
        else:
            line = (
                f"resuming after generation {state['generation']} of {args.maxiter} from "
                f"{cp} ({state['runs']} runs so far)"
            )
        print(f"ftcf: fair-tune {kind}: {line}", file=sys.stderr, flush=True)


def _fair_tune(args) -> int:
    from ftcf_fmu.studies.tuning import fair_tune_files, reference_figures
    from ftcf_fmu.trajectory import Trajectory

    scenarios, workers, jobs = _fair_tune_options(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ref = reference_figures(scenarios, stop_time=args.stop_time)
    for s, f in ref.items():
        if f.get("diverged"):
            print(
                f"ftcf: warning: fair-tune: the scenario's own gains diverge on {s}: the "
                "cost is normalised by the IAE of xd itself, without a |u| budget",
                file=sys.stderr,
            )
    if args.resume:
        _say_resume(args, out)
    evaluate = _fair_tune_evaluator(args, jobs)
    results = {}
    lines = [
        "| controller | tuned gains | cost (mean IAE / paper law's) | within budget | at a "
        "bound of the box |",
        "|---|---|---:|---|---|",
    ]
    try:
        tuned = fair_tune_files(
            args.controllers,
            [sc.path for sc in scenarios],
            workers=workers,
            seed=args.seed,
            maxiter=args.maxiter,
            popsize=args.popsize,
            stop_time=args.stop_time,
            reference=ref,
            evaluate=evaluate,
            progress=_tune_progress(args.maxiter),
            checkpoints=lambda kind: out / f"checkpoint_{kind}.json",
            resume=args.resume,
        )
        for name, r in tuned:
            results[name] = dataclasses.asdict(r)
            gains = ", ".join(f"{k} = {v:.4g}" for k, v in r.values.items())
            lines.append(
                f"| {name} | {gains} | {r.cost:.4g} | "
                f"{'yes' if r.within_budget else 'no'} | "
                f"{', '.join(r.at_bound) or 'none'} |"
            )
            print(lines[-1], flush=True)
            _tuned_against_start(args, name, r, ref)
            Trajectory.write_json(out / "fair_tuning.json", results)  # what is done so far
    finally:
        if evaluate is not None:
            evaluate.close()
    Trajectory.write_json(out / "fair_tuning.json", results)
    (out / "fair_tuning.md").write_text(
        f"# Every controller tuned by one method\n\n`ftcf fair-tune` on "
        f"{', '.join(sc.name for sc in scenarios)}, seed {args.seed}, {args.maxiter} "
        f"generations, population {args.popsize} per gain (docs/comparison.md).\n\n"
        + "\n".join(lines)
        + "\n"
    )
    print(f"wrote {out / 'fair_tuning.md'} and {out / 'fair_tuning.json'}")
    return 0


def _tune_progress(maxiter: int):
    """fair-tune's progress: a bar per controller on a terminal, else one line per
    generation (a log, a CI job)."""
    import time

    start = time.monotonic()
    bars: dict = {}

    def progress(kind, generation, total, best, runs):
        took = time.monotonic() - start
        if sys.stderr.isatty():
            from tqdm import tqdm

            bar = bars.get(kind)
            if bar is None:
                bar = bars[kind] = tqdm(
                    total=total, desc=f"fair-tune {kind}", unit="gen", file=sys.stderr
                )
            bar.set_postfix(best=f"{best:.4g}", runs=runs)
            bar.update(generation - bar.n)
            if generation >= total:
                bar.close()
            return
        print(
            f"ftcf: fair-tune {kind}: generation {generation}/{total}, best cost {best:.4g} "
            f"(1 = the scenario's own gains), {runs} runs, {took:.0f} s",
            file=sys.stderr,
            flush=True,
        )

    return progress


def _tuned_against_start(args, kind: str, r, ref) -> None:
    """Say plainly when the tuned gains are worse than the scenario's own (cost 1 by
    construction where they do not diverge); ``--write`` writes only better ones."""
    from ftcf_fmu.studies.tuning import write_gains

    start_diverged = any(f.get("diverged") for f in ref.values())
    worse = r.cost > 1.0 and not start_diverged
    if worse:
        print(
            f"ftcf: warning: fair-tune {kind}: the tuned gains cost {r.cost:.4g}, worse than "
            "the scenario's own gains (1 by construction): more generations or a larger "
            "population (--maxiter, --popsize) may find better ones"
            + ("; SCENARIO is left as it is" if args.write else ""),
            file=sys.stderr,
        )
        return
    if args.write:
        write_gains(args.scenarios[0], kind, r.values)
        print(f"wrote the tuned {kind} gains into {args.scenarios[0]}")
