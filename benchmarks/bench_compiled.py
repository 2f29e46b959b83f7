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
   <= 1.5x ``run --native``; the small fair-tune <= 1.0x. Last, ``python -c "import
   scipy.optimize, scipy.stats"`` alone: the fair-tune's floor (it imports both, the
   optimiser and its Sobol start), against the same reference.
2. One 50 s sampled-engine run of ex2_case1 in-process: the compiled loop
   (``c/sampled_loop.c``) against the Python loop over the same compiled functions.
   Target: <= 50 ms.
3. The ME engine in-process at the default and two looser tolerances: its time and its
   largest state difference from the oracle's (the documented figures are held to
   the oracle's 1e-4).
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
    """The best of ``repeat`` whole-process times of ``python -m ftcf_fmu argv`` (of
    ``python argv[1:]`` where ``argv[0]`` is ``"python"``)."""
    cmd = argv[1:] if argv[0] == "python" else ["-m", "ftcf_fmu", *argv]
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, *cmd], check=True, cwd=ROOT, capture_output=True)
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
            # what the small fair-tune cannot go below: the imports of scipy's
            # differential_evolution and of the Sobol start it is given (scipy.stats)
            "import scipy.optimize, scipy.stats": [
                "python",
                "-c",
                "import scipy.optimize, scipy.stats",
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

    _looser_me(s, args.repeat)


def _looser_me(s, repeat: int) -> None:
    """3. What looser tolerances would buy the ME engine: its in-process time at each
    (the best of ``repeat``) and its largest state difference from the oracle's run at
    the default tolerances, which the ME engine at those tolerances equals bit for bit.
    The documented figures are held to 1e-4 (the oracle's stated accuracy)."""
    import numpy as np

    from ftcf_fmu.engines.modelexchange import simulate_me
    from ftcf_fmu.engines.monolithic import simulate_monolithic

    ref = np.asarray(simulate_monolithic(s).x)
    print("3. the ME engine in-process at looser tolerances (filter_atol 1e-4 as always):")
    for rtol, atol in ((3e-8, 3e-10), (1e-7, 1e-9), (1e-6, 1e-8)):
        best, x = float("inf"), None
        for _ in range(repeat):
            t0 = time.perf_counter()
            x = np.asarray(simulate_me(s, rtol=rtol, atol=atol).x)
            best = min(best, time.perf_counter() - t0)
        dx = float(np.max(np.abs(x - ref)))
        print(f"   rtol {rtol:g}, atol {atol:g}: {best:5.2f} s, max |x - oracle's x| {dx:.2e}")


if __name__ == "__main__":
    main()
