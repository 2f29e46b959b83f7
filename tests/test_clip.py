"""The actuator clip has one rule (``ftcf_fmu.core.ops.CLIP_RULE``), and every place
that clips follows it to the bit: numpy's (the sampled engine's Python loop, the batch,
the ME engine's and the oracle's samples, the law's own told limit), the generated C
(CasADi's selects: the native FMUs, the compiled law and loops, the oracle's graph),
``ftcf_clip_to`` of c/loop.h (the kernel's and the ME engine's C) and the kernel's two loops
(``ftcf_transform`` of c/loop.h and its Python rendering). What differs: five
spellings in three languages; what must not: the result's bits on NaN, infinities,
signed zeros and values at and beyond the limit. And a NaN that reaches the controller
FMUs with a told limit comes out NaN and refused in both kinds (pythonfmu and native),
where C's ``fmin(fmax(nan, -m), m)`` gave a finite ``-m``."""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from ci_skips import needs

import ftcf_fmu.engines
from ftcf_fmu.compiled.cache import _compile_shared
from ftcf_fmu.compiled.codegen import _select_clip, generate_c
from ftcf_fmu.compiled.toolchain import _compiler
from ftcf_fmu.core.ops import NUMPY
from ftcf_fmu.engines.kernel import transform
from ftcf_fmu.scenario.parts import Loop

M = 2.5
U = np.array(
    [
        math.nan,
        math.inf,
        -math.inf,
        -0.0,
        0.0,
        M,
        -M,
        np.nextafter(M, 9),
        -np.nextafter(M, 9),
        1e300,
        -1e300,
        1.0,
        -1.75,
        5e-324,
    ]
)


def _bits(a) -> list[int]:
    return np.asarray(a, dtype=float).view(np.int64).tolist()


def _rule(u: float) -> float:
    """The rule as its words say, in plain Python."""
    if u < -M:
        return -M
    if u > M:
        return M
    return u + 0.0


def test_the_rule_keeps_nan_clips_infinities_and_reads_minus_zero_as_plus_zero():
    out = [_rule(u) for u in U]
    assert math.isnan(out[0]) and out[1] == M and out[2] == -M
    assert math.copysign(1.0, out[3]) == 1.0  # -0 reads +0


def test_numpy_and_the_loop_clip_follow_the_rule_bit_for_bit():
    want = _bits([_rule(u) for u in U])
    assert _bits(NUMPY.clip(U, M)) == want
    assert _bits([Loop(u_max=M).clip(float(u)) for u in U]) == want
    assert Loop().clip(-0.0) == 0.0 and math.copysign(1, Loop().clip(-0.0)) == -1  # no limit


def test_the_master_loops_python_transform_follows_the_rule():
    row = (ctypes.c_double * 2)()
    want = _bits([_rule(u) for u in U])
    got = []
    for u in U:
        row[0] = u
        transform((0, 1, [None], [(-M, M)]), row, 0)
        got.append(row[1])
    assert _bits(got) == want


def test_the_generated_c_and_the_hand_written_c_follow_the_rule(tmp_path):
    """The generated C of CasADi's selects (``codegen._select_clip``, the clip of every
    native FMU and compiled loop), ``ftcf_clip_to`` and ``ftcf_transform`` of c/loop.h
    (the kernel's and the ME engine's calls), compiled with the project's flags and
    called on the same values."""
    if _compiler() is None:
        needs("cc", "no C compiler (cc, gcc or clang) on PATH")
    u, m = ca.SX.sym("u"), ca.SX.sym("m")
    generate_c([ca.Function("gen_clip", [u, m], [_select_clip(u, m)])], tmp_path / "gen.c")
    harness = tmp_path / "harness.c"
    harness.write_text(
        '#include "loop.h"\n'
        "double loop_clip(double u, double m) { return ftcf_clip_to(u, -m, m); }\n"
        "double master_clip(double u, double m) {\n"
        "    double row[2] = {u, 0.0}, lo = -m, hi = m; int lim = 1;\n"
        "    const double *noise[1] = {0};\n"
        "    ftcf_call cl = {0};\n"
        "    cl.n = 1; cl.off = 1; cl.src = 0; cl.noise = noise; cl.limited = &lim;\n"
        "    cl.lo = &lo; cl.hi = &hi;\n"
        "    ftcf_transform(&cl, row, 0);\n"
        "    return row[1];\n"
        "}\n"
    )
    loops_c = Path(ftcf_fmu.engines.__file__).parent / "c"  # the engines' loops' C
    lib = ctypes.CDLL(
        str(
            _compile_shared(
                [harness, tmp_path / "gen.c"], tmp_path / "libclip.so", "-w", f"-I{loops_c}"
            )
        )
    )
    want = _bits([_rule(u) for u in U])
    for name in ("loop_clip", "master_clip"):
        f = lib[name]
        f.argtypes, f.restype = [ctypes.c_double, ctypes.c_double], ctypes.c_double
        assert _bits([f(float(u), M) for u in U]) == want, name
    pd = ctypes.POINTER(ctypes.c_double)
    gen = lib.gen_clip
    got = []
    for v in U:
        a, b, r = (ctypes.c_double(float(v)), ctypes.c_double(M), ctypes.c_double())
        args = (pd * 2)(ctypes.pointer(a), ctypes.pointer(b))
        res = (pd * 1)(ctypes.pointer(r))
        assert gen(args, res, None, None, 0) == 0
        got.append(r.value)
    assert _bits(got) == want, "the generated C"


@pytest.mark.parametrize("twin", ["", "Native"])
def test_a_nan_with_a_told_limit_comes_out_nan_and_refused_in_both_fmu_kinds(built_fmus, twin):
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    path = built_fmus[f"FtcfController2{twin}"]
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(
        guid=md.guid,
        unzipDirectory=extract(path),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="nan",
    )
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.setReal([vr["u_max"]], [M])
    s.exitInitializationMode()
    s.setReal([vr["x[1]"]], [math.nan])
    with pytest.raises(FMICallException) as exc:
        s.doStep(0.0, 1e-3)
    assert exc.value.status == 2  # fmi2Discard: the input is refused, named
    u = []
    try:
        u = s.getReal([vr["u"]])
    except FMICallException as e:  # the native twin refuses a non-finite output read
        assert e.status == 3
    assert not u or math.isnan(u[0])  # never the finite -u_max of fmin(fmax(nan, -m), m)
    s.terminate()
    s.freeInstance()
