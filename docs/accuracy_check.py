"""Accuracy of the monolithic oracle: default tolerances against 100x tighter ones.

    python docs/accuracy_check.py scenarios/ex2_case1.toml 10

prints the max difference in x1 and u over [0, T] and the wall times.
"""

from __future__ import annotations

import sys
import time
import warnings

import numpy as np

from ftcf_fmu.engines.monolithic import DEFAULT_TOLERANCES, simulate_monolithic
from ftcf_fmu.errors import ConditionWarning
from ftcf_fmu.scenario import load_scenario

TIGHT = {"rtol": 3e-10, "atol": 3e-12, "filter_atol": 1e-6}


def main(path: str = "scenarios/ex2_case1.toml", stop: str = "10") -> None:
    warnings.simplefilter("ignore", ConditionWarning)
    sc = load_scenario(path)
    runs = {}
    for label, kw in (("default", {}), ("tight", TIGHT)):
        t0 = time.perf_counter()
        runs[label] = simulate_monolithic(sc, stop_time=float(stop), **kw)
        print(f"{label:8s} {kw or DEFAULT_TOLERANCES}: {time.perf_counter() - t0:.1f} s wall")
    a, b = runs["default"], runs["tight"]
    dx1 = np.abs(a.x[:, 0] - b.x[:, 0])
    du = np.abs(a.u - b.u)
    i = int(dx1.argmax())
    print(f"max |x1 default - x1 tight| = {dx1.max():.2e} (at t = {a.time[i]:g} s)")
    late = a.time >= 0.5 * a.time[-1]
    print(f"max over the second half of the run = {dx1[late].max():.2e}")
    print(f"max |u default - u tight| = {du.max():.2e}")


if __name__ == "__main__":
    main(*sys.argv[1:])
