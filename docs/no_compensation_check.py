"""The law without compensation signals oscillates: in the co-simulation's loop and in the
continuous-time oracle alike.

    python docs/no_compensation_check.py

ex2_case1 with `compensation = false`, 10 s: max |x1 - xd| over 5..10 s and the dominant
frequency of the error there, from the in-process sampled engine (the co-simulation's
semantics, h = 1 ms) and from the monolithic engine (the oracle, no sampling).
"""

from __future__ import annotations

import dataclasses
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ftcf_fmu.engines.monolithic import simulate_monolithic  # noqa: E402
from ftcf_fmu.engines.sampled import simulate_sampled  # noqa: E402
from ftcf_fmu.errors import ConditionWarning  # noqa: E402
from ftcf_fmu.scenario import load_scenario  # noqa: E402

with warnings.catch_warnings():
    warnings.simplefilter("ignore", ConditionWarning)
    sc = load_scenario(ROOT / "scenarios" / "ex2_case1.toml")
    sc = dataclasses.replace(sc, controller=sc.controller.replace(compensation=False))
for name, run in (("sampled", simulate_sampled), ("monolithic", simulate_monolithic)):
    tr = run(sc, stop_time=10.0)
    m = tr.time >= 5.0
    e = tr.error[m]
    spec = np.abs(np.fft.rfft(e - e.mean()))
    f = np.fft.rfftfreq(e.size, tr.time[1] - tr.time[0])
    print(
        f"{name:10}: max |x1 - xd| over 5..10 s = {np.abs(e).max():.3g}, "
        f"dominant frequency {f[np.argmax(spec)]:.2f} Hz"
    )
