"""The co-simulation master's one stepping loop, in C or in Python.

:func:`~ftcf_fmu.engines.master_plan.call_plan` plans the calls of a
communication point (which gets and sets, in which order, into which columns of one row
buffer, and the sets whose values get noise or limits first); :func:`run_loop` makes
them for every point ``t_k = t0 + k h``, with each instance's doStep after them.

- In C (``c/master_loop.c``, compiled on first use like the engines' other loops): one
  call for the whole run (or one per progress chunk) over the FMUs' own function
  pointers, once fmpy has loaded and instantiated them.
- In Python, where there is no C compiler or ``FTCF_NO_COMPILED=1``: the same calls in the
  same order, through ctypes prototypes that take addresses.

Both make the same calls with the same arithmetic, so they record the same rows bit for
bit (``tests/test_master.py``). A Model Exchange instance is integrated between the
points in C (:mod:`ftcf_fmu.engines.me_stepper`), whose functions the C loop calls as a
co-simulation FMU's; where that integration is Python's (no compiler), a run with one
steps in Python.

Both write the :class:`Progress` block that the master's watchdog thread reads while a
call has not returned: the call in progress, the point and the rows recorded.
"""

from __future__ import annotations

import ctypes
import functools
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = ["LOOPS", "Progress", "c_loop_available", "run_loop"]

#: What :func:`run_loop` can run: the C loop, the Python loop.
LOOPS = ("c", "python")

_vp, _sz = ctypes.c_void_p, ctypes.c_size_t


class _Block(ctypes.Structure):
    """c/master_loop.c's ``ftcf_progress``."""

    _fields_ = [("call", ctypes.c_long), ("k", ctypes.c_long), ("rows", ctypes.c_long)]


class Progress:
    """Where the loop is, as the watchdog thread reads it while a call has not returned:
    ``call`` (the index of the call in progress: the plan's calls, then the instances'
    doSteps; -1 before the loop), ``k`` (the communication point), ``rows`` (recorded).

    The C loop writes them into ``block``; the Python loop writes ``k`` and ``rows``
    there too, and the call index into the list ``cur`` (a list store per call is half
    the cost of a ctypes field's)."""

    def __init__(self) -> None:
        self.block = _Block(call=-1, k=0, rows=0)
        self.cur = [-1]
        self.in_c = False

    @property
    def call(self) -> int:
        return self.block.call if self.in_c else self.cur[0]

    @property
    def k(self) -> int:
        return self.block.k

    @property
    def rows(self) -> int:
        return self.block.rows


class _Call(ctypes.Structure):
    _fields_ = [
        ("fn", _vp),
        ("c", _vp),
        ("vr", ctypes.POINTER(ctypes.c_uint)),
        ("n", ctypes.c_long),
        ("off", ctypes.c_long),
        ("period", ctypes.c_long),
        ("fmi3", ctypes.c_int),
        ("src", ctypes.c_long),
        ("noise", ctypes.POINTER(ctypes.POINTER(ctypes.c_double))),
        ("limited", ctypes.POINTER(ctypes.c_int)),
        ("lo", ctypes.POINTER(ctypes.c_double)),
        ("hi", ctypes.POINTER(ctypes.c_double)),
    ]


class _DoStep(ctypes.Structure):
    _fields_ = [("fn", _vp), ("c", _vp), ("period", ctypes.c_long), ("fmi3", ctypes.c_int)]


def _build(out_dir: Path) -> Path:
    from ftcf_fmu.compiled.cache import _compile_shared

    src = Path(__file__).parent / "c" / "master_loop.c"
    return _compile_shared(src, Path(out_dir) / "libftcf_master_loop.so", "-ffp-contract=off")


class _CompiledLoop:
    def __init__(self, library: Path) -> None:
        self._lib = ctypes.CDLL(str(library))
        self.fn = self._lib.ftcf_master_loop
        self.fn.restype = ctypes.c_int
        lng, dbl = ctypes.c_long, ctypes.c_double
        self.fn.argtypes = [_vp, lng, _vp, lng, _vp, lng, _vp, dbl, dbl, lng, lng, lng, _vp]


def _compiled() -> _CompiledLoop | None:
    from ftcf_fmu.compiled.cache import _loaded

    return _loaded("ftcf_master_loop", _build, _CompiledLoop)


def c_loop_available() -> bool:
    """Whether the C loop can run here (built on first use: a C compiler, and not
    ``FTCF_NO_COMPILED=1``)."""
    return _compiled() is not None


def _functions(i) -> tuple[int, int, int, int, int] | None:
    """``(component, get, set, doStep, fmi3)``: an instance's own functions, or None for
    one that has none to give (a Model Exchange FMU integrated in Python)."""
    if not hasattr(i.fmu, "dll"):  # behind its adapter: me_slave.MESlave
        # integrated in C (me_stepper.c) where it can be: its stepper's functions
        stepper = getattr(i.fmu, "stepper", None)
        return None if stepper is None else stepper.functions
    dll, c = i.fmu.dll, i.fmu.component
    v = "fmi3" if i.fmi3 else "fmi2"
    real = "Float64" if i.fmi3 else "Real"
    names = (f"{v}Get{real}", f"{v}Set{real}", f"{v}DoStep")
    addr = [ctypes.cast(getattr(dll, n), _vp).value for n in names]
    c = c.value if isinstance(c, ctypes.c_void_p) else c
    return (c, *addr, int(i.fmi3))


def run_loop(
    inst: dict,
    plan: list,
    transforms: dict,
    periods: dict[str, int],
    data: np.ndarray,
    *,
    t0: float,
    h: float,
    prog: Progress,
    progress: Callable[[int, int], None] | None = None,
    loop: str | None = None,
) -> tuple[str, tuple[int, int] | None]:
    """Make the planned calls of every point into ``data`` (a row a point).

    ``plan``: ``(instance, "fmi2GetReal" | "fmi2SetReal", value references, first
    column)`` in call order; ``transforms``: call index -> ``(source column, own column,
    noise arrays, limits)``; ``periods``: instance -> steps. ``loop``: ``"c"``,
    ``"python"`` or None (C where it can run). Returns which loop ran and, if a call
    returned a status > 1, ``(call index, status)`` (``prog`` says at which point),
    else None.
    """
    fns = {name: _functions(i) for name, i in inst.items()}
    compiled = None
    if loop != "python" and all(f is not None for f in fns.values()):
        compiled = _compiled()
    if loop == "c" and compiled is None:
        from ftcf_fmu.errors import FtcfError

        raise FtcfError("the master's C loop cannot run here (a C compiler, no Model Exchange)")
    if compiled is not None:
        return "c", _run_c(compiled, fns, plan, transforms, periods, data, t0, h, prog, progress)
    return "python", _run_python(inst, plan, transforms, periods, data, t0, h, prog, progress)


def _chunks(steps: int, progress) -> list[tuple[int, int]]:
    if progress is None:
        return [(0, steps + 1)]
    size = max(1, (steps + 1) // 100)
    return [(k, min(k + size, steps + 1)) for k in range(0, steps + 1, size)]


def _run_c(compiled, fns, plan, transforms, periods, data, t0, h, prog, progress):
    keep = []  # every array the structures point into, alive for the call

    def arr(ctype, values):
        a = (ctype * max(len(values), 1))(*values)
        keep.append(a)
        return a

    calls = (_Call * max(len(plan), 1))()
    for j, (iname, fn, vrs, off) in enumerate(plan):
        c, get, set_, _, fmi3 = fns[iname]
        cl = calls[j]
        cl.fn, cl.c, cl.fmi3 = (get if fn == "fmi2GetReal" else set_), c, fmi3
        cl.vr, cl.n, cl.off = arr(ctypes.c_uint, vrs), len(vrs), off
        cl.period, cl.src = periods.get(iname, 1), -1
        if j in transforms:
            src, _, noise, limits = transforms[j]
            cl.src = src
            ptrs = []
            for z in noise:
                if z is None:
                    ptrs.append(None)
                    continue
                z = np.ascontiguousarray(z, dtype=float)
                keep.append(z)
                ptrs.append(z.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
            cl.noise = arr(ctypes.POINTER(ctypes.c_double), ptrs)
            cl.limited = arr(ctypes.c_int, [int(lim is not None) for lim in limits])
            cl.lo = arr(ctypes.c_double, [lim[0] if lim else 0.0 for lim in limits])
            cl.hi = arr(ctypes.c_double, [lim[1] if lim else 0.0 for lim in limits])
    dosteps = (_DoStep * len(fns))()
    for s, (name, (c, _, _, step, fmi3)) in zip(dosteps, fns.items(), strict=True):
        s.fn, s.c, s.period, s.fmi3 = step, c, periods.get(name, 1), fmi3
    width = data.shape[1]
    row = np.zeros(width)
    steps = len(data) - 1
    prog.in_c = True
    for k0, k1 in _chunks(steps, progress):
        r = compiled.fn(
            ctypes.addressof(calls),
            len(plan),
            ctypes.addressof(dosteps),
            len(dosteps),
            row.ctypes.data,
            width,
            data.ctypes.data,
            t0,
            h,
            k0,
            k1,
            steps,
            ctypes.addressof(prog.block),
        )
        if r > 1:
            return prog.call, r
        if progress is not None:
            progress(min(k1, steps), steps)
    return None


def _bind(inst, plan, rowbuf):
    """The calls of ``plan`` bound to the FMUs' own fmi2 functions through ctypes
    prototypes that take addresses (functools.partial: no Python-level work per
    argument per step), reading into and setting from ``rowbuf``: ``(calls, doSteps,
    arrays to keep alive)``."""
    vp, sz = ctypes.c_void_p, ctypes.c_size_t
    get_proto = ctypes.CFUNCTYPE(ctypes.c_int, vp, vp, sz, vp)
    step_proto = ctypes.CFUNCTYPE(ctypes.c_int, vp, ctypes.c_double, ctypes.c_double, ctypes.c_int)
    raw = {}
    for name, i in inst.items():
        if i.adapted:  # its own binding of its getter, setter and doStep
            raw[name] = (i.fmu.bind_get, i.fmu.bind_set, i.fmu.bind_step())
            continue
        dll, c = i.fmu.dll, i.fmu.component
        g, st = get_proto(("fmi2GetReal", dll)), get_proto(("fmi2SetReal", dll))
        raw[name] = (
            functools.partial(functools.partial, g, c),
            functools.partial(functools.partial, st, c),
            functools.partial(step_proto(("fmi2DoStep", dll)), c),
        )
    keep = []
    at = ctypes.addressof(rowbuf)
    seq = []
    for iname, fn, vrs, off in plan:
        a = (ctypes.c_uint * len(vrs))(*vrs)
        keep.append(a)
        bind = raw[iname][0] if fn == "fmi2GetReal" else raw[iname][1]
        seq.append(bind(ctypes.addressof(a), len(vrs), at + off * 8))
    return seq, [raw[n][2] for n in inst], keep


def _transform(tf, rowbuf, k: int) -> None:
    """A set's own columns: the source value plus the noise of point k, clipped by
    :data:`ftcf_fmu.core.ops.CLIP_RULE`, as ``transform`` in c/master_loop.c."""
    src, dst, noise, limits = tf
    for m in range(len(noise)):
        v = rowbuf[src + m]
        if noise[m] is not None:
            v += noise[m][k]
        if limits[m] is not None:
            lo, hi = limits[m]
            v = lo if v < lo else (hi if v > hi else v + 0.0)
        rowbuf[dst + m] = v


def _run_python(inst, plan, transforms, periods, data, t0, h, prog, progress):
    """The loop of ``c/master_loop.c``, call for call, in Python."""
    width = data.shape[1]
    rowbuf = (ctypes.c_double * width)()
    seq, dosteps, keep = _bind(inst, plan, rowbuf)  # noqa: F841 (keep: alive for the loop)
    steps = len(data) - 1
    at, base, row = ctypes.addressof(rowbuf), data.ctypes.data, width * 8
    # The calls due at point k are those of due[k % cycle] (an instance of period N is
    # due where N divides k): the same calls the C loop's k % period test leaves.
    cycle = math.lcm(*(periods.get(name, 1) for name in inst))
    n_calls = len(seq)
    due, due_steps = [], []
    for r in range(cycle):
        due.append(
            [
                (j, fn, transforms.get(j))
                for j, (fn, p) in enumerate(zip(seq, plan, strict=True))
                if r % periods.get(p[0], 1) == 0
            ]
        )
        due_steps.append(
            [
                (n_calls + j, fn, h * periods.get(name, 1))
                for j, (fn, name) in enumerate(zip(dosteps, inst, strict=True))
                if r % periods.get(name, 1) == 0
            ]
        )
    cur, block = prog.cur, prog.block
    for k in range(steps + 1):
        t = t0 + k * h
        block.k = k
        for j, fn, tf in due[k % cycle]:
            if tf is not None:
                _transform(tf, rowbuf, k)
            cur[0] = j
            r = fn()
            if r > 1:
                return j, r
        ctypes.memmove(base + k * row, at, row)
        block.rows = k + 1
        if k == steps:
            break
        for j, fn, hj in due_steps[k % cycle]:
            cur[0] = j
            r = fn(t, hj, 1)
            if r > 1:
                return j, r
        if progress is not None:
            progress(k + 1, steps)
    return None
