"""``ftcf check``: validate scenario and sweep files, describe and probe plant FMUs."""

from __future__ import annotations

import sys

from ftcf_fmu.cli.common import EXIT_BAD_INPUT, _is_sweep_file, _load_quiet
from ftcf_fmu.cli.run import _engine_can_run, fmu_summary, plant_interfaces
from ftcf_fmu.errors import (
    FtcfError,
)


def _check(args) -> int:
    """Every file is checked (not only up to the first bad one); exit 2 if one is bad."""
    bad = warned = 0
    for s in args.scenarios:
        if str(s).lower().endswith(".fmu"):
            try:
                print(fmu_summary(s))
            except FtcfError as exc:
                print(f"ftcf: error: {exc}", file=sys.stderr)
                bad += 1
            continue
        try:
            if _is_sweep_file(s):
                from ftcf_fmu.studies.sweep import expand, load_sweep

                sw = load_sweep(s)
                print(f"{s}: ok (sweep {sw.name}, {len(expand(sw))} runs of {sw.scenario_path})")
                continue
            sc = _load_quiet(s)
        except FtcfError as exc:
            print(f"ftcf: error: {exc}", file=sys.stderr)
            bad += 1
            continue
        try:
            _engine_can_run(sc, args.engine, getattr(args, "native", False))
        except FtcfError as exc:
            print(f"ftcf: error: {s}: {exc}", file=sys.stderr)
            bad += 1
            continue
        how = f", the {args.engine} engine can run it" if args.engine else ""
        print(f"{s}: ok ({sc.name}, plant {sc.plant_model}, n = {sc.n}{how})")
        if sc.plant_fmu is not None:
            print(f"{s}: {plant_interfaces(sc)}")
        elif sc.from_equations:
            g = ", ".join(f"{v:g}" for v in sc.controller.state_gain)
            print(
                f"{s}: read from the equations: state_gain = [{g}], input_gain = "
                f"{sc.controller.input_gain:g} (docs/law.md §1)"
            )
        if args.probe:
            try:
                warned += _probe(s, sc)
            except FtcfError as exc:
                print(f"ftcf: error: {s}: {exc}", file=sys.stderr)
                bad += 1
    # a probe's warning: the plant does not look like what the law is for (bad input)
    return EXIT_BAD_INPUT if bad or warned else 0


def _probe(s: str, sc) -> int:
    """``check --probe``: the plant FMU's structure estimated from its own steps
    (ftcf_fmu.engines.probe); returns the number of warnings it printed."""
    if sc.plant_fmu is None:
        how = "equations, checked symbolically" if sc.from_equations else "a built-in plant"
        print(f"{s}: probe: nothing to probe ({how})")
        return 0
    from ftcf_fmu.engines.probe import probe_plant_fmu

    result = probe_plant_fmu(sc)
    print(
        f"{s}: probe of {sc.plant_fmu.path.name} at {len(result.states)} states: {result.summary()}"
    )
    for w in result.warnings:
        print(f"ftcf: warning: {s}: probe: {w}", file=sys.stderr)
    if not result.warnings:
        print(f"{s}: probe: the FMU looks strict-feedback near x0")
    return len(result.warnings)
