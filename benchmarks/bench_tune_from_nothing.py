"""From a scenario without gains to a controller that meets its claim, in one command.

    python benchmarks/bench_tune_from_nothing.py [NAME ...] [--maxiter 30] [--popsize 8]
                                                 [--output] [--fmus]

For each packaged scenario named (default: the paper's five cases and the worked examples
from equations; a NAME may also be a scenario file), a copy without its ``[controller]``
gains and ``[baselines]`` (the package's default gains, as a new user's first scenario
has them; a plant FMU's told ``state_gain`` and ``input_gain`` stay) is

1. run once as it is on the co-simulation master (``ftcf run``): does it meet its claim
   at the package's defaults (the paper's gains), before any search?
2. tuned: ``ftcf fair-tune COPY --controllers paper --write``, whole process, timed. It
   starts from the plant (ftcf_fmu/studies/start.py: gains from the plant's time scale,
   whose claim figure it says before the search: the second column), and ends by running
   the written gains on the master and saying the claim's figure.

``--output``: the law on the output only (``measurement = "output"``, docs/law.md §9),
whose differentiator's bandwidth and Lipschitz constant the search tunes too.
``--noise LEVEL``: white noise on y of LEVEL times the reference's amplitude (standard
deviation; ``[loop] noise_std``, docs/output-feedback.md's levels), in the tuning and the
runs alike.

``--fmus``: the DC motor as a user's plant FMU, in place of the names: the CasADi FMI 3.0
Model Exchange FMU (``scenarios/dc_motor_casadi.toml``, CVODE, and a copy with RK4), the
project's native plant FMU of ``dc_motor_equations`` brought as a user's FMU, and the
pythonfmu FMU of ``examples/dc_motor_fmu.py`` (built into the temporary folder; targets:
2 minutes, 10 for the pythonfmu plant).

It prints one row per scenario: the claim's figure at the start and after the tuning,
pass or fail, the budget the search kept to, and the tuning's wall time (target: at most
2 minutes for a plant from equations). The copies live in a temporary folder.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = [
    "ex1_case1",
    "ex1_case2",
    "ex2_case1",
    "ex2_case2",
    "ex2_case3",
    "third_order_diode",
    "dc_motor_equations",
    "flexible_joint_equations",
    "pendulum_equations",
]
_LAW_KEYS = (
    "l1",
    "l2",
    "l3",
    "r1",
    "varsigma",
    "epsilon",
    "c1",
    "c2",
    "gamma1",
    "gamma2",
    "eta",
    "alpha1",
    "alpha2",
    "p",
)


def with_noise(text: str, level: float) -> str:
    """The scenario's text with white noise on y of ``level`` times its reference's
    amplitude (a ``[loop]`` table of its own: the packaged scenarios have none)."""
    import tomllib

    data = tomllib.loads(text)
    if "loop" in data:
        raise SystemExit("bench_tune_from_nothing: --noise on a scenario with a [loop] table")
    amp = abs(float(data["reference"].get("amplitude", 0.5)))
    n = len(data["plant"].get("x0", [0.0, 0.0])) if "x0" in data["plant"] else 2
    std = [level * amp] + [0.0] * (n - 1)
    return text + f"\n[loop]\nnoise_std = {std}\n"


def without_gains(text: str, *, output: bool = False) -> str:
    """The scenario's text without its law gains (other controller keys kept) and without
    its ``[baselines.*]`` tables; ``output``: with ``measurement = "output"``."""
    if output:
        if "[controller]" not in text:
            text += "\n[controller]\n"
        text = text.replace("[controller]\n", '[controller]\nmeasurement = "output"\n', 1)
    out, table = [], ""
    for line in text.splitlines():
        head = re.match(r"^\s*\[([^\]]+)\]", line)
        if head:
            table = head.group(1).strip()
        if table.startswith("baselines"):
            continue
        key = re.match(r"^\s*([A-Za-z_0-9]+)\s*=", line)
        if table == "controller" and key and key.group(1) in _LAW_KEYS:
            continue
        out.append(line)
    return "\n".join(out) + "\n"


def _fmu_scenarios(d: Path) -> dict[str, Path]:
    """The DC motor's plant-FMU scenarios (``--fmus``), their FMUs built into ``d``."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_me_plant import _scenarios as me_scenarios
    from bench_tune_fmu import _native_scenario, _pythonfmu_scenario

    me = me_scenarios(d)
    return {
        "dc_motor_casadi (ME, CVODE)": me["ME, CVODE"],
        "dc_motor_casadi (ME, RK4)": me["ME, RK4"],
        "dc_motor_native (native CS)": _native_scenario(d),
        "dc_motor_fmu (pythonfmu CS)": _pythonfmu_scenario(d),
    }


def _source(name: str) -> Path:
    """A packaged scenario's file, or a scenario file given as a path."""
    path = Path(name)
    return (
        path if path.suffix == ".toml" and path.is_file() else ROOT / "scenarios" / f"{name}.toml"
    )


def _claim(text: str) -> tuple[str, str]:
    m = re.search(r"max \|x1 - xd\| for t >= [^=]+= (\S+) \(band [^:]+: (\w+)\)", text)
    return (m.group(1), m.group(2)) if m else ("-", "not judged")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", default=DEFAULT)
    ap.add_argument("--maxiter", type=int, default=30)
    ap.add_argument("--popsize", type=int, default=8)
    ap.add_argument("--output", action="store_true", help="the law on the output only")
    ap.add_argument("--fmus", action="store_true", help="the DC motor as plant FMUs")
    ap.add_argument("--noise", type=float, default=0.0, help="noise on y, times the amplitude")
    args = ap.parse_args()
    ftcf = [sys.executable, "-m", "ftcf_fmu"]
    print(
        "| scenario | package defaults: claim figure | start from the plant: claim figure "
        "| tuned: claim figure | budget | fair-tune wall |"
    )
    print("|---|---|---|---|---|---:|")
    with tempfile.TemporaryDirectory() as d:
        sources = (
            _fmu_scenarios(Path(d)) if args.fmus else {name: _source(name) for name in args.names}
        )
        for k, (name, src) in enumerate(sources.items()):
            copy = Path(d) / f"scenario_{k}.toml"
            text = without_gains(src.read_text(), output=args.output)
            copy.write_text(with_noise(text, args.noise) if args.noise else text)
            run = subprocess.run(
                [*ftcf, "run", str(copy), "--no-csv", "--out", str(Path(d) / f"run_{k}")],
                capture_output=True,
                text=True,
            )
            start = _claim(run.stdout + run.stderr)
            if start[1] == "not judged":  # say why: the command's last line
                print(
                    f"  (start of {name}: {(run.stderr or run.stdout).strip().splitlines()[-1:]})"
                )
            t0 = time.perf_counter()
            tune = subprocess.run(
                [
                    *ftcf,
                    "fair-tune",
                    str(copy),
                    "--controllers",
                    "paper",
                    "--write",
                    "--maxiter",
                    str(args.maxiter),
                    "--popsize",
                    str(args.popsize),
                    "--out",
                    str(Path(d) / f"ft_{k}"),
                ],
                capture_output=True,
                text=True,
            )
            wall = time.perf_counter() - t0
            tuned = _claim(tune.stderr)
            if tuned[1] == "not judged":
                print(f"  (tuning of {name}: {tune.stderr.strip().splitlines()[-1:]})")
            budget = re.search(r"budget on \S+: (.+?) \(peak", tune.stderr)
            plant = re.search(
                r"the starting point on \S+: claim figure (\S+) \((\w+),", tune.stderr
            )
            plant = (
                f"{plant.group(1)} ({plant.group(2)})" if plant else "- (no start from the plant)"
            )
            why = re.search(r"why: (.+)", tune.stderr)
            print(
                f"| {name} | {start[0]} ({start[1]}) | {plant} | {tuned[0]} ({tuned[1]}) | "
                f"{budget.group(1) if budget else '?'} | {wall:.0f} s |"
                + (f" why: {why.group(1)}" if why else ""),
                flush=True,
            )


if __name__ == "__main__":
    main()
