"""The ``ftcf`` command: one sub-command each for running, checking, building,
reproducing, comparing, tuning and the studies (``ftcf --help``; every command and option
in docs/cli.md, written from this parser by docs/cli_reference.py).

Errors (a missing or malformed scenario, a failed run) are one line on stderr
and a non-zero exit code, never a traceback.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import warnings

from ftcf_fmu.cli.check import _check
from ftcf_fmu.cli.common import EXIT_BAD_INPUT, EXIT_PIPE_CLOSED, EXIT_RUN_FAILED
from ftcf_fmu.cli.fairtune import _fair_tune
from ftcf_fmu.cli.parser import _parser, check_engine
from ftcf_fmu.cli.run import _build, _build_notice, _needs_fmus, _run, _scenarios
from ftcf_fmu.cli.studies import _compare, _fair_compare, _tune
from ftcf_fmu.cli.tools import (
    _container,
    _cross_check,
    _export_ssp,
    _fixed_time,
    _output_feedback,
    _reproduce,
    _sweep,
)
from ftcf_fmu.errors import ConditionWarning, FallbackWarning, FtcfError, SimulationError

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


#: The sub-commands, each one function of its parsed arguments (check: the rest).
_COMMANDS = {
    "run": _run,
    "build": _build,
    "scenarios": _scenarios,
    "export-ssp": _export_ssp,
    "container": _container,
    "cross-check": _cross_check,
    "compare": _compare,
    "tune": _tune,
    "fair-tune": _fair_tune,
    "fair-compare": _fair_compare,
    "fixed-time": _fixed_time,
    "output-feedback": _output_feedback,
    "sweep": _sweep,
    "reproduce": _reproduce,
}


def _main(argv: list[str] | None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    check_engine(parser, args)
    _sigterm_as_interrupt()
    try:
        if _needs_fmus(args):  # built once, here, before anything runs (said on stderr)
            from ftcf_fmu.fmu.build import ensure_fmus  # deferred: 25 ms at start-up

            ensure_fmus(log=_build_notice)
        return _COMMANDS.get(args.command, _check)(args)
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


def _sigterm_as_interrupt() -> None:
    """SIGTERM (a job scheduler's stop, ``kill``) ends a command as Ctrl-C does: the
    checkpoints and partial results it keeps, its worker pools shut down, exit 130."""
    if threading.current_thread() is not threading.main_thread():
        return

    def stop(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
