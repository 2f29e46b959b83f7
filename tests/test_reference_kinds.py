"""The reference kinds are one table (``ftcf_fmu.core.reference.SIGNALS``): every FMU kind
runs every kind of it with the signal its entry computes, and no C names a kind.

What differs: the table's functions run by Python's ``math`` (:meth:`Reference.scalar`),
against the native reference FMUs (FMI 2.0 and 3.0: the same functions traced by CasADi
into C, dispatched by the table model.h is written from), each run by fmpy's
``simulate_fmu``. The pythonfmu reference FMU calls :meth:`Reference.scalar` itself: its
rows check its kind codes and variables, not a second computation of the signal."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from ci_skips import needs

from ftcf_fmu.core.reference import REFERENCE_CODES, REFERENCE_KINDS, Reference

ROOT = Path(__file__).resolve().parents[1]
C = ROOT / "ftcf_fmu" / "fmu" / "native" / "c"
VALUES = {"amplitude": 0.7, "frequency": 0.3, "phase": 0.2, "offset": 0.1}


@pytest.mark.parametrize("kind", REFERENCE_KINDS)
@pytest.mark.parametrize("fmu", ["FtcfReference", "FtcfReferenceNative", "FtcfReferenceNativeFmi3"])
def test_every_kind_of_the_table_runs_in_every_reference_fmu(built_fmus, fmu, kind):
    from fmpy import simulate_fmu

    if fmu not in built_fmus:  # the native FMUs are built where a C compiler is
        needs("cc", f"{fmu} is built only where a C compiler is")
    start = {"kind": REFERENCE_CODES[kind], **VALUES}
    res = simulate_fmu(
        str(built_fmus[fmu]),
        start_values=start,
        stop_time=2.0,
        step_size=0.1,
        output_interval=0.1,
        output=["xd", "xd_dot"],
    )
    ref = Reference(kind=kind, **VALUES)
    want = np.array([ref.scalar(float(t)) for t in res["time"]])
    assert len(res["time"]) == 21
    np.testing.assert_allclose(res["xd"], want[:, 0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(res["xd_dot"], want[:, 1], rtol=0, atol=1e-15)


def test_no_c_dispatches_on_a_kind_by_name():
    """The C of the FMUs and loops takes the kinds from the generated table: a kind's
    name in it would be a hand dispatch (a kind added to the table would run as
    another there)."""
    # a name as a word or inside an identifier (REF_KIND_COSINE), not inside a word
    names = re.compile(r"(?<![a-z])(" + "|".join(REFERENCE_KINDS) + r")(?![a-z])", re.IGNORECASE)
    found = {
        p.name: names.findall(re.sub(r"/\*.*?\*/", "", p.read_text(), flags=re.S))
        for p in sorted(C.glob("*.[ch]"))
    }
    assert not {k: v for k, v in found.items() if v}, found


#: A kind added to a copy of the package: its table entry is the only change.
_RAMP = """

def _ramp(m, t, a, w, phase, offset):
    return offset + a * (w * t + phase), a * w + 0.0 * t


SIGNALS["ramp"] = _ramp
"""

_ADDED_KIND_CHECK = r"""
import sys, dataclasses
from pathlib import Path
import numpy as np
import ftcf_fmu
from fmpy import simulate_fmu
from ftcf_fmu.core.reference import REFERENCE_CODES, Reference
from ftcf_fmu.engines.sampled import simulate_sampled
from ftcf_fmu.errors import ScenarioError
from ftcf_fmu.fmu.build import build_fmu
from ftcf_fmu.fmu.native.build import build_native, build_native3
from ftcf_fmu.fmu.specs import reference_spec
from ftcf_fmu.scenario import load_scenario

copy, out, scenario = map(Path, sys.argv[1:4])
assert Path(ftcf_fmu.__file__).is_relative_to(copy), ftcf_fmu.__file__
values = {"amplitude": 0.7, "frequency": 0.3, "phase": 0.2, "offset": 0.1}
def ramp(t):
    t = np.asarray(t, dtype=float)
    return 0.1 + 0.7 * (0.3 * t + 0.2), np.full_like(t, 0.7 * 0.3)
code = REFERENCE_CODES["ramp"]
print("code", code)
t = np.linspace(0.0, 2.0, 21)
xd, xdd = Reference(kind="ramp", **values).evaluate(t)
np.testing.assert_allclose(xd, ramp(t)[0], rtol=0, atol=1e-15)
assert Reference(kind="ramp", **values).scalar(1.5) == (float(ramp(1.5)[0]), float(ramp(1.5)[1]))
fmu = build_fmu(reference_spec(), out)
native = build_native(fmu, out, platforms=["x86_64-linux"])
fmi3 = build_native3(native, out, platforms=["x86_64-linux"])
for f in (fmu, native, fmi3):
    res = simulate_fmu(str(f), start_values={"kind": code, **values}, stop_time=2.0,
                       step_size=0.1, output_interval=0.1, output=["xd", "xd_dot"])
    np.testing.assert_allclose(res["xd"], ramp(res["time"])[0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(res["xd_dot"], ramp(res["time"])[1], rtol=0, atol=1e-14)
    print("fmu", f.name, "ok")
sc = load_scenario(scenario)
assert sc.reference.kind == "ramp"
tr = simulate_sampled(sc, stop_time=1.0)
r = sc.reference
np.testing.assert_allclose(tr.xd, r.offset + r.amplitude * (r.frequency * tr.time + r.phase),
                           rtol=0, atol=1e-14)
assert np.ptp(tr.xd) > 0.04  # (ex2_case1's 0.5 (0.1 t): 0.05 over the second)
print("sampled ok")
try:
    load_scenario(scenario.with_name("bad.toml"))
except ScenarioError as exc:
    assert "ramp" in str(exc) and "'square'" in str(exc), exc
    print("refused:", exc)
else:
    raise SystemExit("kind = 'square' was accepted")
"""


def test_a_kind_added_to_the_table_runs_everywhere_and_an_unknown_one_is_refused(tmp_path):
    """A copy of the package whose only change is one entry more in ``SIGNALS`` (a
    ramp), run in a fresh process: numpy's and ``math``'s signals, the pythonfmu
    reference FMU and the native FMI 2.0 and 3.0 ones built from the copy (run by fmpy
    with the new code), and the sampled engine's compiled loop (the traced reference) all
    give the ramp, each against the formula written here; a kind the table does not have
    is refused by the scenario reader, naming the kinds it has, the new one among them."""
    import os
    import shutil
    import subprocess
    import sys

    from ci_skips import needs_native

    from ftcf_fmu.fmu.native.build import native_unavailable

    why = native_unavailable()  # the native reference FMUs and the compiled loop
    if why:
        needs_native(why)
    copy = tmp_path / "copy"
    shutil.copytree(
        ROOT / "ftcf_fmu", copy / "ftcf_fmu", ignore=shutil.ignore_patterns("__pycache__")
    )
    ref_py = copy / "ftcf_fmu" / "core" / "reference.py"
    text = ref_py.read_text()
    anchor = 'SIGNALS = {"sine": _sine, "cosine": _cosine, "constant": _constant}\n'
    assert anchor in text
    ref_py.write_text(text.replace(anchor, anchor + _RAMP))
    scenario = (ROOT / "scenarios" / "ex2_case1.toml").read_text()
    assert 'kind = "sine"' in scenario
    f = tmp_path / "ramp.toml"
    f.write_text(scenario.replace('kind = "sine"', 'kind = "ramp"'))
    (tmp_path / "bad.toml").write_text(scenario.replace('kind = "sine"', 'kind = "square"'))
    out = tmp_path / "fmus"
    env = dict(os.environ, PYTHONPATH=str(copy))
    run = subprocess.run(
        [sys.executable, "-c", _ADDED_KIND_CHECK, str(copy), str(out), str(f)],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,  # not the checkout's root, whose ftcf_fmu would come first
        timeout=600,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert "code 4" in run.stdout and run.stdout.count(" ok") == 4, run.stdout


@pytest.mark.parametrize("fmu", ["FtcfReference", "FtcfReferenceNative"])
def test_a_code_the_table_lacks_reads_nan_until_initialization_refuses_it(built_fmus, fmu):
    """Both kinds of reference FMU alike: ``kind`` set to a code no entry of the table has
    gives no signal before the initialization ends (the pythonfmu FMU clamped it to the
    nearest kind: a valid-looking signal for a wrong code), its log says the output is
    not finite, and exitInitializationMode refuses the code. What differs: the pythonfmu
    FMU's Python (NaN values: pythonfmu gives a getter no status but fatal) and the
    native FMU's generated C (the error status)."""
    import shutil
    import tempfile

    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    from ftcf_fmu.engines.fmu_files import fmi2_callbacks

    if fmu not in built_fmus:
        needs("cc", f"{fmu} is built only where a C compiler is")
    md = read_model_description(str(built_fmus[fmu]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    where = extract(str(built_fmus[fmu]), unzipdir=tempfile.mkdtemp())
    s = FMU2Slave(
        guid=md.guid,
        unzipDirectory=where,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="ref",
    )
    messages = []  # fmpy's proxy formats the FMUs' variadic messages
    cb = fmi2_callbacks(lambda env, name, status, category, msg: messages.append(msg))
    try:
        s.instantiate(callbacks=cb, loggingOn=True)
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.setInteger([vr["kind"]], [len(REFERENCE_CODES) + 1])
        if fmu == "FtcfReference":
            assert all(np.isnan(s.getReal([vr["xd"], vr["xd_dot"]])))
        else:
            with pytest.raises(FMICallException, match="status 3"):
                s.getReal([vr["xd"], vr["xd_dot"]])
        with pytest.raises(FMICallException, match="fmi2ExitInitializationMode"):
            s.exitInitializationMode()
        log = "\n".join(m.decode(errors="replace") for m in messages if m)
        assert "is not finite" in log and "output xd" in log, log
        assert f"kind = {len(REFERENCE_CODES) + 1} is not one of" in log, log
    finally:
        try:
            s.freeInstance()
        except Exception:
            pass
        shutil.rmtree(where, ignore_errors=True)
