"""The sampled loop, once: :func:`run`, in C (``c/kernel.c``) or in Python.

A *plan* is the calls of one communication point ``t_k = t0 + k h``: which gets and
sets, in which order, into which columns of one row buffer, and the sets whose values
get noise or limits first (``transforms``); every instance's doStep follows, each
instance due every ``periods[name]`` points; a *guard* (optional) names the columns that
must be finite and the one whose magnitude must stay within a limit. Two loops make
those calls:

- in C (``c/kernel.c``, compiled on first use like the engines' other
  loops): one call for the whole run (or one per progress chunk) over the components'
  function pointers: the FMUs' own, once fmpy has loaded and instantiated them (the
  master, :mod:`ftcf_fmu.engines.master_plan`'s plan), a Model Exchange FMU's C stepper
  (:mod:`ftcf_fmu.engines.me_stepper`), or the generated law, plant and reference
  (``c/components.c``: the sampled engine, :mod:`ftcf_fmu.engines.sampled`);
- in Python, where there is no C compiler, ``FTCF_NO_COMPILED=1``, or a
  component is Python's (a baseline controller, numpy's law): the same calls in the same
  order with the same arithmetic, through ctypes prototypes that take addresses for an
  FMU and through the component's own binding for a Python one (``bind``, as
  :mod:`ftcf_fmu.engines.sampled`'s components give).

Both write the :class:`Progress` block that the master's watchdog thread reads while a
call has not returned: the call in progress, the point and the rows recorded.
"""

from __future__ import annotations

import ctypes
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ftcf_fmu.compiled.cache import _compile_shared, _loaded
from ftcf_fmu.core.loop import wiring
from ftcf_fmu.errors import FtcfError

__all__ = [
    "ABOVE_LIMIT",
    "LOOPS",
    "NOT_FINITE",
    "Guard",
    "Progress",
    "c_calls",
    "c_loop_available",
    "fmu_binder",
    "fmu_functions",
    "run",
    "run_loop",
    "transform",
    "wiring_plan",
]

#: What :func:`run_loop` can run: the C loop, the Python loop.
LOOPS = ("c", "python")
#: The guard's codes (c/kernel.c): a column not finite, the limited column above its limit.
NOT_FINITE, ABOVE_LIMIT = -1, -2

_vp, _sz = ctypes.c_void_p, ctypes.c_size_t


@dataclass(frozen=True)
class Guard:
    """What every point must satisfy before it is recorded: the ``finite`` columns
    finite, ``|row[limit_col]| <= limit`` (``limit_col`` None: no limit)."""

    finite: tuple[int, ...] = ()
    limit_col: int | None = None
    limit: float = 0.0


class _Block(ctypes.Structure):
    """c/kernel.c's ``ftcf_progress``."""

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


class _Guard(ctypes.Structure):
    _fields_ = [
        ("finite", ctypes.POINTER(ctypes.c_long)),
        ("n_finite", ctypes.c_long),
        ("limit_col", ctypes.c_long),
        ("limit", ctypes.c_double),
    ]


def _build(out_dir: Path) -> Path:

    src = Path(__file__).parent / "c" / "kernel.c"
    return _compile_shared(src, Path(out_dir) / "libftcf_kernel.so", "-ffp-contract=off")


class _CompiledLoop:
    def __init__(self, library: Path) -> None:
        self._lib = ctypes.CDLL(str(library))
        self.fn = self._lib.ftcf_kernel
        self.fn.restype = ctypes.c_int
        lng, dbl = ctypes.c_long, ctypes.c_double
        self.fn.argtypes = [_vp, lng, _vp, lng, _vp, _vp, lng, _vp, dbl, dbl, lng, lng, lng, _vp]


def _compiled() -> _CompiledLoop | None:

    return _loaded("ftcf_kernel", _build, _CompiledLoop)


def c_loop_available() -> bool:
    """Whether the C loop can run here (built on first use: a C compiler, and not
    ``FTCF_NO_COMPILED=1``)."""
    return _compiled() is not None


def fmu_functions(fmu, fmi3: bool) -> tuple[int, int, int, int, int] | None:
    """``(component, get, set, doStep, fmi3)``: an instantiated FMU's own functions
    (fmpy's ``FMU2Slave``, :class:`~ftcf_fmu.engines.fmi3.Fmi3AsFmi2` if ``fmi3``), a
    Model Exchange FMU's C stepper's, or None for one that has none to give (a Model
    Exchange FMU integrated in Python)."""
    if not hasattr(fmu, "dll"):  # behind its adapter: me_slave.MESlave
        # integrated in C (me_stepper.c) where it can be: its stepper's functions
        stepper = getattr(fmu, "stepper", None)
        return None if stepper is None else stepper.functions
    dll, c = fmu.dll, fmu.component
    v = "fmi3" if fmi3 else "fmi2"
    real = "Float64" if fmi3 else "Real"
    names = (f"{v}Get{real}", f"{v}Set{real}", f"{v}DoStep")
    addr = [ctypes.cast(getattr(dll, n), _vp).value for n in names]
    c = c.value if isinstance(c, ctypes.c_void_p) else c
    return (c, *addr, int(fmi3))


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
    """The master's run: the planned calls of every point over the FMU instances
    ``inst`` into ``data`` (a row a point).

    ``plan``: ``(instance, "fmi2GetReal" | "fmi2SetReal", value references, first
    column)`` in call order; ``transforms``: call index -> ``(source column, own column,
    noise arrays, limits)``; ``periods``: instance -> steps. ``loop``: ``"c"``,
    ``"python"`` or None (C where it can run). Returns which loop ran and, if a call
    returned a status > 1, ``(call index, status)`` (``prog`` says at which point),
    else None.
    """
    fns = {name: fmu_functions(i.fmu, i.fmi3) for name, i in inst.items()}
    compiled = None
    if loop != "python" and all(f is not None for f in fns.values()):
        compiled = _compiled()
    if loop == "c" and compiled is None:
        raise FtcfError("the master's C loop cannot run here (a C compiler, no Model Exchange)")
    kw = dict(t0=t0, h=h, prog=prog, progress=progress)
    if compiled is not None:
        return "c", run(fns, plan, transforms, periods, data, in_c=True, **kw)
    binders = {name: fmu_binder(i.fmu, adapted=i.adapted) for name, i in inst.items()}
    return "python", run(binders, plan, transforms, periods, data, in_c=False, **kw)


def wiring_plan(
    vrs: dict, *, extra: dict | None = None, u_max: float | None = None, noise=None
) -> tuple[list, dict, dict, int]:
    """The calls that connect the closed loop's parts once, made from its wiring
    (:func:`ftcf_fmu.core.loop.wiring`): for each part its links feed, in the order of
    its first link, a get of every source part not yet read (its linked outputs, then
    ``extra``'s values read with them) and one set of all its linked inputs, with the
    loop's noise and clip as that set's transform.

    Parameters
    ----------
    vrs : dict
        ``(part, name) -> value references`` of every output and input of the wiring.
    extra : dict, optional
        ``(part, name) -> value references`` read after that output in its get (what a
        record wants of the part besides the wiring).
    u_max : float, optional
        The loop's actuator limit: a clipped link's values are clipped to it.
    noise : dict, optional
        ``(part, name) -> arrays`` of an input's measurement noise, one array a value
        (one element a point) added to it before it is set.

    Returns
    -------
    plan, transforms, columns, width
        The plan and its transforms (:func:`run`'s), the first column of every output
        as read and of every input as set (after its transform), the row's width.
    """
    links, extra, noise = wiring(), extra or {}, noise or {}
    plan, transforms, columns, col = [], {}, {}, 0
    for target in dict.fromkeys(link.target[0] for link in links):
        mine = [link for link in links if link.target[0] == target]
        for part in dict.fromkeys(link.source[0] for link in mine):
            outs = [lk.source for lk in mine if lk.source[0] == part and lk.source not in columns]
            refs: list = []
            for out in dict.fromkeys(outs):
                columns[out] = col + len(refs)
                refs += list(vrs[out])
            more = [v for out in dict.fromkeys(outs) for v in extra.get(out, ())]
            if refs:
                plan.append((part, "fmi2GetReal", refs + more, col))
                col += len(refs) + len(more)
        refs, z, limits, at = [], [], [], columns[mine[0].source]
        for link in mine:  # one set reads its values from consecutive columns
            if columns[link.source] != at:
                raise ValueError(f"{link.source} is not read next to the other inputs of {target}")
            k = len(vrs[link.target])
            refs += list(vrs[link.target])
            z += list(noise.get(link.target, [None] * k))
            limits += [(-u_max, u_max) if link.clipped and u_max is not None else None] * k
            at += len(vrs[link.source])
        off = columns[mine[0].source]
        if any(v is not None for v in z + limits):  # its own columns: noise, clip
            transforms[len(plan)], off = (off, col, z, limits), col
            col += len(refs)
        for i, link in enumerate(mine):
            columns[link.target] = off + sum(len(vrs[lk.target]) for lk in mine[:i])
        plan.append((target, "fmi2SetReal", refs, off))
    return plan, transforms, columns, col


def _chunks(steps: int, progress) -> list[tuple[int, int]]:
    if progress is None:
        return [(0, steps + 1)]
    size = max(1, (steps + 1) // 100)
    return [(k, min(k + size, steps + 1)) for k in range(0, steps + 1, size)]


def c_calls(fns, plan, transforms, periods, keep):
    """c/kernel.c's ``ftcf_call`` array of ``plan`` and ``ftcf_do_step`` array of
    ``fns``; ``keep`` gets every array they point into."""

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
    return calls, dosteps


def run(
    parts: dict,
    plan: list,
    transforms: dict,
    periods: dict[str, int],
    data: np.ndarray,
    *,
    in_c: bool,
    t0: float,
    h: float,
    prog: Progress,
    progress: Callable[[int, int], None] | None = None,
    guard: Guard | None = None,
    row: np.ndarray | None = None,
) -> tuple[int, int] | None:
    """The plan's calls at every point ``t0 + k h`` into ``data`` (a row a point).

    Parameters
    ----------
    parts : dict
        Instance -> its functions: ``(component, get, set, doStep, fmi3)`` addresses for
        the kernel in C (``in_c``, ``c/kernel.c``), or ``bind(rowbuf, row) -> (get, set,
        doStep)`` for its Python loop (:func:`fmu_binder` for an FMU, a Python
        component's ``bind``, engines/sampled.py).
    plan, transforms, periods
        The calls of a point (``(instance, "fmi2GetReal" | "fmi2SetReal", value
        references, first column)``), the sets' transforms (call index -> ``(source
        column, own column, noise arrays, limits)``), each instance's period in points.
    row : array, optional
        The row buffer's copy: the failed point's values after a failure.

    Returns
    -------
    None, or ``(call index, status)`` of the call that failed (the call index -1 and
    :data:`NOT_FINITE` or :data:`ABOVE_LIMIT` for the guard).
    """
    args = (parts, plan, transforms, periods, data, t0, h, prog, progress, guard, row)
    return _run_c(*args) if in_c else _run_python(*args)


def _run_c(fns, plan, transforms, periods, data, t0, h, prog, progress, guard, row):
    """:func:`run` in C (``c/kernel.c``)."""
    compiled = _compiled()
    if compiled is None:
        raise FtcfError("the C kernel cannot run here (no C compiler, or FTCF_NO_COMPILED=1)")
    keep = []  # every array the structures point into, alive for the call
    calls, dosteps = c_calls(fns, plan, transforms, periods, keep)
    g = None
    if guard is not None:
        lim = -1 if guard.limit_col is None else guard.limit_col
        finite = (ctypes.c_long * max(len(guard.finite), 1))(*guard.finite)
        keep.append(finite)
        g = _Guard(finite, len(guard.finite), lim, guard.limit)
    width = data.shape[1]
    row = np.zeros(width) if row is None else row
    steps = len(data) - 1
    prog.in_c = True
    for k0, k1 in _chunks(steps, progress):
        r = compiled.fn(
            ctypes.addressof(calls),
            len(plan),
            ctypes.addressof(dosteps),
            len(dosteps),
            None if g is None else ctypes.addressof(g),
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
        if r < 0:
            return -1, r
        if r > 1:
            return prog.call, r
        if progress is not None:
            progress(min(k1, steps), steps)
    return None


def fmu_binder(fmu, *, adapted: bool):
    """An instantiated FMU's binding for :func:`run`'s Python loop: ``bind(rowbuf, row) -> (get,
    set, doStep)``, ``get(vrs, off)`` and ``set(vrs, off)`` the FMU's own fmi2 functions
    through ctypes prototypes that take addresses (functools.partial: no Python-level
    work per argument per step), reading into and setting from ``rowbuf``."""
    vp, sz = ctypes.c_void_p, ctypes.c_size_t
    get_proto = ctypes.CFUNCTYPE(ctypes.c_int, vp, vp, sz, vp)
    step_proto = ctypes.CFUNCTYPE(ctypes.c_int, vp, ctypes.c_double, ctypes.c_double, ctypes.c_int)
    if adapted:  # its own binding of its getter, setter and doStep (FMI 3.0, ME)
        raw = (fmu.bind_get, fmu.bind_set, fmu.bind_step())
    else:
        dll, c = fmu.dll, fmu.component
        g, st = get_proto(("fmi2GetReal", dll)), get_proto(("fmi2SetReal", dll))
        raw = (
            functools.partial(functools.partial, g, c),
            functools.partial(functools.partial, st, c),
            functools.partial(step_proto(("fmi2DoStep", dll)), c),
        )

    def bind(rowbuf, row):
        at, keep = ctypes.addressof(rowbuf), []

        def by_address(fn):
            def call(vrs, off):
                a = (ctypes.c_uint * len(vrs))(*vrs)
                keep.append(a)
                return fn(ctypes.addressof(a), len(vrs), at + off * 8)

            return call

        return by_address(raw[0]), by_address(raw[1]), raw[2]

    return bind


def transform(tf, rowbuf, k: int) -> None:
    """A set's own columns: the source value plus the noise of point k, clipped by
    :data:`ftcf_fmu.core.ops.CLIP_RULE`, as ``ftcf_transform`` in c/loop.h."""
    src, dst, noise, limits = tf
    for m in range(len(noise)):
        v = rowbuf[src + m]
        if noise[m] is not None:
            v += noise[m][k]
        if limits[m] is not None:
            lo, hi = limits[m]
            v = lo if v < lo else (hi if v > hi else v + 0.0)
        rowbuf[dst + m] = v


def _due(seq, dosteps, plan, names, periods, transforms, h):
    """``(cycle, due, due_steps)``: the calls due at point k are those of
    ``due[k % cycle]`` (an instance of period N is due where N divides k), the same calls
    the C loop's ``k % period`` test leaves; likewise its doSteps, each with its step."""
    cycle = math.lcm(*(periods.get(name, 1) for name in names))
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
                (len(seq) + j, fn, h * periods.get(name, 1))
                for j, (fn, name) in enumerate(zip(dosteps, names, strict=True))
                if r % periods.get(name, 1) == 0
            ]
        )
    return cycle, due, due_steps


def _run_python(binders, plan, transforms, periods, data, t0, h, prog, progress, guard, row):
    """:func:`run` in Python: the loop of ``c/kernel.c``, call for call."""
    width = data.shape[1]
    rowbuf = (ctypes.c_double * width)()
    view = np.ctypeslib.as_array(rowbuf)
    bound = {name: b(rowbuf, view) for name, b in binders.items()}
    seq = [
        bound[iname][0 if fn == "fmi2GetReal" else 1](list(vrs), off)
        for iname, fn, vrs, off in plan
    ]
    dosteps = [bound[name][2] for name in binders]
    steps = len(data) - 1
    cycle, due, due_steps = _due(seq, dosteps, plan, list(binders), periods, transforms, h)
    finite = () if guard is None else guard.finite
    limit_col = None if guard is None else guard.limit_col
    limit = 0.0 if guard is None else guard.limit
    isfinite = math.isfinite
    cur, block = prog.cur, prog.block
    failed = None
    for k in range(steps + 1):
        t = t0 + k * h
        block.k = k
        for j, fn, tf in due[k % cycle]:
            if tf is not None:
                transform(tf, rowbuf, k)
            cur[0] = j
            r = fn()
            if r > 1:
                failed = j, r
                break
        if failed is None:  # the guard (Guard.check, inline)
            for c in finite:
                if not isfinite(rowbuf[c]):
                    failed = -1, NOT_FINITE
                    break
            else:
                if limit_col is not None and abs(rowbuf[limit_col]) > limit:
                    failed = -1, ABOVE_LIMIT
        if failed is not None:
            break
        data[k] = view
        block.rows = k + 1
        if k == steps:
            break
        for j, fn, hj in due_steps[k % cycle]:
            cur[0] = j
            r = fn(t, hj, 1)
            if r > 1:
                failed = j, r
                break
        if failed is not None:
            break
        if progress is not None:
            progress(k + 1, steps)
    if row is not None:
        row[:] = view
    return failed
