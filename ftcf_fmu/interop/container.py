"""``ftcf container``: the closed loop (reference, controller, plant) as one FMU.

Built with fmu-manipulation-toolbox from a CSV description that this module writes
from the scenario (the toolbox's SSP reader is marked alpha and ignores an SSD's
ParameterBindings; the CSV carries the same components, connections and start
values as ``ftcf export-ssp``). The container exposes ``x[1]``..``x[n]``, ``xd`` and
``u``. It steps its FMUs side by side ("PARALLEL mode"): values cross the links
after every FMU has stepped, so the plant gets ``u`` one step later than on the
Gauss-Seidel master, a first-order difference in ``h`` (README, "Using the
controller FMU in another tool").
"""

from __future__ import annotations

import csv
import logging
import re
import shutil
import sys
import tempfile
from pathlib import Path

from ftcf_fmu.errors import FtcfError, ScenarioError
from ftcf_fmu.scenario import Scenario

__all__ = ["build_container", "container_description"]


def _literal(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    return repr(float(value))


def container_description(sc: Scenario, fmus: Path, *, native: bool = False) -> list[list[str]]:
    """The toolbox's CSV rules (rule; from_fmu; from_port; to_fmu; to_port) for ``sc``."""
    from fmpy import read_model_description  # deferred: fmpy, 35 ms at start-up

    from ftcf_fmu.engines.cosim import scenario_system  # deferred: 13 ms at start-up

    components, connections, _ = scenario_system(sc, fmus, native=native)
    fname = {c.name: c.fmu.name for c in components}
    rows = [["rule", "from_fmu", "from_port", "to_fmu", "to_port"]]
    rows += [["FMU", c.fmu.name, "", "", ""] for c in components]
    for c in connections:
        (si, sv), (di, dv) = c.split()
        rows.append(["LINK", fname[si], sv, fname[di], dv])
    for m, x in enumerate(sc.plant_x_names, start=1):  # a user's plant FMU: its own names
        rows.append(["OUTPUT", fname["plant"], x, "", f"x[{m}]"])
    rows.append(["OUTPUT", fname["reference"], "xd", "", "xd"])
    rows.append(["OUTPUT", fname["controller"], "u", "", "u"])
    for comp in components:
        md = read_model_description(str(comp.fmu))
        start = {v.name: v.start for v in md.modelVariables}
        for name, value in comp.start_values.items():
            if name not in start:
                raise ScenarioError(f"{comp.fmu.name} has no variable {name!r}")
            rows.append(["START", comp.fmu.name, name, _literal(value), ""])
    return rows


def build_container(sc: Scenario, path, *, fmus: Path | None = None, native: bool = False) -> Path:
    """Build the scenario's closed loop as one container FMU at ``path`` (``native``:
    of the native FMUs, so the container needs no Python)."""
    from ftcf_fmu.fmu.build import ensure_fmus, ensure_plant_fmus  # deferred: 11 ms at start-up

    try:
        from fmu_manipulation_toolbox.assembly import (
            Assembly,  # deferred: fmu_manipulation_toolbox, 30 ms at start-up
        )
    except ImportError as exc:  # pragma: no cover - it is a dependency
        raise FtcfError("ftcf container needs fmu-manipulation-toolbox") from exc
    from ftcf_fmu.engines.cosim import require_cosimulation_plant  # deferred: 13 ms at start-up

    require_cosimulation_plant(sc, "the container")
    fmus = Path(fmus) if fmus else ensure_fmus((sc.n,))
    ensure_plant_fmus(sc, fmus)  # a plant from equations: its FMUs, built on demand
    path = Path(path)
    if path.suffix != ".fmu":
        raise ScenarioError(f"{path}: a container file name must end in .fmu")
    rows = container_description(sc, fmus, native=native)
    from ftcf_fmu.engines.cosim import scenario_system  # deferred: 13 ms at start-up

    files = {c.fmu.name: c.fmu for c in scenario_system(sc, fmus, native=native)[0]}
    with tempfile.TemporaryDirectory(prefix="ftcf_container_") as tmp:
        d = Path(tmp)
        for row in rows:
            if row[0] == "FMU":  # the project's FMUs, and a user's plant FMU where it is
                shutil.copy2(files[row[1]], d / row[1])
        desc = d / f"{path.stem}.csv"
        with desc.open("w", newline="") as f:
            csv.writer(f, delimiter=";").writerows(rows)
        asm = Assembly(
            desc.name,
            fmu_directory=d,
            default_step_size=sc.experiment.step,
            default_auto_link=False,
            default_auto_input=False,
            default_auto_output=False,
        )
        with _ToolboxMessages() as notes:
            asm.make_fmu()
        built = d / f"{path.stem}.fmu"
        if not built.exists():
            raise FtcfError(f"fmu-manipulation-toolbox did not write {built.name}")
        path.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(built, path)
        shutil.copy2(desc, path.with_suffix(".csv"))
    notes.report()
    return path


#: What the toolbox says about every closed loop of this project, and why it is expected.
EXPECTED = (
    (
        r"^Output '.*' is not connected$",
        "the controller's diagnostics and the plant's y are outputs of the loop nobody reads",
    ),
    (
        r"^Input '.*/d_ext\[\d+\]' is not connected$",
        "the plant's extra disturbances d_ext keep their start value 0",
    ),
    (
        r"^Loop of links through the embedded FMU '.*': it is initialized without",
        "the controller-plant loop: the controller's internal initial state follows its inputs "
        "until its first step, so it starts from the values the loop gives",
    ),
)


class _ToolboxMessages(logging.Handler):
    """Collects fmu-manipulation-toolbox's log records while a container is built: the
    ones every closed loop of this project gives (:data:`EXPECTED`) become one summary
    line, any other is passed on to stderr as the toolbox wrote it."""

    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.expected: dict[str, int] = {}
        self.other: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        msg = record.getMessage()
        if record.levelno < logging.WARNING:
            return
        for pattern, why in EXPECTED:
            if re.search(pattern, msg):
                self.expected[why] = self.expected.get(why, 0) + 1
                return
        self.other.append(f"{record.levelname.lower()}: {msg}")

    def __enter__(self):
        self._log = logging.getLogger("fmu_manipulation_toolbox")
        self._saved = (self._log.handlers[:], self._log.propagate)
        self._log.handlers[:] = [self]
        self._log.propagate = False
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self._log.handlers[:], self._log.propagate = self._saved
        if exc_type is not None:  # a failed build: every message may matter
            self.report()

    def report(self) -> None:
        for line in self.other:
            print(f"ftcf: fmu-manipulation-toolbox: {line}", file=sys.stderr)
        if self.expected:
            n = sum(self.expected.values())
            print(
                f"ftcf: note: {n} messages of the toolbox that every closed loop gives "
                "(unconnected diagnostics, d_ext and y; the controller-plant loop) left "
                "out: docs/fmus.md, 'FMU container'",
                file=sys.stderr,
            )
