"""The ``ftcf`` command.

    ftcf run SCENARIO... [--out DIR] [--engine cosim|monolithic|me] [--algorithm ...]
    ftcf check SCENARIO...
    ftcf scenarios
    ftcf build [--out DIR] [--order N ...] [--link-libpython]
    ftcf reproduce [--out DIR] [--engine cosim|monolithic]
    ftcf export-ssp SCENARIO [-o FILE.ssp]
    ftcf cross-check [--out DIR]
    ftcf container SCENARIO [-o FILE.fmu]
    ftcf compare SCENARIO [--controllers NAME ...] [--out DIR] [--engine cosim|sampled]
    ftcf tune SCENARIO [--controllers pid adrc]
    ftcf fixed-time [SCENARIO] [--out DIR] [--points N] [--e0-max E] [--engine E] [--table CSV]
    ftcf sweep SWEEP.toml [--out DIR] [--scheduler ADDRESS] [--workers N] [--table CSV]

Errors (a missing or malformed scenario, a failed run) are one line on stderr
and a non-zero exit code, never a traceback.
"""

from __future__ import annotations

import contextlib
import os
import sys
import warnings

from ftcf_fmu.cli.check import _check
from ftcf_fmu.cli.common import EXIT_BAD_INPUT, EXIT_PIPE_CLOSED, EXIT_RUN_FAILED, _load_quiet
from ftcf_fmu.cli.parser import _parser
from ftcf_fmu.cli.run import _build, _build_notice, _needs_fmus, _run, _scenarios
from ftcf_fmu.cli.studies import _compare, _fair_compare, _fair_tune, _tune
from ftcf_fmu.errors import (
    ConditionWarning,
    FallbackWarning,
    FtcfError,
    ParameterError,
    SimulationError,
)

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``ftcf`` console script; returns the exit code."""
    with warnings.catch_warnings():
        shown = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            # the project's own warnings are one line each, without a source line
            if issubclass(category, (FallbackWarning, ConditionWarning)):
                print(f"ftcf: warning: {message}", file=sys.stderr)
            else:
                shown(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        return _main(argv)


def _main(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    try:
        if _needs_fmus(args):  # built once, here, before anything runs (said on stderr)
            from ftcf_fmu.fmu.build import ensure_fmus

            ensure_fmus(log=_build_notice)
        if args.command == "run":
            return _run(args)
        if args.command == "build":
            return _build(args)
        if args.command == "scenarios":
            return _scenarios()
        if args.command == "export-ssp":
            from ftcf_fmu.interop.ssp import export_ssp

            sc = _load_quiet(args.scenario)
            path = export_ssp(sc, args.output or f"{sc.name}.ssp", native=args.native)
            print(f"wrote {path}")
            return 0
        if args.command == "container":
            from ftcf_fmu.interop.container import build_container

            sc = _load_quiet(args.scenario)
            path = build_container(sc, args.output or f"{sc.name}_loop.fmu", native=args.native)
            print(f"wrote {path} (and its description {path.with_suffix('.csv')})")
            return 0
        if args.command == "cross-check":
            from ftcf_fmu.interop.crosscheck import write_cross_check

            write_cross_check(args.out)
            return 0
        if args.command == "compare":
            return _compare(args)
        if args.command == "tune":
            return _tune(args)
        if args.command == "fair-tune":
            return _fair_tune(args)
        if args.command == "fair-compare":
            return _fair_compare(args)
        if args.command == "fixed-time":
            from ftcf_fmu.studies.fixedtime import run_study

            if args.scenario and args.scenario_option:
                raise ParameterError("give the scenario once: SCENARIO or --scenario")
            run_study(
                args.scenario or args.scenario_option,
                args.out,
                points=args.points,
                e0_max=args.e0_max,
                engine=args.engine,
                stop_time=args.stop_time,
                table=args.table,
            )
            return 0
        if args.command == "output-feedback":
            from ftcf_fmu.studies.output_feedback import run_study as output_feedback

            output_feedback(args.scenarios, args.out, stop_time=args.stop_time)
            return 0
        if args.command == "sweep":
            from ftcf_fmu.studies.sweep import run_sweep_file

            return run_sweep_file(
                args.sweep,
                out=args.out,
                scheduler=args.scheduler,
                workers=args.workers,
                table=args.table,
            )
        if args.command == "reproduce":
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
        return _check(args)
    except SimulationError as exc:  # a run failed: not bad input
        print(f"ftcf: error: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except FtcfError as exc:
        print(f"ftcf: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # `ftcf scenarios | head`: the reader left, nothing is wrong
        with contextlib.suppress(OSError):  # no second error when Python flushes stdout
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_PIPE_CLOSED
    except OSError as exc:
        print(f"ftcf: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("ftcf: interrupted", file=sys.stderr)
        return 130
