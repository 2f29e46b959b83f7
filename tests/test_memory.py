"""Many runs in one process hold no more memory than one, and give the same answers.

The master instantiates a pythonfmu FMU it ran before from the one extraction folder of
its content (``fmu_files.extract_pythonfmu``), so the binary and the Python package that
pythonfmu keeps for the life of the process are kept once, not once a run (0.87 MB a run
before, on ex2_case1). Measured in fresh processes: the resident set after each run,
``gc.collect()`` first, and a least-squares line over the runs after the second. What
differs between the runs compared bit for bit: a fresh extraction and instances (run 1)
against reused folders (later runs), and two threads at once each with its instances."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

_SCRIPT = textwrap.dedent(
    """
    import gc, json, os, sys, threading, warnings
    import numpy as np
    from ftcf_fmu import simulate_cosim
    from ftcf_fmu.errors import ConditionWarning
    from ftcf_fmu.scenario import load_scenario

    warnings.simplefilter("ignore", ConditionWarning)
    native = sys.argv[1] == "native"
    sc = load_scenario("ex2_case1")
    other = load_scenario("ex2_case1", start_values={"plant.x0": [0.3, 0.1]})

    def rss():
        with open(f"/proc/{os.getpid()}/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

    xs, mem = [], []
    for k in range(10):
        xs.append(simulate_cosim(sc, stop_time=0.3, native=native).x)
        gc.collect()
        mem.append(rss())
    slope = float(np.polyfit(np.arange(2, 10), mem[2:], 1)[0])
    same = all(np.array_equal(xs[0], x) for x in xs[1:])
    alone = simulate_cosim(other, stop_time=0.3, native=native).x
    got = {}

    def run(name, s):
        got[name] = simulate_cosim(s, stop_time=0.3, native=native).x

    ts = [threading.Thread(target=run, args=a) for a in (("a", sc), ("b", other))]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    threads = bool(np.array_equal(got["a"], xs[0]) and np.array_equal(got["b"], alone))
    print(json.dumps({"slope": slope, "same": same, "threads": threads,
                      "differ": not np.array_equal(alone, xs[0]), "mem": mem}))
    """
)


@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
def test_ten_master_runs_in_one_process_hold_flat_memory_and_the_same_answers(
    built_fmus, tmp_path, kind
):
    src = tmp_path / "runs.py"
    src.write_text(_SCRIPT)
    proc = subprocess.run(
        [sys.executable, str(src), kind], capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["slope"] < 100e3, f"RSS rises {res['slope'] / 1e3:.1f} kB a run: {res['mem']}"
    assert res["same"], "a run with reused folders left the first run's states"
    assert res["differ"] and res["threads"], res  # two scenarios at once, each its own
