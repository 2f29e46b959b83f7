"""The oracle's two methods: CVODE (the default) against solve_ivp's RK45.

    python docs/oracle_check.py [SCENARIO ...]

For each scenario (default: the five paper cases, the third-order plant and the two
worked examples from equations), the whole run with each method: wall time, the
largest difference in x1, and the claim's figure (max |x1 - xd| after the window's
start) from each.
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = [
    "ex1_case1",
    "ex1_case2",
    "ex2_case1",
    "ex2_case2",
    "ex2_case3",
    "third_order_diode",
    "pendulum_equations",
    "dc_motor_equations",
]


def main(*paths: str) -> None:
    from ftcf_fmu.engines.monolithic import simulate_monolithic
    from ftcf_fmu.errors import ConditionWarning
    from ftcf_fmu.scenario import load_scenario

    warnings.simplefilter("ignore", ConditionWarning)
    files = list(paths) or [str(ROOT / "scenarios" / f"{n}.toml") for n in DEFAULT]
    simulate_monolithic(load_scenario(files[0]), stop_time=0.01)  # the loop's first compile
    print("| scenario | cvode (s) | RK45 (s) | max abs dx1 | claim figure cvode | RK45 |")
    print("|---|---:|---:|---:|---:|---:|")
    for f in files:
        sc = load_scenario(f)
        runs = {}
        for method in ("cvode", "RK45"):
            t0 = time.perf_counter()
            tr = simulate_monolithic(sc, method=method)
            runs[method] = (tr, time.perf_counter() - t0)
        (a, ta), (b, tb) = runs["cvode"], runs["RK45"]
        dx = np.max(np.abs(a.x[:, 0] - b.x[:, 0]))
        fig = [np.max(np.abs(tr.x[:, 0] - tr.xd)[tr.time >= sc.after]) for tr in (a, b)]
        print(f"| {sc.name} | {ta:.2f} | {tb:.2f} | {dx:.2e} | {fig[0]:.4e} | {fig[1]:.4e} |")


if __name__ == "__main__":
    main(*sys.argv[1:])
