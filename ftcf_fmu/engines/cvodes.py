"""The monolithic oracle's ODE integrated by SUNDIALS CVODES through CasADi, no Python in
the step loop.

The closed loop ``y = [x, s]`` is the same one :func:`ftcf_fmu.engines.monolithic.
closed_loop_rhs` evaluates, written as one CasADi graph from the functions the native
FMUs are generated from (:mod:`ftcf_fmu.fmu.native.codegen`: the law's ``rhs``, the
plant's ``rhs``, the reference), with the loop's saturation; its parameters are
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
        atexit.register(shutil.rmtree, d, True)
        _JIT_DIR.append(d)
    return _JIT_DIR[0] + os.sep


def _remove_jit_copies() -> None:
    """Remove the copy of the generated C that CasADi 3.8's integrator also writes into the
    working folder (measured: ``jit_tmpXXXXXX.c`` in both, the ``directory`` compiled from;
    the working folder's copy is never removed). Only the files whose name is in this
    process's private folder are ours: another process's stay."""
    if not _JIT_DIR:
        return
    for name in os.listdir(_JIT_DIR[0]):
        if name.startswith("jit_tmp") and name.endswith(".c") and os.path.isfile(name):
            try:
                os.remove(name)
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
    """The CasADi integrator for the structure of ``sc`` on the grid ``t`` (cached)."""
    import casadi as ca

    from ftcf_fmu.core.reference import REFERENCE_KINDS
    from ftcf_fmu.fmu.native.codegen import (
        controller_functions,
        plant_functions,
        reference_functions,
    )

    prm, plant = sc.controller, sc.make_plant()
    n, g = prm.n, prm.g
    clip = sc.loop.u_max is not None
    kind = REFERENCE_KINDS.index(sc.reference.kind)
    told = math.isfinite(prm.u_max)  # the law told an actuator limit (docs/law.md §8)
    jit = _jit()
    key = (n, g, plant.key, kind, clip, told, rtol, atol, filter_atol, t[0], t[-1], t.size, jit)
    if key in _CACHE:
        return _CACHE[key]
    rhs = controller_functions(n, g, "law", saturation=told)[0]
    prhs = plant_functions(type(plant), "plant")[0]
    reff = reference_functions("ref")[kind]
    size = 2 * (n - 1) + 2 * n + n * g
    c = np.ones(n + size)
    c[n : n + 2 * (n - 1)] = filter_atol / atol  # the filter states' own tolerance
    n_law, n_plant = rhs.size1_in(4), prhs.size1_in(4)
    tt = ca.SX.sym("t")
    z = ca.SX.sym("z", n + size)
    p = ca.SX.sym("p", n_law + n_plant + 4 + 1)
    law_p, plant_p = p[:n_law], p[n_law : n_law + n_plant]
    ref_p, u_max = p[n_law + n_plant : n_law + n_plant + 4], p[-1]
    y = z * ca.DM(c)
    xd, xd_dot = reff(tt, ref_p)
    ds, out = rhs(y[n:], y[:n], xd, xd_dot, law_p)
    u = ca.fmin(ca.fmax(out[0], -u_max), u_max) if clip else out[0]
    dx = prhs(tt, y[:n], u, ca.DM.zeros(n), plant_p)
    ode = ca.vertcat(dx, ds) / ca.DM(c)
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
            jit_options={
                "flags": ["-O2"],
                "verbose": False,
                "directory": _jit_dir(),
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
    if "jit" in opts:
        _remove_jit_copies()
    _CACHE[key] = (F, c, n_law, n_plant)
    return _CACHE[key]


def integrate_closed_loop(
    sc, t: np.ndarray, y0: np.ndarray, *, rtol: float, atol: float, filter_atol: float
) -> np.ndarray | None:
    """The closed loop's state at every ``t_k`` (shape (len(t), len(y0))), or None when
    CVODES stops (a non-finite state, too many steps): the caller then runs
    ``solve_ivp`` for its diagnosis and partial result."""
    from ftcf_fmu.fmu.native.compiled import law_values

    F, c, n_law, n_plant = _integrator(sc, t, rtol, atol, filter_atol)
    r = sc.reference
    plant = sc.make_plant()
    u_max = sc.loop.u_max if sc.loop.u_max is not None else 0.0
    p = np.concatenate(
        (
            law_values(sc.controller),
            np.array(plant.values(), dtype=float),
            [r.amplitude, r.frequency, r.phase, r.offset],
            [u_max],
        )
    )
    assert p.size == n_law + n_plant + 5
    try:
        res = F(x0=y0 / c, p=p)
    except RuntimeError:  # CVODES's failure (the message is on CasADi's stderr)
        return None
    Y = np.vstack((y0[None, :], np.array(res["xf"]).T * c[None, :]))
    return Y if np.all(np.isfinite(Y)) else None
