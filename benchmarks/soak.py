"""Soak: a million communication steps on the master, and instantiate/free cycles of every
FMU, with the growth of RSS and of the Python object count.

    python benchmarks/soak.py [--repeats 20] [--cycles 10000] [--native] [--engines ...]
                              [--json FILE]

1. Example 2 case 1 (50 s, h = 1 ms: 50,000 steps) run ``--repeats`` times in one process
   on the fmpy master (20 repeats: 1,000,000 steps), the pythonfmu FMUs (``--native``:
   the native ones). After each run: RSS (``/proc/self/status``) and ``len(gc.get_objects())``.
   Target: flat after the warm-up, the slope of RSS over runs 2..N under 10 kB a run
   (``growth``); the sampled engine and the batch likewise (``--engines``).
2. ``--cycles`` fmi2Instantiate/fmi2FreeInstance cycles of each FMU the project builds
   (fmpy ``FMU2Slave``, one extraction), the same two figures after a warm-up of 100.

The FMUs are built into build/fmus/ when missing (``ftcf build``).
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ftcf_fmu.engines.cosim import simulate_cosim  # noqa: E402
from ftcf_fmu.errors import ConditionWarning  # noqa: E402
from ftcf_fmu.fmu.build import ensure_fmus  # noqa: E402
from ftcf_fmu.scenario import load_scenario  # noqa: E402


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def soak_master(repeats: int, native: bool) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        sc = load_scenario(ROOT / "scenarios" / "ex2_case1.toml")
    fmus = ensure_fmus((2,))
    rows = []
    t0 = time.perf_counter()
    for k in range(repeats):
        tr = simulate_cosim(sc, fmus=fmus, native=native, progress=False, log=lambda m: None)
        assert tr.time.size == 50001 and tr.time[-1] == 50.0
        del tr
        gc.collect()
        rows.append((rss_mb(), len(gc.get_objects())))
        print(
            f"  run {k + 1}: {50000 * (k + 1):,} steps, RSS {rows[-1][0]:.1f} MB, "
            f"{rows[-1][1]:,} objects",
            flush=True,
        )
    wall = time.perf_counter() - t0
    return {"steps": 50000 * repeats, "wall_s": round(wall, 1)} | growth(rows)


def growth(rows: list[tuple[float, int]]) -> dict:
    """What RSS and the object count do after the warm-up (runs 1 and 2): the slope of a
    least-squares line over runs 2..N (kB a run), the largest rise between two runs
    from run 2 on, and the growth from run 2 to the last. Not last minus first: the
    first run's RSS holds its own peak, which hid a rise of 0.83 MB a run."""
    import numpy as np

    rss, objs = [r[0] for r in rows], [r[1] for r in rows]
    after = rss[1:] if len(rss) > 2 else rss
    slope = float(np.polyfit(np.arange(len(after)), after, 1)[0]) if len(after) > 1 else 0.0
    rises = [b - a for a, b in zip(after, after[1:], strict=False)] or [0.0]
    return {
        "rss_after_run_2_mb": round(after[0], 2),
        "rss_slope_after_run_2_kb_per_run": round(slope * 1024, 1),
        "rss_largest_rise_between_runs_after_run_2_mb": round(max(rises), 3),
        "rss_growth_run_2_to_last_mb": round(after[-1] - after[0], 3),
        "objects_growth_run_2_to_last": objs[-1] - objs[min(1, len(objs) - 1)],
    }


def soak_in_process(repeats: int, engine: str) -> dict:
    """``repeats`` runs of ex2_case1 on the sampled engine, or as the batch of 16
    initial states (``engine = "batch"``), in this process: the same figures."""
    import numpy as np

    from ftcf_fmu import simulate_batch, simulate_sampled

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        sc = load_scenario(ROOT / "scenarios" / "ex2_case1.toml")
    x0s = np.array(sc.x0) + np.linspace(0, 0.1, 16)[:, None]
    rows = []
    t0 = time.perf_counter()
    for _ in range(repeats):
        if engine == "batch":
            r = simulate_batch(sc, x0s)
        else:
            r = simulate_sampled(sc)
        del r
        gc.collect()
        rows.append((rss_mb(), len(gc.get_objects())))
    return {"runs": repeats, "wall_s": round(time.perf_counter() - t0, 1)} | growth(rows)


def soak_cycles(path: Path, cycles: int) -> dict:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path))
    unzip = extract(str(path))

    def one():
        fmu = FMU2Slave(
            guid=md.guid,
            unzipDirectory=unzip,
            instanceName="soak",
            modelIdentifier=md.coSimulation.modelIdentifier,
        )
        fmu.instantiate()
        fmu.freeInstance()

    for _ in range(100):
        one()
    gc.collect()
    r0, g0, t0 = rss_mb(), len(gc.get_objects()), time.perf_counter()
    for _ in range(cycles):
        one()
    gc.collect()
    wall = time.perf_counter() - t0
    return {
        "cycles": cycles,
        "wall_s": round(wall, 1),
        "rss_growth_mb": round(rss_mb() - r0, 2),
        "objects_growth": len(gc.get_objects()) - g0,
    }


def soak_sweep(runs: int, workers: int) -> dict:
    """A sweep of ``runs`` runs (ex2_case1 on the sampled engine, 30 s, random x1(0) and
    disturbance) on a local Dask cluster of ``workers`` processes, twice: each worker's
    RSS after the first sweep and after the second (its runs doubled), in MB."""
    import os
    import tempfile

    from dask.distributed import Client, LocalCluster

    from ftcf_fmu.studies.sweep import load_sweep, run_sweep

    text = (ROOT / "scenarios" / "sweeps" / "ex2_disturbance_random.toml").read_text()
    text = text.replace("samples = 40", f"samples = {runs}")
    text = text.replace(
        'scenario = "../ex2_case1.toml"', f'scenario = "{ROOT}/scenarios/ex2_case1.toml"'
    )
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "soak_sweep.toml"
        path.write_text(text)
        sw = load_sweep(path)
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, dashboard_address=None, silence_logs=40
        )
        client = Client(cluster)
        try:

            def rss() -> float:
                for line in Path(f"/proc/{os.getpid()}/status").read_text().splitlines():
                    if line.startswith("VmRSS:"):
                        return int(line.split()[1]) / 1024
                return float("nan")

            after = []
            t0 = time.perf_counter()
            for _ in range(2):
                rows, _ = run_sweep(sw, scheduler=cluster.scheduler_address, progress=False)
                assert all(r["status"] == "ok" for r in rows)
                client.run(gc.collect)
                after.append(sorted(client.run(rss).values()))
            wall = time.perf_counter() - t0
        finally:
            client.close()
            cluster.close()
    return {
        "runs_per_sweep": runs,
        "workers": workers,
        "wall_s": round(wall, 1),
        "worker_rss_after_first_mb": [round(v, 1) for v in after[0]],
        "worker_rss_after_second_mb": [round(v, 1) for v in after[1]],
        "largest_worker_growth_mb": round(max(b - a for a, b in zip(*after, strict=True)), 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20, help="runs of ex2_case1 (default 20)")
    ap.add_argument("--cycles", type=int, default=10000, help="instantiate/free cycles per FMU")
    ap.add_argument("--native", action="store_true", help="the master soak with native FMUs")
    ap.add_argument(
        "--engines",
        nargs="*",
        default=["sampled", "batch"],
        choices=["sampled", "batch"],
        help="the in-process engines soaked after the master (default: both)",
    )
    ap.add_argument(
        "--sweep-runs",
        type=int,
        default=0,
        help="also two sweeps of this many runs on a local Dask cluster (one worker per "
        "core): each worker's RSS after each (0: none)",
    )
    ap.add_argument("--json", type=Path, help="also write the figures to this file")
    args = ap.parse_args()
    out = {}
    if args.repeats:
        kind = "native" if args.native else "pythonfmu"
        print(f"master, ex2_case1 x {args.repeats} ({kind} FMUs):")
        out[f"master_{kind}"] = soak_master(args.repeats, args.native)
        print("  ", out[f"master_{kind}"])
        for engine in args.engines:
            print(f"{engine} engine, ex2_case1 x {args.repeats}:", flush=True)
            out[engine] = soak_in_process(args.repeats, engine)
            print("  ", out[engine])
    if args.sweep_runs:
        import os

        print(f"sweep, {args.sweep_runs} runs x 2 on a local Dask cluster:", flush=True)
        out["sweep"] = soak_sweep(args.sweep_runs, os.cpu_count() or 1)
        print("  ", out["sweep"])
    if args.cycles:
        fmus = ensure_fmus((2, 3))
        for path in sorted(fmus.glob("*.fmu")):
            out[path.stem] = soak_cycles(path, args.cycles)
            print(f"{path.stem}: {out[path.stem]}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
