"""Run-order independence: a pythonfmu FMU run again and again in one process by fmpy's
``simulate_fmu`` (which extracts it into a new temporary folder each time and deletes the
folder after the run) gives the first run's answer bit for bit, with the same law.

What differs between the runs: the extraction folder, which the FMU's private package
(imported once, kept in ``sys.modules``) must not remember; what must be the same: every
output at every communication point. Each FMU runs three times in a fresh Python process,
so the first run there is a first run."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest
from test_fmus import NAMES

#: Every pythonfmu FMU the project builds (the controllers, plants, reference, baselines).
PYTHONFMU = NAMES

_SCRIPT = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    from fmpy import read_model_description, simulate_fmu

    path = sys.argv[1]
    md = read_model_description(path)
    names = [v.name for v in md.modelVariables if v.causality == "input"]
    outs = [v.name for v in md.modelVariables if v.causality == "output"]
    t = np.linspace(0.0, 2.0, 2001)
    sig = np.zeros(t.size, dtype=[("time", float)] + [(n, float) for n in names])
    sig["time"] = t
    for k, n in enumerate(names):  # smooth, distinct, nonzero inputs
        sig[n] = 0.3 * np.sin((k + 1) * t) + 0.1 * (k + 1)
    runs, logs = [], []
    for k in range(3):
        msgs = []
        logger = lambda c, i, s, cat, m: msgs.append((s, m.decode()))
        r = simulate_fmu(path, input=sig if names else None, stop_time=2.0, step_size=1e-3,
                         output_interval=1e-3, output=outs, debug_logging=True,
                         logger=logger, fmi_type="CoSimulation")
        runs.append(np.stack([r[n] for n in outs]))
        logs.append([m for s, m in msgs if " runs" in m and ("law" in m or "plant" in m)])
    ok = [bool(np.array_equal(runs[0], r)) for r in runs[1:]]
    diff = [float(np.max(np.abs(runs[0] - r))) for r in runs[1:]]
    finite = bool(np.isfinite(runs[0]).all())
    print(json.dumps({"equal": ok, "diff": diff, "logs": logs, "finite": finite,
                      "varies": float(np.ptp(runs[0]))}))
    """
)


@pytest.mark.parametrize("name", PYTHONFMU)
def test_three_simulate_fmu_runs_in_one_process_give_the_first_answer(built_fmus, tmp_path, name):
    src = tmp_path / "run3.py"
    src.write_text(_SCRIPT)
    proc = subprocess.run(
        [sys.executable, str(src), str(built_fmus[name])],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["finite"] and res["varies"] > 0, res  # a run that computed something
    assert res["equal"] == [True, True], f"runs 2 and 3 left run 1 by {res['diff']}"
    if name.startswith(("FtcfController", "FtcfPlant")):
        # the compiled C ran every time, and the FMU said so through the FMI logger
        for log in res["logs"]:
            assert len(log) == 1 and "the compiled " in log[0], res["logs"]
