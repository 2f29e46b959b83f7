"""The native FMUs on each platform they carry: the size of each FMU with the Linux
x86-64 binary only and with every platform's, and the cost of one communication step
of the closed loop (controller, plant and reference, FMI 2.0 co-simulation; FMI 3.0 on
ARM, which FMI 2.0 has no platform name for) in the portable C host of
tests/c_host/loop_host.c: natively, under wine (Windows x86-64, the same processor: near
native) and under qemu-aarch64 (ARM, emulated instruction by instruction: not the speed
of an ARM machine).

    python benchmarks/bench_platforms.py [--steps 50000]

The step cost is the loop's own wall time (the host's clock: clock_gettime, or
QueryPerformanceCounter under Windows) over STEPS steps, best of 3: the process start
(wine's is about a second) is not counted.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_platforms import HOST_C, RUNNERS, _setup  # noqa: E402

from ftcf_fmu.fmu.build import build_all  # noqa: E402
from ftcf_fmu.fmu.native.build import PLATFORMS, _fmi_headers, buildable_platforms  # noqa: E402


def main() -> None:
    import shutil
    import subprocess

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=50_000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        host_only = {
            p.name: p
            for p in build_all(tmp / "host", (2,), platforms=["x86_64-linux"], log=lambda s: None)
        }
        every = {p.stem: p for p in build_all(tmp / "all", (2,), log=lambda s: None)}
        print("| FMU | x86-64 Linux only (bytes) | every platform (bytes) | binaries |")
        print("|---|---:|---:|---|")
        for name, p in every.items():
            if "Native" not in name:
                continue
            with zipfile.ZipFile(p) as zf:
                folders = sorted(
                    {n.split("/")[1] for n in zf.namelist() if n.startswith("binaries/")}
                )
            print(
                f"| {p.name} | {host_only[p.name].stat().st_size:,} | {p.stat().st_size:,} | "
                f"{', '.join(folders)} |"
            )
        print()
        print(f"| platform | runner | FMI | one step of the 3-FMU loop ({args.steps:,} steps) |")
        print("|---|---|---|---:|")
        for name in buildable_platforms():
            p = PLATFORMS[name]
            runner, package = RUNNERS[name]
            if runner and shutil.which(runner[0]) is None:
                print(f"| {name} | (no {runner[0]}: apt-get install {package}) | | |")
                continue
            cc = shutil.which(p.compilers[0]) if p.compilers else (shutil.which("cc") or "gcc")
            exe = tmp / f"host-{name}{'.exe' if p.extension == '.dll' else ''}"
            extra = ["-static"] if p.extension == ".dll" else ["-ldl", "-lm"]
            subprocess.run(
                [cc, "-std=c99", "-O2", "-I", str(_fmi_headers()), "-o", str(exe), HOST_C, *extra],
                check=True,
            )
            version = 2 if p.fmi2 else 3
            setup = (
                _setup(tmp / name, every, name, version) if (tmp / name).mkdir() is None else None
            )
            cost = []
            for _ in range(3):
                cmd = [*runner, str(exe), str(setup), str(version), "cs", str(args.steps), "0.001"]
                env = {"WINEDEBUG": "-all", "PATH": "/usr/bin:/bin"}
                out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
                out = out.stdout
                loop = next(x for x in out.splitlines() if x.startswith("loop seconds="))
                cost.append(float(loop.split("=")[1]) / args.steps)
            how = " ".join(runner[:1]) or "native"
            print(f"| {name} | {how} | {version}.0 | {min(cost) * 1e6:.2f} us |")


if __name__ == "__main__":
    main()
