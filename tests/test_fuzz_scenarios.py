"""Generated scenario and sweep files through ``ftcf check`` and ``ftcf run``.

Valid files are mutated (wrong types, missing and unknown keys and tables, out-of-range,
non-finite, huge and tiny numbers, wrong array lengths) or damaged at the byte level
(empty, non-UTF-8, truncated, binary). Properties:

- a rejected file is one line on stderr, ``ftcf: error: <file>: ...``, exit code 2, no
  traceback;
- an accepted scenario runs (exit 0) or fails (exit 1) with a message naming it, and
  neither writes a NaN into its CSV or a JSON that a strict parser refuses;
- an accepted sweep's runs each give a row (``status`` ok or the error), none dropped.

The default budget is small; ``FTCF_FUZZ_EXAMPLES=N`` sets it (docs/reliability.md).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import warnings
from collections import Counter

import pytest
from conftest import SCENARIOS
from fuzzing import budget, damaged, dump_toml, load_toml, mutated, report
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ftcf_fmu.cli import main

pytestmark = pytest.mark.fuzz

#: Longest run an accepted file gets here (communication steps); longer ones are counted.
MAX_STEPS = 400


def _short(name: str) -> dict:
    data = load_toml(SCENARIOS / f"{name}.toml")
    data["experiment"]["stop_time"] = 0.1
    data["claim"]["after"] = 0.05
    return data


BASES = {name: _short(name) for name in ("ex2_case1", "ex1_case2", "third_order_diode")}


def _cli(args: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(args)
    return rc, out.getvalue(), err.getvalue()


def _strict_json(text: str):
    def refuse(name):
        raise ValueError(f"not strict JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def _steps(data: dict) -> float:
    try:
        e = data["experiment"]
        return (e.get("stop_time", 0) - e.get("start_time", 0)) / e["step"]
    except (KeyError, TypeError, ZeroDivisionError, AttributeError):
        return math.inf


def check_scenario_file(path, data: dict | None, out_dir) -> str:
    """Run one file through check and run; assert the properties; return the outcome."""
    rc, _, err = _cli(["check", str(path)])
    assert "Traceback" not in err
    if rc == 2:
        assert err.count("\n") == 1 and err.startswith(f"ftcf: error: {path}"), err
        return "rejected (exit 2, one line naming the file)"
    assert rc == 0, err
    if data is None or not _steps(data) <= MAX_STEPS:
        return "accepted, not run (longer than the budget)"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from ftcf_fmu.scenario import load_scenario

        name = load_scenario(path).name
    rc, out, err = _cli(["run", str(path), "--out", str(out_dir)])
    assert "Traceback" not in err and rc in (0, 1), (rc, err)
    js = out_dir / f"{name}.json"
    summary = _strict_json(js.read_text())
    csv = out_dir / f"{name}.csv"
    if csv.exists():
        assert "nan" not in csv.read_text().lower(), f"NaN in {csv}"
    if rc == 1 and summary["partial"] is False:  # ran to the end, the claim does not hold
        assert summary["claim_holds"] is False and csv.exists(), (summary, err)
        assert "band" in out and ": fail)" in out, out
        return "accepted, ran, the claim does not hold (exit 1)"
    if rc == 1:
        assert f"scenario {name!r}" in err and summary["partial"] is True, err
        return "accepted, run failed (exit 1, named, partial result)"
    assert summary["partial"] is False and csv.exists()
    assert summary["claim_holds"] is not False, summary
    return "accepted, ran (exit 0)"


COUNTS: dict[str, Counter] = {"scenario_fuzz": Counter(), "sweep_fuzz": Counter()}


@settings(
    max_examples=budget(25),
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(base=st.sampled_from(sorted(BASES)), data=st.data())
def _scenario_property(tmp_path, base, data):
    doc, what = data.draw(mutated(BASES[base]))
    path = tmp_path / "fuzzed.toml"
    try:
        text = dump_toml(doc)
    except TypeError:  # a value TOML cannot hold: not a file anyone can write
        return
    path.write_text(text)
    out = tmp_path / f"out{sum(COUNTS['scenario_fuzz'].values())}"
    outcome = check_scenario_file(path, doc, out)
    COUNTS["scenario_fuzz"][outcome] += 1


def test_generated_scenario_files(tmp_path):
    _scenario_property(tmp_path)
    counts = COUNTS["scenario_fuzz"]
    report("scenario_fuzz", counts)
    assert sum(counts.values()) > 0
    assert any(k.startswith("rejected") for k in counts)  # the mutations do reach errors


@pytest.mark.parametrize("how", ["empty", "non-utf8", "truncate", "binary", "bom", "duplicate"])
def test_damaged_scenario_files_are_one_line_and_exit_2_or_run(tmp_path, how):
    text = dump_toml(BASES["ex2_case1"])
    path = tmp_path / f"{how}.toml"
    path.write_bytes(damaged(text, how, cut=len(text) // 3))
    outcome = check_scenario_file(path, None, tmp_path / "out")
    if how in ("empty", "non-utf8", "binary", "duplicate"):
        assert outcome.startswith("rejected"), outcome


SWEEP = {
    "name": "fz",
    "engine": "sampled",
    "stop_time": 0.05,
    "grid": {"plant.x0[1]": [0.1, 0.3], "controller.l3": [0.0, 4.0]},
}


@settings(
    max_examples=budget(20),
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=st.data())
def _sweep_property(tmp_path, data):
    from ftcf_fmu.studies.sweep import expand, load_sweep, run_one

    doc, what = data.draw(mutated(SWEEP))
    doc.setdefault("scenario", "")  # mutations may remove it: the path is set below
    if isinstance(doc.get("scenario"), str):
        doc["scenario"] = str(SCENARIOS / "ex2_case1.toml")
    path = tmp_path / "sweep.toml"
    try:
        path.write_text(dump_toml(doc))
    except TypeError:
        return
    rc, _, err = _cli(["check", str(path)])
    assert "Traceback" not in err
    if rc == 2:
        assert err.count("\n") == 1 and err.startswith(f"ftcf: error: {path}"), err
        COUNTS["sweep_fuzz"]["rejected (exit 2, one line naming the file)"] += 1
        return
    assert rc == 0, err
    sw = load_sweep(path)
    runs = expand(sw)
    if len(runs) > 8 or sw.engine != "sampled":
        COUNTS["sweep_fuzz"]["accepted, not run (over the budget)"] += 1
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rows = [
            run_one(sw.scenario_data, str(path), ch, sw.engine, sw.controller, sw.stop_time, None)
            for ch in runs
        ]
    assert len(rows) == len(runs)  # no run is dropped
    for row in rows:
        assert row["status"] == "ok" or row["status"].startswith("error: "), row
        if row["status"] == "ok":
            assert all(
                not (isinstance(v, float) and math.isnan(v))
                for k, v in row.items()
                if k != "settle_phi1"
            ), row
    failed = sum(r["status"] != "ok" for r in rows)
    COUNTS["sweep_fuzz"]["accepted, every run a row" + (" (some errors)" if failed else "")] += 1


def test_generated_sweep_files(tmp_path):
    _sweep_property(tmp_path)
    counts = COUNTS["sweep_fuzz"]
    report("sweep_fuzz", counts)
    assert sum(counts.values()) > 0
