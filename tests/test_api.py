"""The Python API for scripts (docs/api.md): a scenario from a dict or keywords, the
engines' one signature, results as fmpy's and python-control's, the law as a
python-control system; and the three scripts of docs/api.md, run as they are."""

from __future__ import annotations

import inspect
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import ftcf_fmu
from ftcf_fmu import ParameterError, Scenario, ScenarioError
from ftcf_fmu.errors import ConditionWarning

ROOT = Path(__file__).resolve().parents[1]
CAR = {"model": "pulled_car", "x0": [0.2, 0.5]}
REF = {"amplitude": 0.5, "frequency": 0.1}


def _same(a, b) -> bool:
    """Two ControllerParams equal field by field (arrays by value, the fuzzy system by
    its repr: it has no __eq__)."""
    import dataclasses

    def eq(x, y):
        return np.array_equal(x, y) if isinstance(x, np.ndarray) else repr(x) == repr(y)

    return all(eq(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))


def _quiet(f, *a, **k):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        return f(*a, **k)


def _scripts() -> dict[str, str]:
    text = (ROOT / "docs" / "api.md").read_text()
    return dict(re.findall(r"<!-- script: (\w+) -->\n```python\n(.*?)```", text, re.S))


# ------------------------------------------------------------------ the scenario
def test_a_scenario_from_keywords_equals_the_one_from_its_file():
    sc = _quiet(ftcf_fmu.load_scenario, "ex2_case1")
    import tomllib

    data = tomllib.loads(sc.path.read_text())
    mine = _quiet(Scenario.from_dict, data)
    kw = _quiet(Scenario.from_dict, **data)
    for other in (mine, kw):
        assert _same(other.controller, sc.controller) and other.x0 == sc.x0
        assert other.reference == sc.reference and other.experiment == sc.experiment


def test_numpy_values_are_taken_as_toml_numbers():
    sc = _quiet(
        Scenario.from_dict,
        name="np",
        plant={"model": "pulled_car", "x0": np.array([0.2, 0.5])},
        reference=REF,
        controller={"l1": (np.float64(2.0), 2.0)},
    )
    assert sc.x0 == (0.2, 0.5) and list(sc.controller.l1) == [2.0, 2.0]


@pytest.mark.parametrize(
    "tables, message",
    [
        (
            {"plant": {"model": "pulled_car", "x0": [0.2]}, "reference": REF},
            "plant.x0: has 1 values",
        ),
        ({"plant": CAR, "refrence": {}}, "refrence: unknown key"),
        ({"plant": {**CAR, "model": "car"}, "reference": REF}, "plant.model"),
        ({"plant": CAR, "reference": REF, "controller": {"l1": [-1.0, 2.0]}}, "l1"),
    ],
)
def test_a_bad_dict_gets_the_toml_readers_message(tmp_path, tables, message):
    import tomlkit

    f = tmp_path / "s.toml"
    f.write_text(tomlkit.dumps({"name": "s", **tables}))
    with pytest.raises(ScenarioError) as from_file:
        _quiet(ftcf_fmu.load_scenario, f)
    with pytest.raises(ScenarioError) as from_dict:
        _quiet(Scenario.from_dict, name="s", **tables)
    assert message in str(from_dict.value)
    assert str(from_dict.value) == str(from_file.value).replace(str(f), "<dict>")


def test_a_table_given_twice_is_refused():
    with pytest.raises(ScenarioError, match="plant is given twice"):
        Scenario.from_dict({"name": "s", "plant": CAR}, plant=CAR)


# ------------------------------------------------------------------- the engines
ENGINES = [
    "simulate_cosim",
    "simulate_monolithic",
    "simulate_me",
    "simulate_sampled",
    "simulate_batch",
]


@pytest.mark.parametrize("name", ENGINES)
def test_every_engine_takes_the_scenario_first_and_step_and_stop_time_by_keyword(name):
    params = inspect.signature(getattr(ftcf_fmu, name)).parameters
    first = next(iter(params.values()))
    assert first.name == "scenario" and first.kind is inspect.Parameter.POSITIONAL_OR_KEYWORD
    for kw in ("step", "stop_time"):
        assert params[kw].kind is inspect.Parameter.KEYWORD_ONLY and params[kw].default is None
    positional = [p for p in params.values() if p.kind is inspect.Parameter.POSITIONAL_OR_KEYWORD]
    assert [p.name for p in positional] == (
        ["scenario", "x0s"] if name == "simulate_batch" else ["scenario"]
    )


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"stop_time": -1.0}, "stop_time = -1.0 is not after the start time"),
        ({"stop_time": float("nan")}, "stop_time = nan is not a finite number"),
        ({"stop_time": 0.0}, "stop_time = 0.0 is not after the start time"),
        ({"step": 0.0}, "step = 0.0 is not > 0"),
        ({"step": float("inf")}, "step = inf is not a finite number"),
    ],
)
@pytest.mark.parametrize("engine", ["simulate_sampled", "simulate_monolithic"])
def test_a_bad_time_is_one_parameter_error_in_every_engine(engine, kwargs, message):
    sc = _quiet(ftcf_fmu.load_scenario, "ex2_case1")
    with pytest.raises(ParameterError, match=re.escape(message)):
        getattr(ftcf_fmu, engine)(sc, **kwargs)


def test_the_monolithic_engine_samples_at_the_step_it_is_given():
    sc = _quiet(ftcf_fmu.load_scenario, "ex2_case1")
    fine = ftcf_fmu.simulate_monolithic(sc, stop_time=0.2)
    coarse = ftcf_fmu.simulate_monolithic(sc, stop_time=0.2, step=0.01)
    assert coarse.time.size == 21 and np.allclose(coarse.time, np.arange(21) * 0.01)
    # the same ODE sampled sparser: CVODE's steps do not depend on the output times (its
    # one-step mode, its interpolant at the samples), so every tenth sample is the same
    # (up to 0.2.0 CasADi's CVODES stopped at each output time: within its tolerances)
    assert np.array_equal(coarse.x, fine.x[::10])


# --------------------------------------------------------------- python-control
def test_a_run_as_python_controls_time_response():
    sc = _quiet(ftcf_fmu.load_scenario, "ex2_case1")
    tr = ftcf_fmu.simulate_sampled(sc, stop_time=0.5)
    resp = tr.to_control()
    assert resp.output_labels == ["x1", "x2", "u"] and resp.input_labels == ["xd"]
    assert np.array_equal(resp.time, tr.time)
    assert np.array_equal(resp.outputs[0], tr.x[:, 0]) and np.array_equal(resp.outputs[2], tr.u)
    assert np.array_equal(resp.inputs[0], tr.xd)


@pytest.fixture(scope="module")
def law_loop():
    """ex2_case1's law (law_iosystem) on its plant (plant_iosystem), 0.5 s through
    python-control's input_output_response (solve_ivp RK45, rtol 1e-8)."""
    import control

    from ftcf_fmu.control import law_initial_state, law_iosystem, plant_iosystem, reference_inputs

    sc = _quiet(ftcf_fmu.load_scenario, "ex2_case1")
    loop = control.interconnect(
        [plant_iosystem(sc), law_iosystem(sc.controller)],
        inplist=["xd", "xd_dot"],
        outlist=["x1", "x2", "u"],
    )
    T = np.arange(501) * 1e-3
    X0 = np.concatenate([sc.x0, law_initial_state(sc.controller, sc.x0, *sc.reference.scalar(0))])
    resp = control.input_output_response(
        loop, T, reference_inputs(sc, T), X0, solve_ivp_kwargs={"rtol": 1e-8, "atol": 1e-10}
    )
    return sc, resp


def test_the_law_in_python_control_is_the_monolithic_engines_loop(law_loop):
    """A: the numpy plant and the generated-C law in python-control's solve_ivp (RK45);
    B: the monolithic engine (CVODE over its own generated C of the law and plant). The same
    continuous-time closed loop: the oracle's 1e-4."""
    sc, resp = law_loop
    mono = ftcf_fmu.simulate_monolithic(sc, stop_time=0.5)
    assert np.max(np.abs(resp.outputs[0] - mono.x[:, 0])) < 1e-4
    assert np.max(np.abs(resp.outputs[1] - mono.x[:, 1])) < 1e-3


def test_the_sampled_engine_converges_to_the_python_control_loop_at_order_one(law_loop):
    """A: the continuous loop of law_iosystem; B: the sampled engine (u held over each
    step h, the FMUs' semantics). They differ by the hold, O(h): halving h halves the
    difference in x1."""
    sc, resp = law_loop
    diffs = []
    for h in (1e-3, 5e-4, 2.5e-4):
        tr = ftcf_fmu.simulate_sampled(sc, step=h, stop_time=0.5)
        k = int(round(1e-3 / h))
        diffs.append(np.max(np.abs(tr.x[::k, 0] - resp.outputs[0])))
    ratios = [diffs[i] / diffs[i + 1] for i in range(2)]
    assert all(1.8 < r < 2.2 for r in ratios), (diffs, ratios)
    assert diffs[0] < 2e-3


def test_law_iosystem_refuses_what_is_not_controller_params():
    from ftcf_fmu.control import law_iosystem

    with pytest.raises(ParameterError, match="is not a ControllerParams"):
        law_iosystem({"n": 2})


# -------------------------------------------------------------- docs/api.md's scripts
def test_docs_api_has_the_three_scripts_each_about_ten_lines():
    scripts = _scripts()
    assert set(scripts) == {"dict_to_fmpy", "time_response", "law_iosystem"}
    for name, code in scripts.items():
        lines = [
            ln
            for ln in code.splitlines()
            if ln.strip() and not ln.startswith("import") and not ln.startswith("from")
        ]
        assert len(lines) <= 12, (name, len(lines))


@pytest.mark.parametrize("name", ["dict_to_fmpy", "time_response", "law_iosystem"])
def test_the_scripts_of_docs_api_run_from_an_empty_folder(tmp_path, name):
    code = _scripts()[name]
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONWARNINGS": "ignore"}
    r = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    out = r.stdout.strip().splitlines()
    if name == "dict_to_fmpy":
        from fmpy.util import read_csv

        res = read_csv(str(tmp_path / "my_car.csv"))
        assert {"time", "x[1]", "xd", "u"} <= set(res.dtype.names) and res.size == 10001
        assert float(out[-1]) < 0.01  # the paper's band, after 5 s
    elif name == "time_response":
        assert out[-1] == "['x1', 'x2', 'u'] (3, 10001)"
        assert (tmp_path / "ex2_case1_response.png").stat().st_size > 10_000
    else:
        assert out[-1].startswith("max |x1 - xd| in the last second:")
        assert float(out[-1].split(":")[1]) < 0.05
