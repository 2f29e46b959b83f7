"""The generated C of the law and the plants as shared libraries, called through ctypes.

The same C that the native FMUs compile (:mod:`ftcf_fmu.compiled.codegen`), built into
libraries of their own: for checking it against :meth:`ftcf_fmu.core.law.Law.rhs`
directly (no FMI in between), and for the in-process single runs (the sampled engine,
``ftcf tune``, ``ftcf compare``) and the pythonfmu FMUs, which call it where it is
available. The numpy law stays the reference (and the batch path): :func:`fast_law`
and :func:`fast_plant` return None where CasADi or a C compiler is missing, or with
``FTCF_NO_COMPILED=1`` set, and the callers use numpy then.

The libraries are built on first use into a cache folder (``FTCF_COMPILED_DIR``, by
default ``build/compiled`` next to ``build/fmus``), named by a digest of the sources
they come from, so a changed law is never run from a stale library.
"""

from __future__ import annotations

import ctypes
import importlib.util
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

import ftcf_fmu
from ftcf_fmu import plants
from ftcf_fmu.core.law import (
    Law,
    law_size,
    output_size,
    output_vector,
    split_outputs,
    value_layout,
)
from ftcf_fmu.core.params import PER_FILTER, PER_STEP, ControllerParams
from ftcf_fmu.errors import FtcfError

__all__ = [
    "BoundLaw",
    "BoundPlant",
    "CompiledLaw",
    "CompiledPlant",
    "build_law_library",
    "build_plant_library",
    "fast_law",
    "fast_law_from",
    "fast_plant",
    "fast_plant_from",
    "law_values",
]

_PD = ctypes.POINTER(ctypes.c_double)


def law_values(params: ControllerParams) -> np.ndarray:
    """The flat parameter vector of the generated functions for ``params``
    (:func:`ftcf_fmu.core.law.value_layout` order; switches as 1.0/0.0)."""
    switches = {
        "width": params.fuzzy.width,
        "observers": float(params.observers),
        "compensation": float(params.compensation),
        "observer_init_state": float(params.observer_init == "state"),
        "filter_init_vartheta": float(params.filter_init == "vartheta"),
    }
    order = None
    if params.measurement == "output":  # docs/law.md §9: the differentiator's values
        d = params.differentiator
        order = d.order
        switches |= {"lipschitz": d.lipschitz, "bandwidth": d.bandwidth, "degree": d.degree}
    out = []
    for name, size in value_layout(params.n, params.g, order):
        v = switches[name] if name in switches else getattr(params, name)
        arr = np.atleast_1d(np.asarray(v, dtype=float))
        if name in PER_STEP or name in PER_FILTER or name == "centres":
            assert arr.size == size, (name, arr.size, size)
        out.extend(arr.tolist())
    return np.array(out)


def _compile_shared(src: Path | list[Path], lib: Path, *flags: str) -> Path:
    """Compile ``src`` (one C file or several) into the shared library ``lib`` (C99,
    -O2, with ``flags``); an :class:`FtcfError` with the compiler's message if it fails
    or there is none. ``-fno-semantic-interposition``: the generated helpers (``sq``,
    ``sign``, ...) are exported symbols, called through the PLT and never inlined without
    it; with it they are inlined, the same operations in the same order (the batch's
    results bit for bit, about 9 % faster, measured on ex2_case1)."""
    import subprocess  # deferred: 6 ms at start-up

    from ftcf_fmu.compiled.toolchain import _compiler  # deferred: 1 ms at start-up

    cc = _compiler()
    if cc is None:
        raise FtcfError("no C compiler (cc, gcc or clang) on PATH")
    srcs = [src] if isinstance(src, Path) else list(src)
    proc = subprocess.run(
        [cc, "-std=c99", "-O2", "-fno-semantic-interposition", *flags, "-fPIC", "-shared"]
        + [*map(str, srcs), "-o", str(lib)]
        + ["-lm"],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        names = ", ".join(s.name for s in srcs)
        raise FtcfError(f"compiling {names} failed:\n{proc.stderr.strip()}")
    return lib


#: A library's content digest -> the library loaded from it, for the life of the process.
#: A pythonfmu FMU's libraries sit in the folder its host extracted, which fmpy's
#: ``simulate_fmu`` deletes after every run while the FMU's private package stays imported
#: (docs/pythonfmu-faults.md, fault 9): every later run finds the same bytes in a new
#: folder, and loads them once, not once per run (a mapping per extraction otherwise).
#: Immutable once loaded; each user keeps its own work buffers.
_LIBRARIES: dict[str, ctypes.CDLL] = {}


def open_library(path: Path) -> ctypes.CDLL:
    """The shared library at ``path``, loaded once per content in this process (an
    :class:`OSError` if it cannot be read or loaded)."""
    import hashlib  # deferred: 6 ms at start-up

    key = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    lib = _LIBRARIES.get(key)
    if lib is None:
        lib = _LIBRARIES[key] = ctypes.CDLL(str(path))
    return lib


def law_prefix(n: int, g: int, order: int | None = None) -> str:
    """The generated law's name: ``ftcf_law_n{n}_g{g}``, with ``_r{order}`` for the law
    on the output (docs/law.md §9)."""
    return f"ftcf_law_n{n}_g{g}" + ("" if order is None else f"_r{order}")


def law_order(params: ControllerParams) -> int | None:
    """The differentiator's order of ``params`` (None: the law on the whole state)."""
    return params.differentiator.order if params.measurement == "output" else None


def build_law_library(
    n: int, g: int, out_dir: Path | None = None, order: int | None = None
) -> Path:
    """Generate the law's C for order ``n`` and ``g`` rules (and a differentiator of
    ``order``, docs/law.md §9) and compile it into ``out_dir/lib{prefix}.so`` (functions
    ``{prefix}_rhs``, ``{prefix}_init`` and the hold step's ``{prefix}_hold_rk4`` and
    ``{prefix}_hold_euler``, :func:`law_prefix`)."""
    from ftcf_fmu.compiled.codegen import (  # deferred: loads casadi (22 ms)
        controller_functions,
        generate_c,
        hold_functions,
    )

    out_dir = Path(out_dir or tempfile.mkdtemp(prefix="ftcf_law_"))
    out_dir.mkdir(parents=True, exist_ok=True)
    prefix = law_prefix(n, g, order)
    fs = controller_functions(n, g, prefix, order=order) + hold_functions(n, g, prefix, order=order)
    src = generate_c(fs, out_dir / f"{prefix}.c")
    return _compile_shared(src, out_dir / f"lib{prefix}.so", "-w")


class CompiledLaw:
    """The generated ``rhs`` and ``init`` of one library (:func:`build_law_library`)."""

    def __init__(self, library: Path, n: int, g: int, order: int | None = None) -> None:
        self.n, self.g = n, g
        self.size = law_size(n, g, order)
        self.n_out = output_size(n)
        self.prefix = prefix = law_prefix(n, g, order)
        self._lib = open_library(library)
        self._rhs = self._function(f"{prefix}_rhs")
        self._init = self._function(f"{prefix}_init")
        self._w = {}
        for name in ("rhs", "init", "hold_rk4", "hold_euler"):
            sz = [ctypes.c_longlong() for _ in range(4)]
            getattr(self._lib, f"{prefix}_{name}_work")(*[ctypes.byref(v) for v in sz])
            self._w[name] = np.empty(max(1, sz[3].value))

    def _function(self, name):
        f = getattr(self._lib, name)
        f.argtypes = [ctypes.POINTER(_PD), ctypes.POINTER(_PD), ctypes.c_void_p, _PD, ctypes.c_int]
        f.restype = ctypes.c_int
        return f

    @staticmethod
    def _ptr(a: np.ndarray):
        return a.ctypes.data_as(_PD)

    def rhs(self, s, x, xd: float, xd_dot: float, p) -> tuple[np.ndarray, np.ndarray]:
        """``(ds, out)``: out = u, kappa, phi, psi, vartheta, pi, pi_dot, A_hat, h_hat."""
        s = np.ascontiguousarray(s, dtype=float)
        x = np.ascontiguousarray(x, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        xd_a, xdd_a = np.array([xd], dtype=float), np.array([xd_dot], dtype=float)
        ds, out = np.empty(self.size), np.empty(self.n_out)
        args = (_PD * 5)(*(self._ptr(a) for a in (s, x, xd_a, xdd_a, p)))
        res = (_PD * 2)(self._ptr(ds), self._ptr(out))
        self._rhs(args, res, None, self._ptr(self._w["rhs"]), 0)
        return ds, out

    def init(self, x, xd: float, xd_dot: float, p) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        xd_a, xdd_a = np.array([xd], dtype=float), np.array([xd_dot], dtype=float)
        s0 = np.empty(self.size)
        args = (_PD * 4)(*(self._ptr(a) for a in (x, xd_a, xdd_a, p)))
        res = (_PD * 1)(self._ptr(s0))
        self._init(args, res, None, self._ptr(self._w["init"]), 0)
        return s0


def reference_outputs(law: Law, s, x, xd, xd_dot) -> np.ndarray:
    """``Law.rhs``'s outputs in the generated function's order (for comparisons)."""
    u, _, sig = law.rhs(s, x, xd, xd_dot)
    return np.array(output_vector(u, sig), dtype=float)


# ----------------------------------------------------------------- bound objects
class BoundLaw:
    """The compiled law with its parameters bound: ``Law``'s ``rhs`` and
    ``initial_state`` for one state (no batch axes), for :func:`hold_step` and the
    sampled engine. Owns its argument buffers, so a call copies the inputs in, runs
    the C and copies the results out (about 3 us against 60 us for numpy's law)."""

    def __init__(self, compiled: CompiledLaw, params: ControllerParams) -> None:
        self._c = compiled
        self.params = params
        self.n, self.g, self.size = compiled.n, compiled.g, compiled.size
        n = self.n
        base = law_size(n, self.g)  # the differentiator's states follow (as Law.s_w)
        self.s_w = slice(base, self.size) if self.size > base else None
        self._p = law_values(params)
        self._s, self._x = np.empty(self.size), np.empty(n)
        self._xd, self._xdd = np.empty(1), np.empty(1)
        self._ds, self._s0 = np.empty(self.size), np.empty(self.size)
        self._out = np.empty(compiled.n_out)
        ptr = CompiledLaw._ptr
        self._rhs_args = (_PD * 5)(
            *(ptr(a) for a in (self._s, self._x, self._xd, self._xdd, self._p))
        )
        self._rhs_res = (_PD * 2)(ptr(self._ds), ptr(self._out))
        self._init_args = (_PD * 4)(*(ptr(a) for a in (self._x, self._xd, self._xdd, self._p)))
        self._init_res = (_PD * 1)(ptr(self._s0))
        self._w_rhs = ptr(compiled._w["rhs"])
        self._w_init = ptr(compiled._w["init"])

    def rhs(self, s, x, xd, xd_dot):
        self._s[:] = s
        self._x[:] = x
        self._xd[0], self._xdd[0] = xd, xd_dot
        self._c._rhs(self._rhs_args, self._rhs_res, None, self._w_rhs, 0)
        u, sig = split_outputs(self._out.copy(), self.n)
        return u, self._ds.copy(), sig

    def rhs_flat(self, s, x, xd, xd_dot) -> tuple[np.ndarray, np.ndarray]:
        """``(out, ds)``: the outputs in the controller FMU's order (u, kappa, phi, psi,
        vartheta, pi, pi_dot, A_hat, h_hat) and the derivative."""
        self._s[:] = s
        self._x[:] = x
        self._xd[0], self._xdd[0] = xd, xd_dot
        self._c._rhs(self._rhs_args, self._rhs_res, None, self._w_rhs, 0)
        return self._out.copy(), self._ds.copy()

    def initial_state(self, x0, xd0, xd_dot0) -> np.ndarray:
        self._x[:] = x0
        self._xd[0], self._xdd[0] = xd0, xd_dot0
        self._c._init(self._init_args, self._init_res, None, self._w_init, 0)
        return self._s0.copy()


class CompiledPlant:
    """The generated ``rhs`` and one-RK4-step ``step`` of a plant's library."""

    def __init__(self, library: Path, cls, prefix: str) -> None:
        self.cls = cls
        self._lib = open_library(library)
        self._w = {}
        for name in ("rhs", "step"):
            f = self._lib[f"{prefix}_{name}"]
            f.argtypes = [
                ctypes.POINTER(_PD),
                ctypes.POINTER(_PD),
                ctypes.c_void_p,
                _PD,
                ctypes.c_int,
            ]
            setattr(self, f"_{name}", f)
            sz = [ctypes.c_longlong() for _ in range(4)]
            self._lib[f"{prefix}_{name}_work"](*[ctypes.byref(v) for v in sz])
            self._w[name] = np.empty(max(1, sz[3].value))


class BoundPlant:
    """A plant's compiled RK4 step with its parameters and disturbance bound:
    :meth:`plants.base.Plant.hold_step` (``substeps`` equal steps, ``u`` and ``d_ext``
    held), with its own argument buffers."""

    def __init__(self, compiled: CompiledPlant, plant) -> None:
        self._c = compiled
        self.plant = plant
        n = plant.n
        self._p = np.array(plant.values(), dtype=float)
        self._t, self._u, self._h = np.empty(1), np.empty(1), np.empty(1)
        self._x, self._d, self._x1 = np.empty(n), np.empty(n), np.empty(n)
        ptr = CompiledLaw._ptr
        self._args = (_PD * 6)(
            *(ptr(a) for a in (self._t, self._x, self._u, self._h, self._d, self._p))
        )
        self._res = (_PD * 1)(ptr(self._x1))
        self._w = ptr(compiled._w["step"])
        self._rhs_args = (_PD * 5)(*(ptr(a) for a in (self._t, self._x, self._u, self._d, self._p)))
        self._w_rhs = ptr(compiled._w["rhs"])
        self._zero = np.zeros(n)

    def rhs(self, t, x, u, d_ext=None) -> np.ndarray:
        """:meth:`plants.base.Plant.rhs` for one state (the monolithic engine's ODE)."""
        self._t[0], self._u[0] = t, u
        self._x[:] = x
        self._d[:] = self._zero if d_ext is None else d_ext
        self._c._rhs(self._rhs_args, self._res, None, self._w_rhs, 0)
        return self._x1.copy()

    def hold_step(self, t: float, x, u, h: float, substeps: int = 1, d_ext=0.0) -> np.ndarray:
        self._d[:] = d_ext
        self._x[:] = x
        dt = h / substeps
        self._u[0], self._h[0] = u, dt
        for i in range(substeps):
            self._t[0] = t + i * dt
            self._c._step(self._args, self._res, None, self._w, 0)
            self._x[:] = self._x1
        return self._x1.copy()


# --------------------------------------------------------------------- the cache
_CACHE: dict[str, object] = {}


def compiled_disabled() -> bool:
    """``FTCF_NO_COMPILED=1``: every caller runs numpy (the FMUs' slaves too)."""
    return os.environ.get("FTCF_NO_COMPILED") == "1"


def _cache_dir() -> Path:
    d = os.environ.get("FTCF_COMPILED_DIR")
    if d:
        return Path(d)
    from ftcf_fmu.paths import fmu_dir  # deferred: 8 ms at start-up

    return fmu_dir().parent / "compiled"


#: ``_digest``'s files' (path, mtime, size) -> its digest: reading and hashing some 60
#: files took 1.84 ms a call (0.60 ms with this memo, measured), and a tuning run calls it
#: for every candidate (102 calls in a small ``ftcf fair-tune``); a file's stat is enough
#: to see that it changed while the process runs.
_DIGESTS: dict = {}


def _digest() -> str:
    """Of what the generated C comes from: the core, the plants, the code generator and
    CasADi's version (computed again when one of the files changes)."""
    import hashlib  # deferred: 6 ms at start-up

    pkg = Path(ftcf_fmu.__file__).parent
    files = sorted((pkg / "core").glob("*.py")) + sorted(Path(plants.__file__).parent.glob("*.py"))
    # the code generator, how the libraries are built (this file, the engines' loops and
    # steppers) and the C they are built from (the FMUs' C too: a rebuild of the
    # libraries costs seconds, a stale one a wrong result)
    files += [pkg / "compiled" / n for n in ("codegen.py", "cache.py")]
    engines = pkg / "engines"
    files += [engines / n for n in ("loops.py", "kernel.py", "me_driver.py", "me_stepper.py")]
    files += sorted((engines / "c").glob("*.[ch]"))
    files += sorted((pkg / "fmu" / "native" / "c").glob("*.[ch]"))
    stamp = tuple((str(f), st.st_mtime_ns, st.st_size) for f in files for st in [f.stat()])
    if stamp in _DIGESTS:
        return _DIGESTS[stamp]
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode() + f.read_bytes())
    h.update(_casadi_version().encode())
    _DIGESTS.clear()  # one entry: the files as they are
    _DIGESTS[stamp] = digest = h.hexdigest()[:16]
    return digest


def _casadi_version() -> str:
    """From the distribution's metadata, without importing CasADi (30 ms of a run's
    start-up): the name of the ``casadi-<version>.dist-info`` folder beside the package,
    as pip installs it, else ``importlib.metadata`` (whose import alone is 30 ms where
    nothing imported it before, as in the oracle's process); "" without CasADi."""
    spec = importlib.util.find_spec("casadi")
    if spec is not None and spec.origin:
        found = sorted(Path(spec.origin).parent.parent.glob("casadi-*.dist-info"))
        if len(found) == 1:
            return found[0].name[len("casadi-") : -len(".dist-info")]
    from importlib.metadata import PackageNotFoundError, version  # deferred: 22 ms at start-up

    try:
        return version("casadi")
    except PackageNotFoundError:
        return ""


def _library(name: str, make) -> Path | None:
    """``make(folder)`` builds the library once per digest; None if it cannot.

    Several processes (Dask workers, parallel tests) may ask at once: each builds in a
    folder of its own and renames the library into place (atomic), so none loads a
    half-written file. Libraries of older digests of the same name are removed.
    """
    from ftcf_fmu.compiled.toolchain import native_unavailable  # deferred: 1 ms at start-up

    if compiled_disabled():
        return None
    key = f"{name}_{_digest()}"
    if key in _CACHE:
        return _CACHE[key]
    root = _cache_dir()
    d = root / key
    lib = d / f"lib{name}.so"
    if not lib.is_file():  # built here, once: CasADi and a compiler needed only then
        if native_unavailable() is not None:
            return None
        try:
            d.mkdir(parents=True, exist_ok=True)
            work = Path(tempfile.mkdtemp(prefix=".build_", dir=d))
            try:
                os.replace(make(work), lib)
            finally:
                shutil.rmtree(work, ignore_errors=True)
        except (OSError, FtcfError):
            _CACHE[key] = None
            return None
        for old in root.glob(f"{name}_*"):
            if old != d and len(old.name) == len(key):
                shutil.rmtree(old, ignore_errors=True)
    _CACHE[key] = lib
    return lib


def fast_law_from(folder: Path, params: ControllerParams) -> BoundLaw | None:
    """The compiled law for ``params`` from a library in ``folder`` (a pythonfmu FMU's
    ``native/``), or None if there is none for this order, number of rules and
    differentiator order."""
    n, g, order = params.n, params.g, law_order(params)
    lib = Path(folder) / f"lib{law_prefix(n, g, order)}.so"
    return BoundLaw(CompiledLaw(lib, n, g, order), params) if lib.is_file() else None


def fast_plant_from(folder: Path, plant) -> BoundPlant | None:
    """The compiled RK4 step of ``plant`` from a library in ``folder``, or None."""
    lib = Path(folder) / f"libftcf_plant_{plant.key}.so"
    prefix = f"ftcf_plant_{plant.key}"
    return BoundPlant(CompiledPlant(lib, type(plant), prefix), plant) if lib.is_file() else None


def fast_law(params: ControllerParams) -> BoundLaw | None:
    """The compiled law for ``params`` (built on first use), or None (use numpy)."""
    n, g, order = params.n, params.g, law_order(params)
    prefix = law_prefix(n, g, order)
    lib = _library(prefix, lambda d: build_law_library(n, g, d, order))
    if lib is None:
        return None
    key = ("law", str(lib))
    if key not in _CACHE:
        _CACHE[key] = CompiledLaw(lib, n, g, order)
    return BoundLaw(_CACHE[key], params)


def build_plant_library(key, out_dir: Path) -> Path:
    """Generate and compile the ``rhs`` and one-step functions of the plant ``key`` (a
    built-in plant's key, or a plant class: one from equations)."""
    from ftcf_fmu.compiled.codegen import (  # deferred: loads casadi (22 ms)
        generate_c,
        plant_functions,
    )

    prefix = f"ftcf_plant_{key if isinstance(key, str) else key.key}"
    src = generate_c(plant_functions(key, prefix, with_step=True), Path(out_dir) / f"{prefix}.c")
    return _compile_shared(src, Path(out_dir) / f"lib{prefix}.so", "-w")


def fast_plant(plant) -> BoundPlant | None:
    """The compiled RK4 step of ``plant`` (built on first use), or None (use numpy)."""
    key = plant.key
    lib = _library(f"ftcf_plant_{key}", lambda d: build_plant_library(type(plant), d))
    if lib is None:
        return None
    ck = ("plant", str(lib))
    if ck not in _CACHE:
        _CACHE[ck] = CompiledPlant(lib, type(plant), f"ftcf_plant_{key}")
    return BoundPlant(_CACHE[ck], plant)


def _loaded(name: str, make, cls):
    """``cls(library)`` for the library ``name`` (built by ``make`` once per digest, loaded
    once per process), or None where it cannot be built."""
    lib = _library(name, make)
    if lib is None:
        return None
    key = ("loaded", str(lib))
    if key not in _CACHE:
        _CACHE[key] = cls(lib)
    return _CACHE[key]
