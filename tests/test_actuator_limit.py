"""The law told its actuator's limit (docs/law.md §8): the output is sat(u_c), the
excess b (sat(u_c) - u_c) drives the last compensation signal, the observer sees the
input applied; untold (u_max = inf) the law is the paper's bit for bit. The targets of
docs/comparison.md: ex2_case1 with the fair-tuned gains keeps the paper's claim at
u_max = 4.9 and 1.5 told, on the master with the pythonfmu and the native FMUs."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from ci_skips import needs
from conftest import ROOT, load

from ftcf_fmu.core.law import Law
from ftcf_fmu.errors import ParameterError
from ftcf_fmu.scenario import Loop

TUNED = json.loads((ROOT / "docs/fair-tune/paper-cases-law-pid/fair_tuning.json").read_text())
GAINS = TUNED["paper"]["values"]


def _states(law, sc, k=64, seed=3):
    rng = np.random.default_rng(seed)
    x = np.asarray(sc.x0) + rng.normal(0, 0.5, (k, sc.n))
    s = law.initial_state(x, 0.1, 0.05) + rng.normal(0, 0.3, (k, law.size))
    return s, x


def test_the_told_law_saturates_and_feeds_the_excess_to_psi_n_and_the_observer():
    sc = load("ex2_case1")
    free, told = Law(sc.controller), Law(sc.controller.replace(u_max=2.0, input_gain=1.5))
    s, x = _states(free, sc)
    u0, ds0, sig0 = Law(sc.controller.replace(input_gain=1.5)).rhs(s, x, 0.1, 0.05)
    u, ds, sig = told.rhs(s, x, 0.1, 0.05)
    assert np.all(np.abs(u) <= 2.0) and np.any(np.abs(u0) > 2.0)
    np.testing.assert_array_equal(u, np.clip(u0, -2.0, 2.0))
    excess = 1.5 * (u - u0)  # b (sat(u_c) - u_c)
    last = told.s_psi.stop - 1
    np.testing.assert_allclose(ds[:, last], ds0[:, last] + excess, rtol=0, atol=1e-12)
    xi_n = told.s_xi.stop - 1  # xi_n' = b u + h_n + A_n: the input applied
    np.testing.assert_allclose(ds[:, xi_n], ds0[:, xi_n] + excess, rtol=0, atol=1e-12)
    keep = np.ones(told.size, bool)
    keep[[last, xi_n]] = False
    np.testing.assert_array_equal(ds[:, keep], ds0[:, keep])  # nothing else changes
    for a, b in zip(sig, sig0, strict=True):
        np.testing.assert_array_equal(a, b)


def test_untold_the_excess_is_exactly_zero_in_the_generated_c():
    """The C is traced with u_max as a symbol and runs with inf: the clip is the
    identity and the excess exactly 0, so psi_n' is -l_{n,1} psi_n to the bit (and the
    whole law numpy's to rounding, as before the limit existed; numpy's own law has no
    clip at inf: the engines' runs were compared bit for bit against the code before)."""
    from ftcf_fmu.compiled.cache import fast_law

    sc = load("ex2_case2")
    assert sc.controller.u_max == math.inf
    compiled = fast_law(sc.controller)
    if compiled is None:
        needs("cc", "no compiled law here")
    law = Law(sc.controller)
    s, x = _states(law, sc)
    last = law.s_psi.stop - 1
    for i in range(len(s)):
        u, ds, _ = law.rhs(s[i], x[i], 0.1, 0.05)
        uc, dsc, _ = compiled.rhs(s[i], x[i], 0.1, 0.05)
        assert dsc[last] == -law.l1[-1] * s[i][last]
        assert abs(u - uc) <= 1e-12 * max(1.0, abs(u))
        np.testing.assert_allclose(ds, dsc, rtol=1e-12, atol=1e-12)


def test_told_the_generated_c_equals_numpy():
    from ftcf_fmu.compiled.cache import fast_law

    sc = load("ex2_case1")
    p = sc.controller.replace(u_max=1.0)
    compiled = fast_law(p)
    if compiled is None:
        needs("cc", "no compiled law here")
    law = Law(p)
    s, x = _states(law, sc)
    for i in range(len(s)):
        u, ds, _ = law.rhs(s[i], x[i], 0.1, 0.05)
        uc, dsc, _ = compiled.rhs(s[i], x[i], 0.1, 0.05)
        assert abs(u - uc) <= 1e-12 * max(1.0, abs(u))
        np.testing.assert_allclose(ds, dsc, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan])
def test_a_bad_u_max_is_refused_with_its_range(bad):
    with pytest.raises(ParameterError, match=r"u_max = .* is outside \(0, inf\]"):
        load("ex2_case1").controller.replace(u_max=bad)


def test_the_scenario_and_both_controller_fmus_take_u_max(tmp_path, built_fmus):
    from fmpy import read_model_description

    from ftcf_fmu.scenario import load_scenario

    text = (ROOT / "scenarios/ex2_case1.toml").read_text()
    f = tmp_path / "told.toml"
    f.write_text(text.replace("[controller]", "[controller]\nu_max = 4.9", 1))
    assert load_scenario(f).controller.u_max == 4.9
    for kind in (
        "FtcfController2",
        "FtcfController2Native",
        "FtcfController3Native",
        "FtcfController2NativeFmi3",
    ):
        var = {v.name: v for v in read_model_description(str(built_fmus[kind])).modelVariables}
        assert var["u_max"].causality == "parameter" and float(var["u_max"].start) == math.inf


def _told(name, u_max, told=True):
    sc = load(name)
    c = sc.controller.replace(**GAINS)
    c = c.replace(u_max=u_max) if told else c
    return dataclasses.replace(sc, controller=c, loop=Loop(u_max=u_max))


@pytest.mark.parametrize("u_max", [4.9, 1.5])
@pytest.mark.parametrize("native", [False, True], ids=["pythonfmu", "native"])
def test_the_claim_holds_under_the_limit_told_on_the_master(u_max, native):
    from ftcf_fmu.engines.cosim import simulate_cosim

    sc = _told("ex2_case1", u_max)
    tr = simulate_cosim(sc, native=native, progress=False, log=lambda m: None)
    assert np.max(np.abs(tr.u)) <= u_max
    e = np.abs(tr.x[:, 0] - tr.xd)[tr.time >= sc.after]
    assert e.max() < sc.band, e.max()


@pytest.mark.parametrize("name", ["ex1_case1", "ex1_case2", "ex2_case1", "ex2_case2", "ex2_case3"])
def test_told_at_ten_percent_every_case_tracks_and_untold_it_does_not(name):
    """At 10 % of the peak |u| of the law at the paper's gains (the fair comparison's
    limit): told, the claim holds with no limit cycle (the last 25 s quiet); untold,
    the same gains lose the claim (docs/comparison.md)."""
    from ftcf_fmu.engines.sampled import simulate_sampled

    sc0 = load(name)
    u_max = 0.1 * float(np.max(np.abs(simulate_sampled(sc0).u)))
    results = {}
    for told in (True, False):
        sc = _told(name, u_max, told)
        tr = simulate_sampled(sc)
        results[told] = np.abs(tr.x[:, 0] - tr.xd)[tr.time >= sc.after].max()
    assert results[True] < 0.01 * sc0.band  # no limit cycle: far inside the band
    assert results[False] > sc0.band


def test_the_adrc_takes_pyadrcs_limit_and_its_fmu_the_parameter(built_fmus):
    """AdrcParams.u_max is pyadrc's m_lim (its observer takes the limited u): within
    the limit, and a different run from the untold ADRC clipped by the loop."""
    from fmpy import read_model_description

    from ftcf_fmu.baselines import AdrcController, AdrcParams
    from ftcf_fmu.engines.sampled import simulate_sampled

    sc = dataclasses.replace(load("ex2_case1"), loop=Loop(u_max=4.9))
    p = AdrcParams(b0=3.469, w_cl=12.22, k_eso=11.33)
    free = simulate_sampled(sc, controller=AdrcController(p), stop_time=5.0)
    told = simulate_sampled(
        sc, controller=AdrcController(dataclasses.replace(p, u_max=4.9)), stop_time=5.0
    )
    assert np.max(np.abs(told.u)) <= 4.9
    e = lambda tr: np.abs(tr.x[:, 0] - tr.xd)[tr.time >= 4.0].max()  # noqa: E731
    assert e(told) < 0.01 < e(free)  # the limited observer does not wind up
    with pytest.raises(ParameterError, match="u_max"):
        AdrcParams(b0=1.0, w_cl=1.0, u_max=-1.0)
    var = {v.name: v for v in read_model_description(str(built_fmus["FtcfAdrc2"])).modelVariables}
    assert var["u_max"].causality == "parameter" and float(var["u_max"].start) == 0.0


def test_the_me_engine_and_the_oracle_run_the_told_law(built_fmus):
    """The native FMUs as Model Exchange FMUs (their u_max parameter) against the oracle
    on the same integrator, and the oracle's CVODE with the limit in its generated loop."""
    from ftcf_fmu.engines.modelexchange import simulate_me
    from ftcf_fmu.engines.monolithic import simulate_monolithic

    sc = _told("ex2_case1", 4.9)
    me = simulate_me(sc, fmus=built_fmus["FtcfController2Native"].parent, stop_time=3.0)
    rk = simulate_monolithic(sc, method="RK45", stop_time=3.0)
    cv = simulate_monolithic(sc, stop_time=3.0)
    assert np.max(np.abs(me.u)) <= 4.9 and np.max(np.abs(cv.u)) <= 4.9
    assert np.max(np.abs(me.x[:, 0] - rk.x[:, 0])) < 1e-4
    assert np.max(np.abs(cv.x[:, 0] - rk.x[:, 0])) < 1e-4  # measured 2.1e-5


def test_a_batch_refuses_runs_told_different_limits():
    """A batch stacks only the per-step and per-filter gains: runs that differ in u_max
    (or input_gain) are refused, not run with the first run's."""
    from ftcf_fmu.engines.batch import stacked_law
    from ftcf_fmu.errors import InputError

    c = load("ex2_case1").controller
    with pytest.raises(InputError, match=r"controller\[1\]\.u_max = 2\.0 differs"):
        stacked_law([c, c.replace(u_max=2.0)])
    with pytest.raises(InputError, match=r"controller\[1\]\.input_gain = 3\.0 differs"):
        stacked_law([c, c.replace(input_gain=3.0)])
