"""Speed of the native FMUs against the pythonfmu FMUs.

    python benchmarks/bench_native.py [--steps 20000] [--repeat 5]

1. The controller FMU alone (FtcfController2 and FtcfController2Native), per
   communication step (setReal of x[1], x[2], xd, xd_dot; doStep, h = 1 ms; getReal
   of u): under fmpy's ``FMU2Slave`` and under a C host (``benchmarks/c/step_bench.c``,
   compiled here; the pythonfmu FMU there with this Python's libpython preloaded).
   Target for the native FMU in the C host: <= 2 us a step.
2. Example 2 case 1 (50 s, h = 1 ms) on the master (``ftcf_fmu/engines/master.py``) with the
   three native FMUs and with the three pythonfmu FMUs, best of ``--repeat`` runs,
   and the real-time factor. Targets: native >= 100x, pythonfmu >= 20x.
3. Model Exchange: the native controller FMU's cost per derivative evaluation in a C
   host (``benchmarks/c/derivative_bench.c``: fmi2SetTime, fmi2SetContinuousStates,
   setReal of the 4 inputs, getReal of u, fmi2GetDerivatives), and ``--engine me``
   (the three native FMUs as one ODE, solve_ivp) against ``--engine monolithic`` on
   the same scenario.
4. FMI 3.0: the native controller's FMI 3.0 FMU per step under fmpy's ``FMU3Slave``
   (setFloat64 of the 4 inputs, doStep, getFloat64 of u), next to the FMI 2.0 FMU under
   ``FMU2Slave`` (item 1).

The FMUs are built into build/fmus/ when missing (``ftcf build``).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
import warnings
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ftcf_fmu.engines.cosim import simulate_cosim  # noqa: E402
from ftcf_fmu.errors import ConditionWarning  # noqa: E402
from ftcf_fmu.fmu.build import ensure_fmus  # noqa: E402
from ftcf_fmu.scenario import load_scenario  # noqa: E402

INPUTS = ("x[1]", "x[2]", "xd", "xd_dot")


def fmpy_step_cost(path: Path, steps: int) -> float:
    """Microseconds per step under fmpy's FMU2Slave or, for an FMI 3.0 FMU, FMU3Slave
    (their wrappers included)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmi3 = md.fmiVersion.startswith("3")
    cls = FMU3Slave if fmi3 else FMU2Slave
    s = cls(
        guid=md.instantiationToken if fmi3 else md.guid,
        unzipDirectory=extract(str(path)),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="b",
    )
    s.instantiate()
    if fmi3:
        s.enterInitializationMode(startTime=0.0)
    else:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
    s.exitInitializationMode()
    vin, vu = [vr[n] for n in INPUTS], [vr["u"]]
    set_, get = (s.setFloat64, s.getFloat64) if fmi3 else (s.setReal, s.getReal)
    best = float("inf")
    k = 0
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(steps):
            set_(vin, [0.2 + 1e-6 * k, 0.5, 0.0, 0.05])
            s.doStep(k * 1e-3, 1e-3)
            get(vu)
            k += 1
        best = min(best, (time.perf_counter() - t0) / steps)
    s.terminate()
    s.freeInstance()
    return best * 1e6


def _unzipped(path: Path, work: Path):
    """The FMU extracted under ``work``: its folder, modelDescription and value references."""
    from fmpy import read_model_description

    unzip = work / path.stem
    if not unzip.is_dir():
        with zipfile.ZipFile(path) as zf:
            zf.extractall(unzip)
    md = read_model_description(str(unzip))
    return unzip, md, {v.name: v.valueReference for v in md.modelVariables}


def _c_host(args: list[str], env=None) -> float | str:
    """The figure a C bench prints last (microseconds), or why there is none."""
    proc = subprocess.run(args, capture_output=True, text=True, env=env)
    out = proc.stdout.strip().splitlines()
    if not out:
        return f"failed (exit {proc.returncode}): {proc.stderr.strip()[-200:]}"
    # pythonfmu's binary may abort at the C host's exit (docs/fmus.md): the figure is
    # printed before that.
    return float(out[-1])


def c_host_step_cost(path: Path, steps: int, exe: Path, work: Path) -> float | str:
    unzip, md, vr = _unzipped(path, work)
    env = dict(os.environ)
    if not path.stem.endswith("Native"):  # pythonfmu's binary needs libpython preloaded
        env["LD_PRELOAD"] = os.path.join(
            sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("LDLIBRARY")
        )
    return _c_host(
        [
            str(exe),
            str(unzip),
            md.coSimulation.modelIdentifier,
            md.guid,
            *(str(vr[n]) for n in (*INPUTS, "u")),
            str(steps),
        ],
        env,
    )


def c_host_derivative_cost(path: Path, evals: int, exe: Path, work: Path) -> float | str:
    unzip, md, vr = _unzipped(path, work)
    return _c_host(
        [
            str(exe),
            str(unzip),
            md.modelExchange.modelIdentifier,
            md.guid,
            *(str(vr[n]) for n in (*INPUTS, "u")),
            str(md.numberOfContinuousStates),
            str(evals),
        ]
    )


def master_time(sc, fmus: Path, native: bool, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        simulate_cosim(sc, fmus=fmus, native=native, progress=False)
        best = min(best, time.perf_counter() - t0)
    return best


def calibration() -> float:
    """Microseconds of one ctypes call with four pointer arguments (libm's ilogb): the
    unit of the master's per-step cost, printed so that runs on a busier or slower
    machine can be compared (0.57 us on the quiet 2-core machine of the README)."""
    import ctypes
    import timeit

    libm = ctypes.CDLL("libm.so.6")
    vp = ctypes.c_void_p
    f = ctypes.CFUNCTYPE(ctypes.c_int, vp, vp, ctypes.c_size_t, vp)(("ilogb", libm))
    n = 200_000
    return min(timeit.repeat(lambda: f(1, 2, 3, 4), number=n, repeat=3)) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    warnings.simplefilter("ignore", ConditionWarning)
    print(f"0. machine: one ctypes call {calibration():.3f} us (0.57 us when quiet)")
    fmus = ensure_fmus((2,))
    py, nat = fmus / "FtcfController2.fmu", fmus / "FtcfController2Native.fmu"

    print("1. the controller FMU alone, per communication step (setReal 4, doStep, getReal 1)")
    print(
        f"   under fmpy FMU2Slave: pythonfmu {fmpy_step_cost(py, args.steps // 10):8.2f} us, "
        f"native {fmpy_step_cost(nat, args.steps):8.2f} us"
    )
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        print("   under a C host: skipped (no C compiler)")
    else:
        import fmpy

        with tempfile.TemporaryDirectory() as tmp:
            exe = Path(tmp) / "step_bench"
            subprocess.run(
                [
                    cc,
                    "-O2",
                    "-I",
                    str(Path(fmpy.__file__).parent / "c-code"),
                    "-o",
                    str(exe),
                    str(ROOT / "benchmarks" / "c" / "step_bench.c"),
                    "-ldl",
                ],
                check=True,
            )
            c_py = c_host_step_cost(py, args.steps // 10, exe, Path(tmp))
            c_nat = c_host_step_cost(nat, args.steps * 10, exe, Path(tmp))
        fmt = lambda v: f"{v:8.3f} us" if isinstance(v, float) else v  # noqa: E731
        print(f"   under a C host:       pythonfmu {fmt(c_py)}, native {fmt(c_nat)}")
        if isinstance(c_nat, float):
            verdict = "met" if c_nat <= 2.0 else "missed"
            print(f"   native in the C host: {c_nat:.3f} us a step (target <= 2 us: {verdict})")

    sc = load_scenario(ROOT / "scenarios" / "ex2_case1.toml")
    span = sc.experiment.stop_time - sc.experiment.start_time
    print(
        f"2. {sc.name}, {span:g} s, h = {sc.experiment.step:g} s on the master "
        f"(best of {args.repeat})"
    )
    for native, target in ((True, 100.0), (False, 20.0)):
        wall = master_time(sc, fmus, native, args.repeat if native else 1)
        rtf = span / wall
        kind = "native" if native else "pythonfmu"
        verdict = "met" if rtf >= target else "missed"
        print(
            f"   three {kind} FMUs: {wall:7.3f} s wall, {rtf:7.1f}x real time "
            f"(target >= {target:g}x: {verdict})"
        )

    print("3. Model Exchange")
    if cc is not None:
        import fmpy

        with tempfile.TemporaryDirectory() as tmp:
            exe = Path(tmp) / "derivative_bench"
            subprocess.run(
                [
                    cc,
                    "-O2",
                    "-I",
                    str(Path(fmpy.__file__).parent / "c-code"),
                    "-o",
                    str(exe),
                    str(ROOT / "benchmarks" / "c" / "derivative_bench.c"),
                    "-ldl",
                ],
                check=True,
            )
            d = c_host_derivative_cost(nat, args.steps * 10, exe, Path(tmp))
        fmt = lambda v: f"{v:.3f} us" if isinstance(v, float) else v  # noqa: E731
        print(f"   native controller, one derivative evaluation in a C host: {fmt(d)}")
    from ftcf_fmu.engines.modelexchange import simulate_me
    from ftcf_fmu.engines.monolithic import simulate_monolithic

    for label, run in (
        ("--engine me", lambda: simulate_me(sc, fmus=fmus)),
        ("--engine monolithic", lambda: simulate_monolithic(sc)),
    ):
        t0 = time.perf_counter()
        run()
        wall = time.perf_counter() - t0
        print(f"   {sc.name} with {label}: {wall:7.3f} s wall, {span / wall:6.1f}x real time")

    nat3 = fmus / "fmi3" / "FtcfController2NativeFmi3.fmu"
    print("4. FMI 3.0, the controller per step under fmpy")
    if nat3.is_file():
        print(
            f"   FMI 3.0 under FMU3Slave {fmpy_step_cost(nat3, args.steps):8.2f} us, "
            f"FMI 2.0 under FMU2Slave {fmpy_step_cost(nat, args.steps):8.2f} us"
        )
    else:
        print(f"   skipped: no {nat3.name} (ftcf build)")


if __name__ == "__main__":
    main()
