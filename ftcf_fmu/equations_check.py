"""The strict-feedback structure of a plant from equations, checked symbolically with
CasADi (plants/equations.py makes the plant; this module, outside the numpy-only
``plants`` package, checks it and gives the code generator the equations' functions on
symbols)."""

from __future__ import annotations

from plants.equations import EquationError, evaluate

__all__ = ["casadi_functions", "check_structure"]


def casadi_functions() -> dict:
    """The functions of :data:`FUNCTIONS` on CasADi symbols (for tracing and checking)."""
    import casadi as ca

    scalar = {"sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "exp": ca.exp, "log": ca.log,
              "sqrt": ca.sqrt, "abs": ca.fabs, "tanh": ca.tanh, "sinh": ca.sinh,
              "cosh": ca.cosh, "atan": ca.atan, "sign": ca.sign, "min": ca.fmin,
              "max": ca.fmax}  # fmt: skip
    return scalar


def check_structure(cls) -> float:
    """Check, symbolically (CasADi), that the plant's equations have the structure the
    law is for (docs/law.md §1): ``x_m' = x_{m+1} + f_m(x_1..x_m)`` for ``m < n`` (no later
    state, no ``u``, coefficient exactly 1 on ``x_{m+1}``) and ``x_n' = f_n(x) + b u`` with
    a constant ``b``, at the parameters' default values; returns ``b``. A violation is an
    :class:`EquationError` naming the equation and the variable."""
    import casadi as ca

    n = cls.n
    xs = [ca.SX.sym(f"x{m}") for m in range(1, n + 1)]
    u, t = ca.SX.sym("u"), ca.SX.sym("t")
    everything = ca.vertcat(*xs, u, t)
    values = {k: spec.default for k, spec in cls.PARAMETERS.items()}
    env = {f"x{m + 1}": xs[m] for m in range(n)} | {"u": u, "t": t, **values}

    functions = casadi_functions()

    def constant(e) -> float | None:
        return None if ca.depends_on(e, everything) else float(ca.evalf(e))

    b = 1.0
    for m in range(1, n + 1):
        e = ca.SX(evaluate(cls.TREES[m - 1], env, functions=functions))
        where = f"equation {m} (x{m}' = {cls.EQUATIONS[m - 1]})"
        if m < n:
            args = "x1" if m == 1 else f"x1..x{m}"
            need = f"the law needs x{m}' = x{m + 1} + f{m}({args}) (docs/law.md §1)"
            for v, name in [(xs[j], f"x{j + 1}") for j in range(m + 1, n)] + [(u, "u")]:
                if ca.depends_on(e, v):
                    raise EquationError(f"{where}: depends on {name}; {need}")
            c = ca.simplify(ca.jacobian(e, xs[m]))
            value = constant(c)
            if value is None or abs(value - 1.0) > 1e-12:
                shown = str(c) if value is None else f"{value:g}"
                raise EquationError(
                    f"{where}: the coefficient of x{m + 1} is {shown}, not 1; {need}"
                )
        else:
            need = f"the law needs x{n}' = f{n}(x1..x{n}) + b u with a constant b > 0"
            c = ca.simplify(ca.jacobian(e, u))
            value = constant(c)
            if value is None:
                raise EquationError(f"{where}: the gain of u is {c}, not a constant; {need}")
            if not value > 0:
                raise EquationError(
                    f"{where}: the gain of u is {value:g}; {need} (write the equation for -u "
                    "if your actuator acts the other way)"
                )
            b = value  # the controller's input_gain (docs/law.md §1)
    return b
