"""A scenario's ``[plant]`` table when the plant is an FMU of the user's (docs/own-plant.md):
the file and its model description, the Real outputs x_1..x_n and the input u of
``[plant.variables]``, the start values and x(0) (the scenario's or the FMU's own), and
the interface with its ``[plant.integrator]``.

Each function reads keys of a table of :mod:`ftcf_fmu.scenario` (its ``_Table``: typed
getters whose errors name the file, the table and the key) and raises those errors; the
scenario module assembles the :class:`~ftcf_fmu.scenario.Scenario`.
"""

from __future__ import annotations

from pathlib import Path

from ftcf_fmu.errors import ScenarioError
from ftcf_fmu.scenario.integrators import INTEGRATORS, Integrator

__all__ = ["plant_fmu_file", "plant_fmu_start", "plant_fmu_x_and_u", "plant_interface"]


def plant_fmu_file(pt, path):
    """``[plant] fmu``: the FMU's path (relative to the scenario file) and its model
    description."""
    from fmpy import read_model_description  # deferred: fmpy, 34 ms at start-up

    if pt.has("model") or pt.has("equations"):
        raise pt.error("fmu", "a plant is a model, equations or an FMU, one of them")
    rel = Path(pt.string("fmu"))
    fmu = rel if rel.is_absolute() else (Path(path).parent if path else Path.cwd()) / rel
    if not fmu.is_file():
        raise pt.error("fmu", f"no such FMU file {fmu}")
    try:
        md = read_model_description(str(fmu))
    except Exception as exc:  # zipfile, lxml and fmpy's own errors
        raise pt.error("fmu", f"{fmu} is not a readable FMU ({exc})") from None
    if not str(md.fmiVersion).startswith(("2.", "3.")):
        raise pt.error(
            "fmu",
            f"{fmu.name} is an FMI {md.fmiVersion} FMU; a plant FMU is FMI "
            "2.0 or 3.0 co-simulation (docs/own-plant.md)",
        )
    return fmu, md


def plant_fmu_x_and_u(vt, fmu: Path, md, var: dict):
    """``[plant.variables] x`` and ``u``: the FMU's Real outputs x_1..x_n (states, which
    ``u`` does not drive directly) and its Real input u."""
    real = ("Real", "Float64")
    outs = sorted(k for k, v in var.items() if v.causality == "output" and v.type in real)
    ins = sorted(k for k, v in var.items() if v.causality == "input" and v.type in real)
    if vt.has("x"):
        xs = vt.raw("x")
        if not isinstance(xs, list) or not xs or not all(isinstance(x, str) for x in xs):
            raise vt.error("x", "expected a non-empty list of the FMU's output names, x_1..x_n")
        xs = tuple(xs)
    else:
        k = 0
        while f"x[{k + 1}]" in var:
            k += 1
        xs = tuple(f"x[{m}]" for m in range(1, k + 1))
        if not xs:
            raise vt.error(
                "x",
                f"is required: {fmu.name} has no outputs x[1], x[2], ...; name those "
                f"that are x_1..x_n (its outputs: {', '.join(outs)})",
            )
    for i, name in enumerate(xs, start=1):
        if name not in outs:
            raise vt.error(
                f"x[{i}]",
                f"{name!r} is not a Real output of {fmu.name} (its "
                f"outputs: {', '.join(outs) or 'none'})",
            )
    u = vt.string("u", "u")
    for key, name in [*((f"x[{i}]", x) for i, x in enumerate(xs, start=1)), ("u", u)]:
        if name in var and getattr(var[name], "dimensions", None):  # an FMI 3.0 array
            raise vt.error(key, f"{name!r} of {fmu.name} is an array; name scalar variables")
    if u not in ins:
        raise vt.error(
            "u", f"{u!r} is not a Real input of {fmu.name} (its inputs: {', '.join(ins) or 'none'})"
        )
    for unknown in md.outputs:  # x are states: an x that u drives directly is not one
        name = unknown.variable.name
        if name in xs and unknown.dependencies and any(d.name == u for d in unknown.dependencies):
            raise vt.error(
                f"x[{xs.index(name) + 1}]",
                f"{fmu.name} declares that its output "
                f"{name!r} depends directly on the input {u!r}; the law needs "
                "x_1..x_n to be the plant's states, which u drives only through "
                "x_n' (docs/law.md §1)",
            )
    return xs, u


def plant_fmu_start(pt, vt, fmu: Path, var: dict, xs: tuple, states=frozenset()):
    """``[plant.start_values]`` and ``[plant] x0``: the variables that can be set, the
    start values, x(0) (None: the FMU's own), the names of the variables that set it,
    and ``(state, value)`` of x(0) set into continuous states after initialization
    (``states``: those of a plant run through its Model Exchange interface)."""
    settable = {k for k, v in var.items() if v.causality in ("parameter", "input")}
    st = pt.table("start_values")
    start = {}
    for key in st.data:
        if key not in var:
            raise st.error(key, f"{fmu.name} has no variable {key!r}")
        if key not in settable:
            raise st.error(
                key,
                f"{key!r} is an {var[key].causality} of {fmu.name}; only "
                "parameters and inputs take start values",
            )
        start[key] = st.number(key)
    n = len(xs)
    after: list[tuple[str, float]] = []
    if pt.has("x0"):
        x0 = pt.numbers("x0")
        x0 = x0 if isinstance(x0, tuple) else (x0,)
        if len(x0) != n:
            raise pt.error("x0", f"has {len(x0)} values, the plant FMU has n = {n}")
        if vt.has("x0"):
            names = vt.raw("x0")
            if not isinstance(names, list) or len(names) != n:
                raise vt.error("x0", f"expected {n} names of the variables that set x(0)")
        else:  # the built-in plant FMUs' convention x0[m], else the state itself
            names = [f"x0[{m}]" if f"x0[{m}]" in settable else xs[m - 1] for m in range(1, n + 1)]
        for m, name in enumerate(names, start=1):
            if name not in settable and name in states:
                after.append((name, float(x0[m - 1])))  # set after its initialization
                continue
            if name not in settable:
                raise pt.error(
                    "x0",
                    f"{fmu.name} exposes no start value for x_{m} ({name!r} is not a "
                    "parameter or input, nor a continuous state of its Model Exchange "
                    "interface): name the variable that sets it in plant.variables.x0, or "
                    "drop x0 to use the FMU's own",
                )
            start[name] = x0[m - 1]
    else:  # the FMU's own x(0): read after its initialization by every engine
        names = [f"x0[{m}]" if f"x0[{m}]" in var else xs[m - 1] for m in range(1, n + 1)]
        x0 = None
    return settable, start, x0, names, tuple(after)


def plant_interface(pt, fmu: Path, md):
    """``[plant] interface`` ("cs" or "me"; default: co-simulation where the FMU has it,
    else Model Exchange) and ``[plant.integrator]`` (Model Exchange only: method, rtol,
    atol, substeps; :class:`ftcf_fmu.scenario.integrators.Integrator`)."""

    has = {"cs": md.coSimulation is not None, "me": md.modelExchange is not None}
    if not any(has.values()):
        raise pt.error(
            "fmu",
            f"{fmu.name} has neither a co-simulation nor a Model Exchange "
            "interface (its modelDescription.xml names neither)",
        )
    default = "cs" if has["cs"] else "me"
    interface = pt.string("interface", default, choices={"cs", "me"})
    if not has[interface]:
        kind = "co-simulation" if interface == "cs" else "Model Exchange"
        other = "me" if interface == "cs" else "cs"
        raise pt.error(
            "interface",
            f"= {interface!r}, but {fmu.name} has no {kind} interface (it has: {other!r})",
        )
    it = pt.table("integrator")
    if it.data and interface != "me":
        raise pt.error(
            "integrator",
            "is for a plant FMU run through its Model Exchange "
            'interface (interface = "me"); a co-simulation FMU integrates '
            "itself",
        )
    kw = {}
    method = it.string("method", None, choices=set(INTEGRATORS))
    if method is not None:
        kw["method"] = method
    for key in ("rtol", "atol"):
        if it.has(key):
            kw[key] = it.number(key)
    if it.has("substeps"):
        v = it.raw("substeps")
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise it.error("substeps", f"= {v!r} is not a whole number >= 1")
        kw["substeps"] = v
    it.finish_allowed({"method", "rtol", "atol", "substeps"})
    try:
        integrator = Integrator(**kw) if interface == "me" else None
    except ScenarioError as exc:
        raise it.error(None, str(exc).removeprefix("integrator ")) from None
    return interface, integrator
