"""The oracle on one scenario at three tolerances: the claim's figure and the settling time.

    python docs/tolerance_check.py scenarios/third_order_diode.toml

For each of the default tolerances and 10 and 100 times tighter ones (``rtol``,
``atol``, ``filter_atol`` together): the wall time, max |x1 - xd| after the claim's start
and the settling time into the claim's band (``ftcf_fmu.metrics.settling_time``).
"""

from __future__ import annotations

import sys
import time
import warnings

import numpy as np

from ftcf_fmu.engines.monolithic import DEFAULT_TOLERANCES, simulate_monolithic
from ftcf_fmu.errors import ConditionWarning
from ftcf_fmu.metrics import settling_time
from ftcf_fmu.scenario import load_scenario


def main(path: str = "scenarios/third_order_diode.toml") -> None:
    warnings.simplefilter("ignore", ConditionWarning)
    sc = load_scenario(path)
    print(
        "| rtol | atol | filter_atol | wall (s) | max abs(x1 - xd) after the claim's start "
        "| settling time |"
    )
    print("|---:|---:|---:|---:|---:|---:|")
    for tighter in (1, 10, 100):
        kw = {k: v / tighter for k, v in DEFAULT_TOLERANCES.items()}
        t0 = time.perf_counter()
        tr = simulate_monolithic(sc, **kw)
        wall = time.perf_counter() - t0
        e = tr.x[:, 0] - tr.xd
        fig = np.max(np.abs(e[tr.time >= sc.after]))
        settle = settling_time(tr.time, e, sc.band)
        print(
            f"| {kw['rtol']:.0e} | {kw['atol']:.0e} | {kw['filter_atol']:.0e} | {wall:.1f} "
            f"| {fig:.4e} | {settle:.4g} |"
        )


if __name__ == "__main__":
    main(*sys.argv[1:])
