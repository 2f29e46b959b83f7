"""Wall time of Example 2 case 1 (50 s, h = 1 ms) through the co-simulation master,
against the same models stepped in-process with the same fixed step and integrators
and no FMI, and the per-step cost split between FMI calls and model math.

    python benchmarks/bench_cosim.py [--stop 50] [--repeat 3]

Targets on the 2-core machine: the co-simulation at least 20 times faster than real
time, and at most 1.5 times the in-process time. The script prints both ratios and
whether each target is met. Both sides run the law and the plant step as the compiled
C where it can be had (``ftcf_fmu.compiled.cache``), as the pythonfmu FMUs do.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ftcf_fmu.compiled.cache import fast_law, fast_plant  # noqa: E402
from ftcf_fmu.core.law import Law, hold_step  # noqa: E402
from ftcf_fmu.engines.cosim import simulate_cosim  # noqa: E402
from ftcf_fmu.errors import ConditionWarning  # noqa: E402
from ftcf_fmu.fmu.build import ensure_fmus  # noqa: E402
from ftcf_fmu.scenario import load_scenario  # noqa: E402


def in_process(sc, stop: float) -> tuple[float, np.ndarray]:
    """The same loop without FMI: Euler for the controller (one law evaluation per step,
    reused for the output), one RK4 step of the plant with u held, the reference."""
    # The same models as the FMUs run: the compiled law and plant step where they can
    # be had (ftcf_fmu.compiled.cache), else numpy.
    law = fast_law(sc.controller) or Law(sc.controller)
    plant = sc.make_plant()
    plant = fast_plant(plant) or plant
    ref = sc.reference
    h = sc.experiment.step
    steps = int(round(stop / h))
    x = np.array(sc.x0, dtype=float)
    s = None
    x1 = np.empty(steps + 1)
    d0 = np.zeros(sc.n)
    t_start = time.perf_counter()
    for k in range(steps + 1):
        t = k * h
        xd, xdd = ref.scalar(t)
        if s is None:
            s = law.initial_state(x, xd, xdd)
        u, ds, _ = law.rhs(s, x, xd, xdd)
        x1[k] = x[0]
        if k == steps:
            break
        s = hold_step(law, s, x, xd, xdd, h, 1, "euler", ds)
        x = plant.hold_step(t, x, u, h, 1, d0)
    return time.perf_counter() - t_start, x1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=50.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    warnings.simplefilter("ignore", ConditionWarning)
    sc = load_scenario(ROOT / "scenarios" / "ex2_case1.toml")
    fmus = ensure_fmus((2,))
    steps = int(round(args.stop / sc.experiment.step))

    cos, inp = [], []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        tr = simulate_cosim(sc, stop_time=args.stop, fmus=fmus, progress=False)
        cos.append(time.perf_counter() - t0)
        w, x1 = in_process(sc, args.stop)
        inp.append(w)
    diff = np.max(np.abs(tr.x[:, 0] - x1))
    c, i = min(cos), min(inp)
    print(f"scenario ex2_case1, {args.stop:g} s, h = {sc.experiment.step:g} s, {steps} steps")
    print(f"co-simulation (fmpy master, 3 FMUs): {c:.2f} s wall (best of {args.repeat})")
    print(f"in-process, same models, no FMI:     {i:.2f} s wall (best of {args.repeat})")
    print(f"max |x1 cosim - x1 in-process| = {diff:.1e} (the same computation)")
    rt = args.stop / c
    print(
        f"real-time factor of the co-simulation: {rt:.1f}x (target >= 20x: "
        f"{'met' if rt >= 20 else 'missed'})"
    )
    ratio = c / i
    print(
        f"co-simulation / in-process: {ratio:.2f} (target <= 1.5: "
        f"{'met' if ratio <= 1.5 else 'missed'})"
    )

    # Per-step cost split: profile a shorter co-simulation.
    prof = cProfile.Profile()
    short = min(args.stop, 5.0)
    prof.enable()
    simulate_cosim(sc, stop_time=short, fmus=fmus, progress=False)
    prof.disable()
    st = pstats.Stats(prof)
    n = int(round(short / sc.experiment.step))
    total = sum(v[3] for k, v in st.stats.items() if k[2] == "run" and "master" in k[0])
    model = 0.0
    for (fname, _, func), v in st.stats.items():
        if func == "rhs" and ("law.py" in fname or "plants" in fname):
            model += v[2]  # tottime of the law and the plant models
        elif fname.endswith("compiled.py") and func in ("rhs", "hold_step", "initial_state"):
            model += v[2]  # the same, as the compiled C through ctypes
        elif fname.endswith(("fuzzy.py", "blocks.py")):
            model += v[2]
    fmi = total - model
    print(
        f"per step ({n} steps profiled): total {1e6 * total / n:.0f} us, model math "
        f"{1e6 * model / n:.0f} us, FMI calls, wrappers and master {1e6 * fmi / n:.0f} us "
        "(under cProfile, which inflates small calls)"
    )


if __name__ == "__main__":
    main()
