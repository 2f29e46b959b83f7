import copy
import tomllib

import numpy as np
import pytest
from conftest import PAPER_CASES, SCENARIOS, load

from ftcf_fmu.errors import ScenarioError
from ftcf_fmu.scenario import load_scenario, scenario_from_dict

# The paper's section 3 values (docs/law.md §5 table), signs read as positive.
PAPER = {
    "ex1_case1": ("van_der_pol", (0.1, 0.1), "sine", 0.4, (0.1, 0.1), 0.2, 0.15, 8.0, 4.0, 5e-2),
    "ex1_case2": (
        "van_der_pol",
        (0.5, 0.1),
        "cosine",
        0.3,
        (0.06, 0.06),
        0.1,
        0.14,
        5.5,
        1.0,
        5e-2,
    ),
    "ex2_case1": ("pulled_car", (0.2, 0.5), "sine", 0.5, (0.1, 0.1), 0.2, 0.15, 8.0, 4.0, 1e-2),
    "ex2_case2": ("pulled_car", (0.2, 0.4), "sine", 0.5, (0.1, 0.1), 0.2, 0.15, 8.0, 4.0, 1e-2),
    "ex2_case3": ("pulled_car", (0.1, 0.1), "sine", 0.5, (0.2, 0.3), 0.2, 0.15, 8.0, 4.0, 1e-2),
}


@pytest.mark.parametrize("name", PAPER_CASES)
def test_paper_scenarios_hold_the_papers_values(name):
    model, x0, kind, amp, D, vs, l1, l2, l3, band = PAPER[name]
    sc = load(name)
    assert sc.name == name
    assert sc.plant_model == model and sc.x0 == x0
    assert sc.reference.kind == kind and sc.reference.amplitude == amp
    assert sc.reference.frequency == 0.1
    assert sc.disturbance.amplitude == D and sc.disturbance.frequency == (0.1, 0.1)
    c = sc.controller
    assert np.all(c.varsigma == vs) and np.all(c.l1 == l1)
    assert np.all(c.l2 == l2) and np.all(c.l3 == l3)
    assert np.all(c.r1 == 0.2) and np.all(c.eta == 0.4)
    assert np.all(c.alpha1 == 0.6) and np.all(c.alpha2 == 1.1)
    assert (c.epsilon, c.gamma1, c.gamma2) == (0.1, 0.7, 1.6)
    assert sc.experiment.stop_time == 50.0 and sc.experiment.start_time == 0.0
    assert sc.claim.band == band and sc.claim.after == 25.0


def test_every_file_in_scenarios_loads(example_fmus):
    files = sorted(SCENARIOS.glob("*.toml"))
    assert {f.stem for f in files} >= set(PAPER_CASES) | {"third_order_diode", "dc_motor_fmu"}
    for f in files:
        sc = load(f.stem)
        if sc.plant_fmu is not None:  # the worked example's FMU: n from its outputs
            # (x0 None: the FMU's own, read after its initialization)
            assert sc.n == len(sc.plant_fmu.x) and (sc.x0 is None or len(sc.x0) == sc.n)
        else:
            assert sc.n == sc.make_plant().n


def base() -> dict:
    return tomllib.loads((SCENARIOS / "ex2_case1.toml").read_text())


def edit(data: dict, path: str, value) -> dict:
    d = copy.deepcopy(data)
    *parents, last = path.split(".")
    node = d
    for p in parents:
        node = node.setdefault(p, {})
    if value is DELETE:
        del node[last]
    else:
        node[last] = value
    return d


DELETE = object()


@pytest.mark.parametrize(
    "path, value, message",
    [
        ("experiment.stop_tim", 50.0, r"x.toml: experiment.stop_tim: unknown key \(allowed here: "),
        (
            "plant.parameters.k1",
            1.0,
            r"plant.parameters.k1: unknown key \(allowed here: Fd, M, k0\)",
        ),
        ("controller.fuzzy.sigma", 1.0, r"controller.fuzzy.sigma: unknown key"),
        ("controller.alpha3", 1.0, r"controller.alpha3: unknown key"),
        ("extra", 1, r"x.toml: extra: unknown key"),
        (
            "experiment.stop_time",
            "50",
            r"experiment.stop_time: expected a number, got a string \('50'\)",
        ),
        ("experiment.step", True, r"experiment.step: expected a number, got a boolean"),
        ("controller.l1", [0.15, "a"], r"controller.l1\[2\]: expected a number, got a string"),
        (
            "controller.l1",
            {"a": 1},
            r"controller.l1: expected a number or a list of numbers, got a table",
        ),
        ("reference.kind", "square", r"reference.kind: 'square' is not one of"),
        ("plant.model", "rocket", r"plant.model: 'rocket' is not one of"),
        ("plant.x0", [0.1], r"plant.x0: has 1 values, plant 'pulled_car' has order n = 2"),
        ("plant.x0", DELETE, r"plant.x0: is required"),
        ("reference", DELETE, r"reference: is required \(a table\)"),
        ("plant", "car", r"plant: expected a table, got a string"),
        ("controller.alpha1", 1.2, r"controller: alpha1\[1\] = 1.2 is outside \(0.5, 1\)"),
        ("controller.l1", [0.15, 0.15, 0.15], r"controller: l1 has 3 values, expected 1 or 2"),
        ("plant.parameters.M", 0.0, r"plant.parameters: pulled_car parameter M = 0 is outside"),
        ("disturbance.amplitude", [0.1], r"disturbance: disturbance amplitude has 1 values"),
        ("experiment.step", 0.0, r"experiment.step = 0 is outside \(0, inf\)"),
        ("experiment.step", 0.003, r"experiment.step = 0.003 does not divide the horizon 50"),
        ("experiment.stop_time", -1.0, r"experiment.stop_time = -1 must be greater than"),
        ("claim.band", -0.1, r"claim.band = -0.1 is outside"),
        ("controller.filter_init", "none", r"controller.filter_init: 'none' is not one of"),
    ],
)
def test_malformed_scenarios_name_file_and_key(path, value, message):
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(edit(base(), path, value), where="x.toml")


def test_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match=r"nope.toml: no such scenario file"):
        load_scenario(tmp_path / "nope.toml")


def test_not_toml(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[plant\nmodel = 1\n")
    with pytest.raises(ScenarioError, match=r"bad.toml: not valid TOML"):
        load_scenario(f)


def test_directory_and_binary(tmp_path):
    with pytest.raises(ScenarioError, match="is a directory"):
        load_scenario(tmp_path)
    f = tmp_path / "bin.toml"
    f.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ScenarioError, match="not a UTF-8 text file"):
        load_scenario(f)


def test_name_defaults_to_file_stem(tmp_path):
    f = tmp_path / "my_case.toml"
    f.write_text((SCENARIOS / "ex2_case1.toml").read_text().replace('name = "ex2_case1"\n', ""))
    assert load_scenario(f).name == "my_case"
    with pytest.raises(ScenarioError, match="name: is required"):
        scenario_from_dict(edit(base(), "name", DELETE), where="x.toml")


def test_scalars_and_lists_broadcast():
    d = edit(base(), "controller.varsigma", [0.1, 0.3])
    d = edit(d, "controller.fuzzy", {"centres": [-1.0, 0.0, 1.0], "width": 0.5})
    sc = scenario_from_dict(d, where="x.toml")
    np.testing.assert_allclose(sc.controller.varsigma, [0.1, 0.3])
    assert sc.controller.g == 3 and sc.controller.width == 0.5


def test_a_misspelt_table_is_named_as_unknown(tmp_path):
    """[refrence] is flagged, not reported as a missing [reference]."""
    from ftcf_fmu.scenario import load_scenario

    text = (SCENARIOS / "ex2_case1.toml").read_text().replace("[reference]", "[refrence]")
    f = tmp_path / "typo.toml"
    f.write_text(text)
    with pytest.raises(ScenarioError, match=r"refrence: unknown key \(allowed here: "):
        load_scenario(f)


def test_list_entries_are_counted_from_1_in_messages(tmp_path):
    """one convention, as l1[1], x0[1] and the sweep's plant.x0[1]."""
    text = (SCENARIOS / "ex2_case1.toml").read_text().replace("x0 = [0.2, 0.5]", 'x0 = [0.2, "a"]')
    f = tmp_path / "idx.toml"
    f.write_text(text)
    with pytest.raises(ScenarioError, match=r"plant\.x0\[2\]: expected a number, got a string"):
        load_scenario(f)
