"""The in-process loops in C over the generated functions, called through ctypes.

- :class:`SampledLoop`: ``c/sampled_loop.c``, the sampled engine's loop
  (:mod:`ftcf_fmu.engines.sampled`) and the batch path's driver
  (:mod:`ftcf_fmu.engines.batch`), over the law's and the plant's libraries
  (:mod:`ftcf_fmu.compiled.cache`) or a user's plant FMU;
- :class:`ClosedLoop`: the continuous closed loop of one structure, generated from the
  loop's one description (:mod:`ftcf_fmu.core.loop`,
  :func:`~ftcf_fmu.compiled.codegen.loop_functions`), which the batch driver steps.

Built on first use into the compiled cache, as the law's and the plants' libraries
are; None where they cannot be (the engines run their Python loops then).
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from ftcf_fmu.compiled.cache import (
    _CACHE,
    _PD,
    BoundLaw,
    BoundPlant,
    CompiledLaw,
    _compile_shared,
    _library,
    _loaded,
    law_order,
)
from ftcf_fmu.core.law import law_size
from ftcf_fmu.core.params import ControllerParams
from ftcf_fmu.errors import FtcfError

__all__ = ["ClosedLoop", "SampledLoop", "closed_loop", "loop_values", "sampled_loop"]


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
        ("fmu", ctypes.POINTER(_FmuPlant)),
        ("ref", ctypes.c_void_p),
        ("ref_p", _PD),
        ("hold", ctypes.c_void_p),
        ("w_hold", _PD),
    ]


class _Options(ctypes.Structure):
    _fields_ = [
        ("steps", ctypes.c_int),
        ("period", ctypes.c_int),
        ("substeps", ctypes.c_int),
        ("clip", ctypes.c_int),
        ("limit", ctypes.c_int),
        ("u_max", ctypes.c_double),
        ("u_limit", ctypes.c_double),
    ]


#: The generated reference functions compiled into the loop's library, one per kind:
#: ``ftcf_loop_ref_<kind>`` (compiled/codegen.py, ``reference_functions``).
_LOOP_REF = "ftcf_loop_ref"
#: The largest work vector c/sampled_loop.c gives a reference function (FTCF_REF_W).
_LOOP_REF_W = 16


def _build_loop_library(out_dir: Path) -> Path:
    """c/sampled_loop.c with the generated reference of every kind (Reference.evaluate,
    the one description of the signal: no hand copy of it in the loop's C)."""
    from ftcf_fmu.compiled.codegen import generate_c, reference_functions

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
        return self._ref[reference.kind], reference.values()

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
        f, keep = self._functions(law, plant, law_p, reference, method)  # noqa: F841
        o = _Options(
            steps,
            period,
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

    def _functions(self, law, plant, law_p, reference, method: str):
        """The sampled loop's ``ftcf_functions``: the law's rhs, init and hold step by
        ``method``, the plant's RK4
        step or a user's plant FMU (:meth:`fmu_plant`), the reference of the run's kind;
        and the arrays it points into, to keep while it runs."""
        cl, P = law._c, CompiledLaw._ptr
        addr = lambda f: ctypes.cast(f, ctypes.c_void_p).value  # noqa: E731
        ref, ref_p = self._reference(reference)
        f = _Functions(rhs=addr(cl._rhs), init=addr(cl._init), w_rhs=P(cl._w["rhs"]))
        f.w_init, f.law_p = P(cl._w["init"]), P(law_p)
        f.n, f.size, f.n_out = cl.n, cl.size, cl.n_out
        f.ref, f.ref_p = ref, P(ref_p)
        hold = f"hold_{method}"  # the law's hold step, generated (codegen.hold_functions)
        f.hold, f.w_hold = addr(cl._lib[f"{cl.prefix}_{hold}"]), P(cl._w[hold])
        keep = [ref_p]
        if isinstance(plant, _FmuPlant):  # a user's plant FMU, through its functions
            f.fmu = ctypes.pointer(plant)
            return f, keep
        plant_p = np.ascontiguousarray(plant._p)
        f.plant_p = P(plant_p)
        f.step, f.w_step = addr(plant._c._step), P(plant._c._w["step"])
        keep.append(plant_p)
        return f, keep

    @staticmethod
    def fmu_plant(fmu, vr_u: int, vr_x) -> _FmuPlant:
        """The ``ftcf_fmu_plant`` of an instantiated, initialized co-simulation FMU
        (fmpy's ``FMU2Slave``, or :class:`~ftcf_fmu.engines.fmi3.Fmi3AsFmi2`): its
        component and raw fmi2/fmi3 Set/GetReal and DoStep; a Model Exchange FMU's C
        stepper's (:class:`~ftcf_fmu.engines.me_stepper.CStepper`). Keep it while it
        runs."""
        vrs = (ctypes.c_uint * len(vr_x))(*vr_x)
        stepper = getattr(fmu, "stepper", None)
        if stepper is not None:  # a Model Exchange FMU integrated in C (me_stepper.c)
            c, get, set_, step, fmi3 = stepper.functions
            p = _FmuPlant(c, set_, get, step, fmi3, int(vr_u), vrs, -1, 0)
            p._keep = vrs
            return p
        fmi3 = hasattr(fmu, "bind_step")
        names = (
            ("fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep")
            if fmi3
            else ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep")
        )
        dll = fmu.dll
        ptr = [ctypes.cast(getattr(dll, name), ctypes.c_void_p).value for name in names]
        p = _FmuPlant(fmu.component, *ptr, int(fmi3), int(vr_u), vrs, -1, 0)
        p._keep = vrs
        return p

    def batch(
        self,
        loop: ClosedLoop,
        *,
        law_p,
        p,
        t0: float,
        h: float,
        steps: int,
        x0s,
        decimate: int,
        bands,
        threads: int = 1,
    ) -> dict:
        """The batch path's runs of the generated closed loop ``loop`` (``ftcf_batch_loop``)
        from the states ``x0s`` (B, n), with the law's parameters ``law_p`` (B, P) or (P,)
        and the rest ``p`` (:func:`~ftcf_fmu.compiled.codegen.loop_functions`): the
        records ``time``, ``xd``, ``x``, ``u``, ``kappa``, ``phi``, ``psi``, the last steps
        at or above each band ``last_k``/``last_p`` (B, nb) and ``fail`` (B,) (-1, or the
        step whose update went non-finite). ``threads`` share the runs (ctypes lets go of
        the GIL during the call; each thread has its own work vectors)."""
        from concurrent.futures import ThreadPoolExecutor  # deferred: 9 ms at start-up

        n, size, n_out = loop.n, loop.size, loop.n_out
        x0s = np.ascontiguousarray(x0s, dtype=float)
        B = x0s.shape[0]
        law_p = np.ascontiguousarray(law_p, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        stride = law_p.shape[-1] if law_p.ndim == 2 else 0
        bands = np.ascontiguousarray(bands, dtype=float)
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
            f, keep = loop.functions(p)  # noqa: F841
            work = np.empty(self._batch_work(n, size, n_out))
            runs = (B, int(edges[i]), int(edges[i + 1]), P(law_p), stride)
            grid = (ctypes.c_double(t0), ctypes.c_double(h), P(x0s), decimate, bands.size)
            records = [P(a) for a in (bands, work, T, XD, X, U, K, Pk, S)]
            records += [IP(a) for a in (last_k, last_p, fail)]
            return self._batch(ctypes.byref(f), steps, *runs, *grid, *records)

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


# ------------------------------------------------------------- the closed loop
class _ClosedLoopFunctions(ctypes.Structure):
    """``ftcf_closed_loop`` of c/sampled_loop.c."""

    _fields_ = [
        ("init", ctypes.c_void_p),
        ("step", ctypes.c_void_p),
        ("w_init", _PD),
        ("w_step", _PD),
        ("p", _PD),
        ("n", ctypes.c_int),
        ("size", ctypes.c_int),
        ("n_out", ctypes.c_int),
    ]


def loop_values(plant, reference, u_max: float | None) -> np.ndarray:
    """The closed loop's values after the law's: the plant's, the reference's and the
    loop's ``u_max`` (0 without a limit: the loop does not clip), in the order of
    :func:`~ftcf_fmu.compiled.codegen.loop_functions`."""
    limit = [0.0 if u_max is None else float(u_max)]
    return np.concatenate((np.array(plant.values(), dtype=float), reference.values(), limit))


def loop_prefix(structure: tuple) -> str:
    """The generated closed loop's name for ``structure`` (:func:`closed_loop`'s):
    ``ftcf_loop_`` and a digest of it."""
    import hashlib  # deferred: 6 ms at start-up

    return "ftcf_loop_" + hashlib.sha256(repr(structure).encode()).hexdigest()[:12]


class ClosedLoop:
    """The generated ``rhs``, ``init`` and ``step`` of the closed loop of one structure
    (:func:`~ftcf_fmu.compiled.codegen.loop_functions`), compiled: the batch steps it
    (``init``, ``step``), the oracle integrates ``rhs`` (``c/me_driver.c``)."""

    def __init__(self, library: Path, prefix: str, n: int, size: int) -> None:
        self.n, self.size = n, size
        self.n_out = 1 + 3 * n + 3 * (n - 1) + 2 * n
        self._lib = ctypes.CDLL(str(library))
        self._addr, self._w = {}, {}
        for name in ("rhs", "init", "step"):
            sz = [ctypes.c_longlong() for _ in range(4)]
            self._lib[f"{prefix}_{name}_work"](*[ctypes.byref(v) for v in sz])
            self._w[name] = max(1, sz[3].value)
            self._addr[name] = ctypes.cast(self._lib[f"{prefix}_{name}"], ctypes.c_void_p).value

    def functions(self, p: np.ndarray):
        """The loop's ``ftcf_closed_loop`` with work vectors of its own and the values
        ``p``; and the arrays it points into, to keep while it runs."""
        P = CompiledLaw._ptr
        w_init, w_step = np.empty(self._w["init"]), np.empty(self._w["step"])
        f = _ClosedLoopFunctions(self._addr["init"], self._addr["step"], P(w_init), P(w_step))
        f.p, f.n, f.size, f.n_out = P(p), self.n, self.size, self.n_out
        return f, (w_init, w_step, p)

    def rhs(self) -> tuple[int, np.ndarray]:
        """The address of the generated ``{prefix}_rhs(t, y, law_p, p) -> dy`` and a work
        vector of its own."""
        return self._addr["rhs"], np.empty(self._w["rhs"])


def closed_loop(plant, params: ControllerParams, kind: str, clip: bool) -> ClosedLoop | None:
    """The compiled closed loop of ``plant``'s class, the law's structure (order, rules,
    differentiator), the reference ``kind`` and the loop's ``clip`` (built on first use,
    about 1.5 s), or None (use numpy)."""
    n, g, order = params.n, params.g, law_order(params)
    structure = (plant.key, n, g, order, kind, bool(clip))
    prefix = loop_prefix(structure)

    def make(out_dir: Path) -> Path:
        from ftcf_fmu.compiled.codegen import generate_c, loop_functions

        fs = loop_functions(type(plant), n, g, kind, prefix, clip=bool(clip), order=order)
        src = generate_c(fs, Path(out_dir) / f"{prefix}.c")
        return _compile_shared(src, Path(out_dir) / f"lib{prefix}.so", "-w", "-ffp-contract=off")

    lib = _library(prefix, make)
    if lib is None:
        return None
    key = ("loop", str(lib))
    if key not in _CACHE:
        _CACHE[key] = ClosedLoop(lib, prefix, n, law_size(n, g, order))
    return _CACHE[key]


def sampled_loop() -> SampledLoop | None:
    """The compiled sampled loop (built on first use), or None (the Python loop runs)."""
    return _loaded("ftcf_sampled_loop", _build_loop_library, SampledLoop)
