"""The loop between controller and plant: measurement noise, actuator
saturation, a sampled controller with a zero-order hold, model mismatch; the same
numbers from the master with the FMUs and from the in-process sampled engine."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from ci_skips import needs
from conftest import SCENARIOS, load

from ftcf_fmu.engines.cosim import simulate_cosim
from ftcf_fmu.engines.kernel import c_loop_available
from ftcf_fmu.engines.sampled import simulate_sampled
from ftcf_fmu.errors import ScenarioError
from ftcf_fmu.scenario import Experiment, Loop, load_scenario


def _with(loop: Loop, t_end: float = 2.0, name: str = "ex2_case1"):
    sc = load(name)
    return dataclasses.replace(sc, loop=loop, experiment=Experiment(0.0, t_end, sc.experiment.step))


LOOPS = {
    "noise": Loop(noise_std=(0.002, 0.01), noise_seed=7),
    "saturation": Loop(u_max=10.0),
    "period": Loop(controller_period=0.005),
    "mismatch": Loop(mismatch={"M": 1.3, "Fd": 0.8}),
    "all": Loop(noise_std=(0.002, 0.0), u_max=15.0, controller_period=0.004, mismatch={"M": 1.2}),
}


@pytest.mark.parametrize("native", [False, True], ids=["pythonfmu", "native"])
@pytest.mark.parametrize("kind", list(LOOPS))
def test_the_master_and_the_sampled_engine_run_the_same_loop(built_fmus, kind, native):
    if native and "FtcfController2Native" not in built_fmus:
        needs("cc", "no native FMUs here")
    sc = _with(LOOPS[kind])
    fmus = built_fmus["FtcfController2"].parent
    co = simulate_cosim(sc, fmus=fmus, native=native, progress=False, log=lambda m: None)
    inproc = simulate_sampled(sc)
    np.testing.assert_allclose(co.x, inproc.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(co.u, inproc.u, rtol=0, atol=1e-9)
    plain = simulate_sampled(_with(Loop()))
    assert np.max(np.abs(inproc.x[:, 0] - plain.x[:, 0])) > 1e-6  # the loop changed the run


def test_saturation_bounds_what_reaches_the_plant():
    tr = simulate_sampled(_with(Loop(u_max=10.0)))
    free = simulate_sampled(_with(Loop()))
    assert np.max(np.abs(free.u)) > 40 and np.max(np.abs(tr.u)) == 10.0


def test_a_sampled_controller_holds_u_between_its_samples():
    tr = simulate_sampled(_with(Loop(controller_period=0.01), t_end=1.0))
    u = tr.u.reshape(-1)[:1000].reshape(100, 10)  # ten steps of 1 ms per sample
    assert np.all(u == u[:, :1])


def test_the_noise_is_seeded_white_and_of_the_given_size():
    loop = Loop(noise_std=(0.01, 0.0), noise_seed=3)
    a, b = loop.noise(20001, 2), loop.noise(20001, 2)
    assert np.array_equal(a, b) and np.all(a[:, 1] == 0)
    assert abs(a[:, 0].std() - 0.01) < 3e-4
    assert abs(np.corrcoef(a[1:, 0], a[:-1, 0])[0, 1]) < 0.03  # white: no lag-1 correlation
    assert not np.array_equal(a, Loop(noise_std=(0.01, 0.0), noise_seed=4).noise(20001, 2))


def test_mismatch_changes_the_plant_not_the_tuning():
    sc = _with(Loop(mismatch={"M": 2.0}))
    assert sc.make_plant().input_gain() == 0.5 and sc.nominal_plant().input_gain() == 1.0


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ("noise_std = -0.1", "noise_std[1] = -0.1 is outside [0, inf)"),
        ("noise_std = [0.1, 0.1, 0.1]", "noise_std: has 3 values, the plant has order n = 2"),
        ("noise_seed = -1", "noise_seed: expected an integer >= 0"),
        ("u_max = 0", "u_max = 0 is outside (0, inf)"),
        ("controller_period = 0.0015", "is not a whole number (>= 1) of experiment.step"),
        ("speed = 1", "loop.speed: unknown key"),
        ("[loop.mismatch]\nmass = 2", "loop.mismatch.mass: unknown key (allowed here: Fd, M, k0)"),
        ("[loop.mismatch]\nM = -1", "loop.mismatch.M = -1 is outside (0, inf)"),
    ],
)
def test_a_bad_loop_table_names_the_key(tmp_path, table, message):
    text = (SCENARIOS / "ex2_case1.toml").read_text()
    head = "" if table.startswith("[") else "[loop]\n"
    f = tmp_path / "s.toml"
    f.write_text(text + "\n" + head + table + "\n")
    with pytest.raises(ScenarioError) as exc:
        load_scenario(f)
    assert message in str(exc.value) and "s.toml" in str(exc.value)


def test_the_continuous_engines_refuse_noise_and_a_period_and_take_saturation():
    from ftcf_fmu.engines.batch import simulate_batch
    from ftcf_fmu.engines.monolithic import simulate_monolithic

    for loop in (Loop(noise_std=(0.01, 0.0)), Loop(controller_period=0.002)):
        with pytest.raises(ScenarioError, match="need the cosim or sampled engine"):
            simulate_monolithic(_with(loop, 0.1))
        with pytest.raises(ScenarioError, match="need the cosim or sampled engine"):
            simulate_batch(_with(loop, 0.1), np.array([[0.2, 0.5]]))
    tr = simulate_monolithic(_with(Loop(u_max=5.0), 0.5))
    assert np.max(np.abs(tr.u)) <= 5.0


@pytest.mark.parametrize("kind", ["pid", "adrc"])
def test_a_baseline_fmu_runs_the_same_loop_as_in_process(built_fmus, kind):
    from ftcf_fmu.studies.compare import controller_for, sampled_controller

    sc = _with(Loop(noise_std=(0.001, 0.0), u_max=20.0, controller_period=0.002), t_end=1.0)
    params = controller_for(sc, kind, tune=False)
    fmus = built_fmus["FtcfController2"].parent
    co = simulate_cosim(sc, fmus=fmus, controller=params, progress=False, log=lambda m: None)
    inproc = simulate_sampled(sc, controller=sampled_controller(params, sc.n))
    np.testing.assert_allclose(co.x, inproc.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(co.u, inproc.u, rtol=0, atol=1e-9)


def test_a_sweep_varies_the_loop(tmp_path):
    from ftcf_fmu.studies.sweep import expand, load_sweep, run_one

    f = tmp_path / "sw.toml"
    f.write_text(
        f'scenario = "{SCENARIOS / "ex2_case1.toml"}"\nengine = "sampled"\nstop_time = 0.5\n'
        '[grid]\n"loop.u_max" = [5.0, 10.0]\n"loop.noise_std" = [0.0, 0.01]\n'
    )
    sw = load_sweep(f)
    rows = [run_one(sw.scenario_data, "x", ch, "sampled", "paper", 0.5, None) for ch in expand(sw)]
    assert [r["status"] for r in rows] == ["ok"] * 4
    assert [r["peak_u"] for r in rows] == [5.0, 5.0, 10.0, 10.0]
    assert rows[0]["iae"] != rows[1]["iae"]  # the noise changed the run


@pytest.mark.needs(
    "cc", c_loop_available, "no compiled master loop here (no C compiler, or FTCF_NO_COMPILED)"
)
@pytest.mark.parametrize("native", [False, True], ids=["pythonfmu", "native"])
@pytest.mark.parametrize("kind", list(LOOPS))
def test_the_masters_c_loop_records_the_python_loops_rows_bit_for_bit(built_fmus, kind, native):
    """What differs: the master's stepping loop, c/kernel.c over the FMUs' function
    pointers against kernel.run's Python loop over ctypes prototypes (``loop="c"`` raises
    where C cannot run, so each side is the loop it names); the FMUs are the same."""
    if native and "FtcfController2Native" not in built_fmus:
        needs("cc", "no native FMUs here")
    sc = _with(LOOPS[kind], t_end=0.5)
    fmus = built_fmus["FtcfController2"].parent
    run = {
        loop: simulate_cosim(
            sc, fmus=fmus, native=native, progress=False, log=lambda m: None, loop=loop
        )
        for loop in ("c", "python")
    }
    assert run["c"].method == "the master's loop in C"
    assert run["python"].method == "the master's loop in Python"
    for name in ("x", "u", "xd", "xd_dot"):
        a, b = getattr(run["c"], name), getattr(run["python"], name)
        assert a.shape == b.shape and a.size > 0, name
        assert np.array_equal(a, b), name
    for name in ("kappa", "phi", "A_hat"):
        a, b = getattr(run["c"].signals, name), getattr(run["python"].signals, name)
        assert np.array_equal(a, b), name
