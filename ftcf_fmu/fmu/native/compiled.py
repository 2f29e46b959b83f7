"""The generated C of the law and the plants as shared libraries, called through ctypes.

The same C that the native FMUs compile (:mod:`ftcf_fmu.fmu.native.codegen`), built into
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
import tempfile
from pathlib import Path

import numpy as np

from ftcf_fmu.core.law import Law, Signals, law_size, output_vector, value_layout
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
    "sampled_loop",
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
    or there is none."""
    import subprocess

    from ftcf_fmu.fmu.native.toolchain import _compiler

    cc = _compiler()
    if cc is None:
        raise FtcfError("no C compiler (cc, gcc or clang) on PATH")
    srcs = [src] if isinstance(src, Path) else list(src)
    proc = subprocess.run(
        [cc, "-std=c99", "-O2", *flags, "-fPIC", "-shared", *map(str, srcs), "-o", str(lib)]
        + ["-lm"],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        names = ", ".join(s.name for s in srcs)
        raise FtcfError(f"compiling {names} failed:\n{proc.stderr.strip()}")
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
    ``{prefix}_rhs`` and ``{prefix}_init``, :func:`law_prefix`)."""
    from ftcf_fmu.fmu.native.codegen import controller_functions, generate_c

    out_dir = Path(out_dir or tempfile.mkdtemp(prefix="ftcf_law_"))
    out_dir.mkdir(parents=True, exist_ok=True)
    prefix = law_prefix(n, g, order)
    src = generate_c(controller_functions(n, g, prefix, order=order), out_dir / f"{prefix}.c")
    return _compile_shared(src, out_dir / f"lib{prefix}.so", "-w")


class CompiledLaw:
    """The generated ``rhs`` and ``init`` of one library (:func:`build_law_library`)."""

    def __init__(self, library: Path, n: int, g: int, order: int | None = None) -> None:
        self.n, self.g = n, g
        self.size = law_size(n, g, order)
        self.n_out = 1 + 3 * n + 3 * (n - 1) + 2 * n
        prefix = law_prefix(n, g, order)
        self._lib = ctypes.CDLL(str(library))
        self._rhs = self._function(f"{prefix}_rhs")
        self._init = self._function(f"{prefix}_init")
        self._w = {}
        for name in ("rhs", "init"):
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
        n, k = self.n, self.n - 1
        base = law_size(n, self.g)  # the differentiator's states follow (as Law.s_w)
        self.s_w = slice(base, self.size) if self.size > base else None
        edges = np.cumsum([0, 1, n, n, n, k, k, k, n, n]).tolist()
        self._slices = [slice(a, b) for a, b in zip(edges[1:-1], edges[2:], strict=True)]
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
        out = self._out.copy()
        return out[0], self._ds.copy(), Signals(*[out[sl] for sl in self._slices])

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
        self._lib = ctypes.CDLL(str(library))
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
    import os

    return os.environ.get("FTCF_NO_COMPILED") == "1"


def _cache_dir() -> Path:
    import os

    d = os.environ.get("FTCF_COMPILED_DIR")
    if d:
        return Path(d)
    from ftcf_fmu.fmu.paths import fmu_dir

    return fmu_dir().parent / "compiled"


def _digest() -> str:
    """Of what the generated C comes from: the core, the plants, the code generator and
    CasADi's version."""
    import hashlib

    import ftcf_fmu
    from ftcf_fmu import plants

    pkg = Path(ftcf_fmu.__file__).parent
    files = sorted((pkg / "core").glob("*.py")) + sorted(Path(plants.__file__).parent.glob("*.py"))
    # the code generator, how the libraries are built (compiled.py, the master's loop)
    # and the C they are built from (the FMUs' C too: a rebuild of the libraries costs
    # seconds, a stale one a wrong result)
    native = pkg / "fmu" / "native"
    files += [native / "codegen.py", native / "compiled.py", pkg / "engines" / "master_loop.py"]
    files += sorted((native / "c").glob("*.[ch]"))
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode() + f.read_bytes())
    from importlib.metadata import PackageNotFoundError, version

    try:  # from the distribution's metadata: importing CasADi costs a run's start-up 30 ms
        h.update(version("casadi").encode())
    except PackageNotFoundError:
        pass
    return h.hexdigest()[:16]


def _library(name: str, make) -> Path | None:
    """``make(folder)`` builds the library once per digest; None if it cannot.

    Several processes (Dask workers, parallel tests) may ask at once: each builds in a
    folder of its own and renames the library into place (atomic), so none loads a
    half-written file. Libraries of older digests of the same name are removed.
    """
    import os
    import shutil

    from ftcf_fmu.fmu.native.toolchain import native_unavailable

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
    from ftcf_fmu.fmu.native.codegen import generate_c, plant_functions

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


# ------------------------------------------------------------ the sampled loop
class _FmuPlant(ctypes.Structure):
    """``ftcf_fmu_plant`` of c/sampled_loop.c: a co-simulation plant FMU's functions."""

    _fields_ = [
        ("c", ctypes.c_void_p),
        ("set_real", ctypes.c_void_p),
        ("get_real", ctypes.c_void_p),
        ("do_step", ctypes.c_void_p),
        ("fmi3", ctypes.c_int),
        ("vr_u", ctypes.c_uint),
        ("vr_x", ctypes.POINTER(ctypes.c_uint)),
        ("call", ctypes.c_int),
        ("status", ctypes.c_int),
    ]


class _Functions(ctypes.Structure):
    _fields_ = [
        ("rhs", ctypes.c_void_p),
        ("init", ctypes.c_void_p),
        ("step", ctypes.c_void_p),
        ("w_rhs", _PD),
        ("w_init", _PD),
        ("w_step", _PD),
        ("law_p", _PD),
        ("plant_p", _PD),
        ("n", ctypes.c_int),
        ("size", ctypes.c_int),
        ("n_out", ctypes.c_int),
        ("prhs", ctypes.c_void_p),
        ("w_prhs", _PD),
        ("fmu", ctypes.POINTER(_FmuPlant)),
        ("ref", ctypes.c_void_p),
        ("ref_p", _PD),
    ]


class _Options(ctypes.Structure):
    _fields_ = [
        ("steps", ctypes.c_int),
        ("period", ctypes.c_int),
        ("rk4", ctypes.c_int),
        ("substeps", ctypes.c_int),
        ("clip", ctypes.c_int),
        ("limit", ctypes.c_int),
        ("u_max", ctypes.c_double),
        ("u_limit", ctypes.c_double),
    ]


#: The generated reference functions compiled into the loop's library, one per kind:
#: ``ftcf_loop_ref_<kind>`` (fmu/native/codegen.py, ``reference_functions``).
_LOOP_REF = "ftcf_loop_ref"
#: The largest work vector c/sampled_loop.c gives a reference function (FTCF_REF_W).
_LOOP_REF_W = 16


def _build_loop_library(out_dir: Path) -> Path:
    """c/sampled_loop.c with the generated reference of every kind (Reference.evaluate,
    the one description of the signal: no hand copy of it in the loop's C)."""
    from ftcf_fmu.fmu.native.codegen import generate_c, reference_functions

    ref = generate_c(reference_functions(_LOOP_REF), Path(out_dir) / f"{_LOOP_REF}.c")
    src = Path(__file__).parent / "c" / "sampled_loop.c"
    lib = Path(out_dir) / "libftcf_sampled_loop.so"
    return _compile_shared([src, ref], lib, "-ffp-contract=off")


class SampledLoop:
    """The sampled engine's loop in C (``c/sampled_loop.c``) over a :class:`BoundLaw`
    and a :class:`BoundPlant`: one call for the whole run."""

    def __init__(self, library: Path) -> None:
        self._lib = ctypes.CDLL(str(library))
        self._run = self._lib.ftcf_sampled_loop
        self._run.restype = ctypes.c_int
        self._work = self._lib.ftcf_sampled_work
        self._work.restype = ctypes.c_size_t
        self._work.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int]
        self._batch = self._lib.ftcf_batch_loop
        self._batch.restype = ctypes.c_int
        self._batch_work = self._lib.ftcf_batch_work
        self._batch_work.restype = ctypes.c_size_t
        self._batch_work.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int]
        from ftcf_fmu.core.reference import REFERENCE_KINDS

        self._ref = {}  # kind -> the address of its generated function
        for kind in REFERENCE_KINDS:
            sz = [ctypes.c_longlong() for _ in range(4)]
            getattr(self._lib, f"{_LOOP_REF}_{kind}_work")(*[ctypes.byref(v) for v in sz])
            if sz[2].value or sz[3].value > _LOOP_REF_W:
                raise FtcfError(f"the generated reference {kind} needs a larger work vector")
            fn = getattr(self._lib, f"{_LOOP_REF}_{kind}")
            self._ref[kind] = ctypes.cast(fn, ctypes.c_void_p).value

    def _reference(self, reference) -> tuple[int, np.ndarray]:
        """The generated function of ``reference``'s kind and its parameter vector."""
        from ftcf_fmu.fmu.native.codegen import REFERENCE_LAYOUT

        p = np.array([getattr(reference, name) for name, _ in REFERENCE_LAYOUT], dtype=float)
        return self._ref[reference.kind], p

    def run(
        self,
        law: BoundLaw,
        plant: BoundPlant,
        *,
        t,
        h: float,
        x0,
        reference,
        period: int,
        noise,
        u_max,
        u_limit,
        method: str,
        substeps: int,
    ) -> dict:
        """The records ``x``, ``u``, ``xd`` (k, 2) and ``out`` (k, n_out), or the failure
        ``(code, k, x, u)`` under ``"failed"`` (1: diverged, 2: ``|u| > u_limit``)."""
        cl = law._c
        n, size, n_out = cl.n, cl.size, cl.n_out
        steps = len(t) - 1
        law_p = np.ascontiguousarray(law._p)
        # keep: the arrays the functions point into (alive for the call)
        f, keep = self._functions(law, plant, law_p, reference, batch=False)  # noqa: F841
        o = _Options(
            steps,
            period,
            int(method == "rk4"),
            substeps,
            int(u_max is not None),
            int(u_limit is not None),
            float(u_max or 0.0),
            float(u_limit or 0.0),
        )
        t = np.ascontiguousarray(t, dtype=float)
        x0 = np.ascontiguousarray(x0, dtype=float)
        nz = None if noise is None else np.ascontiguousarray(noise, dtype=float)
        work = np.empty(self._work(n, size, n_out))
        X, U = np.empty((steps + 1, n)), np.empty(steps + 1)
        XD, OUT = np.empty((steps + 1, 2)), np.empty((steps + 1, n_out))
        k_fail, x_fail, u_fail = ctypes.c_int(-1), np.empty(n), ctypes.c_double()
        P = CompiledLaw._ptr
        code = self._run(
            ctypes.byref(f),
            ctypes.byref(o),
            P(t),
            ctypes.c_double(h),
            P(x0),
            P(nz) if nz is not None else None,
            P(work),
            P(X),
            P(U),
            P(XD),
            P(OUT),
            ctypes.byref(k_fail),
            P(x_fail),
            ctypes.byref(u_fail),
        )
        if code:
            return {"failed": (code, k_fail.value, x_fail, u_fail.value)}
        return {"x": X, "u": U, "xd": XD, "out": OUT}

    def _functions(self, law, plant, law_p, reference, *, batch: bool):
        """The loop's ``ftcf_functions``: the law's rhs and init, the plant's RK4 step
        (the sampled loop) or its rhs (``batch``, with work vectors of its own: one set a
        thread) or a user's plant FMU (:meth:`fmu_plant`), the reference of the run's
        kind; and the arrays it points into, to keep while it runs."""
        cl, P = law._c, CompiledLaw._ptr
        addr = lambda f: ctypes.cast(f, ctypes.c_void_p).value  # noqa: E731
        w = {k: np.empty_like(v) if batch else v for k, v in cl._w.items()}
        ref, ref_p = self._reference(reference)
        f = _Functions(rhs=addr(cl._rhs), init=addr(cl._init), w_rhs=P(w["rhs"]))
        f.w_init, f.law_p, f.n, f.size, f.n_out = P(w["init"]), P(law_p), cl.n, cl.size, cl.n_out
        f.ref, f.ref_p = ref, P(ref_p)
        keep = [w, ref_p]
        if isinstance(plant, _FmuPlant):  # a user's plant FMU, through its functions
            f.fmu = ctypes.pointer(plant)
            return f, keep
        cp = plant._c
        plant_p = np.ascontiguousarray(plant._p)
        f.plant_p = P(plant_p)
        keep.append(plant_p)
        if batch:  # the continuous loop's RK4: the plant's rhs
            w_prhs = np.empty_like(cp._w["rhs"])
            f.prhs, f.w_prhs = addr(cp._rhs), P(w_prhs)
            keep.append(w_prhs)
        else:
            f.step, f.w_step = addr(cp._step), P(cp._w["step"])
        return f, keep

    @staticmethod
    def fmu_plant(fmu, vr_u: int, vr_x) -> _FmuPlant:
        """The ``ftcf_fmu_plant`` of an instantiated, initialized co-simulation FMU
        (fmpy's ``FMU2Slave``, or :class:`~ftcf_fmu.engines.fmi3.Fmi3AsFmi2`): its
        component and raw fmi2/fmi3 Set/GetReal and DoStep. Keep it while it runs."""
        fmi3 = hasattr(fmu, "bind_step")
        names = (
            ("fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep")
            if fmi3
            else ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep")
        )
        dll = fmu.dll
        ptr = [ctypes.cast(getattr(dll, name), ctypes.c_void_p).value for name in names]
        vrs = (ctypes.c_uint * len(vr_x))(*vr_x)
        p = _FmuPlant(fmu.component, *ptr, int(fmi3), int(vr_u), vrs, -1, 0)
        p._keep = vrs
        return p

    def batch(
        self,
        law: BoundLaw,
        plant: BoundPlant,
        *,
        law_p,
        t0: float,
        h: float,
        steps: int,
        x0s,
        reference,
        u_max,
        decimate: int,
        bands,
        threads: int = 1,
    ) -> dict:
        """The batch path's RK4 of the continuous loop (``ftcf_batch_loop``) for the runs
        ``x0s`` (B, n), the law's parameters ``law_p`` (B, P) or (P,): the records
        ``time``, ``xd``, ``x``, ``u``, ``kappa``, ``phi``, ``psi``, the last steps at
        or above each band ``last_k``/``last_p`` (B, nb) and ``fail`` (B,) (-1, or the
        step whose update went non-finite). ``threads`` share the runs (ctypes lets go
        of the GIL during the call; each thread has its own work vectors)."""
        from concurrent.futures import ThreadPoolExecutor

        cl = law._c
        n, size, n_out = cl.n, cl.size, cl.n_out
        x0s = np.ascontiguousarray(x0s, dtype=float)
        B = x0s.shape[0]
        law_p = np.ascontiguousarray(law_p, dtype=float)
        stride = law_p.shape[-1] if law_p.ndim == 2 else 0
        bands = np.ascontiguousarray(bands, dtype=float)
        o = _Options(steps, 1, 1, 1, int(u_max is not None), 0, float(u_max or 0.0), 0.0)
        keep = steps // decimate + 1
        T, XD = np.empty(keep), np.empty(keep)
        X, U = np.empty((keep, B, n)), np.empty((keep, B))
        K, Pk, S = (np.empty((keep, B, n)) for _ in range(3))
        last_k = np.empty((B, bands.size), dtype=np.intc)
        last_p = np.empty((B, bands.size), dtype=np.intc)
        fail = np.empty(B, dtype=np.intc)
        P, IP = CompiledLaw._ptr, lambda a: a.ctypes.data_as(ctypes.POINTER(ctypes.c_int))
        threads = max(1, min(int(threads), B))
        edges = np.linspace(0, B, threads + 1).astype(int)

        def chunk(i: int) -> int:
            # Work vectors of its own for every thread: CasADi's functions write in them.
            f, keep = self._functions(law, plant, law_p, reference, batch=True)  # noqa: F841
            work = np.empty(self._batch_work(n, size, n_out))
            return self._batch(
                ctypes.byref(f),
                ctypes.byref(o),
                B,
                int(edges[i]),
                int(edges[i + 1]),
                P(law_p),
                stride,
                ctypes.c_double(t0),
                ctypes.c_double(h),
                P(x0s),
                decimate,
                bands.size,
                P(bands),
                P(work),
                P(T),
                P(XD),
                P(X),
                P(U),
                P(K),
                P(Pk),
                P(S),
                IP(last_k),
                IP(last_p),
                IP(fail),
            )

        if threads == 1:
            chunk(0)
        else:
            with ThreadPoolExecutor(threads) as pool:
                list(pool.map(chunk, range(threads)))
        return {
            "time": T,
            "xd": XD,
            "x": X,
            "u": U,
            "kappa": K,
            "phi": Pk,
            "psi": S,
            "last_k": last_k.astype(int),
            "last_p": last_p.astype(int),
            "fail": fail.astype(int),
        }


def sampled_loop() -> SampledLoop | None:
    """The compiled sampled loop (built on first use), or None (the Python loop runs)."""
    return _loaded("ftcf_sampled_loop", _build_loop_library, SampledLoop)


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
