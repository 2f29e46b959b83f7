"""One tuning method for every controller, on a short budget."""

from __future__ import annotations

import dataclasses
import json

import pytest
from conftest import load

from ftcf_fmu.cli import main
from ftcf_fmu.scenario import Experiment
from ftcf_fmu.studies.tuning import PENALTY, SEARCH, fair_tune, reference_figures


def _short(t_end=1.0):
    sc = load("ex2_case1")
    return [dataclasses.replace(sc, experiment=Experiment(0.0, t_end, sc.experiment.step))]


@pytest.mark.parametrize("kind", list(SEARCH))
def test_each_controller_is_tuned_within_the_budget_reproducibly(kind):
    scs = _short()
    ref = reference_figures(scs)
    a = fair_tune(kind, scs, seed=3, maxiter=2, popsize=3, reference=ref)
    b = fair_tune(kind, scs, seed=3, maxiter=2, popsize=3, reference=ref)
    assert a.values == b.values and a.cost == b.cost  # seeded: the same gains
    assert set(a.values) == set(SEARCH[kind])
    assert a.within_budget and a.cost < PENALTY
    f = a.per_scenario["ex2_case1"]
    assert f["peak_u"] <= f["ref_peak_u"] * (1 + 1e-9) and f["tv_u"] <= f["ref_tv_u"] * (1 + 1e-9)
    assert set(a.at_bound) <= set(SEARCH[kind])
    for k, v in a.values.items():  # inside the box, which keeps l_{m,1} > 1 for the law
        lo, hi = SEARCH[kind][k]
        assert lo * 0.999 <= v <= hi * 1.001


def test_the_cli_writes_the_table_and_refuses_an_unknown_controller(tmp_path, capsys):
    out = tmp_path / "ft"
    args = ["fair-tune", "scenarios/ex2_case1.toml", "--controllers", "pid", "--maxiter", "1",
            "--popsize", "3", "--stop-time", "0.5", "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    data = json.loads((out / "fair_tuning.json").read_text())
    assert set(data["pid"]["values"]) == {"kp", "ki", "kd"}
    assert "| pid | kp = " in (out / "fair_tuning.md").read_text()
    assert main(args[:3] + ["foo"]) == 2
    assert "controller 'foo' is not one of paper, finite_time, pid, adrc" in capsys.readouterr().err


def test_fair_tune_in_several_processes_gives_the_one_process_results(tmp_path):
    """--workers tunes the controllers in processes of their own; each tuning is the same
    seeded computation, so the JSON is the same to the byte."""
    from ftcf_fmu.cli import main

    outs = []
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        argv = ["fair-tune", "scenarios/ex2_case1.toml", "--controllers", "paper",
                "finite_time", "--maxiter", "1", "--popsize", "2", "--stop-time", "1",
                "--workers", str(w), "--out", str(out)]  # fmt: skip
        assert main(argv) == 0
        outs.append((out / "fair_tuning.json").read_bytes())
    assert outs[0] == outs[1] and b'"finite_time"' in outs[0]
