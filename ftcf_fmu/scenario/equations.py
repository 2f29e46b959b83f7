"""The strict-feedback structure of a plant from equations, checked symbolically with
CasADi (plants/equations.py makes the plant; this module, outside the numpy-only
``plants`` package, checks it and gives the code generator the equations' functions on
symbols)."""

from __future__ import annotations

import re
from typing import NamedTuple

from ftcf_fmu.plants.equations import EquationError, evaluate

__all__ = ["Structure", "casadi_functions", "check_structure"]


class Structure(NamedTuple):
    """The constants of a strict-feedback plant's equations (docs/law.md §1)."""

    #: ``b`` of ``x_n' = f_n + b u``: the controller's ``input_gain``
    input_gain: float
    #: ``g_1..g_{n-1}`` of ``x_m' = g_m x_{m+1} + f_m``: the controller's ``state_gain``
    state_gain: tuple[float, ...]


def _plain(e) -> str:
    """A CasADi expression as one writes it: ``2*x2``, not ``(2.*x2)``."""
    text = str(e)
    text = re.sub(r"(\d)\.(?!\d)", r"\1", text)  # 2. -> 2
    while text.startswith("(") and text.endswith(")") and _closes_at(text, 0) == len(text) - 1:
        text = text[1:-1]
    return text


def _closes_at(text: str, i: int) -> int:
    """Where the bracket opened at ``text[i]`` closes."""
    depth = 0
    for j in range(i, len(text)):
        depth += {"(": 1, ")": -1}.get(text[j], 0)
        if depth == 0:
            return j
    return -1


def casadi_functions() -> dict:
    """The functions of :data:`FUNCTIONS` on CasADi symbols (for tracing and checking)."""
    import casadi as ca  # deferred: casadi, 18 ms at start-up

    scalar = {
        "sin": ca.sin,
        "cos": ca.cos,
        "tan": ca.tan,
        "exp": ca.exp,
        "log": ca.log,
        "sqrt": ca.sqrt,
        "abs": ca.fabs,
        "tanh": ca.tanh,
        "sinh": ca.sinh,
        "cosh": ca.cosh,
        "atan": ca.atan,
        "sign": ca.sign,
        "min": ca.fmin,
        "max": ca.fmax,
    }
    return scalar


def check_structure(cls) -> Structure:
    """Check, symbolically (CasADi), that the plant's equations have the structure the
    law is for (docs/law.md §1): ``x_m' = g_m x_{m+1} + f_m(x_1..x_m)`` for ``m < n`` (no
    later state, no ``u``, a constant coefficient ``g_m > 0`` on ``x_{m+1}``) and
    ``x_n' = f_n(x) + b u`` with a constant ``b > 0``, at the parameters' default values;
    returns ``b`` and the ``g_m``. A violation is an :class:`EquationError` naming the
    equation and the variable."""
    import casadi as ca  # deferred: casadi, 17 ms at start-up

    n = cls.n
    xs = [ca.SX.sym(f"x{m}") for m in range(1, n + 1)]
    u, t = ca.SX.sym("u"), ca.SX.sym("t")
    everything = ca.vertcat(*xs, u, t)
    values = {k: spec.default for k, spec in cls.PARAMETERS.items()}
    env = {f"x{m + 1}": xs[m] for m in range(n)} | {"u": u, "t": t, **values}

    functions = casadi_functions()

    def constant(e) -> float | None:
        return None if ca.depends_on(e, everything) else float(ca.evalf(e))

    b, g = 1.0, []
    for m in range(1, n + 1):
        e = ca.SX(evaluate(cls.TREES[m - 1], env, functions=functions))
        where = f"equation {m} (x{m}' = {cls.EQUATIONS[m - 1]})"
        if m < n:
            args = "x1" if m == 1 else f"x1..x{m}"
            need = (
                f"the law needs x{m}' = g{m} x{m + 1} + f{m}({args}) with a constant "
                f"g{m} > 0 (docs/law.md §1)"
            )
            for v, name in [(xs[j], f"x{j + 1}") for j in range(m + 1, n)] + [(u, "u")]:
                if ca.depends_on(e, v):
                    raise EquationError(f"{where}: depends on {name}; {need}")
            c = ca.simplify(ca.jacobian(e, xs[m]))
            value = constant(c)
            if value is None:
                raise EquationError(f"{where}: d/dx{m + 1} is {_plain(c)}, not a constant; {need}")
            if not (value > 0 and value < float("inf")):
                raise EquationError(
                    f"{where}: the coefficient of x{m + 1} is {value:g}, not > 0; {need} "
                    f"(if it is negative, use -x{m + 1} as the state)"
                )
            g.append(value)  # the controller's state_gain[m]
        else:
            need = f"the law needs x{n}' = f{n}(x1..x{n}) + b u with a constant b > 0"
            c = ca.simplify(ca.jacobian(e, u))
            value = constant(c)
            if value is None:
                raise EquationError(f"{where}: d/du is {_plain(c)}, not a constant; {need}")
            if not value > 0:
                raise EquationError(
                    f"{where}: the gain of u is {value:g}; {need} (write the equation for -u "
                    "if your actuator acts the other way)"
                )
            b = value  # the controller's input_gain (docs/law.md §1)
    return Structure(b, tuple(g))
