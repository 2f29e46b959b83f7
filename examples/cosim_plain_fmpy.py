"""The controller, plant and reference FMUs in a closed loop with plain fmpy.

    python examples/cosim_plain_fmpy.py build/fmus [--native] [--stop-time T] [--out loop.csv]

Nothing of ftcf-fmu is imported: this is what any fmpy user writes from docs/fmus.md.
The FMUs' start values are the paper's Example 2 case 1, so it runs that case at the
DefaultExperiment's step (1 ms). Order per communication point t_k = k h: read the
plant's x and the reference's xd, xd_dot; set them on the controller; read u; set it
on the plant; then doStep every FMU (one getReal/setReal call per FMU and direction).
With --native it runs the native FMUs (FtcfController2Native.fmu, ...: no Python needed
in a host; the same variables, the same numbers).
"""

import argparse
import csv
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


def load(folder: Path, name: str):
    path = str(folder / f"{name}.fmu")
    md = read_model_description(path)
    fmu = FMU2Slave(
        guid=md.guid,
        unzipDirectory=extract(path),
        instanceName=name,
        modelIdentifier=md.coSimulation.modelIdentifier,
    )
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()  # set parameters here: fmu.setReal([vr], [value])
    fmu.exitInitializationMode()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}, md


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("fmus", type=Path, help="folder with the FMUs (build/fmus)")
    ap.add_argument("--stop-time", type=float, default=50.0, help="default: 50 s")
    ap.add_argument("--out", type=Path, default=Path("loop.csv"), help="default: loop.csv")
    ap.add_argument("--native", action="store_true", help="run the native FMUs (<name>Native.fmu)")
    args = ap.parse_args()
    kind = "Native" if args.native else ""
    ref, rv, _ = load(args.fmus, "FtcfReference" + kind)
    ctrl, cv, md = load(args.fmus, "FtcfController2" + kind)
    plant, pv, _ = load(args.fmus, "FtcfPlantPulledCar" + kind)
    h = float(md.defaultExperiment.stepSize)  # 1 ms
    x_vr, r_vr = [pv["x[1]"], pv["x[2]"]], [rv["xd"], rv["xd_dot"]]
    c_in = [cv["x[1]"], cv["x[2]"], cv["xd"], cv["xd_dot"]]
    rows, steps = [], round(args.stop_time / h)
    for k in range(steps + 1):
        t = k * h  # t_k = t0 + k h, never a running sum
        x, r = plant.getReal(x_vr), ref.getReal(r_vr)
        ctrl.setReal(c_in, x + r)
        u = ctrl.getReal([cv["u"]])
        plant.setReal([pv["u"]], u)
        rows.append([t, *x, *r, *u])
        if k < steps:
            for fmu in (ref, ctrl, plant):
                fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    for fmu in (ref, ctrl, plant):
        fmu.terminate()
        fmu.freeInstance()
    with args.out.open("w", newline="") as f:
        csv.writer(f).writerows([["time", "x[1]", "x[2]", "xd", "xd_dot", "u"], *rows])
    late = [abs(r[1] - r[3]) for r in rows if r[0] >= min(25.0, args.stop_time / 2)]
    print(f"max |x1 - xd| over the final window: {max(late):.3e}; wrote {args.out}")


if __name__ == "__main__":
    main()
