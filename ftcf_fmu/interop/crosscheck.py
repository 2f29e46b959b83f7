"""``ftcf cross-check``: FMI cross-check material for the project's FMUs.

For each FMU, in the layout of the FMI cross-check rules
(``fmus/2.0/cs/<platform>/ftcf-fmu/<version>/<Model>/``): the FMU, ``<Model>_in.csv``
(the inputs over time, where the FMU has inputs), ``<Model>_ref.csv`` (the expected
outputs), ``<Model>_ref.opt`` (StartTime, StopTime, StepSize, RelTol) and a
ReadMe. The signals come from a co-simulation of the FMU's own scenario on the
project's master (the controller and the plant of ``ex2_case1``, the Van der Pol
plant of ``ex1_case1``, the circuit of ``third_order_diode``): the inputs an FMU got
at each communication point, and the outputs it gave there. An importing tool that
sets the inputs at each communication point and steps with StepSize reproduces the
reference; ``tests/test_crosscheck.py`` checks it with fmpy: the rules' band test
(``fmpy.util.validate_result``) for every FMU, and equality to 1e-9 for the FMUs
without direct feedthrough. Each native twin (``<Model>Native``, where built) gets the
same material as its pythonfmu FMU (fmpy records an output after ``doStep`` and before it sets
the next inputs, so the controller's ``u`` is compared by the band test only).

The other kinds, where they apply: each FMI 3.0 twin (``<Model>NativeFmi3``) the same
material under ``fmus/3.0/cs/x86_64-linux/``; the native plants and the reference, as
Model Exchange FMUs, under ``fmus/2.0/me/linux64/`` and ``fmus/3.0/me/x86_64-linux/``
for the pulled car and the reference only (:data:`ME_MODELS`: an importer integrates
them with its own solver from the inputs, interpolated, and lands inside the rules'
band). Not the Van der Pol and tunnel-diode plants: driven open loop by a recorded
input they amplify the difference between the held input of the reference run and the
importer's interpolated one (fmpy: 68 % of the samples outside the band). Not the
controllers: with the inputs of a table their states follow non-Lipschitz dynamics
(the filters' fractional powers) whose result depends on the importer's solver.

Every file passes the rules' own validator (``python -m
fmpy.cross_check.validate_vendor_repo DIR``: every file but the FMU at most 1 MB): the
numbers are written in their shortest exact form (Python's repr: nothing is rounded,
so the 1e-9 equality holds), and a model whose files would still be larger (the n = 3
controller: six input columns) gets the rows up to the last whole second that fits,
said in its ``_ref.opt`` (StopTime) and ReadMe.
"""

from __future__ import annotations

import shutil
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ftcf_fmu import __version__
from ftcf_fmu.errors import ConditionWarning

__all__ = ["write_cross_check", "CROSS_CHECK_STOP"]

CROSS_CHECK_STOP = 10.0
PLATFORM = "linux64"
PLATFORM3 = "x86_64-linux"  # the FMI 3.0 platform tuple
#: Model Exchange material: the FMUs whose open-loop run from the recorded inputs an
#: importer's own solver reproduces within the band (module docstring)
ME_MODELS = ("FtcfPlantPulledCar", "FtcfReference")

# FMU -> (scenario, inputs {fmu input: recorded column}, outputs {fmu output: column})
_PLANT_CASES = {
    "FtcfPlantPulledCar": "ex2_case1",
    "FtcfPlantVanDerPol": "ex1_case1",
    "FtcfPlantTunnelDiode": "third_order_diode",
}


#: The rules' limit on every file but the FMU (fmpy.cross_check.validate_vendor_repo).
MAX_FILE_BYTES = 1_000_000


def _lines(names: list[str], cols: list[np.ndarray]) -> list[str]:
    """A CSV of the rules as lines: each number in the shortest form that reads back to
    the same double (Python's repr), so the material is exact and about a third smaller
    than with 17 digits (the time 0.001 k takes 5 characters instead of 21)."""
    data = np.column_stack([np.asarray(c, dtype=float) for c in cols])
    return [",".join(f'"{n}"' for n in names)] + [",".join(map(repr, r)) for r in data.tolist()]


def _rows_that_fit(tables: list[list[str]], t: np.ndarray) -> int:
    """How many rows every table keeps so that each file stays within the rules' 1 MB:
    all of them where they fit, else the rows up to the last whole second that fits
    in every file (the material of a model then covers a shorter horizon)."""
    limit = len(t)
    for lines in tables:
        sizes = np.cumsum([len(line) + 1 for line in lines])  # header, then row k at k + 1
        limit = min(limit, int(np.searchsorted(sizes, MAX_FILE_BYTES, side="right")) - 1)
    if limit >= len(t):
        return len(t)
    whole = np.flatnonzero(np.isclose((t[:limit] - t[0]) % 1.0, 0.0, atol=1e-9))
    return int(whole[-1]) + 1


@dataclass
class _Tree:
    """The cross-check tree being written: the FMUs' folder, the root of each (FMI
    version, interface), the step, and the model folders written so far."""

    fmus: Path
    roots: dict
    h: float
    log: object
    folders: list = field(default_factory=list)

    def model(self, mid: str, inputs: dict, outputs: dict, t, what: str) -> None:
        """The material of ``mid`` and of each of its native twins."""
        from ftcf_fmu.fmu.native.build import (  # deferred: 17 ms at start-up
            FMI3_DIR,
            FMI3_SUFFIX,
            native_identifier,
        )

        twin = native_identifier(mid)
        if (self.fmus / f"{twin}.fmu").is_file():  # the native twin: the same material
            native = what + " Native FMU (generated C, no Python)."
            self.one(twin, inputs, outputs, t, native)
            kinds = [("2.0", "me")] if mid in ME_MODELS else []
            if (self.fmus / FMI3_DIR / f"{twin}{FMI3_SUFFIX}.fmu").is_file():
                kinds += [("3.0", "cs")] + [("3.0", "me")] * bool(kinds)
            for kind in kinds:
                tw = twin + (FMI3_SUFFIX if kind[0] == "3.0" else "")
                iface = "Model Exchange" if kind[1] == "me" else "co-simulation"
                self.one(tw, inputs, outputs, t, f"{native} FMI {kind[0]}, {iface}.", kind)
        self.one(mid, inputs, outputs, t, what)

    def one(self, mid: str, inputs: dict, outputs: dict, t, what: str, kind=("2.0", "cs")):
        """One model folder: the FMU, its input and reference CSVs, .opt and ReadMe."""
        from ftcf_fmu.fmu.native.build import FMI3_DIR  # deferred: 17 ms at start-up

        d = self.roots[kind] / mid
        d.mkdir(parents=True, exist_ok=True)
        src = self.fmus / (FMI3_DIR if kind[0] == "3.0" else "") / f"{mid}.fmu"
        shutil.copy2(src, d / f"{mid}.fmu")
        files = {f"{mid}_ref.csv": _lines(["time", *outputs], [t, *outputs.values()])}
        if inputs:
            files[f"{mid}_in.csv"] = _lines(["time", *inputs], [t, *inputs.values()])
        rows = _rows_that_fit(list(files.values()), t)
        for fname, lines in files.items():
            (d / fname).write_text("\n".join(lines[: rows + 1]) + "\n")
        t = t[:rows]
        (d / f"{mid}_ref.opt").write_text(
            f"StartTime, {t[0]:.17g}\nStopTime, {t[-1]:.17g}\nStepSize, {self.h:.17g}\n"
            "RelTol, 1e-06\n"
        )
        (d / "ReadMe.md").write_text(
            _readme(mid, what, kind, t, rows < len(files[f"{mid}_ref.csv"]) - 1)
        )
        self.folders.append(d)
        self.log(f"wrote {d}")


def _readme(mid: str, what: str, kind, t, cut: bool) -> str:
    how = (
        f"Set the inputs of `{mid}_in.csv` at each communication point, step with "
        f"StepSize, and compare the outputs with `{mid}_ref.csv`."
        if kind[1] == "cs"
        else f"Integrate with the inputs of `{mid}_in.csv` (interpolated), and compare the "
        f"outputs at every StepSize with `{mid}_ref.csv`."
    )
    cut_text = (
        f" The material covers {t[-1] - t[0]:g} s of the run, the whole seconds whose "
        f"files fit in the rules' 1 MB each."
        if cut
        else ""
    )
    return (
        f"# {mid}\n\n{what}\n\nGenerated by `ftcf cross-check` (ftcf-fmu {__version__}) "
        f"from a co-simulation on the project's fmpy master. {how}{cut_text}\n"
    )


def _loop_inputs(tr, n: int) -> dict:
    """A controller's inputs in a run: ``x[1..n]``, ``xd`` and ``xd_dot``."""
    return {f"x[{m + 1}]": tr.x[:, m] for m in range(n)} | {"xd": tr.xd, "xd_dot": tr.xd_dot}


def write_cross_check(out_dir, *, stop_time: float = CROSS_CHECK_STOP, log=print) -> list[Path]:
    """Write the cross-check tree under ``out_dir``; returns the model folders."""
    from ftcf_fmu.engines.cosim import simulate_cosim  # deferred: 24 ms at start-up
    from ftcf_fmu.fmu.build import SCENARIO_DIR, ensure_fmus  # deferred: 18 ms at start-up
    from ftcf_fmu.scenario import load_scenario  # deferred: 11 ms at start-up

    fmus = ensure_fmus((2, 3))
    base = Path(out_dir) / "fmus"
    roots = {
        (v, i): base / v / i / (PLATFORM if v == "2.0" else PLATFORM3) / "ftcf-fmu" / __version__
        for v in ("2.0", "3.0")
        for i in ("cs", "me")
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        runs = {}
        for name in sorted(set(_PLANT_CASES.values())):
            sc = load_scenario(SCENARIO_DIR / f"{name}.toml")
            runs[name] = (sc, simulate_cosim(sc, stop_time=stop_time, fmus=fmus, progress=False))
    tree = _Tree(fmus, roots, runs["ex2_case1"][0].experiment.step, log)
    for mid, case, where in (
        (
            "FtcfController2",
            "ex2_case1",
            "n = 2 in the closed loop of the paper's Example 2, case 1",
        ),
        (
            "FtcfController3",
            "third_order_diode",
            "n = 3 in the closed loop of the scenario `third_order_diode`",
        ),
    ):
        sc, tr = runs[case]
        outs = {"u": tr.u, "phi[1]": tr.signals.phi[:, 0]}
        tree.model(mid, _loop_inputs(tr, sc.n), outs, tr.time, f"The controller for {where}.")
    sc, _ = runs["ex2_case1"]
    # The ADRC only: fmpy, as an importer, reads an output after doStep and before it
    # sets the next inputs; with the PID's derivative term on the error that one-sample
    # shift makes u jump (1.6 % of the samples of 10 s outside the rules' band), so a
    # reference for the PID would fail importers that do this, and is not written.
    for kind in ("adrc",):
        if kind not in sc.baselines:
            continue
        trb = simulate_cosim(
            sc, stop_time=stop_time, fmus=fmus, progress=False, controller=sc.baselines[kind]
        )
        what = f"The {kind.upper()} baseline in the closed loop of the paper's Example 2, case 1."
        tree.model(
            f"Ftcf{kind.capitalize()}2", _loop_inputs(trb, sc.n), {"u": trb.u}, trb.time, what
        )
    for mid, case in _PLANT_CASES.items():
        sc, tr = runs[case]
        outs = {f"x[{m + 1}]": tr.x[:, m] for m in range(sc.n)} | {"y": tr.x[:, 0]}
        tree.model(mid, {"u": tr.u}, outs, tr.time, f"The plant of scenario `{case}`.")
    sc, tr = runs["ex2_case1"]
    what = "The reference 0.5 sin(0.1 t) of the paper's Example 2."
    tree.model("FtcfReference", {}, {"xd": tr.xd, "xd_dot": tr.xd_dot}, tr.time, what)
    return tree.folders
