"""Which relative tolerances fmpy's CVode (BDF, the solver of ``simulate_fmu(...,
fmi_type="ModelExchange")``) finishes on the native controller's Model Exchange
interface, and what lets a tight one run.

The case: FtcfController2Native.fmu alone, constant inputs x = (0.2, 0.5), xd = 0,
1 s, fmpy's defaults otherwise (500 output points, at most 500 CVode steps between two
of them, absolute tolerance = rtol x nominal). The remedies: a host that allows more
steps (CVode's mxstep 50,000; fmpy's simulate_fmu does not expose it, so this script
sets it on fmpy's CVodeSolver), and nominals 100x larger for the filter states (1e4:
at rtol 1e-8 their absolute tolerance is then 1e-4, the monolithic engine's
``filter_atol``).

    python docs/me_tolerance_check.py [FMU]

prints a Markdown table: for each tolerance and setting, the time reached and the wall
time. docs/fmus.md ("Model Exchange under tight tolerances") quotes it.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import fmpy.sundials as sundials
import numpy as np
from fmpy import simulate_fmu

ROOT = Path(__file__).resolve().parents[1]
FMU = (
    Path(sys.argv[1])
    if len(sys.argv) > 1
    else ROOT / "build" / "fmus" / "FtcfController2Native.fmu"
)
SETTINGS = {
    "as built (nominals 100 / 1)": {},
    "mxstep 50,000": {"mxstep": 50_000},
    "filter nominals 1e4": {"filter_scale": 100.0},
}
_init = sundials.CVodeSolver.__init__
_cfg: dict = {}


def _patched(self, *args, **kw):
    kw["maxNumSteps"] = _cfg.get("mxstep", 500)
    get_nominals = kw["get_nominals"]

    def scaled(p, nx):
        get_nominals(p, nx)
        np.ctypeslib.as_array(p, (nx,))[:2] *= _cfg.get(
            "filter_scale", 1.0
        )  # n = 2: 2 filter states

    kw["get_nominals"] = scaled
    _init(self, *args, **kw)


def run(rtol: float, cfg: dict) -> tuple[str, float]:
    _cfg.clear()
    _cfg.update(cfg)
    t0 = time.perf_counter()
    try:
        res = simulate_fmu(
            str(FMU),
            fmi_type="ModelExchange",
            stop_time=1.0,
            start_values={"x[1]": 0.2, "x[2]": 0.5},
            relative_tolerance=rtol,
            output=["u"],
        )
        reached = f"1 s (u(1) = {res['u'][-1]:.6g})"
    except Exception as exc:  # CVode's mxstep error names the time it reached
        text = str(exc)
        at = text.split("At t = ")[1].split(",")[0] if "At t = " in text else "?"
        reached = f"stopped at t = {float(at):.4f} s (mxstep)" if at != "?" else text[:60]
    return reached, time.perf_counter() - t0


def main() -> None:
    sundials.CVodeSolver.__init__ = _patched
    print("| rtol | " + " | ".join(SETTINGS) + " |")
    print("|---|" + "---|" * len(SETTINGS))
    for rtol in (1e-6, 1e-7, 1e-8, 1e-9, 1e-10):
        cells = []
        for cfg in SETTINGS.values():
            reached, wall = run(rtol, cfg)
            cells.append(f"{reached}, {wall:.2f} s")
        print(f"| {rtol:g} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
