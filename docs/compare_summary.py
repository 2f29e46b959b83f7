"""One table over the paper's five cases from the CSV files `ftcf compare` wrote.

    for c in ex1_case1 ex1_case2 ex2_case1 ex2_case2 ex2_case3; do
        ftcf compare scenarios/$c.toml --engine sampled --out out/compare_sampled
    done
    python docs/compare_summary.py out/compare_sampled

Prints, per case and controller, the IAE and the max |x1 - xd| in the final window.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

CASES = ("ex1_case1", "ex1_case2", "ex2_case1", "ex2_case2", "ex2_case3")


def main(folder: str) -> int:
    d = Path(folder)
    tables = {}
    for case in CASES:
        p = d / f"{case}_compare.csv"
        if not p.is_file():
            print(f"error: {p} is missing: run `ftcf compare scenarios/{case}.toml ...` first")
            return 2
        with open(p, newline="") as fh:
            tables[case] = {r["controller"]: r for r in csv.DictReader(fh)}
    names = list(tables[CASES[0]])
    for metric, title in (("iae", "IAE"), ("max_abs_error_final_window", "max |e|, t >= 25 s")):
        print(f"\n{title}\n")
        print("| controller | " + " | ".join(CASES) + " |")
        print("|---|" + "---:|" * len(CASES))
        for n in names:
            cells = [f"{float(tables[c][n][metric]):.3g}" for c in CASES]
            print(f"| {n} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "out/compare_sampled"))
