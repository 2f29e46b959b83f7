"""Ten times the paper's horizon (500 s) on the master.

The time grid stays exact (``t_k = t0 + k h``, never a running sum), the claim's band
holds over all 450 s after t = 25 s (the reference and the disturbances are periodic),
and, in the ``long`` run (``python -m pytest -m long tests/test_long_horizon.py``; about
5 minutes), the co-simulation agrees with the monolithic oracle over 500 s as closely
as it does over 50 s: no drift from accumulated time.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import load

from ftcf_fmu.engines.cosim import simulate_cosim
from ftcf_fmu.metrics import max_abs_after
from ftcf_fmu.scenario import Experiment


def _long(t_end: float):
    sc = load("ex2_case1")
    return dataclasses.replace(sc, experiment=Experiment(0.0, t_end, sc.experiment.step))


def test_500_s_on_the_master_keep_the_grid_and_the_band(built_fmus):
    native = "FtcfController2Native" in built_fmus
    tr = simulate_cosim(
        _long(500.0),
        fmus=built_fmus["FtcfController2"].parent,
        native=native,
        progress=False,
        log=lambda m: None,
    )
    k = np.arange(500001)
    assert np.array_equal(tr.time, 0.0 + k * 1e-3)  # bit for bit: t_k = t0 + k h
    assert tr.time[-1] == 500.0
    late = max_abs_after(tr.time, tr.error, 25.0)
    assert late < 0.01, late  # the paper's band over 475 s
    # each 50 s period of the reference after the first is tracked as well as the second
    per = [
        np.max(np.abs(tr.error[(tr.time >= a) & (tr.time < a + 50)])) for a in range(50, 500, 50)
    ]
    assert max(per) < 2 * per[0], per


@pytest.mark.long
def test_500_s_agree_with_the_oracle_as_50_s_do(built_fmus):
    from ftcf_fmu.engines.monolithic import simulate_monolithic

    fmus = built_fmus["FtcfController2"].parent
    diffs = {}
    for t_end in (50.0, 500.0):
        co = simulate_cosim(_long(t_end), fmus=fmus, progress=False, log=lambda m: None)
        mono = simulate_monolithic(_long(t_end))
        late = co.time >= 25.0
        diffs[t_end] = float(np.max(np.abs(co.x[late, 0] - mono.x[late, 0])))
    print(f"max |x1 cosim - x1 oracle| for t >= 25 s: {diffs}")
    assert diffs[500.0] <= 1.5 * diffs[50.0], diffs
