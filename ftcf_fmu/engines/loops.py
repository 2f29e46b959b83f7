"""The in-process loops in C over the generated functions, called through ctypes.

- :class:`SampledLoop`: ``c/components.c``, the generated law, plant and reference as
  the kernel's components (the sampled engine, :mod:`ftcf_fmu.engines.sampled`, runs
  ``c/kernel.c`` over them), and ``c/batch_loop.c``, the batch path's driver
  (:mod:`ftcf_fmu.engines.batch`), over the law's and the plant's libraries
  (:mod:`ftcf_fmu.compiled.cache`);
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
from ftcf_fmu.core.law import law_size, output_size
from ftcf_fmu.core.params import ControllerParams
from ftcf_fmu.core.reference import REFERENCE_KINDS
from ftcf_fmu.errors import FtcfError

__all__ = ["ClosedLoop", "SampledLoop", "closed_loop", "loop_values", "sampled_loop"]


# ------------------------------------------------------- the generated components
class _Law(ctypes.Structure):
    """``ftcf_law`` of c/components.c."""

    _fields_ = [
        ("rhs", ctypes.c_void_p),
        ("init", ctypes.c_void_p),
        ("hold", ctypes.c_void_p),
        ("w_rhs", _PD),
        ("w_init", _PD),
        ("w_hold", _PD),
        ("p", _PD),
        ("n", ctypes.c_int),
        ("size", ctypes.c_int),
        ("n_out", ctypes.c_int),
        ("substeps", ctypes.c_int),
        ("inputs", _PD),
        ("s", _PD),
        ("ds", _PD),
        ("tmp", _PD),
        ("out", _PD),
        ("scratch", _PD),
        ("have_s", ctypes.c_int),
        ("fresh", ctypes.c_int),
    ]


class _Plant(ctypes.Structure):
    """``ftcf_plant`` of c/components.c."""

    _fields_ = [
        ("step", ctypes.c_void_p),
        ("w_step", _PD),
        ("p", _PD),
        ("n", ctypes.c_int),
        ("x", _PD),
        ("x1", _PD),
        ("d0", _PD),
        ("u", ctypes.c_double),
    ]


class _Reference(ctypes.Structure):
    """``ftcf_reference`` of c/components.c."""

    _fields_ = [
        ("ref", ctypes.c_void_p),
        ("p", _PD),
        ("t0", ctypes.c_double),
        ("h", ctypes.c_double),
        ("k", ctypes.c_long),
        ("v", ctypes.c_double * 2),
        ("fresh", ctypes.c_int),
    ]


#: The generated reference functions compiled into the loop's library, one per kind:
#: ``ftcf_loop_ref_<kind>`` (compiled/codegen.py, ``reference_functions``).
_LOOP_REF = "ftcf_loop_ref"
#: The largest work vector c/components.c gives a reference function (FTCF_REF_W).
_LOOP_REF_W = 16


def _build_loop_library(out_dir: Path) -> Path:
    """c/components.c and c/batch_loop.c with the generated reference of every kind
    (Reference.evaluate, the one description of the signal: no hand copy of it in C)."""
    from ftcf_fmu.compiled.codegen import (  # deferred: loads casadi (25 ms)
        generate_c,
        reference_functions,
    )

    ref = generate_c(reference_functions(_LOOP_REF), Path(out_dir) / f"{_LOOP_REF}.c")
    c = Path(__file__).parent / "c"
    lib = Path(out_dir) / "libftcf_generated_loop.so"
    return _compile_shared([c / "components.c", c / "batch_loop.c", ref], lib, "-ffp-contract=off")


def _addr(f) -> int:
    return ctypes.cast(f, ctypes.c_void_p).value


class SampledLoop:
    """The generated law, plant and reference as the kernel's components
    (``c/components.c``), and the batch path's loop (``c/batch_loop.c``)."""

    def __init__(self, library: Path) -> None:
        self._lib = ctypes.CDLL(str(library))
        self._batch = self._lib.ftcf_batch_loop
        self._batch.restype = ctypes.c_int
        self._batch_work = self._lib.ftcf_batch_work
        self._batch_work.restype = ctypes.c_size_t
        self._batch_work.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int]
        self._calls = {
            kind: tuple(_addr(self._lib[f"ftcf_{kind}_{f}"]) for f in ("get", "set", "do_step"))
            for kind in ("law", "plant", "reference")
        }

        self._ref = {}  # kind -> the address of its generated function
        for kind in REFERENCE_KINDS:
            sz = [ctypes.c_longlong() for _ in range(4)]
            getattr(self._lib, f"{_LOOP_REF}_{kind}_work")(*[ctypes.byref(v) for v in sz])
            if sz[2].value or sz[3].value > _LOOP_REF_W:
                raise FtcfError(f"the generated reference {kind} needs a larger work vector")
            self._ref[kind] = _addr(getattr(self._lib, f"{_LOOP_REF}_{kind}"))

    def _functions(self, kind: str, struct, keep: list) -> tuple:
        keep.append(struct)
        return (ctypes.addressof(struct), *self._calls[kind], 0)

    def law(self, law: BoundLaw, *, method: str, substeps: int, keep: list) -> tuple:
        """The law's component (its rhs, init and hold step by ``method`` in
        ``substeps``): ``(component, get, set, doStep, fmi3)`` for the kernel; ``keep``
        gets every array it points into."""
        cl, P = law._c, CompiledLaw._ptr
        hold = f"hold_{method}"  # the law's hold step, generated (codegen.hold_functions)
        p = np.ascontiguousarray(law._p)
        bufs = [np.zeros(k) for k in (cl.n + 2, cl.size, cl.size, cl.size, cl.n_out, cl.n_out)]
        keep += [p, *bufs]
        c = _Law(_addr(cl._rhs), _addr(cl._init), _addr(cl._lib[f"{cl.prefix}_{hold}"]))
        c.w_rhs, c.w_init, c.w_hold = P(cl._w["rhs"]), P(cl._w["init"]), P(cl._w[hold])
        c.p, c.n, c.size, c.n_out, c.substeps = P(p), cl.n, cl.size, cl.n_out, substeps
        c.inputs, c.s, c.ds, c.tmp, c.out, c.scratch = (P(b) for b in bufs)
        return self._functions("law", c, keep)

    def plant(self, plant: BoundPlant, x0, *, keep: list) -> tuple:
        """The plant's component (its generated RK4 step with u held) from ``x0``."""
        P, n = CompiledLaw._ptr, len(x0)
        p = np.ascontiguousarray(plant._p)
        x, x1, d0 = np.array(x0, dtype=float), np.zeros(n), np.zeros(n)
        keep += [p, x, x1, d0]
        c = _Plant(_addr(plant._c._step), P(plant._c._w["step"]), P(p), n, P(x), P(x1), P(d0))
        return self._functions("plant", c, keep)

    def reference(self, reference, *, t0: float, h: float, keep: list) -> tuple:
        """The reference's component (the generated function of its kind) on the grid
        ``t0 + k h``."""
        p = np.ascontiguousarray(reference.values())
        keep.append(p)
        c = _Reference(self._ref[reference.kind], CompiledLaw._ptr(p), t0, h, 0)
        return self._functions("reference", c, keep)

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
    """``ftcf_closed_loop`` of c/batch_loop.c."""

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
        self.n_out = output_size(n)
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
        from ftcf_fmu.compiled.codegen import (  # deferred: loads casadi (25 ms)
            generate_c,
            loop_functions,
        )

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
    return _loaded("ftcf_generated_loop", _build_loop_library, SampledLoop)
