"""The one law, the plants and the reference traced into CasADi and emitted as C.

Nothing here re-writes the law: :meth:`ftcf_fmu.core.law.Law.rhs`,
:meth:`Law.initial_state`, :meth:`plants.base.Plant.rhs` and
:meth:`ftcf_fmu.core.reference.Reference.evaluate` run on numpy object arrays of
``casadi.SX`` symbols, with the :mod:`ftcf_fmu.core.ops` backend :data:`CASADI`
(sign and the max-reduction as CasADi functions, object-typed array creation).
CasADi's code generator then writes standalone C (libm only, no CasADi runtime)
that the native FMUs compile (``ftcf_fmu.fmu.native.build``).

Every parameter is an input of the generated functions, in the order of
:func:`ftcf_fmu.core.law.value_layout` (controller), :func:`plant_layout` and
:data:`REFERENCE_LAYOUT`; only the structural sizes (the order ``n``, the number of
fuzzy rules ``g``) are fixed when the C is generated. Python ``if``s would be frozen
at tracing time, so the law's switches are 0/1 gains (``Law.from_values``).

Needs CasADi (a dependency of ftcf-fmu, used at build time only); importing this
module without it raises ImportError with a hint.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

try:
    import casadi as ca
except ImportError as exc:  # pragma: no cover - the native extra installs it
    raise ImportError("the native FMUs are generated with CasADi: pip install casadi") from exc

from ftcf_fmu import plants
from ftcf_fmu.core.law import Law, hold_step, law_size, output_vector, value_layout
from ftcf_fmu.core.loop import closed_loop, rk4_step
from ftcf_fmu.core.params import PER_FILTER, PER_STEP
from ftcf_fmu.core.reference import REFERENCE_KINDS, REFERENCE_LAYOUT, Reference

__all__ = [
    "CASADI",
    "REFERENCE_LAYOUT",
    "controller_functions",
    "generate_c",
    "hold_functions",
    "loop_functions",
    "plant_functions",
    "rk4_parts_function",
    "plant_layout",
    "reference_functions",
]


class Sym:
    """One ``casadi.SX`` scalar as a plain Python number-like object.

    numpy object arrays of these run numpy's element-wise object loops (``+``, ``*``,
    ``**``, ``abs``, ``exp``, ``sin``, ``cumsum``, ``einsum``...). A bare SX would not
    do: its ``__array_ufunc__`` takes over any operation it meets and turns object
    arrays into CasADi matrices.
    """

    __slots__ = ("x",)

    def __init__(self, x) -> None:
        self.x = x

    @staticmethod
    def _v(other):
        if isinstance(other, Sym):
            return other.x
        if isinstance(other, (int, float, np.floating, np.integer)):
            return float(other)
        return None

    def _bin(self, other, op):
        v = Sym._v(other)
        return NotImplemented if v is None else Sym(op(self.x, v))

    def _rbin(self, other, op):
        v = Sym._v(other)
        return NotImplemented if v is None else Sym(op(v, self.x))

    def __add__(self, o):
        return self._bin(o, lambda a, b: a + b)

    def __radd__(self, o):
        return self._rbin(o, lambda a, b: a + b)

    def __sub__(self, o):
        return self._bin(o, lambda a, b: a - b)

    def __rsub__(self, o):
        return self._rbin(o, lambda a, b: a - b)

    def __mul__(self, o):
        return self._bin(o, lambda a, b: a * b)

    def __rmul__(self, o):
        return self._rbin(o, lambda a, b: a * b)

    def __truediv__(self, o):
        return self._bin(o, lambda a, b: a / b)

    def __rtruediv__(self, o):
        return self._rbin(o, lambda a, b: a / b)

    def __pow__(self, o):
        return self._bin(o, lambda a, b: a**b)

    def __rpow__(self, o):
        return self._rbin(o, lambda a, b: a**b)

    def __neg__(self):
        return Sym(-self.x)

    def __pos__(self):
        return self

    def __abs__(self):
        return Sym(ca.fabs(self.x))

    def exp(self):
        return Sym(ca.exp(self.x))

    def sin(self):
        return Sym(ca.sin(self.x))

    def cos(self):
        return Sym(ca.cos(self.x))

    def sqrt(self):
        return Sym(ca.sqrt(self.x))

    def log(self):
        return Sym(ca.log(self.x))

    def __bool__(self):
        raise TypeError("a traced law cannot branch on a symbol (use a 0/1 gain)")


_sign = np.frompyfunc(lambda a: Sym(ca.sign(a.x)), 1, 1)
_fmax = np.frompyfunc(lambda a, b: Sym(ca.fmax(a.x, b.x)), 2, 1)
# The clip of ftcf_fmu.core.ops.CLIP_RULE: two selects (CasADi adds a zero to the branch
# taken, so -0 reads +0 and a NaN, which no comparison selects, stays NaN).
_clip = np.frompyfunc(lambda a, m: Sym(_select_clip(a.x, Sym._v(m))), 2, 1)


def _select_clip(u, m):
    return ca.if_else(u < -m, -m, ca.if_else(u > m, m, u))


def _equation_functions() -> dict:
    """The functions a plant from equations may call, element by element on arrays of
    :class:`Sym` (and numbers), for tracing it (plants/equations.py)."""
    from ftcf_fmu.plants.equations import FUNCTIONS  # deferred: 6 ms at start-up
    from ftcf_fmu.scenario.equations import casadi_functions  # deferred: 14 ms at start-up

    def lift(f):
        def g(*args):
            return Sym(f(*[a.x if isinstance(a, Sym) else float(a) for a in args]))

        return g

    return {k: np.frompyfunc(lift(f), FUNCTIONS[k][1], 1) for k, f in casadi_functions().items()}


class CasadiOps:
    """The :mod:`ftcf_fmu.core.ops` backend for object arrays of :class:`Sym`."""

    @staticmethod
    def sign(a):
        return _sign(a)

    @staticmethod
    def max_last(a):
        return _fmax.reduce(a, axis=-1, keepdims=True)

    @staticmethod
    def clip(a, limit):
        return _clip(a, limit)

    @staticmethod
    def float_array(x):
        return np.array(x, dtype=object, copy=True)

    @staticmethod
    def empty(shape):
        return np.empty(shape, dtype=object)

    @staticmethod
    def zeros(shape):
        out = np.empty(shape, dtype=object)
        out[...] = Sym(ca.SX(0.0))
        return out


CASADI = CasadiOps()


def _elements(sym) -> np.ndarray:
    """A 1-D object array of the scalar elements of an SX column, as :class:`Sym`."""
    out = np.empty(sym.shape[0], dtype=object)
    for i in range(sym.shape[0]):
        out[i] = Sym(sym[i])
    return out


def _scalar(sym) -> Sym:
    return Sym(sym)


def _split(p, layout, arrays=()):
    """``{name: value}`` of the flat parameter symbol ``p`` by ``layout``: a 1-D object
    array for the names in ``arrays``, a scalar for the others."""
    out, k = {}, 0
    for name, size in layout:
        part = _elements(p[k : k + size]) if size else np.array([], dtype=object)
        out[name] = part if name in arrays else part[0]
        k += size
    return out


def _unwrap(v):
    if isinstance(v, np.ndarray) and v.shape == ():
        v = v[()]
    if isinstance(v, Sym):
        return v.x
    if isinstance(v, (int, float, np.floating, np.integer)):
        return ca.SX(float(v))
    raise TypeError(f"not a traced scalar: {v!r}")


def _column(values) -> ca.SX:
    flat = [_unwrap(v) for v in np.asarray(values, dtype=object).ravel()]
    return ca.vertcat(*flat) if flat else ca.SX(0, 1)


# ------------------------------------------------------------------ controller
def _traced_law(n: int, g: int, order: int | None, saturation: bool = True):
    """The law of order ``n``, ``g`` rules (and a differentiator of ``order``) on CasADi
    symbols, with its inputs ``s``, ``x``, ``xd``, ``xd_dot`` and ``p`` (the values)."""
    layout = value_layout(n, g, order)
    s = ca.SX.sym("s", law_size(n, g, order))
    x = ca.SX.sym("x", n)
    xd = ca.SX.sym("xd")
    xd_dot = ca.SX.sym("xd_dot")
    p = ca.SX.sym("p", sum(k for _, k in layout))
    values = _split(p, layout, arrays={*PER_STEP, *PER_FILTER, "centres"})
    if not saturation:  # the graph without the told limit (its u_max entry unused)
        values["u_max"] = math.inf
    return Law.from_values(n, g, values, ops=CASADI, order=order), s, x, xd, xd_dot, p


def hold_functions(n: int, g: int, prefix: str, *, order: int | None = None):
    """``{prefix}_hold_rk4`` and ``{prefix}_hold_euler(s, ds, x, xd, xd_dot, dt, p) -> s1``:
    one substep of the law's hold step (:func:`ftcf_fmu.core.law.hold_step`, the
    controller's state over ``dt`` with its inputs held) from ``s``, whose derivative
    ``ds`` is given, by either method (the sampled engine's law component, c/components.c)."""
    law, s, x, xd, xd_dot, p = _traced_law(n, g, order)
    ds, dt = ca.SX.sym("ds", s.size1()), ca.SX.sym("dt")
    args = (_elements(x), _scalar(xd), _scalar(xd_dot), _scalar(dt), 1)
    return [
        ca.Function(
            f"{prefix}_hold_{method}",
            [s, ds, x, xd, xd_dot, dt, p],
            [_column(hold_step(law, _elements(s), *args, method, ds0=_elements(ds)))],
            ["s", "ds", "x", "xd", "xd_dot", "dt", "p"],
            ["s1"],
        )
        for method in ("rk4", "euler")
    ]


def controller_functions(
    n: int, g: int, prefix: str, *, saturation: bool = True, order: int | None = None
) -> list[ca.Function]:
    """``{prefix}_rhs(s, x, xd, xd_dot, p) -> (ds, out)`` and
    ``{prefix}_init(x, xd, xd_dot, p) -> s0`` for order ``n`` and ``g`` rules.

    ``out`` is the controller FMU's outputs in its order: ``u``, ``kappa[1..n]``,
    ``phi[1..n]``, ``psi[1..n]``, ``vartheta[1..n-1]``, ``pi[2..n]``,
    ``pi_dot[2..n]``, ``A_hat[1..n]``, ``h_hat[1..n]``. ``saturation=False``: without
    the actuator limit told to the law (docs/law.md §8), for the oracle of an untold law.
    ``order``: the law on the output with a differentiator of that order (docs/law.md
    §9): ``x[2..n]`` are not read, ``s`` ends with ``w_0..w_r``, and ``p`` with the
    differentiator's values (:func:`~ftcf_fmu.core.law.value_layout`).
    """
    law, s, x, xd, xd_dot, p = _traced_law(n, g, order, saturation)
    u, ds, sig = law.rhs(_elements(s), _elements(x), _scalar(xd), _scalar(xd_dot))
    out = output_vector(u, sig)
    rhs = ca.Function(
        f"{prefix}_rhs",
        [s, x, xd, xd_dot, p],
        [_column(ds), _column(out)],
        ["s", "x", "xd", "xd_dot", "p"],
        ["ds", "out"],
    )
    s0 = law.initial_state(_elements(x), _scalar(xd), _scalar(xd_dot))
    init = ca.Function(
        f"{prefix}_init", [x, xd, xd_dot, p], [_column(s0)], ["x", "xd", "xd_dot", "p"], ["s0"]
    )
    return [rhs, init]


# ---------------------------------------------------------------------- plants
def plant_layout(cls) -> list[tuple[str, int]]:
    """The plant function's parameter vector (:meth:`plants.base.Plant.value_layout`)."""
    return cls.value_layout()


def plant_functions(key, prefix: str, *, with_step: bool = False) -> list[ca.Function]:
    """``{prefix}_rhs(t, x, u, d_ext, p) -> dx``: :meth:`plants.base.Plant.rhs` of
    the plant ``key`` with its parameters as inputs; with ``with_step`` also
    ``{prefix}_step(t, x, u, h, d_ext, p) -> x1``: one RK4 step of
    :meth:`plants.base.Plant.hold_step` (``u`` and ``d_ext`` held)."""
    cls = key if isinstance(key, type) else plants.PLANTS[key]
    n = cls.n
    layout = plant_layout(cls)
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u")
    d_ext = ca.SX.sym("d_ext", n)
    p = ca.SX.sym("p", sum(k for _, k in layout))
    v = _split(p, layout, arrays={"d_amplitude", "d_frequency", "d_phase"})
    plant = cls.__new__(cls)
    plant.parameters = {name: v[name] for name in cls.PARAMETERS}
    plant._d_amp, plant._d_w, plant._d_ph = v["d_amplitude"], v["d_frequency"], v["d_phase"]
    plant._setup()
    if hasattr(cls, "TREES"):  # a plant from equations: its functions on symbols
        plant._functions = _equation_functions()
    dx = plant.rhs(_scalar(t), _elements(x), _scalar(u), _elements(d_ext))
    out = [
        ca.Function(
            f"{prefix}_rhs",
            [t, x, u, d_ext, p],
            [_column(dx)],
            ["t", "x", "u", "d_ext", "p"],
            ["dx"],
        )
    ]
    if with_step:
        h = ca.SX.sym("h")
        x1 = plant.hold_step(_scalar(t), _elements(x), _scalar(u), _scalar(h), 1, _elements(d_ext))
        out.append(
            ca.Function(
                f"{prefix}_step",
                [t, x, u, h, d_ext, p],
                [_column(x1)],
                ["t", "x", "u", "h", "d_ext", "p"],
                ["x1"],
            )
        )
    return out


# ------------------------------------------------------------------- reference


def reference_functions(prefix: str) -> list[ca.Function]:
    """``{prefix}_<kind>(t, p) -> (xd, xd_dot)`` for every kind of
    :data:`~ftcf_fmu.core.reference.REFERENCE_KINDS`: :meth:`Reference.evaluate`."""
    t = ca.SX.sym("t")
    p = ca.SX.sym("p", len(REFERENCE_LAYOUT))
    v = _split(p, REFERENCE_LAYOUT)
    out = []
    for kind in REFERENCE_KINDS:
        ref = Reference.__new__(Reference)
        object.__setattr__(ref, "kind", kind)
        for name, _ in REFERENCE_LAYOUT:
            object.__setattr__(ref, name, v[name])
        xd, xd_dot = ref.evaluate(_scalar(t))
        out.append(
            ca.Function(
                f"{prefix}_{kind}",
                [t, p],
                [_column([xd]), _column([xd_dot])],
                ["t", "p"],
                ["xd", "xd_dot"],
            )
        )
    return out


# ------------------------------------------------------------- the closed loop
def loop_functions(
    plant_key,
    n: int,
    g: int,
    kind: str,
    prefix: str,
    *,
    clip: bool,
    told: bool = True,
    order: int | None = None,
) -> list[ca.Function]:
    """The continuous closed loop of one structure (:func:`ftcf_fmu.core.loop.closed_loop`
    and :func:`~ftcf_fmu.core.loop.rk4_step` traced: the loop's one description):

    - ``{prefix}_rhs(t, y, law_p, p) -> dy``, ``y = [x, s]`` (what the oracle integrates);
    - ``{prefix}_init(t, x0, law_p, p) -> y0``: ``x0`` and the law's initial state;
    - ``{prefix}_step(t, y, h, law_p, p) -> (y1, u, out, xd)``: one RK4 step from ``t``,
      with the record at ``t``: the ``u`` the plant receives, the law's outputs ``out``
      (:func:`controller_functions`' order) and the reference ``xd`` (the batch loop's).

    The structure: the plant ``plant_key`` (a key of :data:`plants.PLANTS` or a plant
    class), the law's order ``n``, rules ``g``, told limit ``told`` and differentiator
    ``order``, the reference's ``kind``, and ``clip`` (the loop's actuator limit). Every
    number is an input: ``law_p`` the law's values (:func:`value_layout`), ``p`` the
    plant's values (:func:`plant_layout`), the reference's (:data:`REFERENCE_LAYOUT`)
    and the loop's ``u_max``, in that order.
    """
    law_rhs, law_init = controller_functions(n, g, "law", saturation=told, order=order)
    plant_rhs = plant_functions(plant_key, "plant")[0]
    ref = reference_functions("ref")[REFERENCE_KINDS.index(kind)]
    size, n_plant = law_rhs.size1_in(0), plant_rhs.size1_in(4)
    t, h = ca.SX.sym("t"), ca.SX.sym("h")
    y, x0 = ca.SX.sym("y", n + size), ca.SX.sym("x0", n)
    law_p = ca.SX.sym("law_p", law_rhs.size1_in(4))
    p = ca.SX.sym("p", n_plant + len(REFERENCE_LAYOUT) + 1)
    plant_p, ref_p, u_max = p[:n_plant], p[n_plant:-1], p[-1]

    def law(s, x, xd, xd_dot):
        ds, out = law_rhs(s, x, xd, xd_dot, law_p)
        return out[0], ds, out

    parts = {
        "law": law,
        "plant": lambda t, x, u: plant_rhs(t, x, u, ca.DM.zeros(n), plant_p),
        "reference": lambda t: ref(t, ref_p),
        "clip": (lambda u: CASADI.clip(Sym(u), Sym(u_max)).x) if clip else (lambda u: u),
    }

    def f(t, y):
        dx, ds, _, _ = closed_loop(t, y[:n], y[n:], **parts)
        return ca.vertcat(dx, ds)

    dx, ds, u, out = closed_loop(t, y[:n], y[n:], **parts)
    y1 = rk4_step(f, t, y, h, ca.vertcat(dx, ds))
    xd, xd_dot = ref(t, ref_p)
    names = ["law_p", "p"]
    return [
        ca.Function(f"{prefix}_rhs", [t, y, law_p, p], [f(t, y)], ["t", "y", *names], ["dy"]),
        ca.Function(
            f"{prefix}_init",
            [t, x0, law_p, p],
            [ca.vertcat(x0, law_init(x0, xd, xd_dot, law_p))],
            ["t", "x0", *names],
            ["y0"],
        ),
        ca.Function(
            f"{prefix}_step",
            [t, y, h, law_p, p],
            [y1, u, out, xd],
            ["t", "y", "h", *names],
            ["y1", "u", "out", "xd"],
        ),
    ]


# ------------------------------------------------------------------------- C
def rk4_parts_function(prefix: str) -> ca.Function:
    """``{prefix}_rk4_parts(t, x, dt, k) -> (ts, xs, x1)``: :func:`~ftcf_fmu.core.loop.rk4_step`
    on one scalar state component, its four stages' derivatives ``k`` given: the times
    ``ts`` and the component ``xs`` of stages 2 to 4, and the step's result ``x1``. The
    classical RK4's combination is elementwise, so a stepper whose derivatives come from
    elsewhere (a Model Exchange FMU's, c/me_stepper.c) evaluates it per component, stage
    by stage: the same operations in the same order as the numpy step."""
    t, x, dt, k = ca.SX.sym("t"), ca.SX.sym("x"), ca.SX.sym("dt"), ca.SX.sym("k", 4)
    stages: list[tuple] = []

    def f(ti, xi):  # the i-th stage's derivative is k[i]; its point is recorded
        stages.append((ti, xi))
        return _scalar(k[len(stages) - 1])

    x1 = rk4_step(f, _scalar(t), _scalar(x), _scalar(dt))
    ts = _column([ti for ti, _ in stages[1:]])
    xs = _column([xi for _, xi in stages[1:]])
    return ca.Function(
        f"{prefix}_rk4_parts",
        [t, x, dt, k],
        [ts, xs, _column([x1])],
        ["t", "x", "dt", "k"],
        ["ts", "xs", "x1"],
    )


def generate_c(functions, path: Path) -> Path:
    """Write the functions as one standalone C file with its header (libm only), each
    after common-subexpression elimination (:func:`eliminate_common`)."""
    path = Path(path)
    cg = ca.CodeGenerator(path.name, {"with_header": True, "with_export": False})
    for f in functions:
        cg.add(eliminate_common(f))
    cg.generate(str(path.parent) + "/")
    return path


def eliminate_common(f: ca.Function) -> ca.Function:
    """``f`` with each expression it computes twice computed once (CasADi's ``cse``).

    A traced graph repeats work: an RK4 step evaluates the reference at ``t + h/2`` in
    its second and third stages, and the plant's disturbance terms likewise. Merging
    such expressions keeps every operation and its operands, so every result keeps its
    bits (tests/test_native.py); only the instruction count falls.
    """
    if not f.is_a("SXFunction"):
        return f
    sx_in = f.sx_in()
    return ca.Function(f.name(), sx_in, f.call(sx_in), f.name_in(), f.name_out(), {"cse": True})
