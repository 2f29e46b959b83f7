"""The co-simulation master against a C++ host, side by side in one run.

    python benchmarks/bench_master.py [--pairs 5]

The same three native FMUs of ex2_case1 (50 s, h = 1 ms, Gauss-Seidel), run:

1. as whole processes, in turn, ``--pairs`` times: the Ecos engine (``pip install
   ecospy``, Debian's ``libtbb12``; ``ecos simulate --path X.ssp --stopTime 50
   --stepSize 0.001 --noCsv`` on ``ftcf export-ssp scenarios/ex2_case1.toml --native``),
   ``ftcf run --native --no-csv`` (the like of ``--noCsv``: start-up, the FMU checks,
   the run, the JSON) and ``ftcf run --native`` (the CSV too). The children run with
   bytecode writing on (``PYTHONDONTWRITEBYTECODE`` removed), as an installed wheel's
   compiled modules are. Medians, and the ratio to Ecos pair by pair. Target:
   ``ftcf run --native`` within 1.5x of Ecos's whole process.
2. the stepping loop alone: Ecos's (the time its log gives for the 50 s) against the
   master's (``Master.loop_seconds``, in-process: the C loop, ``c/master_loop.c``, and
   the Python loop it falls back to). Target: the master's C loop faster than Ecos's.

Without Ecos, part 1 times the ftcf commands alone and part 2 the master's loops.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SCENARIO = "scenarios/ex2_case1.toml"


def _ecos() -> str | None:
    """The ecos executable of the installed ecospy, or None."""
    try:
        import ecospy  # noqa: F401  (loads its library: fails without libtbb12)
    except (ImportError, OSError):
        return None
    exe = Path(ecospy.__file__).parent / "binaries" / "ecos"
    if not exe.is_file():
        return None
    exe.chmod(exe.stat().st_mode | 0o111)
    return str(exe)


def _timed(argv: list[str], env: dict) -> tuple[float, str]:
    t0 = time.perf_counter()
    proc = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True, check=True)
    return time.perf_counter() - t0, proc.stdout + proc.stderr


def _ecos_loop_seconds(log: str) -> float:
    """The time Ecos's log gives for the whole simulated span ("simulated 50.000s in X s")."""
    found = re.findall(r"100% complete, simulated [\d.]+s in ([\d.]+)s", log)
    return float(found[-1]) if found else float("nan")


def _master_loop_seconds(loop: str) -> float:
    from ftcf_fmu.engines.cosim import loop_arguments, scenario_system
    from ftcf_fmu.engines.master import Master
    from ftcf_fmu.paths import fmu_dir
    from ftcf_fmu.scenario import load_scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = load_scenario(ROOT / SCENARIO)
    components, connections, record = scenario_system(sc, fmu_dir(), None, native=True)
    t0, h, steps = sc.experiment.grid(None, None)
    t_end = t0 + steps * h
    m = Master(
        components,
        connections,
        step=h,
        start_time=t0,
        record=record,
        loop=loop,
        **loop_arguments(sc, h, t_end),
    )
    m.run(t_end)
    return m.loop_seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=5)
    args = ap.parse_args()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    ftcf = [sys.executable, "-m", "ftcf_fmu"]
    ecos = _ecos()
    with tempfile.TemporaryDirectory() as tmp:
        out, ssp = Path(tmp) / "out", Path(tmp) / "ex2_case1.ssp"
        _timed([*ftcf, "run", SCENARIO, "--native", "--out", str(out)], env)  # builds, warms
        _timed([*ftcf, "export-ssp", SCENARIO, "--native", "--out", str(ssp.parent)], env)
        cmds = {
            "ftcf run --native --no-csv": [*ftcf, "run", SCENARIO, "--native", "--no-csv"]
            + ["--out", str(out)],
            "ftcf run --native": [*ftcf, "run", SCENARIO, "--native", "--out", str(out)],
        }
        if ecos is not None:
            cmds = {
                "ecos simulate --noCsv": [ecos, "simulate", "--path", str(ssp)]
                + ["--stopTime", "50", "--stepSize", "0.001", "--noCsv"],
                **cmds,
            }
        walls: dict[str, list[float]] = {k: [] for k in cmds}
        ecos_loop: list[float] = []
        for _ in range(args.pairs):
            for name, argv in cmds.items():
                wall, log = _timed(argv, env)
                walls[name].append(wall)
                if name.startswith("ecos"):
                    ecos_loop.append(_ecos_loop_seconds(log))
        shutil.rmtree(out, ignore_errors=True)
    print(f"scenario ex2_case1, 50 s, h = 0.001 s, three native FMUs; {args.pairs} pairs")
    from bench_native import calibration  # the benchmarks' one calibration line

    print(f"0. machine: one ctypes call {calibration():.3f} us (0.57 us when quiet)")
    print("1. whole processes (median wall):")
    ref = walls.get("ecos simulate --noCsv")
    for name, w in walls.items():
        line = f"   {name:30s} {statistics.median(w):6.3f} s"
        if ref is not None and not name.startswith("ecos"):
            ratio = statistics.median(a / b for a, b in zip(w, ref, strict=True))
            line += f"   {ratio:5.2f}x Ecos (median of the pairs' ratios; target <= 1.5)"
        print(line)
    if ecos is None:
        print("   (no Ecos here: pip install ecospy; apt-get install libtbb12)")
    print("2. the stepping loop alone (median):")
    c = statistics.median(_master_loop_seconds("c") for _ in range(args.pairs))
    py = statistics.median(_master_loop_seconds("python") for _ in range(min(args.pairs, 3)))
    if ecos_loop:
        print(f"   Ecos's loop (its log)          {statistics.median(ecos_loop):6.3f} s")
    print(f"   the master's loop in C         {c:6.3f} s")
    print(f"   the master's loop in Python    {py:6.3f} s")
    if ecos_loop:
        e = statistics.median(ecos_loop)
        verdict = "met" if c < e else "missed"
        print(f"   C loop / Ecos's loop: {c / e:.2f} (target < 1: {verdict})")


if __name__ == "__main__":
    main()
