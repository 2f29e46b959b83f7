"""The sub-commands that call one function of the layers below: export-ssp, container,
cross-check, fixed-time, output-feedback, sweep and reproduce."""

from __future__ import annotations

import sys

from ftcf_fmu.cli.common import EXIT_RUN_FAILED, _load_quiet
from ftcf_fmu.errors import ParameterError


def _export_ssp(args) -> int:
    from ftcf_fmu.interop.ssp import export_ssp

    sc = _load_quiet(args.scenario)
    path = export_ssp(sc, args.output or f"{sc.name}.ssp", native=args.native)
    print(f"wrote {path}")
    return 0


def _container(args) -> int:
    from ftcf_fmu.interop.container import build_container

    sc = _load_quiet(args.scenario)
    path = build_container(sc, args.output or f"{sc.name}_loop.fmu", native=args.native)
    print(f"wrote {path} (and its description {path.with_suffix('.csv')})")
    return 0


def _cross_check(args) -> int:
    from ftcf_fmu.interop.crosscheck import write_cross_check

    write_cross_check(args.out)
    return 0


def _fixed_time(args) -> int:
    from ftcf_fmu.studies.fixedtime import run_study

    if args.scenario and args.scenario_option:
        raise ParameterError("give the scenario once: SCENARIO or --scenario")
    run_study(
        args.scenario or args.scenario_option,
        args.out,
        points=args.points,
        e0_max=args.e0_max,
        engine=args.engine,
        **({} if args.laws is None else {"laws": tuple(args.laws)}),
        stop_time=args.stop_time,
        table=args.table,
    )
    return 0


def _output_feedback(args) -> int:
    from ftcf_fmu.studies.output_feedback import run_study as output_feedback

    output_feedback(args.scenarios, args.out, stop_time=args.stop_time)
    return 0


def _sweep(args) -> int:
    from ftcf_fmu.studies.sweep import run_sweep_file

    return run_sweep_file(
        args.sweep, out=args.out, scheduler=args.scheduler, workers=args.workers, table=args.table
    )


def _reproduce(args) -> int:
    from ftcf_fmu.studies.reproduce import reproduce

    result = reproduce(args.out, engine=args.engine)
    failed = [name for name, holds in result.holds.items() if not holds]
    if failed:
        print(
            f"ftcf: error: the paper's claim does not hold for {', '.join(failed)} "
            f"(see {result.report})",
            file=sys.stderr,
        )
    return EXIT_RUN_FAILED if failed else 0
