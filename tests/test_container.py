"""The closed loop as one FMU container (fmu-manipulation-toolbox), run with fmpy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import load
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from ftcf_fmu.cli import main
from ftcf_fmu.cosim import simulate_cosim

pytest.importorskip("fmu_manipulation_toolbox")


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
    res = simulate_fmu(str(container), stop_time=5.0, output_interval=1e-3)
    tr = simulate_cosim(load("ex2_case1"), stop_time=5.0, progress=False)
    np.testing.assert_allclose(res["time"], tr.time, atol=1e-9)
    d = np.abs(res["x[1]"] - tr.x[:, 0])
    assert d.max() < 2.5e-3
    assert d[tr.time >= 2.0].max() < 5e-4
    assert np.abs(res["xd"] - tr.xd).max() < 1e-12
    assert d.max() > 1e-5  # a different coupling, not the same run read twice


def test_container_carries_the_scenario_start_values(tmp_path):
    """A second container in the same process crashed in fmi2Instantiate after the one
    above had run (memory state left by pythonfmu's binary, not understood yet; see the
    issue note), so this one runs in a fresh process."""
    import subprocess
    import sys

    code = f"""
import dataclasses, sys, warnings
sys.path.insert(0, {str(Path(__file__).parent)!r})
warnings.simplefilter("ignore")
from conftest import load
from ftcf_fmu.container import build_container
from ftcf_fmu.errors import ScenarioError
from fmpy import simulate_fmu
sc = dataclasses.replace(load("ex2_case1"), x0=(0.3, -0.2))
path = build_container(sc, {str(tmp_path / "moved.fmu")!r})
res = simulate_fmu(str(path), stop_time=0.01, output_interval=1e-3)
print(res["x[1]"][0])
try:
    build_container(sc, {str(tmp_path / "x.zip")!r})
except ScenarioError as exc:
    print("error:", exc)
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.strip().splitlines()
    assert float(lines[-2]) == 0.3
    assert "must end in .fmu" in lines[-1]
