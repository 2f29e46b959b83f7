"""Sweeps: the file format, the expansion, and runs on a Dask local cluster."""

from __future__ import annotations

import json
import math

import pytest
from conftest import SCENARIOS

from ftcf_fmu.cli import main
from ftcf_fmu.errors import ScenarioError
from ftcf_fmu.studies.sweep import apply_changes, expand, load_sweep, run_one, run_sweep

SC = (SCENARIOS / "ex2_case1.toml").as_posix()


def write(tmp_path, body: str, name="s.toml"):
    p = tmp_path / name
    p.write_text(f'scenario = "{SC}"\n' + body)
    return p


@pytest.mark.parametrize(
    "body, message",
    [
        ('speed = 3\n[grid]\n"plant.x0[1]" = [0.1]\n', "speed: unknown key"),
        ('engine = "fast"\n[grid]\n"plant.x0[1]" = [0.1]\n', "engine: 'fast' is not one of"),
        ('controller = "lqr"\n[grid]\n"plant.x0[1]" = [0.1]\n', "controller: 'lqr' is not"),
        ('[grid]\n"plant.x0[1]" = []\n', "expected a non-empty list"),
        ('[grid]\n"plant x0" = [1]\n', "is not a key path"),
        ('[random]\n"plant.x0[1]" = { low = 0.1, high = 1.0 }\n', "samples: must be >= 1"),
        ('samples = 2\n[random]\n"plant.x0[1]" = { low = 1.0, high = 0.1 }\n', "needs low < high"),
        ("\n", "needs a [grid] or a [random] table"),
        ('[grid]\n"controller.l1" = [-1.0]\n', "l1[1] = -1 is outside (0, inf)"),
        ('[grid]\n"plant.x0[3]" = [0.1]\n', "index 3 is outside 1..2"),
        ('stop_time = -1\n[grid]\n"plant.x0[1]" = [0.1]\n', "stop_time: -1 must be greater than"),
        ('stop_time = 60\n[grid]\n"plant.x0[1]" = [0.1]\n', "stop_time: 60 is past the scenario's"),
        ('stop_time = 0.0005\n[grid]\n"plant.x0[1]" = [0.1]\n', "not a whole number (>= 1)"),
        ('stop_time = 0.0015\n[grid]\n"plant.x0[1]" = [0.1]\n', "not a whole number (>= 1)"),
    ],
)
def test_bad_sweep_files_name_the_key(tmp_path, body, message):
    with pytest.raises(ScenarioError) as exc:
        load_sweep(write(tmp_path, body))
    assert message in str(exc.value)
    assert "s.toml" in str(exc.value)


def test_missing_files_are_named(tmp_path):
    with pytest.raises(ScenarioError, match="no such sweep file"):
        load_sweep(tmp_path / "nope.toml")
    p = tmp_path / "s.toml"
    p.write_text('scenario = "missing.toml"\n[grid]\n"plant.x0[1]" = [0.1]\n')
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_sweep(p)


def test_grid_times_random_samples_reproducibly(tmp_path):
    body = (
        'samples = 3\nseed = 7\n[grid]\n"plant.x0[1]" = [0.1, 0.2]\n"controller.l3" = [0.0, 4.0]\n'
        '[random]\n"disturbance.amplitude[2]" = { low = 0.01, high = 1.0, log = true }\n'
    )
    sw = load_sweep(write(tmp_path, body))
    runs = expand(sw)
    assert len(runs) == 2 * 2 * 3
    assert runs == expand(sw)  # same seed, same draws
    amps = [r["disturbance.amplitude[2]"] for r in runs]
    assert all(0.01 <= a <= 1.0 for a in amps) and len(set(amps)) == len(amps)
    assert {(r["plant.x0[1]"], r["controller.l3"]) for r in runs} == {
        (0.1, 0.0),
        (0.1, 4.0),
        (0.2, 0.0),
        (0.2, 4.0),
    }


def test_apply_changes_expands_a_scalar_into_a_per_step_list():
    data = {"plant": {"x0": [0.2, 0.5]}, "controller": {"l1": 0.15}}
    out = apply_changes(data, {"controller.l1[2]": 2.0, "plant.x0[1]": 1.0})
    assert out["controller"]["l1"] == [0.15, 2.0] and out["plant"]["x0"] == [1.0, 0.5]
    assert data["controller"]["l1"] == 0.15  # the original is untouched


def test_a_failing_run_is_a_row_not_an_exception(tmp_path):
    sw = load_sweep(write(tmp_path, 'engine = "sampled"\n[grid]\n"plant.x0[1]" = [0.1]\n'))
    row = run_one(sw.scenario_data, "x", {"controller.gamma1": 2.0}, "sampled", "paper", 0.01, None)
    assert row["status"].startswith("error:") and "gamma1 = 2 is outside (0, 1)" in row["status"]


def test_sweep_on_a_local_cluster_equals_the_runs_made_directly(tmp_path):
    body = 'engine = "sampled"\nstop_time = 0.5\n[grid]\n"plant.x0[1]" = [0.1, 1.0]\n'
    body += '"controller.l3" = [0.0, 4.0]\n'
    sw = load_sweep(write(tmp_path, body))
    rows, wall = run_sweep(sw, workers=2, progress=False)
    assert wall > 0 and [r["run"] for r in rows] == [0, 1, 2, 3]
    for r, changes in zip(rows, expand(sw), strict=True):
        direct = run_one(sw.scenario_data, "x", changes, "sampled", "paper", 0.5, None)
        assert r["status"] == "ok"
        for key in ("iae", "peak_u", "settle_kappa1"):
            assert r[key] == direct[key] or (math.isinf(r[key]) and math.isinf(direct[key]))
        # the window of a 0.5 s run is its second half; one settling-time column, not two
        assert r["final_window_start"] == 0.25 and "settling_time" not in r
        assert r["within_band"] == (r["max_abs_error_final_window"] < 0.01)
    assert rows[0]["iae"] != rows[1]["iae"]


def test_cli_sweep_writes_results_and_figures(tmp_path, capsys):
    body = 'engine = "sampled"\ncontroller = "pid"\nstop_time = 0.3\n'
    body += '[grid]\n"plant.x0[1]" = [0.1, 0.3, 1.0]\n'
    p = write(tmp_path, body)
    out = tmp_path / "o"
    assert main(["sweep", str(p), "--out", str(out), "--workers", "1"]) == 0
    lines = (out / "results.csv").read_text().splitlines()
    assert len(lines) == 4 and "settle_kappa1" in lines[0]
    assert (out / "iae.png").stat().st_size > 0
    assert "3 runs (0 failed)" in capsys.readouterr().out
    (out / "iae.png").unlink()
    table = str(out / "results.csv")
    assert main(["sweep", str(p), "--out", str(out), "--table", table]) == 0
    assert (out / "iae.png").stat().st_size > 0  # the figures again, from the table alone


@pytest.mark.parametrize("path", sorted((SCENARIOS / "sweeps").glob("*.toml")), ids=str)
def test_shipped_sweeps_load(path):
    sw = load_sweep(path)
    assert sw.engine in ("cosim", "sampled", "monolithic")
    if sw.name == "ex2_x0_grid":  # the 200 co-simulated runs
        assert len(expand(sw)) == 200 and sw.engine == "cosim"


def test_sweep_on_an_existing_scheduler_given_by_its_address(tmp_path):
    from dask.distributed import LocalCluster

    body = 'engine = "sampled"\nstop_time = 0.2\n[grid]\n"plant.x0[1]" = [0.1, 0.5, 1.0]\n'
    sw = load_sweep(write(tmp_path, body))
    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        rows, _ = run_sweep(sw, scheduler=cluster.scheduler_address, progress=False)
        assert cluster.scheduler.status.name == "running"  # the sweep does not close it
    assert [r["status"] for r in rows] == ["ok"] * 3
    assert len({r["iae"] for r in rows}) == 3


def test_a_worker_killed_in_the_middle_of_a_sweep_loses_no_run(tmp_path):
    """the killed worker's runs are re-run elsewhere; the table is complete
    and equal to the runs made directly."""
    import os
    import signal
    import threading
    import time

    from dask.distributed import LocalCluster

    body = 'engine = "sampled"\nstop_time = 20.0\n[grid]\n"plant.x0[1]" = '
    body += "[" + ", ".join(f"{0.05 * k:.2f}" for k in range(1, 13)) + "]\n"
    sw = load_sweep(write(tmp_path, body))
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        pids = [nanny.process.pid for nanny in cluster.workers.values()]
        killed = []

        def kill_one():  # once two runs are done and most are not
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                done = [t for t in cluster.scheduler.tasks.values() if t.state == "memory"]
                if len(done) >= 2:
                    os.kill(pids[0], signal.SIGKILL)
                    killed.append(len(done))
                    return
                time.sleep(0.02)

        threading.Thread(target=kill_one, daemon=True).start()
        rows, _ = run_sweep(sw, scheduler=cluster.scheduler_address, progress=False)
    assert killed and killed[0] < 12  # the worker was killed while the sweep ran
    assert [r["run"] for r in rows] == list(range(12))
    assert [r["status"] for r in rows] == ["ok"] * 12
    for r, changes in zip(rows, expand(sw), strict=True):
        direct = run_one(sw.scenario_data, "x", changes, "sampled", "paper", 20.0, None)
        assert r["iae"] == direct["iae"]


def test_a_stopped_sweep_resumed_gives_the_uninterrupted_rows_and_runs_only_the_rest(
    tmp_path, capsys
):
    """What differs: the sweep run through, against the same sweep whose journal holds
    the first two runs and the third cut short mid-line (a SIGKILL while it wrote), then
    resumed. What must be the same: results.csv (but the runs' wall times); only the runs the
    journal did not hold are run (the journal gains exactly those)."""
    body = 'engine = "sampled"\ncontroller = "pid"\nstop_time = 0.3\n'
    body += '[grid]\n"plant.x0[1]" = [0.1, 0.3, 1.0, 0.5, 0.2]\n'
    p = write(tmp_path, body)
    whole, part = tmp_path / "whole", tmp_path / "part"
    assert main(["sweep", str(p), "--out", str(whole), "--workers", "1"]) == 0
    lines = (whole / "runs.jsonl").read_text().splitlines()
    assert len(lines) == 1 + 5
    part.mkdir()
    cut = lines[3][: len(lines[3]) // 2]
    (part / "runs.jsonl").write_text("\n".join(lines[:3]) + "\n" + cut)
    capsys.readouterr()
    assert main(["sweep", str(p), "--out", str(part), "--workers", "1", "--resume"]) == 0
    err = capsys.readouterr().err
    assert "resuming from" in err and "(2 runs done)" in err
    from ftcf_fmu.studies.sweep import read_results

    def rows(folder):  # every column but the run's wall time, which no two runs share
        return [
            {k: v for k, v in r.items() if k != "wall_time"}
            for r in read_results(folder / "results.csv")
        ]

    assert json.dumps(rows(part)) == json.dumps(rows(whole))  # NaN equal to NaN
    assert len(rows(whole)) == 5
    again = [json.loads(x) for x in (part / "runs.jsonl").read_text().splitlines()[3:] if x]
    assert sorted(r["run"] for r in again if "run" in r) == [2, 3, 4]  # the rest, once


def test_a_journal_of_another_sweep_is_refused_naming_it(tmp_path, capsys):
    body = 'engine = "sampled"\ncontroller = "pid"\nstop_time = 0.3\n'
    p = write(tmp_path, body + '[grid]\n"plant.x0[1]" = [0.1, 0.3]\n')
    out = tmp_path / "o"
    assert main(["sweep", str(p), "--out", str(out), "--workers", "1"]) == 0
    p.write_text(p.read_text().replace("0.3]", "0.4]"))
    capsys.readouterr()
    assert main(["sweep", str(p), "--out", str(out), "--workers", "1", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "the journal of another sweep: sweep_digest is" in err and err.count("\n") == 1
