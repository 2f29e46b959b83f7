"""The law's generated C as a shared library, called from Python through ctypes.

The same C that the native controller FMU compiles (``law_codegen``), built into a
library of its own, for checking it against :meth:`ftcf_fmu.core.law.Law.rhs`
directly (no FMI in between) and for Python callers that want the C speed.
"""

from __future__ import annotations

import ctypes
import tempfile
from pathlib import Path

import numpy as np

from ftcf_fmu.core.law import Law, value_layout
from ftcf_fmu.core.params import PER_FILTER, PER_STEP, ControllerParams
from ftcf_fmu.errors import FtcfError

__all__ = ["CompiledLaw", "build_law_library", "law_values"]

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
    out = []
    for name, size in value_layout(params.n, params.g):
        v = switches[name] if name in switches else getattr(params, name)
        arr = np.atleast_1d(np.asarray(v, dtype=float))
        if name in PER_STEP or name in PER_FILTER or name == "centres":
            assert arr.size == size, (name, arr.size, size)
        out.extend(arr.tolist())
    return np.array(out)


def build_law_library(n: int, g: int, out_dir: Path | None = None) -> Path:
    """Generate the law's C for order ``n`` and ``g`` rules and compile it into
    ``out_dir/libftcf_law_n{n}_g{g}.so`` (functions ``ftcf_law_n{n}_g{g}_rhs`` and
    ``..._init``)."""
    import subprocess

    from .law_codegen import controller_functions, generate_c
    from .native_build import _compiler

    cc = _compiler()
    if cc is None:
        raise FtcfError("no C compiler (cc, gcc or clang) on PATH")
    out_dir = Path(out_dir or tempfile.mkdtemp(prefix="ftcf_law_"))
    out_dir.mkdir(parents=True, exist_ok=True)
    prefix = f"ftcf_law_n{n}_g{g}"
    src = generate_c(controller_functions(n, g, prefix), out_dir / f"{prefix}.c")
    lib = out_dir / f"lib{prefix}.so"
    proc = subprocess.run(
        [cc, "-std=c99", "-O2", "-fPIC", "-shared", "-w", str(src), "-o", str(lib), "-lm"],
        capture_output=True, text=True,
    )  # fmt: skip
    if proc.returncode != 0:
        raise FtcfError(f"compiling {src.name} failed:\n{proc.stderr.strip()}")
    return lib


class CompiledLaw:
    """The generated ``rhs`` and ``init`` of one library (:func:`build_law_library`)."""

    def __init__(self, library: Path, n: int, g: int) -> None:
        self.n, self.g = n, g
        self.size = 2 * (n - 1) + 2 * n + n * g
        self.n_out = 1 + 3 * n + 3 * (n - 1) + 2 * n
        prefix = f"ftcf_law_n{n}_g{g}"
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
        f.argtypes = [ctypes.POINTER(_PD), ctypes.POINTER(_PD), ctypes.c_void_p, _PD,
                      ctypes.c_int]  # fmt: skip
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
    return np.concatenate(
        ([u], sig.kappa, sig.phi, sig.psi, sig.vartheta, sig.pi, sig.pi_dot, sig.A_hat,
         sig.h_hat)
    )  # fmt: skip
