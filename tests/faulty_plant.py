"""A pulled-car plant FMU that misbehaves on purpose, for the fault tests.

Not part of the project's FMUs: tests/test_faults.py builds it with pythonfmu, one FMU
per fault, by replacing ``FAULT = 0`` below. It has the variables of
FtcfPlantPulledCar.fmu that a scenario sets, so ``ftcf run`` takes it in that FMU's
place. From ``fault_time`` on it: 1 returns fmi2Discard from doStep; 2 raises inside
doStep (pythonfmu: fmi2Fatal); 3 outputs NaN for x[1]; 4 hangs inside doStep.
"""

import math
import time

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

FAULT = 0
FAULT_TIME = 0.5


class FaultyPulledCar(Fmi2Slave):
    author = "ftcf-fmu tests"
    description = "pulled car with an injected fault (tests/faulty_plant.py)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.x1, self.x2 = 0.2, 0.5
        self.p = {"x0[1]": 0.2, "x0[2]": 0.5, "k0": 0.33, "Fd": 1.1, "M": 1.0}
        for m in (1, 2):
            self.p |= {f"d_amplitude[{m}]": 0.1, f"d_frequency[{m}]": 0.1, f"d_phase[{m}]": 0.0}
        self.d_ext = [0.0, 0.0]
        self.fault, self.fault_time, self.substeps, self.started = FAULT, FAULT_TIME, 1, False
        cont, inp, out = Fmi2Variability.continuous, Fmi2Causality.input, Fmi2Causality.output
        self.register_variable(Real("u", causality=inp, variability=cont))
        for m in (1, 2):
            self.register_variable(
                Real(
                    f"d_ext[{m}]",
                    causality=inp,
                    variability=cont,
                    getter=lambda m=m: self.d_ext[m - 1],
                    setter=lambda v, m=m: self.d_ext.__setitem__(m - 1, v),
                )
            )
        self.register_variable(
            Real("x[1]", causality=out, variability=cont, getter=self._x1, setter=None)
        )
        self.register_variable(
            Real("x[2]", causality=out, variability=cont, getter=lambda: self.x2, setter=None)
        )
        self.register_variable(
            Real("y", causality=out, variability=cont, getter=self._x1, setter=None)
        )
        for name in self.p:
            self.register_variable(
                Real(
                    name,
                    causality=Fmi2Causality.parameter,
                    variability=Fmi2Variability.fixed,
                    getter=lambda n=name: self.p[n],
                    setter=lambda v, n=name: self.p.__setitem__(n, v),
                )
            )
        fixed, par = Fmi2Variability.fixed, Fmi2Causality.parameter
        self.register_variable(Integer("substeps", causality=par, variability=fixed))
        self.register_variable(Integer("fault", causality=par, variability=fixed))
        self.register_variable(Real("fault_time", causality=par, variability=fixed))
        self.t = 0.0

    def _x1(self):
        if self.fault == 3 and self.t >= self.fault_time:
            return math.nan
        return self.x1 if self.started else self.p["x0[1]"]

    def exit_initialization_mode(self):
        self.x1, self.x2, self.started = self.p["x0[1]"], self.p["x0[2]"], True

    def do_step(self, current_time, step_size):
        if current_time >= self.fault_time - 1e-12:
            if self.fault == 1:
                self.log("injected fault: doStep refused", Fmi2Status.error)
                return False
            if self.fault == 2:
                raise RuntimeError("injected fault: an exception inside doStep")
            if self.fault == 4:
                time.sleep(3600)
        p = self.p
        d1 = p["d_amplitude[1]"] * math.sin(p["d_frequency[1]"] * current_time) + self.d_ext[0]
        d2 = p["d_amplitude[2]"] * math.sin(p["d_frequency[2]"] * current_time) + self.d_ext[1]
        x1, x2, h = self.x1, self.x2, step_size
        dx2 = (-p["k0"] * math.exp(-x1) * x1 - p["Fd"] * x2 + self.u + d2) / p["M"]
        self.x1, self.x2 = x1 + h * (x2 + d1), x2 + h * dx2
        self.t = current_time + step_size
        return True
