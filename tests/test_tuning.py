"""One tuning method for every controller, on a short budget."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from conftest import ROOT, load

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
    args = [
        "fair-tune",
        "scenarios/ex2_case1.toml",
        "--controllers",
        "pid",
        "--maxiter",
        "1",
        "--popsize",
        "3",
        "--stop-time",
        "0.5",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    data = json.loads((out / "fair_tuning.json").read_text())
    assert set(data["pid"]["values"]) == {"kp", "ki", "kd"}
    assert "| pid | kp = " in (out / "fair_tuning.md").read_text()
    assert main(args[:3] + ["foo"]) == 2
    assert "controller 'foo' is not one of paper, finite_time, pid, adrc" in capsys.readouterr().err


def test_fair_tune_in_several_processes_gives_the_one_process_results():
    """fair_tune_files tunes the controllers side by side in processes of their own (what
    ``ftcf fair-tune`` does with every core); each tuning is the same seeded computation,
    so the results are the one-process results to the bit."""
    from conftest import SCENARIOS

    from ftcf_fmu.studies.tuning import fair_tune_files

    got = []
    for w in (1, 2):
        tuned = fair_tune_files(
            ["paper", "finite_time"],
            [SCENARIOS / "ex2_case1.toml"],
            workers=w,
            maxiter=1,
            popsize=2,
            stop_time=1.0,
        )
        got.append([(k, dataclasses.asdict(r)) for k, r in tuned])
    assert json.dumps(got[0]) == json.dumps(got[1])  # NaN (a claim not judged) as NaN
    assert [k for k, _ in got[0]] == ["paper", "finite_time"]


# ------------------------------------------------------- tuning on a user's plant
def test_candidate_runs_in_processes_give_the_in_process_map_results():
    """--jobs: one generation's candidates run at once (scipy's deferred updating). What
    differs between the two: spawned worker processes that load the scenario file
    themselves, against the same candidates mapped in this process; the gains are the
    same to the bit, and so for 1 and 2 workers (the number of workers changes nothing)."""
    from conftest import SCENARIOS

    from ftcf_fmu.studies.tuning import process_map

    path = SCENARIOS / "ex2_case1.toml"
    sc = load("ex2_case1")
    ref = reference_figures([sc], stop_time=0.5)
    kw = dict(seed=2, maxiter=2, popsize=2, stop_time=0.5, reference=ref, paths=[path])

    def here(fn, candidates):
        return [fn(c) for c in candidates]

    a = fair_tune("pid", [sc], evaluate=here, **kw)
    pool = process_map(2)
    try:
        b = fair_tune("pid", [sc], evaluate=pool, **kw)
    finally:
        pool.close()
    assert a.values == b.values and a.cost == b.cost and a.evaluations == b.evaluations
    serial = fair_tune("pid", [sc], seed=2, maxiter=2, popsize=2, stop_time=0.5, reference=ref)
    assert set(serial.values) == set(a.values)  # immediate updating: its own result


def test_progress_checkpoint_and_resume(tmp_path, capsys):
    """One line per generation where stderr is not a terminal; after every generation
    the best gains and the population are in the checkpoint; --resume goes on from it
    (generation 3 of 3 after a run of 2)."""
    out = tmp_path / "ft"
    argv = [
        "fair-tune",
        "scenarios/ex2_case1.toml",
        "--controllers",
        "pid",
        "--popsize",
        "2",
        "--stop-time",
        "0.5",
        "--out",
        str(out),
    ]
    assert main([*argv, "--maxiter", "2"]) == 0
    err = capsys.readouterr().err
    assert "ftcf: fair-tune pid: generation 1/2, best cost " in err
    assert "ftcf: fair-tune pid: generation 2/2, best cost " in err
    cp = json.loads((out / "checkpoint_pid.json").read_text())
    # 2 per gain, 3 gains: scipy's Sobol initialisation rounds 6 up to a power of 2
    assert cp["generation"] == 2 and cp["kind"] == "pid" and len(cp["solver"]["population"]) == 8
    assert set(cp["best"]) == {"kp", "ki", "kd"} and cp["best_cost"] > 0
    assert main([*argv, "--maxiter", "3", "--resume"]) == 0
    err = capsys.readouterr().err
    assert "generation 3/3" in err and "generation 1/3" not in err
    assert json.loads((out / "checkpoint_pid.json").read_text())["generation"] == 3


def test_write_puts_better_gains_into_the_scenario_keeping_its_comments(tmp_path, capsys):
    """The flexible joint at the paper's default gains (they miss its claim by far):
    --write puts the tuned gains into [controller], the comments and other keys kept."""
    from conftest import SCENARIOS

    from ftcf_fmu.scenario import load_scenario

    text = (SCENARIOS / "flexible_joint_equations.toml").read_text()
    head, rest = text.split("[controller]", 1)
    f = tmp_path / "fj.toml"
    f.write_text(
        head
        + "[controller]\n# my own note\nepsilon = 0.1\n\n[experiment]"
        + rest.split("[experiment]", 1)[1]
    )
    argv = [
        "fair-tune",
        str(f),
        "--controllers",
        "paper",
        "--maxiter",
        "1",
        "--popsize",
        "2",
        "--stop-time",
        "2",
        "--workers",
        "1",
        "--out",
        str(tmp_path / "o"),
        "--write",
    ]
    assert main(argv) == 0
    cap = capsys.readouterr()
    assert f"wrote the tuned paper gains into {f}" in cap.out
    new = f.read_text()
    assert "# my own note" in new and "epsilon = 0.1" in new and "# A plant in physical" in new
    tuned = json.loads((tmp_path / "o" / "fair_tuning.json").read_text())["paper"]["values"]
    sc = load_scenario(f)
    assert float(sc.controller.l1[0]) == tuned["l1"] and float(sc.controller.c2[0]) == tuned["c2"]


def test_a_plant_on_which_the_scenarios_gains_diverge_can_still_be_tuned(tmp_path, capsys):
    """x2' = x2^3 + u from x(0) = (1, 1): the default gains, stated (without any the
    start would come from the plant, tests/test_start.py), diverge, so the cost is
    normalised by the IAE of xd itself, without a |u| budget (said), and the tuning runs."""
    f = tmp_path / "div.toml"
    f.write_text(
        'name = "div"\n[plant]\nequations = ["x2", "x2*x2*x2 + u"]\n'
        'x0 = [1.0, 1.0]\n[reference]\nkind = "sine"\namplitude = 0.5\n'
        "frequency = 0.5\n[controller]\nl1 = 0.15\n"
        "[experiment]\nstop_time = 2.0\nstep = 0.001\n"
    )
    sc = load_scenario_quiet(f)
    ref = reference_figures([sc])
    assert ref["div"]["diverged"] is True and ref["div"]["peak_u"] == float("inf")
    argv = [
        "fair-tune",
        str(f),
        "--controllers",
        "paper",
        "--maxiter",
        "1",
        "--popsize",
        "2",
        "--workers",
        "1",
        "--out",
        str(tmp_path / "o"),
    ]
    assert main(argv) == 0
    assert (
        "the scenario's own gains diverge on div: the cost is normalised by the IAE of xd"
        in capsys.readouterr().err
    )


def load_scenario_quiet(f):
    import warnings

    from ftcf_fmu.errors import ConditionWarning
    from ftcf_fmu.scenario import load_scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        return load_scenario(f)


def test_gains_worse_than_the_scenarios_own_are_said_and_not_written(tmp_path, capsys):
    """The DC motor's own gains are good; one generation of two per gain finds worse
    ones (cost 1.44 measured): said plainly, and --write leaves the file as it was."""
    from conftest import SCENARIOS

    f = tmp_path / "dc.toml"
    f.write_text((SCENARIOS / "dc_motor_equations.toml").read_text())
    before = f.read_text()
    argv = [
        "fair-tune",
        str(f),
        "--controllers",
        "paper",
        "--maxiter",
        "1",
        "--popsize",
        "2",
        "--stop-time",
        "3",
        "--seed",
        "1",
        "--out",
        str(tmp_path / "o"),
        "--write",
    ]
    assert main(argv) == 0
    cap = capsys.readouterr()
    cost = json.loads((tmp_path / "o" / "fair_tuning.json").read_text())["paper"]["cost"]
    assert cost > 1.0
    assert (
        f"fair-tune paper: the tuned gains cost {cost:.4g}, worse than the scenario's own"
        in cap.err
    )
    assert "SCENARIO is left as it is" in cap.err and f.read_text() == before


def test_a_dask_scheduler_that_cannot_be_reached_is_one_error_naming_it():
    from ftcf_fmu.errors import ScenarioError
    from ftcf_fmu.studies.tuning import dask_map

    with pytest.raises(ScenarioError) as e:
        dask_map("tcp://127.0.0.1:9", timeout=1.0)
    assert "--scheduler tcp://127.0.0.1:9: the Dask scheduler cannot be reached" in str(e.value)


def test_candidate_runs_on_a_dask_cluster_give_the_in_process_map_results():
    """What differs: a Dask cluster's worker processes (started here on loopback)."""
    from conftest import SCENARIOS
    from distributed import LocalCluster

    from ftcf_fmu.studies.tuning import dask_map

    sc = load("ex2_case1")
    ref = reference_figures([sc], stop_time=0.3)
    kw = dict(
        seed=5,
        maxiter=1,
        popsize=2,
        stop_time=0.3,
        reference=ref,
        paths=[SCENARIOS / "ex2_case1.toml"],
    )
    a = fair_tune("pid", [sc], evaluate=lambda fn, c: [fn(z) for z in c], **kw)
    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        ev = dask_map(cluster.scheduler_address)
        try:
            b = fair_tune("pid", [sc], evaluate=ev, **kw)
        finally:
            ev.close()
    assert a.values == b.values and a.cost == b.cost


# ------------------------------------------------------------- exact resumption
class _Stop(Exception):
    pass


def _stop_after(k: int):
    def progress(gen, maxiter, best, runs):
        if gen == k:
            raise _Stop

    return progress


@pytest.mark.parametrize("pool", [False, True], ids=["serial", "process-pool"])
def test_a_search_stopped_after_any_generation_and_resumed_ends_where_the_whole_one_does(
    tmp_path, pool
):
    """What differs: the whole search in one call, against the same search stopped after
    generation k (1, a middle one, the last) and resumed from its checkpoint in a new
    call, whose solver is rebuilt and given the checkpoint's state (population, costs,
    the random generator). What must be the same: the gains, the cost and the count of
    runs, to the bit (the JSON of fair-tune is written from them)."""
    from conftest import SCENARIOS

    from ftcf_fmu.studies.tuning import fair_tune, process_map, reference_figures

    sc = load("ex2_case1")
    ref = reference_figures([sc], stop_time=0.5)
    evaluate = process_map(2) if pool else None
    kw = dict(seed=3, maxiter=4, popsize=2, stop_time=0.5, reference=ref, evaluate=evaluate)
    kw |= dict(paths=[SCENARIOS / "ex2_case1.toml"]) if pool else {}
    try:
        whole = dataclasses.asdict(fair_tune("pid", [sc], **kw))
        for k in (1, 2, 4):
            cp = tmp_path / f"cp{k}.json"
            with pytest.raises(_Stop):
                fair_tune("pid", [sc], checkpoint=cp, progress=_stop_after(k), **kw)
            assert json.loads(cp.read_text())["generation"] == k
            resumed = dataclasses.asdict(fair_tune("pid", [sc], checkpoint=cp, resume=True, **kw))
            assert json.dumps(resumed) == json.dumps(whole), f"stopped after generation {k}"
    finally:
        if evaluate is not None:
            evaluate.close()
    assert whole["evaluations"] > 8  # the whole search was counted, not the last part


def test_a_checkpoint_of_another_tuning_or_a_broken_one_is_refused_naming_it(tmp_path):
    from ftcf_fmu.errors import ParameterError
    from ftcf_fmu.studies.tuning import fair_tune, reference_figures

    sc = load("ex2_case1")
    ref = reference_figures([sc], stop_time=0.5)
    kw = dict(maxiter=1, popsize=2, stop_time=0.5, reference=ref)
    cp = tmp_path / "cp.json"
    fair_tune("pid", [sc], seed=1, checkpoint=cp, **kw)
    good = cp.read_text()
    with pytest.raises(
        ParameterError, match="a checkpoint of another tuning: seed is 1 there and 2 here"
    ):
        fair_tune("pid", [sc], seed=2, checkpoint=cp, resume=True, **kw)
    cp.write_text(good[: len(good) // 2])  # truncated
    with pytest.raises(ParameterError, match="not a readable fair-tune checkpoint"):
        fair_tune("pid", [sc], seed=1, checkpoint=cp, resume=True, **kw)
    assert cp.read_text() == good[: len(good) // 2]  # left as it was


def test_a_sigkill_while_a_checkpoint_is_written_leaves_the_previous_one_readable(tmp_path):
    """A process writing checkpoints as fast as it can, killed at 20 moments: each time
    the file is a whole checkpoint (the new one written aside, then renamed)."""
    import signal
    import subprocess
    import sys
    import time

    cp = tmp_path / "cp.json"
    script = (
        "import sys\n"
        "from ftcf_fmu.studies.search import _write_checkpoint\n"
        "state = {'generation': 0, 'runs': 0, 'solver': {'population': [[0.5] * 9] * 4000}}\n"
        "while True:\n"
        "    state['generation'] += 1\n"
        f"    _write_checkpoint({str(cp)!r}, state)\n"
    )
    from ftcf_fmu.studies.search import read_checkpoint

    seen = set()
    for k in range(20):
        before = read_checkpoint(cp)["generation"] if cp.exists() else 0
        proc = subprocess.Popen([sys.executable, "-c", script])
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # writing (past its imports)
            if cp.exists() and read_checkpoint(cp)["generation"] != before:
                break
            time.sleep(0.005)
        time.sleep(0.003 * k)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        state = read_checkpoint(cp)  # raises on a half-written file
        assert state is not None and state["generation"] >= 1
        seen.add(state["generation"])
    assert len(seen) > 1  # it was killed at different points of its writing


# ------------------------------------------- the budget, the box, the verdict
def _no_gains(tmp_path, name: str):
    """A packaged scenario without its [controller] gains and [baselines]: the package's
    defaults, as a new user's first scenario has them."""
    from conftest import SCENARIOS

    text = (SCENARIOS / f"{name}.toml").read_text()
    head, rest = text.split("[controller]", 1)
    nxt = rest.index("\n[", 1) if "\n[" in rest else len(rest)
    tail = rest[nxt:]
    tail = tail.split("[baselines.pid]")[0] if "[baselines.pid]" in tail else tail
    path = tmp_path / f"{name}.toml"
    path.write_text(head + tail)
    return path


def test_the_budget_is_stated_the_limit_the_start_s_or_none_in_that_order(tmp_path):
    """What differs: four scenarios of the same plant. [tuning] wins; then the actuator's
    limit; then the start's own figures where its gains meet the claim; and none where
    they miss it (the flexible joint at the default gains), which would trap the search."""
    from ftcf_fmu.studies.tuning import budget

    sc = load("ex2_case1")
    own = {"iae": 1.0, "peak_u": 49.0, "tv_u": 180.0}
    stated = dataclasses.replace(sc, tuning=type(sc.tuning)(peak_u=12.0))
    assert budget(stated, own, None) == {
        "peak_u": 12.0,
        "tv_u": float("inf"),
        "budget": "stated in [tuning]",
    }
    limited = dataclasses.replace(sc, loop=dataclasses.replace(sc.loop, u_max=7.0))
    assert budget(limited, own, None)["peak_u"] == 7.0
    ref = reference_figures([sc])["ex2_case1"]  # the paper's gains meet its claim
    assert ref["budget"] == "the scenario's own gains" and math.isfinite(ref["peak_u"])
    fj = load_scenario_quiet(_no_gains(tmp_path, "flexible_joint_equations"))
    ref = reference_figures([fj])["flexible_joint_equations"]
    assert ref["budget"].startswith("none (the own gains miss the claim")
    assert ref["peak_u"] == float("inf") and ref["tv_u"] == float("inf")


def test_a_tuning_table_with_a_bad_budget_is_one_line(tmp_path, capsys):
    f = tmp_path / "b.toml"
    text = (ROOT / "scenarios" / "ex2_case1.toml").read_text()
    f.write_text(text + "\n[tuning]\npeak_u = -3\n")
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err
    assert "tuning.peak_u = -3 is outside (0, inf)" in err and err.count("\n") == 1


@pytest.mark.parametrize(
    "bounds, text",
    [
        (["cx=1:2"], "'cx' is not a gain of paper; the gains are c1, c2, epsilon"),
        (["c2=5:5"], "--bounds c2=5:5: needs NAME=LO:HI with 0 < LO < HI"),
        (["c2=abc"], "--bounds c2=abc: needs NAME=LO:HI"),
    ],
)
def test_bad_bounds_are_one_line_and_touch_nothing(tmp_path, capsys, bounds, text):
    f = tmp_path / "s.toml"
    f.write_text((ROOT / "scenarios" / "ex2_case1.toml").read_text())
    before = f.read_text()
    argv = ["fair-tune", str(f), "--controllers", "paper", "--write", "--bounds", *bounds]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and text.split(";")[0] in err, err
    assert f.read_text() == before and not (tmp_path / "o").exists()


def test_bounds_change_the_box_the_search_keeps_to():
    from ftcf_fmu.studies.tuning import search_box

    box = search_box("paper", {"c2": (5.0, 9.0), "kp": (1.0, 2.0)})
    assert box["c2"] == (5.0, 9.0) and "kp" not in box and box["c1"] == SEARCH["paper"]["c1"]
    sc = load("ex2_case1")
    ref = reference_figures([sc], stop_time=0.5)
    r = fair_tune(
        "paper", [sc], maxiter=1, popsize=1, stop_time=0.5, reference=ref, box={"c2": (5.0, 9.0)}
    )
    assert 5.0 <= r.values["c2"] <= 9.0


def test_resume_write_writes_the_checkpoints_best_without_a_run_more(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text((ROOT / "scenarios" / "ex2_case1.toml").read_text())
    before = f.read_text()
    argv = [
        "fair-tune",
        str(f),
        "--controllers",
        "paper",
        "--popsize",
        "1",
        "--out",
        str(tmp_path / "o"),
        "--stop-time",
        "0.5",
    ]
    assert main([*argv, "--resume", "--write"]) == 2  # no checkpoint yet
    err = capsys.readouterr().err
    assert "--resume --write: no checkpoint" in err and err.count("\n") == 1
    assert f.read_text() == before
    assert main([*argv, "--maxiter", "1"]) == 0
    cp = tmp_path / "o" / "checkpoint_paper.json"
    state = json.loads(cp.read_text())
    assert main([*argv, "--resume", "--write"]) == 0
    err = capsys.readouterr().err
    assert f"the best gains of generation 1 ({state['runs']} runs" in err
    assert "generation 2" not in err and json.loads(cp.read_text()) == state  # no run more
    from ftcf_fmu.scenario import load_scenario

    written = load_scenario_quiet(f).controller
    assert written.l1[0] == pytest.approx(state["best"]["l1"], rel=1e-5)
    assert load_scenario("ex2_case1").controller.l1[0] != written.l1[0]


def test_fair_tune_from_no_gains_ends_with_the_claims_figure_on_the_master(tmp_path, capsys):
    """The flexible joint without gains (the package's defaults miss its claim by far):
    the first line says how many runs at most, the start comes from the plant and the
    budget is its figures, the table has its header, and the command ends with the
    written gains run on the co-simulation master: the claim's figure, pass or fail, and
    on a fail its cause."""
    f = _no_gains(tmp_path, "flexible_joint_equations")
    argv = [
        "fair-tune",
        str(f),
        "--controllers",
        "paper",
        "--maxiter",
        "4",
        "--out",
        str(tmp_path / "o"),
        "--write",
    ]
    code = main(argv)
    cap = capsys.readouterr()
    assert "paper: at most 320 runs (4 generations of 64, and the first)" in cap.err
    assert "flexible_joint_equations states no law gain: the starting point from the" in cap.err
    assert "budget on flexible_joint_equations: the starting point's gains (peak" in cap.err
    assert cap.out.startswith("| controller | tuned gains |")
    line = [x for x in cap.err.splitlines() if "with the tuned gains on the co-simulation" in x]
    assert len(line) == 1 and "max |x1 - xd| for t >= 10 s = " in line[0], cap.err
    holds = "(band 0.01: pass)" in line[0]
    assert code == (0 if holds else 1)
    assert holds or "paper: why: " in cap.err


def test_the_law_on_the_output_has_its_differentiator_tuned_and_written(tmp_path):
    """measurement = "output": the search includes the differentiator's bandwidth and
    Lipschitz constant (their box beside the law's), the candidates run with them, and
    --write puts them into [controller.differentiator], the law's gains into
    [controller]."""
    from ftcf_fmu.studies.tuning import OUTPUT_SEARCH, write_gains

    f = tmp_path / "y.toml"
    f.write_text(
        (ROOT / "scenarios" / "ex2_case1.toml")
        .read_text()
        .replace("[controller]\n", '[controller]\nmeasurement = "output"\n', 1)
    )
    sc = load_scenario_quiet(f)
    ref = reference_figures([sc], stop_time=0.5)
    r = fair_tune("paper", [sc], maxiter=1, popsize=1, stop_time=0.5, reference=ref)
    assert set(OUTPUT_SEARCH) <= set(r.values)
    lo, hi = OUTPUT_SEARCH["bandwidth"]
    assert lo <= r.values["bandwidth"] <= hi
    write_gains(f, "paper", r.values)
    d = load_scenario_quiet(f).controller.differentiator
    assert d.bandwidth == pytest.approx(r.values["bandwidth"]) and d.lipschitz == pytest.approx(
        r.values["lipschitz"]
    )
    plain = fair_tune("paper", [load("ex2_case1")], maxiter=1, popsize=1, stop_time=0.5)
    assert "bandwidth" not in plain.values  # the law on the whole state: no differentiator


def test_sigterm_ends_fair_tune_as_ctrl_c_does(tmp_path):
    """A job scheduler's stop: SIGTERM during a search on a process pool ends the command
    with exit 130 and one line, the last checkpoint whole, the pool shut down (no leaked
    semaphore warning, no traceback), and --resume goes on from it."""
    import signal
    import subprocess
    import sys
    import time

    from ftcf_fmu.studies.search import read_checkpoint

    out = tmp_path / "o"
    cmd = [
        sys.executable,
        "-m",
        "ftcf_fmu",
        "fair-tune",
        str(ROOT / "scenarios" / "ex2_case1.toml"),
        "--controllers",
        "paper",
        "--popsize",
        "2",
        "--maxiter",
        "200",
        "--stop-time",
        "2",
        "--workers",
        "2",
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    cp = out / "checkpoint_paper.json"
    deadline = time.monotonic() + 120
    while not cp.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert cp.exists(), proc.communicate()[1][-2000:]
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "ftcf: interrupted" in err and "Traceback" not in err and "leaked" not in err, err
    assert read_checkpoint(cp)["generation"] >= 1


def test_the_rest_input_holds_every_packaged_plant_still():
    """What differs: :meth:`Plant.rest` solves x' = 0 channel by channel from the affine
    coefficients it measures; the check is the plant's whole right-hand side at that
    state and input, with no disturbance, which must vanish in every channel."""
    from ftcf_fmu.scenario import packaged_scenarios

    checked = 0
    for name in packaged_scenarios():
        sc = load(name) if (ROOT / "scenarios" / f"{name}.toml").is_file() else None
        if sc is None or sc.plant_fmu is not None:
            continue
        plant = sc.make_plant()
        for x1 in (-0.4, 0.1, 0.5):
            x, u = plant.rest(x1)
            assert x[0] == x1
            dx = plant.rhs(0.0, x, u, -plant.d(0.0))
            assert np.max(np.abs(dx)) < 1e-9 * (1 + abs(u)), (name, x1, dx)
        checked += 1
    assert checked >= 9


def test_a_budget_below_what_holding_the_reference_needs_is_one_line_and_exit_2(tmp_path, capsys):
    """The pendulum holds 0.5 rad with a torque of 0.25 * 9.81 * sin(0.5) = 1.176 N m; a
    stated peak of 1 (or an actuator limit of 1) leaves no candidate able to track: one
    line naming the value and what is needed, exit 2, the file and the output folder
    untouched."""
    text = (ROOT / "scenarios" / "pendulum_equations.toml").read_text()
    need = 0.25 * 9.81 * math.sin(0.5)
    for extra, what in (
        ("\n[tuning]\npeak_u = 1.0\n", "[tuning] peak_u = 1"),
        ("\n[loop]\nu_max = 1.0\n", "the actuator limit u_max = 1"),
    ):
        f = tmp_path / "p.toml"
        f.write_text(text + extra)
        out = tmp_path / "ft"
        args = ["fair-tune", str(f), "--controllers", "paper", "--write", "--out", str(out)]
        assert main(args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err
        assert f"{what} is below what holding the reference needs: |u| = {need:.4g}" in err[0]
        assert f.read_text() == text + extra and not any(out.glob("checkpoint_*"))
