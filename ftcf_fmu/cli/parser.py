"""The ``ftcf`` parser: one ``_add_<command>`` per sub-command (docs/cli.md)."""

from __future__ import annotations

import argparse

from ftcf_fmu import __version__
from ftcf_fmu.cli.common import (
    COMMAND_ENGINES,
    ENGINES,
    SCENARIO_HELP,
    _initial_error,
    _positive_int,
    _positive_seconds,
)
from ftcf_fmu.engines import SOLVE_IVP_METHODS


class _OneLineParser(argparse.ArgumentParser):
    """Bad arguments are one line on stderr, naming the command and where its help is,
    and exit code 2 (argparse would print the whole usage first)."""

    def error(self, message: str):
        sub = self.prog.removeprefix("ftcf").strip()
        where = f"{sub}: " if sub else ""
        self.exit(2, f"ftcf: error: {where}{message} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    """The ``ftcf`` command line: one sub-parser per command (docs/cli.md)."""
    p = _OneLineParser(
        prog="ftcf",
        description="Fixed-time command-filtered control (Wu et al. 2024) as FMI 2.0 and 3.0 "
        "FMUs (co-simulation and Model Exchange).",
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
    _out_folder(run, "out")
    _engine(
        run,
        "cosim: the FMUs on the fmpy master (default); monolithic: one ODE (the oracle); "
        "me: the native FMUs as Model Exchange FMUs, one ODE through them",
    )
    _scenario_values(run)
    run.add_argument(
        "--output-interval",
        type=_positive_seconds,
        default=None,
        metavar="H",
        help="the CSV's rows every H (a whole multiple of the step; default: every "
        "communication point); the JSON's figures are of every point",
    )
    run.add_argument(
        "--method",
        default=None,
        choices=("cvode", *SOLVE_IVP_METHODS),
        help="cvode (the default of both): SUNDIALS CVODE in C, over the loop's generated "
        "right-hand side (monolithic) or the FMUs' functions, locating a plant FMU's events "
        "(me); or a scipy solve_ivp method (the cross-check)",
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
    run.add_argument(
        "--no-csv",
        action="store_true",
        help="write DIR/<name>.json only, not the trajectory's CSV (as Ecos's --noCsv: "
        "formatting the 50,001 rows of a 50 s run takes about 1 s)",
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
    _engine(
        chk,
        "also check that this engine of ftcf run can run each scenario "
        "(monolithic and me refuse noise and a controller period)",
        default=None,
    )
    _scenario_values(chk)
    _json(chk, "one JSON object on stdout: every file with its verdict and what was read")
    chk.add_argument(
        "--probe",
        action="store_true",
        help="estimate a plant FMU's structure from a few of its own steps and "
        "warn (exit 2) where it does not look strict-feedback",
    )


def _add_files(sub) -> None:
    """The arguments of scenarios, build, export-ssp, container, cross-check."""
    sc = sub.add_parser(
        "scenarios", help="list the packaged scenarios and sweeps (ftcf run NAME runs one)"
    )
    _json(sc, "one JSON object on stdout: the folder and every scenario and sweep")
    add_build_arguments(sub.add_parser("build", help="build the FMUs (as build_fmus.py)"))
    ssp = sub.add_parser("export-ssp", help="write a scenario as an SSP 1.0 package")
    ssp.add_argument("scenario", metavar="SCENARIO", help=SCENARIO_HELP)
    _out_folder(ssp, ".", "DIR/<scenario name>.ssp")
    _scenario_values(ssp)
    ssp.add_argument("--native", action="store_true", help="package the native FMUs")
    ct = sub.add_parser("container", help="build the closed loop as one container FMU")
    ct.add_argument("scenario", metavar="SCENARIO", help=SCENARIO_HELP)
    _out_folder(ct, ".", "DIR/<scenario name>_loop.fmu")
    _scenario_values(ct)
    ct.add_argument("--native", action="store_true", help="of the native FMUs (no Python)")
    cc = sub.add_parser("cross-check", help="write FMI cross-check material for the FMUs")
    _out_folder(cc, "out/cross-check")


def _add_studies(sub) -> None:
    """The arguments of reproduce and compare."""
    rep = sub.add_parser(
        "reproduce", help="run the paper's five cases, write its Figures 2-15 and a report"
    )
    _out_folder(rep, "out/reproduce")
    _engine(rep, "cosim: the FMUs on the fmpy master (default); monolithic: the oracle")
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
    _out_folder(cmp_, "out/compare")
    _engine(cmp_, "cosim: the FMUs on the fmpy master (default); sampled: the same loop in-process")
    _scenario_values(cmp_)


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
    _out_folder(ft_, "out/fair-tune")
    _workers(
        ft_,
        "candidate runs at once, one process each (default: one per core where a plant is "
        "an FMU, else 1, and the controllers are tuned side by side, one process each; with "
        "N > 1 the optimiser updates once per generation)",
    )
    ft_.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run the candidate runs on the Dask cluster at ADDRESS (tcp://host:8786)",
    )
    ft_.add_argument(
        "--bounds",
        nargs="+",
        default=None,
        metavar="NAME=LO:HI",
        help="a gain's search box instead of the default one (e.g. c2=1:20000 varsigma=0.05:500)",
    )
    ft_.add_argument(
        "--resume",
        action="store_true",
        help="go on from the checkpoints a stopped run left in --out (with --write: write "
        "their best gains so far, without running more)",
    )
    ft_.add_argument(
        "--write",
        action="store_true",
        help="write the tuned gains into SCENARIO (one file; comments kept), "
        "unless they are worse than its own; then run it and say its claim's figure",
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
    _out_folder(fc_, "out/fair-compare")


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
    _scenario_values(tune, stop_time=True)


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
    _out_folder(of, "out/output-feedback")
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
    _out_folder(ft, "out/fixed-time")
    ft.add_argument(
        "--points",
        type=_positive_int,
        default=13,
        metavar="N",
        help="initial errors, log-spaced from 1e-3 to --e0-max (default 13)",
    )
    ft.add_argument(
        "--e0-max",
        type=_initial_error,
        default=10.0,
        metavar="E",
        help="the largest initial error x1(0) - xd(0) (default 10)",
    )
    ft.add_argument(
        "--controllers",
        nargs="+",
        default=None,
        metavar="NAME",
        help="the laws to run, of fixed_time, finite_time, asymptotic, fixed_time_l1_1.5 "
        "and fixed_time_l1_5 (default: all; an unknown name is an error naming them)",
    )
    _engine(
        ft,
        "batch: every run in one call, RK4 at the scenario's step (default); "
        "monolithic: each run on the adaptive oracle, a diverged run is a row "
        "(for large initial errors, docs/comparison.md)",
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
    _workers(sw, "runs at once, one process each of a local Dask cluster (default: one per core)")
    sw.add_argument(
        "--resume",
        action="store_true",
        help="go on from the runs a stopped sweep left in DIR/runs.jsonl (every finished "
        "run is written there as it comes; those are not run again)",
    )
    sw.add_argument(
        "--table",
        default=None,
        metavar="CSV",
        help="make the figures again from a results.csv of this sweep",
    )


def _engine(p: argparse.ArgumentParser, help_: str, *, default: str | None = "") -> None:
    """``--engine``: the one set of :data:`ENGINES` in every command; the ones this command
    runs (:data:`COMMAND_ENGINES`, the first its default) are checked after parsing."""
    own = COMMAND_ENGINES[p.prog.removeprefix("ftcf ")]
    p.add_argument(
        "--engine",
        default=own[0] if default == "" else default,
        choices=ENGINES,
        metavar="{" + ",".join(own) + "}",
        help=help_,
    )


def check_engine(p: argparse.ArgumentParser, args) -> None:
    """An engine of :data:`ENGINES` that this command does not run: one line, exit 2."""
    own = COMMAND_ENGINES.get(args.command)
    engine = getattr(args, "engine", None)
    if own and engine is not None and engine not in own:
        sub = next(a for a in p._subparsers._group_actions if a.dest == "command")
        sub.choices[args.command].error(
            f"--engine {engine} is not one this command runs; it runs {', '.join(own)}"
        )


def _scenario_values(p: argparse.ArgumentParser, *, stop_time: bool = True) -> None:
    """The scenario's values set from the command line, as fmpy's and fmusim's options:
    ``--start-value TABLE.KEY VALUE`` (repeatable), ``--stop-time``, ``--step-size``."""
    p.add_argument(
        "--start-value",
        nargs=2,
        action="append",
        metavar=("TABLE.KEY", "VALUE"),
        help="set a scenario value before it is checked (repeatable): any key of the "
        "scenario file, e.g. controller.c1 30, plant.parameters.k0 0.4, "
        "experiment.stop_time 5 (VALUE read as TOML: 30, [1, 2], sine)",
    )
    if stop_time:
        p.add_argument(
            "--stop-time",
            dest="set_stop_time",
            type=_positive_seconds,
            default=None,
            metavar="T",
            help="the scenario's experiment.stop_time (simulate to T)",
        )
    p.add_argument(
        "--step-size",
        type=_positive_seconds,
        default=None,
        metavar="H",
        help="the scenario's experiment.step: the communication step",
    )


def _json(p: argparse.ArgumentParser, help_: str) -> None:
    p.add_argument("--json", action="store_true", help=help_)


def _workers(p: argparse.ArgumentParser, help_: str) -> None:
    """``--workers N``: in every command, how many processes run simulations at once."""
    p.add_argument("--workers", type=_positive_int, default=None, metavar="N", help=help_)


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


def _out_folder(p: argparse.ArgumentParser, default: str, writes: str = "") -> None:
    """``--out DIR``, a sub-command's output folder, with its default in the help."""
    help_ = f"output folder (default: {default})" + (f": writes {writes}" if writes else "")
    p.add_argument("--out", default=default, metavar="DIR", help=help_)
