"""How long ``ftcf build`` takes, with and without the binaries it keeps.

    python benchmarks/bench_build.py [--order 3 4]

1. ``python build_fmus.py --out DIR --order ...`` as a whole process, twice, in fresh
   folders: first with an empty compiled cache (``FTCF_COMPILED_DIR`` a new folder: every
   native binary compiled, the platforms of an FMU at once), then with the cache the
   first run filled (the binaries copied from it, ``fmu/native/bincache.py``). The two
   folders' FMUs are compared byte for byte.
2. The check of the built FMUs: fmpy's ``validate_fmu`` against the build's
   (``fmu/validation.py``, the names matched by a regular expression first), the same
   lists required.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _build(out: Path, cache: Path, orders: list[str]) -> float:
    env = {**os.environ, "FTCF_COMPILED_DIR": str(cache)}
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "build_fmus.py", "--out", str(out), "--order", *orders],
        check=True,
        cwd=ROOT,
        env=env,
        capture_output=True,
    )
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--order", nargs="+", default=["3", "4"])
    args = ap.parse_args()
    from fmpy.validation import validate_fmu

    from ftcf_fmu.fmu.validation import validate

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cold = _build(tmp / "a", tmp / "cache", args.order)
        warm = _build(tmp / "b", tmp / "cache", args.order)
        fmus = sorted(p.relative_to(tmp / "a") for p in (tmp / "a").rglob("*.fmu"))
        same = all((tmp / "a" / p).read_bytes() == (tmp / "b" / p).read_bytes() for p in fmus)
        print(f"1. python build_fmus.py --order {' '.join(args.order)}: {len(fmus)} FMUs")
        print(f"   empty compiled cache  {cold:6.1f} s")
        print(f"   full compiled cache   {warm:6.1f} s   the same bytes: {same}")
        paths = [tmp / "a" / p for p in fmus]
        t0 = time.perf_counter()
        ours = [validate(p) for p in paths]
        t1 = time.perf_counter()
        theirs = [validate_fmu(str(p)) for p in paths]
        t2 = time.perf_counter()
    print(f"2. the check of the {len(paths)} FMUs:")
    print(f"   fmpy's validate_fmu   {t2 - t1:6.2f} s")
    print(f"   the build's check     {t1 - t0:6.2f} s   the same lists: {ours == theirs}")
    return 0 if same and ours == theirs else 1


if __name__ == "__main__":
    sys.exit(main())
