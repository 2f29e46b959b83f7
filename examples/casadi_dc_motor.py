"""A plant as a modelling tool exports it: the DC motor of examples/dc_motor_fmu.py in
physical units, written with CasADi's DaeBuilder and exported as an FMI 3.0 Model
Exchange FMU (CasADi 3.8 writes no other kind).

    python examples/casadi_dc_motor.py --dest build/examples

builds ``build/examples/CasadiDcMotor.fmu`` (nothing of ftcf-fmu is imported: this is
what a user of CasADi writes). ``scenarios/dc_motor_casadi.toml`` puts it under the
controller (docs/own-plant.md, route 2). A DC motor turns an arm through an inductive
armature:

    theta' = omega
    omega' = (Kt/J) i - (B/J) omega - (m g l/J) sin(theta)
    i'     = (V - R i - Ke omega) / L

The states are the physical ones (angle in rad, speed in rad/s, current in A): in the
law's terms ``x_m' = g_m x_{m+1} + f_m`` with ``g_1 = 1``, ``g_2 = Kt/J = 2`` and the
input gain ``b = 1/L = 10``, which the scenario tells the controller
(``state_gain``, ``input_gain``). The FMU's outputs have no start value in its
modelDescription (CasADi computes them): x(0) = (0.3, 0, 0) is what the FMU reports
after its initialization, and that is what the engines read.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

PARAMETERS = {  # name: (value, unit, description)
    "J": (0.05, "kg.m2", "inertia of rotor and arm"),
    "B": (0.025, "N.m.s", "viscous friction"),
    "mgl": (0.1, "N.m", "gravity torque of the arm at 90 degrees, m g l"),
    "R": (0.5, "Ohm", "armature resistance"),
    "L": (0.1, "H", "armature inductance"),
    "Kt": (0.1, "N.m/A", "torque constant"),
    "Ke": (0.1, "V.s", "back-EMF constant"),
}
START = {"angle": 0.3, "speed": 0.0, "current": 0.0}


def build(dest: Path) -> Path:
    """Write ``dest/CasadiDcMotor.fmu`` and return its path. CasADi compiles in the
    current folder, so this runs in a temporary one (nothing is left behind)."""
    import casadi as ca
    import fmpy

    dest = Path(dest).resolve()
    dest.mkdir(parents=True, exist_ok=True)
    headers = str(Path(fmpy.__file__).parent / "c-code")  # fmi3Functions.h and friends
    here = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="casadi_fmu_") as work:
        os.chdir(work)
        try:
            dae = ca.DaeBuilder("CasadiDcMotor")
            # (units in the descriptions: CasADi 3.8 writes no UnitDefinitions, and a
            # unit without its definition makes the modelDescription invalid)
            p = {
                k: dae.add(
                    k, "parameter", "tunable", {"start": v, "description": f"{text} [{unit}]"}
                )
                for k, (v, unit, text) in PARAMETERS.items()
            }
            V = dae.add("V", "input", {"start": 0.0, "description": "armature voltage [V]"})
            x = {k: dae.add(k, "output", {"start": v}) for k, v in START.items()}
            theta, omega, i = x["angle"], x["speed"], x["current"]
            dae.eq(dae.der(theta), omega)
            dae.eq(
                dae.der(omega), (p["Kt"] * i - p["B"] * omega - p["mgl"] * ca.sin(theta)) / p["J"]
            )
            dae.eq(dae.der(i), (V - p["R"] * i - p["Ke"] * omega) / p["L"])
            files = dae.export_fmu()
            files = dae.compile_fmu(files, {"include_dirs": [headers]})
            packed = Path(dae.pack_fmu(files, {})).resolve()
            target = dest / packed.name
            os.replace(packed, target)
        finally:
            os.chdir(here)
    return target


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--dest",
        type=Path,
        default=Path("build/examples"),
        help="folder to write CasadiDcMotor.fmu into (default build/examples)",
    )
    print(build(ap.parse_args().dest))


if __name__ == "__main__":
    main()
