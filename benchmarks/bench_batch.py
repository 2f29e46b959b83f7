"""Cost per run of the batch path as the batch grows, compiled and numpy.

    python benchmarks/bench_batch.py [--stop-time 2] [--runs-50s 200] [--only-50s]

Example 2 case 1, x1(0) drawn in [0, 2] and x2(0) in [-1, 1] (seed 0), fixed-step RK4
at h = 1 ms; prints the wall time per batch and per run for B = 1, 10, 100, 1000 on
the compiled loop (threads: one per core) and on the numpy pass, then the runs of 50 s
per minute of the compiled loop, measured on ``--runs-50s`` runs of 50 s (target:
2,000 a minute); ``--only-50s``: that line only (for a whole-process A/B of two
checkouts).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ftcf_fmu.engines.batch import simulate_batch  # noqa: E402
from ftcf_fmu.errors import ConditionWarning  # noqa: E402
from ftcf_fmu.scenario import load_scenario  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=2.0)
    ap.add_argument("--runs-50s", type=int, default=200)
    ap.add_argument("--only-50s", action="store_true", help="skip the growing batches")
    args = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        sc = load_scenario(ROOT / "scenarios" / "ex2_case1.toml")
    rng = np.random.default_rng(0)
    cores = len(os.sched_getaffinity(0))
    simulate_batch(sc, np.array([sc.x0]), stop_time=0.01)  # builds the libraries once
    print(f"ex2_case1, {args.stop_time:g} s of simulated time per run, RK4 h = 1 ms, {cores} cores")
    for compiled in () if args.only_50s else (True, False):
        print("compiled loop:" if compiled else "numpy pass:")
        base = None
        for B in (1, 10, 100, 1000):
            x0s = np.column_stack([rng.uniform(0, 2, B), rng.uniform(-1, 1, B)])
            t0 = time.perf_counter()
            simulate_batch(sc, x0s, stop_time=args.stop_time, decimate=100, compiled=compiled)
            wall = time.perf_counter() - t0
            base = base or wall
            print(
                f"  B = {B:5d}: {wall:7.3f} s per batch, {wall / B * 1e3:8.3f} ms per run "
                f"({base * B / wall:6.1f}x the throughput of B = 1)"
            )
    B = args.runs_50s
    x0s = np.column_stack([rng.uniform(0, 2, B), rng.uniform(-1, 1, B)])
    t0 = time.perf_counter()
    simulate_batch(sc, x0s, stop_time=50.0, decimate=100)
    wall = time.perf_counter() - t0
    print(
        f"compiled loop, {B} runs of 50 s: {wall:.2f} s, {B / wall * 60:,.0f} runs of 50 s "
        "a minute (target 2,000)"
    )


if __name__ == "__main__":
    main()
