"""Helpers of the property tests: a TOML writer, mutations of valid files, outcome counts.

The budgets: each property test runs ``FTCF_FUZZ_EXAMPLES`` examples (default: small, for
the default suite); ``docs/reliability.md`` gives the long runs' commands and figures.
With ``FTCF_RELIABILITY_OUT`` set, each test writes its outcome counts there as JSON.
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from collections import Counter
from pathlib import Path

from hypothesis import strategies as st


def budget(default: int) -> int:
    """The number of examples of a property test (``FTCF_FUZZ_EXAMPLES`` overrides)."""
    return int(os.environ.get("FTCF_FUZZ_EXAMPLES", default))


def report(name: str, counts: Counter | dict) -> None:
    """Write a test's outcome counts to ``$FTCF_RELIABILITY_OUT/<name>.json`` (if set)."""
    out = os.environ.get("FTCF_RELIABILITY_OUT")
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / f"{name}.json").write_text(json.dumps(dict(counts), indent=2) + "\n")


# ----------------------------------------------------------------------------- TOML


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string is a JSON string for these values
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def dump_toml(data: dict) -> str:
    """TOML text of ``data`` (scalars, arrays and tables nested to any depth)."""
    lines: list[str] = []

    def table(prefix: str, d: dict) -> None:
        scalars = {k: v for k, v in d.items() if not isinstance(v, dict)}
        subs = {k: v for k, v in d.items() if isinstance(v, dict)}
        if prefix:
            lines.append(f"\n[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{_key(k)} = {_value(v)}")
        for k, v in subs.items():
            table(f"{prefix}.{_key(k)}" if prefix else _key(k), v)

    table("", data)
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------ mutations

#: Values that are wrong in some way for some key: types, non-finite, extreme, empty.
ODD_VALUES = st.sampled_from(
    [
        "text",
        "",
        True,
        False,
        [],
        [1.0],
        {},
        {"a": 1},
        0,
        -1,
        1,
        0.0,
        -0.0,
        -1e-9,
        1e-308,
        -1e308,
        1e308,
        1e30,
        math.nan,
        math.inf,
        -math.inf,
        1e-12,
        2**63 - 1,
        -(2**63),
        3.5,
    ]
)


def paths(data: dict, prefix=()) -> list[tuple]:
    """Every key path of a parsed TOML document: tables, keys and array entries."""
    out = []
    for k, v in data.items():
        p = (*prefix, k)
        out.append(p)
        if isinstance(v, dict):
            out += paths(v, p)
        elif isinstance(v, list):
            out += [(*p, i) for i in range(len(v))]
    return out


def _parent(data, path):
    for k in path[:-1]:
        data = data[k]
    return data


@st.composite
def mutated(draw, base: dict) -> tuple[dict, str]:
    """A copy of ``base`` with one to three mutations; returns it and what was done."""
    data = json.loads(json.dumps(base, allow_nan=True))  # a deep copy
    done = []
    for _ in range(draw(st.integers(1, 3))):
        ps = paths(data)
        kind = draw(st.sampled_from(["delete", "odd", "scale", "length", "unknown", "table"]))
        if not ps:
            kind = "unknown"
        if kind == "unknown":
            where = draw(st.sampled_from([()] + [p for p in ps if isinstance(_get(data, p), dict)]))
            name = draw(st.sampled_from(["speed", "refrence", "x00", "Plant", "l4", "ärger"]))
            _get(data, where)[name] = draw(ODD_VALUES)
            done.append(f"unknown key {'.'.join(map(str, (*where, name)))}")
            continue
        p = draw(st.sampled_from(ps))
        parent, last, old = _parent(data, p), p[-1], _get(data, p)
        label = ".".join(map(str, p))
        if kind == "delete":
            if isinstance(parent, list):
                parent.pop(last)
            else:
                del parent[last]
            done.append(f"deleted {label}")
        elif kind == "odd":
            parent[last] = draw(ODD_VALUES)
            done.append(f"{label} = {parent[last]!r}")
        elif kind == "scale" and isinstance(old, (int, float)) and not isinstance(old, bool):
            f = draw(st.sampled_from([-1.0, 0.0, 1e-9, 1e3, 1e9, 1e300]))
            parent[last] = old * f
            done.append(f"{label} *= {f:g}")
        elif kind == "length" and isinstance(old, list):
            if old and draw(st.booleans()):
                old.pop()
            else:
                old.append(old[-1] if old else 1.0)
            done.append(f"{label}: length {len(old)}")
        elif kind == "table" and isinstance(old, dict):
            parent[last] = draw(st.sampled_from([1.0, "x", [1, 2], {}]))
            done.append(f"table {label} replaced")
        else:
            parent[last] = draw(ODD_VALUES)
            done.append(f"{label} = {parent[last]!r}")
    return data, "; ".join(done)


def _get(data, path):
    for k in path:
        data = data[k]
    return data


def damaged(text: str, how: str, cut: int) -> bytes:
    """A valid file's text damaged at the byte level."""
    raw = text.encode()
    if how == "empty":
        return b""
    if how == "non-utf8":
        return raw[:cut] + b"\xff\xfe\xc3\x28" + raw[cut:]
    if how == "truncate":
        return raw[: cut % max(len(raw), 1)]
    if how == "binary":
        return bytes(range(256)) * 4
    if how == "bom":
        return b"\xef\xbb\xbf" + raw
    return raw + b"\n" + raw  # every key twice


def load_toml(path: Path) -> dict:
    return tomllib.loads(Path(path).read_text(encoding="utf-8"))
