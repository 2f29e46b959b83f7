"""A plant of the user's, from equations in a scenario file: parsed safely, checked for
the strict-feedback structure the law is for, and made a :class:`~plants.base.Plant`
with the same powers as the built-in ones (the numpy model the engines call, and the
generated C, traced like any plant).

    [plant]
    equations = ["x2", "-g_over_l*sin(x1) - damping*x2 + u"]   # x_m' for m = 1..n
    x0 = [0.5, 0.0]
    [plant.parameters]
    g_over_l = 9.81
    damping = 0.5

The structure check (CasADi) lives in :mod:`ftcf_fmu.scenario.equations`, outside this
numpy-only package. Nothing in an equation is ever executed as code: it is parsed with
:func:`ast.parse` and every node is checked against a whitelist (numbers; the names
``x1..xn``, ``u``, ``t`` and the parameters; ``+ - * / **`` and unary minus; the functions of
:data:`FUNCTIONS`); the tree is then evaluated by a small interpreter over numpy (or, when
the code generator traces the plant, over CasADi symbols). Everything else is refused
with the equation's index and the offending text.
"""

from __future__ import annotations

import ast
import hashlib
import keyword
import math
import operator

import numpy as np

from ftcf_fmu.errors import ScenarioError

from .base import ParamSpec, Plant

__all__ = ["FUNCTIONS", "EquationError", "equation_plant", "evaluate", "parse_equation"]

#: The functions an equation may call, with their number of arguments.
FUNCTIONS = {
    "sin": (np.sin, 1),
    "cos": (np.cos, 1),
    "tan": (np.tan, 1),
    "exp": (np.exp, 1),
    "log": (np.log, 1),
    "sqrt": (np.sqrt, 1),
    "abs": (np.abs, 1),
    "tanh": (np.tanh, 1),
    "sinh": (np.sinh, 1),
    "cosh": (np.cosh, 1),
    "atan": (np.arctan, 1),
    "sign": (None, 1),
    "min": (np.minimum, 2),
    "max": (np.maximum, 2),
}
_BINARY = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: operator.pow,
}
MAX_LENGTH = 2000


class EquationError(ScenarioError):
    """An equation that does not parse, uses what is not allowed, or breaks the
    strict-feedback structure; the message names the equation and the text."""


def _what(node: ast.AST, text: str) -> str:
    seg = ast.get_source_segment(text, node)
    return repr(seg) if seg else type(node).__name__


def parse_equation(text, *, index: int, names: set[str]) -> ast.expr:
    """The checked tree of equation ``index`` (1-based: ``x_index'``), whose names must be
    in ``names``; an :class:`EquationError` otherwise."""
    where = f"equation {index} (x{index}')"
    if not isinstance(text, str):
        raise EquationError(f"{where}: {text!r} is not a string")
    if len(text) > MAX_LENGTH:
        raise EquationError(f"{where}: {len(text)} characters, at most {MAX_LENGTH}")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise EquationError(f"{where}: {text!r} does not parse ({exc.msg})") from None
    src = text.strip()

    def check(node: ast.AST) -> None:
        if isinstance(node, ast.Expression):
            return check(node.body)
        if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            check(node.left)
            return check(node.right)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            return check(node.operand)
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise EquationError(f"{where}: {_what(node, src)} is not a finite number")
            return None
        if isinstance(node, ast.Name):
            if node.id not in names:
                allowed = ", ".join(sorted(names))
                raise EquationError(
                    f"{where}: unknown name {node.id!r} (allowed: {allowed}, "
                    f"and the functions {', '.join(FUNCTIONS)})"
                )
            return None
        if isinstance(node, ast.Call):
            f = node.func
            if not isinstance(f, ast.Name) or f.id not in FUNCTIONS:
                raise EquationError(
                    f"{where}: {_what(node, src)} calls what is not one of {', '.join(FUNCTIONS)}"
                )
            if (
                node.keywords
                or len(node.args) != FUNCTIONS[f.id][1]
                or any(isinstance(a, ast.Starred) for a in node.args)
            ):
                raise EquationError(
                    f"{where}: {_what(node, src)}: {f.id} takes {FUNCTIONS[f.id][1]} argument(s)"
                )
            for a in node.args:
                check(a)
            return None
        raise EquationError(
            f"{where}: {_what(node, src)} is not allowed (numbers, the names, "
            "+ - * / ** and the listed functions only)"
        )

    check(tree)
    return tree.body


def _names(node: ast.AST) -> set[str]:
    """The names a tree reads (not the functions it calls)."""
    return {n.id for n in ast.walk(node) if isinstance(n, ast.Name)} - set(FUNCTIONS)


def _check_constants(tree: ast.expr, text: str, parameters: dict, where: str) -> None:
    """Refuse a part of an equation that is constant (numbers and parameters only) and not
    a finite number with these parameters: ``1/0``, ``0/0``, ``a/b`` with ``b = 0``,
    ``10**400``, ``(-1)**0.5``, ``log(0)``; the largest such part is named."""
    for node in ast.walk(tree):  # outermost first: the largest constant part
        if not isinstance(node, (ast.BinOp, ast.UnaryOp, ast.Call)) or not (
            _names(node) <= set(parameters)
        ):
            continue
        with np.errstate(all="ignore"):
            value = evaluate(node, {k: float(v) for k, v in parameters.items()})
        if not np.isfinite(value):
            used = sorted(_names(node))
            given = f" with {', '.join(f'{k} = {parameters[k]:g}' for k in used)}" if used else ""
            raise EquationError(
                f"{where}: {_what(node, text)} is {float(value)!r}{given}, not a finite "
                "number (a division by zero, an overflow or a value outside a function's "
                "domain); change the equation or the parameters"
            )


def evaluate(node: ast.expr, env: dict, sign=np.sign, functions=None):
    """The value of a checked tree with the names of ``env``: floats or arrays with
    numpy's functions, or symbols with ``functions`` (name -> function) and ``sign``."""
    if isinstance(node, ast.BinOp):
        return _BINARY[type(node.op)](
            evaluate(node.left, env, sign, functions), evaluate(node.right, env, sign, functions)
        )
    if isinstance(node, ast.UnaryOp):
        v = evaluate(node.operand, env, sign, functions)
        return -v if isinstance(node.op, ast.USub) else v
    if isinstance(node, ast.Constant):
        # numpy's scalar with numpy's functions: IEEE arithmetic (1/0 is inf, (-8)**0.5
        # nan), never a Python ZeroDivisionError, OverflowError or complex number
        return float(node.value) if functions is not None else np.float64(node.value)
    if isinstance(node, ast.Name):
        v = env[node.id]
        if functions is None and isinstance(v, (int, float)):
            return np.float64(v)
        return v
    # ast.Call, checked by parse_equation
    args = [evaluate(a, env, sign, functions) for a in node.args]
    name = node.func.id
    if functions is not None:
        return functions[name](*args)
    fn = FUNCTIONS[name][0]
    return sign(*args) if fn is None else fn(*args)


def equation_plant(equations, parameters: dict[str, float], *, where: str = "[plant]") -> type:
    """A :class:`~plants.base.Plant` subclass for ``equations`` (``x_m'``, m = 1..n) with
    the parameters' values as defaults; an :class:`EquationError` when an equation does
    not parse, a name is not allowed, or the structure is not the law's (checked by
    :func:`check_structure`)."""
    if not isinstance(equations, (list, tuple)) or not equations:
        raise EquationError(
            f"{where}: equations must be a non-empty list of strings, one per state"
        )
    n = len(equations)
    states = {f"x{m}" for m in range(1, n + 1)}
    for p in parameters:
        if (
            not p.isidentifier()
            or keyword.iskeyword(p)
            or p in states | {"u", "t"} | set(FUNCTIONS)
        ):
            raise EquationError(
                f"{where}: parameter name {p!r} is not allowed (an identifier, "
                "not x1..xn, u, t or a function's name)"
            )
    names = states | {"u", "t"} | set(parameters)
    trees = tuple(parse_equation(e, index=m + 1, names=names) for m, e in enumerate(equations))
    for m, (text, tree) in enumerate(zip(equations, trees, strict=True)):
        _check_constants(tree, text.strip(), parameters, f"{where}: equation {m + 1} (x{m + 1}')")
    digest = hashlib.sha256(repr((list(equations), sorted(parameters))).encode()).hexdigest()[:12]
    specs = {
        k: ParamSpec(float(v), -math.inf, math.inf, "", "a parameter of the equations")
        for k, v in parameters.items()
    }

    class EquationPlant(Plant):
        __doc__ = "A plant from the scenario's equations: " + "; ".join(
            f"x{m + 1}' = {e}" for m, e in enumerate(equations)
        )
        key = f"equations_{digest}"
        title = "plant from equations"
        source = "the scenario's [plant] equations"
        PARAMETERS = specs
        STATES = tuple((f"x[{m}]", "", f"state x_{m}") for m in range(1, n + 1))
        EQUATIONS = tuple(equations)
        TREES = trees
        #: b of x_n' = f_n + b u and g_m of x_m' = g_m x_{m+1} + f_m, found by the
        #: structure check (ftcf_fmu.scenario.equations)
        INPUT_GAIN = 1.0
        STATE_GAIN = (1.0,) * (n - 1)

        def input_gain(self) -> float:
            return self.INPUT_GAIN

        #: The functions of the equations: numpy's (None); the code generator sets
        #: CasADi's (:func:`casadi_functions`) when it traces the plant.
        _functions = None

        def rhs(self, t, x, u, d_ext=0.0):
            env = {f"x{m + 1}": x[..., m] for m in range(self.n)}
            env |= {"u": u, "t": t, **self.parameters}
            cols = [evaluate(tree, env, functions=self._functions) for tree in self.TREES]
            dx = self.d(t) + d_ext + x * 0.0  # the shape and element type of x
            for m, col in enumerate(cols):
                dx[..., m] = dx[..., m] + col
            return dx

        def _f(self, x):
            x = np.asarray(x, dtype=float)
            dx = self.rhs(0.0, x, np.zeros(x.shape[:-1]))
            dx = dx - self.d(0.0)
            dx[..., :-1] -= np.asarray(self.STATE_GAIN) * x[..., 1:]
            return dx

    EquationPlant.n = n
    EquationPlant.__name__ = EquationPlant.__qualname__ = f"EquationPlant_{digest}"
    return EquationPlant
