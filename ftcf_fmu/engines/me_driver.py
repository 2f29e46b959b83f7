"""The ME engine's integrator in C (``c/me_driver.c``): SUNDIALS CVODE, the libraries
fmpy ships (``fmpy.sundials``), over three Model Exchange FMUs' own function pointers
(FMI 2.0, or a user's plant in FMI 3.0). No integration method is written here or in
the C: CVODE steps, interpolates and locates the plant's state events; the C connects
the FMUs and records the samples, and this module hands it CVODE's functions."""

from __future__ import annotations

import ctypes
import importlib.util
import platform
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ftcf_fmu.compiled.cache import _compile_shared, _loaded
from ftcf_fmu.engines.kernel import c_calls

__all__ = ["ME_CALLS", "CODE_EVENT", "MEDriver", "cv_api", "me_driver", "me_model"]

_PD = ctypes.POINTER(ctypes.c_double)
_PU = ctypes.POINTER(ctypes.c_uint)

#: ``me_failure.code`` of a piece that ended at an event (``c/me_driver.c``)
CODE_EVENT = 6

#: ``me_failure.call``'s names (``me_driver.c``'s enum)
ME_CALLS = (
    "fmi2SetTime",
    "fmi2SetContinuousStates",
    "fmi2GetDerivatives",
    "fmi2GetReal",
    "fmi2SetReal",
    "fmi2CompletedIntegratorStep",
    "fmi2GetEventIndicators",
)

#: ``cv_api``'s members in order: the SUNDIALS 7 functions the driver calls
CV_FUNCTIONS = (
    "SUNContext_Create",
    "SUNContext_Free",
    "SUNContext_ClearErrHandlers",
    "N_VMake_Serial",
    "N_VDestroy",
    "N_VGetArrayPointer",
    "SUNNonlinSol_FixedPoint",
    "SUNNonlinSolFree",
    "CVodeCreate",
    "CVodeInit",
    "CVodeSVtolerances",
    "CVodeSetNonlinearSolver",
    "CVodeSetUserData",
    "CVodeSetMaxNumSteps",
    "CVodeSetStopTime",
    "CVodeRootInit",
    "CVodeSetNoInactiveRootWarn",
    "CVode",
    "CVodeGetDky",
    "CVodeGetNumSteps",
    "CVodeGetNumRhsEvals",
    "CVodeFree",
    "CVodeReInit",
    "SUNDenseMatrix",
    "SUNLinSol_Dense",
    "CVodeSetLinearSolver",
    "SUNMatDestroy",
    "SUNLinSolFree",
    "SUNContext_GetLogger",
    "SUNLogger_SetWarningFilename",
)


class _CvApi(ctypes.Structure):
    _fields_ = [(name, ctypes.c_void_p) for name in CV_FUNCTIONS]


class _MEModel(ctypes.Structure):
    _fields_ = [
        ("c", ctypes.c_void_p),
        ("set_time", ctypes.c_void_p),
        ("set_states", ctypes.c_void_p),
        ("get_derivatives", ctypes.c_void_p),
        ("get_event_indicators", ctypes.c_void_p),
        ("get_real", ctypes.c_void_p),
        ("set_real", ctypes.c_void_p),
        ("completed", ctypes.c_void_p),
        ("nx", ctypes.c_int),
        ("fmi3", ctypes.c_int),
    ]


class _MEProblem(ctypes.Structure):
    _fields_ = [
        ("m", _MEModel * 3),
        ("n", ctypes.c_int),
        ("nsig", ctypes.c_int),
        ("calls", ctypes.c_void_p),
        ("n_calls", ctypes.c_int),
        ("call_model", ctypes.POINTER(ctypes.c_int)),
        ("call_kind", ctypes.POINTER(ctypes.c_int)),
        ("width", ctypes.c_int),
        ("col_x", ctypes.c_int),
        ("col_ref", ctypes.c_int),
        ("col_u", ctypes.c_int),
        ("vr_sig", _PU),
        ("needs_completed", ctypes.c_int),
        ("nz", ctypes.c_int),
        ("rtol", ctypes.c_double),
        ("atol", _PD),
        ("steps", ctypes.c_int),
        ("t", _PD),
        ("t_start", ctypes.c_double),
        ("t_stop", ctypes.c_double),
    ]


class _GenLoop(ctypes.Structure):
    _fields_ = [("rhs", ctypes.c_void_p), ("w", _PD), ("law_p", _PD), ("p", _PD)]


class _MEFailure(ctypes.Structure):
    _fields_ = [
        ("code", ctypes.c_int),
        ("model", ctypes.c_int),
        ("call", ctypes.c_int),
        ("index", ctypes.c_int),
        ("t", ctypes.c_double),
    ]


def _sundials() -> tuple:
    """fmpy's SUNDIALS libraries core, nvecserial, the dense matrix and linear solver, and
    cvode (in fmpy's order), loaded from
    fmpy's folder without importing fmpy, which costs a process that runs only the
    oracle 66 ms (its model-description parser); through ``fmpy.sundials`` where that
    folder does not have them where fmpy 0.3 keeps them (``sundials/<arch>-<system>``)."""
    system, ext = {"win32": ("windows", ".dll"), "darwin": ("darwin", ".dylib")}.get(
        sys.platform, ("linux", ".so")
    )
    arch = {"amd64": "x86_64", "arm64": "aarch64"}.get(platform.machine().lower())
    arch = "aarch64" if system == "darwin" else arch or platform.machine().lower()
    spec = importlib.util.find_spec("fmpy")
    folder = Path(spec.origin).parent / "sundials" / f"{arch}-{system}" if spec else None
    names = (
        "sundials_core",
        "sundials_nvecserial",
        "sundials_sunmatrixdense",
        "sundials_sunlinsoldense",
        "sundials_cvode",
    )
    if folder is None or not all((folder / f"{k}{ext}").is_file() for k in names):
        from fmpy.sundials import libraries as lib  # deferred: fmpy, 32 ms at start-up

        return tuple(getattr(lib, k) for k in names)
    # in fmpy's order: the core first, whose soname the others' NEEDED then finds loaded
    return tuple(ctypes.CDLL(str(folder / f"{k}{ext}")) for k in names)


def cv_api() -> _CvApi:
    """The table of CVODE's functions from fmpy's SUNDIALS libraries (``c/me_model.h``),
    made once per process."""
    if _CV_API:
        return _CV_API[0]
    found = {}
    dlls = _sundials()
    for name in CV_FUNCTIONS:
        for dll in dlls:
            if hasattr(dll, name):
                found[name] = ctypes.cast(getattr(dll, name), ctypes.c_void_p).value
                break
        else:  # pragma: no cover - a SUNDIALS without a function CVODE 7 has
            raise OSError(f"fmpy's SUNDIALS libraries have no {name}")
    _CV_API.append(_CvApi(**found))
    return _CV_API[0]


#: The one table of this process (the libraries stay loaded: fmpy never unloads them).
_CV_API: list[_CvApi] = []


#: (event info, the state at the event) -> (the state after it, the next stop time)
EventHandler = Callable[[dict, np.ndarray], tuple[np.ndarray, float]]


class MEDriver:
    """``c/me_driver.c`` loaded, with CVODE's function table."""

    def __init__(self, library: Path) -> None:
        self._lib = ctypes.CDLL(str(library))
        self._run = self._lib.ftcf_me_run
        self._run.restype = ctypes.c_int
        self._run_loop = self._lib.ftcf_loop_run
        self._run_loop.restype = ctypes.c_int
        self._work = self._lib.ftcf_me_work
        self._work.restype = ctypes.c_size_t
        self._work.argtypes = [ctypes.c_int] * 3
        self._cv = cv_api()

    def run(
        self,
        models,
        *,
        wiring,
        vr_sig,
        n: int,
        needs_completed: bool,
        nz: int,
        rtol: float,
        atol,
        t,
        y0,
        t_stop: float | None = None,
        on_event: EventHandler | None = None,
    ) -> tuple[np.ndarray | None, dict]:
        """Integrate from ``y0`` at ``t[0]`` to ``t[-1]`` in pieces that end at events.

        ``models``: (component, function table by FMI 2.0's names, nx, whether the
        functions are FMI 3.0's) of the reference, the controller and the plant;
        ``wiring``: their connections, ``(plan, transforms, columns, width)``
        (``modelexchange._Wiring.wiring``); ``vr_sig``: the
        controller's recorded outputs (``u`` first); ``t_stop``: the plant's first time
        event (None: none); ``on_event`` handles an event (the plant's event iteration)
        and returns the state after it and the next stop time; without it an event ends
        the run with its info.
        Returns the records ((k, 1 + n + 3 + nsig - 1): time, x, xd, xd_dot, u, the
        controller's outputs after u) or None, and the info: ``code`` (0 done, 6 an
        event left unhandled, else the failure's), ``model``, ``call``, ``index``, ``t``,
        the counts ``rhs``, ``steps`` and ``events``."""
        t = np.ascontiguousarray(t, dtype=float)
        atol = np.ascontiguousarray(atol, dtype=float)
        y = np.array(y0, dtype=float)
        end = float(t[-1])
        nsig = len(vr_sig)
        # keep: the arrays the problem points into, alive for the run
        prob, keep = _problem(models, wiring, vr_sig, n, needs_completed, nz, rtol, atol, t)  # noqa: F841
        prob.t_stop = end if t_stop is None else min(float(t_stop), end)
        work = np.empty(self._work(y.size, prob.width, nsig))
        R = np.empty((t.size, 1 + n + 3 + nsig - 1))
        fail = _MEFailure()
        k_next = ctypes.c_int(0)
        n_rhs, n_steps = ctypes.c_long(), ctypes.c_long()
        total = {"rhs": 0, "steps": 0, "events": 0}
        while True:
            code = self._call(self._run, [prob], y, work, R, fail, k_next, n_rhs, n_steps)
            total["rhs"] += n_rhs.value
            total["steps"] += n_steps.value
            info = {
                "code": fail.code,
                "model": fail.model,
                "call": fail.call,
                "index": fail.index,
                "t": fail.t,
                **total,
            }
            if code or fail.code != CODE_EVENT or on_event is None:
                return (None if code or fail.code else R), info
            total["events"] += 1
            y, stop = on_event(info, y.copy())
            y = np.array(y, dtype=float)
            prob.t_start = fail.t
            prob.t_stop = min(float(stop), end)

    def _call(self, fn, head, y, work, R, fail, k_next, n_rhs, n_steps) -> int:
        """One call of ``ftcf_me_run`` (``head``: the problem) or ``ftcf_loop_run`` (the
        problem and the loop): their arguments after ``head`` are the same."""
        return fn(
            *(ctypes.byref(h) for h in head),
            ctypes.byref(self._cv),
            y.ctypes.data_as(_PD),
            work.ctypes.data_as(_PD),
            R.ctypes.data_as(_PD),
            ctypes.byref(fail),
            ctypes.byref(k_next),
            ctypes.byref(n_rhs),
            ctypes.byref(n_steps),
        )

    def run_loop(
        self, loop, law_p, p, *, n: int, rtol: float, atol, t, y0
    ) -> tuple[np.ndarray | None, dict]:
        """The monolithic oracle: CVODE (the set-up and step loop of :meth:`run`) over the
        generated closed loop ``loop`` (a :class:`~ftcf_fmu.engines.loops.ClosedLoop`,
        its ``rhs``) with the law's values ``law_p`` and the loop's ``p``
        (:func:`~ftcf_fmu.engines.loops.loop_values`), ``n`` plant states, per-state
        ``atol``. Returns the state at every ``t_k`` (shape (len(t), len(y0))) or None,
        and the info (``code``: 0 done, 2 a non-finite state, 3 CVODE failed; ``t``;
        the counts ``rhs`` and ``steps``)."""
        t = np.ascontiguousarray(t, dtype=float)
        atol = np.ascontiguousarray(atol, dtype=float)
        law_p = np.ascontiguousarray(law_p, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        y = np.array(y0, dtype=float)
        addr, w = loop.rhs()
        gen = _GenLoop(
            addr, w.ctypes.data_as(_PD), law_p.ctypes.data_as(_PD), p.ctypes.data_as(_PD)
        )
        nx = _MEModel * 3
        models = nx(_MEModel(), _MEModel(nx=y.size - n), _MEModel(nx=n))
        prob = _MEProblem(models, n, 0, rtol=rtol, atol=atol.ctypes.data_as(_PD))
        prob.steps, prob.t = t.size - 1, t.ctypes.data_as(_PD)
        prob.t_start, prob.t_stop = float(t[0]), float(t[-1])
        work = np.empty(self._work(y.size, n, 0))
        Y = np.empty((t.size, y.size))
        fail, k_next = _MEFailure(), ctypes.c_int(0)
        n_rhs, n_steps = ctypes.c_long(), ctypes.c_long()
        code = self._call(self._run_loop, [prob, gen], y, work, Y, fail, k_next, n_rhs, n_steps)
        info = {"code": fail.code, "t": fail.t, "rhs": n_rhs.value, "steps": n_steps.value}
        return (None if code or fail.code else Y), info


def me_model(comp, fns: dict, nx: int, fmi3: bool) -> _MEModel:
    """``c/me_model.h``'s ``me_model`` of one FMU: its component and raw functions
    (``fns`` by FMI 2.0's names, :meth:`~ftcf_fmu.engines.me_model._Model.functions`)."""

    def get(name):
        return ctypes.cast(fns[name], ctypes.c_void_p).value if name in fns else None

    names = ("SetTime", "SetContinuousStates", "GetDerivatives", "GetEventIndicators")
    names += ("GetReal", "SetReal", "CompletedIntegratorStep")
    return _MEModel(comp, *(get("fmi2" + k) for k in names), nx, int(fmi3))


def _problem(models, wiring, vr_sig, n, needs_completed, nz, rtol, atol, t):
    """c/me_driver.c's problem for :meth:`MEDriver.run` (its ``t_stop`` the run's end until
    set), and the arrays it points into: the connections as the kernel's calls
    (:func:`~ftcf_fmu.engines.kernel.wiring_plan`'s plan over the FMUs' functions)."""
    ms = [me_model(*m) for m in models]
    plan, transforms, columns, width = wiring
    names = ("reference", "controller", "plant")
    fns = {
        name: (m.c, m.get_real, m.set_real, 0, m.fmi3) for name, m in zip(names, ms, strict=True)
    }
    keep: list = []
    calls, _ = c_calls(fns, plan, transforms, {}, keep)
    model = (ctypes.c_int * len(plan))(*(names.index(c[0]) for c in plan))
    kind = (ctypes.c_int * len(plan))(*(ME_CALLS.index(c[1]) for c in plan))
    sig = (ctypes.c_uint * max(1, len(vr_sig)))(*vr_sig)
    keep += [calls, model, kind, sig]
    col_x, col_ref = columns[("plant", "x")], columns[("reference", "xd")]
    prob = _MEProblem(
        (_MEModel * 3)(*ms),
        n,
        len(vr_sig),
        ctypes.addressof(calls),
        len(plan),
        model,
        kind,
        width,
        col_x,
        col_ref,
        columns[("plant", "u")],
        sig,
        int(needs_completed),
        nz,
        rtol,
        atol.ctypes.data_as(_PD),
        t.size - 1,
        t.ctypes.data_as(_PD),
        float(t[0]),
        float(t[-1]),
    )
    return prob, keep


def _build_me_library(out_dir: Path) -> Path:
    src = Path(__file__).parent / "c" / "me_driver.c"
    return _compile_shared(src, Path(out_dir) / "libftcf_me_driver.so")


def me_driver() -> MEDriver | None:
    """The ME engine's compiled driver (built on first use), or None (solve_ivp runs)."""
    try:
        return _loaded("ftcf_me_driver", _build_me_library, MEDriver)
    except OSError:  # fmpy's SUNDIALS cannot be loaded here: the solve_ivp path runs
        return None
