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
    ftcf fixed-time [--scenario FILE] [--out DIR] [--points N] [--table CSV]
    ftcf sweep SWEEP.toml [--out DIR] [--scheduler ADDRESS] [--workers N] [--table CSV]

Errors (a missing or malformed scenario, a failed run) are one line on stderr
and a non-zero exit code, never a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import sys
import warnings
from pathlib import Path

from ftcf_fmu import __version__
from ftcf_fmu.engines import SOLVE_IVP_METHODS
from ftcf_fmu.errors import (
    ConditionWarning,
    FallbackWarning,
    FtcfError,
    ParameterError,
    SimulationError,
)

__all__ = ["main"]

ENGINES = ("cosim", "monolithic")
#: ``ftcf run`` also has the Model Exchange engine (the native FMUs as one ODE)
RUN_ENGINES = (*ENGINES, "me")

#: The exit codes of every command (docs/cli.md): 0 done, and every claim holds or none was
#: given; 1 a run failed or a claim does not hold; 2 bad input or a bad invocation (usage,
#: a scenario, a parameter, a file, a plant that a check finds unfit for the law).
EXIT_RUN_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_PIPE_CLOSED = 141  # 128 + SIGPIPE, as a shell reports a pipe whose reader left
SCENARIO_HELP = "a scenario TOML file, or a packaged scenario's name (ftcf scenarios lists them)"


class _OneLineParser(argparse.ArgumentParser):
    """Bad arguments are one line on stderr, naming the command and where its help is,
    and exit code 2 (argparse would print the whole usage first)."""

    def error(self, message: str):
        self.exit(2, f"ftcf: error: {self.prog}: {message} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    """The ``ftcf`` command line: one sub-parser per command (docs/cli.md)."""
    p = _OneLineParser(
        prog="ftcf",
        description="Fixed-time command-filtered control (Wu et al. 2024) as FMI 2.0 FMUs.",
    )
    p.add_argument("--version", action="version", version=f"ftcf-fmu {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_run(sub)
    _add_check(sub)
    _add_files(sub)
    _add_studies(sub)
    _add_fair_tune(sub)
    _add_fair_compare(sub)
    _add_tune(sub)
    _add_fixed_time(sub)
    _add_output_feedback(sub)
    _add_sweep(sub)
    return p


def _add_run(sub) -> None:
    """The arguments of the run command."""
    run = sub.add_parser("run", help="simulate scenarios, write DIR/<name>.csv and .json")
    run.add_argument("scenarios", nargs="+", metavar="SCENARIO", help=SCENARIO_HELP)
    run.add_argument("--out", default="out", metavar="DIR", help="output folder (default: out)")
    run.add_argument(
        "--engine",
        default="cosim",
        choices=RUN_ENGINES,
        help="cosim: the FMUs on the fmpy master (default); monolithic: one ODE (the oracle); "
        "me: the native FMUs as Model Exchange FMUs, one ODE through them",
    )
    run.add_argument(
        "--method",
        default=None,
        choices=("cvodes", "cvode", *SOLVE_IVP_METHODS),
        help="monolithic engine: cvodes (SUNDIALS CVODES through CasADi, compiled: its "
        "default); me engine: cvode (SUNDIALS CVODE in C over the FMUs' functions, locating "
        "a plant FMU's events: its default); either: a scipy solve_ivp method (the "
        "cross-check)",
    )
    run.add_argument(
        "--algorithm",
        default=None,
        choices=("gauss-seidel", "jacobi"),
        help="co-simulation algorithm (cosim engine only; default gauss-seidel)",
    )
    run.add_argument(
        "--native",
        action="store_true",
        help="cosim engine: the native FMUs (generated C, no Python) of the controller, "
        "plant and reference",
    )
    run.add_argument(
        "--call-timeout",
        type=_positive_seconds,
        default=None,
        metavar="SECONDS",
        help="cosim engine: an FMI call that has not returned after SECONDS is a hang: the "
        "run stops with what it computed, exit code 1 (default: 300)",
    )
    run.add_argument(
        "--show-warnings",
        action="store_true",
        help="print the paper-condition warnings (e.g. l1 <= 1) for each scenario",
    )


def _add_check(sub) -> None:
    """The arguments of the check command."""
    chk = sub.add_parser("check", help="validate scenario and sweep files without running them")
    chk.add_argument(
        "scenarios",
        nargs="+",
        metavar="FILE",
        help="scenario or sweep TOML file(s) (a sweep file has a top-level "
        "'scenario' key); every one is checked",
    )
    chk.add_argument(
        "--engine",
        choices=RUN_ENGINES,
        default=None,
        help="also check that this engine of ftcf run can run each scenario "
        "(monolithic and me refuse noise and a controller period)",
    )
    chk.add_argument(
        "--probe",
        action="store_true",
        help="estimate a plant FMU's structure from a few of its own steps and "
        "warn (exit 2) where it does not look strict-feedback",
    )


def _add_files(sub) -> None:
    """The arguments of scenarios, build, export-ssp, container, cross-check."""
    sub.add_parser(
        "scenarios", help="list the packaged scenarios and sweeps (ftcf run NAME runs one)"
    )
    add_build_arguments(sub.add_parser("build", help="build the FMUs (as build_fmus.py)"))
    ssp = sub.add_parser("export-ssp", help="write a scenario as an SSP 1.0 package")
    ssp.add_argument("scenario", metavar="SCENARIO", help=SCENARIO_HELP)
    ssp.add_argument(
        "--out", dest="output", metavar="FILE.ssp", help="default: <scenario name>.ssp"
    )
    _hidden_aliases(ssp, "output", "-o", "--output")
    ssp.add_argument("--native", action="store_true", help="package the native FMUs")
    ct = sub.add_parser("container", help="build the closed loop as one container FMU")
    ct.add_argument("scenario", metavar="SCENARIO", help=SCENARIO_HELP)
    ct.add_argument(
        "--out", dest="output", metavar="FILE.fmu", help="default: <scenario name>_loop.fmu"
    )
    _hidden_aliases(ct, "output", "-o", "--output")
    ct.add_argument("--native", action="store_true", help="of the native FMUs (no Python)")
    cc = sub.add_parser("cross-check", help="write FMI cross-check material for the FMUs")
    cc.add_argument(
        "--out",
        default="out/cross-check",
        metavar="DIR",
        help="output folder (default: out/cross-check)",
    )


def _add_studies(sub) -> None:
    """The arguments of reproduce and compare."""
    rep = sub.add_parser(
        "reproduce", help="run the paper's five cases, write its Figures 2-15 and a report"
    )
    rep.add_argument(
        "--out",
        default="out/reproduce",
        metavar="DIR",
        help="output folder (default: out/reproduce)",
    )
    rep.add_argument("--engine", default="cosim", choices=ENGINES, help="simulation engine")
    cmp_ = sub.add_parser(
        "compare", help="run several controllers on a scenario: metrics table and figures"
    )
    cmp_.add_argument("scenario", metavar="SCENARIO", help=SCENARIO_HELP)
    cmp_.add_argument(
        "--controllers",
        nargs="+",
        metavar="NAME",
        default=None,
        help="controllers to compare (default: paper finite_time no_observer "
        "no_compensation pid adrc; also: asymptotic)",
    )
    cmp_.add_argument(
        "--out", default="out/compare", metavar="DIR", help="output folder (default: out/compare)"
    )
    cmp_.add_argument(
        "--engine",
        default="cosim",
        choices=("cosim", "sampled"),
        help="cosim: the FMUs on the fmpy master (default); sampled: the same loop in-process",
    )
    cmp_.add_argument(
        "--stop-time",
        type=_positive_seconds,
        default=None,
        metavar="T",
        help="simulate to T instead of the scenario's stop time",
    )


def _add_fair_tune(sub) -> None:
    """The arguments of fair-tune."""
    ft_ = sub.add_parser(
        "fair-tune",
        help="tune every controller by one method: min IAE within the paper law's peak |u| "
        "and TV(u) (differential evolution, seeded)",
    )
    ft_.add_argument("scenarios", nargs="+", metavar="SCENARIO", help=SCENARIO_HELP)
    ft_.add_argument(
        "--controllers",
        nargs="+",
        metavar="NAME",
        default=["paper", "finite_time", "pid", "adrc"],
        help="of: paper, finite_time, pid, adrc (default: all)",
    )
    ft_.add_argument("--seed", type=int, default=1, help="the optimiser's seed (default 1)")
    ft_.add_argument("--maxiter", type=_positive_int, default=30, help="generations (default 30)")
    ft_.add_argument(
        "--popsize", type=_positive_int, default=8, help="population per tuned gain (default 8)"
    )
    ft_.add_argument(
        "--stop-time",
        type=_positive_seconds,
        default=None,
        metavar="T",
        help="simulate to T instead of each scenario's stop time",
    )
    ft_.add_argument(
        "--out",
        default="out/fair-tune",
        metavar="DIR",
        help="output folder (default: out/fair-tune)",
    )
    ft_.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        metavar="N",
        help="controllers tuned at once, one process each (default: one per "
        "core; the results do not depend on it)",
    )
    ft_.add_argument(
        "--jobs",
        type=_positive_int,
        default=None,
        metavar="N",
        help="candidate runs at once, one process each (default: every core "
        "where a plant is an FMU, else 1: the controllers run in parallel "
        "instead; with N > 1 the optimiser updates once per generation)",
    )
    ft_.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run the candidate runs on the Dask cluster at ADDRESS (tcp://host:8786)",
    )
    ft_.add_argument(
        "--resume",
        action="store_true",
        help="go on from the checkpoints a stopped run left in --out",
    )
    ft_.add_argument(
        "--write",
        action="store_true",
        help="write the tuned gains into SCENARIO (one file; comments kept), "
        "unless they are worse than its own",
    )


def _add_fair_compare(sub) -> None:
    """The arguments of fair-compare."""
    fc_ = sub.add_parser(
        "fair-compare",
        help="run every controller of fair-tune's results on the scenarios without and with "
        "noise and saturation: tables, CSV, figures",
    )
    fc_.add_argument("scenarios", nargs="+", metavar="SCENARIO", help=SCENARIO_HELP)
    fc_.add_argument(
        "--tuning",
        nargs="+",
        required=True,
        metavar="JSON",
        help="fair_tuning.json files written by `ftcf fair-tune`",
    )
    fc_.add_argument(
        "--stop-time",
        type=_positive_seconds,
        default=None,
        metavar="T",
        help="simulate to T instead of each scenario's stop time",
    )
    fc_.add_argument(
        "--out",
        default="out/fair-compare",
        metavar="DIR",
        help="output folder (default: out/fair-compare)",
    )


def _add_tune(sub) -> None:
    """The arguments of tune."""
    tune = sub.add_parser(
        "tune", help="tune the PID and ADRC baselines of a scenario (same peak |u| as the law)"
    )
    tune.add_argument("scenario", metavar="SCENARIO", help=SCENARIO_HELP)
    tune.add_argument(
        "--controllers",
        nargs="+",
        default=["pid", "adrc"],
        metavar="NAME",
        help="baselines to tune: pid, adrc (default: both)",
    )
    tune.add_argument(
        "--write",
        action="store_true",
        help="write the tuned [baselines.*] tables into SCENARIO (in place, "
        "other lines kept) instead of printing them",
    )


def _add_output_feedback(sub) -> None:
    """The arguments of output-feedback (docs/output-feedback.md)."""
    of = sub.add_parser(
        "output-feedback",
        help="the law on y only against the law on the whole state, with noise on y",
    )
    of.add_argument(
        "scenarios",
        nargs="*",
        metavar="SCENARIO",
        help=SCENARIO_HELP + " (default: the paper's five cases and the worked examples)",
    )
    of.add_argument(
        "--out",
        default="out/output-feedback",
        metavar="DIR",
        help="output folder (default: out/output-feedback)",
    )
    of.add_argument(
        "--stop-time",
        type=_positive_seconds,
        default=None,
        metavar="T",
        help="horizon of each run (default: the scenario's stop time)",
    )


def _add_fixed_time(sub) -> None:
    """The arguments of fixed-time."""
    ft = sub.add_parser(
        "fixed-time", help="settling time of phi_1 and kappa_1 against the initial error"
    )
    ft.add_argument(
        "scenario",
        nargs="?",
        default=None,
        metavar="SCENARIO",
        help=SCENARIO_HELP + " (default: ex2_case1)",
    )
    ft.add_argument(
        "--scenario", dest="scenario_option", default=None, help=argparse.SUPPRESS
    )  # the old spelling, kept
    ft.add_argument(
        "--out",
        default="out/fixed-time",
        metavar="DIR",
        help="output folder (default: out/fixed-time)",
    )
    ft.add_argument(
        "--points",
        type=_positive_int,
        default=13,
        metavar="N",
        help="initial errors, log-spaced from 1e-3 to 10 (default 13)",
    )
    ft.add_argument(
        "--stop-time",
        type=_positive_seconds,
        default=None,
        metavar="T",
        help="horizon of each run (default: the scenario's stop time)",
    )
    ft.add_argument(
        "--table",
        default=None,
        metavar="CSV",
        help="remake the report and figures from a table the study wrote",
    )


def _add_sweep(sub) -> None:
    """The arguments of sweep."""
    sw = sub.add_parser("sweep", help="run a grid or random sample of scenario values on Dask")
    sw.add_argument("sweep", metavar="SWEEP.toml", help="sweep TOML file (docs/scenarios.md)")
    sw.add_argument("--out", default=None, metavar="DIR", help="default: out/sweep/<name>")
    sw.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="an existing Dask scheduler (default: a local cluster)",
    )
    sw.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        metavar="N",
        help="local cluster workers (default: one per core)",
    )
    sw.add_argument(
        "--table",
        default=None,
        metavar="CSV",
        help="make the figures again from a results.csv of this sweep",
    )


def _hidden_aliases(p: argparse.ArgumentParser, dest: str, *flags: str) -> None:
    """Old spellings of an option, kept working and left out of --help."""
    p.add_argument(*flags, dest=dest, help=argparse.SUPPRESS)


def add_build_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="output folder (default: the folder the engines run FMUs from: $FTCF_FMU_DIR, "
        "build/fmus of a source checkout, else the user's cache folder)",
    )
    p.add_argument(
        "--order",
        nargs="+",
        default=[3],
        metavar="N",
        help="controller orders to build besides n = 2 (default: 3)",
    )
    p.add_argument(
        "--no-native",
        action="store_true",
        help="build the pythonfmu FMUs only, not their native twins (generated C)",
    )
    p.add_argument(
        "--link-libpython",
        action="store_true",
        help="make the Linux binaries load this Python's libpython themselves, for hosts "
        "that are not Python processes (needs a C compiler and patchelf)",
    )
    p.add_argument(
        "--platforms",
        nargs="+",
        metavar="PLATFORM",
        default=None,
        help="the platforms the native FMUs get binaries for: x86_64-linux (always), "
        "x86_64-windows, aarch64-linux (default: all whose cross compiler is installed)",
    )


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


def _build(args) -> int:
    from fmpy.validation import validate_fmu

    from ftcf_fmu.fmu.build import build_all
    from ftcf_fmu.fmu.paths import fmu_dir

    paths = build_all(
        args.out or fmu_dir(),
        _orders(args.order),
        link_libpython=args.link_libpython,
        native=not args.no_native,
        platforms=args.platforms,
    )
    bad = 0
    for p in paths:
        problems = validate_fmu(str(p))
        for problem in problems:
            print(f"ftcf: error: {p}: {problem}", file=sys.stderr)
        bad += bool(problems)
    return EXIT_RUN_FAILED if bad else 0


def _scenarios() -> int:
    """One line per packaged scenario and sweep: its name and description."""
    import tomllib

    from ftcf_fmu.scenario import SCENARIO_DIR, packaged_scenarios

    for sweeps in (False, True):
        for name, path in packaged_scenarios(sweeps=sweeps).items():
            try:
                desc = str(tomllib.loads(path.read_text(encoding="utf-8")).get("description", ""))
            except (OSError, ValueError):
                desc = "(not readable as TOML: ftcf check names the problem)"
            kind = "sweep    " if sweeps else "scenario "
            print(f"{kind} {name:<28} {desc}")
    print(f"# in {SCENARIO_DIR}; run one with: ftcf run NAME (a sweep: ftcf sweep NAME)")
    return 0


class _BadInput(Exception):
    """A command's input refused before anything runs: one line on stderr, exit 2."""


def _run(args) -> int:
    try:
        _resolve_method(args)
        scenarios = _run_scenarios(args)
        out = _output_folder(args.out, scenarios)
        fmus = _run_fmus(args, scenarios)
    except _BadInput as exc:
        print(f"ftcf: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    status = 0
    for sc in scenarios:
        try:
            traj = _simulate(args, sc, fmus, out)
        except FtcfError as exc:
            msg = str(exc)
            if f"scenario {sc.name!r}" not in msg:  # every failure names its scenario
                msg = f"scenario {sc.name!r}: {msg}"
            print(f"ftcf: error: {msg}", file=sys.stderr)
            status = EXIT_RUN_FAILED
            _write_partial(out, sc, exc, args.engine)
            if isinstance(exc, SimulationError):
                _first_run_help(sc, getattr(exc, "partial", None), diverged=True)
            continue
        if _write_run(traj, sc, out) is False:  # the claim does not hold: exit 1
            _first_run_help(sc, traj, diverged=False)
            status = EXIT_RUN_FAILED
    return status


def _first_run_help(sc, traj, *, diverged: bool) -> None:
    """A run that diverged or missed its claim: when and where (time, state, |u|), and
    the command that tunes the gains on this plant (stderr, after the run's own line)."""
    import numpy as np

    where = ""
    if traj is not None and len(traj.time):
        ok = np.all(np.isfinite(traj.x), axis=1) & np.isfinite(traj.u)
        k = int(np.flatnonzero(ok)[-1]) if ok.any() else 0

        def state(i: int) -> str:
            return f"x = [{', '.join(f'{v:.4g}' for v in traj.x[i])}], |u| = {abs(traj.u[i]):.4g}"

        if diverged:
            where = f"the last finite sample: t = {traj.time[k]:g}, {state(k)}"
        else:
            late = traj.time >= sc.after
            e = np.abs(traj.x[:, 0] - traj.xd)
            j = int(np.flatnonzero(late)[np.argmax(e[late])])
            peak = np.max(np.abs(traj.u))
            where = (
                f"the largest error after t = {sc.after:g}: |x1 - xd| = {e[j]:.4g} at "
                f"t = {traj.time[j]:g} ({state(j)}; max |u| over the run {peak:.4g})"
            )
    what = "diverged" if diverged else f"missed its claim (band {sc.band:g})"
    gains = "its [controller] gains" if sc.controller_table else "the default gains (the paper's)"
    path = sc.path if sc.path else "SCENARIO"
    print(
        f"ftcf: hint: {sc.name} {what} with {gains}"
        + (f"; {where}" if where else "")
        + f". Tune the law on this plant: ftcf fair-tune {path} --controllers paper --write "
        "(docs/own-plant.md, 'Tune it')",
        file=sys.stderr,
    )


def _resolve_method(args) -> None:
    """``--method``: each continuous-time engine's compiled method by default; a
    solve_ivp method for either; the other's compiled method or any for the others is
    bad input."""
    own = {"monolithic": "cvodes", "me": "cvode"}
    if args.method is not None:
        if args.engine not in own:
            raise _BadInput(
                f"--method {args.method} is for --engine monolithic or me (the "
                f"{args.engine} engine has its own integration)"
            )
        other = {v: k for k, v in own.items()}.get(args.method)
        if other is not None and other != args.engine:
            raise _BadInput(
                f"--method {args.method} is the {other} engine's; --engine "
                f"{args.engine} takes {own[args.engine]} (its default) or a scipy "
                "solve_ivp method"
            )
    elif args.engine in own:
        args.method = own[args.engine]
    if args.engine != "cosim":  # the master's options: refused where nothing reads them
        given = [
            f"--{k.replace('_', '-')}"
            for k in ("algorithm", "native", "call_timeout")
            if getattr(args, k) not in (None, False)
        ]
        if given:
            verb, it = ("are", "them") if len(given) > 1 else ("is", "it")
            raise _BadInput(
                f"{' and '.join(given)} {verb} for --engine cosim (the "
                f"co-simulation master); --engine {args.engine} does not use "
                f"{it}"
            )
    args.algorithm = args.algorithm or "gauss-seidel"
    args.call_timeout = 300.0 if args.call_timeout is None else args.call_timeout


def _run_scenarios(args) -> list:
    """Every scenario file loaded and checked against the engine before any runs, so a
    typo in the last one costs nothing."""
    from ftcf_fmu.scenario import load_scenario

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConditionWarning)
        scenarios = [load_scenario(s) for s in args.scenarios]
    if args.show_warnings:
        for w in caught:
            print(f"ftcf: warning: {w.message}", file=sys.stderr)
    for sc in scenarios:  # what the engine cannot run is bad input, refused before any run
        try:
            _engine_can_run(sc, args.engine, getattr(args, "native", False))
        except FtcfError as exc:
            raise _BadInput(str(exc)) from None
    names = [s.name for s in scenarios]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise _BadInput(
            f"two scenarios share the name(s) {sorted(dup)}: their outputs would collide"
        )
    return scenarios


def _output_folder(folder, scenarios) -> Path:
    """``--out``, created; refused if it holds another file's result under a name."""
    out = Path(folder)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _BadInput(f"cannot create output folder {out}: {exc.strerror}") from None
    for sc in scenarios:
        other = _result_of_another_file(out / f"{sc.name}.json", sc)
        if other:
            js = out / f"{sc.name}.json"
            raise _BadInput(
                f"scenario {sc.name!r} ({sc.path}): {js} holds the result of "
                f"another scenario file, {other}, of the same name; give one of "
                "them another name, or use another --out"
            )
    return out


def _run_fmus(args, scenarios) -> Path | None:
    """The FMU folder of the engines that run FMUs (built where missing), every FMU file
    checked before any scenario runs; None for the monolithic engine."""
    if args.engine not in ("cosim", "me"):
        return None
    from ftcf_fmu.engines.cosim import check_scenario_fmus
    from ftcf_fmu.errors import FmuFileError
    from ftcf_fmu.fmu.build import ensure_fmus, ensure_plant_fmus, scenario_fmu_ids

    me = args.engine == "me"
    try:
        orders = sorted({sc.n for sc in scenarios})
        fmus = ensure_fmus(orders, log=_build_notice, only=scenario_fmu_ids(scenarios))
        for sc in scenarios:  # a plant from equations: its FMUs, built on demand
            ensure_plant_fmus(sc, fmus, log=_build_notice)
        for sc in scenarios:
            interface = "modelExchange" if me else "coSimulation"
            check_scenario_fmus(sc, fmus, native=args.native or me, interface=interface)
    except FmuFileError as exc:
        msg = str(exc)
        if "scenario " not in msg:
            msg = f"scenario(s) {', '.join(repr(s.name) for s in scenarios)}: {msg}"
        raise _BadInput(msg) from None
    return fmus


def _simulate(args, sc, fmus, out):
    if args.engine == "cosim":
        from ftcf_fmu.engines.cosim import simulate_cosim

        return simulate_cosim(
            sc,
            algorithm=args.algorithm,
            fmus=fmus,
            native=args.native,
            call_timeout=args.call_timeout,
            on_hang=_hang_handler(out, sc),
        )
    if args.engine == "me":
        from ftcf_fmu.engines.modelexchange import simulate_me

        return simulate_me(sc, fmus=fmus, method=args.method)
    from ftcf_fmu.engines.monolithic import simulate_monolithic

    return simulate_monolithic(sc, progress=None, method=args.method)


def _write_run(traj, sc, out: Path) -> bool | None:
    """The run's CSV and JSON (its summary), and its one line on stdout; whether the
    claim holds (None: no claim, or its window is past the run's end)."""
    from ftcf_fmu.metrics import summary

    band, after = sc.band, sc.after
    summ = summary(traj, band=band, after=after) | {"partial": False}
    summ["scenario_file"] = str(Path(sc.path).resolve()) if sc.path else None
    summ |= run_record(sc, traj)
    csv, js = out / f"{sc.name}.csv", out / f"{sc.name}.json"
    traj.write_csv(csv)
    traj.write_json(js, summ)
    ts = summ["settling_time"]
    m = summ["max_abs_error_after"]
    unit = plant_time_unit(sc)
    if m != m:  # the window is past the run's end
        end = f"{traj.time[-1]:g} {unit}"
        window = (
            f"no samples for t >= {after:g} {unit} (the run ends at {end}): the "
            f"claim (band {band:g}) is not judged"
        )
    else:
        verdict = "pass" if summ["claim_holds"] else "fail"
        window = f"max |x1 - xd| for t >= {after:g} {unit} = {m:.3e} (band {band:g}: {verdict})"
    settled = "not settled in the run" if ts == math.inf else f"settling time {ts:g} {unit}"
    print(f"{sc.name}: {window}, {settled}; wrote {csv} and {js}")
    return None if m != m or sc.claim is None else bool(summ["claim_holds"])


def fmu_summary(path) -> str:
    """``ftcf check X.fmu``: what an FMU offers as a plant (its FMI version and tool, its
    interfaces and what each engine does with them, its states, its Real outputs and
    inputs with their start values, its parameters); a file that is not a loadable FMU is
    an FmuFileError naming it."""
    from ftcf_fmu.engines.fmu_files import check_fmu_file
    from ftcf_fmu.errors import FmuFileError

    path = Path(path)
    try:
        import zipfile

        if not path.is_file() or not zipfile.is_zipfile(path):
            raise FmuFileError(f"{path}: not an FMU (no such file, or not a zip archive)")
        from fmpy import read_model_description

        md = read_model_description(str(path))
    except FmuFileError:
        raise
    except Exception as exc:  # lxml, fmpy's validation
        raise FmuFileError(f"{path}: not a readable FMU ({exc})") from None
    cs, me = md.coSimulation is not None, md.modelExchange is not None
    if not (cs or me):
        raise FmuFileError(f"{path}: neither a co-simulation nor a Model Exchange interface")
    check_fmu_file(path, "coSimulation" if cs else "modelExchange")  # a binary for here
    kinds = " and ".join(k for k, has in (("co-simulation", cs), ("Model Exchange", me)) if has)
    real = ("Real", "Float64")

    def names(causality):
        vs = [v for v in md.modelVariables if v.causality == causality and v.type in real]
        return (
            ", ".join(
                f"{v.name}" + (f" (start {v.start})" if v.start is not None else "") for v in vs
            )
            or "none"
        )

    params = [v.name for v in md.modelVariables if v.causality == "parameter"]
    use = (
        "the cosim and sampled engines step its co-simulation interface"
        if cs
        else "the cosim and sampled engines integrate it between communication points "
        '(interface = "me", [plant.integrator])'
    )
    use += "; --engine me takes it" if me else "; --engine me refuses it (no Model Exchange)"
    lines = [
        f"{path}: FMI {md.fmiVersion} ({md.generationTool or 'tool not said'}), {kinds}: {use}",
        f"{path}: {md.numberOfContinuousStates or 0} continuous states, "
        f"{md.numberOfEventIndicators or 0} event indicators",
        f"{path}: Real outputs: {names('output')}",
        f"{path}: Real inputs: {names('input')}",
        f"{path}: parameters: {', '.join(params) or 'none'}",
        f'{path}: as a plant: [plant] fmu = "{path.name}", [plant.variables] x = the outputs '
        "x_1..x_n in order, u = the input; without x0 its own x(0) is read after its "
        "initialization (docs/own-plant.md)",
    ]
    return "\n".join(lines)


def plant_interfaces(sc) -> str:
    """Which interface of a plant FMU each engine uses (``ftcf check``)."""
    from fmpy import read_model_description

    spec = sc.plant_fmu
    md = read_model_description(str(spec.path))
    if spec.interface == "me":
        it = spec.integrator
        how = (
            f"CVODE, rtol {it.rtol:g}, atol {it.atol:g}"
            if it.method == "cvode"
            else f"RK4, {it.substeps} step(s) per communication step"
        )
        stepped = f"its Model Exchange interface, integrated between communication points ({how})"
    else:
        stepped = "its co-simulation interface (the FMU integrates itself)"
    me = (
        "its Model Exchange interface, in the loop's one ODE"
        if md.modelExchange is not None
        else "nothing (no Model Exchange interface: refused)"
    )
    return (
        f"plant FMU {spec.path.name} (FMI {md.fmiVersion}): the cosim and sampled engines "
        f"(run, compare, tune, fair-tune, sweep) use {stepped}; --engine me uses {me}"
    )


def run_record(sc, traj) -> dict:
    """What a run's JSON says of how it ran: the initial state used (a plant FMU's own
    x(0) where the scenario gives none) and, for a plant FMU, its interface and how it
    was integrated."""
    out = {
        "x0": [float(v) for v in traj.x[0]],
        "x0_from": "scenario" if sc.x0 is not None else "the plant FMU",
    }
    if traj.method:  # how it was integrated, and any switch to another method
        out["method"] = traj.method
        out["fallback"] = traj.fallback
        if traj.events is not None:
            out["events"] = traj.events
    spec = sc.plant_fmu
    if spec is not None:
        out["plant_fmu"] = {
            "file": str(spec.path),
            "interface": "co-simulation" if spec.interface == "cs" else "model exchange",
            "integrator": spec.integrator.as_dict() if spec.integrator is not None else None,
        }
    return out


def plant_time_unit(sc) -> str:
    """The time unit of the scenario's plant ("s", the tunnel diode "ns")."""
    if sc.plant_fmu is not None:  # an FMU of the user's: its time is the host's, in s
        return "s"
    return getattr(sc.plant_cls, "TIME_UNIT", "s")


def _result_of_another_file(js: Path, sc) -> str | None:
    """The scenario file that wrote ``js`` if it is not ``sc``'s (outputs are named by
    the scenario's name, so a copy of a scenario file under another file name would
    overwrite the first one's result), else None."""
    import json

    try:
        written = json.loads(js.read_text()).get("scenario_file")
    except (OSError, ValueError, AttributeError):
        return None
    mine = str(Path(sc.path).resolve()) if sc.path else None
    return written if written and mine and written != mine else None


def _positive_int(text: str) -> int:
    """A count option: a whole number >= 1 (argparse names the option)."""
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 1 or str(v) != text.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= 1")
    return v


def _positive_seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds > 0")
    return v


def _hang_handler(out: Path, sc):
    """What ``ftcf run`` does when an FMU call hangs (the master's watchdog calls it from
    its thread): name the scenario, instance, call and time, write the partial result,
    and end the process with exit code 1. The hung FMU cannot be freed (its call never
    returns) and the scenarios after this one do not run; both are said."""

    def on_hang(exc) -> None:
        import os

        from ftcf_fmu.engines.cosim import trajectory_from_record
        from ftcf_fmu.engines.master import CosimError

        err = CosimError(
            f"scenario {sc.name!r}: {exc}",
            instance=exc.instance,
            call=exc.call,
            time=exc.time,
            rows=exc.rows,
        )
        if exc.rows is not None and len(exc.rows):
            err.partial = trajectory_from_record(sc, exc.rows)
        print(f"ftcf: error: {err}", file=sys.stderr)
        _write_partial(out, sc, err, "cosim")
        print(
            "ftcf: the hung FMU cannot be freed and no later scenario runs; exiting",
            file=sys.stderr,
            flush=True,
        )
        sys.stdout.flush()
        os._exit(EXIT_RUN_FAILED)

    return on_hang


def _write_partial(out: Path, sc, exc, engine: str) -> None:
    """A failed run keeps what it computed: ``<name>.csv`` with the rows up to the last
    complete communication point, and ``<name>.json`` marked ``"partial": true`` with
    the reason (and, from the co-simulation, the instance, the FMI call and the time)."""
    from ftcf_fmu.metrics import summary
    from ftcf_fmu.trajectory import Trajectory

    part = getattr(exc, "partial", None)
    info = {"scenario": sc.name, "engine": engine, "partial": True, "error": str(exc)}
    for key in ("instance", "call", "time"):
        if getattr(exc, key, None) is not None:
            info["failed_" + key] = getattr(exc, key)
    csv, js = out / f"{sc.name}.csv", out / f"{sc.name}.json"
    if part is not None and len(part.time) >= 1:
        part.write_csv(csv)
        if part.method:  # how the part was integrated, and any switch of method
            info |= {"method": part.method, "fallback": part.fallback}
        if len(part.time) >= 2:
            info |= summary(part, band=sc.band, after=sc.after) | {"partial": True}
        info["last_time_computed"] = float(part.time[-1])
        k = len(part.time)
        wrote = f"{csv} ({k} row{'s' * (k != 1)}, up to t = {part.time[-1]:g}) and {js}"
    else:
        csv.unlink(missing_ok=True)
        wrote = f"{js} (nothing computed)"
    Trajectory.write_json(js, info)
    print(f"ftcf: {sc.name}: partial result written to {wrote}", file=sys.stderr)


def _compare(args) -> int:
    from ftcf_fmu.studies.compare import (
        DEFAULT_CONTROLLERS,
        compare,
        comparison_figures,
        metrics_table,
    )

    sc = _load_quiet(args.scenario)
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
    results = compare(sc, names, engine=args.engine, stop_time=args.stop_time, log=log)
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

    sc = _load_quiet(args.scenario)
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


def _fair_tune(args) -> int:
    import os

    from ftcf_fmu.studies.tuning import SEARCH, fair_tune_files, reference_figures
    from ftcf_fmu.trajectory import Trajectory

    for name in args.controllers:
        if name not in SEARCH:
            raise ParameterError(f"controller {name!r} is not one of {', '.join(SEARCH)}")
    for key in ("maxiter", "popsize"):
        if getattr(args, key) < 1:
            raise ParameterError(f"--{key} {getattr(args, key)} must be an integer >= 1")
    workers = (os.cpu_count() or 1) if args.workers is None else args.workers
    if workers < 1:
        raise ParameterError(f"--workers {workers} must be an integer >= 1")
    if args.write and len(args.scenarios) != 1:
        raise ParameterError(f"--write takes one SCENARIO, got {len(args.scenarios)}")
    scenarios = [_load_quiet(s) for s in args.scenarios]
    fmu_plant = any(sc.plant_fmu is not None for sc in scenarios)
    jobs = args.jobs if args.jobs is not None else ((os.cpu_count() or 1) if fmu_plant else 1)
    if jobs < 1:
        raise ParameterError(f"--jobs {jobs} must be an integer >= 1")
    if fmu_plant:
        workers = 1  # a user's plant FMU stays in this process (its binary's one interpreter)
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
    evaluate = None
    if args.scheduler:
        from ftcf_fmu.studies.tuning import dask_map

        evaluate = dask_map(args.scheduler)
    elif jobs > 1:
        from ftcf_fmu.studies.tuning import process_map

        evaluate = process_map(jobs)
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


def _check(args) -> int:
    """Every file is checked (not only up to the first bad one); exit 2 if one is bad."""
    bad = warned = 0
    for s in args.scenarios:
        if str(s).lower().endswith(".fmu"):
            try:
                print(fmu_summary(s))
            except FtcfError as exc:
                print(f"ftcf: error: {exc}", file=sys.stderr)
                bad += 1
            continue
        try:
            if _is_sweep_file(s):
                from ftcf_fmu.studies.sweep import expand, load_sweep

                sw = load_sweep(s)
                print(f"{s}: ok (sweep {sw.name}, {len(expand(sw))} runs of {sw.scenario_path})")
                continue
            sc = _load_quiet(s)
        except FtcfError as exc:
            print(f"ftcf: error: {exc}", file=sys.stderr)
            bad += 1
            continue
        try:
            _engine_can_run(sc, args.engine, getattr(args, "native", False))
        except FtcfError as exc:
            print(f"ftcf: error: {s}: {exc}", file=sys.stderr)
            bad += 1
            continue
        how = f", the {args.engine} engine can run it" if args.engine else ""
        print(f"{s}: ok ({sc.name}, plant {sc.plant_model}, n = {sc.n}{how})")
        if sc.plant_fmu is not None:
            print(f"{s}: {plant_interfaces(sc)}")
        elif sc.from_equations:
            g = ", ".join(f"{v:g}" for v in sc.controller.state_gain)
            print(
                f"{s}: read from the equations: state_gain = [{g}], input_gain = "
                f"{sc.controller.input_gain:g} (docs/law.md §1)"
            )
        if args.probe:
            try:
                warned += _probe(s, sc)
            except FtcfError as exc:
                print(f"ftcf: error: {s}: {exc}", file=sys.stderr)
                bad += 1
    # a probe's warning: the plant does not look like what the law is for (bad input)
    return EXIT_BAD_INPUT if bad or warned else 0


def _probe(s: str, sc) -> int:
    """``check --probe``: the plant FMU's structure estimated from its own steps
    (ftcf_fmu.engines.probe); returns the number of warnings it printed."""
    if sc.plant_fmu is None:
        how = "equations, checked symbolically" if sc.from_equations else "a built-in plant"
        print(f"{s}: probe: nothing to probe ({how})")
        return 0
    from ftcf_fmu.engines.probe import probe_plant_fmu

    result = probe_plant_fmu(sc)
    print(
        f"{s}: probe of {sc.plant_fmu.path.name} at {len(result.states)} states: {result.summary()}"
    )
    for w in result.warnings:
        print(f"ftcf: warning: {s}: probe: {w}", file=sys.stderr)
    if not result.warnings:
        print(f"{s}: probe: the FMU looks strict-feedback near x0")
    return len(result.warnings)


def _engine_can_run(sc, engine: str | None, native: bool = False) -> None:
    """Refuse (ScenarioError) a scenario the engine of ``ftcf run`` cannot run, before
    anything runs: the continuous-time engines take no noise and no controller period,
    and the continuous-time engines do not take the law on the output yet (docs/law.md
    §9.5)."""
    if engine in ("monolithic", "me"):
        sc.require_full_state(f"{engine} engine")
    if native:
        from ftcf_fmu.engines.cosim import require_native_output

        require_native_output(sc.controller)
    if engine in ("monolithic", "me"):
        sc.require_continuous_loop(f"{engine} engine")
    if engine == "monolithic":
        sc.require_equations("the monolithic engine")
    elif engine == "me":  # a plant FMU with a Model Exchange interface takes the plant's place
        from ftcf_fmu.engines.modelexchange import require_me_plant

        require_me_plant(sc)


def _needs_fmus(args) -> bool:
    """The commands that run the default FMU folder's FMUs (``ftcf run`` builds for its
    own scenarios' orders and checks every file first)."""
    if args.command in ("export-ssp", "container", "cross-check", "sweep"):
        return True
    return args.command in ("reproduce", "compare") and getattr(args, "engine", "") == "cosim"


def _build_notice(line: str) -> None:
    """The build's progress on stderr: one line when it starts, one per FMU."""
    print(f"ftcf: {line}", file=sys.stderr, flush=True)


def _is_sweep_file(path) -> bool:
    """A sweep file is TOML with a top-level ``scenario`` key (a scenario file has none);
    anything unreadable is left to the scenario loader, which names what is wrong."""
    import tomllib

    from ftcf_fmu.scenario import packaged_scenarios

    p = Path(path)
    if not p.exists() and len(p.parts) == 1:  # a name: a packaged sweep's?
        return p.name.removesuffix(".toml") in packaged_scenarios(sweeps=True)
    try:
        return "scenario" in tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False


def _load_quiet(path):
    """A scenario, without the paper-condition warnings (``run --show-warnings`` shows them)."""
    from ftcf_fmu.scenario import load_scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        return load_scenario(path)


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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
