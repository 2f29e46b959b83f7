"""The sub-commands that call one function of the layers below: export-ssp, container,
cross-check, fixed-time, output-feedback, sweep and reproduce."""

from __future__ import annotations

import sys
from pathlib import Path

from ftcf_fmu.cli.common import EXIT_RUN_FAILED, _load_quiet
from ftcf_fmu.errors import ParameterError


def _export_ssp(args) -> int:
    from ftcf_fmu.interop.ssp import export_ssp  # deferred: 13 ms at start-up

    sc = _load_quiet(args.scenario, args)
    path = export_ssp(sc, _out_file(args.out, f"{sc.name}.ssp"), native=args.native)
    print(f"wrote {path}")
    return 0


def _container(args) -> int:
    from ftcf_fmu.interop.container import build_container  # deferred: 15 ms at start-up

    sc = _load_quiet(args.scenario, args)
    path = build_container(sc, _out_file(args.out, f"{sc.name}_loop.fmu"), native=args.native)
    print(f"wrote {path} (and its description {path.with_suffix('.csv')})")
    return 0


def _out_file(folder: str, name: str) -> Path:
    """``name`` in the output folder ``--out`` (created); a folder that is a file is bad
    input."""
    out = Path(folder)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"--out {folder}: is a file; --out names the output folder")
    out.mkdir(parents=True, exist_ok=True)
    return out / name


def _cross_check(args) -> int:
    from ftcf_fmu.interop.crosscheck import write_cross_check  # deferred: 2 ms at start-up

    write_cross_check(args.out)
    return 0


def _fixed_time(args) -> int:
    from ftcf_fmu.studies.fixedtime import run_study  # deferred: 23 ms at start-up

    run_study(
        args.scenario,
        args.out,
        points=args.points,
        e0_max=args.e0_max,
        engine=args.engine,
        **({} if args.controllers is None else {"laws": tuple(args.controllers)}),
        stop_time=args.stop_time,
        table=args.table,
    )
    return 0


def _output_feedback(args) -> int:
    from ftcf_fmu.studies.output_feedback import (
        run_study as output_feedback,  # deferred: 6 ms at start-up
    )

    output_feedback(args.scenarios, args.out, stop_time=args.stop_time)
    return 0


def _sweep(args) -> int:
    from ftcf_fmu.studies.sweep import run_sweep_file  # deferred: 11 ms at start-up

    return run_sweep_file(
        args.sweep,
        out=args.out,
        scheduler=args.scheduler,
        workers=args.workers,
        table=args.table,
        resume=args.resume,
    )


def _reproduce(args) -> int:
    from ftcf_fmu.studies.reproduce import reproduce  # deferred: 3 ms at start-up

    result = reproduce(args.out, engine=args.engine)
    failed = [name for name, holds in result.holds.items() if not holds]
    if failed:
        print(
            f"ftcf: error: the paper's claim does not hold for {', '.join(failed)} "
            f"(see {result.report})",
            file=sys.stderr,
        )
    return EXIT_RUN_FAILED if failed else 0
