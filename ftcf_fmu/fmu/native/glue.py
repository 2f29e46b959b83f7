"""The C glue of a native FMU's ``model.h``: its variables' value references, the
gathering of the generated functions' parameter vectors from the FMU's variables, the
checks of ``fmi2ExitInitializationMode`` (from the project's one range table), and the
macros that name the generated functions for ``c/controller.h``, ``plant.h`` and
``reference.h``. Written from the pythonfmu FMU's modelDescription by
:func:`ftcf_fmu.fmu.native.build.build_native`.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

from ftcf_fmu import plants
from ftcf_fmu.core.law import SUBSTEPS_MAX, law_size, value_layout
from ftcf_fmu.core.params import PER_FILTER, PER_STEP, RANGES, SCALARS
from ftcf_fmu.core.reference import REFERENCE_CODES, REFERENCE_CODES_TEXT, REFERENCE_LAYOUT
from ftcf_fmu.errors import FtcfError

__all__ = ["Vars", "kind_glue"]


# ------------------------------------------------------------------ the variables
class Vars:
    """The modelDescription's variables: name -> (vr, type, causality, start)."""

    def __init__(self, root: ET.Element) -> None:
        self.items = []
        for sv in root.find("ModelVariables"):
            typ = sv[0]
            start = typ.get("start")
            if typ.tag == "Boolean":
                value = 1.0 if start == "true" else 0.0
            else:
                value = float(start) if start is not None else 0.0
            self.items.append(
                (sv.get("name"), int(sv.get("valueReference")), typ.tag, sv.get("causality"), value)
            )
        self.vr = {name: vr for name, vr, *_ in self.items}
        if sorted(self.vr.values()) != list(range(len(self.items))):
            raise FtcfError("the value references are not 0..N-1; the native wrapper needs it")

    def names(self, causality: str) -> list[str]:
        return [name for name, _, _, c, _ in self.items if c == causality]

    def table(self) -> str:
        order = sorted(self.items, key=lambda it: it[1])
        types = {"Real": "T_REAL", "Integer": "T_INTEGER", "Boolean": "T_BOOLEAN"}
        caus = {
            "parameter": "C_PARAMETER",
            "input": "C_INPUT",
            "output": "C_OUTPUT",
            "local": "C_LOCAL",
        }
        lines = [f"#define NVARS {len(order)}"]
        lines.append("static const int VAR_TYPE[NVARS] = {")
        lines += [f"    {types[t]}, /* {vr}: {name} */" for name, vr, t, _, _ in order]
        lines.append("};")
        lines.append("static const int VAR_CAUSALITY[NVARS] = {")
        lines += [f"    {caus[c]}, /* {vr}: {name} */" for name, vr, _, c, _ in order]
        lines.append("};")
        lines.append("static const char *const VAR_NAME[NVARS] = {")
        lines += [f'    "{name}",' for name, *_ in order]
        lines.append("};")
        lines.append("static const double VAR_START[NVARS] = {")
        lines += [f"    {_c(value)}, /* {name} */" for name, _, _, _, value in order]
        lines.append("};")
        return "\n".join(lines)

    def array(self, cname: str, names: list[str]) -> str:
        vals = ", ".join(str(self.vr[n]) for n in names)
        return f"static const int {cname}[{len(names)}] = {{{vals}}};"


def _c(v: float) -> str:
    if math.isinf(v):
        return "INFINITY" if v > 0 else "-INFINITY"
    return repr(float(v))


def _range_check(vars_: Vars, name: str, lo, hi, lo_open: bool, hi_open: bool) -> str:
    hi_c = hi if isinstance(hi, str) else _c(hi)
    return (
        f'    check_range(msg, len, "{name}", v[{vars_.vr[name]}], {_c(lo)}, {hi_c}, '
        f"{int(lo_open)}, {int(hi_open)});"
    )


def _int_check(vars_: Vars, name: str, ok: str, text: str) -> str:
    vr = vars_.vr[name]
    return (
        f"    if (!({ok.format(x=f'as_int(v[{vr}])')}))\n"
        f'        add_problem(msg, len, "{name} = %d {text}", as_int(v[{vr}]));'
    )


def _substeps_check(vars_: Vars) -> str:
    return _int_check(
        vars_,
        "substeps",
        f"{{x}} >= 1 && {{x}} <= {SUBSTEPS_MAX}",
        f"is outside [1, {SUBSTEPS_MAX}]",
    )


# ------------------------------------------------------------------------ per kind
def _controller_glue(vars_: Vars, n: int, g: int, gen, order=None) -> str:
    """``order``: the law on the output with a differentiator of that order (§9)."""
    vr = vars_.vr
    lines = [f"#define N {n}", f"#define G {g}"]
    if order is not None:  # the x_hat outputs read w_1..w_{n-1} of the state
        lines.append(f"#define XHAT_W0 {law_size(n, g)}")
    # what a diverged full-state law adds to its message: the likeliest cause in a host
    hint = (
        ""
        if order is not None
        else f"; if x[2..{n}] are not connected (y measured only), FtcfController{n}"
        "OutputNative runs the law on the output (docs/law.md §9)"
    )
    lines.append(f'#define DIVERGED_HINT "{hint}"')
    rhs = gen[0]
    lines += [
        f"#define NS {rhs.size1_in(0)}",
        f"#define NP {rhs.size1_in(4)}",
        f"#define NOUT {rhs.size1_out(1)}",
    ]
    ins = [f"x[{m + 1}]" for m in range(n)] + ["xd", "xd_dot"]
    lines.append(vars_.array("VR_IN", ins))
    x_hat = [f"x_hat[{m + 1}]" for m in range(n)]  # the law's x (docs/law.md §9.1)
    outs = [o for o in vars_.names("output") if o not in x_hat]
    if len(outs) != rhs.size1_out(1):
        raise FtcfError(f"{len(outs)} outputs in the description, {rhs.size1_out(1)} traced")
    lines.append(vars_.array("VR_OUT", outs))
    lines.append(vars_.array("VR_XHAT", x_hat))
    lines.append(f"#define VR_SUBSTEPS {vr['substeps']}")
    lines.append(f"#define VR_INTEGRATOR_ORDER {vr['integrator_order']}")
    # The law's parameter vector from the FMU's variables (value_layout order).
    body, k = [], 0
    fmu_name = {"width": "fuzzy_width"} | {
        k: f"differentiator_{k}" for k in ("lipschitz", "bandwidth", "degree")
    }
    for name, size in value_layout(n, g, order):
        if name == "centres":
            lo, hi = vr["fuzzy_centre_min"], vr["fuzzy_centre_max"]
            if g == 1:
                body.append(f"    p[{k}] = v[{lo}];")
            else:  # numpy.linspace: lo + i * step, the last one exactly hi
                body.append(f"    const double step = (v[{hi}] - v[{lo}]) / {g - 1}.0;")
                body.append(
                    f"    for (int i = 0; i < {g - 1}; i++) p[{k} + i] = i * step + v[{lo}];"
                )
                body.append(f"    p[{k + g - 1}] = v[{hi}];")
        elif name in PER_STEP or name in PER_FILTER:
            for m in range(size):
                body.append(f"    p[{k + m}] = v[{vr[f'{name}[{m + 1}]']}]; /* {name}[{m + 1}] */")
        else:
            body.append(f"    p[{k}] = v[{vr[fmu_name.get(name, name)]}]; /* {name} */")
        k += size
    lines += _c_function("gather_values(const double *v, double *p)", body)
    checks = _controller_checks(vars_, n, g, order)
    lines += _c_function("validate(const double *v, char *msg, size_t len)", checks)
    names = ("LAW_RHS", "LAW_INIT", "LAW_HOLD_RK4", "LAW_HOLD_EULER")
    lines += _macros(dict(zip(names, gen, strict=True)))
    lines.append('#define KIND_HEADER "controller.h"')
    return "\n".join(lines)


def _controller_checks(vars_: Vars, n: int, g: int, order) -> list[str]:
    """The C of the controller's checks: the project's one range table, then what only
    the FMU has."""
    vr = vars_.vr
    checks = []
    checks.append(
        _int_check(vars_, "integrator_order", "{x} == 1 || {x} == 4", "is not one of (1, 4)")
    )
    checks.append(_substeps_check(vars_))
    mo = vr["measurement_output"]
    if order is None:
        checks.append(
            f"    if (v[{mo}] != 0.0)\n"
            f'        add_problem(msg, len, "measurement_output = true: this native FMU runs '
            f"the law on the whole state; FtcfController{n}OutputNative runs it on the "
            f'output (a structural choice)");'
        )
    else:
        do = vr["differentiator_order"]
        checks.append(
            f"    if (v[{mo}] != 1.0)\n"
            f'        add_problem(msg, len, "measurement_output = false: this native FMU runs '
            f"the law on the output; FtcfController{n}Native runs it on the whole state (a "
            f'structural choice)");'
        )
        checks.append(
            f"    if (as_int(v[{do}]) != {order})\n"
            f'        add_problem(msg, len, "differentiator_order = %d: this native FMU is '
            f'generated for order {order} (a structural size)", as_int(v[{do}]));'
        )
        for name, lo, hi, lo_open in (
            ("lipschitz", 0.0, math.inf, True),
            ("bandwidth", 0.0, math.inf, True),
            ("degree", 0.0, 0.5, False),
        ):
            checks.append(
                _range_check(vars_, f"differentiator_{name}", lo, hi, lo_open, hi == math.inf)
            )
    fr = vr["fuzzy_rules"]
    checks.append(
        f"    if (as_int(v[{fr}]) != G)\n"
        f'        add_problem(msg, len, "fuzzy_rules = %d: this native FMU is generated for '
        f'%d fuzzy rules (a structural size)", as_int(v[{fr}]), G);'
    )
    lo, hi = vr["fuzzy_centre_min"], vr["fuzzy_centre_max"]
    checks.append(_range_check(vars_, "fuzzy_centre_min", -math.inf, math.inf, True, True))
    checks.append(_range_check(vars_, "fuzzy_centre_max", -math.inf, math.inf, True, True))
    if g > 1:
        checks.append(
            f"    if (!(v[{hi}] > v[{lo}]))\n"
            f'        add_problem(msg, len, "fuzzy_centre_max = %g must be greater than '
            f'fuzzy_centre_min = %g", v[{hi}], v[{lo}]);'
        )
    for name, rlo, rhi, lo_open, hi_open in RANGES:
        if rhi is None:
            rhi = f"1.0 + v[{vr['p']}]"
        if name in PER_STEP:
            labels = [f"{name}[{m + 1}]" for m in range(n)]
        elif name in PER_FILTER:
            labels = [f"{name}[{m + 1}]" for m in range(n - 1)]
        else:
            assert name in SCALARS
            labels = [name]
        checks += [_range_check(vars_, lab, rlo, rhi, lo_open, hi_open) for lab in labels]
    checks.append(_range_check(vars_, "fuzzy_width", 0.0, math.inf, True, True))
    return checks


def _plant_glue(vars_: Vars, key: str, gen) -> str:
    from ftcf_fmu.compiled.codegen import plant_layout  # deferred: loads casadi (19 ms)

    cls = key if isinstance(key, type) else plants.PLANTS[key]
    n, vr = cls.n, vars_.vr
    rhs, step = gen
    lines = [f"#define NX {n}", f"#define NPP {rhs.size1_in(4)}"]
    lines.append(vars_.array("VR_IN", ["u"] + [f"d_ext[{m + 1}]" for m in range(n)]))
    lines.append(vars_.array("VR_X0", [f"x0[{m + 1}]" for m in range(n)]))
    lines.append(vars_.array("VR_OUT", [cls.STATES[m][0] for m in range(n)] + ["y"]))
    lines.append(f"#define VR_SUBSTEPS {vr['substeps']}")
    body, k = [], 0
    for name, size in plant_layout(cls):
        if size == 1:
            body.append(f"    p[{k}] = v[{vr[name]}]; /* {name} */")
        else:
            for m in range(size):
                body.append(f"    p[{k + m}] = v[{vr[f'{name}[{m + 1}]']}]; /* {name}[{m + 1}] */")
        k += size
    lines += _c_function("gather_values(const double *v, double *p)", body)
    checks = []
    for name, spec in cls.PARAMETERS.items():
        checks.append(_range_check(vars_, name, spec.lo, spec.hi, spec.lo_open, True))
    for m in range(n):
        checks.append(_range_check(vars_, f"d_amplitude[{m + 1}]", -math.inf, math.inf, True, True))
        checks.append(_range_check(vars_, f"d_frequency[{m + 1}]", 0.0, math.inf, False, True))
        checks.append(_range_check(vars_, f"d_phase[{m + 1}]", -math.inf, math.inf, True, True))
    for m in range(n):
        x0 = vr[f"x0[{m + 1}]"]
        checks.append(
            f'    if (!isfinite(v[{x0}])) add_problem(msg, len, "x0[{m + 1}] = %s is '
            f'not finite", isnan(v[{x0}]) ? "nan" : v[{x0}] > 0 ? "inf" : "-inf");'
        )
    checks.append(_substeps_check(vars_))
    lines += _c_function("validate(const double *v, char *msg, size_t len)", checks)
    lines += _macros({"PLANT_RHS": rhs, "PLANT_STEP": step})
    lines.append('#define KIND_HEADER "plant.h"')
    return "\n".join(lines)


def _reference_glue(vars_: Vars, gen, prefix: str) -> str:

    vr = vars_.vr
    lines = [f"#define NPR {len(REFERENCE_LAYOUT)}", f"#define VR_KIND {vr['kind']}"]
    lines.append(vars_.array("VR_OUT", ["xd", "xd_dot"]))
    body = [
        f"    p[{k}] = v[{vr[name]}]; /* {name} */" for k, (name, _) in enumerate(REFERENCE_LAYOUT)
    ]
    lines += _c_function("gather_values(const double *v, double *p)", body)
    lo, hi = min(REFERENCE_CODES.values()), max(REFERENCE_CODES.values())
    ok, text = f"{{x}} >= {lo} && {{x}} <= {hi}", f"is not one of {REFERENCE_CODES_TEXT}"
    checks = [_int_check(vars_, "kind", ok, text)]
    for name in ("amplitude", "phase", "offset"):
        checks.append(_range_check(vars_, name, -math.inf, math.inf, True, True))
    checks.append(_range_check(vars_, "frequency", 0.0, math.inf, False, True))
    lines += _c_function("validate(const double *v, char *msg, size_t len)", checks)
    for what in ("ARG", "RES", "IW", "W"):
        size = max(getattr(f, f"sz_{what.lower()}")() for f in gen)
        lines.append(f"#define REF_SZ_{what} {size}")
    # the kinds' table (core/reference.py, SIGNALS): the function of code c at c - lo
    assert sorted(REFERENCE_CODES.values()) == list(range(lo, hi + 1))
    by_code = sorted(REFERENCE_CODES, key=REFERENCE_CODES.get)
    lines += [f"#define REF_KIND_MIN {lo}", f"#define REF_KIND_COUNT {hi - lo + 1}"]
    lines.append(f"#define REF_FUNCTIONS {{{', '.join(f'{prefix}_{k}' for k in by_code)}}}")
    lines.append('#define KIND_HEADER "reference.h"')
    return "\n".join(lines)


def _c_function(signature: str, body: list[str]) -> list[str]:
    """``static void <signature> { <body> }`` as lines of model.h."""
    return [f"static void {signature} {{", *body, "}"]


def _macros(functions: dict) -> list[str]:
    """``#define {MACRO} <name>`` and its four sizes for each generated function."""
    lines = []
    for macro, f in functions.items():
        lines += _sizes(macro, f) + [f"#define {macro} {f.name()}"]
    return lines


def _sizes(macro: str, f) -> list[str]:
    return [
        f"#define {macro}_SZ_{w} {getattr(f, f'sz_{w.lower()}')()}"
        for w in ("ARG", "RES", "IW", "W")
    ]


def kind_glue(vars_: Vars, kind, nid: str) -> tuple[list, str, str]:
    """The generated functions of the FMU ``kind`` (:func:`~ftcf_fmu.fmu.native.build.
    _kind`'s), named after the identifier ``nid``, their glue for ``model.h`` and the
    header of the kind's semantics (``c/controller.h``, ``plant.h``, ``reference.h``)."""
    from ftcf_fmu.compiled import codegen as lc  # deferred: loads casadi (19 ms)

    if kind[0] == "controller":
        order = kind[3] if len(kind) > 3 else None
        gen = lc.controller_functions(kind[1], kind[2], nid, order=order)
        gen += lc.hold_functions(kind[1], kind[2], nid, order=order)
        return gen, _controller_glue(vars_, kind[1], kind[2], gen, order), "controller.h"
    if kind[0] == "plant":
        gen = lc.plant_functions(kind[1], nid, with_step=True)
        return gen, _plant_glue(vars_, kind[1], gen), "plant.h"
    gen = lc.reference_functions(nid)
    return gen, _reference_glue(vars_, gen, nid), "reference.h"
