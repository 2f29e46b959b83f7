"""Why the ADRC baseline gets reference feedforward: its final-window error with and without.

    python docs/adrc_feedforward_check.py

ex2_case1, ADRC at bandwidth 10 rad/s (b0 = 1, k_eso = 5), in-process sampled engine,
max |x1 - xd| for t >= 25 s.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ftcf_fmu.baselines import AdrcController, AdrcParams  # noqa: E402
from ftcf_fmu.engines.sampled import simulate_sampled  # noqa: E402
from ftcf_fmu.errors import ConditionWarning  # noqa: E402
from ftcf_fmu.scenario import load_scenario  # noqa: E402

with warnings.catch_warnings():
    warnings.simplefilter("ignore", ConditionWarning)
    sc = load_scenario(ROOT / "scenarios" / "ex2_case1.toml")
for ff in (False, True):
    tr = simulate_sampled(sc, controller=AdrcController(AdrcParams(1.0, 10.0, 5.0, feedforward=ff)))
    e = np.abs(tr.error[tr.time >= 25.0]).max()
    print(f"feedforward = {ff!s:5}: max |x1 - xd| for t >= 25 s = {e:.3g}")
