"""``ftcf check``: validate scenario and sweep files, describe and probe plant FMUs."""

from __future__ import annotations

import json
import sys

from ftcf_fmu.cli.common import EXIT_BAD_INPUT, _is_sweep_file, _load_quiet
from ftcf_fmu.cli.run import _engine_can_run, fmu_summary, plant_interfaces
from ftcf_fmu.errors import FtcfError


class _Report:
    """What ``check`` says of each file: lines on stdout and errors on stderr, or with
    ``--json`` one JSON object at the end (every file: its verdict, its lines, its
    errors and warnings)."""

    def __init__(self, as_json: bool) -> None:
        self.as_json = as_json
        self.files: dict[str, dict] = {}

    def _file(self, s) -> dict:
        return self.files.setdefault(
            str(s), {"file": str(s), "ok": True, "said": [], "errors": [], "warnings": []}
        )

    def say(self, s, line: str) -> None:
        self._file(s)["said"].append(line)
        if not self.as_json:
            print(line)

    def error(self, s, line: str) -> None:
        f = self._file(s)
        f["ok"] = False
        f["errors"].append(line)
        if not self.as_json:
            print(f"ftcf: error: {line}", file=sys.stderr)

    def warning(self, s, line: str) -> None:
        f = self._file(s)
        f["ok"] = False  # a probe's warning: the plant does not look like the law's (exit 2)
        f["warnings"].append(line)
        if not self.as_json:
            print(f"ftcf: warning: {line}", file=sys.stderr)

    def finish(self) -> int:
        ok = all(f["ok"] for f in self.files.values())
        if self.as_json:
            print(json.dumps({"ok": ok, "files": list(self.files.values())}, indent=2))
        return 0 if ok else EXIT_BAD_INPUT


def _check(args) -> int:
    """Every file is checked (not only up to the first bad one); exit 2 if one is bad."""
    rep = _Report(getattr(args, "json", False))
    for s in args.scenarios:
        rep._file(s)
        if str(s).lower().endswith(".fmu"):
            try:
                rep.say(s, fmu_summary(s))
            except FtcfError as exc:
                rep.error(s, str(exc))
            continue
        try:
            if _is_sweep_file(s):
                from ftcf_fmu.studies.sweep import expand, load_sweep  # deferred: 17 ms at start-up

                sw = load_sweep(s)
                rep.say(
                    s, f"{s}: ok (sweep {sw.name}, {len(expand(sw))} runs of {sw.scenario_path})"
                )
                continue
            sc = _load_quiet(s, args)
        except FtcfError as exc:
            rep.error(s, str(exc))
            continue
        try:
            _engine_can_run(sc, args.engine, getattr(args, "native", False))
        except FtcfError as exc:
            rep.error(s, f"{s}: {exc}")
            continue
        how = f", the {args.engine} engine can run it" if args.engine else ""
        rep.say(s, f"{s}: ok ({sc.name}, plant {sc.plant_model}, n = {sc.n}{how})")
        if sc.plant_fmu is not None:
            rep.say(s, f"{s}: {plant_interfaces(sc)}")
        elif sc.from_equations:
            g = ", ".join(f"{v:g}" for v in sc.controller.state_gain)
            rep.say(
                s,
                f"{s}: read from the equations: state_gain = [{g}], input_gain = "
                f"{sc.controller.input_gain:g} (docs/law.md §1)",
            )
        if args.probe:
            try:
                _probe(s, sc, rep)
            except FtcfError as exc:
                rep.error(s, f"{s}: {exc}")
    return rep.finish()


def _probe(s: str, sc, rep: _Report) -> None:
    """``check --probe``: the plant FMU's structure estimated from its own steps
    (ftcf_fmu.engines.probe); a warning where it does not look strict-feedback."""
    if sc.plant_fmu is None:
        how = "equations, checked symbolically" if sc.from_equations else "a built-in plant"
        rep.say(s, f"{s}: probe: nothing to probe ({how})")
        return
    from ftcf_fmu.engines.probe import probe_plant_fmu  # deferred: 18 ms at start-up

    result = probe_plant_fmu(sc)
    rep.say(
        s,
        f"{s}: probe of {sc.plant_fmu.path.name} at {len(result.states)} states: "
        f"{result.summary()}",
    )
    for w in result.warnings:
        rep.warning(s, f"{s}: probe: {w}")
    if not result.warnings:
        rep.say(s, f"{s}: probe: the FMU looks strict-feedback near x0")
