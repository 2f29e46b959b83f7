"""FMI cross-check material: an importing tool (fmpy) reproduces every reference."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.util import read_csv, read_ref_opt_file, validate_result

import ftcf_fmu
from ftcf_fmu.cli import main
from ftcf_fmu.fmu.native.build import native_unavailable

PYTHONFMU = [
    "FtcfAdrc2",
    "FtcfController2",
    "FtcfController3",
    "FtcfPlantPulledCar",
    "FtcfPlantTunnelDiode",
    "FtcfPlantVanDerPol",
    "FtcfReference",
]
# The native twins get the same material, where they can be built.
NATIVE = (
    []
    if native_unavailable()
    else [m + "Native" for m in PYTHONFMU if not m.startswith(("FtcfPid", "FtcfAdrc"))]
)
MODELS = sorted(PYTHONFMU + NATIVE)
# The other kinds where they apply: FMI 3.0 co-simulation for every native FMU, Model
# Exchange (2.0 and 3.0) for the native plants and reference (not the controllers).
NATIVE_ME = [
    m for m in NATIVE if m.removesuffix("Native") in ("FtcfPlantPulledCar", "FtcfReference")
]
KINDS = {
    ("3.0", "cs", "x86_64-linux"): [m + "Fmi3" for m in NATIVE],
    ("2.0", "me", "linux64"): NATIVE_ME,
    ("3.0", "me", "x86_64-linux"): [m + "Fmi3" for m in NATIVE_ME],
}
OTHER = [(k, m) for k, ms in KINDS.items() for m in ms]


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    out = tmp_path_factory.mktemp("cc")
    assert main(["cross-check", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def tree(out):
    return out / "fmus" / "2.0" / "cs" / "linux64" / "ftcf-fmu" / ftcf_fmu.__version__


def test_the_other_kinds_are_laid_out(out):
    for (version, kind, platform), models in KINDS.items():
        if not models:  # no native FMUs on this machine
            continue
        d = out / "fmus" / version / kind / platform / "ftcf-fmu" / ftcf_fmu.__version__
        assert sorted(p.name for p in d.iterdir()) == sorted(models)


@pytest.mark.parametrize(("kind", "model"), OTHER, ids=[f"{k[0]}-{k[1]}-{m}" for k, m in OTHER])
def test_fmpy_reproduces_the_other_kinds(out, kind, model):
    d = out / "fmus" / kind[0] / kind[1] / kind[2] / "ftcf-fmu" / ftcf_fmu.__version__ / model
    opts = read_ref_opt_file(str(d / f"{model}_ref.opt"))
    ref = read_csv(str(d / f"{model}_ref.csv"))
    inp = read_csv(str(d / f"{model}_in.csv")) if (d / f"{model}_in.csv").exists() else None
    res = simulate_fmu(
        str(d / f"{model}.fmu"),
        fmi_type="CoSimulation" if kind[1] == "cs" else "ModelExchange",
        start_time=opts["StartTime"],
        stop_time=opts["StopTime"],
        output_interval=opts["StepSize"],
        input=inp,
        output=list(ref.dtype.names[1:]),
    )
    assert validate_result(res, ref) == 0  # the rules' band test
    assert len(res) == len(ref)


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


def test_the_material_passes_the_rules_own_validator(out):
    """`python -m fmpy.cross_check.validate_vendor_repo DIR`, the rules' validator: 0
    problems (before: two input files over 1 MB, Controller3's at 1.18 MB). It checks
    the FMI 1.0/2.0 folders only; the FMI 3.0 folders get its size rule here."""
    from fmpy.cross_check.validate_vendor_repo import validate_repo

    fmus, results, problems = validate_repo(str(out), clean_up=False)
    assert problems == []
    assert fmus == len(MODELS) + len(OTHER) and results == 0
    for f in (out / "fmus").rglob("*"):
        if f.is_file():
            assert f.stat().st_size <= (10e6 if f.suffix == ".fmu" else 1e6), f


def test_a_model_whose_files_would_pass_1_mb_gets_the_whole_seconds_that_fit(tree):
    """The n = 3 controller's inputs (6 columns) fit 9 of the 10 s: its reference, options
    and ReadMe say so, and the band test above ran over those 9 s."""
    d = tree / "FtcfController3"
    assert read_ref_opt_file(str(d / "FtcfController3_ref.opt"))["StopTime"] == 9.0
    assert len(read_csv(str(d / "FtcfController3_in.csv"))) == 9001
    assert "covers 9 s of the run" in (d / "ReadMe.md").read_text()
    d2 = tree / "FtcfController2"  # 5 columns: the whole 10 s
    assert read_ref_opt_file(str(d2 / "FtcfController2_ref.opt"))["StopTime"] == 10.0
    assert "covers" not in (d2 / "ReadMe.md").read_text()
