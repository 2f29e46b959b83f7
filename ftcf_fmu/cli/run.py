"""``ftcf run`` and ``ftcf build``/``scenarios``: run scenarios on an engine, write
the records and the run's JSON."""

from __future__ import annotations

import json
import math
import os
import sys
import warnings
import zipfile
from pathlib import Path

import numpy as np

from ftcf_fmu.cli.common import EXIT_BAD_INPUT, EXIT_RUN_FAILED, _BadInput, _orders, start_values
from ftcf_fmu.engines.fmu_files import check_fmu_file
from ftcf_fmu.errors import (
    ConditionWarning,
    FmuFileError,
    FtcfError,
    ParameterError,
    SimulationError,
)
from ftcf_fmu.metrics import summary


def _build(args) -> int:
    from ftcf_fmu.fmu.build import build_all  # deferred: 17 ms at start-up
    from ftcf_fmu.fmu.validation import validate  # deferred: 2 ms at start-up
    from ftcf_fmu.paths import fmu_dir  # deferred: 12 ms at start-up

    paths = build_all(
        args.out or fmu_dir(),
        _orders(args.order),
        link_libpython=args.link_libpython,
        native=not args.no_native,
        platforms=args.platforms,
    )
    bad = 0
    for p in paths:
        problems = validate(p)  # fmpy's validate_fmu, its name check made fast
        for problem in problems:
            print(f"ftcf: error: {p}: {problem}", file=sys.stderr)
        bad += bool(problems)
    return EXIT_RUN_FAILED if bad else 0


def _scenarios(args) -> int:
    """One line per packaged scenario and sweep: its name and description (``--json``:
    one JSON object with the folder and a list of ``{kind, name, description, path}``)."""
    import tomllib  # deferred: 4 ms at start-up

    from ftcf_fmu.scenario import SCENARIO_DIR, packaged_scenarios  # deferred: 12 ms at start-up

    rows = []
    for sweeps in (False, True):
        for name, path in packaged_scenarios(sweeps=sweeps).items():
            try:
                desc = str(tomllib.loads(path.read_text(encoding="utf-8")).get("description", ""))
            except (OSError, ValueError):
                desc = "(not readable as TOML: ftcf check names the problem)"
            kind = "sweep" if sweeps else "scenario"
            rows.append({"kind": kind, "name": name, "description": desc, "path": str(path)})
    if getattr(args, "json", False):
        print(json.dumps({"folder": str(SCENARIO_DIR), "scenarios": rows}, indent=2))
        return 0
    for r in rows:
        print(f"{r['kind']:<9} {r['name']:<28} {r['description']}")
    print(f"# in {SCENARIO_DIR}; run one with: ftcf run NAME (a sweep: ftcf sweep NAME)")
    return 0


def _run(args) -> int:
    try:
        _resolve_method(args)
        scenarios = _run_scenarios(args)
        for sc in scenarios:  # refused before any run
            _rows_every(args.output_interval, sc.experiment.step)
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
        # a claim that does not hold: exit 1
        every = _rows_every(args.output_interval, sc.experiment.step)
        if _write_run(traj, sc, out, csv=not args.no_csv, every=every) is False:
            _first_run_help(sc, traj, diverged=False)
            status = EXIT_RUN_FAILED
    return status


def _first_run_help(sc, traj, *, diverged: bool) -> None:
    """A run that diverged or missed its claim: when and where (time, state, |u|), and
    the command that tunes the gains on this plant (stderr, after the run's own line)."""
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
    from ftcf_fmu.studies.start import law_gains_stated  # deferred: 18 ms at start-up

    given = law_gains_stated(sc)
    gains = "its [controller] gains" if given else "the default gains (the paper's)"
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
    own = {"monolithic": "cvode", "me": "cvode"}
    if args.method is not None:
        if args.engine not in own:
            raise _BadInput(
                f"--method {args.method} is for --engine monolithic or me (the "
                f"{args.engine} engine has its own integration)"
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
    from ftcf_fmu.scenario import load_scenario  # deferred: 12 ms at start-up

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConditionWarning)
        scenarios = [load_scenario(s, start_values=start_values(args)) for s in args.scenarios]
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
    from ftcf_fmu.engines.cosim import check_scenario_fmus  # deferred: 29 ms at start-up
    from ftcf_fmu.fmu.build import (  # deferred: 17 ms at start-up
        ensure_fmus,
        ensure_plant_fmus,
        scenario_fmu_ids,
    )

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
        from ftcf_fmu.engines.cosim import simulate_cosim  # deferred: 29 ms at start-up

        return simulate_cosim(
            sc,
            algorithm=args.algorithm,
            fmus=fmus,
            native=args.native,
            call_timeout=args.call_timeout,
            on_hang=_hang_handler(out, sc),
        )
    if args.engine == "me":
        from ftcf_fmu.engines.modelexchange import simulate_me  # deferred: 36 ms at start-up

        return simulate_me(sc, fmus=fmus, method=args.method)
    from ftcf_fmu.engines.monolithic import simulate_monolithic  # deferred: 20 ms at start-up

    return simulate_monolithic(sc, progress=None, method=args.method)


def _rows_every(interval: float | None, h: float) -> int:
    """``--output-interval`` as a number of communication steps ``h`` (a whole multiple
    of it, else a ParameterError naming both)."""
    if interval is None:
        return 1
    k = round(interval / h)
    if k < 1 or abs(k * h - interval) > 1e-9 * max(interval, h):
        raise ParameterError(
            f"--output-interval {interval:g} is not a whole multiple of the step {h:g}"
        )
    return k


def _write_run(traj, sc, out: Path, *, csv: bool = True, every: int = 1) -> bool | None:
    """The run's CSV (unless ``csv`` is false) and JSON (its summary), and its one line
    on stdout; whether the claim holds (None: no claim, or its window is past the run's
    end)."""

    band, after = sc.band, sc.after
    summ = summary(traj, band=band, after=after) | {"partial": False}
    summ["scenario_file"] = str(Path(sc.path).resolve()) if sc.path else None
    summ |= run_record(sc, traj)
    js, path = out / f"{sc.name}.json", out / f"{sc.name}.csv"
    wrote = f"{path} and {js}"
    if csv:
        traj.write_csv(path, every=every)
    else:  # an earlier run's CSV would not be this run's: it goes, as a run replaces it
        wrote = f"{js} (no CSV{', removed the earlier one' if path.is_file() else ''})"
        path.unlink(missing_ok=True)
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
    print(f"{sc.name}: {window}, {settled}; wrote {wrote}")
    return None if m != m or sc.claim is None else bool(summ["claim_holds"])


def fmu_summary(path) -> str:
    """``ftcf check X.fmu``: what an FMU offers as a plant (its FMI version and tool, its
    interfaces and what each engine does with them, its states, its Real outputs and
    inputs with their start values, its parameters); a file that is not a loadable FMU is
    an FmuFileError naming it."""

    path = Path(path)
    try:
        if not path.is_file() or not zipfile.is_zipfile(path):
            raise FmuFileError(f"{path}: not an FMU (no such file, or not a zip archive)")
        from fmpy import read_model_description  # deferred: fmpy, 40 ms at start-up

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
    from fmpy import read_model_description  # deferred: fmpy, 36 ms at start-up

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
    try:
        written = json.loads(js.read_text()).get("scenario_file")
    except (OSError, ValueError, AttributeError):
        return None
    mine = str(Path(sc.path).resolve()) if sc.path else None
    return written if written and mine and written != mine else None


def _hang_handler(out: Path, sc):
    """What ``ftcf run`` does when an FMU call hangs (the master's watchdog calls it from
    its thread): name the scenario, instance, call and time, write the partial result,
    and end the process with exit code 1. The hung FMU cannot be freed (its call never
    returns) and the scenarios after this one do not run; both are said."""

    def on_hang(exc) -> None:

        from ftcf_fmu.engines.cosim import trajectory_from_record  # deferred: 29 ms at start-up
        from ftcf_fmu.engines.master import CosimError  # deferred: 11 ms at start-up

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
    from ftcf_fmu.trajectory import Trajectory  # deferred: 1 ms at start-up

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


def _needs_fmus(args) -> bool:
    """The commands that run the default FMU folder's FMUs (``ftcf run`` builds for its
    own scenarios' orders and checks every file first)."""
    if args.command in ("cross-check", "sweep"):  # export-ssp, container: theirs, after
        # their refusals (a Model Exchange plant is refused before anything is built)
        return True
    return args.command in ("reproduce", "compare") and getattr(args, "engine", "") == "cosim"


def _build_notice(line: str) -> None:
    """The build's progress on stderr: one line when it starts, one per FMU."""
    print(f"ftcf: {line}", file=sys.stderr, flush=True)


def _engine_can_run(sc, engine: str | None, native: bool = False) -> None:
    """Refuse (ScenarioError) a scenario the engine of ``ftcf run`` cannot run, before
    anything runs: the continuous-time engines take no noise and no controller period,
    and the continuous-time engines do not take the law on the output yet (docs/law.md
    §9.5)."""
    if engine in ("monolithic", "me"):
        sc.require_full_state(f"{engine} engine")
    if native:
        from ftcf_fmu.engines.cosim import require_native_output  # deferred: 29 ms at start-up

        require_native_output(sc.controller)
    if engine in ("monolithic", "me"):
        sc.require_continuous_loop(f"{engine} engine")
    if engine == "monolithic":
        sc.require_equations("the monolithic engine")
    elif engine == "me":  # a plant FMU with a Model Exchange interface takes the plant's place
        from ftcf_fmu.engines.modelexchange import require_me_plant  # deferred: 36 ms at start-up

        require_me_plant(sc)
