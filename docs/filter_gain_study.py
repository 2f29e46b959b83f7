"""Tracking error against the command-filter gains c1, c2 (docs/law.md §6.3).

Regenerate the table in docs/filter-gains.md with:

    python docs/filter_gain_study.py scenarios/ex2_case1.toml > docs/filter-gains-ex2_case1.md
    python docs/filter_gain_study.py scenarios/third_order_diode.toml 10:25 20:100 40:400 \
        > docs/filter-gains-third_order_diode.md

A ``c1:c2`` argument replaces the default grid.

Each row is one monolithic run of the scenario (default: the paper's Example 2,
case 1) with c1 = c_{m,1} and c2 = c_{m,2} for every filter and everything else as
in the scenario file.
"""

from __future__ import annotations

import dataclasses
import sys
import time
import warnings

from ftcf_fmu.engines.monolithic import simulate_monolithic
from ftcf_fmu.errors import ConditionWarning, SimulationError
from ftcf_fmu.metrics import summary
from ftcf_fmu.scenario import load_scenario

GRID = [(0.002, 0.002), (1.0, 1.0)] + [
    (c1, c2) for c1 in (2.0, 5.0, 10.0, 20.0, 50.0) for c2 in (5.0, 25.0, 100.0)
]


def main(path: str = "scenarios/ex2_case1.toml", *pairs: str) -> None:
    warnings.simplefilter("ignore", ConditionWarning)
    sc = load_scenario(path)
    band, after = sc.claim.band, sc.claim.after
    print(f"Scenario `{sc.name}`, band {band:g}, window t >= {after:g} s.\n")
    print(
        "| c1 | c2 | max abs(x1 - xd), t >= 25 s | last t with abs(e) >= band (s) "
        "| max abs(pi_2 - vartheta_1), t >= 25 s | max abs(u) | wall time (s) |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|")
    grid = [tuple(float(v) for v in pair.split(":")) for pair in pairs] or GRID
    for c1, c2 in grid:
        run = dataclasses.replace(sc, controller=sc.controller.replace(c1=c1, c2=c2))
        t0 = time.perf_counter()
        try:
            tr = simulate_monolithic(run)
        except SimulationError as exc:
            print(f"| {c1:g} | {c2:g} | failed: {exc} | | | | |")
            continue
        wall = time.perf_counter() - t0
        m = summary(tr, band=band, after=after)
        late = tr.time >= after
        ferr = abs(tr.signals.pi[late, 0] - tr.signals.vartheta[late, 0]).max()
        ts = m["settling_time"]
        last_s = "not settled" if ts == float("inf") else f"{ts:.2f}"
        print(
            f"| {c1:g} | {c2:g} | {m['max_abs_error_after']:.3e} | {last_s} | {ferr:.1e} "
            f"| {m['max_abs_u']:.1f} | {wall:.1f} |",
            flush=True,
        )


if __name__ == "__main__":
    main(*sys.argv[1:])
