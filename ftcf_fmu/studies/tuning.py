"""One tuning method for every controller.

The question a control engineer asks is "is the law good?", not "are the paper's gains
good?": every controller gets its gains from the same optimiser, the same cost and the
same budget.

Cost. Over a set of scenarios (the paper's cases, say), the mean of ``IAE_s /
IAE_ref_s``, the IAE of ``|x1 - xd|`` relative to the paper's law at the paper's gains
on the same scenario (so every case weighs the same). Budget: on every scenario the
peak ``|u|`` and the total variation of ``u`` (its chattering) may not exceed the paper
law's, which is what the paper's own gains spend. A candidate over the budget costs
``PENALTY`` plus its relative excess (so the optimiser still sees which way is in); one
that diverges costs ``DIVERGED``.

Optimiser. :func:`scipy.optimize.differential_evolution`: maintained, global (the cost
has plateaus and kinks: the budget, divergence), needs no gradient, takes box bounds
and a seed (the result is reproducible: the same seed, the same gains), on the base-10
logarithm of each gain. The runs are the in-process sampled engine
(:mod:`ftcf_fmu.engines.sampled`, the co-simulation's semantics, the law's compiled C), the
one engine that runs every controller.

Search boxes (:data:`SEARCH`) stay within the stability conditions: the law's
``l_{m,1} > 1`` (docs/law.md §3: the paper's 0.15 breaks it), ``l_{m,2}, l_{m,3} > 0``,
positive filter, adaptation and observer gains; the finite-time law (74) is the same
with ``l_{m,3} = 0``; PID ``kp, ki, kd > 0``; ADRC ``w_cl, k_eso, b0 > 0``. The result
says which gains ended within 1 % (in log) of a bound of their box.
"""

from __future__ import annotations

import atexit
import functools
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ftcf_fmu import metrics
from ftcf_fmu.errors import ConditionWarning, ParameterError, ScenarioError, SimulationError
from ftcf_fmu.scenario import Scenario, load_scenario, replace_scenario_text
from ftcf_fmu.studies.search import Generations, evolve, identity, read_checkpoint

__all__ = [
    "SEARCH",
    "CandidateCost",
    "FairTuning",
    "dask_map",
    "fair_tune",
    "fair_tune_files",
    "process_map",
    "read_checkpoint",
    "reference_figures",
    "write_gains",
]

#: log10 search boxes of the tuned gains, per controller (a gain applies to every step
#: m of the law, or to every filter).
SEARCH: dict[str, dict[str, tuple[float, float]]] = {
    "paper": {
        "l1": (1.01, 20.0),
        "l2": (0.1, 50.0),
        "l3": (0.1, 50.0),
        "c1": (1.0, 200.0),
        "c2": (1.0, 2000.0),
        "r1": (0.01, 5.0),
        "varsigma": (0.05, 50.0),
    },
    "finite_time": {
        "l1": (1.01, 20.0),
        "l2": (0.1, 50.0),
        "c1": (1.0, 200.0),
        "c2": (1.0, 2000.0),
        "r1": (0.01, 5.0),
        "varsigma": (0.05, 50.0),
    },
    "pid": {"kp": (0.1, 5000.0), "ki": (0.01, 50000.0), "kd": (0.01, 500.0)},
    "adrc": {"w_cl": (0.1, 200.0), "k_eso": (1.0, 20.0), "b0": (0.2, 5.0)},
}
#: The differentiator's gains, tuned too where the law runs on the output only
#: (``measurement = "output"``, docs/law.md §9): log10 boxes as :data:`SEARCH`'s.
OUTPUT_SEARCH: dict[str, tuple[float, float]] = {
    "bandwidth": (5.0, 2000.0),
    "lipschitz": (0.1, 1000.0),
}
PENALTY = 1e3
DIVERGED = 1e6


@dataclass(frozen=True)
class FairTuning:
    """The result of :func:`fair_tune`."""

    kind: str
    values: dict[str, float]
    cost: float
    #: per scenario: IAE, peak |u|, TV(u) of the tuned controller and of the reference
    per_scenario: dict[str, dict[str, float]]
    at_bound: tuple[str, ...]
    evaluations: int
    seed: int
    within_budget: bool


def reference_figures(
    scenarios, *, stop_time=None, starts=frozenset()
) -> dict[str, dict[str, float]]:
    """IAE, peak |u| and TV(u) of the paper's law at the paper's gains (a user's
    scenario: its own gains), per scenario: the cost's normalisation (``iae``), and the
    budget every candidate keeps to (``peak_u``, ``tv_u``; ``budget`` says where it comes
    from, :func:`budget`), and the claim's figure (``claim_error``, NaN where not
    judged). Where those gains diverge, the normalisation is the IAE of ``xd`` itself
    (x1 held at 0), and ``"diverged": True`` says so: a plant whose first run diverged
    can still be tuned. ``starts``: the names of the scenarios whose gains are a start
    from the plant (:mod:`ftcf_fmu.studies.start`), which the budget names so."""
    from ftcf_fmu.engines.sampled import simulate_sampled  # deferred: 18 ms at start-up

    out = {}
    for sc in scenarios:
        whose = "the starting point's gains" if sc.name in starts else "the scenario's own gains"
        try:
            tr = simulate_sampled(sc, stop_time=stop_time)
        except SimulationError:
            tr = None
        if tr is None or not np.isfinite(_figures(tr)["iae"]):
            exp = sc.experiment
            t_end = exp.stop_time if stop_time is None else float(stop_time)
            t = np.linspace(exp.start_time, t_end, 2001)
            xd = np.array([sc.reference.scalar(v)[0] for v in t])
            own = {"iae": max(metrics.iae(t, xd), 1e-12), "peak_u": math.inf, "tv_u": math.inf}
            out[sc.name] = own | budget(sc, own, None, whose=whose) | {"diverged": True}
            continue
        own = _figures(tr) | {"claim_error": _claim_error(sc, tr)}
        out[sc.name] = own | budget(sc, own, tr, whose=whose)
    return out


def _claim_error(sc: Scenario, tr) -> float:
    """The claim's figure of ``tr``: max |x1 - xd| in its window (NaN: no claim, or the
    run ends before the window)."""
    if sc.claim is None or tr.time[-1] < sc.claim.after:
        return math.nan
    return metrics.max_abs_after(tr.time, tr.error, sc.claim.after)


def budget(sc: Scenario, own: dict, tr, *, whose: str = "the scenario's own gains") -> dict:
    """The actuator budget of a tuning on ``sc``: ``peak_u`` and ``tv_u`` (inf: none) and
    ``budget``, where they come from, in this order: the ``[tuning]`` table's
    ``peak_u``/``tv_u``; the actuator's limit (``[loop] u_max``, or the law's
    ``[controller] u_max``) as the peak; the starting gains' (``whose``: the scenario's
    own, or a start from the plant) peak |u| and TV(u) where they meet its claim (or it
    has none, or the run ends before its window): the fair comparison of
    docs/comparison.md; else none. Gains too weak for their plant (a gravity load they
    cannot hold) would make their own |u| a budget no candidate strong enough fits in:
    the tuner must be able to go beyond its start."""
    t = sc.tuning
    if t.stated:
        peak, tv = t.peak_u or math.inf, t.tv_u or math.inf
        _holds(sc, peak, f"[tuning] peak_u = {peak:g}")
        return {"peak_u": peak, "tv_u": tv, "budget": "stated in [tuning]"}
    limit = sc.loop.u_max or (sc.controller.u_max if math.isfinite(sc.controller.u_max) else None)
    if limit:
        _holds(sc, limit, f"the actuator limit u_max = {limit:g}")
        return {"peak_u": float(limit), "tv_u": math.inf, "budget": f"the actuator limit {limit:g}"}
    own_budget = {"peak_u": own["peak_u"], "tv_u": own["tv_u"]}
    they = "the own gains" if whose == "the scenario's own gains" else whose
    if tr is None:
        return {"peak_u": math.inf, "tv_u": math.inf, "budget": f"none ({they} diverge)"}
    miss = own["claim_error"] if "claim_error" in own else _claim_error(sc, tr)
    if sc.claim is None or not miss >= sc.claim.band:  # NaN: the run ends before its window
        return own_budget | {"budget": whose}
    return {
        "peak_u": math.inf,
        "tv_u": math.inf,
        "budget": f"none ({they} miss the claim: {miss:.3g} >= band {sc.claim.band:g})",
    }


def _holds(sc: Scenario, peak: float, what: str) -> None:
    """A ParameterError where ``peak`` is below the |u| that holds the reference's values
    at rest (:meth:`plants.base.Plant.rest`; a plant with equations: an FMU's are not
    known here): no candidate within it could track."""
    if sc.plant_fmu is not None or not math.isfinite(peak):
        return
    r, plant = sc.reference, sc.make_plant()
    a = 0.0 if r.kind == "constant" else abs(r.amplitude)
    values = np.linspace(r.offset - a, r.offset + a, 41)
    need, at = max((abs(plant.rest(v)[1]), v) for v in values)
    if need > peak:
        raise ParameterError(
            f"scenario {sc.name!r}: {what} is below what holding the reference needs: "
            f"|u| = {need:.4g} holds x1 = {at:.4g} at rest (the tuner's budget must allow "
            f"at least that: raise it above {need:.4g})"
        )


def _figures(tr) -> dict[str, float]:
    return {
        "iae": metrics.iae(tr.time, tr.error),
        "peak_u": metrics.peak(tr.u),
        "tv_u": metrics.total_variation(tr.u),
    }


def _controller(kind: str, sc: Scenario, values: dict[str, float]):
    from ftcf_fmu.baselines import AdrcParams, PidParams  # deferred: 1 ms at start-up

    if kind in ("paper", "finite_time"):
        n = sc.n
        per_step = {k: [values[k]] * n for k in ("l1", "l2", "l3", "r1", "varsigma") if k in values}
        per_filter = {k: [values[k]] * (n - 1) for k in ("c1", "c2") if k in values}
        if kind == "finite_time":
            per_step["l3"] = [0.0] * n
        extra = {}
        diff = {k: values[k] for k in OUTPUT_SEARCH if k in values}
        if diff and sc.controller.measurement == "output":
            extra["differentiator"] = sc.controller.differentiator.as_dict() | diff
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConditionWarning)
            return sc.controller.replace(**per_step, **per_filter, **extra)
    if kind == "pid":
        return PidParams(kp=values["kp"], ki=values["ki"], kd=values["kd"])
    return AdrcParams(b0=values["b0"], w_cl=values["w_cl"], k_eso=values["k_eso"])


def fair_tune(
    kind: str,
    scenarios,
    *,
    seed: int = 1,
    maxiter: int = 30,
    popsize: int = 8,
    stop_time: float | None = None,
    reference: dict | None = None,
    evaluate=None,
    paths=None,
    progress=None,
    checkpoint=None,
    resume: bool = False,
    box: dict[str, tuple[float, float]] | None = None,
    tick=None,
) -> FairTuning:
    """Tune controller ``kind`` (a key of :data:`SEARCH`) on ``scenarios`` by the one
    method of the module docstring; returns the gains, the cost and the figures.

    ``stop_time`` shortens every run (tests); ``reference`` is
    :func:`reference_figures` when it was computed already.

    ``evaluate(fn, candidates)``: a map over one generation's candidates (a process pool,
    a Dask client: :func:`process_map`, :func:`dask_map`), which then run in parallel;
    ``paths`` are the scenario files (the candidates load them where they run). Without
    it every run is in this process, one after the other, and the optimiser updates its
    population after each (scipy's ``updating="immediate"``: the committed results);
    with it, after each generation (``"deferred"``, scipy's rule for parallel runs: the
    same seed gives the same gains whatever the number of workers, not the serial ones).

    ``progress(generation, maxiter, best_cost, runs)`` hears every generation, ``tick(runs)``
    every candidate run (every generation's, through ``evaluate``). ``box``: the search
    box of some gains, ``{name: (lo, hi)}``, in place of :data:`SEARCH`'s.
    ``checkpoint`` (a path): after every generation the whole state of the search is
    written there, atomically (:func:`read_checkpoint`: the population and its costs,
    the random generator's state, the generation and run counts, the best so far); with
    ``resume`` the search goes on from it and ends where the uninterrupted search ends, to
    the bit, with ``runs`` counting the whole search. A checkpoint of another tuning (the
    controller, the scenarios' files, the options, the package's version) or one that is
    not readable is refused (:class:`ParameterError` naming what differs); none at all
    starts the search from its first generation.
    """
    if kind not in SEARCH:
        raise ScenarioError(f"controller {kind!r} is not one of {', '.join(SEARCH)}")
    scenarios = list(scenarios)
    if kind == "adrc" and any(sc.n != 2 for sc in scenarios):
        raise ScenarioError(
            "the adrc baseline is for plants of order n = 2 (pyadrc implements first- and "
            "second-order ADRC only)"
        )
    ref = reference or reference_figures(scenarios, stop_time=stop_time)
    output = any(sc.controller.measurement == "output" for sc in scenarios)
    search = search_box(kind, box, output=output)
    names = list(search)
    bounds = [(math.log10(lo), math.log10(hi)) for lo, hi in search.values()]
    count = [0]
    cost, workers, updating = _cost_and_workers(
        kind, scenarios, names, ref, stop_time, evaluate, paths, count, tick
    )
    ident = identity(kind, search, seed, scenarios, popsize, stop_time, updating)
    init = "sobol" if popsize * len(names) >= 4 else "latinhypercube"
    gens = Generations(ident, maxiter, count, checkpoint, progress)
    state = read_checkpoint(checkpoint, ident) if resume and checkpoint is not None else None
    x = evolve(
        cost,
        bounds,
        seed=seed,
        maxiter=maxiter,
        popsize=popsize,
        init=init,
        workers=workers,
        updating=updating,
        generations=gens,
        state=state,
    )
    return _tuning(kind, scenarios, names, bounds, x, ref, stop_time, count[0], seed)


def _tuning(kind, scenarios, names, bounds, x, ref, stop_time, runs: int, seed) -> FairTuning:
    """The :class:`FairTuning` of the optimiser's best ``x`` (log10 of the gains): its
    runs' figures, the gains at a bound of the search, and whether it stayed within the
    reference's actuator budget."""
    values = {k: float(f"{10.0**v:.6g}") for k, v in zip(names, x, strict=True)}
    try:
        per = _runs(kind, scenarios, values, ref, stop_time)
    except (SimulationError, ValueError, ArithmeticError) as exc:
        raise SimulationError(
            f"fair-tune {kind}: every candidate diverged ({exc}); widen the "
            "search or check the plant"
        ) from None
    per_out = {s: {**per[s], **{f"ref_{k}": v for k, v in ref[s].items()}} for s in per}
    at = tuple(
        k
        for k, v, (lo, hi) in zip(names, x, bounds, strict=True)
        if min(v - lo, hi - v) < 0.01 * (hi - lo)
    )
    within = all(
        per[s]["peak_u"] <= ref[s]["peak_u"] * (1 + 1e-9)
        and per[s]["tv_u"] <= ref[s]["tv_u"] * (1 + 1e-9)
        for s in per
    )
    return FairTuning(kind, values, _cost(per, ref), per_out, at, runs, seed, within)


def search_box(
    kind: str, box: dict | None = None, *, output: bool = False
) -> dict[str, tuple[float, float]]:
    """The search box of ``kind``'s gains: :data:`SEARCH`'s (and with ``output``, a law on
    the output only, :data:`OUTPUT_SEARCH`'s), with ``box``'s gains in place (those it
    has; a ParameterError names one with ``lo >= hi`` or not above 0)."""
    out = dict(SEARCH[kind])
    if output and kind in ("paper", "finite_time"):
        out |= OUTPUT_SEARCH
    for name, (lo, hi) in (box or {}).items():
        if name not in out:
            continue
        if not (0 < lo < hi < math.inf):
            raise ParameterError(f"--bounds {name}={lo:g}:{hi:g}: needs 0 < LO < HI")
        out[name] = (float(lo), float(hi))
    return out


def _cost_and_workers(kind, scenarios, names, ref, stop_time, evaluate, paths, count, tick=None):
    """The optimiser's cost, ``workers`` and ``updating`` (:func:`fair_tune`'s docstring):
    every candidate in this process, or each generation's through ``evaluate``;
    ``count[0]`` counts the candidates run."""
    if evaluate is None:

        def cost(z) -> float:
            count[0] += 1
            c = _candidate_cost(kind, scenarios, names, z, ref, stop_time)
            if tick is not None:
                tick(count[0])
            return c

        return cost, 1, "immediate"
    if paths is None:
        raise ScenarioError("fair_tune: evaluate needs the scenario files (paths)")
    cost = CandidateCost(kind, tuple(str(p) for p in paths), tuple(names), ref, stop_time)

    def workers(fn, candidates):
        candidates = list(candidates)
        count[0] += len(candidates)
        out = list(evaluate(fn, candidates))
        if tick is not None:
            tick(count[0])
        return out

    return cost, workers, "deferred"


def _runs(kind, scenarios, values, ref, stop_time) -> dict:
    """IAE, peak |u| and TV(u) of ``kind`` with ``values`` on every scenario."""
    from ftcf_fmu.engines.sampled import simulate_sampled  # deferred: 18 ms at start-up
    from ftcf_fmu.studies.compare import sampled_controller  # deferred: 21 ms at start-up

    per = {}
    for sc in scenarios:
        ctrl = sampled_controller(_controller(kind, sc, values), sc.n)
        limit = 10 * ref[sc.name]["peak_u"]  # far over the budget: stop early
        tr = simulate_sampled(
            sc,
            controller=ctrl,
            stop_time=stop_time,
            abort_above=limit if math.isfinite(limit) else None,
        )
        per[sc.name] = _figures(tr)
        if sc.claim is not None:  # the claim's figure (NaN: the run ends before its window)
            per[sc.name]["claim_error"] = _claim_error(sc, tr)
    return per


def _candidate_cost(kind, scenarios, names, z, ref, stop_time) -> float:
    values = {k: float(10.0**v) for k, v in zip(names, z, strict=True)}
    try:
        per = _runs(kind, scenarios, values, ref, stop_time)
    except (SimulationError, ValueError, ArithmeticError):
        return DIVERGED
    return _cost(per, ref)


@functools.lru_cache(maxsize=8)
def _loaded(paths: tuple[str, ...]):
    """The scenarios of ``paths``, loaded once per process (a worker's candidates)."""

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        return [load_scenario(p) for p in paths]


@dataclass(frozen=True)
class CandidateCost:
    """One candidate's cost where it runs (a worker process, a Dask worker): picklable,
    it loads the scenario files there once (:func:`_loaded`)."""

    kind: str
    paths: tuple[str, ...]
    names: tuple[str, ...]
    ref: dict
    stop_time: float | None

    def __call__(self, z) -> float:
        return _candidate_cost(
            self.kind, _loaded(self.paths), self.names, z, self.ref, self.stop_time
        )


def process_map(jobs: int):
    """An ``evaluate`` of :func:`fair_tune` over ``jobs`` processes (spawned: nothing
    inherited, each loads the FMUs of its own runs); the pool is made at the first
    generation and lives while the returned function does."""
    import multiprocessing  # deferred: 9 ms at start-up
    from concurrent.futures import ProcessPoolExecutor  # deferred: 9 ms at start-up

    pool = []

    def evaluate(fn, candidates):
        if not pool:
            ctx = multiprocessing.get_context("spawn")
            pool.append(
                ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_quiet_exit)
            )
        return list(pool[0].map(fn, candidates))

    evaluate.close = lambda: pool and pool[0].shutdown()
    return evaluate


def _quiet_exit() -> None:
    """A worker ends with ``os._exit`` once its work is done: a plain pythonfmu plant FMU
    (a user's, without this project's fixes) can abort the interpreter's finalization
    after its instances were freed ("corrupted double-linked list", measured on
    examples/dc_motor_fmu.py's FMU); the results are back by then."""
    atexit.register(os._exit, 0)


def dask_map(address: str, *, timeout: float = 10.0):
    """An ``evaluate`` of :func:`fair_tune` on the existing Dask cluster at ``address``
    (the ``distributed`` the sweeps use); a scheduler that cannot be reached is a
    :class:`~ftcf_fmu.errors.ScenarioError` naming the address."""
    from distributed import Client  # deferred: distributed, 267 ms at start-up

    try:
        client = Client(address, timeout=timeout)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ScenarioError(
            f"--scheduler {address}: the Dask scheduler cannot be reached "
            f"({type(exc).__name__}: {exc}); start one (`dask scheduler`, "
            "then `dask worker ADDRESS`) or drop --scheduler to run on "
            "this machine's cores"
        ) from None

    def evaluate(fn, candidates):
        return client.gather(client.map(fn, list(candidates), pure=False))

    evaluate.close = client.close
    return evaluate


def _cost(per: dict, ref: dict) -> float:
    excess = 0.0
    for s, f in per.items():
        excess += max(0.0, f["peak_u"] / ref[s]["peak_u"] - 1.0)
        excess += max(0.0, f["tv_u"] / ref[s]["tv_u"] - 1.0)
    iae = float(np.mean([f["iae"] / ref[s]["iae"] for s, f in per.items()]))
    if not math.isfinite(iae):
        return DIVERGED
    return PENALTY + excess if excess > 0 else iae


def _tune_files(kind, paths, kwargs) -> FairTuning:
    """:func:`fair_tune` on the scenario files ``paths`` (a worker process's task)."""

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        scenarios = [load_scenario(p) for p in paths]
        return fair_tune(kind, scenarios, **kwargs)


def fair_tune_files(
    kinds,
    paths,
    *,
    workers: int = 1,
    evaluate=None,
    progress=None,
    checkpoints=None,
    resume: bool = False,
    tick=None,
    **kwargs,
):
    """:func:`fair_tune` of each controller of ``kinds`` on the scenario files ``paths``,
    yielding ``(kind, FairTuning)`` in the order of ``kinds``; with ``workers > 1`` the
    controllers are tuned in that many processes at once (each tuning is the same
    seeded computation, so the results are those of one process, to the bit).

    ``evaluate`` (candidate runs in parallel: :func:`process_map`, :func:`dask_map`):
    the controllers one after the other, each generation's runs at once.
    ``progress(kind, generation, maxiter, best_cost, runs)``; ``checkpoints(kind)``: the
    checkpoint file of each controller (with ``resume``: see :func:`fair_tune`)."""
    kinds, paths = list(kinds), [str(p) for p in paths]

    def options(kind):
        kw = dict(kwargs, checkpoint=checkpoints(kind) if checkpoints else None, resume=resume)
        return kw

    if evaluate is not None or workers <= 1 or len(kinds) <= 1:
        for kind in kinds:
            kw = options(kind)
            if evaluate is not None:
                kw |= {"evaluate": evaluate, "paths": paths}
            if progress is not None:
                kw["progress"] = functools.partial(progress, kind)
            if tick is not None:
                kw["tick"] = functools.partial(tick, kind)
            yield kind, _tune_files(kind, paths, kw)
        return
    import multiprocessing  # deferred: 9 ms at start-up
    from concurrent.futures import ProcessPoolExecutor  # deferred: 9 ms at start-up

    ctx = multiprocessing.get_context("spawn")  # nothing inherited: loaded FMUs, threads
    with ProcessPoolExecutor(max_workers=min(workers, len(kinds)), mp_context=ctx) as pool:
        futures = [pool.submit(_tune_files, kind, paths, options(kind)) for kind in kinds]
        for kind, f in zip(kinds, futures, strict=True):
            yield kind, f.result()


def write_gains(path, kind: str, values: dict, *, what: str = "the tuned gains") -> None:
    """Write tuned gains into the scenario file ``path``, keeping every other line and
    comment (tomlkit): the law's (``paper``, ``finite_time``: ``l3 = 0``) into
    ``[controller]`` (a list, ``state_gain``, as a list), a baseline's into
    ``[baselines.<kind>]``. The file is replaced atomically, and only after the new text
    loads as a scenario (else a ScenarioError naming ``what``)."""
    import tomlkit  # deferred: tomlkit, 7 ms at start-up

    path = Path(path)
    doc = tomlkit.parse(path.read_text(encoding="utf-8"))
    if kind in ("paper", "finite_time"):
        table = doc.setdefault("controller", tomlkit.table())
        for k, v in values.items():
            if k in OUTPUT_SEARCH:  # the differentiator's, in its own table
                table.setdefault("differentiator", tomlkit.table())[k] = float(v)
            else:
                table[k] = [float(e) for e in v] if isinstance(v, (list, tuple)) else float(v)
        if kind == "finite_time":
            table["l3"] = 0.0
    else:
        base = doc.setdefault("baselines", tomlkit.table())
        table = base.setdefault(kind, tomlkit.table())
        for k, v in values.items():
            table[k] = float(v)
    replace_scenario_text(path, tomlkit.dumps(doc), what)
