"""What a host may do to a native FMU without hurting it: a serialized state from a
file, another FMU, another version or a damaged buffer is refused with a message and
changes nothing; the status calls after a discarded step; no legal call hangs; a step
whose end is not finite is refused; FMI 3.0's refused calls write no outputs. The C
fuzz harness under sanitizers (tests/c_host/fuzz_native.c) is run here too."""

from __future__ import annotations

import ctypes
import os
import shutil
import struct
import subprocess
import zipfile

import pytest
from ci_skips import needs
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Model, fmi2LastSuccessfulTime, fmi2Terminated
from fmpy.fmi3 import FMU3Model, FMU3Slave
from fmu_host import Host

from ftcf_fmu.core.law import SUBSTEPS_MAX
from ftcf_fmu.engines.master import fmi2_callbacks
from ftcf_fmu.fmu.native.build import _fmi_headers, native_unavailable

WHY = native_unavailable()
pytestmark = pytest.mark.needs(
    "casadi" if WHY and "CasADi" in WHY else "cc",
    lambda: WHY is None,
    f"native FMUs not built: {WHY}",
)

NAMES = [
    "FtcfController2",
    "FtcfController3",
    "FtcfPlantPulledCar",
    "FtcfPlantTunnelDiode",
    "FtcfPlantVanDerPol",
    "FtcfReference",
]
INPUTS = {
    "FtcfController2": {"x[1]": 0.2, "x[2]": 0.5, "xd": 0.0, "xd_dot": 0.05},
    "FtcfController3": {"x[1]": 0.2, "x[2]": 0.5, "x[3]": -0.1, "xd": 0.0, "xd_dot": 0.05},
    "FtcfPlantPulledCar": {"u": 1.5},
    "FtcfPlantTunnelDiode": {"u": 0.3},
    "FtcfPlantVanDerPol": {"u": -0.3},
    "FtcfReference": {},
}
HEADER = 24  # magic (8), model hash (8), State size (8); then the State


# ------------------------------------------------------------------ the blob's fields
class Blob:
    """A serialized state of a native FMI 2.0 FMU, with the offsets of its fields
    (fmi2.c's State: v[NVARS], s[], t_next, time, then has_t_next, phase, started,
    dirty, initialized as ints and 4 bytes of padding)."""

    def __init__(self, data: bytes) -> None:
        self.data = bytearray(data)

    def v(self, vr: int) -> int:
        return HEADER + 8 * vr

    def int_at(self, name: str) -> int:
        k = ["has_t_next", "phase", "started", "dirty", "initialized"].index(name)
        return len(self.data) - 24 + 4 * k

    def put_double(self, offset: int, value: float) -> bytes:
        out = bytearray(self.data)
        out[offset : offset + 8] = struct.pack("<d", value)
        return bytes(out)

    def put_int(self, name: str, value: int) -> bytes:
        out, off = bytearray(self.data), self.int_at(name)
        out[off : off + 4] = struct.pack("<i", value)
        return bytes(out)


def _stepped(path, name, steps=5):
    h = Host(path, "blob")
    h.init()
    h.set(INPUTS[name])
    for k in range(steps):
        h.fmu.doStep(k * 1e-3, 1e-3)
    return h


def _refused(h, data: bytes, expect: str):
    outs = h.outputs()
    before = h.get(*outs)
    with pytest.raises(FMICallException) as e:
        h.fmu.deSerializeFMUstate(data)
    assert e.value.status == 3  # fmi2Error
    text = h.messages[-1][1]
    assert "fmi2DeSerializeFMUstate: refused, nothing changed" in text and expect in text, text
    assert h.get(*outs) == before  # the instance is as it was
    h.fmu.doStep(h.fmu.getRealStatus(fmi2LastSuccessfulTime), 1e-3)  # and steps on


@pytest.mark.parametrize("name", NAMES)
def test_a_damaged_serialized_state_is_refused_and_changes_nothing(built_fmus, name):
    path = built_fmus[f"{name}Native"]
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    ints = [v.name for v in md.modelVariables if v.type == "Integer"]
    bools = [v.name for v in md.modelVariables if v.type == "Boolean"]
    h = _stepped(path, name)
    try:
        state = h.fmu.getFMUstate()
        good = h.fmu.serializeFMUstate(state)
        h.fmu.freeFMUstate(state)
        blob = Blob(good)
        # The phase indexed a table of 7 names unchecked (an out-of-bounds read).
        for phase in (7, 99, -1, 2**31 - 1):
            _refused(h, blob.put_int("phase", phase), f"phase = {phase} is not one of 0..6")
        _refused(h, blob.put_int("initialized", 2), "initialized = 2 is not 0 or 1")
        # Integers came back through (int) of a double: 1e300 or NaN was undefined.
        for value, shown in (
            (1e300, "1.0000000000000001e+300"),
            (float("nan"), "nan"),
            (2.5, "2.5"),
            (2.0**31, "2147483648"),
        ):
            _refused(
                h,
                blob.put_double(blob.v(vr[ints[0]]), value),
                f"Integer {ints[0]} = {shown} is not a 32-bit integer",
            )
        if bools:
            _refused(
                h,
                blob.put_double(blob.v(vr[bools[0]]), 0.5),
                f"Boolean {bools[0]} = 0.5 is not 0 or 1",
            )
        t_next = len(blob.data) - 40
        _refused(h, blob.put_double(t_next, float("inf")), "t_next = inf is not finite")
        # A parameter outside the range exitInitializationMode enforces.
        if "substeps" in vr:
            _refused(
                h,
                blob.put_double(blob.v(vr["substeps"]), 0.0),
                f"invalid parameter: substeps = 0 is outside [1, {SUBSTEPS_MAX}]",
            )
        # Another version of the format, no magic, a truncated or lengthened buffer.
        _refused(h, good[:6] + b"02" + good[8:], "format version 02; this FMU reads 03")
        _refused(h, b"\0" * len(good), "do not start with a state's magic")
        _refused(h, good[:-8], f"{len(good) - 8} bytes holding a state of")
        _refused(h, good + b"\0" * 8, f"{len(good) + 8} bytes holding a state of")
        _refused(h, good[:10], "fewer than a state's header")
        # The good one still restores.
        h.fmu.setFMUstate(h.fmu.deSerializeFMUstate(good))
    finally:
        h.close()


def test_a_state_of_another_model_is_refused(built_fmus):
    """Before, only the size told two models' states apart: a state of another build of
    the same model (another GUID, the same size) was taken, its parameters included."""
    a = _stepped(built_fmus["FtcfPlantPulledCarNative"], "FtcfPlantPulledCar")
    b = _stepped(built_fmus["FtcfPlantVanDerPolNative"], "FtcfPlantVanDerPol")
    try:
        sa = a.fmu.getFMUstate()
        data = a.fmu.serializeFMUstate(sa)
        a.fmu.freeFMUstate(sa)
        _refused(b, data, "a state of another model (not of GUID")
        sb = b.fmu.getFMUstate()
        own = Blob(b.fmu.serializeFMUstate(sb))
        b.fmu.freeFMUstate(sb)
        _refused(
            b, own.put_double(8, struct.unpack("<d", data[8:16])[0]), "a state of another model"
        )
    finally:
        a.close()
        b.close()


def test_a_non_finite_state_and_time_of_an_fmi3_blob_are_refused(built_fmus):
    path = built_fmus["FtcfPlantPulledCarNativeFmi3"]
    md = read_model_description(str(path))
    messages = []
    fmu = FMU3Slave(
        guid=md.instantiationToken,
        unzipDirectory=extract(str(path)),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="p",
    )
    fmu.instantiate(
        loggingOn=True, logMessage=lambda env, status, cat, msg: messages.append(msg.decode())
    )
    try:
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        fmu.doStep(0.0, 1e-3)
        state = fmu.getFMUState()
        good = bytes(fmu.serializeFMUState(state))
        fmu.freeFMUState(state)
        bad_time = struct.pack("<d", float("nan")) + good[8:]
        with pytest.raises(FMICallException):
            fmu.deserializeFMUState(bad_time)
        assert "the state's time is not finite" in messages[-1]
        # The plant's x[1] is the first double of the State behind both headers.
        n_vars = len(
            read_model_description(str(built_fmus["FtcfPlantPulledCarNative"])).modelVariables
        )
        off = 8 + HEADER + 8 * n_vars
        bad_x = good[:off] + struct.pack("<d", float("inf")) + good[off + 8 :]
        with pytest.raises(FMICallException):
            fmu.deserializeFMUState(bad_x)
        assert "state s[0] = inf is not finite" in messages[-1]
        fmu.setFMUState(fmu.deserializeFMUState(good))
    finally:
        fmu.terminate()
        fmu.freeInstance()


# --------------------------------------------------------------- the other defects
@pytest.mark.parametrize("name", ["FtcfController2", "FtcfPlantPulledCar"])
def test_substeps_has_a_maximum_in_the_description_and_in_the_fmu(built_fmus, name):
    """substeps = 2^31 - 1 made one doStep run 2^31 steps (a hang from a legal call)."""
    for kind in ("", "Native"):
        path = built_fmus[f"{name}{kind}"]
        var = {v.name: v for v in read_model_description(str(path)).modelVariables}
        assert var["substeps"].min == "1" and var["substeps"].max == str(SUBSTEPS_MAX)
    h = Host(built_fmus[f"{name}Native"], "sub")
    try:
        h.fmu.setupExperiment(startTime=0.0)
        h.fmu.enterInitializationMode()
        h.set({"substeps": 2**31 - 1})
        with pytest.raises(FMICallException):
            h.fmu.exitInitializationMode()
        assert f"substeps = 2147483647 is outside [1, {SUBSTEPS_MAX}]" in h.log_text()
    finally:
        h.fmu.freeInstance()


def test_a_step_whose_end_is_not_finite_is_refused(built_fmus):
    """Once t_next had overflowed to +inf, every later point was accepted, backwards too."""
    h = Host(built_fmus["FtcfReferenceNative"], "big")
    try:
        h.init(t0=1.7e308)
        with pytest.raises(FMICallException) as e:
            h.fmu.doStep(1.7e308, 1.7e308)
        assert e.value.status == 3
        assert "ends at t = inf, not a finite time" in h.messages[-1][1]
        with pytest.raises(FMICallException):  # no going back
            h.fmu.doStep(0.0, 1e-3)
        h.fmu.doStep(1.7e308, 1e300)  # the FMU is still at 1.7e308 and steps on
    finally:
        h.close()


@pytest.mark.parametrize("name", ["FtcfController2", "FtcfPlantVanDerPol"])
def test_set_continuous_states_refuses_a_non_finite_state(built_fmus, name):
    md = read_model_description(str(built_fmus[f"{name}Native"]))
    messages = []
    fmu = FMU2Model(
        guid=md.guid,
        unzipDirectory=extract(str(built_fmus[f"{name}Native"])),
        modelIdentifier=md.modelExchange.modelIdentifier,
        instanceName="me",
    )
    cb = fmi2_callbacks(lambda env, inst, status, cat, msg: messages.append(msg.decode()))
    fmu.instantiate(callbacks=cb, loggingOn=True)
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.enterContinuousTimeMode()
        nx = md.numberOfContinuousStates
        x = (ctypes.c_double * nx)(*([0.1] * nx))
        fmu.setContinuousStates(x, nx)
        x[nx - 1] = float("nan")
        with pytest.raises(FMICallException):
            fmu.setContinuousStates(x, nx)
        assert (
            f"x[{nx - 1}]" in messages[-1]
            and "is not finite; the states are unchanged" in messages[-1]
        )
        got = (ctypes.c_double * nx)()
        fmu.getContinuousStates(got, nx)
        assert list(got) == [0.1] * nx
    finally:
        fmu.terminate()
        fmu.freeInstance()


def test_the_status_calls_after_a_discarded_step(built_fmus):
    """FMI 2.0 section 4.2.3: a master asks fmi2LastSuccessfulTime and fmi2Terminated
    after fmi2Discard; before, the native FMUs answered fmi2Discard to both."""
    h = Host(built_fmus["FtcfController2Native"], "status")
    try:
        h.init()
        h.set(INPUTS["FtcfController2"])
        h.fmu.doStep(0.0, 1e-3)
        assert h.fmu.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(1e-3, abs=0)
        assert h.fmu.getBooleanStatus(fmi2Terminated) is False
        with pytest.raises(FMICallException) as e:
            h.fmu.doStep(1e-3, -1e-3)
        assert e.value.status == 2  # fmi2Discard
        assert h.fmu.getBooleanStatus(fmi2Terminated) is True
        assert h.fmu.getRealStatus(fmi2LastSuccessfulTime) == 1e-3
        status = ctypes.c_int()
        rc = h.fmu.dll.fmi2GetStatus(h.fmu.component, 0, ctypes.byref(status))  # DoStepStatus
        assert rc == 2 and "no fmi2DoStepStatus or fmi2PendingStatus" in h.messages[-1][1]
        rc = h.fmu.dll.fmi2GetRealStatus(
            h.fmu.component, fmi2Terminated, ctypes.byref(ctypes.c_double())
        )
        assert rc == 2 and "this FMU answers fmi2LastSuccessfulTime (2)" in h.messages[-1][1]
        state = h.fmu.getFMUstate()  # roll back: no longer terminated
        h.fmu.freeFMUstate(state)
        h.fmu.reset()
        h.init()
        assert h.fmu.getBooleanStatus(fmi2Terminated) is False
    finally:
        h.close()


def test_fmpy_simulate_ends_cleanly_on_a_discarded_step(built_fmus):
    """`fmpy simulate FtcfController2Native.fmu --output-interval -0.001` ended with an
    exception naming the status call; it now stops at the last successful time."""
    res = simulate_fmu(
        str(built_fmus["FtcfController2Native"]),
        stop_time=0.01,
        output_interval=-0.001,
        output=["u"],
    )
    assert len(res) >= 1 and res["time"][-1] == 0.0


def test_fmi3_do_step_reports_terminate_and_last_time_after_a_discard(built_fmus):
    path = built_fmus["FtcfController2NativeFmi3"]
    md = read_model_description(str(path))
    fmu = FMU3Slave(
        guid=md.instantiationToken,
        unzipDirectory=extract(str(path)),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="c",
    )
    fmu.instantiate()
    try:
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        fmu.doStep(0.0, 1e-3)
        ev, term, early = ctypes.c_bool(), ctypes.c_bool(True), ctypes.c_bool()
        last = ctypes.c_double(-1.0)
        rc = fmu.dll.fmi3DoStep(
            fmu.component,
            1e-3,
            1e-3,
            True,
            ctypes.byref(ev),
            ctypes.byref(term),
            ctypes.byref(early),
            ctypes.byref(last),
        )
        assert rc == 0 and term.value is False and last.value == 2e-3
        rc = fmu.dll.fmi3DoStep(
            fmu.component,
            2e-3,
            0.0,
            True,
            ctypes.byref(ev),
            ctypes.byref(term),
            ctypes.byref(early),
            ctypes.byref(last),
        )
        assert rc == 2 and term.value is True and last.value == 2e-3
    finally:
        fmu.terminate()
        fmu.freeInstance()


def test_a_refused_fmi3_update_discrete_states_writes_no_output(built_fmus):
    """Before, the local event info was copied into the host's outputs even when the
    call was refused and had left it unwritten (uninitialised stack bytes)."""
    path = built_fmus["FtcfPlantPulledCarNativeFmi3"]
    md = read_model_description(str(path))
    fmu = FMU3Model(
        guid=md.instantiationToken,
        unzipDirectory=extract(str(path)),
        modelIdentifier=md.modelExchange.modelIdentifier,
        instanceName="m",
    )
    fmu.instantiate()
    inst = fmu.component
    try:
        flags = [ctypes.c_bool(True) for _ in range(5)]
        next_time = ctypes.c_double(-777.0)
        # In the instantiated phase the call is refused.
        rc = fmu.dll.fmi3UpdateDiscreteStates(
            inst, *[ctypes.byref(f) for f in flags], ctypes.byref(next_time)
        )
        assert rc == 3
        assert [f.value for f in flags] == [True] * 5 and next_time.value == -777.0
    finally:
        fmu.freeInstance()


def test_fmi3_log_categories_name_fmi3_statuses(built_fmus):
    for name in NAMES:
        with zipfile.ZipFile(built_fmus[f"{name}NativeFmi3"]) as zf:
            text = zf.read("modelDescription.xml").decode()
        cats = text[text.index("<LogCategories>") : text.index("</LogCategories>")]
        assert "fmi3Warning" in cats and "fmi2" not in cats


# ------------------------------------------------------------ the sanitizer harness
FUZZ_C = os.path.join(os.path.dirname(__file__), "c_host", "fuzz_native.c")
#: Calls per model and seed (FTCF_FUZZ_NATIVE_CALLS raises it; docs/reliability.md).
FUZZ_CALLS = int(os.environ.get("FTCF_FUZZ_NATIVE_CALLS", "100000"))
FUZZ_SEEDS = int(os.environ.get("FTCF_FUZZ_NATIVE_SEEDS", "2"))
SANITIZE = [
    "-fsanitize=address,undefined,float-cast-overflow",
    "-fno-sanitize-recover=all",
    "-fno-omit-frame-pointer",
]


def _sanitizer_compiler():
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None, "no C compiler"
    probe = subprocess.run(
        [cc, *SANITIZE, "-x", "c", "-", "-o", os.devnull],
        input="int main(void){return 0;}",
        capture_output=True,
        text=True,
    )
    if probe.returncode != 0:
        return None, f"{cc} cannot build with {' '.join(SANITIZE)}: {probe.stderr.strip()[:200]}"
    return cc, None


@pytest.mark.fuzz
@pytest.mark.parametrize("name", NAMES)
def test_the_sanitizer_fuzz_harness_runs_clean(built_fmus, name, tmp_path):
    cc, why = _sanitizer_compiler()
    if cc is None:
        needs("cc", why)
    with zipfile.ZipFile(built_fmus[f"{name}NativeFmi3"]) as zf:
        zf.extractall(tmp_path)
    src = tmp_path / "sources"
    gen = sorted(str(p) for p in src.glob("*_gen.c"))
    exe = tmp_path / "fuzz"
    cmd = [
        cc,
        "-std=c99",
        "-D_POSIX_C_SOURCE=200809L",
        "-g",
        "-O1",
        *SANITIZE,
        "-Wall",
        "-Werror",
        "-I",
        str(src),
        "-I",
        str(_fmi_headers()),
        "-o",
        str(exe),
        FUZZ_C,
        str(src / "fmi2.c"),
        str(src / "fmi3.c"),
        *gen,
        "-lm",
    ]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    md = read_model_description(str(built_fmus[f"{name}Native"]))
    env = {
        **os.environ,
        "ASAN_OPTIONS": "detect_leaks=1:abort_on_error=1",
        "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1",
    }
    for seed in range(1, FUZZ_SEEDS + 1):
        args = [
            str(exe),
            md.guid,
            str(len(md.modelVariables)),
            str(md.numberOfContinuousStates),
            str(seed),
            str(FUZZ_CALLS),
        ]
        p = subprocess.run(args, capture_output=True, text=True, env=env, timeout=600)
        assert p.returncode == 0 and p.stdout.startswith("ok"), (seed, p.stderr[-3000:])
        assert f"ok {FUZZ_CALLS} calls" in p.stdout


def test_model_exchange_tolerances_as_documented(built_fmus):
    """docs/fmus.md, "Model Exchange under tight tolerances": fmpy's CVode finishes at
    rtol 1e-6 on the FMU as built, and at 1e-8 once the filter states' nominals are
    1e4 (their absolute tolerance 1e-4), with u(1) at the converged -58.5132."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "me_tolerance_check", Path(__file__).parents[1] / "docs" / "me_tolerance_check.py"
    )
    check = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(check)
    check.FMU = built_fmus["FtcfController2Native"]
    import fmpy.sundials

    saved = fmpy.sundials.CVodeSolver.__init__
    fmpy.sundials.CVodeSolver.__init__ = check._patched
    try:
        reached, _ = check.run(1e-6, {})
        assert reached.startswith("1 s"), reached
        reached, _ = check.run(1e-8, {"filter_scale": 100.0})
        assert reached.startswith("1 s"), reached
        u1 = float(reached.split("u(1) = ")[1].rstrip(")"))
        assert abs(u1 - -58.5132) < 1e-3
        reached, _ = check.run(1e-8, {})
        assert reached.startswith("stopped at t = 0.0"), reached  # the documented limit
    finally:
        fmpy.sundials.CVodeSolver.__init__ = saved
