"""A sweep's journal: every finished run's row as it comes, so that a sweep stopped at
any point goes on from the runs it finished (``ftcf sweep --resume``)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from ftcf_fmu import __version__
from ftcf_fmu.errors import ScenarioError

__all__ = ["open_journal", "read_journal", "sweep_identity"]


def sweep_identity(sw) -> dict:
    """What a journal must match to be resumed: the sweep's and its scenario's files (their
    text's digest) and the versions of this package."""
    import hashlib  # deferred: 6 ms at start-up

    def digest(p) -> str:
        return hashlib.sha256(Path(p).read_bytes()).hexdigest()[:16]

    return {
        "sweep": sw.name,
        "sweep_digest": digest(sw.path),
        "scenario_digest": digest(sw.scenario_path),
        "ftcf_fmu": __version__,
    }


def read_journal(path: Path, identity: dict) -> dict[int, dict]:
    """The rows a stopped sweep finished, from its journal (``runs.jsonl``: a line with
    its identity, then one line a finished run): ``{run: row}``; none if there is no
    journal. A last line cut short (the process killed while writing it) is a run not
    finished. Raises ScenarioError for a journal of another sweep or a broken one."""
    if not path.exists():
        return {}
    again = "delete it to run the sweep again, or run without --resume"
    lines = path.read_text(encoding="utf-8").split("\n")
    done: dict[int, dict] = {}
    try:
        head = json.loads(lines[0])
        for k, line in enumerate(lines[1:], start=2):
            if not line:
                continue
            try:
                item = json.loads(line)
            except ValueError:
                if k == len(lines):  # the last, cut short: not finished
                    break
                raise
            done[int(item["run"])] = item
    except (ValueError, KeyError, TypeError) as exc:
        raise ScenarioError(f"{path}: not a readable sweep journal ({exc}); {again}") from None
    for key, value in identity.items():
        if head.get(key) != value:
            raise ScenarioError(
                f"{path}: the journal of another sweep: {key} is {head.get(key)!r} there and "
                f"{value!r} here; {again}"
            )
    return done


def open_journal(journal: Path, identity: dict, done: dict):
    """The journal written anew, atomically (its line and the finished runs ``done``: a
    line cut short goes), and open to append every run as it finishes."""
    tmp = journal.with_name(f".{journal.name}.tmp")
    tmp.write_text("".join(json.dumps(x) + "\n" for x in [identity, *done.values()]))
    os.replace(tmp, journal)
    return open(journal, "a", encoding="utf-8")  # noqa: SIM115 (closed by its caller)
