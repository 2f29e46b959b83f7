"""The engines at compiled speed, as ratios measured in one run.

    python benchmarks/bench_compiled.py [--repeat 3]

1. Whole commands on ex2_case1 (50 s, h = 1 ms; start-up and CSV included), in
   ``--repeat`` rounds of every command in turn: each one's best time, and the median of
   its time over ``run --native``'s in the same round. The commands: ``ftcf run
   --native`` (the reference), ``ftcf run --engine monolithic`` (CVODE in C over the
   generated loop), ``--engine monolithic --method RK45`` (solve_ivp, the cross-check),
   ``--engine me`` (CVODE in C, ``c/me_driver.c``), ``--engine me --method RK45``
   (solve_ivp calling the FMUs, the cross-check), and a small ``ftcf fair-tune`` (the
   paper's law, ``--maxiter 1 --popsize 2 --stop-time 10``). Targets: monolithic and me
   <= 1.5x ``run --native``; the small fair-tune <= 1.0x.
2. One 50 s sampled-engine run of ex2_case1 in-process: the compiled loop
   (``c/sampled_loop.c``) against the Python loop over the same compiled functions.
   Target: <= 50 ms.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _command(argv: list[str], repeat: int = 1) -> float:
    """The best of ``repeat`` whole-process times of ``python -m ftcf_fmu argv``."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "ftcf_fmu", *argv], check=True, cwd=ROOT, capture_output=True
        )
        best = min(best, time.perf_counter() - t0)
    return best


def _paired(cmds: dict[str, list[str]], repeat: int) -> tuple[dict, dict]:
    """Every command once a round, ``repeat`` rounds: each command's best time, and the
    median over the rounds of its time over the first command's in the same round (a
    ratio the machine's drift between rounds does not move)."""
    rounds = [{k: _command(v) for k, v in cmds.items()} for _ in range(repeat)]
    ref = next(iter(cmds))
    best = {k: min(r[k] for r in rounds) for k in cmds}
    ratio = {k: statistics.median(r[k] / r[ref] for r in rounds) for k in cmds}
    return best, ratio


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    sc = "scenarios/ex2_case1.toml"
    with tempfile.TemporaryDirectory() as out:
        _command(["run", sc, "--native", "--out", out], 1)  # builds what is missing
        _command(["run", sc, "--engine", "monolithic", "--out", out], 1)  # the loop's compile
        cmds = {
            "run --native": ["run", sc, "--native", "--out", out],
            "run --engine monolithic (cvode)": ["run", sc, "--engine", "monolithic", "--out", out],
            "run --engine monolithic --method RK45": [
                "run",
                sc,
                "--engine",
                "monolithic",
                "--method",
                "RK45",
                "--out",
                out,
            ],
            "run --engine me (cvode)": ["run", sc, "--engine", "me", "--out", out],
            "run --engine me --method RK45": [
                "run",
                sc,
                "--engine",
                "me",
                "--method",
                "RK45",
                "--out",
                out,
            ],
            "fair-tune (law, 1 x 2, 10 s)": [
                "fair-tune",
                sc,
                "--controllers",
                "paper",
                "--maxiter",
                "1",
                "--popsize",
                "2",
                "--stop-time",
                "10",
                "--out",
                out,
            ],
        }
        times, ratios = _paired(cmds, args.repeat)
    print(
        f"1. whole commands on ex2_case1, {args.repeat} rounds of all in turn: the best time, "
        "and the median of the rounds' ratios to run --native"
    )
    for k, v in times.items():
        print(f"   {k:40s} {v:6.2f} s  {ratios[k]:5.2f}x run --native")

    from ftcf_fmu.engines.sampled import simulate_sampled
    from ftcf_fmu.errors import ConditionWarning
    from ftcf_fmu.scenario import load_scenario

    warnings.simplefilter("ignore", ConditionWarning)
    s = load_scenario(ROOT / sc)
    simulate_sampled(s, stop_time=0.01)
    best = {}
    for compiled in (True, False):
        best[compiled] = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            simulate_sampled(s, compiled=compiled)
            best[compiled] = min(best[compiled], time.perf_counter() - t0)
    print("2. one 50 s sampled-engine run of ex2_case1 in-process:")
    print(
        f"   compiled loop {best[True] * 1e3:6.1f} ms; Python loop {best[False] * 1e3:6.1f} ms "
        f"({best[False] / best[True]:.0f}x)"
    )


if __name__ == "__main__":
    main()
