"""Co-simulation against the monolithic oracle at h, h/2, h/4.

    python docs/convergence_check.py [SCENARIO] [STOP]

prints the max difference in x1 at h = 4, 2, 1 ms and the ratios of successive errors.
"""

from __future__ import annotations

import sys
import warnings

import numpy as np

from ftcf_fmu.engines.cosim import simulate_cosim
from ftcf_fmu.engines.monolithic import simulate_monolithic
from ftcf_fmu.errors import ConditionWarning
from ftcf_fmu.scenario import load_scenario


def main(path: str = "scenarios/ex2_case1.toml", stop: str = "2") -> None:
    warnings.simplefilter("ignore", ConditionWarning)
    sc = load_scenario(path)
    mono = simulate_monolithic(sc, stop_time=float(stop))
    errs = []
    for k in (4, 2, 1):
        tr = simulate_cosim(sc, step=k * 1e-3, stop_time=float(stop), progress=False)
        errs.append(float(np.max(np.abs(tr.x[:, 0] - mono.x[::k, 0]))))
        print(f"h = {k} ms: max |x1 cosim - x1 oracle| = {errs[-1]:.2e}")
    print("ratios:", ", ".join(f"{a / b:.2f}" for a, b in zip(errs[:-1], errs[1:], strict=True)))


if __name__ == "__main__":
    main(*sys.argv[1:])
