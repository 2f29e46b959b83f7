"""FMI cross-check material: an importing tool (fmpy) reproduces every reference."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.util import read_csv, read_ref_opt_file, validate_result

from ftcf_fmu.cli import main
from ftcf_fmu.fmi.native_build import native_unavailable

PYTHONFMU = [
    "FtcfAdrc2",
    "FtcfController2",
    "FtcfController3",
    "FtcfPlantPulledCar",
    "FtcfPlantTunnelDiode",
    "FtcfPlantVanDerPol",
    "FtcfReference",
]
# The native twins get the same material (issue 10), where they can be built.
NATIVE = (
    []
    if native_unavailable()
    else [m + "Native" for m in PYTHONFMU if not m.startswith(("FtcfPid", "FtcfAdrc"))]
)
MODELS = sorted(PYTHONFMU + NATIVE)


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    out = tmp_path_factory.mktemp("cc")
    assert main(["cross-check", "--out", str(out)]) == 0
    return out / "fmus" / "2.0" / "cs" / "linux64" / "ftcf-fmu" / "0.1.0"


def test_layout(tree):
    assert sorted(p.name for p in tree.iterdir()) == MODELS
    for m in MODELS:
        d = tree / m
        for suffix in (".fmu", "_ref.csv", "_ref.opt"):
            assert (d / f"{m}{suffix}").is_file()
        assert (d / f"{m}_in.csv").is_file() == (not m.startswith("FtcfReference"))
        assert (d / "ReadMe.md").is_file()


@pytest.mark.parametrize("model", MODELS)
def test_fmpy_reproduces_the_reference(tree, model):
    d = tree / model
    opts = read_ref_opt_file(str(d / f"{model}_ref.opt"))
    ref = read_csv(str(d / f"{model}_ref.csv"))
    inp = read_csv(str(d / f"{model}_in.csv")) if (d / f"{model}_in.csv").exists() else None
    res = simulate_fmu(
        str(d / f"{model}.fmu"),
        start_time=opts["StartTime"],
        stop_time=opts["StopTime"],
        output_interval=opts["StepSize"],
        input=inp,
        output=list(ref.dtype.names[1:]),
    )
    # The cross-check rules' band test, as fmpy implements it: no sample outside.
    assert validate_result(res, ref) == 0
    assert len(res) == len(ref)
    assert np.ptp(ref[ref.dtype.names[1]]) > 0  # the reference moves
    if model.startswith(("FtcfController", "FtcfPid", "FtcfAdrc")):
        # Direct feedthrough: fmpy records u after doStep and before it applies the next
        # inputs, so from the second sample on its u is law(state_k+1, inputs_k) where
        # the reference has law(state_k, inputs_k). Equal at t0; the band test above is
        # the rules' criterion.
        assert res["u"][0] == pytest.approx(ref["u"][0], rel=1e-12)
        return
    # No feedthrough: the same computation, equal to rounding.
    for name in ref.dtype.names[1:]:
        assert np.max(np.abs(res[name] - ref[name])) < 1e-9, name
