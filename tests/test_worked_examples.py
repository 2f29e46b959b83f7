"""The worked examples of docs/own-plant.md: a pendulum with an input gain from equations,
and a third-order DC motor both from equations and as a user's FMU built with plain
pythonfmu by ``examples/dc_motor_fmu.py``. Each meets the claim its scenario states on
the master (pythonfmu and native FMUs around it), and the equations and the FMU give one
trajectory to far within the co-simulation's own error."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import SCENARIOS, load

from ftcf_fmu.engines.cosim import simulate_cosim
from ftcf_fmu.fmu.build import ensure_plant_fmus


def _quiet(msg):
    return None


def _cosim(sc, fmus, **kw):
    ensure_plant_fmus(sc, fmus)
    return simulate_cosim(sc, fmus=fmus, progress=False, log=_quiet, **kw)


@pytest.mark.parametrize("native", [False, True], ids=["pythonfmu", "native"])
@pytest.mark.parametrize("name", ["pendulum_equations", "dc_motor_equations", "dc_motor_fmu"])
def test_each_worked_example_meets_its_claim_on_the_master(
    example_fmus, default_fmus, name, native
):
    sc = load(name)
    tr = _cosim(sc, default_fmus, native=native)
    e = np.abs(tr.x[:, 0] - tr.xd)[tr.time >= sc.after]
    assert e.max() < sc.band, (name, native, e.max())
    if name == "pendulum_equations":  # b = 1/inertia, read from the equations
        assert sc.controller.input_gain == pytest.approx(4.0, rel=1e-15)
    if name == "dc_motor_equations":  # b = Kt/(J L)
        assert sc.controller.input_gain == pytest.approx(20.0, rel=1e-14)


def test_the_dc_motor_from_equations_and_as_a_pythonfmu_fmu_is_one_trajectory(
    example_fmus, default_fmus
):
    """Their plant FMUs integrate differently (one RK4 step of x per communication step;
    four RK4 sub-steps of angle, speed and current), the FMU's outputs are physical (x3 =
    i, the law scales it by state_gain: docs/law.md §1) where the equations' x3 is
    Kt i / J. For the first second, before the tracking error first crosses zero (where
    the law's sig^gamma1 terms are not Lipschitz), they agree to rounding (7e-11
    measured); after it the rounding-level difference is amplified (to 2e-2 in x3 at
    1.2 s, measured), as between any two integrators of this loop (docs/own-plant.md),
    and the claim's figure is the same to 1e-6 (7e-9 measured). (Before the FMU's
    outputs were physical, with x3 = Kt i / J computed inside the FMU, the amplified
    difference happened to stay at 1.8e-6 in x1.) The user's FMU needs no more than what
    its scenario tells (docs figures: python docs/own_plant_check.py)."""
    eq, fmu = load("dc_motor_equations"), load("dc_motor_fmu")
    a = _cosim(eq, default_fmus)
    b = _cosim(fmu, default_fmus)
    b = dataclasses.replace(b, x=b.x * np.array([1.0, 1.0, 2.0]))  # x3: i -> Kt i / J
    first = a.time <= 1.0
    assert np.max(np.abs(a.x[first] - b.x[first])) < 1e-9
    late = a.time >= eq.after
    ea, eb = (np.max(np.abs(r.x[late, 0] - r.xd[late])) for r in (a, b))
    assert abs(ea - eb) < 1e-6 and eb < eq.band, (ea, eb)


@pytest.mark.parametrize("name", ["dc_motor_fmu", "pendulum_equations"])
def test_fair_tune_and_fair_compare_take_a_users_plant(tmp_path, example_fmus, name, capsys):
    """Both tune (the sampled engine: the FMU stepped itself, or the equations' model)
    and compare every tuned controller under noise and saturation."""
    import json

    from ftcf_fmu.cli import main

    f = str(SCENARIOS / f"{name}.toml")
    tune = [
        "fair-tune",
        f,
        "--controllers",
        "paper",
        "pid",
        "--maxiter",
        "1",
        "--popsize",
        "2",
        "--stop-time",
        "2",
        "--out",
        str(tmp_path / "t"),
    ]
    assert main(tune) == 0
    js = json.loads((tmp_path / "t" / "fair_tuning.json").read_text())
    assert name in json.dumps(js) and "pid" in json.dumps(js)
    cmp = [
        "fair-compare",
        f,
        "--tuning",
        str(tmp_path / "t" / "fair_tuning.json"),
        "--stop-time",
        "2",
        "--out",
        str(tmp_path / "c"),
    ]
    assert main(cmp) == 0
    # 3 controllers x 9 loops, and told the limit in the 6 saturated loops
    assert "45 runs, 0 diverged" in capsys.readouterr().out
    md = (tmp_path / "c" / "fair_compare.md").read_text()
    assert f"({name})" in md and "PID, tuned" in md and "law (52), tuned" in md


@pytest.mark.parametrize("name", ["dc_motor_fmu", "pendulum_equations"])
def test_a_container_of_a_users_plant_meets_the_claim(tmp_path, example_fmus, name):
    """``ftcf container --native``: the user's FMU (or the equations' native plant FMU)
    inside, its outputs exposed as x[1]..x[n]; run by fmpy for the scenario's whole
    time, the claim holds (container: its FMUs stepped side by side, docs/fmus.md)."""
    from fmpy import simulate_fmu
    from fmpy.validation import validate_fmu

    from ftcf_fmu.cli import main

    sc = load(name)
    path = tmp_path / f"{name}_loop.fmu"
    assert (
        main(["container", str(SCENARIOS / f"{name}.toml"), "--native", "--out", str(tmp_path)])
        == 0
    )
    assert validate_fmu(str(path)) == []
    csv = path.with_suffix(".csv").read_text()
    if name == "dc_motor_fmu":
        assert "FMU;DcMotor.fmu" in csv and "OUTPUT;DcMotor.fmu;angle;;x[1]" in csv
    res = simulate_fmu(str(path), stop_time=sc.experiment.stop_time, output_interval=1e-3)
    e = np.abs(res["x[1]"] - res["xd"])[res["time"] >= sc.after]
    assert e.max() < sc.band, e.max()


def test_a_sweep_varies_a_plant_fmus_start_values_and_x0(tmp_path, example_fmus):
    """A sweep file elsewhere than its scenario: the scenario's relative plant.fmu still
    resolves against the scenario file, every run is ok and J changes the result."""
    from ftcf_fmu.studies.sweep import expand, load_sweep, run_sweep

    f = tmp_path / "sweep.toml"
    f.write_text(
        f'name = "dc"\nscenario = "{SCENARIOS / "dc_motor_fmu.toml"}"\n'
        'engine = "sampled"\ncontroller = "paper"\nstop_time = 1.0\n[grid]\n'
        '"plant.start_values.J" = [0.04, 0.06]\n"plant.x0[1]" = [0.1, 0.3]\n'
    )
    sw = load_sweep(f)
    rows, _ = run_sweep(sw, workers=2, progress=False)
    assert [r["status"] for r in rows] == ["ok"] * 4
    iae = {(r["plant.start_values.J"], r["plant.x0[1]"]): r["iae"] for r in rows}
    assert iae[(0.04, 0.1)] != iae[(0.06, 0.1)] and iae[(0.04, 0.1)] != iae[(0.04, 0.3)]
    assert len(expand(sw)) == 4


@pytest.mark.parametrize("engine", ["monolithic", "me"])
@pytest.mark.parametrize("name", ["pendulum_equations", "dc_motor_equations"])
def test_the_equation_examples_meet_their_claim_in_the_continuous_engines(
    default_fmus, name, engine
):
    from ftcf_fmu.engines.modelexchange import simulate_me
    from ftcf_fmu.engines.monolithic import simulate_monolithic

    sc = load(name)
    if engine == "me":
        ensure_plant_fmus(sc, default_fmus)
        tr = simulate_me(sc, fmus=default_fmus)
    else:
        tr = simulate_monolithic(sc)
    e = np.abs(tr.x[:, 0] - tr.xd)[tr.time >= sc.after]
    assert e.max() < sc.band, (name, engine, e.max())
