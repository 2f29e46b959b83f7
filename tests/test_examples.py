"""The examples under examples/ run as documented and give the project's own numbers."""

import csv
import os
import subprocess
import sys

import numpy as np
import pytest
from ci_skips import needs
from conftest import ROOT, load

EXAMPLE = ROOT / "examples" / "cosim_plain_fmpy.py"


def test_the_example_imports_nothing_of_the_project():
    text = EXAMPLE.read_text()
    assert "ftcf_fmu" not in text.replace("ftcf-fmu", "") and "import plants" not in text


@pytest.mark.parametrize("native", [False, True], ids=["pythonfmu", "native"])
def test_plain_fmpy_closed_loop_equals_the_master(tmp_path, built_fmus, native):
    from ftcf_fmu.engines.cosim import simulate_cosim

    folder = built_fmus["FtcfReference"].parent  # the FMU folder as built, no renaming
    if native and "FtcfController2Native" not in built_fmus:
        needs("cc", "no native FMUs on this machine (CasADi or a C compiler missing)")
    # A host whose own ftcf_fmu and plants would fail to import: the example needs neither.
    poison = tmp_path / "poison"
    for pkg in ("ftcf_fmu", "plants"):
        (poison / pkg).mkdir(parents=True)
        (poison / pkg / "__init__.py").write_text("raise ImportError('not for the example')\n")
    out = tmp_path / "loop.csv"
    env = {**os.environ, "PYTHONPATH": str(poison)}
    r = subprocess.run(
        [
            sys.executable,
            str(EXAMPLE),
            str(folder),
            "--stop-time",
            "2",
            "--out",
            str(out),
            *(["--native"] if native else []),
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "max |x1 - xd| over the final window" in r.stdout
    rows = list(csv.reader(out.open()))
    assert rows[0] == ["time", "x[1]", "x[2]", "xd", "xd_dot", "u"]
    got = np.array(rows[1:], dtype=float)
    want = simulate_cosim(
        load("ex2_case1"),
        stop_time=2.0,
        fmus=built_fmus["FtcfReference"].parent,
        log=lambda m: None,
        progress=False,
        native=native,
    )
    assert got.shape == (2001, 6)
    np.testing.assert_array_equal(got[:, 0], want.time)
    for j, col in enumerate((want.x[:, 0], want.x[:, 1], want.xd, want.xd_dot, want.u), start=1):
        np.testing.assert_allclose(got[:, j], col, rtol=0, atol=1e-12)
