"""fair-tune on a user's plant FMU: the whole command, wall time.

    python benchmarks/bench_tune_fmu.py [--kind pythonfmu|native|both] [--maxiter 30]
                                        [--popsize 8] [--workers N]

The plant is the third-order DC motor of docs/own-plant.md: ``kind = pythonfmu`` is the
FMU a user writes with plain pythonfmu (``examples/dc_motor_fmu.py``, built here into a
temporary folder), ``kind = native`` the same motor as the project's native FMU of
``scenarios/dc_motor_equations.toml`` (generated C, brought as a user's FMU: its
outputs ``x[1..3]``, input ``u``). Each is tuned by ``ftcf fair-tune SCENARIO
--controllers paper`` with the defaults (30 generations, population 8 per gain: 7 gains,
56 runs of 20 s a generation) on every core (``--workers``, default all), from a copy of
the scenario in a temporary folder. Targets (issue "The user's plant as their tool
exports it"): the pythonfmu plant <= 10 min, the native plant <= 2 min on the 2-core
development machine. Prints one line per kind: wall time, runs, the tuned cost.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _pythonfmu_scenario(tmp: Path) -> Path:
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pythonfmu",
            "build",
            "-f",
            str(ROOT / "examples" / "dc_motor_fmu.py"),
            "--dest",
            str(tmp),
        ],
        check=True,
        capture_output=True,
    )
    text = (ROOT / "scenarios" / "dc_motor_fmu.toml").read_text()
    f = tmp / "dc_motor_fmu.toml"
    f.write_text(text.replace('"../build/examples/DcMotor.fmu"', f'"{tmp / "DcMotor.fmu"}"'))
    return f


def _native_scenario(tmp: Path) -> Path:
    import warnings

    from ftcf_fmu.errors import ConditionWarning
    from ftcf_fmu.fmu.build import ensure_plant_fmus, equation_plant_model_identifier
    from ftcf_fmu.fmu.native.build import native_identifier
    from ftcf_fmu.scenario import load_scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        sc = load_scenario(ROOT / "scenarios" / "dc_motor_equations.toml")
    ensure_plant_fmus(sc, tmp)
    fmu = tmp / (native_identifier(equation_plant_model_identifier(sc.plant_class)) + ".fmu")
    text = (ROOT / "scenarios" / "dc_motor_fmu.toml").read_text()
    text = text.replace('"../build/examples/DcMotor.fmu"', f'"{fmu}"')
    for a, b in (
        ('x = ["angle", "speed", "current"]', 'x = ["x[1]", "x[2]", "x[3]"]'),
        ('u = "V"', 'u = "u"'),
        ('x0 = ["angle0", "speed0", "current0"]', 'x0 = ["x0[1]", "x0[2]", "x0[3]"]'),
        # the equations' states are angle, speed and speed's rate, not the current: their
        # gains, as the equations give them (the worked FMU's are for its current)
        ("state_gain = [1.0, 2.0]", f"state_gain = {[float(g) for g in sc.controller.state_gain]}"),
        ("input_gain = 10.0", f"input_gain = {float(sc.controller.input_gain)!r}"),
    ):
        if a not in text:  # the worked example's variables changed: say so, not a KeyError
            raise SystemExit(f"bench_tune_fmu: {a!r} is no longer in dc_motor_fmu.toml")
        text = text.replace(a, b)
    f = tmp / "dc_motor_native.toml"
    f.write_text(text.replace('name = "dc_motor_fmu"', 'name = "dc_motor_native"'))
    return f


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kind", choices=("pythonfmu", "native", "both"), default="both")
    ap.add_argument("--maxiter", type=int, default=30)
    ap.add_argument("--popsize", type=int, default=8)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    kinds = ("pythonfmu", "native") if args.kind == "both" else (args.kind,)
    for kind in kinds:
        with tempfile.TemporaryDirectory(prefix="bench_tune_") as tmp:
            tmp = Path(tmp)
            f = _pythonfmu_scenario(tmp) if kind == "pythonfmu" else _native_scenario(tmp)
            argv = [
                sys.executable,
                "-m",
                "ftcf_fmu",
                "fair-tune",
                str(f),
                "--controllers",
                "paper",
                "--maxiter",
                str(args.maxiter),
                "--popsize",
                str(args.popsize),
                "--workers",
                str(args.workers),
                "--out",
                str(tmp / "out"),
            ]
            t0 = time.perf_counter()
            subprocess.run(argv, check=True, capture_output=True, cwd=tmp)
            wall = time.perf_counter() - t0
            r = json.loads((tmp / "out" / "fair_tuning.json").read_text())["paper"]
            print(
                f"{kind} plant FMU: fair-tune paper, {args.maxiter} generations, population "
                f"{args.popsize} per gain, --workers {args.workers}: {wall / 60:.1f} min "
                f"({r['evaluations']} runs, tuned cost {r['cost']:.4g})",
                flush=True,
            )


if __name__ == "__main__":
    main()
