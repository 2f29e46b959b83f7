"""The closed loop as one FMU container (fmu-manipulation-toolbox), run with fmpy.

The container runs in a fresh Python process in every test: in a process that had
loaded and freed pythonfmu FMUs before (the other tests), the container's
fmi2Instantiate crashed with a segmentation fault (README, known limits; not
understood yet)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy.validation import validate_fmu

from ftcf_fmu.cli import main

pytest.importorskip("fmu_manipulation_toolbox")
TESTS = Path(__file__).parent


def fresh(code: str) -> dict:
    """Run ``code`` in a new interpreter; it prints one JSON object last.

    The interpreter ends with ``os._exit(0)`` once ``code`` has run and its output is
    flushed: after a container and pythonfmu FMUs were loaded in one process, the
    interpreter's own teardown aborted now and then with "corrupted double-linked
    list" (in about one run in four here) after the JSON was printed, the heap fault
    of pythonfmu's binary described in tests/conftest.py. An exception in ``code``
    still exits non-zero before that line.
    """
    prelude = f"import json, os, sys, warnings\nsys.path.insert(0, {str(TESTS)!r})\n"
    prelude += "warnings.simplefilter('ignore')\n"
    epilogue = "\nsys.stdout.flush()\nsys.stderr.flush()\nos._exit(0)\n"
    proc = subprocess.run(
        [sys.executable, "-c", prelude + code + epilogue], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def container(tmp_path_factory):
    path = tmp_path_factory.mktemp("container") / "ex2_loop.fmu"
    assert main(["container", "scenarios/ex2_case1.toml", "-o", str(path)]) == 0
    return path


def test_container_is_valid(container):
    assert validate_fmu(str(container)) == []
    assert container.with_suffix(".csv").read_text().startswith("rule;from_fmu")


def test_container_agrees_with_ftcf_run(container):
    """The container steps its FMUs side by side, so u reaches the plant one step
    later than on the Gauss-Seidel master: measured 1.6e-3 at most (in the first
    second, where |u| is near 49) and 2.8e-4 for t >= 2 s; stated bounds 2.5e-3 and
    5e-4."""
    r = fresh(f"""
import numpy as np
from conftest import load
from ftcf_fmu.cosim import simulate_cosim
from fmpy import simulate_fmu
res = simulate_fmu({str(container)!r}, stop_time=5.0, output_interval=1e-3)
tr = simulate_cosim(load("ex2_case1"), stop_time=5.0, progress=False)
d = np.abs(res["x[1]"] - tr.x[:, 0])
print(json.dumps(dict(
    dt=float(np.abs(res["time"] - tr.time).max()), max=float(d.max()),
    late=float(d[tr.time >= 2.0].max()), xd=float(np.abs(res["xd"] - tr.xd).max()))))
""")
    assert r["dt"] < 1e-9
    assert r["max"] < 2.5e-3
    assert r["late"] < 5e-4
    assert r["xd"] < 1e-12
    assert r["max"] > 1e-5  # a different coupling, not the same run read twice


def test_container_carries_the_scenario_start_values(tmp_path):
    r = fresh(f"""
import dataclasses
from conftest import load
from ftcf_fmu.container import build_container
from ftcf_fmu.errors import ScenarioError
from fmpy import simulate_fmu
sc = dataclasses.replace(load("ex2_case1"), x0=(0.3, -0.2))
path = build_container(sc, {str(tmp_path / "moved.fmu")!r})
res = simulate_fmu(str(path), stop_time=0.01, output_interval=1e-3)
try:
    build_container(sc, {str(tmp_path / "x.zip")!r})
    err = ""
except ScenarioError as exc:
    err = str(exc)
print(json.dumps(dict(x1=float(res["x[1]"][0]), err=err)))
""")
    assert r["x1"] == 0.3
    assert "must end in .fmu" in r["err"]
