"""The co-simulation master's plan: which values go where, in which order, through
which FMI calls (:class:`~ftcf_fmu.engines.master.Master`'s, made once before a run).

- :func:`plan_transfers` checks the wiring (every connection between an output and an
  input that exist, every input driven once or given a start value, every recorded
  variable there) and orders the transfers: Jacobi as given, Gauss-Seidel so that an
  output is read after the inputs it depends on (:func:`gauss_seidel_order`);
- :func:`call_plan` turns them into the calls of one communication point, the columns
  of the row buffer they read and write, and the sets that get the loop's noise or
  limits first: what both of the master's loops (:mod:`ftcf_fmu.engines.kernel`)
  execute.
"""

from __future__ import annotations

from dataclasses import dataclass

from ftcf_fmu.errors import ScenarioError

__all__ = ["Transfer", "call_plan", "gauss_seidel_order", "plan_transfers"]


@dataclass(frozen=True)
class Transfer:
    """One transfer of the plan: outputs of ``src`` into inputs of ``dst``."""

    src: object
    src_vrs: list
    dst: object
    dst_vrs: list


def plan_transfers(master, inst: dict) -> list[Transfer]:
    """Check the wiring of ``master`` (a :class:`~ftcf_fmu.engines.master.Master`) over its
    instances ``inst`` and derive the transfer order."""
    edges = []  # (src_inst, src_var, dst_inst, dst_var)
    driven: dict[tuple[str, str], str] = {}
    for c in master.connections:
        (si, sv), (di, dv) = c.split()
        for i, v, causality in ((si, sv, "output"), (di, dv, "input")):
            if i not in inst:
                raise ScenarioError(f"connection {c.source} -> {c.target}: no instance {i!r}")
            var = inst[i].vars.get(v)
            if var is None:
                raise ScenarioError(f"connection {c.source} -> {c.target}: {i} has no {v!r}")
            if var.causality != causality:
                raise ScenarioError(
                    f"connection {c.source} -> {c.target}: {i}.{v} is an {var.causality}, "
                    f"not an {causality}"
                )
        if (di, dv) in driven:
            raise ScenarioError(f"input {di}.{dv} is connected twice")
        driven[(di, dv)] = c.source
        edges.append((si, sv, di, dv))
    comps = {c.name: c for c in master.components}
    for name, i in inst.items():
        for v in sorted(i.inputs):
            if (name, v) not in driven and v not in comps[name].start_values:
                raise ScenarioError(
                    f"input {name}.{v} is neither connected nor given a start value"
                )
    for name in master.record:
        i, _, v = name.partition(".")
        if i not in inst or v not in inst[i].vars:
            raise ScenarioError(f"recorded variable {name!r} does not exist")

    if master.algorithm == "jacobi":
        order = edges
    else:
        order = gauss_seidel_order(inst, edges)
    # Merge consecutive transfers between the same pair of instances.
    transfers: list[Transfer] = []
    for si, sv, di, dv in order:
        if transfers and transfers[-1].src is inst[si] and transfers[-1].dst is inst[di]:
            transfers[-1].src_vrs.append(inst[si].vr(sv))
            transfers[-1].dst_vrs.append(inst[di].vr(dv))
        else:
            transfers.append(Transfer(inst[si], [inst[si].vr(sv)], inst[di], [inst[di].vr(dv)]))
    return transfers


def gauss_seidel_order(inst, edges):
    """Order the connections so that an output is read after the inputs it depends on.

    A connection is ready when every input its source output depends on directly is
    either already set in this pass or not connected at all (a fixed start value).
    """
    driven = {(e[2], e[3]) for e in edges}
    pending = list(edges)
    done: set[tuple[str, str]] = set()
    order = []
    while pending:
        ready = [
            e
            for e in pending
            if all(
                (e[0], d) in done or (e[0], d) not in driven for d in inst[e[0]].deps.get(e[1], ())
            )
        ]
        if not ready:
            loop = ", ".join(f"{a}.{b} -> {c}.{d}" for a, b, c, d in pending)
            raise ScenarioError(
                f"algebraic loop: the connections {loop} depend on each other through "
                "direct feedthrough; use algorithm = 'jacobi'"
            )
        for e in ready:
            order.append(e)
            done.add((e[2], e[3]))
            pending.remove(e)
    return order


def call_plan(master, inst, transfers, rec):
    """Which fmi2 calls a communication point makes, in order, and where their values
    go: ``(calls, column_of, transforms, width)``. One row buffer holds a point's
    values, one column per value read: each transfer's outputs (with the
    recorded-only variables of the same instance where that saves a call), then the
    remaining recorded variables; ``column_of`` gives each recorded variable's
    column; ``transforms`` the sets whose values get noise or limits first."""
    plan = []  # [instance, fmi2 name, value references, transfer, extra references]
    for tid, tr in enumerate(transfers):
        plan.append([tr.src.name, "fmi2GetReal", list(tr.src_vrs), tid, []])
        plan.append([tr.dst.name, "fmi2SetReal", list(tr.dst_vrs), tid, []])
    if master.algorithm == "jacobi":  # every output read before any input is set
        plan = plan[0::2] + plan[1::2]
    read = {(e[0], vr) for e in plan if e[1] == "fmi2GetReal" for vr in e[2]}
    extra: dict[str, list[int]] = {}
    for iname, v in rec:
        key = (iname, inst[iname].vr(v))
        if key not in read and key[1] not in extra.get(iname, []):
            extra.setdefault(iname, []).append(key[1])
    for iname, vrs in extra.items():
        # Read a recorded-only variable with the instance's last transfer read when no
        # input of that instance is set after it (the same values, one call fewer),
        # else with a read of its own after the transfers.
        last = max(
            (j for j, e in enumerate(plan) if e[0] == iname and e[1] == "fmi2GetReal"),
            default=None,
        )
        if last is not None and not any(
            e[0] == iname and e[1] == "fmi2SetReal" for e in plan[last + 1 :]
        ):
            plan[last][4] = vrs
        else:
            plan.append([iname, "fmi2GetReal", [], None, vrs])
    # Columns of the row buffer in call order; a set uses the columns of the read it
    # follows (the transfer's own values).
    col_of: dict[tuple[str, int], int] = {}
    start: dict[int, int] = {}  # call -> first column of what it reads
    col = 0
    for j, (iname, fn, vrs, _, more) in enumerate(plan):
        if fn == "fmi2GetReal":
            start[j] = col
            for vr in vrs + more:
                col_of.setdefault((iname, vr), col)
                col += 1
    read_of = {
        tid: j
        for j, (_, fn, _, tid, _) in enumerate(plan)
        if fn == "fmi2GetReal" and tid is not None
    }
    plan = [
        (iname, fn, vrs + more, start[j])
        if fn == "fmi2GetReal"
        else (iname, fn, vrs, start[read_of[tid]])
        for j, (iname, fn, vrs, tid, more) in enumerate(plan)
    ]
    column_of = [col_of[(iname, inst[iname].vr(v))] for iname, v in rec]
    # A set into inputs with noise or limits reads columns of its own, which a
    # Python step fills from the transfer's values before it (the recorded values
    # stay those the FMUs gave).
    transforms = {}  # call index -> (source column, own column, noise rows, limits)
    for j, (iname, fn, vrs, off) in enumerate(plan):
        if fn != "fmi2SetReal":
            continue
        names = [inst[iname].name_of(vr) for vr in vrs]
        keys = [f"{iname}.{v}" for v in names]
        if not any(k in master.input_noise or k in master.input_limits for k in keys):
            continue
        noise = [master.input_noise.get(k) for k in keys]
        limits = [master.input_limits.get(k) for k in keys]
        transforms[j] = (off, col, noise, limits)
        plan[j] = (iname, fn, vrs, col)
        col += len(vrs)
    return plan, column_of, transforms, col
