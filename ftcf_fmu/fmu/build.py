"""Build the FMUs with pythonfmu and post-process their modelDescription.xml.

pythonfmu writes no units, no output dependencies and no InitialUnknowns, and a
fresh GUID and timestamp on every build. :func:`postprocess` adds UnitDefinitions,
units and min/max, ModelStructure/Outputs with their dependencies,
InitialUnknowns, the DefaultExperiment and the capability flags, and replaces the
GUID by one derived from the description itself, so the same sources give the
same modelDescription.xml (and the same .fmu bytes) on every build.

``needsExecutionTool = "false"``: the FMU runs inside the host process (its binary
embeds a Python interpreter through libpython); it does not talk to a separate
tool. What it needs from the host, a Python 3 with numpy, is documented in the
README ("What a host needs").
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import re
import sys
import tempfile
import time
import uuid
import warnings
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import ftcf_fmu
from ftcf_fmu import plants
from ftcf_fmu.compiled.cache import build_law_library, build_plant_library
from ftcf_fmu.errors import ConditionWarning, FtcfError
from ftcf_fmu.fmu.archive import link_libpython_into, rewrite_fmu
from ftcf_fmu.fmu.names import _camel
from ftcf_fmu.fmu.specs import (
    CONTROLLER_SCENARIOS,
    PLANT_SCENARIOS,
    FmuSpec,
    equation_plant_model_identifier,
    equation_plant_spec,
    fmu_specs,
    reference_spec,
)
from ftcf_fmu.paths import PACKAGE_DIR, PLANTS_DIR, SCENARIO_DIR, fmu_dir

__all__ = [
    "CONTROLLER_SCENARIOS",
    "PLANT_SCENARIOS",
    "SCENARIO_DIR",
    "FmuSpec",
    "equation_plant_model_identifier",
    "reference_spec",
    "build_all",
    "build_fmu",
    "installed_pythonfmu",
    "ensure_fmus",
    "fmu_specs",
    "link_libpython_into",
    "postprocess",
]

_GUID_NAMESPACE = uuid.UUID("6f0f3c8e-4a8c-4d0e-9a55-5f1b8c1a2d01")


def ensure_plant_fmus(sc, directory: Path | None = None, *, log=None) -> Path | None:
    """For a scenario whose plant is from equations: its plant FMU (pythonfmu), native
    twin and FMI 3.0 version in ``directory`` (default :func:`fmu_dir`), built unless a
    build of the same equations from the same sources is there (a stamp per plant; a
    lock keeps two processes apart). Returns the pythonfmu FMU's path (None for other
    plants)."""
    if getattr(sc, "plant_class", None) is None:
        return None
    from ftcf_fmu.fmu.native.build import (  # deferred: 6 ms at start-up
        build_native,
        build_native3,
        native_unavailable,
    )

    d = Path(directory) if directory else fmu_dir()
    mid = equation_plant_model_identifier(sc.plant_class)
    path = d / f"{mid}.fmu"

    def build():
        if log is not None:
            log(f"building the FMUs of the plant from equations of scenario {sc.name!r} into {d}")
        built = build_fmu(equation_plant_spec(sc), d)
        if native_unavailable() is None:
            build_native3(build_native(built, plant_class=sc.plant_class))

    _once(
        d,
        d / f".{mid}.sha256",
        _spec_digest(equation_plant_spec(sc), _common_hash()),
        build,
        also=path,
    )
    return path


# --------------------------------------------------------------------------- build
def build_fmu(spec: FmuSpec, out_dir: Path) -> Path:
    """Build one FMU into ``out_dir`` and post-process it; returns the .fmu path.

    The FMU's resources hold its script and a private copy of the packages it needs
    (:mod:`ftcf_fmu.fmu.pythonfmu.private`), nothing under a public package name.
    """
    from ftcf_fmu.fmu.pythonfmu.private import private_name, vendor  # deferred: 1 ms at start-up

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    private = private_name(spec.model_identifier, spec.packages)
    with (
        tempfile.TemporaryDirectory(prefix="ftcf_build_") as tmp,
        installed_pythonfmu() as builder,
    ):
        script = Path(tmp) / f"{spec.module}.py"
        script.write_text(spec.script(private))
        copy = vendor(Path(tmp), private, spec.packages)
        _add_compiled(spec, copy / "native")
        sys.path.insert(0, tmp)

        def this_build(m: str) -> bool:
            return m == spec.module or m == private or m.startswith(private + ".")

        # (the same FMU run in this process: its modules are set aside, put back after)
        saved = {m: sys.modules.pop(m) for m in [m for m in sys.modules if this_build(m)]}
        try:
            importlib.invalidate_caches()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConditionWarning)
                path = builder.build_FMU(
                    script,
                    dest=out_dir,
                    project_files=[copy],
                    needsExecutionTool="false",
                    canGetAndSetFMUstate="true",
                    canSerializeFMUstate="true",
                )
                module = importlib.import_module(spec.module)
                slave = getattr(module, spec.model_identifier)(instance_name="build")
        finally:
            sys.path.remove(tmp)
            for name in [m for m in sys.modules if this_build(m)]:
                del sys.modules[name]
            sys.modules.update(saved)
    _check_binary(Path(path))
    postprocess(Path(path), slave, spec.default_experiment)
    return Path(path)


def _pythonfmu_home() -> Path:
    """The installed pythonfmu package's folder (the one with ``resources/binaries``)."""
    import importlib.metadata  # deferred: 22 ms at start-up

    try:
        home = Path(importlib.metadata.distribution("pythonfmu").locate_file("pythonfmu"))
    except importlib.metadata.PackageNotFoundError:
        raise FtcfError(
            "pythonfmu is not installed; the pythonfmu FMUs need it (pip install pythonfmu)"
        ) from None
    if not (home / "resources" / "binaries").is_dir():
        raise FtcfError(
            f"pythonfmu at {home} has no resources/binaries folder: a damaged install "
            "(pip install --force-reinstall pythonfmu)"
        )
    return home


@contextlib.contextmanager
def installed_pythonfmu():
    """pythonfmu's ``FmuBuilder`` from the installed package, for the ``with`` block.

    A pythonfmu FMU instantiated in this process puts its ``resources`` folder first on
    ``sys.path``, and that folder holds a copy of pythonfmu's Python files without its
    binaries. ``import pythonfmu`` then finds that copy (or finds it already in
    ``sys.modules``), and its builder writes FMUs with no binary at all (measured: a
    test worker that had run a pythonfmu FMU in-process built the plant FMUs with no
    ``binaries/linux64``). Inside the block ``sys.modules`` holds the installed package;
    a copy that was there before is put back after it.
    """
    home = _pythonfmu_home()
    current = sys.modules.get("pythonfmu")
    here = getattr(current, "__file__", None)
    if current is not None and here and Path(here).resolve().parent == home.resolve():
        yield importlib.import_module("pythonfmu.builder").FmuBuilder
        return

    def ours(name: str) -> bool:
        return name == "pythonfmu" or name.startswith("pythonfmu.")

    saved = {k: sys.modules.pop(k) for k in [k for k in sys.modules if ours(k)]}
    sys.path.insert(0, str(home.parent))
    try:
        importlib.invalidate_caches()
        yield importlib.import_module("pythonfmu.builder").FmuBuilder
    finally:
        sys.path.remove(str(home.parent))
        if saved:  # the copy the FMUs of this process run on
            for k in [k for k in sys.modules if ours(k)]:
                del sys.modules[k]
            sys.modules.update(saved)


def _check_binary(fmu: Path) -> None:
    """The FMU that pythonfmu wrote has this platform's binary (else its builder was not
    the installed one: :func:`installed_pythonfmu`)."""
    from fmpy import platform, sharedLibraryExtension  # deferred: fmpy, 47 ms at start-up

    home = _pythonfmu_home()
    if not (home / "resources" / "binaries" / platform).is_dir():
        return  # pythonfmu ships none for this platform: the FMU is for other hosts
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
    if not any(n.startswith(f"binaries/{platform}/") for n in names):
        fmu.unlink()
        raise FtcfError(
            f"pythonfmu wrote {fmu.name} with no binaries/{platform}/*{sharedLibraryExtension} "
            f"although the installed pythonfmu ({home}) has one: its builder ran from a copy "
            "inside an FMU"
        )


def _add_compiled(spec: FmuSpec, dest: Path) -> None:
    """The law's or the plant's compiled C for the slave (``ftcf_fmu.compiled.cache``),
    where CasADi and a C compiler are there; the slave falls back to numpy without it."""
    from ftcf_fmu.fmu.native.build import native_unavailable  # deferred: 6 ms at start-up

    if not spec.compiled or native_unavailable() is not None:
        return

    dest.mkdir(parents=True, exist_ok=True)
    if spec.compiled[0] == "law":  # the law on the state, and on the output (order n, §9)
        n, g = spec.compiled[1], spec.compiled[2]
        libs = {build_law_library(n, g, dest), build_law_library(n, g, dest, order=n)}
    else:
        libs = {build_plant_library(spec.compiled[1], dest)}
    for f in dest.iterdir():  # ship the libraries only (their C is in the native FMU)
        if f not in libs:
            f.unlink()


def build_all(
    out_dir="build/fmus",
    orders=(2, 3),
    *,
    link_libpython: bool = False,
    native: bool = True,
    platforms=None,
    log=print,
    specs=None,
) -> list[Path]:
    """Build every FMU of the project into ``out_dir`` (``specs``: only these of
    :func:`fmu_specs`).

    With ``link_libpython`` the Linux binaries also load this Python's libpython
    themselves (:func:`link_libpython_into`), for hosts that are not Python processes.
    With ``native`` (the default) each controller, plant and reference FMU also gets
    its native twin (:mod:`ftcf_fmu.fmu.native.build`: FMI 2.0 co-simulation and Model
    Exchange in one FMU) and that twin's FMI 3.0 version ``fmi3/<id>NativeFmi3.fmu``; where
    CasADi or a C compiler is missing, one line says why they were skipped. The native
    FMUs carry a binary for each of ``platforms`` (names of
    :data:`~ftcf_fmu.fmu.native.build.PLATFORMS`; default all) that a compiler here can
    build, this machine's always; one line names the Debian package of each one
    skipped. A build with the default options leaves each FMU's stamp (its sources'
    digest, :func:`ensure_fmus`); any other build removes the stamps of what it built.
    """
    from ftcf_fmu.fmu.native.build import (  # deferred: 6 ms at start-up
        build_native,
        build_native3,
        buildable_platforms,
        native_unavailable,
    )

    out_dir = Path(out_dir)
    specs = fmu_specs(orders) if specs is None else list(specs)
    stamped = not link_libpython and native and platforms is None
    common = _common_hash() if stamped else ""
    paths = []
    why = native_unavailable() if native else "--no-native"
    plats = buildable_platforms(platforms, log=log) if native and not why else None
    for spec in specs:
        _stamp(out_dir, spec).unlink(missing_ok=True)  # stale while it is rebuilt
        p = build_fmu(spec, out_dir)
        if link_libpython:
            link_libpython_into(p)
        log(f"built {p}" + (" (linked to libpython)" if link_libpython else ""))
        paths.append(p)
        if plats is not None and not p.stem.startswith(("FtcfPid", "FtcfAdrc")):
            # (the baselines run simple-pid and pyadrc: Python only)
            q = build_native(p, platforms=plats)
            log(f"built {q} (native)")
            q3 = build_native3(q, platforms=plats)  # the FMI 3.0 twin of the same sources
            log(f"built {q3} (native, FMI 3.0)")
            paths += [q, q3]
            if p.stem.startswith("FtcfController"):  # and of the law on y (docs/law.md §9.5)
                qo = build_native(p, platforms=plats, output=True)
                qo3 = build_native3(qo, platforms=plats)
                log(f"built {qo} (native, the law on the output)")
                log(f"built {qo3} (native, FMI 3.0, the law on the output)")
                paths += [qo, qo3]
        if stamped:
            _stamp(out_dir, spec).parent.mkdir(parents=True, exist_ok=True)
            _stamp(out_dir, spec).write_text(_spec_digest(spec, common) + "\n")
    if native and why:
        log(f"skipped the native FMUs: {why}")
    return paths


def _stamp(folder: Path, spec: FmuSpec) -> Path:
    """The stamp file of one FMU (and its native twins) in ``folder``."""
    return Path(folder) / ".stamps" / f"{spec.model_identifier}.sha256"


def _spec_digest(spec: FmuSpec, common: str) -> str:
    """What one FMU is built from: the project's code and tools (``common``) and the
    FMU's own values (its spec: order, start values, default experiment)."""
    return hashlib.sha256((common + repr(spec)).encode()).hexdigest()


def stale_specs(folder: Path, orders=(2, 3)) -> list[FmuSpec]:
    """The FMUs of :func:`fmu_specs` for ``orders`` in ``folder`` that were never built
    there or were built from other sources (their stamp is missing or differs). A file
    damaged or removed by hand under a current stamp is not rebuilt here: the engines'
    check names it and the command that rebuilds it."""
    common = _common_hash()
    return [spec for spec in fmu_specs(orders) if _stale(folder, spec, common)]


def _stale(folder: Path, spec: FmuSpec, common: str) -> bool:
    """Whether ``spec``'s stamp in ``folder`` is missing or not its digest of today."""
    stamp = _stamp(folder, spec)
    return not (stamp.is_file() and stamp.read_text().strip() == _spec_digest(spec, common))


def stamp_as_current(folder: Path, orders=(2, 3)) -> None:
    """Stamp the FMUs of ``orders`` in ``folder`` as built from today's sources (a folder
    filled by copying FMUs: tests, a cache restored by hand)."""
    common = _common_hash()
    for spec in fmu_specs(orders):
        stamp = _stamp(folder, spec)
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(_spec_digest(spec, common) + "\n")


# ----------------------------------------------------------------- post-processing
def _fmt(v: float) -> str:
    return f"{float(v):.16g}"


def postprocess(fmu: Path, slave, default_experiment) -> None:
    """Rewrite ``modelDescription.xml`` inside ``fmu`` (see the module docstring)."""
    with zipfile.ZipFile(fmu) as zf:
        entries = [(i, zf.read(i.filename)) for i in zf.infolist()]
    md = next(data for info, data in entries if info.filename == "modelDescription.xml")
    root = ET.fromstring(md)

    root.attrib.pop("generationDateAndTime", None)
    root.set("version", ftcf_fmu.__version__)
    root.set("description", slave.description)
    cs = root.find("CoSimulation")
    cs.set("needsExecutionTool", "false")
    cs.set("canGetAndSetFMUstate", "true")
    cs.set("canSerializeFMUstate", "true")

    # Units, min and max on the variables; every variable has a description.
    variables = root.find("ModelVariables")
    svs = list(variables)
    index = {sv.get("name"): i + 1 for i, sv in enumerate(svs)}
    units = set()
    for sv in svs:
        name = sv.get("name")
        if not sv.get("description"):
            raise FtcfError(f"{fmu.name}: variable {name} has no description")
        meta = slave.meta.get(name, {})
        typ = sv[0]
        if "unit" in meta and typ.tag == "Real":
            typ.set("unit", meta["unit"])
            units.add(meta["unit"])
        for key in ("min", "max"):
            if key in meta:
                typ.set(key, str(int(meta[key])) if typ.tag == "Integer" else _fmt(meta[key]))

    for tag in ("UnitDefinitions", "DefaultExperiment"):
        old = root.find(tag)
        if old is not None:
            root.remove(old)
    children = list(root)
    if units:
        ud = ET.Element("UnitDefinitions")
        for u in sorted(units):
            ET.SubElement(ud, "Unit", {"name": u})
        root.insert(children.index(cs) + 1, ud)
    t0, t1, h = default_experiment
    de = ET.Element(
        "DefaultExperiment", {"startTime": _fmt(t0), "stopTime": _fmt(t1), "stepSize": _fmt(h)}
    )
    root.insert(list(root).index(variables), de)

    # ModelStructure: Outputs with their direct dependencies, and InitialUnknowns.
    old = root.find("ModelStructure")
    root.remove(old)
    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    inits = ET.SubElement(ms, "InitialUnknowns")
    for sv in svs:
        if sv.get("causality") != "output":
            continue
        deps = " ".join(str(index[d]) for d in slave.output_deps[sv.get("name")])
        ET.SubElement(outs, "Unknown", {"index": str(index[sv.get("name")]), "dependencies": deps})
        ET.SubElement(inits, "Unknown", {"index": str(index[sv.get("name")])})

    # A GUID that is a function of the description, then the final text.
    root.set("guid", "{00000000-0000-0000-0000-000000000000}")
    ET.indent(root, space="  ")
    body = ET.tostring(root, encoding="unicode")
    guid = uuid.uuid5(_GUID_NAMESPACE, hashlib.sha256(body.encode()).hexdigest())
    body = re.sub(r'guid="\{0{8}-0{4}-0{4}-0{4}-0{12}\}"', f'guid="{{{guid}}}"', body, count=1)
    text = '<?xml version="1.0" encoding="UTF-8"?>\n' + body + "\n"

    rewrite_fmu(fmu, entries, {"modelDescription.xml": text.encode("utf-8")})


# ------------------------------------------------------------ the build cache
def _common_hash() -> str:
    """A digest of what every FMU is built from: the ``ftcf_fmu`` and ``plants``
    packages, the C, the tools' versions and the platforms buildable here (not the
    scenario files: an FMU's values from a scenario are in its spec)."""
    h = hashlib.sha256()
    files = sorted(set(PACKAGE_DIR.rglob("*.py")) | set(PLANTS_DIR.rglob("*.py")))
    files += sorted((PACKAGE_DIR / "fmu" / "native" / "c").glob("*.[ch]"))
    for f in files:
        if "__pycache__" in f.parts:
            continue
        h.update(f.name.encode())
        h.update(f.read_bytes())
    from importlib.metadata import PackageNotFoundError, version  # deferred: 22 ms at start-up

    # the versions from the installed distributions' metadata, not by importing them:
    # pyadrc imports scipy.signal (0.8 s to seconds), CasADi its libraries, in every
    # command that checks the stamps
    for dist in ("pythonfmu", "casadi", "pyadrc", "simple-pid"):
        try:
            h.update(f"{dist} {version(dist)}".encode())
        except PackageNotFoundError:
            h.update(f"no {dist}".encode())
    from ftcf_fmu.fmu.native.build import buildable_platforms  # deferred: 6 ms at start-up

    h.update(repr(buildable_platforms()).encode())  # a cross compiler installed since
    return h.hexdigest()


def scenario_fmu_ids(scenarios) -> set[str]:
    """The model identifiers of the pythonfmu FMUs (each built with its native twins) that
    the closed loops of ``scenarios`` run: the controller, the reference and a built-in
    plant (a plant from equations or an FMU of the user's has FMUs of its own)."""
    ids = {"FtcfReference"}
    for sc in scenarios:
        ids.add(f"FtcfController{sc.n}")
        if sc.plant_model in plants.PLANTS:
            ids.add(f"FtcfPlant{_camel(sc.plant_model)}")
    return ids


def ensure_fmus(
    orders=(2, 3), *, directory: Path | None = None, log=None, only: set[str] | None = None
) -> Path:
    """Build into ``directory`` (default :func:`~ftcf_fmu.paths.fmu_dir`) the FMUs of
    ``orders`` (2 and 3 always) that are missing or were built from other sources: each
    FMU has a stamp (``.stamps/<id>.sha256``) of the project's code and tools and of its
    own values (:func:`stale_specs`), so FMUs of every order live side by side and
    editing a scenario rebuilds none. ``only``: of those, only the FMUs of these model
    identifiers (:func:`scenario_fmu_ids`; a first ``ftcf run`` builds 3 FMUs, not 8).
    ``log`` hears one line when a build starts and one per FMU built.

    Safe to call from several processes at once: each FMU (with its native twins) is
    built under a lock of its own (``.stamps/<id>.lock``), and a process that finds one
    held goes on to the next and waits for it at the end, so two processes share a
    build (measured: two processes on an empty folder built 14 and 10 of the 24 FMUs)."""
    d = Path(directory) if directory else fmu_dir()
    orders = sorted({2, 3, *orders})
    todo = [s for s in stale_specs(d, orders) if only is None or s.model_identifier in only]
    if not todo:
        return d
    try:
        (d / ".stamps").mkdir(parents=True, exist_ok=True)
        open(d / ".stamps" / f"{todo[0].model_identifier}.lock", "a").close()  # writable?
    except OSError as exc:
        raise FtcfError(
            f"cannot write the FMU folder {d} ({exc.strerror}): set FTCF_FMU_DIR "
            "to a folder you can write (ftcf build: --out DIR)"
        ) from None
    said: set[str] = set()
    built = [0]
    began = time.monotonic()

    def once(line: str) -> None:  # a line the build of each FMU would say again
        built[0] += line.startswith("built ")
        if log is not None and line not in said:
            said.add(line)
            log(line)

    def announce() -> None:  # only when this process builds
        once(
            f"building the FMUs of {len(todo)} model(s), each with its native twins, into "
            f"{d} (their sources changed or they are missing; once)"
        )

    common = _common_hash()
    held = [s for s in todo if not _build_one(d, s, orders, common, once, announce, wait=False)]
    for spec in held:  # built by another process meanwhile, or left to this one
        _build_one(d, spec, orders, common, once, announce, wait=True)
    if built[0] and log is not None:
        log(f"built {built[0]} FMU file(s) in {time.monotonic() - began:.1f} s")
    return d


def _build_one(d: Path, spec: FmuSpec, orders, common: str, log, announce, *, wait: bool) -> bool:
    """Build ``spec`` into ``d`` under its lock unless it is current by then (``common``:
    the sources' hash of :func:`stale_specs`, computed once); False (nothing done) when
    another process holds the lock and ``wait`` is false."""
    import fcntl  # deferred: POSIX only

    with open(d / ".stamps" / f"{spec.model_identifier}.lock", "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            return False
        if _stale(d, spec, common):  # another process may have built it meanwhile
            announce()
            build_all(d, orders, log=log, specs=[spec])
    return True


def _once(folder: Path, stamp: Path, digest: str, build, *, also: Path | None = None) -> None:
    """``build()`` unless ``stamp`` holds ``digest`` (and ``also`` exists), then write the
    stamp; under a lock file in ``folder``, so two processes never build it at once and
    the second finds the first one's build."""
    import fcntl  # deferred: POSIX only

    def done() -> bool:
        ok = stamp.exists() and stamp.read_text().strip() == digest
        return ok and (also is None or also.is_file())

    if done():
        return
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if done():
            return  # built by another process meanwhile
        build()
        stamp.write_text(digest + "\n")
