import csv
import json
import subprocess
import sys

import pytest
from conftest import ROOT, SCENARIOS

import ftcf_fmu
from ftcf_fmu.cli import main


def short_scenario(tmp_path, stop_time=1.0, name="short"):
    text = (SCENARIOS / "ex2_case1.toml").read_text()
    text = text.replace('name = "ex2_case1"', f'name = "{name}"')
    text = text.replace("stop_time = 50.0", f"stop_time = {stop_time}")
    text = text.replace("after = 25.0", "after = 0.5")
    f = tmp_path / f"{name}.toml"
    f.write_text(text)
    return f


def test_run_writes_csv_and_json(tmp_path, capsys):
    f = short_scenario(tmp_path)
    out = tmp_path / "out"
    # 1 s is too short for the band 0.01 after 0.5 s: the claim does not hold, exit 1,
    # and the CSV and JSON are written all the same
    assert main(["run", str(f), "--out", str(out)]) == 1
    rows = list(csv.reader((out / "short.csv").open()))
    header = rows[0]
    assert header[:6] == ["time", "x[1]", "x[2]", "xd", "xd_dot", "u"]
    for col in (
        "kappa[1]",
        "kappa[2]",
        "phi[1]",
        "psi[2]",
        "vartheta[1]",
        "pi[2]",
        "pi_dot[2]",
        "A_hat[1]",
        "A_hat[2]",
    ):
        assert col in header
    assert len(rows) == 1 + 1001  # header + t = 0, 0.001, ..., 1
    assert float(rows[1][0]) == 0.0 and float(rows[-1][0]) == pytest.approx(1.0)
    assert float(rows[1][1]) == 0.2
    summary = json.loads((out / "short.json").read_text())
    assert summary["engine"] == "cosim"  # the default engine
    assert summary["after"] == 0.5 and summary["band"] == 0.01
    e = [abs(float(r[1]) - float(r[3])) for r in rows[1:] if float(r[0]) >= 0.5]
    assert summary["max_abs_error_after"] == pytest.approx(max(e), rel=1e-9)
    # the one definition of settling time: the first sample from which |e| < band for good
    t = [float(r[0]) for r in rows[1:]]
    err = [abs(float(r[1]) - float(r[3])) for r in rows[1:]]
    last = max(k for k, v in enumerate(err) if v >= 0.01)
    assert summary["settling_time"] == pytest.approx(t[last + 1], abs=1e-9)
    assert "short: max |x1 - xd|" in capsys.readouterr().out
    assert summary["claim_holds"] is False
    assert summary["method"] in ("the master's loop in C", "the master's loop in Python")
    # --no-csv: the JSON alone, the same figures; the earlier CSV is not left as this run's
    (out / "short.json").unlink()
    assert main(["run", str(f), "--out", str(out), "--no-csv"]) == 1
    assert not (out / "short.csv").exists()
    again = json.loads((out / "short.json").read_text())
    assert again["max_abs_error_after"] == summary["max_abs_error_after"]
    assert "(no CSV, removed the earlier one)" in capsys.readouterr().out


@pytest.mark.parametrize("engine", [["--engine", "monolithic"], ["--algorithm", "jacobi"]])
def test_run_engine_options(tmp_path, engine):
    f = short_scenario(tmp_path, stop_time=0.2)
    assert main(["run", str(f), "--out", str(tmp_path / "o"), *engine]) == 0
    summary = json.loads((tmp_path / "o" / "short.json").read_text())
    assert summary["engine"] == ("monolithic" if "monolithic" in engine else "cosim")


@pytest.mark.parametrize(
    "content, message",
    [
        (None, "no such scenario file"),
        ("[plant\n", "not valid TOML"),
        (
            'name = "x"\n[plant]\nmodel = "pulled_car"\nx0 = [0.1, 0.1]\nbogus = 1\n',
            "plant.bogus: unknown key",
        ),
    ],
)
def test_bad_scenario_is_one_line_and_exit_2(tmp_path, content, message):
    f = tmp_path / "s.toml"
    if content is not None:
        f.write_text(content)
    proc = subprocess.run(
        [sys.executable, "-m", "ftcf_fmu", "run", str(f), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ftcf: error: ")
    assert message in lines[0]
    assert not (tmp_path / "o").exists()  # nothing written, nothing lost


def test_one_bad_file_stops_before_any_run(tmp_path, capsys):
    good = short_scenario(tmp_path)
    assert main(["run", str(good), str(tmp_path / "missing.toml"), "--out", str(tmp_path)]) == 2
    assert not (tmp_path / "short.csv").exists()
    assert "missing.toml: no such scenario file" in capsys.readouterr().err


@pytest.mark.parametrize("engine", ["cosim", "monolithic"])
def test_a_failed_run_is_exit_1_names_its_scenario_and_keeps_what_it_computed(
    tmp_path, capsys, engine
):
    bad = short_scenario(tmp_path, name="diverges")
    bad.write_text(bad.read_text().replace("x0 = [0.2, 0.5]", "x0 = [1000000.0, 0.5]"))
    good = short_scenario(tmp_path, stop_time=0.1)
    out = tmp_path / "o"
    rc = main(["run", "--engine", engine, str(bad), str(good), "--out", str(out)])
    assert rc == 1
    err = capsys.readouterr().err
    assert "scenario 'diverges'" in err and "non-finite" in err and "Traceback" not in err
    assert "partial result written" in err
    summary = json.loads((out / "diverges.json").read_text())
    assert summary["partial"] is True and "diverges" in summary["error"]
    rows = list(csv.reader((out / "diverges.csv").open()))
    assert rows[0][0] == "time" and float(rows[1][1]) == 1e6  # t = 0 was computed
    if engine == "cosim":
        assert summary["failed_instance"] == "plant"
        assert summary["failed_call"] == "fmi2DoStep" and summary["failed_time"] == 0.0
    else:  # CVODE stopped: solve_ivp's RK45 ran for the diagnosis, said and recorded
        assert (
            "ftcf: warning: scenario 'diverges': the monolithic engine ran solve_ivp's RK45" in err
        )
        assert summary["method"] == "RK45 (scipy solve_ivp)"
        assert summary["fallback"].startswith("CVODE stopped")
        good_run = json.loads((out / "short.json").read_text())
        assert good_run["method"].startswith("cvode ") and good_run["fallback"] is None
    # the other scenario still ran, complete
    assert json.loads((out / "short.json").read_text())["partial"] is False


def test_a_run_that_fails_later_keeps_every_row_before_the_failure(tmp_path, capsys):
    f = short_scenario(tmp_path, name="late")
    text = f.read_text().replace("x0 = [0.2, 0.5]", "x0 = [3.0, 0.5]")
    f.write_text(text.replace("step = 0.001", "step = 0.2"))
    out = tmp_path / "o"
    assert main(["run", str(f), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    summary = json.loads((out / "late.json").read_text())
    rows = list(csv.reader((out / "late.csv").open()))[1:]
    # every row up to the failing step, none after it, none with a NaN
    assert len(rows) >= 2 and float(rows[-1][0]) == pytest.approx(summary["failed_time"])
    assert all(v.lower() != "nan" for r in rows for v in r[:6])
    assert summary["last_time_computed"] == float(rows[-1][0])
    assert "the step may be too large" in err  # it failed within 20 steps of h = 0.2 s


def test_check_command(capsys):
    assert main(["check", str(SCENARIOS / "third_order_diode.toml")]) == 0
    assert "n = 3" in capsys.readouterr().out


def test_console_script_is_installed():
    proc = subprocess.run(["ftcf", "--help"], capture_output=True, text=True)
    assert proc.returncode == 0 and "run" in proc.stdout


def test_build_fmus_script_builds_valid_fmus(tmp_path):
    out = tmp_path / "fmus"
    proc = subprocess.run(
        [sys.executable, "build_fmus.py", "--out", str(out), "--order", "3", "4"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    from ftcf_fmu.fmu.native.build import native_unavailable

    pythonfmu = [
        "FtcfAdrc2",
        "FtcfController2",
        "FtcfController3",
        "FtcfController4",
        "FtcfPid2",
        "FtcfPlantPulledCar",
        "FtcfPlantTunnelDiode",
        "FtcfPlantVanDerPol",
        "FtcfReference",
    ]
    why = native_unavailable()
    native = (
        []
        if why
        else [f"{n}Native" for n in pythonfmu if not n.startswith(("FtcfPid", "FtcfAdrc"))]
        + [f"{n}OutputNative" for n in pythonfmu if n.startswith("FtcfController")]
    )
    names = sorted(p.stem for p in out.glob("*.fmu"))
    assert names == sorted(pythonfmu + native)
    fmi3 = sorted(p.stem for p in out.glob("fmi3/*.fmu"))  # FMI 3.0 apart from FMI 2.0
    assert fmi3 == sorted(f"{n}Fmi3" for n in native)
    assert proc.stdout.count("built ") == len(names) + len(fmi3)
    if why:
        assert f"skipped the native FMUs: {why}" in proc.stdout
    from ftcf_fmu.fmu.build import stale_specs

    assert stale_specs(out, (3, 4)) == []  # it leaves the stamps the other commands read


@pytest.mark.parametrize("order", ["0", "two", "2.5"])
def test_build_rejects_bad_orders(tmp_path, capsys, order):
    assert main(["build", "--out", str(tmp_path), "--order", order]) == 2
    err = capsys.readouterr().err
    assert f"--order {order!r} is not an integer >= 1" in err
    assert not list(tmp_path.glob("*.fmu"))


def test_a_claim_window_past_the_stop_time_gives_strict_json_with_null(tmp_path):
    """a metric over an empty window is NaN; the JSON says null and
    parses with a strict parser (no NaN literal)."""
    f = short_scenario(tmp_path, stop_time=0.2)
    out = tmp_path / "o"
    assert main(["run", str(f), "--out", str(out), "--engine", "monolithic"]) == 0
    text = (out / "short.json").read_text()
    assert "NaN" not in text

    def strict(name):
        raise ValueError(f"not JSON: {name}")

    summary = json.loads(text, parse_constant=strict)
    assert summary["max_abs_error_after"] is None  # after = 0.5 > stop_time = 0.2


def test_check_reports_every_bad_file(tmp_path, capsys):
    good = short_scenario(tmp_path)
    bad1 = tmp_path / "bad1.toml"
    bad1.write_text("[plant\n")
    bad2 = tmp_path / "bad2.toml"
    bad2.write_text(good.read_text().replace("step = 0.001", "step = -0.001"))
    assert main(["check", str(bad1), str(good), str(bad2)]) == 2
    captured = capsys.readouterr()
    assert captured.err.count("ftcf: error:") == 2
    assert "bad1.toml" in captured.err and "bad2.toml" in captured.err
    assert "experiment.step = -0.001 is outside (0, inf)" in captured.err  # no ": ="
    assert f"{good}: ok" in captured.out


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"ftcf-fmu {ftcf_fmu.__version__}"


def test_export_ssp_writes_into_the_out_folder_and_refuses_a_file_there(tmp_path, capsys):
    """--out is a folder in every command: created where missing, a file refused."""
    folder = tmp_path / "new"
    assert main(["export-ssp", "scenarios/ex2_case1.toml", "--out", str(folder)]) == 0
    assert (folder / "ex2_case1.ssp").is_file()
    capsys.readouterr()
    target = tmp_path / "x.ssp"
    target.write_text("keep")
    assert main(["export-ssp", "scenarios/ex2_case1.toml", "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is a file; --out names the output folder" in err
    assert target.read_text() == "keep"


def test_tune_and_compare_word_a_bad_controller_alike(capsys):
    """One wording for an unknown controller name; nothing is created for a refused run
    (the suite left an empty out/compare/ in the checkout)."""
    assert main(["tune", "scenarios/ex2_case1.toml", "--controllers", "foo"]) == 2
    tune_err = capsys.readouterr().err
    assert main(["compare", "scenarios/ex2_case1.toml", "--controllers", "foo"]) == 2
    compare_err = capsys.readouterr().err
    for err in (tune_err, compare_err):
        assert err.startswith("ftcf: error: controller 'foo' is not one of "), err
    assert not (ROOT / "out" / "compare").exists() or any((ROOT / "out" / "compare").iterdir())


def test_fixed_time_table_keeps_its_horizon_and_bad_arguments_are_one_line(tmp_path, capsys):
    """A fixed-time table keeps its horizon; bad arguments are one line."""
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["fixed-time", "--stop-time", "2", "--points", "2", "--out", str(a)]) == 0
    assert main(["fixed-time", "--table", str(a / "fixed_time.csv"), "--out", str(b)]) == 0
    md = (b / "fixed_time.md").read_text()
    assert "horizon 2 s" in md and "> 50" not in md
    capsys.readouterr()
    junk = tmp_path / "junk.txt"
    junk.write_text("x\n")
    for args in (
        ["fixed-time", "--stop-time", "-1", "--out", str(b)],
        ["fixed-time", "--e0-max", "0.001", "--out", str(b)],
        ["fixed-time", "--e0-max", "nan", "--out", str(b)],
        ["fixed-time", "--engine", "rk4", "--out", str(b)],
        ["fixed-time", "--table", str(junk), "--out", str(b)],
        [
            "fixed-time",
            "--table",
            str(a / "fixed_time.csv"),
            "--stop-time",
            "5",
            "--out",
            str(b),
        ],  # the table says 2 s
        ["sweep", "scenarios/sweeps/ex2_x0_grid.toml", "--table", str(junk), "--out", str(b)],
    ):
        try:
            code = main(args)
        except SystemExit as e:  # a bad --stop-time is argparse's (its one-line error)
            code = e.code
        assert code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("ftcf: error: "), err


def test_every_argument_has_help_and_out_defaults_are_shown():
    """read from the parser itself, every sub-command."""
    import argparse

    from ftcf_fmu.cli import _parser

    sub = next(a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction))
    for name, parser in sub.choices.items():
        for action in parser._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            assert action.help, (name, action.dest)
            if "--out" in action.option_strings:  # a folder's default, or a file's rule
                shown = f"default: {action.default}" if action.default is not None else "default: "
                assert shown in action.help, (name, action.help)


@pytest.mark.parametrize("engine", ["cosim", "monolithic"])
def test_a_huge_initial_state_is_a_run_failure_with_no_raw_warning(tmp_path, capsys, engine):
    f = short_scenario(tmp_path, name="huge", stop_time=0.1)
    f.write_text(f.read_text().replace("x0 = [0.2, 0.5]", "x0 = [1e308, 0.5]"))
    assert main(["run", "--engine", engine, str(f), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "scenario 'huge'" in err and "not finite" in err.replace("non-finite", "not finite")
    assert "RuntimeWarning" not in err and "Traceback" not in err


def test_a_diverging_fixed_time_study_is_a_run_failure_not_bad_input(tmp_path, capsys):
    args = [
        "fixed-time",
        str(SCENARIOS / "third_order_diode.toml"),
        "--points",
        "3",
        "--stop-time",
        "0.01",
        "--out",
        str(tmp_path),
    ]
    assert main(args) == 1  # e0 = 10 diverges on the circuit: exit 1, as a failed run
    err = capsys.readouterr().err
    assert "third_order_diode" in err and "non-finite" in err and "Traceback" not in err


def test_check_validates_sweep_files_too(tmp_path, capsys):
    bad = tmp_path / "bad_sweep.toml"
    bad.write_text(
        f'scenario = "{SCENARIOS / "ex2_case1.toml"}"\nstop_time = 60\n[grid]\n"plant.x0[1]" = [0.1]\n'
    )
    rc = main(["check", str(SCENARIOS / "sweeps" / "ex2_x0_grid.toml"), str(bad)])
    out, err = capsys.readouterr()
    assert rc == 2
    assert "ex2_x0_grid.toml: ok (sweep ex2_x0_grid, 200 runs of" in out
    assert err.count("\n") == 1 and "bad_sweep.toml: stop_time: 60 is past" in err


@pytest.fixture
def fmu_copy(built_fmus, tmp_path, monkeypatch):
    """A copy of the session's FMUs in a folder FTCF_FMU_DIR names, stamped as built
    from today's sources (so that the engine uses them as they are)."""
    import shutil

    from ftcf_fmu.fmu.build import stamp_as_current

    d = tmp_path / "fmus"
    d.mkdir()
    for p in built_fmus.values():
        if p.parent.name != "fmi3":
            shutil.copy(p, d / p.name)
    stamp_as_current(d)
    monkeypatch.setenv("FTCF_FMU_DIR", str(d))
    return d


def _truncate(p):
    p.write_bytes(p.read_bytes()[:1000])


def _empty(p):
    p.write_bytes(b"")


def _strip_binaries(p):
    import zipfile

    with zipfile.ZipFile(p) as zf:
        keep = {n: zf.read(n) for n in zf.namelist() if not n.startswith("binaries/")}
    with zipfile.ZipFile(p, "w") as zf:
        for n, data in keep.items():
            zf.writestr(n, data)


@pytest.mark.parametrize(
    "fmu, damage, options, message",
    [
        ("FtcfController2", _truncate, [], "is not a zip archive (1000 bytes"),
        ("FtcfController2Native", _empty, ["--native"], "is not a zip archive (0 bytes"),
        (
            "FtcfPlantPulledCarNative",
            _strip_binaries,
            ["--native"],
            "has no binary for this platform (binaries/linux64/FtcfPlantPulledCarNative.so)",
        ),
        (
            "FtcfPlantPulledCarNative",
            _strip_binaries,
            ["--engine", "me"],
            "has no binary for this platform",
        ),
        ("FtcfReference", lambda p: p.unlink(), [], "does not exist"),
    ],
)
def test_a_broken_fmu_is_one_line_naming_the_scenario_the_file_and_the_rebuild(
    tmp_path, capsys, fmu_copy, fmu, damage, options, message
):
    f = short_scenario(tmp_path, stop_time=0.01)
    damage(fmu_copy / f"{fmu}.fmu")
    assert main(["run", str(f), "--out", str(tmp_path / "out"), *options]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("ftcf: error: scenario 'short': FMU ")
    assert str(fmu_copy / f"{fmu}.fmu") in err and message in err
    assert f"`ftcf build --out {fmu_copy}` (the folder FTCF_FMU_DIR names)" in err
    assert not (tmp_path / "out" / "short.csv").exists()  # nothing ran


def test_fmu_dir_naming_a_file_is_one_line_naming_the_variable(tmp_path, capsys, monkeypatch):
    f = short_scenario(tmp_path, stop_time=0.01)
    monkeypatch.setenv("FTCF_FMU_DIR", str(f))
    assert main(["run", str(f), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"scenario(s) 'short': FTCF_FMU_DIR = {f} is a file, not a folder" in err


def test_a_broken_fmu_in_another_command_is_one_line(tmp_path, capsys, fmu_copy):
    f = short_scenario(tmp_path, stop_time=0.01)
    _truncate(fmu_copy / "FtcfController2.fmu")
    assert main(["compare", str(f), "--controllers", "paper", "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "FtcfController2.fmu is not a zip archive" in err


@pytest.mark.parametrize("engine, code", [(None, 0), ("cosim", 0), ("monolithic", 2), ("me", 2)])
def test_check_takes_the_engine_and_refuses_what_it_cannot_run(tmp_path, capsys, engine, code):
    """`ftcf check noise.toml` said ok, then `--engine monolithic` failed with a partial
    result of nothing: now check knows the engine, and run refuses before running."""
    f = short_scenario(tmp_path, stop_time=0.01)
    f.write_text(f.read_text() + "\n[loop]\nnoise_std = 0.01\n")
    opts = [] if engine is None else ["--engine", engine]
    assert main(["check", str(f), *opts]) == code
    out = capsys.readouterr()
    if code:
        assert out.err.count("\n") == 1 and f"the {engine} engine integrates" in out.err
        assert main(["run", str(f), "--engine", engine, "--out", str(tmp_path / "o")]) == 2
        assert not (tmp_path / "o" / "short.json").exists()
    else:
        assert "ok (short" in out.out


def test_the_first_run_says_on_one_line_that_it_builds_and_shows_progress(
    tmp_path, capsys, monkeypatch, built_fmus
):
    """The first `ftcf run` built 20 FMUs in silence (23-50 s): now one line says so and
    each FMU built is a line (the build itself is replaced here by a copy of the
    session's FMUs, to keep the test short)."""
    import shutil

    import ftcf_fmu.fmu.build as build

    def fake_build_all(out_dir, orders, log=print, **kw):
        for p in built_fmus.values():
            dest = out_dir / p.relative_to(p.parents[1] if p.parent.name == "fmi3" else p.parent)
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(p, dest)
            log(f"built {dest}")
        build.stamp_as_current(out_dir)  # what build_all leaves: the FMUs' stamps
        return list(out_dir.rglob("*.fmu"))

    monkeypatch.setattr(build, "build_all", fake_build_all)
    monkeypatch.setenv("FTCF_FMU_DIR", str(tmp_path / "fmus"))
    f = short_scenario(tmp_path, stop_time=0.01)
    assert main(["run", str(f), "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("ftcf: building the FMUs of ") and err[0].endswith(
        f" model(s), each with its native twins, into {tmp_path / 'fmus'} (their sources "
        "changed or they are missing; once)"
    )
    assert len(err) == 2 + len(built_fmus) and all(e.startswith("ftcf: built ") for e in err[1:])
    # the last line counts what was built, and says how long it took
    assert err[-1].startswith(f"ftcf: built {len(built_fmus)} FMU file(s) in ")
    assert main(["run", str(f), "--out", str(tmp_path / "o")]) == 0  # built: nothing said
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize(
    "argv, text",
    [
        (["run"], "ftcf: error: run: the following arguments are required: SCENARIO"),
        (["run", "x.toml", "--engine", "bogus"], "argument --engine: invalid choice: 'bogus'"),
        (["bogus"], "ftcf: error: argument COMMAND: invalid choice: 'bogus'"),
    ],
)
def test_bad_arguments_are_one_line_naming_the_help(capsys, argv, text):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and text in err and err.rstrip().endswith("--help)")
    assert "usage:" not in err


def test_a_copy_of_a_scenario_file_does_not_overwrite_the_first_ones_result(tmp_path, capsys):
    a = short_scenario(tmp_path, stop_time=0.01)
    b = tmp_path / "copy.toml"
    b.write_text(a.read_text())  # the same name inside, another file
    out = tmp_path / "o"
    assert main(["run", str(a), "--out", str(out)]) == 0
    before = (out / "short.csv").read_bytes()
    assert main(["run", str(b), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"holds the result of another scenario file, {a.resolve()}" in err
    assert (out / "short.csv").read_bytes() == before
    assert main(["run", str(a), "--out", str(out)]) == 0  # its own file may rewrite it


def test_a_window_past_the_run_says_so_with_units_and_no_nan(tmp_path, capsys):
    f = short_scenario(tmp_path, stop_time=0.2)
    f.write_text(f.read_text().replace("after = 0.5", "after = 25.0"))
    assert main(["run", str(f), "--out", str(tmp_path / "o")]) == 0
    line = capsys.readouterr().out
    assert "nan" not in line
    assert "no samples for t >= 25 s (the run ends at 0.2 s): the claim (band" in line


@pytest.mark.parametrize(
    "argv, text",
    [
        (
            [
                "run",
                "scenarios/ex2_case1.toml",
                "--engine",
                "monolithic",
                "--native",
                "--algorithm",
                "jacobi",
            ],
            "--algorithm and --native are for --engine cosim (the co-simulation master); "
            "--engine monolithic does not use them",
        ),
        (
            ["run", "scenarios/ex2_case1.toml", "--engine", "me", "--call-timeout", "5"],
            "--call-timeout is for --engine cosim (the co-simulation master); --engine me does "
            "not use it",
        ),
        (
            ["compare", "scenarios/ex2_case1.toml", "--engine", "sampled", "--stop-time", "-1"],
            "argument --stop-time: '-1' is not a number of seconds > 0",
        ),
        (
            ["compare", "scenarios/ex2_case1.toml", "--stop-time", "nan"],
            "argument --stop-time: 'nan' is not a number of seconds > 0",
        ),
        (
            ["compare", "scenarios/ex2_case1.toml", "--stop-time", "0"],
            "argument --stop-time: '0' is not a number of seconds > 0",
        ),
        (
            ["fair-tune", "scenarios/ex2_case1.toml", "--maxiter", "0"],
            "argument --maxiter: '0' is not a whole number >= 1",
        ),
        (
            ["fair-tune", "scenarios/ex2_case1.toml", "--workers", "-2"],
            "argument --workers: '-2' is not a whole number >= 1",
        ),
        (["fixed-time", "--points", "1.5"], "argument --points: '1.5' is not a whole number >= 1"),
        (
            ["fixed-time", "--stop-time", "inf"],
            "argument --stop-time: 'inf' is not a number of seconds > 0",
        ),
    ],
)
def test_an_option_an_engine_does_not_use_and_a_bad_time_or_count_are_one_line(capsys, argv, text):
    """They were an IndexError traceback (--stop-time -1), a ValueError (nan), NaN metrics
    and exit 0 (--stop-time 0), or ignored (--native with the monolithic engine)."""
    try:
        code = main(argv)
    except SystemExit as e:  # argparse's own exit, through _OneLineParser.error
        code = e.code
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and text in err, err


@pytest.mark.parametrize(
    "argv, text",
    [
        (["export-ssp", "s.toml", "-o", "a.ssp"], "unrecognized arguments: -o a.ssp"),
        (["container", "s.toml", "--output", "a"], "unrecognized arguments: --output a"),
        (["fixed-time", "--scenario", "x.toml"], "unrecognized arguments: --scenario"),
        (["fixed-time", "--laws", "fixed_time"], "unrecognized arguments: --laws"),
        (["run", "x.toml", "--method", "cvodes"], "invalid choice: 'cvodes'"),
        (["fair-tune", "x.toml", "--jobs", "2"], "unrecognized arguments: --jobs 2"),
    ],
)
def test_the_old_spellings_are_gone(capsys, argv, text):
    """0.2.0 was never published: -o/--output, fixed-time's --scenario and --laws, --method
    cvodes and fair-tune's --jobs are gone (CHANGELOG), each one line, exit 2."""
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and text in err and err.startswith("ftcf: error: "), err


@pytest.mark.parametrize(
    "command, engine, runs",
    [
        ("run", "batch", "cosim, monolithic, me"),
        ("check", "sampled", "cosim, monolithic, me"),
        ("reproduce", "me", "cosim, monolithic"),
        ("compare", "monolithic", "cosim, sampled"),
        ("fixed-time", "cosim", "batch, monolithic"),
    ],
)
def test_every_engine_is_one_name_everywhere_and_one_a_command_cannot_run_is_one_line(
    capsys, command, engine, runs
):
    from ftcf_fmu.cli.common import ENGINES

    argv = [command, *(["x.toml"] if command in ("run", "check", "compare") else [])]
    with pytest.raises(SystemExit) as info:
        main([*argv, "--engine", engine])
    assert info.value.code == 2 and engine in ENGINES
    err = capsys.readouterr().err
    assert err == (
        f"ftcf: error: {command}: --engine {engine} is not one this command runs; it runs "
        f"{runs} (see ftcf {command} --help)\n"
    )


def test_start_values_stop_time_and_output_interval_set_the_run(tmp_path, capsys):
    """fmpy's and fmusim's vocabulary: --stop-time, --start-value TABLE.KEY VALUE,
    --output-interval. What differs from the file: the horizon (5 s), c1 = 30 and one CSV
    row every 10 ms; the JSON records the value the run used."""
    out = tmp_path / "out"
    argv = ["run", "ex2_case1", "--stop-time", "5", "--start-value", "controller.c1", "30"]
    assert main([*argv, "--output-interval", "0.01", "--out", str(out)]) == 0
    rows = (out / "ex2_case1.csv").read_text().splitlines()
    assert len(rows) == 1 + 501
    assert float(rows[-1].split(",")[0]) == pytest.approx(5.0)
    from ftcf_fmu.scenario import load_scenario

    sc = load_scenario("ex2_case1", start_values={"controller.c1": 30})
    assert sc.controller.c1[0] == 30 and load_scenario("ex2_case1").controller.c1[0] != 30


@pytest.mark.parametrize(
    "extra, text",
    [
        (["--start-value", "controller.c1x", "30"], "controller.c1x: unknown key (allowed here:"),
        (["--start-value", "controller.c1", "sine"], "controller.c1: expected a number"),
        (["--start-value", "c1", "3"], "start value 'c1' is not TABLE.KEY"),
        (["--output-interval", "0.0015"], "--output-interval 0.0015 is not a whole multiple"),
    ],
)
def test_a_bad_start_value_or_interval_is_one_line_before_anything_runs(
    tmp_path, capsys, extra, text
):
    out = tmp_path / "o"
    assert main(["run", "ex2_case1", *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and text in err, err
    assert not (out / "ex2_case1.csv").exists()


def test_check_and_scenarios_speak_json(capsys):
    import json

    assert main(["check", "ex2_case1", "nonexistent.toml", "--json"]) == 2
    got = json.loads(capsys.readouterr().out)
    assert got["ok"] is False and [f["ok"] for f in got["files"]] == [True, False]
    assert "no such" in got["files"][1]["errors"][0]
    assert main(["scenarios", "--json"]) == 0
    names = {r["name"] for r in json.loads(capsys.readouterr().out)["scenarios"]}
    assert {"ex2_case1", "ex1_case1"} <= names


def test_a_run_that_diverges_or_misses_its_claim_says_when_where_and_what_to_run(tmp_path, capsys):
    """On a user's plant the first run at the default gains: the flexible joint misses
    its claim by far, x2' = x2^3 + x1^3 + u from (2, 2) diverges. One hint line each:
    the time, x and |u|, and the command that tunes the law on that plant."""
    text = (SCENARIOS / "flexible_joint_equations.toml").read_text()
    head, rest = text.split("[controller]", 1)
    miss = tmp_path / "fj.toml"
    miss.write_text(
        head
        + "[experiment]"
        + rest.split("[experiment]", 1)[1].replace("stop_time = 20.0", "stop_time = 12.0")
    )
    # a claim that does not hold is exit 1 (docs/cli.md), as a failed run
    assert main(["run", str(miss), "--engine", "monolithic", "--out", str(tmp_path / "o")]) == 1
    captured = capsys.readouterr()
    assert "(band 0.01: fail)" in captured.out
    err = captured.err
    hint = [line for line in err.splitlines() if line.startswith("ftcf: hint: ")]
    assert len(hint) == 1, err
    assert "missed its claim (band 0.01) with the default gains (the paper's)" in hint[0]
    assert "the largest error after t = 10: |x1 - xd| = " in hint[0] and "|u| = " in hint[0]
    assert f"ftcf fair-tune {miss} --controllers paper --write" in hint[0]
    div = tmp_path / "div.toml"
    div.write_text(
        'name = "div"\n[plant]\nequations = ["x2", "x2*x2*x2 + x1*x1*x1 + u"]\n'
        'x0 = [2.0, 2.0]\n[reference]\nkind = "sine"\n[experiment]\n'
        "stop_time = 1.0\nstep = 0.001\n"
    )
    assert main(["run", str(div), "--engine", "monolithic", "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    hint = [line for line in err.splitlines() if line.startswith("ftcf: hint: ")]
    assert len(hint) == 1 and "div diverged with the default gains" in hint[0], err
    assert "the last finite sample: t = " in hint[0] and "|u| = " in hint[0]
    assert f"ftcf fair-tune {div} --controllers paper --write" in hint[0]


def test_fixed_time_laws_help_names_every_law_of_the_study():
    """The parser does not import the study (it keeps ``ftcf`` quick to start), so its
    --laws help names the laws itself: the same names as STUDY_LAWS."""
    import argparse
    import re

    from ftcf_fmu.cli import _parser
    from ftcf_fmu.studies.fixedtime import STUDY_LAWS

    sub = next(a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction))
    laws = next(a for a in sub.choices["fixed-time"]._actions if a.dest == "controllers")
    named = re.findall(r"\b(fixed_time(?:_l1_[\d.]*\d)?|finite_time|asymptotic)\b", laws.help)
    assert sorted(named) == sorted(STUDY_LAWS)
