"""The FMUs never crash or leak in their host.

Each fault that was found has a test here: the exit-time abort (fresh processes that
run the whole host sequence and exit normally), ``%`` in messages, repeated
instantiation (objects, ``sys.path``, RSS), self-contained FMUs in a venv that has only
fmpy and numpy, and the FMI state machine's misuse messages.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import textwrap
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from fmpy.fmi1 import FMICallException
from fmu_host import Host

TESTS = Path(__file__).parent
HOST_SEQUENCE = TESTS / "host_sequence.py"


@pytest.fixture(scope="module")
def fmu_dir(built_fmus, tmp_path_factory):
    """A folder of every FMI 2.0 FMU the project builds (pythonfmu and native), copied
    from the default folder and stamped as current: not the plants from equations that
    other tests cache there, which would make the host sequence's work depend on the
    order of the tests. (Copies, not links: a command that rebuilt a linked FMU would
    write through the link into the default folder.)"""
    from ftcf_fmu.fmu.build import stamp_as_current

    d = tmp_path_factory.mktemp("safety_fmus")
    for path in built_fmus.values():
        if path.parent.name != "fmi3":
            shutil.copy(path, d / path.name)
    stamp_as_current(d)
    return d


@pytest.fixture(scope="module")
def container(fmu_dir, tmp_path_factory):
    from ftcf_fmu.cli import main

    path = tmp_path_factory.mktemp("safety_container") / "ex2_case1_loop.fmu"
    env = os.environ.get("FTCF_FMU_DIR")
    os.environ["FTCF_FMU_DIR"] = str(fmu_dir)
    try:
        assert main(["container", "scenarios/ex2_case1.toml", "--out", str(path.parent)]) == 0
    finally:
        if env is None:
            os.environ.pop("FTCF_FMU_DIR")
        else:
            os.environ["FTCF_FMU_DIR"] = env
    return path


def _run(args, python=sys.executable, timeout=120, cwd=None):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run(
        [python, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        env=env,
    )


# ------------------------------------------------------------ exit-time aborts
#: fresh processes of the host sequence; FTCF_HOST_PROCESSES=50 for the long proof
HOST_PROCESSES = int(os.environ.get("FTCF_HOST_PROCESSES", "16"))


def test_the_host_sequence_never_aborts_in_fresh_processes(fmu_dir, container):
    """Before the fix, 8 of 30 such processes aborted at exit ("corrupted double-linked
    list", exit code 134): 16 processes catch that rate with probability 1 - (22/30)^16
    = 99.3 %. The sequence is tests/host_sequence.py."""
    args = [HOST_SEQUENCE, fmu_dir, "--container", container]
    with ThreadPoolExecutor(max_workers=2) as pool:
        procs = list(pool.map(lambda _: _run(args), range(HOST_PROCESSES)))
    bad = [(p.returncode, p.stderr[-500:]) for p in procs if p.returncode != 0]
    assert bad == []
    assert all(p.stdout.strip().splitlines()[-1].startswith("OK ") for p in procs)


def test_the_host_sequence_with_the_package_imported_after_the_fmus(fmu_dir, container):
    args = [HOST_SEQUENCE, fmu_dir, "--container", container, "--import-after"]
    with ThreadPoolExecutor(max_workers=2) as pool:
        procs = list(pool.map(lambda _: _run(args), range(6)))
    assert [(p.returncode, p.stderr[-500:]) for p in procs if p.returncode != 0] == []


# ------------------------------------------------------------------- messages
def test_a_percent_s_in_a_message_reaches_the_logger_as_text(fmu_dir):
    """pythonfmu passes messages as the printf format: ``%s`` in one (here from the
    instance name) once made the host read an argument that is not there."""
    code = textwrap.dedent(f"""
        import math, sys
        sys.path.insert(0, {str(TESTS)!r})
        from fmu_host import Host
        h = Host({str(fmu_dir / "FtcfController2.fmu")!r}, "c%s%s%n%s")
        h.init()
        h.set({{"x[1]": math.nan}})
        try:
            h.fmu.doStep(0.0, 1e-3)
        except Exception:
            pass
        print(h.log_text())
        h.close()
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "c%s%s%n%s: input x[1] = nan at t = 0 is not finite" in proc.stdout


# ---------------------------------------------------------------------- leaks
_CYCLES = """
import gc, json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path, n = sys.argv[1], int(sys.argv[2])
md = read_model_description(path)
d = extract(path)
def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096
def cycle():
    s = FMU2Slave(guid=md.guid, unzipDirectory=d,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c")
    s.instantiate()
    s.freeInstance()
for _ in range(100):
    cycle()
gc.collect()
g0, p0, r0 = len(gc.get_objects()), len(sys.path), rss()
for _ in range(n):
    cycle()
gc.collect()
classes = sum(1 for o in gc.get_objects() if isinstance(o, type) and o.__name__ == md.coSimulation.modelIdentifier)
print(json.dumps(dict(objects=len(gc.get_objects()) - g0, path=len(sys.path) - p0,
                      rss=rss() - r0, classes=classes)))
"""


@pytest.mark.parametrize("name", ["FtcfController2", "FtcfPid2", "FtcfPlantPulledCar"])
def test_1000_instantiate_free_cycles_leave_nothing_that_grows(fmu_dir, tmp_path, name):
    """Bounds after a warm-up of 100 cycles, over 1,000 more: GC-tracked objects +-20
    (measured -2..0; before: +1,000, one list per cycle from pythonfmu's findClass,
    and +1 class each), sys.path +0 (before: +1,000), one class object, RSS < 2 MB
    (measured 0.5-0.6 MB: about 300 bytes per instantiation stay in pythonfmu's binary,
    for example the resources-path string its constructor never releases)."""
    script = tmp_path / "cycles.py"
    script.write_text(_CYCLES)
    proc = _run([script, fmu_dir / f"{name}.fmu", 1000], timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    assert abs(r["objects"]) <= 20, r
    assert r["path"] == 0, r
    assert r["classes"] == 1, r
    assert r["rss"] < 2 * 2**20, r


_FATAL_THEN_FREE = """
import ctypes, gc, json, sys
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
path, n = sys.argv[1], int(sys.argv[2])
md = read_model_description(path)
d = extract(path)
mid = md.coSimulation.modelIdentifier
def cycle():
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=mid, instanceName="f")
    s.instantiate()
    try:
        s.getReal([0])  # before initialization: a Python exception, fmi2Fatal
    except FMICallException:
        pass
    s.freeInstance()  # against the standard, as hosts do
def the_class():
    return next(o for o in gc.get_objects() if isinstance(o, type) and o.__name__ == mid)
cycle()
gc.collect()
r0 = sys.getrefcount(the_class())
for _ in range(n):
    cycle()
gc.collect()
live = sum(1 for o in gc.get_objects() if type(o).__name__ == mid)
print(json.dumps(dict(refs=sys.getrefcount(the_class()) - r0, live=live)))
"""


@pytest.mark.parametrize("name", ["FtcfController2", "FtcfPlantPulledCar"])
def test_freeing_an_instance_after_fmi2fatal_does_not_corrupt_the_process(fmu_dir, tmp_path, name):
    """pythonfmu's exception path releases the class, the slave and its log queue, and
    fmi2FreeInstance releases them again (docs/fmus.md, pythonfmu's faults): without
    the FMUs' guard the shared class lost a reference per cycle until it was freed
    under the module, and the process crashed later somewhere else."""
    script = tmp_path / "fatal_free.py"
    script.write_text(_FATAL_THEN_FREE)
    proc = _run([script, fmu_dir / f"{name}.fmu", 300], timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    assert r["refs"] == 0, r  # the class keeps its references
    assert r["live"] == 0, r  # and each freed slave is gone, freed once


# ------------------------------------------------------------ self-contained
def _bare_venv(root: Path, packages: tuple[str, ...]) -> Path:
    """A venv whose site-packages holds only ``packages`` (and what they import),
    linked from this interpreter's: no ftcf_fmu, no plants, no pythonfmu."""
    import importlib.metadata as md
    import venv

    venv.EnvBuilder(with_pip=False, symlinks=True).create(root)
    (site,) = root.glob("lib/python*/site-packages")
    wanted, todo = set(), list(packages)
    while todo:
        dist = md.distribution(todo.pop())
        if dist.metadata["Name"].lower() in wanted:
            continue
        wanted.add(dist.metadata["Name"].lower())
        for req in dist.requires or []:
            if "extra ==" in req:
                continue
            name = req.split(";")[0].split("[")[0]
            for sep in "<>=!~ (":
                name = name.split(sep)[0]
            todo.append(name.strip())
    for name in wanted:
        dist = md.distribution(name)
        tops = (dist.read_text("top_level.txt") or "").split()
        if not tops:
            tops = sorted({str(f).split("/")[0] for f in dist.files if "/" in str(f)})
        for top in tops:
            src = Path(dist.locate_file(top))
            for cand in (src, src.with_suffix(".py")):
                if cand.exists() and not (site / cand.name).exists():
                    (site / cand.name).symlink_to(cand)
        libs = Path(dist.locate_file(f"{name}.libs"))
        if libs.exists() and not (site / libs.name).exists():
            (site / libs.name).symlink_to(libs)
    for lib in Path(md.distribution("numpy").locate_file("")).glob("numpy*.libs"):
        if not (site / lib.name).exists():
            (site / lib.name).symlink_to(lib)
    return root / "bin" / "python"


def test_simulate_fmu_of_several_fmus_in_a_venv_with_only_fmpy_and_numpy(fmu_dir, tmp_path):
    """Before the fix the second simulate_fmu failed with "No module named
    'ftcf_fmu.baselines'": the first FMU's copy, imported under the public name, had
    been deleted with its folder. scipy is there for pyadrc (the ADRC baseline)."""
    python = _bare_venv(tmp_path / "venv", ("fmpy", "numpy", "scipy"))
    code = textwrap.dedent(f"""
        import importlib.util, sys
        for mod in ("ftcf_fmu", "plants", "pythonfmu", "simple_pid", "pyadrc"):
            assert importlib.util.find_spec(mod) is None, mod
        from fmpy import simulate_fmu
        d = {str(fmu_dir)!r}
        rows = []
        for name in ("FtcfController2", "FtcfPid2", "FtcfAdrc2", "FtcfPlantPulledCar",
                     "FtcfController2", "FtcfReference", "FtcfPid2"):
            res = simulate_fmu(f"{{d}}/{{name}}.fmu", stop_time=0.01, step_size=1e-3,
                               output_interval=1e-3)
            rows.append(len(res))
        print(rows)
    """)
    proc = _run(["-c", code], python=python, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip().splitlines()[-1] == str([11] * 7)


def test_a_host_package_named_ftcf_fmu_does_not_shadow_the_fmus(fmu_dir, tmp_path):
    """A host's own (here: broken) ``ftcf_fmu`` and ``plants`` are not what the FMU runs."""
    for pkg in ("ftcf_fmu", "plants"):
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text("raise ImportError('the host copy')\n")
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(tmp_path)!r})
        from fmpy import simulate_fmu
        res = simulate_fmu({str(fmu_dir / "FtcfController2.fmu")!r}, stop_time=0.01,
                           step_size=1e-3, output_interval=1e-3)
        print(len(res))
    """)
    proc = _run(["-c", code], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip().splitlines()[-1] == "11"


# ------------------------------------------------------------- state machine
def test_setting_a_fixed_parameter_after_initialization_is_refused(fmu_dir):
    h = Host(fmu_dir / "FtcfController2.fmu", "fixed")
    h.init()
    with pytest.raises(FMICallException, match="fmi2SetReal failed with status 4"):
        h.set({"l1[1]": 2.0})
    assert "fixed: l1[1] is a fixed parameter; it can be set before " in h.log_text()
    assert "exitInitializationMode only, not in step mode" in h.log_text()
    # fmi2Fatal: the standard allows no further call, not even fmi2FreeInstance


@pytest.mark.parametrize(
    "name, var, message",
    [
        ("FtcfController2", "u", "u is an output; only inputs and parameters can be set"),
        ("FtcfPlantPulledCar", "x[1]", "x[1] is an output"),
        ("FtcfReference", "xd", "xd is an output"),
        ("FtcfPid2", "u", "u is an output"),
    ],
)
def test_setting_an_output_is_refused_with_a_message(fmu_dir, name, var, message):
    h = Host(fmu_dir / f"{name}.fmu", "out")
    h.init()
    with pytest.raises(FMICallException, match="fmi2SetReal failed with status 4"):
        h.set_real([var], [1.0])
    assert message in h.log_text()
    assert "NoneType" not in h.log_text()


@pytest.mark.parametrize("call", ["getReal", "setReal", "getInteger", "getBoolean"])
def test_an_unknown_value_reference_is_refused_with_a_message(fmu_dir, call):
    h = Host(fmu_dir / "FtcfController2.fmu", "vr")
    h.init()
    args = ([9999], [1.0]) if call.startswith("set") else ([9999],)
    with pytest.raises(FMICallException, match=f"fmi2{call[0].upper()}{call[1:]} failed"):
        getattr(h.fmu, call)(*args)
    assert "vr: unknown value reference 9999; this FMU has the value references 0.." in (
        h.log_text()
    )


@pytest.mark.parametrize(
    "name", ["FtcfController2", "FtcfPlantPulledCar", "FtcfReference", "FtcfAdrc2"]
)
def test_a_communication_point_other_than_the_last_plus_the_step_is_refused(fmu_dir, name):
    h = Host(fmu_dir / f"{name}.fmu", "t")
    try:
        h.init()
        h.fmu.doStep(0.0, 1e-3)
        good = h.fmu.getFMUstate()
        with pytest.raises(FMICallException, match="fmi2DoStep failed with status 2"):
            h.fmu.doStep(0.5, 1e-3)  # skips ahead: fmi2Discard
        assert "doStep at t = 0.5, but the last communication point plus the last step " in (
            h.log_text()
        )
        h.fmu.setFMUstate(good)  # out of the standard's stepFailed
        with pytest.raises(FMICallException, match="fmi2DoStep"):
            h.fmu.doStep(0.0, 1e-3)  # goes back without a rollback
        h.fmu.setFMUstate(good)
        h.fmu.freeFMUstate(good)
        h.fmu.doStep(1e-3, 1e-3)  # the expected point works
        state = h.fmu.getFMUstate()
        h.fmu.doStep(2e-3, 1e-3)
        h.fmu.setFMUstate(state)  # a rollback moves the expected point back
        h.fmu.doStep(2e-3, 1e-3)
        h.fmu.freeFMUstate(state)
    finally:
        h.close()


def test_after_a_discarded_step_the_fmu_is_in_step_failed_until_a_state_is_restored(fmu_dir):
    """FMI 2.0 section 4.2.4: after fmi2Discard from doStep only get, terminate, the FMU
    state functions, reset and free are allowed; the FMU refuses the rest."""
    h = Host(fmu_dir / "FtcfController2.fmu", "retry")
    try:
        h.init()
        state = h.fmu.getFMUstate()
        h.set({"x[1]": math.nan})
        with pytest.raises(FMICallException, match="fmi2DoStep"):
            h.fmu.doStep(0.0, 1e-3)
        h.get("u")  # get is allowed in step failed
        with pytest.raises(FMICallException, match="fmi2DoStep"):
            h.fmu.doStep(0.0, 1e-3)  # refused: restore a state first
        assert "restore a state with fmi2SetFMUstate, or fmi2Reset" in h.log_text()
        h.fmu.setFMUstate(state)  # back to step mode, x[1] as it was
        h.fmu.freeFMUstate(state)
        h.set({"x[1]": 0.2})
        h.fmu.doStep(0.0, 1e-3)
        assert math.isfinite(h.get("u")[0])
    finally:
        h.close()


def test_every_bad_parameter_is_named_at_initialization(fmu_dir):
    h = Host(fmu_dir / "FtcfController2.fmu", "many")
    with pytest.raises(FMICallException, match="fmi2ExitInitializationMode failed"):
        h.init({"alpha1[1]": 1.2, "gamma1": 2.0, "fuzzy_rules": 0, "substeps": 0})
    text = h.log_text()
    for part in (
        "alpha1[1] = 1.2 is outside (0.5, 1)",
        "gamma1 = 2 is outside (0, 1)",
        "fuzzy_rules = 0 is outside [1, inf)",
        "substeps = 0 is outside [1, 10000]",
    ):
        assert part in text, (part, text)


def test_plant_names_every_bad_parameter(fmu_dir):
    h = Host(fmu_dir / "FtcfPlantPulledCar.fmu", "pmany")
    with pytest.raises(FMICallException, match="fmi2ExitInitializationMode failed"):
        h.init({"M": 0.0, "d_frequency[2]": -1.0, "x0[1]": math.inf})
    text = h.log_text()
    for part in ("M = 0 is outside (0, inf)", "frequency[2] = -1", "x0[1] = inf is not finite"):
        assert part in text, (part, text)
