"""The fair comparison matrix: every tuned controller under every
loop condition, on short runs."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest
from conftest import load

from ftcf_fmu import metrics
from ftcf_fmu.cli import main
from ftcf_fmu.engines.sampled import simulate_sampled
from ftcf_fmu.errors import InputError, ScenarioError
from ftcf_fmu.scenario import Loop
from ftcf_fmu.studies.compare import sampled_controller, window_metrics
from ftcf_fmu.studies.fairness import (
    CONDITIONS,
    SATURATION,
    condition_scenario,
    fair_compare,
    fair_controllers,
    fair_tables,
    load_tunings,
)
from ftcf_fmu.studies.tuning import fair_tune

T_END = 0.6
PID = {"kp": 60.0, "ki": 0.05, "kd": 11.0}
LAW = {"l1": 3.9, "l2": 2.6, "l3": 0.16, "c1": 65.0, "c2": 33.0, "r1": 2.4, "varsigma": 7.4}


def _tuning(tmp_path, entries, name="t.json"):
    data = {
        k: {"kind": k, "values": v, "per_scenario": {s: {} for s in scs}}
        for k, (v, scs) in entries.items()
    }
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    path = _tuning(
        tmp_path_factory.mktemp("fair"),
        {"pid": (PID, ["ex2_case1"]), "paper": (LAW, ["ex2_case1"])},
    )
    return fair_compare([load("ex2_case1")], load_tunings([path]), stop_time=T_END)


def test_every_controller_runs_in_every_condition(rows):
    """... and in the saturated ones once more, told the limit (docs/law.md §8)."""
    got = {(r.condition, r.controller) for r in rows}
    kinds = ("gains", "paper", "pid")
    want = {(c.name, k) for c in CONDITIONS for k in kinds}
    want |= {(c.name, f"{k}_told") for c in CONDITIONS if c.saturated for k in kinds}
    assert got == want
    assert all(r.status == "ok" and r.metrics["iae"] > 0 for r in rows)


def test_the_reference_row_is_the_sampled_engine_itself(rows):
    sc = load("ex2_case1")
    tr = simulate_sampled(sc, stop_time=T_END)
    row = next(r for r in rows if r.controller == "gains" and r.condition == "clean")
    assert row.metrics == window_metrics(sc, tr)


@pytest.mark.parametrize("cond", CONDITIONS, ids=lambda c: c.name)
def test_each_condition_sets_its_loop(cond, rows):
    sc = load("ex2_case1")
    peak = metrics.peak(simulate_sampled(sc, stop_time=T_END).u)
    scc = condition_scenario(sc, cond, peak)
    assert scc.loop.noisy == (cond.noise_std > 0)
    assert scc.loop.noise_std in ((), (cond.noise_std,) * sc.n)
    assert scc.loop.u_max == (cond.fraction * peak if cond.saturated else None)
    assert cond.fraction in (SATURATION, 0.05)
    for r in (r for r in rows if r.condition == cond.name):
        if cond.saturated:  # the plant never gets more than u_max
            assert r.metrics["peak_u"] <= r.u_max * (1 + 1e-12)
            assert r.u_max == pytest.approx(cond.fraction * peak)
        base = r.controller.removesuffix("_told")  # told or not, one controller
        clean = next(q for q in rows if q.condition == "clean" and q.controller == base)
        if cond.name != "clean":  # the loop changed the run
            assert r.metrics["iae"] != clean.metrics["iae"]


def test_noise_is_the_same_for_every_controller_and_larger_noise_hurts_the_pid(rows):
    # one seed: each controller meets the same noise samples; the PID differentiates it
    def chat(cond, kind):
        return next(r for r in rows if r.condition == cond and r.controller == kind).metrics[
            "chattering_u"
        ]

    assert chat("clean", "pid") < chat("noise 1e-3", "pid") < chat("noise 1e-2", "pid")


def test_a_diverging_controller_is_a_row_with_its_status(tmp_path):
    wild = {"kp": 1e9, "ki": 1e9, "kd": 1e9}
    path = _tuning(tmp_path, {"pid": (wild, ["ex2_case1"])})
    rows = fair_compare(
        [load("ex2_case1")], load_tunings([path]), stop_time=0.2, conditions=CONDITIONS[:1]
    )
    bad = [r for r in rows if r.controller == "pid"]
    assert len(bad) == 1 and bad[0].status.startswith("diverged") and not bad[0].metrics
    table = fair_tables(rows, {"ex2_case1": ["ex2_case1"]})
    assert "(1 of 1 diverged)" in table and "| diverged |" in table


def test_the_cli_exits_1_when_a_run_diverged(tmp_path, capsys):
    wild = {"kp": 1e9, "ki": 1e9, "kd": 1e9}
    path = _tuning(tmp_path, {"pid": (wild, ["ex2_case1"])})
    args = [
        "fair-compare",
        "ex2_case1",
        "--tuning",
        str(path),
        "--stop-time",
        "0.05",
        "--out",
        str(tmp_path / "fc"),
    ]
    assert main(args) == 1
    out = capsys.readouterr().out
    assert "diverged" in out and ", 0 diverged" not in out


def test_a_tuning_applies_only_to_the_scenarios_it_was_tuned_on(tmp_path):
    path = _tuning(tmp_path, {"pid": (PID, ["ex2_case1"]), "paper": (LAW, ["third_order_diode"])})
    t = load_tunings([path])
    assert [k for k, _ in fair_controllers(load("ex2_case1"), t)] == ["gains", "pid"]
    keys = [k for k, _ in fair_controllers(load("third_order_diode"), t)]
    assert keys == ["gains", "paper"]
    law = dict(fair_controllers(load("third_order_diode"), t))["paper"]
    assert law.n == 3 and np.all(law.l1 == LAW["l1"]) and np.all(law.c2 == LAW["c2"])


def test_a_scenario_with_its_own_loop_is_refused():
    sc = dataclasses.replace(load("ex2_case1"), loop=Loop(u_max=3.0))
    with pytest.raises(ScenarioError, match=r"ex2_case1.*\[loop\]"):
        fair_compare([sc], [], stop_time=0.1)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (None, "does not exist"),
        ("{not json", "not readable JSON"),
        ("[1, 2]", "not a fair_tuning.json"),
        ('{"lqr": {"values": {}, "per_scenario": {}}}', "entry 'lqr'"),
        ('{"pid": {"values": {"kp": "x"}, "per_scenario": {}}}', "not numbers"),
    ],
)
def test_bad_tuning_files_are_named(tmp_path, text, match):
    path = tmp_path / "tuning.json"
    if text is not None:
        path.write_text(text)
    with pytest.raises(InputError, match=match) as exc:
        load_tunings([path])
    assert str(path) in str(exc.value)


def test_the_pid_is_tuned_on_a_third_order_plant_and_the_adrc_is_refused():
    sc = load("third_order_diode")
    short = dataclasses.replace(sc, experiment=dataclasses.replace(sc.experiment, stop_time=0.5))
    r = fair_tune("pid", [short], seed=2, maxiter=1, popsize=2)
    assert r.within_budget and set(r.values) == {"kp", "ki", "kd"}
    ctrl = sampled_controller(
        dict(
            fair_controllers(
                short, [{"kind": "pid", "values": r.values, "scenarios": {short.name}}]
            )
        )["pid"],
        3,
    )
    assert simulate_sampled(short, controller=ctrl).u.shape == (501,)
    with pytest.raises(ScenarioError, match="pyadrc implements first- and second-order"):
        fair_tune("adrc", [short], maxiter=1, popsize=2)


def test_the_cli_writes_tables_csv_and_figures(tmp_path, capsys):
    path = _tuning(tmp_path, {"pid": (PID, ["ex2_case1"])})
    out = tmp_path / "fc"
    args = [
        "fair-compare",
        "scenarios/ex2_case1.toml",
        "--tuning",
        str(path),
        "--stop-time",
        "0.3",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    assert "30 runs, 0 diverged" in capsys.readouterr().out  # 2 x 9 loops, 2 x 6 told
    md = (out / "fair_compare.md").read_text()
    assert "| PID, tuned |" in md and "noise 1e-2, saturated" in md
    with open(out / "fair_compare.csv") as f:
        got = list(csv.DictReader(f))
    assert len(got) == 30 and {r["status"] for r in got} == {"ok"}
    assert all(float(r["peak_u"]) <= float(r["u_max"]) * (1 + 1e-12) for r in got if r["u_max"])
    assert (out / "ex2_case1_fair.png").stat().st_size > 10_000
    assert (out / "fair_iae_1.png").exists()
    assert (
        main(["fair-compare", "scenarios/ex2_case1.toml", "--tuning", str(tmp_path / "none.json")])
        == 2
    )
    assert "none.json does not exist" in capsys.readouterr().err
