"""The tables of a scenario file, one by one: the typed access to a TOML table
(:class:`_Table`, whose errors name the file and the key path) and the parts of a
:class:`~ftcf_fmu.scenario.Scenario` that stand on their own, each with its table's
parser: the experiment, the claim, the loop (``[loop]``), the controller's parameters,
the baselines, the reference, and a user's plant FMU's record. :mod:`ftcf_fmu.scenario`
assembles them (and re-exports the classes: import them from there).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ftcf_fmu.core import ControllerParams, Reference
from ftcf_fmu.core.differentiator import MEASUREMENTS
from ftcf_fmu.core.ops import NUMPY
from ftcf_fmu.core.params import LAW_SCALARS, PER_FILTER, PER_STEP
from ftcf_fmu.core.reference import REFERENCE_KINDS
from ftcf_fmu.errors import ParameterError, ScenarioError

__all__ = ["Claim", "Experiment", "Loop", "PlantFmu"]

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
    #: (:class:`ftcf_fmu.scenario.integrators.Integrator`)
    interface: str = "cs"
    integrator: Any = None
    #: ``x0`` of a Model Exchange FMU whose x are continuous states without start
    #: values: ``(state, value)`` set after its initialization, as the probe sets them
    x0_states: tuple[tuple[str, float], ...] = ()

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
class TuningBudget:
    """``[tuning]``: the actuator budget ``ftcf fair-tune`` keeps every candidate within,
    on every scenario: ``peak_u`` bounds ``max |u|``, ``tv_u`` the total variation of
    ``u`` (its chattering); None: not stated (docs/own-plant.md, "Tune it")."""

    peak_u: float | None = None
    tv_u: float | None = None

    @property
    def stated(self) -> bool:
        return self.peak_u is not None or self.tv_u is not None


def _tuning(top) -> TuningBudget:
    """``[tuning]``, or the budget stated nowhere."""
    tt = top.table("tuning")
    budget = TuningBudget(tt.number("peak_u"), tt.number("tv_u"))
    tt.finish_allowed({"peak_u", "tv_u"})
    for key in ("peak_u", "tv_u"):
        v = getattr(budget, key)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise tt.error(key, f"= {v:g} is outside (0, inf)")
    return budget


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
    from ftcf_fmu.baselines import AdrcParams, PidParams  # deferred: 1 ms at start-up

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


def _reference(top) -> Reference:
    """``[reference]``."""
    rt = top.table("reference", required=True)
    kind = rt.string("kind", "sine", choices=set(REFERENCE_KINDS))
    ref_kw = {k: rt.number(k) for k in ("amplitude", "frequency", "phase", "offset") if rt.has(k)}
    rt.finish_allowed({"kind", "amplitude", "frequency", "phase", "offset"})
    try:
        reference = Reference(kind, **ref_kw)
    except ParameterError as exc:
        raise rt.error(None, str(exc)) from None
    return reference


def _told_the_plant(top, controller, ctable: dict, plant_class, n: int):
    """The law told a plant from equations' input gain ``b`` and state gains ``g``
    (``[controller]`` may repeat them, not contradict them)."""
    told = {}
    b = getattr(plant_class, "INPUT_GAIN", 1.0)
    if b != 1.0:  # a plant from equations with x_n' = f_n + b u: the law is told b
        told["input_gain"] = (b, f"b = {b:g}")
    g = getattr(plant_class, "STATE_GAIN", None)
    if g is not None and any(v != 1.0 for v in g):  # x_m' = g_m x_{m+1} + f_m: told g
        told["state_gain"] = (g, f"g = {list(g)}")
    for key, (value, text) in told.items():
        if key in ctable:
            given = np.broadcast_to(np.asarray(ctable[key], dtype=float), np.shape(value))
            if np.any(np.abs(given - np.asarray(value)) > 1e-12 * np.abs(value)):
                shown = f"{float(given):g}" if given.ndim == 0 else str(list(map(float, given)))
                raise top.error(
                    "controller",
                    f"{key} = {shown}, but the plant's equations have {text}; drop it (it "
                    "is set from the equations) or make the equations say so",
                )
        controller = dataclasses.replace(controller, **{key: value})
    return controller


def _experiment(top) -> Experiment:
    """``[experiment]``: a horizon of whole steps."""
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
    return exp


def _claim(top) -> Claim | None:
    """``[claim]``, or None."""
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
    return claim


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
