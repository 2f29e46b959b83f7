"""A plain fmpy host that exercises every FMU the way a new user's script would.

Usage: ``python tests/host_sequence.py FMU_DIR [--container FILE.fmu] [--import-after]``

For each FMI 2.0 ``.fmu`` in FMU_DIR (pythonfmu and native alike): three instances, each
instantiate, setupExperiment, initialize, doStep, get/set/serialize/deserialize/free
FMU state, reset, initialize again, doStep, terminate, free; two rounds. Then the
closed-loop container FMU (if given) for 10 steps. With ``--import-after`` the
project's package is imported after the FMUs were loaded. The process then exits
normally (no ``os._exit``): an abort at exit is what this script exists to catch.
It imports nothing of the project unless ``--import-after`` is given, and prints one
line ``OK <calls>`` at the end.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


def _exercise(md, unzipdir: str, k: int) -> int:
    calls = 0
    s = FMU2Slave(
        guid=md.guid,
        unzipDirectory=unzipdir,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=f"inst{k}",
    )
    s.instantiate(loggingOn=False)
    h = float(md.defaultExperiment.stepSize) if md.defaultExperiment else 1e-3
    for _ in range(2):
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        s.doStep(0.0, h)
        state = s.getFMUstate()
        s.doStep(h, h)
        s.setFMUstate(state)
        blob = s.serializeFMUstate(state)
        s.freeFMUstate(state)
        state = s.deSerializeFMUstate(blob)
        s.setFMUstate(state)
        s.freeFMUstate(state)
        s.doStep(h, h)
        s.reset()
        calls += 12
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.doStep(0.0, h)
    s.terminate()
    s.freeInstance()
    return calls + 6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("fmu_dir")
    ap.add_argument("--container")
    ap.add_argument("--import-after", action="store_true")
    args = ap.parse_args(argv)
    calls = 0
    fmus = sorted(Path(args.fmu_dir).glob("*.fmu"))
    for rnd in range(2):
        for path in fmus:
            md = read_model_description(str(path))
            if md.coSimulation is None or md.fmiVersion != "2.0":
                continue  # the FMI 3.0 twins: tests/test_fmi3.py
            unzipdir = extract(str(path))
            for k in range(3):
                calls += _exercise(md, unzipdir, 3 * rnd + k)
    if args.import_after:
        import ftcf_fmu.cli  # noqa: F401  (the project after its FMUs)
        from ftcf_fmu import plants  # noqa: F401
    if args.container:
        from fmpy import simulate_fmu

        md = read_model_description(args.container)
        h = float(md.defaultExperiment.stepSize)
        res = simulate_fmu(args.container, stop_time=10 * h, step_size=h, output_interval=h)
        assert len(res) >= 10, len(res)
        calls += 10
    print(f"OK {calls}")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
