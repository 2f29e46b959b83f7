"""The sampled engine's loop as one call into C (ftcf_fmu/fmu/native/c/sampled_loop.c)
against the Python loop over the same generated functions: bit for bit, on every
scenario kind and every feature of the loop (noise, a controller period, saturation,
mismatch, the controller's RK4 and substeps), and the same failures."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import load

from ftcf_fmu.engines.sampled import LawSampled, _compiled_loop, simulate_sampled
from ftcf_fmu.errors import SimulationError
from ftcf_fmu.fmu.native.compiled import fast_plant
from ftcf_fmu.scenario import Loop

pytestmark = pytest.mark.skipif(
    _compiled_loop(
        LawSampled(load("ex2_case1").controller), fast_plant(load("ex2_case1").make_plant())
    )
    is None,
    reason="no compiled law, plant or loop here (CasADi or a C compiler missing)",
)


def _same(a, b):
    for f in ("time", "x", "u", "xd", "xd_dot"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    for p, q in zip(a.signals, b.signals, strict=True):
        np.testing.assert_array_equal(p, q)


LOOPS = {
    "plain": Loop(),
    "noise": Loop(noise_std=(1e-3, 1e-2), noise_seed=4),
    "period": Loop(controller_period=0.005),
    "saturation": Loop(u_max=5.0),
    "mismatch": Loop(mismatch={"M": 1.2}),
    "all": Loop(noise_std=(1e-3, 0.0), u_max=20.0, controller_period=0.002, mismatch={"M": 0.9}),
}


@pytest.mark.parametrize("loop", list(LOOPS), ids=list(LOOPS))
def test_the_compiled_loop_is_the_python_loop_bit_for_bit_under_every_loop(loop):
    sc = dataclasses.replace(load("ex2_case1"), loop=LOOPS[loop])
    _same(simulate_sampled(sc, stop_time=5.0), simulate_sampled(sc, stop_time=5.0, compiled=False))


@pytest.mark.parametrize(
    "name",
    ["ex1_case1", "ex2_case3", "third_order_diode", "pendulum_equations", "dc_motor_equations"],
)
def test_the_compiled_loop_is_the_python_loop_on_every_kind_of_plant(name):
    sc = load(name)
    _same(simulate_sampled(sc, stop_time=5.0), simulate_sampled(sc, stop_time=5.0, compiled=False))


@pytest.mark.parametrize("method, substeps", [("euler", 3), ("rk4", 1), ("rk4", 2)])
def test_the_compiled_loop_integrates_the_controller_as_the_python_loop(method, substeps):
    sc = load("ex2_case2")
    ctrl = LawSampled(sc.controller, method=method, substeps=substeps)
    _same(
        simulate_sampled(sc, controller=ctrl, stop_time=3.0),
        simulate_sampled(sc, controller=ctrl, stop_time=3.0, compiled=False),
    )


def test_the_compiled_loop_fails_as_the_python_loop():
    sc = load("ex2_case1")
    msgs = []
    for compiled in (True, False):
        with pytest.raises(SimulationError) as e:
            simulate_sampled(sc, stop_time=2.0, abort_above=10.0, compiled=compiled)
        msgs.append(str(e.value))
    assert msgs[0] == msgs[1] and "passed abort_above = 10" in msgs[0]
    msgs = []
    for compiled in (True, False):  # a step of 0.1 s is too large for this loop: it diverges
        with pytest.raises(SimulationError) as e:
            simulate_sampled(sc, step=0.1, stop_time=5.0, compiled=compiled)
        msgs.append(str(e.value))
    assert msgs[0] == msgs[1] and "the loop diverged at t = 3.2 (x = [inf, nan]" in msgs[0]
