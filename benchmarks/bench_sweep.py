"""Speed-up of a 200-run co-simulated sweep from 1 to 2 Dask workers.

    python benchmarks/bench_sweep.py [--sweep scenarios/sweeps/ex2_x0_grid.toml]

Runs the sweep (200 co-simulations of 5 s each: the FMUs on the fmpy master, one
run per Dask task) on a LocalCluster with 1 and then 2 single-threaded worker
processes, checks that both give the same table, and prints the wall times, the
speed-up and the parallel efficiency. Writes the 2-worker table and figures to
out/sweep/<name>/.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ftcf_fmu.studies.sweep import figures, load_sweep, run_sweep, write_results  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", default=str(ROOT / "scenarios" / "sweeps" / "ex2_x0_grid.toml"))
    args = ap.parse_args()
    sw = load_sweep(args.sweep)
    print(f"machine: {os.cpu_count()} cores; sweep {sw.name}: engine {sw.engine}")
    walls, tables = {}, {}
    for workers in (1, 2):
        rows, wall = run_sweep(sw, workers=workers, progress=False)
        bad = [r for r in rows if r["status"] != "ok"]
        walls[workers], tables[workers] = wall, rows
        print(
            f"{workers} worker(s): {len(rows)} runs ({len(bad)} failed) in {wall:.1f} s "
            f"({wall / len(rows):.2f} s per run)"
        )
    same = all(
        a["iae"] == b["iae"] or (math.isnan(a["iae"]) and math.isnan(b["iae"]))
        for a, b in zip(tables[1], tables[2], strict=True)
        if a["status"] == "ok"
    )
    s = walls[1] / walls[2]
    print(f"speed-up 1 -> 2 workers: {s:.2f}x (efficiency {s / 2:.0%}); same table: {same}")
    out = ROOT / "out" / "sweep" / sw.name
    out.mkdir(parents=True, exist_ok=True)
    write_results(tables[2], out / "results.csv")
    figures(tables[2], sw, out)
    print(f"wrote {out / 'results.csv'}")


if __name__ == "__main__":
    main()
