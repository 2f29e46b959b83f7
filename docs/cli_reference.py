"""Write the parser's part of docs/cli.md: every command's usage and options, from the
``ftcf`` parser itself (``python docs/cli_reference.py`` rewrites the part between the
two markers; tests/test_docs.py fails when the page and the parser disagree)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

PAGE = Path(__file__).resolve().parent / "cli.md"
BEGIN = "<!-- written by python docs/cli_reference.py from the parser: begin -->"
END = "<!-- written by python docs/cli_reference.py from the parser: end -->"


def _flags(action: argparse.Action) -> str:
    if not action.option_strings:
        return action.metavar or action.dest
    meta = ""
    if action.nargs != 0:
        m = action.metavar or action.dest.upper()
        meta = " " + (" ".join(m) if isinstance(m, tuple) else m)
    return ", ".join(action.option_strings) + meta


def render() -> str:
    """The generated part of the page (markers included)."""
    from ftcf_fmu.cli.parser import _parser

    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "92"  # argparse wraps its usage at the terminal's width
    try:
        top = _parser()
        sub = next(a for a in top._actions if isinstance(a, argparse._SubParsersAction))
        helps = {c.dest: c.help for c in sub._choices_actions}
        out = [BEGIN, "", top.description, ""]
        for name, p in sub.choices.items():
            out += [f"### `ftcf {name}`", "", helps.get(name, "") + ".", ""]
            out += ["    " + line for line in p.format_usage().rstrip().splitlines()] + [""]
            rows = [a for a in p._actions if not isinstance(a, argparse._HelpAction)]
            if rows:
                out += ["| argument | what |", "|---|---|"]
                for a in rows:
                    text = (a.help or "").replace("|", "\\|")
                    if a.choices and a.option_strings and not str(a.metavar).startswith("{"):
                        text += f" (one of: {', '.join(map(str, a.choices))})"
                    out.append(f"| `{_flags(a)}` | {text} |")
                out.append("")
        out.append(END)
        return "\n".join(out)
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


def page_with(generated: str, text: str) -> str:
    """``text`` (the page) with its generated part replaced."""
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return head + generated + tail


if __name__ == "__main__":
    PAGE.write_text(page_with(render(), PAGE.read_text()))
    print(f"wrote {PAGE}", file=sys.stderr)
