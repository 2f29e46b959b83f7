"""The monolithic oracle's ODE integrated by SUNDIALS CVODES through CasADi, no Python in
the step loop.

The closed loop ``y = [x, s]`` is the loop's one description
(:func:`ftcf_fmu.core.loop.closed_loop`, which :func:`ftcf_fmu.engines.monolithic.
closed_loop_rhs` runs on floats) traced into one CasADi graph
(:func:`ftcf_fmu.fmu.native.codegen.loop_functions`: the law's, the plant's and the
reference's generated functions, with the loop's saturation); its parameters are
inputs, so one integrator serves every scenario of the same structure in a process.

Tolerances are the oracle's, per state: CVODES takes one absolute tolerance, so the
state is scaled, ``z_i = y_i / c_i`` with ``c_i = atol_i / atol`` (the command-filter
states' ``filter_atol`` / ``atol``); with one ``atol`` on ``z`` CVODES's weights are
then exactly those of per-state tolerances on ``y`` (``rtol |y_i| + atol_i``).
Method: Adams-Moulton with Newton iteration (CVODES's dense linear solver on CasADi's
exact Jacobian of the graph). The ODE is compiled (CasADi's JIT with the system C
compiler) where there is one and ``FTCF_NO_COMPILED=1`` is not set, else CasADi's
virtual machine runs it; :func:`method` says which. ``docs/accuracy.md`` has the agreement with
``solve_ivp`` and with 100 times tighter tolerances.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

__all__ = ["available", "integrate_closed_loop", "method"]

_CACHE: dict = {}
_JIT_DIR: list[str] = []  # this process's folder of CasADi's JIT files (made on first use)


def _jit_dir() -> str:
    """A private temporary folder for CasADi's JIT sources and libraries, removed at exit.

    CasADi's shell compiler writes ``jit_tmp*.c`` and ``tmp_casadi_compiler_shell*.so`` into
    the working folder unless told a ``directory``, and removes them only when the compiled
    function is destroyed, which a cached function never is before the process ends: every
    ``--engine monolithic`` run left them in the user's folder."""
    if not _JIT_DIR:
        import atexit
        import shutil
        import tempfile

        d = tempfile.mkdtemp(prefix="ftcf-casadi-jit-")

        def remove() -> None:
            _CACHE.clear()  # CasADi writes into the folder as its functions go: first them
            shutil.rmtree(d, True)

        atexit.register(remove)
        _JIT_DIR.append(d)
    return _JIT_DIR[0] + os.sep


def _remove_jit_copies(folder: str) -> None:
    """Remove the copy of the generated C that CasADi 3.8's integrator also writes into the
    working folder (measured: ``jit_tmpXXXXXX.c`` in both, the ``directory`` compiled from;
    the working folder's copy is never removed). Only the files whose name is in
    ``folder``, this build's, are ours: another process's stay."""
    for name in os.listdir(folder):
        if name.startswith("jit_tmp") and name.endswith(".c") and os.path.isfile(name):
            try:
                os.remove(name)
            except OSError:
                pass


def _tidy(folder: Path) -> None:
    """Remove what a stored integrator does not need from its folder: the generated C and
    the object files (its library is linked by path; CasADi writes an empty ``jit_tmp*.c``
    there at each load, too)."""
    for f in folder.iterdir():
        if f.suffix in (".c", ".o"):
            try:
                f.unlink()
            except OSError:
                pass


def available() -> bool:
    """CasADi is importable (with CVODES): the oracle's default method can run."""
    try:
        import casadi  # noqa: F401
    except ImportError:
        return False
    return True


def _jit() -> bool:
    """Compile the graph: a C compiler is there and the compiled paths are not off."""
    from ftcf_fmu.fmu.native.compiled import compiled_disabled
    from ftcf_fmu.fmu.native.toolchain import _compiler

    return not compiled_disabled() and _compiler() is not None


def method() -> str:
    """What integrates the oracle's ODE here, as a run's record says it."""
    how = "JIT-compiled C" if _jit() else "CasADi's virtual machine"
    return f"cvodes (SUNDIALS CVODES through CasADi, Adams, Newton; {how})"


def _integrator(sc, t, rtol, atol, filter_atol):
    """The CasADi integrator for the structure of ``sc`` on the grid ``t``: cached in the
    process, and where its graph is JIT-compiled, on disk (:func:`_stored`), so the next
    process loads it in milliseconds instead of tracing and compiling it (about 1 s)."""
    from ftcf_fmu.core.law import law_size
    from ftcf_fmu.fmu.native.compiled import law_values

    prm, plant = sc.controller, sc.make_plant()
    n, g = prm.n, prm.g
    clip = sc.loop.u_max is not None
    kind = sc.reference.kind
    told = math.isfinite(prm.u_max)  # the law told an actuator limit (docs/law.md §8)
    jit = _jit()
    key = (n, g, plant.key, kind, clip, told, rtol, atol, filter_atol, t[0], t[-1], t.size, jit)
    if key in _CACHE:
        return _CACHE[key]
    size = law_size(n, g)
    c = np.ones(n + size)
    c[n : n + 2 * (n - 1)] = filter_atol / atol  # the filter states' own tolerance
    n_law, n_plant = law_values(prm).size, len(plant.values())
    folder = _stored(key) if jit else None
    F = _load(folder) if folder is not None else None
    if F is None:
        F = _build(type(plant), t, key, c, rtol, atol, folder)
        if folder is not None:
            _save(F, folder)
    _CACHE[key] = (F, c, n_law, n_plant)
    return _CACHE[key]


def _stored(key) -> Path | None:
    """The folder of the compiled integrator of ``key`` (made here, or None where the
    compiled cache cannot be written): the compiled cache's ``oracle/<digest>/``, by a
    digest of the key and of what the graph comes from (the law's, the plants' and the
    code generator's sources, CasADi's version). It holds ``oracle.casadi`` and the
    library it links to."""
    import hashlib

    from ftcf_fmu.fmu.native.compiled import _cache_dir, _digest

    digest = hashlib.sha256((repr(key) + _digest()).encode()).hexdigest()[:24]
    try:
        folder = _cache_dir() / "oracle" / digest
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:  # no cache folder to write: compile into the temporary one
        return None
    return folder


def _load(folder: Path):
    """The integrator saved in ``folder``, or None (none yet, or another CasADi's)."""
    import casadi as ca

    path = folder / "oracle.casadi"
    if not path.is_file():
        return None
    try:
        F = ca.Function.load(str(path))
    except RuntimeError:
        return None
    _tidy(folder)
    try:
        os.utime(folder)  # recently used: the last to be pruned
    except OSError:
        pass
    return F


def _save(F, folder: Path) -> None:
    """Save ``F`` (it links to its library in ``folder``), atomically: parallel processes
    may save the same one. One that cannot be saved costs the next process a compilation."""
    tmp = folder / f"oracle.{os.getpid()}.tmp"
    try:
        F.save(str(tmp))
        os.replace(tmp, folder / "oracle.casadi")
    except (OSError, RuntimeError):
        pass
    _tidy(folder)
    _prune(folder.parent)


#: The most compiled integrators kept (one per loop structure and time grid; a saved one
#: holds CasADi's graph, 0.4 to 24 MB measured, and links a library of about 40 kB); the
#: least recently used go first.
KEEP = 16


def _prune(oracle: Path) -> None:
    import shutil

    try:
        folders = sorted(
            (d for d in oracle.iterdir() if d.is_dir()), key=lambda d: d.stat().st_mtime
        )
    except OSError:
        return
    for d in folders[:-KEEP]:
        shutil.rmtree(d, ignore_errors=True)


def _build(plant_cls, t, key, c, rtol, atol, folder: Path | None):
    """Trace the closed loop of the structure ``key`` (:func:`_integrator`'s) into one
    CasADi graph and make its CVODES integrator; its JIT compiles into ``folder`` (kept:
    the saved integrator links to the library there) or, without one, into this process's
    temporary folder."""
    import casadi as ca

    from ftcf_fmu.fmu.native.codegen import loop_functions

    n, g, _, kind, clip, told = key[:6]
    jit = key[-1]
    # the loop's one description (ftcf_fmu.core.loop.closed_loop) traced
    rhs = loop_functions(plant_cls, n, g, kind, "loop", clip=clip, told=told)[0]
    n_law = rhs.size1_in(2)
    tt = ca.SX.sym("t")
    z = ca.SX.sym("z", c.size)
    p = ca.SX.sym("p", n_law + rhs.size1_in(3))
    ode = rhs(tt, z * ca.DM(c), p[:n_law], p[n_law:]) / ca.DM(c)
    opts = {
        "abstol": atol,
        "reltol": rtol,
        "linear_multistep_method": "adams",
        "nonlinear_solver_iteration": "newton",
        "max_num_steps": 1_000_000,
        # a failure is the caller's to report (it runs solve_ivp for the diagnosis):
        # no CasADi or SUNDIALS lines on stderr
        "show_eval_warnings": False,
        "disable_internal_warnings": True,
    }
    if jit:
        opts.update(
            jit=True,
            compiler="shell",
            jit_cleanup=False,  # this process's folder goes at exit (_jit_dir), after
            # CasADi's own removal would warn at its destructors, which run later
            jit_serialize="link",  # the saved integrator links to its library by path
            jit_options={
                "flags": ["-O2"],
                "verbose": False,
                "directory": _jit_dir() if folder is None else f"{folder}{os.sep}",
                "cleanup": False,
            },
        )
    F = ca.integrator(
        "oracle",
        "cvodes",
        {"t": tt, "x": z, "p": p, "ode": ode},
        float(t[0]),
        [float(v) for v in t[1:]],
        opts,
    )
    if jit:
        _remove_jit_copies(_JIT_DIR[0] if folder is None else str(folder))
    return F


def integrate_closed_loop(
    sc, t: np.ndarray, y0: np.ndarray, *, rtol: float, atol: float, filter_atol: float
) -> np.ndarray | None:
    """The closed loop's state at every ``t_k`` (shape (len(t), len(y0))), or None when
    CVODES stops (a non-finite state, too many steps): the caller then runs
    ``solve_ivp`` for its diagnosis and partial result."""
    from ftcf_fmu.fmu.native.compiled import law_values
    from ftcf_fmu.fmu.native.loops import loop_values

    F, c, n_law, n_plant = _integrator(sc, t, rtol, atol, filter_atol)
    p = np.concatenate(
        (law_values(sc.controller), loop_values(sc.make_plant(), sc.reference, sc.loop.u_max))
    )
    assert p.size == n_law + n_plant + 5
    try:
        res = F(x0=y0 / c, p=p)
    except RuntimeError:  # CVODES's failure (the message is on CasADi's stderr)
        return None
    Y = np.vstack((y0[None, :], np.array(res["xf"]).T * c[None, :]))
    return Y if np.all(np.isfinite(Y)) else None
