"""A Model Exchange plant FMU against the same plant from equations, side by side.

    python benchmarks/bench_me_plant.py [--repeat 3] [--fair-tune]

The plant is the DC motor of docs/own-plant.md: ``scenarios/dc_motor_casadi.toml`` (a
CasADi FMI 3.0 Model Exchange FMU, built here into a temporary folder by
``examples/casadi_dc_motor.py``) and ``scenarios/dc_motor_equations.toml`` (the same motor
from equations). The ME plant is integrated between communication points in C
(``ftcf_fmu/engines/c/me_stepper.c``), by RK4 or CVODE.

1. One 20 s run (h = 1 ms) in the sampled engine, in-process, best of ``--repeat``: the
   ME plant with RK4 and with CVODE, and the equations' plant. Targets: RK4 <= 0.3 s,
   CVODE <= 1 s.
2. ``ftcf run SCENARIO`` (the co-simulation master, whole process, CSV written), best of
   ``--repeat``, the ME plant's over the equations'. Target: <= 1.5x.
3. With ``--fair-tune``: ``ftcf fair-tune SCENARIO --controllers paper`` (its defaults:
   1,984 runs of 20 s), whole process, once each: the ME plant with CVODE (the
   scenario's integrator) and with RK4, and the equations. Target: <= 3x the equations'.
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _scenarios(tmp: Path) -> dict[str, Path]:
    """The ME motor's scenario (its FMU built into ``tmp``), with RK4 too, and the
    equations'."""
    subprocess.run(
        [sys.executable, str(ROOT / "examples" / "casadi_dc_motor.py"), "--dest", str(tmp)],
        check=True,
        capture_output=True,
    )
    text = (ROOT / "scenarios" / "dc_motor_casadi.toml").read_text()
    old = '"../build/examples/CasadiDcMotor.fmu"'
    if old not in text:
        raise SystemExit(f"bench_me_plant: {old} is no longer in dc_motor_casadi.toml")
    text = text.replace(old, f'"{tmp / "CasadiDcMotor.fmu"}"')
    cvode, rk4 = tmp / "me_cvode.toml", tmp / "me_rk4.toml"
    cvode.write_text(text)
    rk4.write_text(
        text.replace("[reference]", '[plant.integrator]\nmethod = "rk4"\n\n[reference]', 1)
    )
    return {
        "ME, CVODE": cvode,
        "ME, RK4": rk4,
        "equations": ROOT / "scenarios" / "dc_motor_equations.toml",
    }


def _sampled(files: dict[str, Path], repeat: int) -> dict[str, float]:
    from ftcf_fmu.engines.sampled import simulate_sampled
    from ftcf_fmu.errors import ConditionWarning
    from ftcf_fmu.scenario import load_scenario

    best = {}
    for label, f in files.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConditionWarning)
            sc = load_scenario(f)
        sc = dataclasses.replace(sc, experiment=dataclasses.replace(sc.experiment, stop_time=20.0))
        simulate_sampled(sc)  # the libraries built and loaded once
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            tr = simulate_sampled(sc)
            times.append(time.perf_counter() - t0)
        best[label] = min(times)
        print(f"  {label:10s} {best[label]:.3f} s  ({tr.method})", flush=True)
    return best


def _command(argv: list[str], cwd: Path, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "ftcf_fmu", *argv], check=True, capture_output=True, cwd=cwd
        )
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--fair-tune", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_me_") as tmp:
        tmp = Path(tmp)
        files = _scenarios(tmp)
        print(
            f"1. one 20 s run in the sampled engine (in-process, best of {args.repeat}):",
            flush=True,
        )
        s = _sampled(files, args.repeat)
        print(
            f"   RK4 {s['ME, RK4']:.3f} s (target 0.3), CVODE {s['ME, CVODE']:.3f} s "
            f"(target 1), the equations {s['equations']:.3f} s",
            flush=True,
        )
        print(f"2. ftcf run on the master (whole process, best of {args.repeat}):", flush=True)
        run = {}
        for label in ("ME, CVODE", "equations"):
            out = tmp / ("run_" + label.replace(", ", "_").replace(" ", "_"))
            run[label] = _command(["run", str(files[label]), "--out", str(out)], tmp, args.repeat)
            print(f"  {label:10s} {run[label]:.2f} s", flush=True)
        print(
            f"   ME over equations: {run['ME, CVODE'] / run['equations']:.2f}x (target 1.5)",
            flush=True,
        )
        if not args.fair_tune:
            return
        print("3. ftcf fair-tune --controllers paper (whole process, once):", flush=True)
        tune = {}
        for label, f in files.items():
            out = tmp / ("tune_" + label.replace(", ", "_").replace(" ", "_"))
            argv = ["fair-tune", str(f), "--controllers", "paper", "--out", str(out)]
            tune[label] = _command(argv, tmp, 1)
            print(f"  {label:10s} {tune[label]:.1f} s", flush=True)
        for label in ("ME, CVODE", "ME, RK4"):
            print(
                f"   {label} over equations: {tune[label] / tune['equations']:.2f}x (target 3)",
                flush=True,
            )


if __name__ == "__main__":
    main()
