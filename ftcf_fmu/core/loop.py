"""The continuous closed loop and its fixed step, each written once.

Every in-process engine of the continuous loop derives from these two functions; the
engines differ only in how they step or integrate it:

- the monolithic oracle's ``solve_ivp`` right-hand side
  (:func:`ftcf_fmu.engines.monolithic.closed_loop_rhs`) and the batch path's numpy
  pass call :func:`closed_loop` on float arrays, the batch with :func:`rk4_step`;
- the code generator (:func:`ftcf_fmu.compiled.codegen.loop_functions`) traces the
  same two on CasADi symbols into C: the right-hand side that the oracle's CVODE
  integrates (``c/me_driver.c``, :mod:`ftcf_fmu.engines.monolithic`) and the batch
  loop's step, which ``c/batch_loop.c`` only calls and records.

Both work on floats, numpy arrays (with leading batch axes) and CasADi symbols: they use
arithmetic and the callables they are given, nothing else. :func:`wiring` reads the
loop's connections off :func:`closed_loop` (one call with stand-ins): the engines that
connect the loop's parts as components, the kernel's plan (the sampled engine) and the
Model Exchange engine's, are made from it.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["Link", "closed_loop", "rk4_step", "wiring"]


def rk4_step(f, t, x, dt, k1=None):
    """One classical Runge-Kutta step of ``x' = f(t, x)`` from ``t`` over ``dt``.

    ``k1``, if given, is ``f(t, x)`` already evaluated (the first stage is not evaluated
    again). The plants' :meth:`~plants.base.Plant.hold_step`, the law's hold step
    (:func:`ftcf_fmu.core.law.hold_step`), the batch path and its generated C, and the
    Model Exchange plant adapter's step are this function.
    """
    if k1 is None:
        k1 = f(t, x)
    k2 = f(t + 0.5 * dt, x + 0.5 * dt * k1)
    k3 = f(t + 0.5 * dt, x + 0.5 * dt * k2)
    k4 = f(t + dt, x + dt * k3)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def closed_loop(t, x, s, *, law, plant, reference, clip):
    """The closed loop's derivatives at ``t``: plant state ``x``, controller state ``s``.

    Parameters
    ----------
    t : float or symbol
    x, s : array or symbols
        The plant's state and the law's flat state (docs/law.md §7).
    law : callable
        ``law(s, x, xd, xd_dot) -> (u, ds, out)``: the law's right-hand side, eqs.
        (10)-(30) (:meth:`~ftcf_fmu.core.law.Law.rhs`), ``out`` whatever the caller's law
        reports with ``u``.
    plant : callable
        ``plant(t, x, u) -> dx``: the plant's right-hand side with the actuator's ``u``.
    reference : callable
        ``reference(t) -> (xd, xd_dot)``.
    clip : callable
        The loop's actuator limit on ``u`` (:meth:`ftcf_fmu.scenario.Loop.clip`), or the
        identity.

    Returns
    -------
    dx, ds, u, out
        The plant's and the law's derivatives, the ``u`` the plant receives (clipped) and
        the law's ``out``.
    """
    xd, xd_dot = reference(t)
    u, ds, out = law(s, x, xd, xd_dot)
    u = clip(u)
    return plant(t, x, u), ds, u, out


class Link(NamedTuple):
    """One connection of the closed loop: ``source``'s output into ``target``'s input,
    each ``(part, name)``; ``clipped``: through the loop's actuator clip."""

    source: tuple[str, str]
    target: tuple[str, str]
    clipped: bool = False


def wiring() -> tuple[Link, ...]:
    """The closed loop's connections, read off :func:`closed_loop` by calling it once with
    stand-ins that note which output each of its calls is given: the plant's ``x`` and
    the reference's ``xd``, ``xd_dot`` into the law's inputs of those names (``law``'s
    parameters), the law's ``u`` through ``clip`` into the plant's ``u``, in the order
    :func:`closed_loop` makes them (the law's inputs before its output is read:
    Gauss-Seidel)."""
    links: list[Link] = []

    def law(s, x, xd, xd_dot):
        for name, source in (("x", x), ("xd", xd), ("xd_dot", xd_dot)):
            links.append(Link(source, ("controller", name)))
        return ("controller", "u"), None, None

    def plant(t, x, u):
        clipped = isinstance(u, _Clipped)
        links.append(Link(u.source if clipped else u, ("plant", "u"), clipped))

    def reference(t):
        return ("reference", "xd"), ("reference", "xd_dot")

    x = ("plant", "x")
    closed_loop(None, x, None, law=law, plant=plant, reference=reference, clip=_Clipped)
    return tuple(links)


class _Clipped(NamedTuple):
    """:func:`wiring`'s stand-in for a clipped value."""

    source: tuple[str, str]
