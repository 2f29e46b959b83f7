"""The tuning's starting point from the plant (ftcf_fmu/studies/start.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import ROOT, load
from test_tuning import _no_gains, load_scenario_quiet

from ftcf_fmu.cli import main
from ftcf_fmu.studies.start import law_gains_stated, starting_point
from ftcf_fmu.studies.tuning import SEARCH


def test_the_plant_s_rate_is_the_largest_root_of_its_characteristic_polynomial():
    """What differs: the start's rate is the spectral radius of a Jacobian by central
    differences of the plant's equations at rest; the reference is the characteristic
    polynomial of the DC motor's linearisation at x1 = 0, written by hand from its
    parameters (x1' = x2, x2' = x3 - (B/J) x2 - (mgl/J) x1, x3' = -(R/L) x3 -
    (Kt Ke/(J L)) x2), and numpy's roots of it."""
    sc = load("dc_motor_equations")
    p = dict(J=0.05, B=0.025, mgl=0.1, R=0.5, L=0.1, Kt=0.1, Ke=0.1)
    assert sc.plant_parameters == pytest.approx(p)
    a, b = p["mgl"] / p["J"], p["B"] / p["J"]
    c, d = p["Kt"] * p["Ke"] / (p["J"] * p["L"]), p["R"] / p["L"]
    rho = max(abs(np.roots([1.0, b + d, b * d + c + a, a * d])))
    start = starting_point(sc)
    assert start.plant_rate == pytest.approx(rho, rel=1e-7)
    assert start.reference_rate == 0.5 and start.rate == pytest.approx(rho, rel=1e-7)
    w = start.rate
    assert start.gains == pytest.approx(
        {"l1": 1 + w / 2, "l2": 1.0, "l3": 0.5, "varsigma": 5 * w, "c1": 20 * w, "c2": 100 * w**2},
        rel=1e-5,  # six significant digits
    )


def test_the_rate_is_at_least_one_and_the_reference_s_where_that_is_faster():
    """ex2_case1's car: its own rates (|eigenvalues| 0.574) and its reference (0.1 rad/s)
    are below 1, so w = 1 and the box is SEARCH's as it is; a faster reference sets w."""
    import dataclasses

    sc = load("ex2_case1")
    start = starting_point(sc)
    assert start.plant_rate == pytest.approx(np.sqrt(0.33), rel=1e-6)  # |roots of s^2+1.1s+0.33|
    assert start.rate == 1.0
    assert start.box(SEARCH["paper"]) == SEARCH["paper"]
    fast = dataclasses.replace(sc, reference=dataclasses.replace(sc.reference, frequency=6.0))
    start = starting_point(fast)
    assert start.rate == 6.0
    box = start.box(SEARCH["paper"])
    assert box["c2"] == pytest.approx(
        (SEARCH["paper"]["c2"][0] * 36, SEARCH["paper"]["c2"][1] * 36)
    )
    assert box["l1"] == (1.01, SEARCH["paper"]["l1"][1] * 6)  # the proof's l1 > 1 stays
    assert box["l2"] == SEARCH["paper"]["l2"] and box["r1"] == SEARCH["paper"]["r1"]


def test_law_gains_stated_counts_gains_not_the_plant_s_factors(tmp_path):
    """What differs: the same scenario with its gains, without them, and without them
    but with its plant's state_gain and input_gain told."""
    assert law_gains_stated(load("dc_motor_equations"))
    bare = load_scenario_quiet(_no_gains(tmp_path, "dc_motor_equations"))
    assert not law_gains_stated(bare)
    f = tmp_path / "told.toml"
    text = _no_gains(tmp_path, "dc_motor_equations").read_text()
    assert "[controller]" not in text
    told = "[controller]\ninput_gain = 20.0\nstate_gain = [1.0, 1.0]\n\n[experiment]"
    f.write_text(text.replace("[experiment]", told))
    assert not law_gains_stated(load_scenario_quiet(f))


def test_fair_tune_from_no_gains_starts_from_the_plant_and_searches_its_box(tmp_path, capsys):
    """A scenario without law gains: fair-tune says the start, runs it as the reference
    and searches the box scaled by the plant's rate (the checkpoint's box). The budget's
    peak |u| is the start's: a run here with the start's gains in place gives it, and the
    same run at the package's defaults (what the reference ran before) does not."""
    import dataclasses

    from ftcf_fmu.engines.sampled import simulate_sampled

    f = _no_gains(tmp_path, "dc_motor_equations")
    out = tmp_path / "ft"
    argv = ["fair-tune", str(f), "--controllers", "paper", "--maxiter", "1", "--popsize", "2"]
    assert main([*argv, "--stop-time", "2", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    sc = load_scenario_quiet(f)
    start = starting_point(sc)
    assert "states no law gain: the starting point from the plant, rate w = 4.555" in err
    assert f"c2 = {start.gains['c2']:.4g}" in err
    per = {k: [v] * (2 if k in ("c1", "c2") else 3) for k, v in start.gains.items()}
    tr = simulate_sampled(
        dataclasses.replace(sc, controller=sc.controller.replace(**per)), stop_time=2
    )
    peak = float(np.max(np.abs(tr.u)))
    assert f"(peak |u| {peak:.4g}," in err
    defaults = float(np.max(np.abs(simulate_sampled(sc, stop_time=2).u)))
    assert f"{defaults:.4g}" != f"{peak:.4g}" and f"(peak |u| {defaults:.4g}," not in err
    box = json.loads((out / "checkpoint_paper.json").read_text())["box"]
    assert box["c2"] == pytest.approx([v * start.rate**2 for v in SEARCH["paper"]["c2"]])
    assert box["varsigma"] == pytest.approx([v * start.rate for v in SEARCH["paper"]["varsigma"]])
    told = ROOT / "scenarios" / "dc_motor_equations.toml"  # the same plant, its gains told
    assert main([*argv[:1], str(told), *argv[2:], "--stop-time", "2", "--out", str(out / "t")]) == 0
    assert "states no law gain" not in capsys.readouterr().err


def test_with_write_a_search_worse_than_the_start_writes_the_start(tmp_path, capsys):
    """Two generations of three (the seed fixed: the search ends above cost 1 on the DC
    motor without gains, as the table's cost says): with --write the start's gains go
    into [controller], the file loads with them, and the verdict runs them. What
    differs: the written file read back against the start computed here."""
    import tomllib

    f = _no_gains(tmp_path, "dc_motor_equations")
    argv = ["fair-tune", str(f), "--controllers", "paper", "--maxiter", "2", "--popsize", "3"]
    main([*argv, "--stop-time", "12", "--write", "--out", str(tmp_path / "o")])
    cap = capsys.readouterr()
    cost = json.loads((tmp_path / "o" / "fair_tuning.json").read_text())["paper"]["cost"]
    assert cost > 1, f"the short search ended at cost {cost}: this test needs one worse"
    assert "worse than the starting point from the plant (1 by construction)" in cap.err
    assert "the starting point from the plant is better: its gains are written" in cap.err
    (tmp_path / "again").mkdir()
    start = starting_point(load_scenario_quiet(_no_gains(tmp_path / "again", "dc_motor_equations")))
    told = tomllib.loads(f.read_text())["controller"]
    assert {k: told[k] for k in start.gains} == start.gains
    assert "with the tuned gains on the co-simulation master: max |x1 - xd|" in cap.err
