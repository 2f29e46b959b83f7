"""The monolithic oracle: its accuracy, and the paper's claims on the five cases."""

import dataclasses

import numpy as np
import pytest
from conftest import PAPER_CASES, ROOT, load

from ftcf_fmu.engines.monolithic import simulate_monolithic
from ftcf_fmu.metrics import max_abs_after

#: Stated accuracy of the default tolerances in x1 (docs/accuracy.md).
X1_ACCURACY = 1e-4


def test_accuracy_against_tighter_tolerances():
    # The transient (first 3 s) is where the two runs differ most (docs/accuracy.md);
    # "tight": 100 times tighter rtol and atol, filter_atol too.
    sc = load("ex2_case1")
    default = simulate_monolithic(sc, stop_time=3.0)
    tight = simulate_monolithic(sc, stop_time=3.0, rtol=3e-10, atol=3e-12, filter_atol=1e-6)
    dx1 = np.max(np.abs(default.x[:, 0] - tight.x[:, 0]))
    assert dx1 < X1_ACCURACY
    assert dx1 > 0  # two different computations, not the same numbers twice


def test_samples_on_the_integer_step_grid():
    sc = load("ex1_case1")
    tr = simulate_monolithic(sc, stop_time=0.5)
    k = np.arange(501)
    np.testing.assert_array_equal(tr.time, 0.0 + k * 1e-3)
    xd, xd_dot = sc.reference.evaluate(tr.time)
    np.testing.assert_array_equal(tr.xd, xd)
    assert tr.x[0, 0] == sc.x0[0] and tr.x[0, 1] == sc.x0[1]


@pytest.mark.slow
@pytest.mark.parametrize("name", PAPER_CASES)
def test_paper_claim_holds(name, monolithic_run):
    # Paper, section 3: |x1 - xd| < 5e-2 (Example 1) / 1e-2 (Example 2) for t >= 25 s.
    sc = load(name)
    tr = monolithic_run(name)
    assert tr.time[-1] == pytest.approx(50.0)
    err = max_abs_after(tr.time, tr.error, 25.0)
    assert err < sc.claim.band
    # ... and the loop did have something to do: the initial error is larger than the band
    # or the transient leaves it.
    assert np.max(np.abs(tr.error)) > sc.claim.band


@pytest.mark.slow
def test_third_order_scenario_tracks(monolithic_run):
    # Our bound for the third-order circuit: |x1 - xd| < 1e-2 for t >= 25 (it starts 0.3 off).
    tr = monolithic_run("third_order_diode")
    assert abs(tr.error[0]) == pytest.approx(0.3)
    assert max_abs_after(tr.time, tr.error, 25.0) < 1e-2


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ex2_case1", "third_order_diode"])
def test_last_compensation_signal_stays_zero(name, monolithic_run):
    """psi_n has no filtering error to compensate (docs/law.md): its derivative is
    exactly 0 wherever psi_n = 0 (checked on the law at 200 of the run's samples of x
    and the reference, the law's state its initial one with psi = 0), so it stays 0; CVODE's Newton corrector solves a linear system
    that mixes every state, which leaves roundoff there (1e-24 measured), nothing more."""
    from ftcf_fmu.core.law import Law

    tr = monolithic_run(name)
    assert np.max(np.abs(tr.signals.psi[:, -1])) < 1e-20
    assert np.max(np.abs(tr.signals.psi[:, 0])) > 1e-3  # psi_1 is driven
    sc = load(name)
    law = Law(sc.controller)
    x0 = np.asarray(sc.x0, dtype=float)
    s = law.initial_state(x0, tr.xd[0], tr.xd_dot[0])
    states = np.repeat(s[None, :], 200, axis=0)
    k = np.linspace(0, len(tr.time) - 1, 200).astype(int)
    states[:, law.s_psi] = 0.0
    _, ds, _ = law.rhs(states, tr.x[k], tr.xd[k], tr.xd_dot[k])
    assert np.all(ds[:, law.s_psi.stop - 1] == 0.0)


@pytest.mark.slow
def test_filter_gain_0_002_does_not_track():
    # docs/law.md §6.3: read as a filter gain, the paper's 0.002 leaves |x1 - xd| large.
    sc = load("ex2_case1")
    sc = dataclasses.replace(sc, controller=sc.controller.replace(c1=0.002, c2=0.002))
    tr = simulate_monolithic(sc)
    assert max_abs_after(tr.time, tr.error, 25.0) > 1.0


def test_nonfinite_state_is_a_simulation_error():
    """CVODE stops; the switch to solve_ivp (for the diagnosis) is warned; the error
    names the scenario and the time."""
    from ftcf_fmu.errors import FallbackWarning, SimulationError

    sc = load("ex2_case1")
    # The spring force k0 exp(-x1) x1 overflows for x1 = -800: an error, not NaN output.
    bad = dataclasses.replace(sc, x0=(-800.0, 0.0))
    with (
        pytest.warns(FallbackWarning, match="ran solve_ivp's RK45, not CVODE: CVODE stopped"),
        pytest.raises(SimulationError, match=r"ex2_case1.*non-finite at t = 0"),
    ):
        simulate_monolithic(bad, stop_time=1.0)


def test_a_diverging_run_on_cvode_says_one_thing_on_stderr(tmp_path, capfd):
    """CVODE stops; solve_ivp gives the diagnosis; SUNDIALS prints nothing."""
    from ftcf_fmu.cli import main

    text = (ROOT / "scenarios" / "ex2_case1.toml").read_text()
    f = tmp_path / "div.toml"
    f.write_text(
        text.replace("x0 = [0.2, 0.5]", "x0 = [-800.0, 0.0]").replace(
            'name = "ex2_case1"', 'name = "div"'
        )
    )
    assert main(["run", str(f), "--engine", "monolithic", "--out", str(tmp_path / "o")]) == 1
    err = capfd.readouterr().err
    assert "CasADi" not in err and "right-hand side" not in err, err
    assert "scenario 'div': the closed-loop state became non-finite at t = 0" in err


@pytest.mark.slow
def test_the_results_page_quotes_the_monolithic_runs(monolithic_run):
    """docs/results.md's table of the paper's cases is what `ftcf run --engine monolithic`
    prints for them (max |x1 - xd| after the claim's start, the settling time), to the
    digits the page gives."""
    from ftcf_fmu.cli.run import plant_time_unit
    from ftcf_fmu.metrics import settling_time

    text = (ROOT / "docs" / "results.md").read_text()
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0] in (*PAPER_CASES, "third_order_diode"):
            rows[cells[0]] = cells
    assert sorted(rows) == sorted([*PAPER_CASES, "third_order_diode"])
    for name, (_, _, measured, settling) in rows.items():
        sc, tr = load(name), monolithic_run(name)
        assert f"{max_abs_after(tr.time, tr.error, sc.after):.3e}" == measured, name
        value, unit = settling.split()
        ts = settling_time(tr.time, tr.error, sc.band)
        assert f"{ts:.3f}" == value, (name, ts, settling)
        assert unit == plant_time_unit(sc), (name, unit)  # the circuit's time is in ns
