"""How ``ftcf fair-tune`` ends: the claim's figure of the tuned law on the scenario's own
engine (the co-simulation master, as ``ftcf run`` runs it), pass or fail, and on a fail
one line naming the likeliest cause and what to change (docs/own-plant.md, "Tune it")."""

from __future__ import annotations

import dataclasses
import math
import sys

from ftcf_fmu.cli.run import plant_time_unit
from ftcf_fmu.errors import FtcfError
from ftcf_fmu.metrics import max_abs_after


def _say(line: str) -> None:
    print(f"ftcf: fair-tune {line}", file=sys.stderr, flush=True)


def verdict(args, sc, kind: str, result: dict, ref: dict | None) -> bool | None:
    """Run ``sc`` with ``kind``'s tuned gains (``result["values"]``) on the co-simulation
    master and say the claim's figure; True or False whether the claim holds, None where
    it is not judged (no claim, or the run ends before its window)."""
    from ftcf_fmu.engines.cosim import simulate_cosim  # deferred: 20 ms at start-up
    from ftcf_fmu.fmu.build import (  # deferred: 19 ms at start-up
        ensure_fmus,
        ensure_plant_fmus,
        scenario_fmu_ids,
    )
    from ftcf_fmu.studies.tuning import _controller  # deferred: 16 ms at start-up

    tuned = dataclasses.replace(sc, controller=_controller(kind, sc, result["values"]))
    who = f"{kind}: {sc.name} with the tuned gains on the co-simulation master"
    try:
        fmus = ensure_fmus([sc.n], only=scenario_fmu_ids([sc]))
        ensure_plant_fmus(sc, fmus)
        tr = simulate_cosim(
            tuned, fmus=fmus, stop_time=args.stop_time, progress=False, log=lambda m: None
        )
    except FtcfError as exc:
        _say(f"{who}: the run failed: {exc}")
        _say(f"{kind}: why: {_cause(sc, kind, result, ref)}")
        return False
    if sc.claim is None:
        _say(f"{who}: no [claim] to judge it by")
        return None
    m = max_abs_after(tr.time, tr.error, sc.after)
    unit = plant_time_unit(sc)
    if m != m:
        _say(
            f"{who}: the run ends at {tr.time[-1]:g} {unit}, before the claim's window "
            f"(t >= {sc.after:g} {unit}): not judged"
        )
        return None
    holds = m < sc.band
    _say(
        f"{who}: max |x1 - xd| for t >= {sc.after:g} {unit} = {m:.3e} (band {sc.band:g}: "
        f"{'pass' if holds else 'fail'})"
    )
    if not holds:
        _say(f"{kind}: why: {_cause(sc, kind, result, ref)}")
    return holds


def _cause(sc, kind: str, result: dict, ref: dict | None) -> str:
    """The likeliest reason tuned gains miss the claim, and what to change."""
    from ftcf_fmu.studies.tuning import search_box  # deferred: 16 ms at start-up

    per = (result.get("per_scenario") or {}).get(sc.name, {})
    budget = (ref or {}).get(sc.name, {})
    for key, what in (("peak_u", "peak |u|"), ("tv_u", "TV(u)")):
        cap, got = budget.get(key, math.inf), per.get(key)
        if got is not None and math.isfinite(cap) and got >= 0.98 * cap:
            return (
                f"the budget binds: {what} {got:.4g} of {cap:.4g} ({budget.get('budget')}); "
                f"state a larger one in the scenario's [tuning] ({key} = ...)"
            )
    at = result.get("at_bound") or ()
    if at:
        box = search_box(kind)
        widen = " ".join(f"{g}={box[g][0]:g}:{10 * box[g][1]:g}" for g in at if g in box)
        return f"{', '.join(at)} ended at a bound of the search box: widen it (--bounds {widen})"
    if sc.controller.measurement == "output":
        return (
            "the law runs on y only, and its differentiator is not tuned: raise "
            "[controller.differentiator] bandwidth (docs/output-feedback.md)"
        )
    return (
        "the search found nothing better within its box and budget: more generations or a "
        "larger population (--maxiter, --popsize), or check that the plant is of the law's "
        "class (ftcf check --probe)"
    )
