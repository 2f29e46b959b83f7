"""``ftcf compare``, ``tune``, ``fair-compare`` and ``fair-tune``."""

from __future__ import annotations

import sys
from pathlib import Path

from ftcf_fmu.cli.common import EXIT_RUN_FAILED, _load_quiet


def _compare(args) -> int:
    from ftcf_fmu.studies.compare import (  # deferred: 44 ms at start-up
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
    from tqdm import tqdm  # deferred: tqdm, 28 ms at start-up

    from ftcf_fmu.studies.compare import (  # deferred: 44 ms at start-up
        tune_baseline,
        tune_runs,
        write_tuning,
    )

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
    from ftcf_fmu.studies.fairness import (  # deferred: 43 ms at start-up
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
