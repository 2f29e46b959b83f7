"""Native FMUs: the pythonfmu FMUs' interface over C generated from the same Python.

For every pythonfmu FMU that the builder makes (controller, plant, reference), a
native twin ``<ModelIdentifier>Native.fmu``: an FMI 2.0 co-simulation source FMU with
no Python in it. Its modelDescription.xml is the pythonfmu FMU's (the same variable
names, value references, causalities, descriptions, units, ranges, start values and
DefaultExperiment), with its own model identifier, GUID and ``<SourceFiles>``. Its C:

* ``<id>_gen.c``/``.h``: the law (``Law.rhs``, ``Law.initial_state``), the plant's
  ``Plant.rhs`` or ``Reference.evaluate``, traced by :mod:`ftcf_fmu.fmu.native.codegen`
  and written by CasADi's code generator (libm only);
* ``model.h``: generated here from the modelDescription: the variable table, start
  values, the parameter checks (from the same range tables as the Python,
  :data:`ftcf_fmu.core.params.RANGES` and the plants' ``ParamSpec``) and the glue;
* ``fmi2.c`` and ``controller.h``/``plant.h``/``reference.h``: the hand-written
  FMI 2.0 wrapper (``ftcf_fmu/fmu/native/c/``), compiled with
  ``-Wall -Wextra -Werror``.

Only structural sizes are fixed per FMU (the order n and the number of fuzzy rules);
every parameter is read at run time. The FMI headers come from fmpy's ``c-code``.
Building needs CasADi and a C compiler (:func:`native_unavailable` says which is
missing).
"""

from __future__ import annotations

import hashlib
import math
import re
import shutil
import subprocess
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import ftcf_fmu
from ftcf_fmu import plants
from ftcf_fmu.core.law import SUBSTEPS_MAX, law_size, value_layout
from ftcf_fmu.core.params import PER_FILTER, PER_STEP, RANGES, SCALARS
from ftcf_fmu.errors import FtcfError
from ftcf_fmu.fmu.archive import write_fmu
from ftcf_fmu.fmu.names import _camel
from ftcf_fmu.fmu.native.toolchain import (
    HOST_PLATFORM,
    PLATFORMS,
    WARNINGS,
    Platform,
    _fmi_headers,
    _platform_compiler,
    buildable_platforms,
    native_unavailable,
)

__all__ = [
    "FMI3_DIR",
    "FMI3_SUFFIX",
    "NATIVE_SUFFIX",
    "PLATFORMS",
    "Platform",
    "buildable_platforms",
    "build_native",
    "build_native3",
    "native_identifier",
    "native_unavailable",
]

NATIVE_SUFFIX = "Native"
FMI3_SUFFIX = "Fmi3"
#: the FMI 3.0 FMUs' subfolder of the FMU folder: FMI 2.0 and 3.0 kept apart, as the
#: Reference FMUs do, so a script that loads every FMU of a folder with one version's
#: API keeps working
FMI3_DIR = "fmi3"
WRAPPER3 = "fmi3.c"
C_DIR = Path(__file__).resolve().parent / "c"
#: Between a controller's identifier and NATIVE_SUFFIX: its twin of the law on the output.
OUTPUT_SUFFIX = "Output"
WRAPPER = "fmi2.c"
_GUID_NAMESPACE = uuid.UUID("0b7d6f0e-3a1c-4f55-8e2b-6f4d5a1c9e21")


def native_identifier(model_identifier: str, *, output: bool = False) -> str:
    """``FtcfController2`` -> ``FtcfController2Native`` (both fit in one folder); with
    ``output``, the twin of the law on the output: ``FtcfController2OutputNative``
    (docs/law.md §9.5)."""
    return model_identifier + (OUTPUT_SUFFIX if output else "") + NATIVE_SUFFIX


# ------------------------------------------------------------------ the variables
class _Vars:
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


def _range_check(vars_: _Vars, name: str, lo, hi, lo_open: bool, hi_open: bool) -> str:
    hi_c = hi if isinstance(hi, str) else _c(hi)
    return (
        f'    check_range(msg, len, "{name}", v[{vars_.vr[name]}], {_c(lo)}, {hi_c}, '
        f"{int(lo_open)}, {int(hi_open)});"
    )


def _int_check(vars_: _Vars, name: str, ok: str, text: str) -> str:
    vr = vars_.vr[name]
    return (
        f"    if (!({ok.format(x=f'as_int(v[{vr}])')}))\n"
        f'        add_problem(msg, len, "{name} = %d {text}", as_int(v[{vr}]));'
    )


def _substeps_check(vars_: _Vars) -> str:
    return _int_check(
        vars_,
        "substeps",
        f"{{x}} >= 1 && {{x}} <= {SUBSTEPS_MAX}",
        f"is outside [1, {SUBSTEPS_MAX}]",
    )


# ------------------------------------------------------------------------ per kind
def _controller_glue(vars_: _Vars, n: int, g: int, gen, prefix: str, order=None) -> str:
    """``order``: the law on the output with a differentiator of that order (§9)."""
    vr = vars_.vr
    lines = [f"#define N {n}", f"#define G {g}"]
    if order is not None:  # the x_hat outputs read w_1..w_{n-1} of the state
        lines.append(f"#define XHAT_W0 {law_size(n, g)}")
    rhs, init = gen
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
    # The checks: the project's one range table, then what only the FMU has.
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
    lines += _c_function("validate(const double *v, char *msg, size_t len)", checks)
    lines += _sizes("LAW_RHS", rhs) + _sizes("LAW_INIT", init)
    lines += [
        f"#define LAW_RHS {prefix}_rhs",
        f"#define LAW_INIT {prefix}_init",
        '#define KIND_HEADER "controller.h"',
    ]
    return "\n".join(lines)


def _plant_glue(vars_: _Vars, key: str, gen, prefix: str) -> str:
    from ftcf_fmu.fmu.native.codegen import plant_layout

    cls = key if isinstance(key, type) else plants.PLANTS[key]
    n, vr = cls.n, vars_.vr
    (rhs,) = gen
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
    lines += _sizes("PLANT_RHS", rhs)
    lines += [f"#define PLANT_RHS {prefix}_rhs", '#define KIND_HEADER "plant.h"']
    return "\n".join(lines)


def _reference_glue(vars_: _Vars, gen, prefix: str) -> str:
    from ftcf_fmu.core.reference import REFERENCE_CODES, REFERENCE_CODES_TEXT, REFERENCE_LAYOUT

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
    lines += [f"#define REF_KIND_{k.upper()} {c}" for k, c in REFERENCE_CODES.items()]
    lines += [f"#define REF_{k.upper()} {prefix}_{k}" for k in REFERENCE_CODES]
    lines.append('#define KIND_HEADER "reference.h"')
    return "\n".join(lines)


def _c_function(signature: str, body: list[str]) -> list[str]:
    """``static void <signature> { <body> }`` as lines of model.h."""
    return [f"static void {signature} {{", *body, "}"]


def _sizes(macro: str, f) -> list[str]:
    return [
        f"#define {macro}_SZ_{w} {getattr(f, f'sz_{w.lower()}')()}"
        for w in ("ARG", "RES", "IW", "W")
    ]


# ------------------------------------------------------------- continuous states
def state_names(kind) -> list[tuple[str, str]]:
    """The continuous states of Model Exchange, ``(name, description)`` in the order of
    the C state vector: the law's flat state (:class:`ftcf_fmu.core.law.Law`'s slices
    ``z1, z2, psi, xi, theta_hat``), the plant's ``x``; the reference has none."""
    if kind[0] == "controller":
        n, g = kind[1], kind[2]
        order = kind[3] if len(kind) > 3 else None
        out = [
            (f"state.z1[{m}]", f"command filter {m}: z_{{{m},1}} = pi_{m + 1}") for m in range(1, n)
        ]
        out += [
            (f"state.z2[{m}]", f"command filter {m}: z_{{{m},2}}, taken as pi_{m + 1}'")
            for m in range(1, n)
        ]
        out += [(f"state.psi[{m}]", f"compensation signal psi_{m}") for m in range(1, n + 1)]
        out += [(f"state.xi[{m}]", f"disturbance observer state xi_{m}") for m in range(1, n + 1)]
        out += [
            (f"state.theta_hat[{m},{j}]", f"adaptive weight of fuzzy rule {j} of step {m}")
            for m in range(1, n + 1)
            for j in range(1, g + 1)
        ]
        if order is not None:  # docs/law.md §9.2
            out += [
                (f"state.w[{i}]", f"differentiator state w_{i}, the estimate of y^({i})")
                for i in range(order + 1)
            ]
        return out
    if kind[0] == "plant":
        return [
            (f"state.x[{m}]", f"plant state x_{m}") for m in range(1, _plant_class(kind[1]).n + 1)
        ]
    return []


def _add_states(root: ET.Element, states: list[tuple[str, str]]) -> None:
    """The continuous states and their derivatives as local variables after the others,
    ``<Derivatives>``, and the states in the outputs' dependencies and InitialUnknowns."""
    mv = root.find("ModelVariables")
    first_vr = len(mv)
    nx = len(states)
    base = len(mv)  # 1-based index of the first state: base + 1
    for i, (name, desc) in enumerate(states):
        sv = ET.SubElement(
            mv,
            "ScalarVariable",
            {
                "name": name,
                "valueReference": str(first_vr + i),
                "description": desc,
                "causality": "local",
                "variability": "continuous",
                "initial": "calculated",
            },
        )
        ET.SubElement(sv, "Real")
    for i, (name, _) in enumerate(states):
        sv = ET.SubElement(
            mv,
            "ScalarVariable",
            {
                "name": f"der({name})",
                "valueReference": str(first_vr + nx + i),
                "description": f"derivative of {name}",
                "causality": "local",
                "variability": "continuous",
                "initial": "calculated",
            },
        )
        ET.SubElement(sv, "Real", {"derivative": str(base + 1 + i)})
    root.set("numberOfEventIndicators", "0")
    ms = root.find("ModelStructure")
    state_idx = [str(base + 1 + i) for i in range(nx)]
    for u in ms.find("Outputs"):
        deps = u.get("dependencies")
        if deps is not None:  # the outputs depend on the states too (Model Exchange)
            u.set("dependencies", " ".join(deps.split() + state_idx))
    if nx:
        der = ET.Element("Derivatives")
        for i in range(nx):
            ET.SubElement(der, "Unknown", {"index": str(base + nx + 1 + i)})
        ms.insert(list(ms).index(ms.find("Outputs")) + 1, der)
        init = ms.find("InitialUnknowns")
        for i in range(2 * nx):
            ET.SubElement(init, "Unknown", {"index": str(base + 1 + i)})


# ------------------------------------------------------------------------- build
def _plant_class(key):
    """A built-in plant's class by its key, or the class itself (a plant from equations)."""
    return key if isinstance(key, type) else plants.PLANTS[key]


def _kind(md_root: ET.Element, model_identifier: str):
    """("controller", n, g) / ("plant", key) / ("reference",) from the pythonfmu FMU."""
    m = re.fullmatch(r"FtcfController(\d+)", model_identifier)
    if m:
        names = {sv.get("name"): sv for sv in md_root.find("ModelVariables")}
        g = int(names["fuzzy_rules"][0].get("start"))
        return ("controller", int(m.group(1)), g)
    for key in plants.PLANTS:
        if model_identifier == f"FtcfPlant{_camel(key)}":
            return ("plant", key)
    if model_identifier == "FtcfReference":
        return ("reference",)
    raise FtcfError(f"{model_identifier} has no native twin (controllers, plants, reference)")


def _description(root: ET.Element, kind) -> None:
    extra = (
        " Native FMU: C generated from the same Python law by CasADi, no Python needed in the host."
    )
    if kind[0] == "controller":
        law = (
            ", measurement_output = false"
            if len(kind) < 4 or kind[3] is None
            else f", measurement_output = true, differentiator_order = {kind[3]}"
        )
        extra += (
            f" Structural sizes fixed in this FMU: n = {kind[1]}, fuzzy_rules = {kind[2]}"
            f"{law} (another value fails exitInitializationMode)."
        )
    root.set("description", root.get("description", "") + extra)


def build_native(
    pythonfmu_fmu: Path,
    out_dir: Path | None = None,
    *,
    platforms=None,
    plant_class: type | None = None,
    output: bool = False,
) -> Path:
    """Build the native twin of ``pythonfmu_fmu`` next to it (or into ``out_dir``), with
    a binary for each of ``platforms`` (default: :func:`buildable_platforms`) that has an
    FMI 2.0 folder name. ``output`` (a controller): the twin of the law on the output,
    with a differentiator of order n (docs/law.md §9.5)."""
    import casadi

    from ftcf_fmu.fmu.native import codegen as lc

    pythonfmu_fmu = Path(pythonfmu_fmu)
    out_dir = Path(out_dir or pythonfmu_fmu.parent)
    why = native_unavailable()
    if why:
        raise FtcfError(f"cannot build native FMUs: {why}")
    with zipfile.ZipFile(pythonfmu_fmu) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    mid = root.find("CoSimulation").get("modelIdentifier")
    nid = native_identifier(mid, output=output)
    kind = ("plant", plant_class) if plant_class is not None else _kind(root, mid)
    if output:
        if kind[0] != "controller":
            raise FtcfError(f"{mid}: only a controller has a twin of the law on the output")
        kind = (*kind, kind[1])  # the differentiator's order: n
        for sv in root.find("ModelVariables"):
            if sv.get("name") == "measurement_output":
                sv[0].set("start", "true")
            elif sv.get("name") == "differentiator_order":
                sv[0].set("start", str(kind[3]))
    states = state_names(kind)
    first_state_vr = len(root.find("ModelVariables"))
    _add_states(root, states)
    vars_ = _Vars(root)
    if kind[0] == "controller":
        order = kind[3] if len(kind) > 3 else None
        gen = lc.controller_functions(kind[1], kind[2], nid, order=order)
        glue = _controller_glue(vars_, kind[1], kind[2], gen, nid, order)
        header = "controller.h"
    elif kind[0] == "plant":
        gen = lc.plant_functions(kind[1], nid)
        glue = _plant_glue(vars_, kind[1], gen, nid)
        header = "plant.h"
    else:
        gen = lc.reference_functions(nid)
        glue = _reference_glue(vars_, gen, nid)
        header = "reference.h"

    # The modelDescription: the pythonfmu FMU's, with this FMU's identity and sources.
    root.set("generationTool", f"ftcf-fmu {ftcf_fmu.__version__} (CasADi {casadi.__version__})")
    root.set("modelName", nid)
    _description(root, kind)
    cs = root.find("CoSimulation")
    for k in list(cs.attrib):
        del cs.attrib[k]
    cs.attrib.update(
        {
            "modelIdentifier": nid,
            "needsExecutionTool": "false",
            "canHandleVariableCommunicationStepSize": "true",
            "canInterpolateInputs": "false",
            "maxOutputDerivativeOrder": "0",
            "canRunAsynchronuously": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canNotUseMemoryManagementFunctions": "false",
            "canGetAndSetFMUstate": "true",
            "canSerializeFMUstate": "true",
            "providesDirectionalDerivative": "false",
        }
    )
    for old in cs.findall("SourceFiles"):
        cs.remove(old)
    gen_c = f"{nid}_gen.c"
    sf = ET.SubElement(cs, "SourceFiles")
    for name in (WRAPPER, gen_c):
        ET.SubElement(sf, "File", {"name": name})
    # Model Exchange from the same binary (one .fmu, both interfaces, as the Reference
    # FMUs): no events, so the host need not call fmi2CompletedIntegratorStep.
    me = ET.Element(
        "ModelExchange",
        {
            "modelIdentifier": nid,
            "needsExecutionTool": "false",
            "completedIntegratorStepNotNeeded": "true",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canNotUseMemoryManagementFunctions": "false",
            "canGetAndSetFMUstate": "true",
            "canSerializeFMUstate": "true",
            "providesDirectionalDerivative": "false",
        },
    )
    me.append(ET.fromstring(ET.tostring(sf)))
    for old in root.findall("ModelExchange"):
        root.remove(old)
    root.insert(list(root).index(cs), me)
    root.set("guid", "{00000000-0000-0000-0000-000000000000}")
    ET.indent(root, space="  ")
    body = ET.tostring(root, encoding="unicode")
    guid = f"{{{uuid.uuid5(_GUID_NAMESPACE, hashlib.sha256(body.encode()).hexdigest())}}}"
    body = body.replace('guid="{00000000-0000-0000-0000-000000000000}"', f'guid="{guid}"', 1)
    md_text = '<?xml version="1.0" encoding="UTF-8"?>\n' + body + "\n"

    model_h = "\n".join(
        [
            f"/* {nid}: generated by ftcf_fmu/fmu/native/build.py from {mid}'s modelDescription;",
            " * do not edit. Included by fmi2.c. */",
            "#ifndef FTCF_MODEL_H",
            "#define FTCF_MODEL_H",
            f'#define MODEL_IDENTIFIER "{nid}"',
            f'#define MODEL_GUID "{guid}"',
            f'#include "{nid}_gen.h"',
            vars_.table(),
            glue,
            f"#define MD_NX {len(states)} /* continuous states (Model Exchange) */",
            *(
                [
                    f"#define VR_STATE0 {first_state_vr}",
                    f"#define VR_DER0 {first_state_vr + len(states)}",
                ]
                if states
                else []
            ),
            "#endif",
            "",
        ]
    )

    with tempfile.TemporaryDirectory(prefix="ftcf_native_") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        lc.generate_c(gen, src / gen_c)
        (src / "model.h").write_text(model_h)
        for name in (WRAPPER, header):
            shutil.copyfile(C_DIR / name, src / name)
        files = {"modelDescription.xml": md_text.encode()}
        plats = buildable_platforms() if platforms is None else platforms
        files |= _binaries(src, [WRAPPER, gen_c], Path(tmp), nid, plats, 2)
        for p in sorted(src.iterdir()):
            files[f"sources/{p.name}"] = p.read_bytes()
    return write_fmu(out_dir / f"{nid}.fmu", files)


def compile_binary(src: Path, sources: list[str], out: Path, platform: str = HOST_PLATFORM) -> None:
    """Compile the wrapper with ``-Wall -Wextra -Werror`` and the generated C (CasADi's
    output, with warnings off) into one shared library for ``platform`` (a key of
    :data:`PLATFORMS`) that needs only the C runtime and its maths library."""
    p = PLATFORMS[platform]
    cc = _platform_compiler(p)
    if cc is None:
        raise FtcfError(f"no C compiler for {platform} (apt-get install {p.package})")
    inc = ["-I", str(src), "-I", str(_fmi_headers())]
    objs = []
    obj_dir = out.parent / f"obj-{platform}"
    obj_dir.mkdir(exist_ok=True)
    for name in sources:
        obj = obj_dir / (Path(name).stem + ".o")
        flags = WARNINGS if name in (WRAPPER, WRAPPER3) else ("-w",)
        cmd = [
            cc,
            "-c",
            "-std=c99",
            "-O2",
            *p.compile_flags,
            *flags,
            *inc,
            str(src / name),
            "-o",
            str(obj),
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise FtcfError(f"compiling {name} for {platform} failed:\n{proc.stderr.strip()}")
        objs.append(str(obj))
    proc = subprocess.run(
        [cc, *objs, "-o", str(out), *p.link_flags], capture_output=True, text=True
    )
    if proc.returncode != 0:
        raise FtcfError(f"linking {out.name} for {platform} failed:\n{proc.stderr.strip()}")


def _binaries(src: Path, sources: list[str], tmp: Path, mid: str, platforms, version: int):
    """``{"binaries/<folder>/<mid><ext>": bytes}`` for each platform (FMI 2.0's or 3.0's
    folder names; a platform without an FMI 2.0 name gets no FMI 2.0 binary)."""
    files = {}
    for name in platforms:
        p = PLATFORMS[name]
        folder = p.fmi2 if version == 2 else p.fmi3
        if folder is None:
            continue
        out = tmp / f"{name}-{mid}{p.extension}"
        compile_binary(src, sources, out, name)
        files[f"binaries/{folder}/{mid}{p.extension}"] = out.read_bytes()
    return files


# ------------------------------------------------------------------------ FMI 3.0
_FMI3_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def _fmi3_description(root: ET.Element, nid3: str) -> tuple[str, int, int]:
    """The FMI 3.0 modelDescription of a native FMI 2.0 FMU's (the same variables and
    value references, scalars; plus the independent ``time``), its number of continuous
    states and the value reference of ``time``."""
    mv2 = list(root.find("ModelVariables"))
    vr_of_index = {i + 1: sv.get("valueReference") for i, sv in enumerate(mv2)}
    vr_time = len(mv2)
    keep = (
        "modelName",
        "description",
        "author",
        "version",
        "license",
        "generationTool",
        "variableNamingConvention",
    )
    attrs = {"fmiVersion": "3.0", **{k: root.get(k) for k in keep if root.get(k) is not None}}
    attrs["instantiationToken"] = root.get("guid")
    md = ET.Element("fmiModelDescription", attrs)
    common = {
        "modelIdentifier": nid3,
        "needsExecutionTool": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canGetAndSetFMUState": "true",
        "canSerializeFMUState": "true",
        "providesDirectionalDerivatives": "false",
    }
    ET.SubElement(md, "ModelExchange", {**common, "needsCompletedIntegratorStep": "false"})
    ET.SubElement(
        md,
        "CoSimulation",
        {
            **common,
            "canHandleVariableCommunicationStepSize": "true",
            "hasEventMode": "false",
            "providesIntermediateUpdate": "false",
        },
    )
    for tag in ("UnitDefinitions", "LogCategories", "DefaultExperiment"):
        el = root.find(tag)
        if el is not None:
            el = ET.fromstring(ET.tostring(el))
            for cat in el.iter("Category"):  # FMI 3.0's status names
                if cat.get("description"):
                    cat.set("description", cat.get("description").replace("fmi2", "fmi3"))
            md.append(el)
    mv = ET.SubElement(md, "ModelVariables")
    ET.SubElement(
        mv,
        "Float64",
        {
            "name": "time",
            "valueReference": str(vr_time),
            "causality": "independent",
            "variability": "continuous",
            "description": "simulation time",
        },
    )
    for sv in mv2:
        typ = sv[0]
        a = {
            k: sv.get(k)
            for k in (
                "name",
                "valueReference",
                "description",
                "causality",
                "variability",
                "initial",
            )
            if sv.get(k) is not None
        }
        for k in ("start", "unit", "min", "max"):
            if typ.get(k) is not None:
                a[k] = typ.get(k)
        if typ.get("derivative") is not None:  # FMI 3: the state's value reference
            a["derivative"] = vr_of_index[int(typ.get("derivative"))]
        ET.SubElement(mv, _FMI3_TYPE[typ.tag], a)
    ms2, ms = root.find("ModelStructure"), ET.SubElement(md, "ModelStructure")

    def vrs(deps):
        return " ".join(vr_of_index[int(d)] for d in deps.split())

    for u in ms2.find("Outputs"):
        a = {"valueReference": vr_of_index[int(u.get("index"))]}
        if u.get("dependencies") is not None:
            a["dependencies"] = vrs(u.get("dependencies"))
        ET.SubElement(ms, "Output", a)
    der = ms2.find("Derivatives")
    nx = 0 if der is None else len(der)
    for u in [] if der is None else der:
        ET.SubElement(
            ms, "ContinuousStateDerivative", {"valueReference": vr_of_index[int(u.get("index"))]}
        )
    for u in ms2.find("InitialUnknowns"):
        ET.SubElement(ms, "InitialUnknown", {"valueReference": vr_of_index[int(u.get("index"))]})
    ET.indent(md, space="  ")
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(md, encoding="unicode"),
        nx,
        vr_time,
    )


def build_native3(native_fmu: Path, out_dir: Path | None = None, *, platforms=None) -> Path:
    """The FMI 3.0 twin ``<id>Fmi3.fmu`` of a native FMI 2.0 FMU (co-simulation and
    Model Exchange), in ``out_dir`` (default: the subfolder :data:`FMI3_DIR` next to the
    FMI 2.0 FMU): its sources, the adapter ``fmi3.c`` over ``fmi2.c`` and an FMI 3.0
    modelDescription; nothing generated again. A binary for each of ``platforms``
    (default: :func:`buildable_platforms`) under FMI 3.0's platform tuples."""
    native_fmu = Path(native_fmu)
    out_dir = Path(out_dir or native_fmu.parent / FMI3_DIR)
    with zipfile.ZipFile(native_fmu) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
        sources = {
            n[len("sources/") :]: zf.read(n)
            for n in zf.namelist()
            if n.startswith("sources/") and not n.endswith("/")
        }
    nid = root.find("CoSimulation").get("modelIdentifier")
    nid3 = nid + FMI3_SUFFIX
    md_text, nx, vr_time = _fmi3_description(root, nid3)
    gen_c = f"{nid}_gen.c"
    sources["fmi3_model.h"] = (
        f"/* {nid3}: generated by ftcf_fmu/fmu/native/build.py; included by fmi3.c. */\n"
        f"#define FTCF_NX {nx}\n#define FTCF_VR_TIME {vr_time}\n"
    ).encode()
    sources[WRAPPER3] = (C_DIR / WRAPPER3).read_bytes()
    build = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    cfg = ET.SubElement(build, "BuildConfiguration", {"modelIdentifier": nid3})
    fs = ET.SubElement(cfg, "SourceFileSet", {"language": "C99"})
    for name in (WRAPPER, WRAPPER3, gen_c):
        ET.SubElement(fs, "SourceFile", {"name": name})
    ET.indent(build, space="  ")
    sources["buildDescription.xml"] = (
        '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(build, encoding="unicode") + "\n"
    ).encode()
    with tempfile.TemporaryDirectory(prefix="ftcf_native3_") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        for name, data in sources.items():
            (src / name).write_bytes(data)
        shutil.copyfile(_fmi_headers() / "fmi3Functions.h", src / "fmi3Functions.h")
        files = {"modelDescription.xml": (md_text + "\n").encode()}
        plats = buildable_platforms() if platforms is None else platforms
        files |= _binaries(src, [WRAPPER, WRAPPER3, gen_c], Path(tmp), nid3, plats, 3)
        for name, data in sources.items():
            files[f"sources/{name}"] = data
    return write_fmu(out_dir / f"{nid3}.fmu", files)
