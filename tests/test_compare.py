"""Comparisons: every controller's FMU against the in-process oracle, metrics, tuning."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import SCENARIOS, load

from ftcf_fmu.baselines import PidController
from ftcf_fmu.cli import main
from ftcf_fmu.engines.cosim import simulate_cosim
from ftcf_fmu.engines.sampled import simulate_sampled
from ftcf_fmu.errors import ScenarioError
from ftcf_fmu.scenario import Experiment, load_scenario
from ftcf_fmu.studies.compare import (
    CONTROLLERS,
    compare,
    controller_for,
    metrics_table,
    sampled_controller,
    tune_baseline,
)


def short(name, t_end):
    sc = load(name)
    return dataclasses.replace(sc, experiment=Experiment(0.0, t_end, sc.experiment.step))


@pytest.mark.parametrize(
    "name", ["paper", "finite_time", "no_observer", "no_compensation", "pid", "adrc"]
)
def test_each_controller_fmu_equals_the_in_process_loop(name):
    sc = short("ex2_case1", 1.0)
    params = controller_for(sc, name, tune=False)
    co = simulate_cosim(sc, controller=params, log=lambda m: None, progress=False)
    sa = simulate_sampled(sc, controller=sampled_controller(params, sc.n))
    np.testing.assert_allclose(co.x, sa.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(co.u, sa.u, rtol=1e-9, atol=1e-9)


def test_compare_runs_every_controller_and_tabulates_the_metrics():
    sc = short("ex2_case1", 3.0)
    results = compare(sc, ("paper", "finite_time", "pid"), engine="sampled")
    assert [r.name for r in results] == ["paper", "finite_time", "pid"]
    iae = [r.metrics["iae"] for r in results]
    assert len(set(iae)) == 3 and all(v > 0 for v in iae)
    table = metrics_table(results, band=0.01)
    assert table.count("\n| ") == 3
    assert CONTROLLERS["pid"] in table and "peak abs u" in table
    # The paper's law makes the budget that the PID was tuned to (docs/comparison.md).
    assert results[2].metrics["peak_u"] <= results[0].metrics["peak_u"] * 1.001


def test_tuning_finds_the_largest_bandwidth_within_the_budget():
    sc = short("ex2_case1", 2.0)
    t = tune_baseline(sc, "pid", iterations=10)
    assert t.peak_u <= t.budget
    from ftcf_fmu.baselines import pid_from_bandwidth

    faster = pid_from_bandwidth(t.bandwidth * 1.05, 1.0)
    peak = np.max(np.abs(simulate_sampled(sc, controller=PidController(faster)).u))
    assert peak > t.budget  # 5 % more bandwidth breaks the budget
    assert "[baselines.pid]" in t.toml() and "kp = " in t.toml()


def test_missing_baseline_without_tuning_is_an_error_naming_the_table():
    sc = dataclasses.replace(short("ex2_case1", 1.0), baselines={})
    with pytest.raises(ScenarioError, match=r"has no \[baselines.adrc\] table; run `ftcf tune`"):
        controller_for(sc, "adrc", tune=False)


def test_baselines_are_for_second_order_plants():
    with pytest.raises(ScenarioError, match="order n = 2"):
        controller_for(load("third_order_diode"), "pid")


def test_unknown_controller_is_named():
    with pytest.raises(ScenarioError, match="controller 'lqr' is not one of paper"):
        compare(short("ex2_case1", 1.0), ("paper", "lqr"), engine="sampled")


def test_cli_compare_writes_table_csv_and_figures(tmp_path, capsys):
    rc = main(
        [
            "compare",
            str(SCENARIOS / "ex2_case1.toml"),
            "--engine",
            "sampled",
            "--stop-time",
            "1",
            "--controllers",
            "paper",
            "adrc",
            "--out",
            str(tmp_path),
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert "| fixed-time law (52) |" in out and "| linear ADRC (pyadrc) |" in out
    for f in (
        "ex2_case1_compare.md",
        "ex2_case1_compare.csv",
        "ex2_case1_x1.png",
        "ex2_case1_error.png",
        "ex2_case1_u.png",
    ):
        assert (tmp_path / f).stat().st_size > 0
    rows = (tmp_path / "ex2_case1_compare.csv").read_text().splitlines()
    assert rows[0].startswith("controller,iae,") and len(rows) == 3


def test_cli_compare_bad_controller_is_one_line(tmp_path, capsys):
    rc = main(
        [
            "compare",
            str(SCENARIOS / "ex2_case1.toml"),
            "--controllers",
            "lqr",
            "--out",
            str(tmp_path),
        ]
    )
    assert rc == 2
    assert "ftcf: error: controller 'lqr' is not one of" in capsys.readouterr().err


def test_cli_compare_on_a_third_order_plant_leaves_the_baselines_out(tmp_path, capsys):
    rc = main(
        [
            "compare",
            str(SCENARIOS / "third_order_diode.toml"),
            "--engine",
            "sampled",
            "--stop-time",
            "0.2",
            "--out",
            str(tmp_path),
        ]
    )
    assert rc == 0
    captured = capsys.readouterr()
    assert "the PID and ADRC baselines are for n = 2" in captured.err
    rows = (tmp_path / "third_order_diode_compare.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == [
        "paper",
        "finite_time",
        "no_observer",
        "no_compensation",
    ]


def test_tune_write_replaces_the_table_in_place_and_keeps_every_other_line(tmp_path, capsys):
    text = (SCENARIOS / "ex2_case1.toml").read_text().replace("stop_time = 50.0", "stop_time = 1.0")
    text = text.replace("bandwidth = 8.018\nkp", "bandwidth = 8.018  # old\nkp")
    f = tmp_path / "s.toml"
    f.write_text(text)
    assert main(["tune", str(f), "--controllers", "pid", "--write"]) == 0
    assert "[baselines.pid] written" in capsys.readouterr().out
    new = f.read_text()
    assert "# old" not in new and new.count("[baselines.pid]") == 1
    # every line outside the PID table is unchanged, comments included
    strip = lambda t: [ln for ln in t.splitlines() if not _in_pid_table(t, ln)]  # noqa: E731
    assert strip(new) == strip(text)
    sc = load_scenario(f)
    want = tune_baseline(sc, "pid")
    assert sc.baselines["pid"].kp == pytest.approx(want.params.kp, rel=1e-9)


def _in_pid_table(text: str, line: str) -> bool:
    inside, out = False, set()
    for ln in text.splitlines():
        if ln.startswith("["):
            inside = ln.startswith("[baselines.pid]")
        if inside:
            out.add(ln)
    return line in out


def test_write_tuning_appends_a_missing_table_and_never_writes_a_file_that_does_not_load(tmp_path):
    from ftcf_fmu.baselines import pid_from_bandwidth
    from ftcf_fmu.studies.compare import Tuning, write_tuning

    text = (SCENARIOS / "ex2_case1.toml").read_text()
    f = tmp_path / "s.toml"
    f.write_text(text[: text.index("[baselines.pid]")])
    good = Tuning("pid", pid_from_bandwidth(2.0, 1.0), 2.0, 1.0, 2.0, 5)
    write_tuning(f, [good])
    assert load_scenario(f).baselines["pid"].kp == pytest.approx(12.0)
    before = f.read_text()
    from types import SimpleNamespace

    bad = dataclasses.replace(good, params=SimpleNamespace(kp=-1.0, ki=1.0, kd=1.0))
    with pytest.raises(ScenarioError, match=r"kp = -1 is outside.*s.toml is unchanged"):
        write_tuning(f, [bad])
    assert f.read_text() == before and sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


@pytest.mark.parametrize(
    ("stop", "want_start"),
    [(50.0, 25.0), (30.0, 25.0), (25.0, 12.5), (2.0, 1.0)],  # the claim's time, or the second half
)
def test_the_final_window_is_the_claims_or_the_second_half_never_the_whole_run(stop, want_start):
    from ftcf_fmu.studies.compare import final_window

    sc = short("ex2_case1", stop)
    assert final_window(sc) == (0.01, want_start)
    assert final_window(load("ex2_case1"), stop) == (0.01, want_start)


def test_a_short_comparison_has_a_final_window_that_leaves_out_the_transient():
    sc = short("ex2_case1", 2.0)
    results = compare(sc, ("paper", "no_observer"), engine="sampled")
    for r in results:
        e = np.abs(r.trajectory.error)
        late = r.trajectory.time >= 1.0
        assert r.metrics["max_abs_error_final_window"] == pytest.approx(e[late].max())
        assert r.metrics["max_abs_error_final_window"] < e.max()  # t = 0 is not in it
    assert "final window (max abs e): 1 s <= t <= 2 s" in metrics_table(results, band=0.01)
