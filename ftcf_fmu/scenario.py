"""Scenario files: one closed-loop run, independent of the engine (TOML, read with tomllib).

A scenario names the plant (model, parameters, ``x0``), the disturbances, the
reference, the controller parameters, the experiment and, optionally, the claim
it is checked against. The format is documented in ``docs/scenarios.md``. Every
unknown key and every wrong type is a :class:`~ftcf_fmu.errors.ScenarioError`
that names the file and the key path, e.g.
``scenarios/x.toml: experiment.stop_time: expected a number, got a string ('50')``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ftcf_fmu.core import ControllerParams, Reference
from ftcf_fmu.core.differentiator import MEASUREMENTS
from ftcf_fmu.core.ops import NUMPY
from ftcf_fmu.core.params import LAW_SCALARS, PER_FILTER, PER_STEP
from ftcf_fmu.errors import ParameterError, ScenarioError
from ftcf_fmu.plants import PLANTS, Disturbance, Plant

__all__ = ["Scenario", "load_scenario", "scenario_from_dict", "Claim", "Experiment"]

_NUMBER = "a number"
_NUMBERS = "a number or a list of numbers"


def _typename(v: Any) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return "a list"
    if isinstance(v, (int, float)):
        return "a number"
    return type(v).__name__


class _Table:
    """A TOML table being read, with its key path for error messages."""

    def __init__(self, data: dict, path: str, where: str) -> None:
        self.data = data
        self.path = path
        self.where = where

    def _key(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str | None, msg: str) -> ScenarioError:
        loc = self._key(key) if key else (self.path or "(top level)")
        sep = " " if msg.startswith("= ") else ": "  # "experiment.step = 0 is outside ..."
        return ScenarioError(f"{self.where}: {loc}{sep}{msg}")

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = None) -> Any:
        return self.data.get(key, default)

    def number(self, key: str, default: float | None = None, *, required: bool = False):
        if key not in self.data:
            if required:
                raise self.error(key, f"is required ({_NUMBER})")
            return default
        v = self.raw(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(key, f"expected {_NUMBER}, got {_typename(v)} ({v!r})")
        if not math.isfinite(v):
            raise self.error(key, f"expected a finite number, got {v!r}")
        return float(v)

    def numbers(self, key: str, default=None, *, required: bool = False):
        """A number or a list of numbers (kept as given: float or tuple of floats)."""
        if key not in self.data:
            if required:
                raise self.error(key, f"is required ({_NUMBERS})")
            return default
        v = self.raw(key)
        if isinstance(v, list):
            out = []
            for i, item in enumerate(v, start=1):  # 1-based, as l1[1] and x0[1] everywhere
                if isinstance(item, bool) or not isinstance(item, (int, float)):
                    raise self.error(
                        f"{key}[{i}]", f"expected {_NUMBER}, got {_typename(item)} ({item!r})"
                    )
                if not math.isfinite(item):
                    raise self.error(f"{key}[{i}]", f"expected a finite number, got {item!r}")
                out.append(float(item))
            if not out:
                raise self.error(key, "expected a non-empty list")
            return tuple(out)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(key, f"expected {_NUMBERS}, got {_typename(v)} ({v!r})")
        if not math.isfinite(v):
            raise self.error(key, f"expected a finite number, got {v!r}")
        return float(v)

    def string(self, key: str, default: str | None = None, *, required=False, choices=None):
        if key not in self.data:
            if required:
                raise self.error(key, "is required (a string)")
            return default
        v = self.raw(key)
        if not isinstance(v, str):
            raise self.error(key, f"expected a string, got {_typename(v)} ({v!r})")
        if choices is not None and v not in choices:
            raise self.error(key, f"{v!r} is not one of {sorted(choices)}")
        return v

    def boolean(self, key: str, default: bool | None = None) -> bool | None:
        if key not in self.data:
            return default
        v = self.raw(key)
        if not isinstance(v, bool):
            raise self.error(key, f"expected true or false, got {_typename(v)} ({v!r})")
        return v

    def table(self, key: str, *, required: bool = False) -> _Table:
        if key not in self.data:
            if required:
                raise self.error(key, "is required (a table)")
            return _Table({}, self._key(key), self.where)
        v = self.raw(key)
        if not isinstance(v, dict):
            raise self.error(key, f"expected a table, got {_typename(v)} ({v!r})")
        return _Table(v, self._key(key), self.where)

    def finish_allowed(self, allowed) -> None:
        for key in self.data:
            if key not in allowed:
                raise self.error(key, f"unknown key (allowed here: {', '.join(sorted(allowed))})")


@dataclass(frozen=True)
class PlantFmu:
    """A plant FMU of the user's (``[plant] fmu = ...``): the file, the outputs that are
    ``x_1..x_n`` in order, the input ``u`` drives, and the start values to set (those of
    ``[plant.start_values]``, and ``x0`` through the variables that set ``x(0)``)."""

    path: Path
    x: tuple[str, ...]
    u: str
    start_values: dict[str, float]
    #: the parameters or inputs that set ``x(0)``, one per state (None: the FMU has none)
    x0_names: tuple[str, ...] | None = None
    #: ``"cs"``: its co-simulation interface; ``"me"``: its Model Exchange interface,
    #: integrated between communication points by ``integrator``
    #: (:class:`ftcf_fmu.integrators.Integrator`)
    interface: str = "cs"
    integrator: Any = None

    @property
    def n(self) -> int:
        return len(self.x)


def _finite(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not math.isfinite(v) or isinstance(value, bool):
        raise ParameterError(f"{name} = {value!r} is not a finite number (seconds)")
    return v


def _positive_finite(value, name: str) -> float:
    v = _finite(value, name)
    if v <= 0:
        raise ParameterError(f"{name} = {value!r} is not > 0 (seconds)")
    return v


@dataclass(frozen=True)
class Experiment:
    """Time axis of a run: ``t_k = start_time + k * step``, ``k = 0..steps``."""

    start_time: float = 0.0
    stop_time: float = 50.0
    step: float = 1e-3

    @property
    def steps(self) -> int:
        """Number of communication steps."""
        return int(round((self.stop_time - self.start_time) / self.step))

    def grid(
        self, step: float | None = None, stop_time: float | None = None
    ) -> tuple[float, float, int]:
        """``(t0, h, steps)`` of a run of every engine: ``t_k = t0 + k h``, ``k = 0..steps``,
        with an engine's own ``step`` and ``stop_time`` where given (None: this
        experiment's).

        Raises
        ------
        ParameterError
            ``step`` is not a positive finite number, or ``stop_time`` is not a finite
            number at least one step after the start time.
        """
        h = self.step if step is None else _positive_finite(step, "step")
        t0 = self.start_time
        t_end = self.stop_time if stop_time is None else _finite(stop_time, "stop_time")
        steps = int(round((t_end - t0) / h))
        if steps < 1:
            raise ParameterError(
                f"stop_time = {t_end!r} is not after the start time {t0:g} by one step "
                f"(step {h:g}) at least: give a later stop_time"
            )
        return t0, h, steps


@dataclass(frozen=True)
class Claim:
    """The bound a run is checked against: ``|x1 - xd| < band`` for all ``t >= after``."""

    band: float
    after: float
    source: str = ""


@dataclass(frozen=True)
class Loop:
    """What the loop does between the controller and the plant (``[loop]``).

    Each lives in the loop, not in an FMU (docs/scenarios.md, "The loop"): the
    measurement noise is added to the plant's ``x`` on its way to the controller, the
    saturation clips ``u`` on its way to the plant, the controller period makes the
    controller a sampled one with its ``u`` held between samples (zero-order hold), and
    the mismatch multiplies the plant's parameters (the controller is not told).
    """

    noise_std: tuple[float, ...] = ()
    noise_seed: int = 1
    u_max: float | None = None
    controller_period: float | None = None
    mismatch: dict[str, float] = field(default_factory=dict)

    @property
    def noisy(self) -> bool:
        return any(v > 0 for v in self.noise_std)

    def noise(self, samples: int, n: int) -> np.ndarray:
        """The noise added to ``x`` at each communication point ``t_k``, shape
        (samples, n): white, Gaussian, standard deviations ``noise_std``, from
        ``numpy.random.default_rng(noise_seed)``; the same in every engine."""
        std = np.zeros(n) if not self.noise_std else np.asarray(self.noise_std, dtype=float)
        draws = np.random.default_rng(self.noise_seed).standard_normal((samples, n))
        return draws * std

    def period_steps(self, h: float) -> int:
        """The controller period in communication steps (1: the controller runs every step)."""
        if self.controller_period is None:
            return 1
        return int(round(self.controller_period / h))

    def clip(self, u, ops=NUMPY):
        """``u`` (a float, an array, or with ``ops`` CasADi's symbols) clipped to the
        actuator's ``[-u_max, u_max]``; ``u`` itself without a limit. The loop's one clip:
        ``ops.clip`` (ftcf_fmu/core/ops.py), which c/loop.h writes for the C loops."""
        if self.u_max is None:
            return u
        return ops.clip(u, self.u_max)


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
            raise ScenarioError(
                f"scenario {self.name!r}: the plant is an FMU ({self.plant_fmu.path.name}); "
                f"{what} needs the plant's equations: a plant FMU runs on the co-simulation "
                "master (ftcf run, ftcf compare --engine cosim)"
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
    import dataclasses

    from ftcf_fmu.scenario_fmu import (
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
    settable, start, x0, names = plant_fmu_start(pt, vt, fmu, var, xs)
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
    from ftcf_fmu.equations_check import check_structure
    from ftcf_fmu.plants.equations import EquationError, equation_plant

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


def _controller(tab: _Table, n: int) -> tuple[ControllerParams, dict]:
    kw: dict[str, Any] = {}
    for name in PER_STEP + PER_FILTER:
        v = tab.numbers(name)
        if v is not None:
            kw[name] = v
    for name in LAW_SCALARS:
        v = tab.number(name)
        if v is not None:
            kw[name] = v
    for name, choices in (
        ("observer_init", ("state", "zero")),
        ("filter_init", ("vartheta", "zero")),
    ):
        v = tab.string(name, choices=choices)
        if v is not None:
            kw[name] = v
    for name in ("observers", "compensation"):
        v = tab.boolean(name)
        if v is not None:
            kw[name] = v
    v = tab.string("measurement", choices=MEASUREMENTS)
    if v is not None:
        kw["measurement"] = v
    if tab.has("differentiator"):  # docs/law.md §9: [controller.differentiator]
        dt = tab.table("differentiator")
        diff = {}
        for name in ("order", "lipschitz", "bandwidth", "degree"):
            dv = dt.number(name)
            if dv is not None:
                diff[name] = int(dv) if name == "order" and float(dv).is_integer() else dv
        dt.finish_allowed({"order", "lipschitz", "bandwidth", "degree"})
        kw["differentiator"] = diff
    fz = tab.table("fuzzy")
    centres = fz.numbers("centres")
    if centres is not None:
        kw["centres"] = centres if isinstance(centres, tuple) else (centres,)
    width = fz.number("width")
    if width is not None:
        kw["width"] = width
    fz.finish_allowed({"centres", "width"})
    tab.finish_allowed(
        set(PER_STEP + PER_FILTER)
        | {
            *LAW_SCALARS,
            "observer_init",
            "filter_init",
            "fuzzy",
            "observers",
            "compensation",
            "measurement",
            "differentiator",
        }
    )
    try:
        params = ControllerParams(n=n, **kw)
    except ParameterError as exc:
        raise tab.error(None, str(exc)) from None
    return params, dict(kw)


_BASELINE_KEYS = {
    "pid": (("kp", "ki", "kd"), ("u_max",), ()),
    "adrc": (("b0", "w_cl"), ("k_eso",), ("feedforward",)),
}


def _baselines(tab: _Table) -> dict:
    """``[baselines.pid]`` (kp, ki, kd, u_max) and ``[baselines.adrc]`` (b0, w_cl, k_eso,
    feedforward): the tuned gains of the comparison baselines (docs/comparison.md)."""
    from ftcf_fmu.baselines import AdrcParams, PidParams

    out = {}
    for kind, (required, optional, flags) in _BASELINE_KEYS.items():
        if not tab.has(kind):
            continue
        t = tab.table(kind)
        kw = {k: t.number(k, required=True) for k in required}
        kw.update({k: t.number(k) for k in optional if t.has(k)})
        kw.update({k: t.boolean(k) for k in flags if t.has(k)})
        t.finish_allowed(set(required) | set(optional) | set(flags) | {"bandwidth", "note"})
        try:
            out[kind] = (PidParams if kind == "pid" else AdrcParams)(**kw)
        except ParameterError as exc:
            raise t.error(None, str(exc)) from None
    tab.finish_allowed(set(_BASELINE_KEYS))
    return out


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
    rt = top.table("reference", required=True)
    kind = rt.string("kind", "sine", choices={"sine", "cosine", "constant"})
    ref_kw = {k: rt.number(k) for k in ("amplitude", "frequency", "phase", "offset") if rt.has(k)}
    rt.finish_allowed({"kind", "amplitude", "frequency", "phase", "offset"})
    try:
        reference = Reference(kind, **ref_kw)
    except ParameterError as exc:
        raise rt.error(None, str(exc)) from None

    controller, ctable = _controller(top.table("controller"), n)
    b = getattr(plant_class, "INPUT_GAIN", 1.0)
    if b != 1.0:  # a plant from equations with x_n' = f_n + b u: the law is told b
        if "input_gain" in ctable and abs(ctable["input_gain"] - b) > 1e-12 * b:
            raise top.error(
                "controller",
                f"input_gain = {ctable['input_gain']:g}, but the "
                f"plant's equations have b = {b:g}; drop it (it is set from the "
                "equations) or make the equations say so",
            )
        import dataclasses

        controller = dataclasses.replace(controller, input_gain=b)
    g = getattr(plant_class, "STATE_GAIN", None)
    if g is not None and any(v != 1.0 for v in g):  # x_m' = g_m x_{m+1} + f_m: told g
        import dataclasses

        if "state_gain" in ctable:
            told = np.broadcast_to(np.asarray(ctable["state_gain"], dtype=float), (n - 1,))
            if np.any(np.abs(told - np.array(g)) > 1e-12 * np.abs(g)):
                raise top.error(
                    "controller",
                    f"state_gain = {list(map(float, told))}, but "
                    f"the plant's equations have g = {list(g)}; drop it (it is "
                    "set from the equations) or make the equations say so",
                )
        controller = dataclasses.replace(controller, state_gain=g)

    et = top.table("experiment")
    exp = Experiment(
        start_time=et.number("start_time", 0.0),
        stop_time=et.number("stop_time", 50.0),
        step=et.number("step", 1e-3),
    )
    et.finish_allowed({"start_time", "stop_time", "step"})
    if not exp.step > 0:
        raise et.error("step", f"= {exp.step:g} is outside (0, inf)")
    if not exp.stop_time > exp.start_time:
        raise et.error(
            "stop_time", f"= {exp.stop_time:g} must be greater than start_time = {exp.start_time:g}"
        )
    k = (exp.stop_time - exp.start_time) / exp.step
    if abs(k - round(k)) > 1e-6 * max(1.0, k):
        raise et.error(
            "step",
            f"= {exp.step:g} does not divide the horizon {exp.stop_time - exp.start_time:g} "
            "into a whole number of steps",
        )

    baselines = _baselines(top.table("baselines"))

    claim = None
    if top.has("claim"):
        ct = top.table("claim")
        band = ct.number("band", required=True)
        after = ct.number("after", required=True)
        source = ct.string("source", "")
        ct.finish_allowed({"band", "after", "source"})
        if not band > 0:
            raise ct.error("band", f"= {band:g} is outside (0, inf)")
        claim = Claim(band, after, source)
    loop = _loop(top.table("loop"), n, cls.PARAMETERS if cls is not None else {}, exp)
    return Scenario(
        name=sc_name,
        loop=loop,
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


def _loop(lt: _Table, n: int, parameters: dict, exp: Experiment) -> Loop:
    """``[loop]``: noise_std (one number or one per state, >= 0), noise_seed (an integer
    >= 0), u_max (> 0), controller_period (a whole number >= 1 of steps), and the table
    ``mismatch`` (plant parameter -> factor > 0)."""
    lt.finish_allowed({"noise_std", "noise_seed", "u_max", "controller_period", "mismatch"})
    std = lt.numbers("noise_std", ())
    if isinstance(std, float):
        std = (std,) * n
    if std and len(std) != n:
        raise lt.error("noise_std", f"has {len(std)} values, the plant has order n = {n}")
    for i, v in enumerate(std, start=1):
        if v < 0:
            raise lt.error(f"noise_std[{i}]", f"= {v:g} is outside [0, inf)")
    seed = lt.raw("noise_seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise lt.error("noise_seed", f"expected an integer >= 0, got {seed!r}")
    u_max = lt.number("u_max")
    if u_max is not None and not u_max > 0:
        raise lt.error("u_max", f"= {u_max:g} is outside (0, inf)")
    period = lt.number("controller_period")
    if period is not None:
        k = period / exp.step
        if not period > 0 or k < 1 - 1e-9 or abs(k - round(k)) > 1e-6 * max(1.0, k):
            raise lt.error(
                "controller_period",
                f"= {period:g} is not a whole number (>= 1) of experiment.step = {exp.step:g}",
            )
    mt = lt.table("mismatch")
    mismatch = {}
    for key in mt.data:
        if key not in parameters:
            allowed = ", ".join(sorted(parameters)) or "none: this plant has no parameters"
            raise mt.error(key, f"unknown key (allowed here: {allowed})")
        f = mt.number(key)
        if not f > 0:
            raise mt.error(key, f"= {f:g} is outside (0, inf) (a factor on the parameter)")
        mismatch[key] = f
    return Loop(
        noise_std=tuple(std),
        noise_seed=seed,
        u_max=u_max,
        controller_period=period,
        mismatch=mismatch,
    )


def _scenario_dir() -> Path:
    from importlib.resources import files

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


def load_scenario(path) -> Scenario:
    """Read and validate a scenario file, or the packaged scenario of a bare name
    (``load_scenario("ex2_case1")``; :func:`packaged_scenarios`).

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
    return scenario_from_dict(data, where=where, name=p.stem, path=p)


def replace_scenario_text(path, text: str, what: str) -> None:
    """Replace the scenario file ``path`` by ``text``, atomically, and only after the new
    text loads as a scenario; else a ScenarioError naming the problem and ``what`` was
    written (the tuned tables, the tuned gains), the file unchanged."""
    import os
    import tempfile
    import warnings

    from ftcf_fmu.errors import ConditionWarning, FtcfError

    path = Path(path)
    if Path(__file__).resolve().parent in path.resolve().parents:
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
