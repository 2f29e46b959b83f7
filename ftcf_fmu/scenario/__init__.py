"""Scenario files: one closed-loop run, independent of the engine (TOML, read with tomllib).

A scenario names the plant (model, parameters, ``x0``), the disturbances, the
reference, the controller parameters, the experiment and, optionally, the claim
it is checked against. The format is documented in ``docs/scenarios.md``. Every
unknown key and every wrong type is a :class:`~ftcf_fmu.errors.ScenarioError`
that names the file and the key path, e.g.
``scenarios/x.toml: experiment.stop_time: expected a number, got a string ('50')``.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import tomllib
import warnings
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np

from ftcf_fmu.core import ControllerParams, Reference
from ftcf_fmu.errors import ConditionWarning, FtcfError, ParameterError, ScenarioError
from ftcf_fmu.plants import PLANTS, Disturbance, Plant
from ftcf_fmu.scenario.parts import (
    Claim,
    Experiment,
    Loop,
    PlantFmu,
    TuningBudget,
    _baselines,
    _claim,
    _controller,
    _experiment,
    _loop,
    _reference,
    _Table,
    _told_the_plant,
    _tuning,
)

__all__ = ["Scenario", "load_scenario", "scenario_from_dict", "Claim", "Experiment"]


@dataclass(frozen=True)
class Scenario:
    """One closed-loop run, independent of the engine."""

    name: str
    plant_model: str
    plant_parameters: dict[str, float]
    #: x(0); None for a plant FMU whose x(0) is its own (read after its initialization)
    x0: tuple[float, ...] | None
    disturbance: Disturbance
    reference: Reference
    controller: ControllerParams
    experiment: Experiment
    claim: Claim | None = None
    description: str = ""
    path: Path | None = None
    #: A plant of the user's from ``[plant] equations`` (``plant_model = "equations"``):
    #: its :class:`~plants.base.Plant` class (plants/equations.py); None for a built-in.
    plant_class: type | None = field(default=None, repr=False)
    #: A plant FMU of the user's (``plant_model = "fmu"``); None otherwise.
    plant_fmu: PlantFmu | None = field(default=None, repr=False)
    controller_table: dict[str, Any] = field(default_factory=dict, repr=False)
    #: Tuned baselines of ``[baselines.pid]`` / ``[baselines.adrc]``: PidParams, AdrcParams.
    baselines: dict[str, Any] = field(default_factory=dict, repr=False)
    #: Noise, saturation, controller period and model mismatch (``[loop]``).
    loop: Loop = field(default_factory=Loop)
    #: The actuator budget of ``ftcf fair-tune`` (``[tuning]``).
    tuning: TuningBudget = field(default_factory=TuningBudget)

    @property
    def n(self) -> int:
        if self.plant_fmu is not None:
            return self.plant_fmu.n
        return len(self.x0)

    @property
    def band(self) -> float:
        """The band runs are checked against: the claim's, else 0.01."""
        return self.claim.band if self.claim is not None else 0.01

    @property
    def after(self) -> float:
        """Start of the final window: the claim's time, else the middle of the run."""
        if self.claim is not None:
            return self.claim.after
        return 0.5 * (self.experiment.start_time + self.experiment.stop_time)

    @classmethod
    def from_dict(cls, data: dict | None = None, /, **tables) -> Scenario:
        """A scenario from a dict shaped as a scenario file parses (``{"plant": {...},
        "reference": {...}, ...}``, docs/scenarios.md), or from the same tables as
        keyword arguments, or both::

            Scenario.from_dict(name="mine", plant={"model": "pulled_car", "x0": [0.2, 0.5]},
                               reference={"amplitude": 0.5, "frequency": 0.1},
                               controller={"l1": [2.0, 2.0]})

        numpy numbers and arrays and tuples are taken as the numbers and lists of TOML. A
        relative file name in it (a plant FMU) is relative to the current folder.

        Raises
        ------
        ScenarioError
            A key is unknown, mistyped or out of range (the TOML reader's messages, the
            place given as ``<dict>``), or a table is given twice.
        """
        merged = dict(data or {})
        for key, value in tables.items():
            if key in merged:
                raise ScenarioError(f"<dict>: {key} is given twice (in the dict and as a keyword)")
            merged[key] = value
        return scenario_from_dict(_plain(merged), where="<dict>")

    def require_continuous_loop(self, engine: str, h: float | None = None) -> None:
        """Refuse what a continuous-time engine (``engine``: its name in the message)
        cannot run: measurement noise and a controller period need a sampled loop.

        Raises
        ------
        ScenarioError
        """
        step = self.experiment.step if h is None else h
        if self.loop.noisy or self.loop.period_steps(step) > 1:
            raise ScenarioError(
                f"scenario {self.name!r}: the {engine} integrates the continuous loop; "
                "measurement noise and a controller period ([loop] noise_std, "
                "controller_period) need the cosim or sampled engine"
            )

    def require_full_state(self, engine: str) -> None:
        """Refuse ``[controller] measurement = "output"`` where ``engine`` (its name in the
        message) does not run the differentiator yet (docs/law.md §9.5).

        Raises
        ------
        ScenarioError
        """
        if self.controller.measurement != "state":
            raise ScenarioError(
                f"scenario {self.name!r}: [controller] measurement = 'output' runs on the "
                f"sampled engine and on the master (ftcf run) so far, not on the {engine} "
                "(docs/law.md §9.5)"
            )

    @property
    def plant_cls(self) -> type:
        """The plant's class: the built-in model's, or the one made from the equations.
        A plant FMU has none: a ScenarioError says which engines take it."""
        if self.plant_fmu is not None:
            raise ScenarioError(
                f"scenario {self.name!r}: the plant is an FMU ({self.plant_fmu.path.name}), "
                "whose equations this engine would need; a plant FMU runs on the "
                "co-simulation master (ftcf run, ftcf compare --engine cosim)"
            )
        return self.plant_class or PLANTS[self.plant_model]

    @property
    def plant_x_names(self) -> tuple[str, ...]:
        """The plant FMU's outputs that are ``x_1..x_n`` (``x[m]`` for the built-in)."""
        if self.plant_fmu is not None:
            return self.plant_fmu.x
        return tuple(f"x[{m}]" for m in range(1, self.n + 1))

    @property
    def plant_u_name(self) -> str:
        """The plant FMU's input that ``u`` drives."""
        return self.plant_fmu.u if self.plant_fmu is not None else "u"

    @property
    def from_equations(self) -> bool:
        return self.plant_class is not None

    def require_equations(self, what: str) -> None:
        """Refuse (ScenarioError) a plant FMU where ``what`` (an engine or command) needs
        the plant's equations."""
        if self.plant_fmu is not None:
            me = self.plant_fmu.interface == "me"
            raise ScenarioError(
                f"scenario {self.name!r}: the plant is an FMU ({self.plant_fmu.path.name}); "
                f"{what} needs the plant's equations: a plant FMU runs on the co-simulation "
                "master (ftcf run, ftcf compare --engine cosim)"
                + (
                    ", and a Model Exchange one also in one ODE (ftcf run --engine me)"
                    if me
                    else ""
                )
            )

    def make_plant(self) -> Plant:
        """The plant object (validated parameters and disturbance), with the loop's
        mismatch applied to its parameters."""
        return self.plant_cls(disturbance=self.disturbance, **self.true_parameters)

    def nominal_plant(self) -> Plant:
        """The plant as the scenario states it, without the loop's mismatch: the model a
        controller is designed or tuned on (the baselines' input gain, say)."""
        return self.plant_cls(disturbance=self.disturbance, **self.plant_parameters)

    @property
    def true_parameters(self) -> dict[str, float]:
        """The plant's parameters as the plant runs: the scenario's (or the model's
        defaults) times the factors of ``[loop.mismatch]``."""
        cls = self.plant_cls
        out = {k: self.plant_parameters.get(k, spec.default) for k, spec in cls.PARAMETERS.items()}
        for k, f in self.loop.mismatch.items():
            out[k] *= f
        return out


def _with_fmu_plant(top, pt: _Table, where, sc_name, description, path) -> Scenario:
    """A scenario whose plant is an FMU of the user's: the FMU's variables checked
    against ``[plant.variables]`` and ``[plant.start_values]`` (every problem names the
    file and key, and lists the FMU's outputs or inputs)."""
    from ftcf_fmu.scenario.fmu import (  # deferred: a circle (fmu imports this module)
        plant_fmu_file,
        plant_fmu_start,
        plant_fmu_x_and_u,
        plant_interface,
    )

    fmu, md = plant_fmu_file(pt, path)
    interface, integrator = plant_interface(pt, fmu, md)
    var = {v.name: v for v in md.modelVariables}
    vt = pt.table("variables")
    xs, u = plant_fmu_x_and_u(vt, fmu, md, var)
    vt.finish_allowed({"x", "u", "x0"})
    states = frozenset()
    if interface == "me":  # its continuous states, which x0 may set after initialization
        states = frozenset(
            d.variable.derivative.name for d in md.derivatives if d.variable.derivative
        )
    settable, start, x0, names, x0_states = plant_fmu_start(pt, vt, fmu, var, xs, states)
    n = len(xs)
    pt.finish_allowed({"fmu", "variables", "start_values", "x0", "interface", "integrator"})
    if top.has("disturbance"):
        raise top.error(
            "disturbance",
            "is for built-in plants and plants from equations; a "
            "plant FMU's disturbance is its own",
        )
    for name, v in var.items():  # the FMU's other inputs keep its own start values
        if v.causality == "input" and name != u and name not in start:
            value = v.start if v.start is not None else 0
            start[name] = value in (True, "true") if v.type == "Boolean" else float(value)
    x0_names = tuple(names) if all(name in settable for name in names) else None
    spec = PlantFmu(
        path=fmu.resolve(),
        x=xs,
        u=u,
        start_values=start,
        x0_names=x0_names,
        interface=interface,
        integrator=integrator,
        x0_states=x0_states,
    )
    sc = _rest(
        top,
        where,
        sc_name,
        description,
        path,
        model="fmu",
        cls=None,
        n=n,
        x0=x0,
        params={},
        disturbance=Disturbance.create(n),
        plant_class=None,
    )
    if sc.loop.mismatch:
        raise top.error(
            "loop",
            "mismatch scales a built-in plant's parameters; a plant FMU's "
            "are set in plant.start_values",
        )
    return dataclasses.replace(sc, plant_fmu=spec)


def _equation_plant(pt: _Table) -> type:
    """The plant class of ``[plant] equations`` (with ``[plant.parameters]``), parsed
    safely and checked for the law's structure; every problem names the file and key."""
    from ftcf_fmu.plants.equations import (  # deferred: 7 ms at start-up
        EquationError,
        equation_plant,
    )
    from ftcf_fmu.scenario.equations import (
        check_structure,  # deferred: a circle (equations imports this module)
    )

    eqs = pt.raw("equations")
    if not isinstance(eqs, list) or not eqs or not all(isinstance(e, str) for e in eqs):
        raise pt.error("equations", "expected a non-empty list of strings, x_m' for m = 1..n")
    pp = pt.table("parameters")
    values = {key: pp.number(key) for key in pp.data}
    try:
        cls = equation_plant(eqs, values)
        # b of x_n' = f_n + b u, g_m of x_m' = g_m x_{m+1} + f_m
        cls.INPUT_GAIN, cls.STATE_GAIN = check_structure(cls)
    except EquationError as exc:
        raise pt.error("equations", str(exc)) from None
    return cls


def _plain(value):
    """numpy scalars and arrays as Python numbers and lists, tuples as lists (what TOML
    gives), recursively; anything else unchanged (the reader names what it refuses)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def scenario_from_dict(
    data: dict, *, where: str = "<scenario>", name: str | None = None, path: Path | None = None
) -> Scenario:
    """Build a :class:`Scenario` from parsed TOML, validating every key."""
    top = _Table(data, "", where)
    # Unknown top-level keys first: a misspelt table ([refrence]) is named as unknown,
    # not reported as a missing [reference].
    top.finish_allowed(
        {
            "name",
            "description",
            "plant",
            "disturbance",
            "reference",
            "controller",
            "experiment",
            "claim",
            "baselines",
            "loop",
            "tuning",
        }
    )
    sc_name = top.string("name", name)
    if not sc_name:
        raise top.error("name", "is required when the scenario has no file name")
    description = top.string("description", "")

    pt = top.table("plant", required=True)
    plant_class = None
    if pt.has("fmu"):
        return _with_fmu_plant(top, pt, where, sc_name, description, path)
    if pt.has("equations"):
        if pt.has("model"):
            raise pt.error("model", "a plant has a model or equations, not both")
        model, cls = "equations", _equation_plant(pt)
        plant_class = cls
    else:
        model = pt.string("model", required=True, choices=set(PLANTS))
        cls = PLANTS[model]
    x0 = pt.numbers("x0", required=True)
    x0 = x0 if isinstance(x0, tuple) else (x0,)
    if len(x0) != cls.n:
        raise pt.error("x0", f"has {len(x0)} values, plant {model!r} has order n = {cls.n}")
    pp = pt.table("parameters")
    params = {}
    for key in pp.data:
        if key not in cls.PARAMETERS:
            raise pp.error(key, f"unknown key (allowed here: {', '.join(sorted(cls.PARAMETERS))})")
        params[key] = pp.number(key)
    pt.finish_allowed(
        {"equations", "x0", "parameters"} if plant_class else {"model", "x0", "parameters"}
    )

    dt = top.table("disturbance")
    dist_kw = {k: dt.numbers(k) for k in ("amplitude", "frequency", "phase") if dt.has(k)}
    dt.finish_allowed({"amplitude", "frequency", "phase"})
    try:
        disturbance = Disturbance.create(cls.n, **dist_kw)
    except ParameterError as exc:
        raise dt.error(None, str(exc)) from None
    try:
        cls(disturbance=disturbance, **params)
    except ParameterError as exc:
        raise pp.error(None, str(exc)) from None

    return _rest(
        top,
        where,
        sc_name,
        description,
        path,
        model=model,
        cls=cls,
        n=cls.n,
        x0=x0,
        params=params,
        disturbance=disturbance,
        plant_class=plant_class,
    )


def _rest(
    top, where, sc_name, description, path, *, model, cls, n, x0, params, disturbance, plant_class
) -> Scenario:
    """The tables after ``[plant]`` and ``[disturbance]``: reference, controller,
    experiment, baselines, claim, loop; the Scenario."""
    reference = _reference(top)
    controller, ctable = _controller(top.table("controller"), n)
    controller = _told_the_plant(top, controller, ctable, plant_class, n)
    exp = _experiment(top)
    baselines = _baselines(top.table("baselines"))
    claim = _claim(top)
    loop = _loop(top.table("loop"), n, cls.PARAMETERS if cls is not None else {}, exp)
    return Scenario(
        name=sc_name,
        loop=loop,
        tuning=_tuning(top),
        plant_model=model,
        plant_parameters=params,
        x0=x0,
        disturbance=disturbance,
        reference=reference,
        controller=controller,
        experiment=exp,
        claim=claim,
        description=description,
        path=path,
        plant_class=plant_class,
        controller_table=ctable,
        baselines=baselines,
    )


def _scenario_dir() -> Path:
    return Path(str(files("ftcf_fmu.scenarios")))


#: The packaged scenarios: package data ``ftcf_fmu.scenarios`` (the checkout's
#: ``scenarios/``, mapped by pyproject.toml; ``ftcf_fmu/scenarios`` in a wheel).
SCENARIO_DIR = _scenario_dir()


def packaged_scenarios(*, sweeps: bool = False) -> dict[str, Path]:
    """``{name: path}`` of the packaged scenarios (``ex2_case1``, ...), or with ``sweeps``
    of the packaged sweep files (``scenarios/sweeps``), sorted by name."""
    folder = SCENARIO_DIR / "sweeps" if sweeps else SCENARIO_DIR
    return {p.stem: p for p in sorted(folder.glob("*.toml"))}


def packaged_scenario(name: str, *, sweep: bool = False) -> Path:
    """The packaged scenario (``sweep``: sweep file) called ``name`` (``"ex2_case1"`` or
    ``"ex2_case1.toml"``).

    Raises
    ------
    ScenarioError
        No packaged file has that name; the message lists the names.
    """
    found = packaged_scenarios(sweeps=sweep)
    key = str(name).removesuffix(".toml")
    what = "sweep" if sweep else "scenario"
    if key not in found:
        raise ScenarioError(
            f"{name}: no such {what} file, and no packaged {what} of that name; the "
            f"packaged {what}s are {', '.join(found)} (ftcf scenarios lists them)"
        )
    return found[key]


def scenario_path(path, *, sweep: bool = False) -> Path:
    """``path`` if it names a file, else the packaged scenario (``sweep``: sweep file) of
    that name (a bare name such as ``"ex2_case1"``, no folder in it)."""
    p = Path(path)
    if p.exists() or len(p.parts) != 1:
        return p
    return packaged_scenario(p.name, sweep=sweep)


def set_values(data: dict, values: dict, where: str) -> str:
    """Set ``values`` (``{"table.key": value}``, as fmpy's and fmusim's start values, any
    scenario key: ``controller.c1``, ``plant.parameters.k0``, ``experiment.stop_time``)
    in the parsed TOML ``data``; returns ``where`` naming them, for the messages of the
    validation that follows (which names an unknown key or a wrong type)."""
    for key, value in values.items():
        *tables, name = key.split(".")
        if not name or not all(tables) or not tables:
            raise ScenarioError(
                f"{where}: start value {key!r} is not TABLE.KEY (e.g. controller.c1, "
                "plant.parameters.k0, experiment.stop_time)"
            )
        node = data
        for i, t in enumerate(tables):
            node = node.setdefault(t, {})
            if not isinstance(node, dict):
                raise ScenarioError(
                    f"{where}: start value {key!r}: {'.'.join(tables[: i + 1])} is a value, "
                    "not a table"
                )
        node[name] = value
    if not values:
        return where
    said = ", ".join(f"{k} = {v!r}" for k, v in values.items())
    return f"{where} (with {said})"


def load_scenario(path, *, start_values: dict | None = None) -> Scenario:
    """Read and validate a scenario file, or the packaged scenario of a bare name
    (``load_scenario("ex2_case1")``; :func:`packaged_scenarios`), with ``start_values``
    set in it first (:func:`set_values`).

    Raises
    ------
    ScenarioError
        The file is missing, not TOML, or a key is unknown, mistyped or out of range.
    """
    p = scenario_path(path)
    where = str(p)
    if not p.exists():
        raise ScenarioError(f"{where}: no such scenario file")
    if p.is_dir():
        raise ScenarioError(f"{where}: is a directory, not a scenario file")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{where}: not a UTF-8 text file ({exc.reason})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{where}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ScenarioError(f"{where}: cannot be read: {exc.strerror}") from None
    where = set_values(data, dict(start_values or {}), where)
    return scenario_from_dict(data, where=where, name=p.stem, path=p)


def replace_scenario_text(path, text: str, what: str) -> None:
    """Replace the scenario file ``path`` by ``text``, atomically, and only after the new
    text loads as a scenario; else a ScenarioError naming the problem and ``what`` was
    written (the tuned tables, the tuned gains), the file unchanged."""

    path = Path(path)
    if Path(__file__).resolve().parents[1] in path.resolve().parents:  # ftcf_fmu/
        raise ScenarioError(
            f"{path}: is a scenario inside the installed package, which is never written; "
            f"copy it (cp {path} .) and give the copy ({what} not written)"
        )
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".toml")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConditionWarning)
            try:
                load_scenario(tmp)  # never write a file that does not load
            except FtcfError as exc:
                msg = str(exc).replace(tmp, str(path))
                raise ScenarioError(f"{msg} (in {what}; {path} is unchanged)") from None
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
