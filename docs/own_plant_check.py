"""The DC motor from equations against the same motor as a user's pythonfmu FMU.

    python docs/own_plant_check.py [STOP]

builds ``build/examples/DcMotor.fmu`` from ``examples/dc_motor_fmu.py`` if it is not
there, then runs ``scenarios/dc_motor_equations.toml`` and ``scenarios/dc_motor_fmu.toml``
on the co-simulation master (pythonfmu FMUs) at h = 1, 2 and 4 ms for STOP seconds
(default the scenarios' 20 s), and prints at each h: the difference between the two
(the plant FMUs integrate differently: the equations' FMU one RK4 step of x per
communication step, the user's FMU four RK4 sub-steps of its (angle, speed, current)),
and the co-simulation's own error, equations on the master against the monolithic
oracle (the continuous loop, integrated to rtol 1e-8).
"""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def main(stop: str = "20") -> None:
    from ftcf_fmu.engines.cosim import simulate_cosim
    from ftcf_fmu.engines.monolithic import simulate_monolithic
    from ftcf_fmu.errors import ConditionWarning
    from ftcf_fmu.fmu.build import ensure_fmus, ensure_plant_fmus
    from ftcf_fmu.scenario import load_scenario

    warnings.simplefilter("ignore", ConditionWarning)
    if not (ROOT / "build/examples/DcMotor.fmu").is_file():
        subprocess.run(
            [
                "pythonfmu",
                "build",
                "-f",
                str(ROOT / "examples/dc_motor_fmu.py"),
                "--dest",
                str(ROOT / "build/examples"),
            ],
            check=True,
        )
    eq = load_scenario(ROOT / "scenarios/dc_motor_equations.toml")
    fmu = load_scenario(ROOT / "scenarios/dc_motor_fmu.toml")
    fmus = ensure_fmus([3])
    ensure_plant_fmus(eq, fmus)
    t_end = float(stop)
    mono = simulate_monolithic(eq, stop_time=t_end)
    print(f"DC motor, {t_end:g} s; max over the run of |x1 difference|:")
    for k in (1, 2, 4):
        h = k * 1e-3
        run = dict(step=h, stop_time=t_end, fmus=fmus, progress=False, log=lambda m: None)
        a, b = simulate_cosim(eq, **run), simulate_cosim(fmu, **run)
        between = float(np.max(np.abs(a.x[:, 0] - b.x[:, 0])))
        cosim = float(np.max(np.abs(a.x[:, 0] - mono.x[::k, 0])))
        e = np.abs(b.x[:, 0] - b.xd)[b.time >= eq.after]
        print(
            f"h = {k} ms: equations vs FMU {between:.2e}; co-simulation vs oracle "
            f"{cosim:.2e}; FMU plant max |e| for t >= {eq.after:g} s {e.max():.3e}"
        )


if __name__ == "__main__":
    main(*sys.argv[1:])
