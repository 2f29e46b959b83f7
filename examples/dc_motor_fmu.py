"""A third-order plant of "your own" as a co-simulation FMU, written with plain pythonfmu.

    pythonfmu build -f examples/dc_motor_fmu.py --dest build/examples

builds ``build/examples/DcMotor.fmu`` (FMI 2.0 co-simulation; nothing of ftcf-fmu is
imported, as for a plant you export from your own tool), which
``scenarios/dc_motor_fmu.toml`` puts under the controller (docs/own-plant.md).

A DC motor turns an arm (a pendulum) through an inductive armature:

    J theta'' = Kt i - B theta' - m g l sin(theta)
    L i'      = V - R i - Ke theta'

The FMU's outputs are the physical states: ``angle`` (rad), ``speed`` (rad/s) and the
armature ``current`` (A); its input the voltage ``V``. In the law's terms
(docs/law.md §1) x1 = theta, x2 = theta', x3 = i:

    x1' = x2
    x2' = (Kt/J) x3 - (B/J) x2 - (m g l/J) sin(x1)
    x3' = -(R/L) x3 - (Ke/L) x2 + (1/L) V

so the state gains are g = (1, Kt/J) = (1, 2) and the input gain b = 1/L = 10, which
the scenario tells the controller (an FMU's gains cannot be read from it; ``ftcf check
--probe`` estimates them). It integrates (theta, theta', i) with classical Runge-Kutta
over ``substeps`` sub-steps of each communication step, ``V`` held.
"""

import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real

PARAMETERS = {  # name: (value, unit, description)
    "J": (0.05, "kg.m2", "inertia of rotor and arm"),
    "B": (0.025, "N.m.s", "viscous friction"),
    "mgl": (0.1, "N.m", "gravity torque of the arm at 90 degrees, m g l"),
    "R": (0.5, "Ohm", "armature resistance"),
    "L": (0.1, "H", "armature inductance"),
    "Kt": (0.1, "N.m/A", "torque constant"),
    "Ke": (0.1, "V.s", "back-EMF constant"),
    "angle0": (0.0, "rad", "initial angle"),
    "speed0": (0.0, "rad/s", "initial speed"),
    "current0": (0.0, "A", "initial armature current"),
}


class DcMotor(Fmi2Slave):
    author = "ftcf-fmu examples"
    description = "DC motor turning an arm; outputs angle, speed and current"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name, (value, unit, desc) in PARAMETERS.items():
            setattr(self, name, value)
            self.register_variable(
                Real(
                    name,
                    causality=Fmi2Causality.parameter,
                    variability=Fmi2Variability.tunable,
                    start=value,
                    description=f"{desc} [{unit}]",
                )
            )
        self.substeps = 4
        self.register_variable(
            Integer(
                "substeps",
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                start=4,
                description="RK4 sub-steps per step",
            )
        )
        self.V = 0.0
        self.register_variable(
            Real("V", causality=Fmi2Causality.input, start=0.0, description="armature voltage [V]")
        )
        self.angle = self.speed = self.current = 0.0
        for name in ("angle", "speed", "current"):
            self.register_variable(Real(name, causality=Fmi2Causality.output))

    def exit_initialization_mode(self):
        self.angle, self.speed, self.current = self.angle0, self.speed0, self.current0

    def _rhs(self, theta, omega, i):
        torque = self.Kt * i - self.B * omega - self.mgl * math.sin(theta)
        return omega, torque / self.J, (self.V - self.R * i - self.Ke * omega) / self.L

    def do_step(self, current_time, step_size):
        y = (self.angle, self.speed, self.current)
        h = step_size / self.substeps
        for _ in range(self.substeps):
            k1 = self._rhs(*y)
            k2 = self._rhs(*(a + 0.5 * h * b for a, b in zip(y, k1, strict=True)))
            k3 = self._rhs(*(a + 0.5 * h * b for a, b in zip(y, k2, strict=True)))
            k4 = self._rhs(*(a + h * b for a, b in zip(y, k3, strict=True)))
            y = tuple(
                a + h / 6 * (p + 2 * q + 2 * r + s)
                for a, p, q, r, s in zip(y, k1, k2, k3, k4, strict=True)
            )
        if not all(map(math.isfinite, y)):
            return False  # fmi2Discard: the host sees the step refused
        self.angle, self.speed, self.current = y
        return True
