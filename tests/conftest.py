"""Shared fixtures: the closed-loop runs are made once per session and reused."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

from ftcf_fmu.errors import ConditionWarning

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
PAPER_CASES = ("ex1_case1", "ex1_case2", "ex2_case1", "ex2_case2", "ex2_case3")


def load(name: str):
    from ftcf_fmu.scenario import load_scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        return load_scenario(SCENARIOS / f"{name}.toml")


@pytest.fixture(scope="session")
def monolithic_run():
    """``monolithic_run(name)``: the scenario's full monolithic run, cached."""
    from ftcf_fmu.monolithic import simulate_monolithic

    cache: dict[str, object] = {}

    def get(name: str):
        if name not in cache:
            cache[name] = simulate_monolithic(load(name))
        return cache[name]

    return get
