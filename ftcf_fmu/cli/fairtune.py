"""``ftcf fair-tune``: tune every controller by one method, say what it will cost and how
it goes, write the gains, and end with the claim's figure of what it wrote (docs/cli.md).
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from ftcf_fmu.cli.common import EXIT_RUN_FAILED, _load_quiet
from ftcf_fmu.errors import FtcfError, ParameterError

#: The table every fair-tune prints (terminal and fair_tuning.md alike).
_HEADER = [
    "| controller | tuned gains | cost (mean IAE / start's) | within budget (from) | at a "
    "bound of the box | claim (max \\|x1 - xd\\| after, band) |",
    "|---|---|---:|---|---|---|",
]


def _say(line: str) -> None:
    print(f"ftcf: fair-tune {line}", file=sys.stderr, flush=True)


def parse_bounds(texts, kinds) -> dict[str, tuple[float, float]]:
    """``--bounds NAME=LO:HI ...``: the gains' new search boxes. A name no controller of
    ``kinds`` tunes, or a box that is not ``0 < LO < HI``, is a ParameterError naming it
    and what is allowed."""
    from ftcf_fmu.studies.tuning import OUTPUT_SEARCH, SEARCH  # deferred: 21 ms at start-up

    names = sorted({g for k in kinds for g in SEARCH[k]} | set(OUTPUT_SEARCH))
    out = {}
    for text in texts or ():
        name, _, box = str(text).partition("=")
        lo, _, hi = box.partition(":")
        try:
            lo_v, hi_v = float(lo), float(hi)
        except ValueError:
            lo_v = hi_v = math.nan
        if name not in names:
            raise ParameterError(
                f"--bounds {text}: {name!r} is not a gain of {', '.join(kinds)}; the gains "
                f"are {', '.join(names)}"
            )
        if not (0 < lo_v < hi_v < math.inf):
            raise ParameterError(f"--bounds {text}: needs NAME=LO:HI with 0 < LO < HI")
        out[name] = (lo_v, hi_v)
    return out


def _options(args) -> tuple[list, int, int, dict]:
    """fair-tune's checked options: ``(scenarios, workers, jobs, box)``; a ParameterError
    names the option and what it allows."""
    from ftcf_fmu.studies.tuning import SEARCH  # deferred: 21 ms at start-up

    for name in args.controllers:
        if name not in SEARCH:
            raise ParameterError(f"controller {name!r} is not one of {', '.join(SEARCH)}")
    box = parse_bounds(args.bounds, args.controllers)
    # the controllers are tuned side by side, one process each (the results do not
    # depend on how many: tests/test_tuning.py)
    workers = os.cpu_count() or 1
    if args.write and len(args.scenarios) != 1:
        raise ParameterError(f"--write takes one SCENARIO, got {len(args.scenarios)}")
    scenarios = [_load_quiet(s) for s in args.scenarios]
    fmu_plant = any(sc.plant_fmu is not None for sc in scenarios)
    jobs = args.workers if args.workers is not None else (workers if fmu_plant else 1)
    if fmu_plant:
        workers = 1  # a user's plant FMU stays in this process (its binary's one interpreter)
    return scenarios, workers, jobs, box


def _evaluator(args, jobs: int):
    """Where fair-tune's runs go: a Dask scheduler, a process pool, or None (here)."""
    if args.scheduler:
        from ftcf_fmu.studies.tuning import dask_map  # deferred: 21 ms at start-up

        return dask_map(args.scheduler)
    if jobs > 1:
        from ftcf_fmu.studies.tuning import process_map  # deferred: 21 ms at start-up

        return process_map(jobs)
    return None


def _checkpoint(out: Path, kind: str) -> Path:
    return out / f"checkpoint_{kind}.json"


def _say_resume(args, out: Path) -> None:
    """``--resume``: which generation and file each controller's search goes on from (a
    checkpoint that is not whole is refused when its search starts, naming it)."""
    from ftcf_fmu.studies.tuning import read_checkpoint  # deferred: 21 ms at start-up

    for kind in args.controllers:
        cp = _checkpoint(out, kind)
        state = read_checkpoint(cp)
        if state is None:
            line = f"no checkpoint {cp}: its search starts at generation 1"
        else:
            line = (
                f"resuming after generation {state['generation']} of {args.maxiter} from "
                f"{cp} ({state['runs']} runs so far)"
            )
        _say(f"{kind}: {line}")


def _population(popsize: int, gains: int) -> int:
    """scipy's population for ``popsize`` per gain: Sobol's rounded up to a power of 2."""
    n = max(5, popsize * gains)
    return 2 ** math.ceil(math.log2(n)) if popsize * gains >= 4 else n


def _say_cost(args, box, seconds: float, jobs: int, output: bool) -> None:
    """The first line: how many runs each search makes at most, and how long that takes
    at the first run's pace (the start's own run, timed)."""
    from ftcf_fmu.studies.tuning import search_box  # deferred: 21 ms at start-up

    for kind in args.controllers:
        pop = _population(args.popsize, len(search_box(kind, box, output=output)))
        runs = pop * (args.maxiter + 1)
        est = runs * seconds / max(1, jobs)
        _say(
            f"{kind}: at most {runs} runs ({args.maxiter} generations of {pop}, and the "
            f"first); one run took {seconds:.3g} s: about {est / 60:.1f} min on {jobs} "
            f"process{'es' if jobs > 1 else ''}"
        )


def _ticker(maxiter: int):
    """fair-tune's progress: a bar per controller on a terminal, else one line per
    generation (a log, a CI job) and one a minute inside a generation."""
    start = time.monotonic()
    bars: dict = {}
    last = [start]

    def progress(kind, generation, total, best, runs):
        last[0] = time.monotonic()
        if sys.stderr.isatty():
            from tqdm import tqdm  # deferred: tqdm, 28 ms at start-up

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
        _say(
            f"{kind}: generation {generation}/{total}, best cost {best:.4g} "
            f"(1 = the starting gains), {runs} runs, {last[0] - start:.0f} s"
        )

    def tick(kind, runs):
        now = time.monotonic()
        if not sys.stderr.isatty() and now - last[0] >= 60:
            last[0] = now
            _say(f"{kind}: {runs} runs, {now - start:.0f} s (inside a generation)")

    return progress, tick


def _row(name: str, r, ref) -> str:
    gains = ", ".join(f"{k} = {v:.4g}" for k, v in r.values.items())
    where = "; ".join(sorted({str(f.get("budget", "")) for f in ref.values()}))
    claims = []
    for s, f in r.per_scenario.items():
        e = f.get("claim_error")
        if e is None or e != e:
            continue
        claims.append(f"{s} {e:.3e}")
    return (
        f"| {name} | {gains} | {r.cost:.4g} | {'yes' if r.within_budget else 'no'} "
        f"({where}) | {', '.join(r.at_bound) or 'none'} | {'; '.join(claims) or 'not judged'} |"
    )


def _fair_tune(args) -> int:
    from ftcf_fmu.studies.tuning import fair_tune_files  # deferred: 21 ms at start-up
    from ftcf_fmu.trajectory import Trajectory  # deferred: 1 ms at start-up

    scenarios, workers, jobs, box = _options(args)
    out = Path(args.out)
    if args.resume and args.write:
        return _write_from_checkpoints(args, scenarios, out)
    probes: dict = {}  # a plant FMU's probe, made once for its gains and its start
    scenarios = [_plant_gains(args, sc, probes) for sc in scenarios]
    starts = _starts(scenarios, probes)
    box = _start_box(starts, box)
    out.mkdir(parents=True, exist_ok=True)
    began = time.monotonic()
    ref = _reference(args, scenarios, starts)
    output = any(sc.controller.measurement == "output" for sc in scenarios)
    _say_cost(args, box, (time.monotonic() - began) / len(scenarios), jobs, output)
    _say_reference(ref, starts, box)
    if args.resume:
        _say_resume(args, out)
    evaluate = _evaluator(args, jobs)
    progress, tick = _ticker(args.maxiter)
    results, lines, written = {}, list(_HEADER), {}
    print("\n".join(_HEADER), flush=True)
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
            progress=progress,
            tick=tick,
            checkpoints=lambda kind: _checkpoint(out, kind),
            resume=args.resume,
            box=box,
        )
        for name, r in tuned:
            results[name] = dataclasses.asdict(r)
            lines.append(_row(name, r, ref))
            print(lines[-1], flush=True)
            if _tuned_against_start(args, name, r, ref, from_plant=bool(starts)):
                _write(args, name, r.values)
            elif args.write and name == "paper" and len(starts) == 1:
                start = next(iter(starts.values()))[0]
                _say("the starting point from the plant is better: its gains are written")
                _write(args, name, start.gains, what="the starting point's gains")
                written[name] = {"values": start.gains}  # what the verdict runs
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
    # with --write, the written gains on the scenario's own engine (the table has the
    # sampled engine's figure: the one the search saw)
    return _verdicts(args, scenarios, results | written, ref) if args.write else 0


def _tuned_against_start(args, kind: str, r, ref, *, from_plant: bool = False) -> bool:
    """Whether the tuned gains may be written: said plainly where they are worse than the
    scenario's own, or the start from the plant's (cost 1 by construction where those do
    not diverge)."""
    start_diverged = any(f.get("diverged") for f in ref.values())
    if r.cost > 1.0 and not start_diverged:
        start = "the starting point from the plant" if from_plant else "the scenario's own gains"
        left = "" if from_plant and kind == "paper" else "; SCENARIO is left as it is"
        print(
            f"ftcf: warning: fair-tune {kind}: the tuned gains cost {r.cost:.4g}, worse than "
            f"{start} (1 by construction): more generations or a larger population "
            "(--maxiter, --popsize) may find better ones" + (left if args.write else ""),
            file=sys.stderr,
        )
        return False
    return bool(args.write)


def _reference(args, scenarios, starts: dict) -> dict:
    """The reference figures (:func:`reference_figures`), a start's from its gains."""
    from ftcf_fmu.studies.tuning import reference_figures  # deferred: 21 ms at start-up

    return reference_figures(
        [starts[sc.name][1] if sc.name in starts else sc for sc in scenarios],
        stop_time=args.stop_time,
        starts=frozenset(starts),
    )


def _say_reference(ref: dict, starts: dict, box: dict) -> None:
    """Each start from the plant and the search box it gives; each scenario's budget,
    and a start's claim figure (after the reference ran: bad input is one line)."""
    from ftcf_fmu.studies.tuning import SEARCH  # deferred: 21 ms at start-up

    for s, (start, _) in starts.items():
        _say(f"{s} states no law gain: the starting point from the plant, {start.said()}")
    if starts and any(box.get(k, v) != v for k, v in SEARCH["paper"].items()):
        box_said = ", ".join(f"{k} {lo:.4g}..{hi:.4g}" for k, (lo, hi) in box.items())
        _say(f"search box from the plant's rate: {box_said}")
    for s, f in ref.items():
        if f.get("diverged"):
            print(
                f"ftcf: warning: fair-tune: the scenario's own gains diverge on {s}: the "
                "cost is normalised by the IAE of xd itself, without a |u| budget",
                file=sys.stderr,
            )
        _say(f"budget on {s}: {f['budget']} (peak |u| {f['peak_u']:.4g}, TV(u) {f['tv_u']:.4g})")
        if s in starts and math.isfinite(f.get("claim_error", math.nan)):
            band = starts[s][1].claim.band
            held = "pass" if f["claim_error"] < band else "fail"
            figure = f["claim_error"]
            _say(f"the starting point on {s}: claim figure {figure:.4g} ({held}, band {band:g})")


def _starts(scenarios, probes: dict) -> dict:
    """``{name: (Start, scenario with its gains)}`` for each scenario that states no law
    gain: the starting point from the plant (:mod:`ftcf_fmu.studies.start`), a plant
    FMU's from its probe in ``probes`` (made here where :func:`_plant_gains` made none)."""
    from ftcf_fmu.studies.start import (  # deferred: 12 ms at start-up
        law_gains_stated,
        starting_point,
    )

    out = {}
    for sc in scenarios:
        if law_gains_stated(sc):
            continue
        try:
            jac = None
            if sc.plant_fmu is not None:
                from ftcf_fmu.engines.probe import probe_plant_fmu  # deferred: 16 ms at start-up

                probe = probes.get(sc.name) or probe_plant_fmu(sc)
                jac = probe.jacobian[0][:, : sc.n]
            start = starting_point(sc, jacobian=jac)
        except (FtcfError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            _say(
                f"{sc.name} states no law gain and its time scale is not known ({exc}): "
                "the package's defaults (the paper's gains) are the starting point"
            )
            continue
        n = sc.n
        per = {k: [v] * (n - 1 if k in ("c1", "c2") else n) for k, v in start.gains.items()}
        out[sc.name] = (start, dataclasses.replace(sc, controller=sc.controller.replace(**per)))
    return out


def _start_box(starts: dict, box: dict) -> dict:
    """The search box of a tuning from the plant: :data:`SEARCH`'s scaled by each
    start's rate (the widest over the scenarios), ``--bounds`` over it."""
    from ftcf_fmu.studies.tuning import SEARCH  # deferred: 21 ms at start-up

    out: dict[str, tuple[float, float]] = {}
    for start, _ in starts.values():
        for name, (lo, hi) in start.box(SEARCH["paper"]).items():
            if name in out:
                lo, hi = min(lo, out[name][0]), max(hi, out[name][1])
            out[name] = (lo, hi)
    return out | box


def _plant_gains(args, sc, probes: dict):
    """A plant FMU whose scenario does not state its ``state_gain`` or ``input_gain``
    (they cannot be read from an FMU): the probe's estimates are the starting point,
    written into the scenario first with ``--write`` (the search's runs load the file),
    else said with what to do. Returns the scenario as the search will load it."""
    import tomllib  # deferred: 4 ms at start-up

    if sc.plant_fmu is None or sc.path is None:
        return sc
    told = tomllib.loads(Path(sc.path).read_text(encoding="utf-8")).get("controller", {})
    missing = [k for k in ("state_gain", "input_gain") if k not in told]
    if not missing or (sc.n == 1 and missing == ["state_gain"]):
        return sc
    from ftcf_fmu.engines.probe import probe_plant_fmu  # deferred: 13 ms at start-up

    try:
        probes[sc.name] = probe_plant_fmu(sc)
        g, b = probes[sc.name].gains()
    except FtcfError as exc:  # states it cannot set, a call that fails: the defaults stay
        _say(f"the probe could not estimate {sc.name}'s plant gains ({exc}); the defaults 1 stay")
        return sc
    if not (b > 0 and all(v > 0 for v in g)):
        _say(
            f"the probe's estimates for {sc.name} are not positive (state_gain {list(g)}, "
            f"input_gain {b:g}): not the law's class; the defaults 1 stay"
        )
        return sc
    values = {"state_gain": list(g), "input_gain": b}
    said = ", ".join(f"{k} = {values[k]}" for k in missing)
    if not args.write:
        _say(
            f"{sc.name} does not state its plant FMU's {' and '.join(missing)}; the probe "
            f"estimates {said}: add them to [controller] (or run with --write); the "
            "defaults 1 are tuned with"
        )
        return sc
    from ftcf_fmu.studies.tuning import write_gains  # deferred: 21 ms at start-up

    write_gains(sc.path, "paper", {k: values[k] for k in missing}, what="the probe's plant gains")
    _say(
        f"{sc.name}: the plant FMU's {said}, as the probe estimates them (ftcf check "
        f"--probe), written into {sc.path} as the starting point"
    )
    return _load_quiet(sc.path)


def _write(args, kind: str, values: dict, *, what: str | None = None) -> None:
    from ftcf_fmu.studies.tuning import write_gains  # deferred: 21 ms at start-up

    what = what or f"the tuned {kind} gains"
    write_gains(args.scenarios[0], kind, values, what=what)
    print(f"wrote {what} into {args.scenarios[0]}")


def _write_from_checkpoints(args, scenarios, out: Path) -> int:
    """``--resume --write``: each controller's best gains so far from its checkpoint,
    written without a run more; no checkpoint is bad input, the scenario untouched."""
    from ftcf_fmu.studies.tuning import read_checkpoint  # deferred: 21 ms at start-up

    found = {}
    for kind in args.controllers:
        state = read_checkpoint(_checkpoint(out, kind))
        if state is None:
            raise ParameterError(
                f"--resume --write: no checkpoint {_checkpoint(out, kind)} to write {kind}'s "
                "gains from (run fair-tune with --out there first; the scenario is untouched)"
            )
        found[kind] = state
    for kind, state in found.items():
        _say(
            f"{kind}: the best gains of generation {state['generation']} "
            f"({state['runs']} runs, cost {state['best_cost']:.4g}) from {_checkpoint(out, kind)}"
        )
        _write(args, kind, {k: float(f"{v:.6g}") for k, v in state["best"].items()})
    results = {k: {"values": s["best"]} for k, s in found.items()}
    return _verdicts(args, scenarios, results, None)


def _verdicts(args, scenarios, results: dict, ref) -> int:
    """The claim's figure of the tuned law on each scenario's own engine (the
    co-simulation master, as ``ftcf run``), pass or fail, and on a fail the cause:
    0 if every claim judged holds, else 1."""
    from ftcf_fmu.cli.tuneverdict import (
        verdict,  # deferred: a circle (tuneverdict imports this module)
    )

    status = 0
    for kind in ("paper", "finite_time"):
        if kind not in results:
            continue
        for sc in scenarios:
            held = verdict(args, sc, kind, results[kind], ref)
            status = status or (EXIT_RUN_FAILED if held is False else 0)
    return status
