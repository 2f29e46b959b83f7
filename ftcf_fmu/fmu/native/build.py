"""Native FMUs: the pythonfmu FMUs' interface over C generated from the same Python.

For every pythonfmu FMU that the builder makes (controller, plant, reference), a
native twin ``<ModelIdentifier>Native.fmu``: an FMI 2.0 co-simulation source FMU with
no Python in it. Its modelDescription.xml is the pythonfmu FMU's (the same variable
names, value references, causalities, descriptions, units, ranges, start values and
DefaultExperiment), with its own model identifier, GUID and ``<SourceFiles>``. Its C:

* ``<id>_gen.c``/``.h``: the law (``Law.rhs``, ``Law.initial_state``), the plant's
  ``Plant.rhs`` or ``Reference.evaluate``, traced by :mod:`ftcf_fmu.compiled.codegen`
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
import os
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
from ftcf_fmu.compiled.toolchain import (
    HOST_PLATFORM,
    PLATFORMS,
    WARNINGS,
    Platform,
    _fmi_headers,
    _platform_compiler,
    buildable_platforms,
    native_unavailable,
)
from ftcf_fmu.errors import FtcfError
from ftcf_fmu.fmu.archive import write_fmu
from ftcf_fmu.fmu.names import _camel
from ftcf_fmu.fmu.native.bincache import cached_binary
from ftcf_fmu.fmu.native.glue import Vars, kind_glue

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


def _native_description(root: ET.Element, kind, nid: str, gen_c: str) -> tuple[str, str]:
    """The native FMU's modelDescription (the pythonfmu FMU's ``root``, with this FMU's
    identity, sources and both interfaces) and its GUID (from its text: a rebuild gives
    the same)."""
    import casadi  # deferred: casadi, 17 ms at start-up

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
    return md_text, guid


def _model_h(nid: str, mid: str, guid: str, vars_: Vars, glue: str, nx: int, vr0: int) -> str:
    """The native FMU's ``model.h``: its identity, variables and glue, and its ``nx``
    continuous states' value references from ``vr0`` (Model Exchange)."""
    return "\n".join(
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
            f"#define MD_NX {nx} /* continuous states (Model Exchange) */",
            *(
                [
                    f"#define VR_STATE0 {vr0}",
                    f"#define VR_DER0 {vr0 + nx}",
                ]
                if nx
                else []
            ),
            "#endif",
            "",
        ]
    )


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
    from ftcf_fmu.compiled import codegen as lc  # deferred: loads casadi (18 ms)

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
    vars_ = Vars(root)
    gen, glue, header = kind_glue(vars_, kind, nid)

    gen_c = f"{nid}_gen.c"
    md_text, guid = _native_description(root, kind, nid, gen_c)
    model_h = _model_h(nid, mid, guid, vars_, glue, len(states), first_state_vr)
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
    folder names; a platform without an FMI 2.0 name gets no FMI 2.0 binary). The
    platforms compile at once, one compiler process each (a thread waits on each): on
    this 2-core machine a build of 29 FMUs with an empty cache went from 55.6 s to 47 s."""
    from concurrent.futures import ThreadPoolExecutor  # deferred: 9 ms at start-up

    jobs = []
    for name in platforms:
        p = PLATFORMS[name]
        folder = p.fmi2 if version == 2 else p.fmi3
        if folder is not None:  # (platform, the compiler's output, the FMU's path)
            jobs.append(
                (name, tmp / f"{name}-{mid}{p.extension}", f"binaries/{folder}/{mid}{p.extension}")
            )

    def one(job):  # compiled only if its binary is not in the cache
        name, out, _ = job
        cached_binary(src, sources, out, name, compile_binary)
        return out.read_bytes()

    workers = max(1, min(len(jobs), os.cpu_count() or 1))
    with ThreadPoolExecutor(max_workers=workers) as pool:
        built = list(pool.map(one, jobs))  # in order; the first failure is raised
    return {key: data for (_, _, key), data in zip(jobs, built, strict=True)}


# ------------------------------------------------------------------------ FMI 3.0
_FMI3_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def _fmi3_variables(md: ET.Element, mv2: list, vr_of_index: dict, vr_time: int) -> None:
    """FMI 3.0's ModelVariables in ``md``: ``time``, then the FMI 2.0 variables ``mv2`` as
    scalars of their FMI 3.0 types (a state's ``derivative`` by value reference)."""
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


def _fmi3_structure(md: ET.Element, ms2: ET.Element, vr_of_index: dict) -> int:
    """FMI 3.0's ModelStructure in ``md`` from the FMI 2.0 one ``ms2`` (indices become
    value references); the number of continuous states."""
    ms = ET.SubElement(md, "ModelStructure")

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
    return nx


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
    _fmi3_variables(md, mv2, vr_of_index, vr_time)
    nx = _fmi3_structure(md, root.find("ModelStructure"), vr_of_index)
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
