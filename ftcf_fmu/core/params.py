"""Validated parameters of the law (docs/law.md §3).

Every condition of docs/law.md is checked once, here, when the parameters are
built; the fast tier of :mod:`ftcf_fmu.core.law` then runs without checks.
A value outside its range raises :class:`~ftcf_fmu.errors.ParameterError`
naming the parameter, its value and the range, e.g.
``alpha1[1] = 1.2 is outside (0.5, 1)``. Indices are the paper's step index
``m`` (1-based). A condition that the paper's own examples break gives a
:class:`~ftcf_fmu.errors.ConditionWarning` instead (docs/law.md §6.7).

Defaults are the values of the paper's Example 2 case 1 (the default scenario),
plus our choices where the paper gives none:

============  ===========  ===============================================
name          default      meaning (paper symbol)
============  ===========  ===============================================
l1            0.15         l_{m,1}, proportional gain; proof wants > 1
l2            8.0          l_{m,2}, gain of sig^gamma1 (finite-time term)
l3            4.0          l_{m,3}, gain of sig^gamma2 (fixed-time term)
r1            0.2          r_{m,1}, adaptation gain
varsigma      0.2          ς_m, observer gain
epsilon       0.1          ϵ, smoothing constant of the cancellation term
gamma1        0.7          γ1, 0 < γ1 < 1
gamma2        1.6          γ2 > 1
c1            20.0         c_{m,1}, command-filter gain (ours, docs/filter-gains.md)
c2            100.0        c_{m,2}, command-filter gain (ours, docs/filter-gains.md)
eta           0.4          η_m, 0 < η < 1
alpha1        0.6          α_{m,1}, 0.5 < α < 1
alpha2        1.1          α_{m,2}, 1 < α < 1 + p
p             0.25         p, "a small positive constant" bounding α_{m,2}
centres       -2..2 (5)    fuzzy rule centres (docs/law.md §6.4)
width         1.0          fuzzy membership width b (docs/law.md §6.4)
theta_hat0    0.0          θ̂_m(0), every weight (docs/law.md §6.5)
input_gain    1.0          b > 0 of x_n' = f_n + b u (ours: u = ϑ_n / b, docs/law.md §1)
state_gain    1.0          g_m > 0 of x_m' = g_m x_{m+1} + f_m, m = 1..n-1 (ours, docs/law.md §1)
u_max         inf          the actuator's limit told to the law: u = sat(ϑ_n / b) (ours, §8)
observer_init "state"      ξ_m(0) = x_m(0), so Â_m(0) = 0 ("zero": ξ(0) = 0)
filter_init   "vartheta"   z_{m,1}(0) = ϑ_m(0), z_{m,2}(0) = 0 ("zero": both 0)
observers     True         disturbance observers (19) on; False: Â_m = 0
compensation  True         compensation signals (22) on; False: ψ_m = 0
measurement   "state"      what the law measures: x_1..x_n, or ``"output"`` y = x_1 only
differentiator None        with ``"output"``: the differentiator's parameters (§9)
============  ===========  ===============================================

``observers`` and ``compensation`` exist for the comparisons (docs/comparison.md) (the
paper's law with a block removed); ``l3 = 0`` is the finite-time law (74) and
``l2 = l3 = 0`` an asymptotic one. ``ControllerParams.variant`` names them.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, fields

import numpy as np

from ftcf_fmu.core.differentiator import MEASUREMENTS, DifferentiatorParams
from ftcf_fmu.core.fuzzy import FuzzySystem
from ftcf_fmu.errors import ConditionWarning, ParameterError

__all__ = [
    "ControllerParams",
    "DEFAULTS",
    "LAW_SCALARS",
    "PER_STEP",
    "PER_FILTER",
    "RANGES",
    "SCALARS",
]

#: Parameters with one value per step m = 1..n.
PER_STEP = ("l1", "l2", "l3", "r1", "varsigma")
#: Parameters with one value per m = 1..n-1: the command filters', and the plant's state
#: gains ``g_m`` of ``x_m' = g_m x_{m+1} + f_m`` (docs/law.md §1).
PER_FILTER = ("c1", "c2", "eta", "alpha1", "alpha2", "state_gain")
#: Scalar parameters of the law.
SCALARS = ("epsilon", "gamma1", "gamma2", "p", "width", "theta_hat0", "input_gain", "u_max")
#: The scalar numbers of the law a scenario's [controller], the controller FMU and its
#: start values name directly (``width`` is the fuzzy table's).
LAW_SCALARS = ("epsilon", "gamma1", "gamma2", "p", "theta_hat0", "input_gain", "u_max")

DEFAULTS: dict[str, object] = {
    "l1": 0.15,
    "l2": 8.0,
    "l3": 4.0,
    "r1": 0.2,
    "varsigma": 0.2,
    "epsilon": 0.1,
    "gamma1": 0.7,
    "gamma2": 1.6,
    "c1": 20.0,
    "c2": 100.0,
    "eta": 0.4,
    "alpha1": 0.6,
    "alpha2": 1.1,
    "p": 0.25,
    "centres": (-2.0, -1.0, 0.0, 1.0, 2.0),
    "width": 1.0,
    "theta_hat0": 0.0,
    "input_gain": 1.0,
    "state_gain": 1.0,
    "u_max": math.inf,
    "observer_init": "state",
    "filter_init": "vartheta",
    "observers": True,
    "compensation": True,
    "measurement": "state",
    "differentiator": None,
}

_OBSERVER_INITS = ("state", "zero")
_FILTER_INITS = ("vartheta", "zero")


def _fmt(v: float) -> str:
    return f"{v:g}"


def _interval(lo, hi, lo_open=True, hi_open=True) -> str:
    left = "(" if lo_open else "["
    right = ")" if hi_open else "]"
    lo_s = "-inf" if lo == -math.inf else _fmt(lo)
    hi_s = "inf" if hi == math.inf else _fmt(hi)
    return f"{left}{lo_s}, {hi_s}{right}"


def _label(name: str, i: int | None, base: int) -> str:
    return name if i is None else f"{name}[{i + base}]"


#: The allowed interval of every numeric parameter: (name, lo, hi, lo_open, hi_open).
#: ``hi = None`` stands for ``1 + p`` (the command filter's alpha_{m,2} < 1 + p).
#: The one table of ranges: :class:`ControllerParams` checks it, and the native FMU's
#: generated C checks the same table (``ftcf_fmu.fmu.native``).
RANGES: tuple[tuple[str, float, float | None, bool, bool], ...] = (
    # Law (20), (32), (42), (52).
    ("l1", 0.0, math.inf, True, True),
    ("l2", 0.0, math.inf, False, True),
    ("l3", 0.0, math.inf, False, True),
    ("r1", 0.0, math.inf, True, True),
    ("varsigma", 0.0, math.inf, True, True),
    ("epsilon", 0.0, math.inf, True, True),
    ("gamma1", 0.0, 1.0, True, True),
    ("gamma2", 1.0, math.inf, True, True),
    # Command filter (10).
    ("p", 0.0, math.inf, True, True),
    ("c1", 0.0, math.inf, True, True),
    ("c2", 0.0, math.inf, True, True),
    ("eta", 0.0, 1.0, True, True),
    ("alpha1", 0.5, 1.0, True, True),
    ("alpha2", 1.0, None, True, True),
    ("theta_hat0", -math.inf, math.inf, True, True),
    # The input gain b of the last channel (ours, docs/law.md §1).
    ("input_gain", 0.0, math.inf, True, True),
    # The state gains g_m of x_m' = g_m x_{m+1} + f_m (ours, docs/law.md §1).
    ("state_gain", 0.0, math.inf, True, True),
    # The actuator's limit |u| <= u_max told to the law (ours, docs/law.md §8); inf: none.
    ("u_max", 0.0, math.inf, True, False),
)


def _range_problems(name, arr, lo, hi, *, lo_open=True, hi_open=True, base=1, scalar=False):
    """Messages for every entry of ``arr`` outside the interval (empty if none)."""
    out = []
    flat = np.atleast_1d(arr)
    for i, v in enumerate(flat):
        ok_lo = v > lo if lo_open else v >= lo
        ok_hi = v < hi if hi_open else v <= hi
        finite = np.isfinite(v) or (v == hi == math.inf and not hi_open)  # u_max = inf
        if not (finite and ok_lo and ok_hi):
            label = _label(name, None if scalar else i, base)
            out.append(
                f"{label} = {_fmt(float(v))} is outside {_interval(lo, hi, lo_open, hi_open)}"
            )
    return out


def _vector(name: str, value, length: int, base: int) -> np.ndarray:
    """A per-step or per-filter parameter: a scalar (broadcast) or a list of ``length``."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} = {value!r} must be a number or a list of numbers") from None
    if arr.ndim == 0:
        arr = np.full(length, float(arr))
    elif arr.ndim != 1 or arr.size != length:
        what = "steps m = 1..n" if base == 1 else "filters m = 1..n-1"
        raise ParameterError(
            f"{name} has {arr.size} values, expected 1 or {length} (one per {what})"
        )
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


def _scalar(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterError(f"{name} = {value!r} must be a number")
    return float(value)


def law_size(n: int, g: int, order: int | None = None) -> int:
    """Length of the flat controller state (:mod:`ftcf_fmu.core.law`'s docstring):
    ``2(n-1) + 2n + n g``, and ``order + 1`` differentiator states for the law on the
    output (docs/law.md §9). The one formula the law, its generated C and the FMUs read
    (here, with the parameters that size it, so the law imports this module and not the
    other way round)."""
    return 2 * (n - 1) + 2 * n + n * g + (0 if order is None else order + 1)


@dataclass(frozen=True, eq=False)
class ControllerParams:
    """Parameters of the law for a strict-feedback plant of order ``n``.

    Per-step parameters (``l1, l2, l3, r1, varsigma``) take a scalar, used for
    every step, or a list of ``n`` values; per-filter parameters
    (``c1, c2, eta, alpha1, alpha2``, and the plant's ``state_gain``) a scalar or a
    list of ``n - 1``. See the
    module docstring for the defaults and their meaning.

    Raises
    ------
    ParameterError
        A value outside its range, with the parameter, value and range named.

    Warns
    -----
    ConditionWarning
        ``l1[m] <= 1`` (the proof's condition; the paper's own examples use 0.15),
        or ``l2``/``l3`` equal to 0 (the law is then not fixed-time: ``l3 = 0`` is
        the finite-time law (74), ``l2 = l3 = 0`` an asymptotic one).
    """

    n: int = 2
    l1: object = DEFAULTS["l1"]
    l2: object = DEFAULTS["l2"]
    l3: object = DEFAULTS["l3"]
    r1: object = DEFAULTS["r1"]
    varsigma: object = DEFAULTS["varsigma"]
    epsilon: float = DEFAULTS["epsilon"]
    gamma1: float = DEFAULTS["gamma1"]
    gamma2: float = DEFAULTS["gamma2"]
    c1: object = DEFAULTS["c1"]
    c2: object = DEFAULTS["c2"]
    eta: object = DEFAULTS["eta"]
    alpha1: object = DEFAULTS["alpha1"]
    alpha2: object = DEFAULTS["alpha2"]
    p: float = DEFAULTS["p"]
    centres: object = DEFAULTS["centres"]
    width: float = DEFAULTS["width"]
    theta_hat0: float = DEFAULTS["theta_hat0"]
    input_gain: float = DEFAULTS["input_gain"]
    state_gain: object = DEFAULTS["state_gain"]
    u_max: float = DEFAULTS["u_max"]
    observer_init: str = DEFAULTS["observer_init"]
    filter_init: str = DEFAULTS["filter_init"]
    observers: bool = DEFAULTS["observers"]
    compensation: bool = DEFAULTS["compensation"]
    measurement: str = DEFAULTS["measurement"]
    differentiator: object = DEFAULTS["differentiator"]
    fuzzy: FuzzySystem = field(init=False, repr=False)
    beta1: np.ndarray = field(init=False, repr=False)
    beta2: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        n = self.n
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ParameterError(f"n = {n!r} must be an integer >= 1 (the plant order)")
        set_(self, "n", int(n))
        for name in PER_STEP:
            set_(self, name, _vector(name, getattr(self, name), n, 1))
        for name in PER_FILTER:
            set_(self, name, _vector(name, getattr(self, name), n - 1, 1))
        for name in SCALARS:
            set_(self, name, _scalar(name, getattr(self, name)))

        # Every value outside its range is named, not only the first.
        problems = []
        for name, lo, hi, lo_open, hi_open in RANGES:
            if hi is None:
                hi = 1.0 + self.p
            problems += _range_problems(
                name,
                getattr(self, name),
                lo,
                hi,
                lo_open=lo_open,
                hi_open=hi_open,
                scalar=name in SCALARS,
            )
        if self.observer_init not in _OBSERVER_INITS:
            problems.append(
                f"observer_init = {self.observer_init!r} is not one of {_OBSERVER_INITS}"
            )
        if self.filter_init not in _FILTER_INITS:
            problems.append(f"filter_init = {self.filter_init!r} is not one of {_FILTER_INITS}")
        for name in ("observers", "compensation"):
            v = getattr(self, name)
            if not isinstance(v, (bool, np.bool_)):
                problems.append(f"{name} = {v!r} must be true or false")
        try:
            fuzzy = FuzzySystem(self.centres, self.width)
        except ParameterError as exc:
            problems.append(str(exc))
        problems += self._measurement()
        if problems:
            raise ParameterError("; ".join(problems))
        for name in ("observers", "compensation"):
            set_(self, name, bool(getattr(self, name)))
        set_(self, "fuzzy", fuzzy)
        set_(self, "centres", self.fuzzy.centres)
        beta1 = 2.0 * self.alpha1 - 1.0
        beta2 = 2.0 * self.alpha2 - 1.0
        beta1.setflags(write=False)
        beta2.setflags(write=False)
        set_(self, "beta1", beta1)
        set_(self, "beta2", beta2)
        self._warn_conditions()

    def _measurement(self) -> list[str]:
        """Check ``measurement`` and make ``differentiator`` a DifferentiatorParams (for
        ``"output"``; None for ``"state"``). Returns the problems found."""
        if self.measurement not in MEASUREMENTS:
            return [f"measurement = {self.measurement!r} is not one of {MEASUREMENTS}"]
        d = self.differentiator
        if self.measurement == "state":
            if d is not None:
                return [
                    "differentiator parameters are given but measurement = 'state' (the "
                    "differentiator runs with measurement = 'output' only)"
                ]
            return []
        if isinstance(d, DifferentiatorParams):
            d = d.as_dict()
        if d is None:
            d = {}
        if not isinstance(d, dict):
            return [
                f"differentiator = {d!r} must be a table of order, lipschitz, bandwidth, degree"
            ]
        allowed = {"order", "lipschitz", "bandwidth", "degree"}
        if set(d) - allowed:
            return [
                f"unknown differentiator parameter(s) {sorted(set(d) - allowed)}; allowed: "
                f"{sorted(allowed)}"
            ]
        try:
            object.__setattr__(self, "differentiator", DifferentiatorParams(n=self.n, **d))
        except ParameterError as exc:
            return [str(exc)]
        return []

    def _warn_conditions(self) -> None:
        for i, v in enumerate(self.l1):
            if v <= 1.0:
                # psi_n is identically 0 (psi_n' = -l psi_n from 0): no decay to warn of.
                decay = (
                    f"psi[{i + 1}] decays only at about {_fmt(v)} 1/s"
                    if i < self.n - 1
                    else f"kappa[{i + 1}] converges more slowly"
                )
                warnings.warn(
                    f"l1[{i + 1}] = {_fmt(v)} is not > 1 as the proof of Theorem 1 requires; "
                    f"the law runs, but {decay} (docs/law.md §6.7)",
                    ConditionWarning,
                    stacklevel=4,
                )
        for name, meaning in (("l2", "finite-time"), ("l3", "fixed-time")):
            for i, v in enumerate(getattr(self, name)):
                if v == 0.0:
                    warnings.warn(
                        f"{name}[{i + 1}] = 0: the {meaning} term of step {i + 1} is off, "
                        "the law is no longer fixed-time (the paper asks for > 0)",
                        ConditionWarning,
                        stacklevel=4,
                    )

    # ------------------------------------------------------------------ helpers
    @property
    def g(self) -> int:
        """Number of fuzzy rules."""
        return self.fuzzy.g

    @property
    def variant(self) -> str:
        """Which law these parameters give: ``"fixed-time"`` (the paper's),
        ``"finite-time"`` (every ``l3 = 0``, (74)), ``"asymptotic"`` (every
        ``l2 = l3 = 0``), with ``", no observers"`` / ``", no compensation"`` appended."""
        if not np.any(self.l3) and not np.any(self.l2):
            name = "asymptotic"
        elif not np.any(self.l3):
            name = "finite-time"
        else:
            name = "fixed-time"
        if not self.observers:
            name += ", no observers"
        if not self.compensation:
            name += ", no compensation"
        return name

    @property
    def state_size(self) -> int:
        """Length of the flat controller-state vector (see :mod:`ftcf_fmu.core.law`)."""
        order = self.differentiator.order if self.measurement == "output" else None
        return law_size(self.n, self.g, order)

    def as_dict(self) -> dict[str, object]:
        """Plain-Python view of the init arguments (lists for arrays)."""
        out: dict[str, object] = {}
        for f in fields(self):
            if not f.init:
                continue
            v = getattr(self, f.name)
            if isinstance(v, DifferentiatorParams):
                v = v.as_dict()
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out

    def replace(self, **changes) -> ControllerParams:
        """A new, validated parameter set with ``changes`` applied."""
        kw = self.as_dict()
        unknown = set(changes) - set(kw)
        if unknown:
            raise ParameterError(
                f"unknown controller parameter(s) {sorted(unknown)}; allowed: {sorted(kw)}"
            )
        kw.update(changes)
        return ControllerParams(**kw)
