"""What the sub-commands share: the engines, the exit codes, the argument types."""

from __future__ import annotations

import argparse
import math
import warnings
from pathlib import Path

from ftcf_fmu.errors import ConditionWarning, ParameterError

#: Every engine's name, the one set ``--engine`` takes in every command (docs/cli.md).
ENGINES = ("cosim", "sampled", "batch", "monolithic", "me")

#: The engines each command runs (its first is its default); another of :data:`ENGINES`
#: is one line, exit 2.
COMMAND_ENGINES = {
    "run": ("cosim", "monolithic", "me"),
    "check": ("cosim", "monolithic", "me"),
    "reproduce": ("cosim", "monolithic"),
    "compare": ("cosim", "sampled"),
    "fixed-time": ("batch", "monolithic"),
}


#: The exit codes of every command (docs/cli.md): 0 done, and every claim holds or none was
#: given; 1 a run failed or a claim does not hold; 2 bad input or a bad invocation (usage,
#: a scenario, a parameter, a file, a plant that a check finds unfit for the law).
EXIT_RUN_FAILED = 1


EXIT_BAD_INPUT = 2


EXIT_PIPE_CLOSED = 141  # 128 + SIGPIPE, as a shell reports a pipe whose reader left


SCENARIO_HELP = "a scenario TOML file, or a packaged scenario's name (ftcf scenarios lists them)"


class _BadInput(Exception):
    """A command's input refused before anything runs: one line on stderr, exit 2."""


def _positive_int(text: str) -> int:
    """A count option: a whole number >= 1 (argparse names the option)."""
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 1 or str(v) != text.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= 1")
    return v


def _finite_above(low: float, text: str, what: str) -> float:
    """A finite number greater than ``low`` (argparse names the option), else its error
    with ``what`` the option allows."""
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > low):
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}")
    return v


def _positive_seconds(text: str) -> float:
    return _finite_above(0.0, text, "a number of seconds > 0")


def _initial_error(text: str) -> float:
    return _finite_above(1e-3, text, "a number > 0.001 (the smallest e0)")


def start_values(args) -> dict:
    """The scenario values an invocation sets: ``--start-value TABLE.KEY VALUE`` (each
    VALUE read as a TOML value, else as a string), ``--stop-time`` and ``--step-size``
    where the command has them (``experiment.stop_time``, ``experiment.step``)."""
    import tomllib  # deferred: 4 ms at start-up

    out = {}
    for key, text in getattr(args, "start_value", None) or ():
        try:
            out[key] = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = text
    for opt, key in (("set_stop_time", "experiment.stop_time"), ("step_size", "experiment.step")):
        v = getattr(args, opt, None)
        if v is not None:
            out[key] = v
    return out


def _load_quiet(path, args=None):
    """A scenario with the invocation's start values (:func:`start_values`), without the
    paper-condition warnings (``run --show-warnings`` shows them)."""
    from ftcf_fmu.scenario import load_scenario  # deferred: 12 ms at start-up

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        return load_scenario(path, start_values=start_values(args) if args else None)


def _is_sweep_file(path) -> bool:
    """A sweep file is TOML with a top-level ``scenario`` key (a scenario file has none);
    anything unreadable is left to the scenario loader, which names what is wrong."""
    import tomllib  # deferred: 4 ms at start-up

    from ftcf_fmu.scenario import packaged_scenarios  # deferred: 12 ms at start-up

    p = Path(path)
    if not p.exists() and len(p.parts) == 1:  # a name: a packaged sweep's?
        return p.name.removesuffix(".toml") in packaged_scenarios(sweeps=True)
    try:
        return "scenario" in tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False


def _orders(values) -> list[int]:
    out = []
    for v in values:
        try:
            n = int(v)
        except ValueError:
            n = 0
        if n < 1 or str(n) != str(v).strip():
            raise ParameterError(f"--order {v!r} is not an integer >= 1 (a plant order)")
        out.append(n)
    return out
