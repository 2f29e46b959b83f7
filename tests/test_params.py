import warnings

import numpy as np
import pytest

from ftcf_fmu.core.params import DEFAULTS, ControllerParams
from ftcf_fmu.errors import ConditionWarning, ParameterError

# Parameters that satisfy every condition of the proof: no warning expected.
CLEAN = dict(l1=2.0)


@pytest.mark.parametrize(
    "changes, message",
    [
        (dict(alpha1=[1.2]), r"alpha1\[1\] = 1.2 is outside \(0.5, 1\)"),
        (dict(alpha1=0.5), r"alpha1\[1\] = 0.5 is outside \(0.5, 1\)"),
        (dict(alpha2=1.3), r"alpha2\[1\] = 1.3 is outside \(1, 1.25\)"),
        (dict(alpha2=1.3, p=0.5), None),
        (dict(alpha2=1.0), r"alpha2\[1\] = 1 is outside \(1, 1.25\)"),
        (dict(eta=1.0), r"eta\[1\] = 1 is outside \(0, 1\)"),
        (dict(eta=0.0), r"eta\[1\] = 0 is outside \(0, 1\)"),
        (dict(c1=0.0), r"c1\[1\] = 0 is outside \(0, inf\)"),
        (dict(c2=-1.0), r"c2\[1\] = -1 is outside \(0, inf\)"),
        (dict(gamma1=1.0), r"gamma1 = 1 is outside \(0, 1\)"),
        (dict(gamma1=0.0), r"gamma1 = 0 is outside \(0, 1\)"),
        (dict(gamma2=1.0), r"gamma2 = 1 is outside \(1, inf\)"),
        (dict(epsilon=0.0), r"epsilon = 0 is outside \(0, inf\)"),
        (dict(varsigma=[0.2, -0.1]), r"varsigma\[2\] = -0.1 is outside \(0, inf\)"),
        (dict(r1=0.0), r"r1\[1\] = 0 is outside \(0, inf\)"),
        (dict(l1=[2.0, 0.0]), r"l1\[2\] = 0 is outside \(0, inf\)"),
        (dict(l2=-1.0), r"l2\[1\] = -1 is outside \[0, inf\)"),
        (dict(l3=-0.5), r"l3\[1\] = -0.5 is outside \[0, inf\)"),
        (dict(p=0.0), r"p = 0 is outside \(0, inf\)"),
        (dict(epsilon=float("nan")), r"epsilon = nan is outside \(0, inf\)"),
        (dict(gamma2=float("inf")), r"gamma2 = inf is outside \(1, inf\)"),
        (dict(l1=[2.0, 2.0, 2.0]), r"l1 has 3 values, expected 1 or 2"),
        (dict(c1=[1.0, 2.0]), r"c1 has 2 values, expected 1 or 1"),
        (dict(epsilon="0.1"), r"epsilon = '0.1' must be a number"),
        (dict(epsilon=True), r"epsilon = True must be a number"),
        (dict(observer_init="x"), r"observer_init = 'x' is not one of"),
        (dict(filter_init="y"), r"filter_init = 'y' is not one of"),
        (dict(width=0.0), r"width = 0.0 is outside"),
        (dict(n=0), r"n = 0 must be an integer >= 1"),
        (dict(n=2.5), r"n = 2.5 must be an integer >= 1"),
    ],
)
def test_out_of_range_names_parameter_value_and_range(changes, message):
    kw = {**CLEAN, **changes}
    if message is None:
        ControllerParams(**kw)
        return
    with pytest.raises(ParameterError, match=message):
        ControllerParams(**kw)


def test_parameter_error_is_a_value_error():
    with pytest.raises(ValueError):
        ControllerParams(alpha1=2.0)


def test_paper_gains_warn_but_run():
    # docs/law.md §6.7: l_{m,1} = 0.15 breaks the proof's l_{m,1} > 1; a warning, not an error.
    with pytest.warns(ConditionWarning, match=r"l1\[1\] = 0.15 is not > 1"):
        p = ControllerParams(l1=0.15)
    assert np.all(p.l1 == 0.15)


@pytest.mark.parametrize("name", ["l2", "l3"])
def test_zero_robust_gain_warns(name):
    with pytest.warns(ConditionWarning, match=rf"{name}\[1\] = 0"):
        ControllerParams(**{**CLEAN, name: 0.0})


def test_clean_parameters_do_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ControllerParams(**CLEAN)


@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_broadcast_and_sizes(n):
    p = ControllerParams(n=n, **CLEAN, varsigma=[0.1 * (m + 1) for m in range(n)])
    assert p.l1.shape == (n,)
    assert p.c1.shape == (n - 1,)
    np.testing.assert_allclose(p.varsigma, 0.1 * np.arange(1, n + 1))
    assert p.state_size == 2 * (n - 1) + 2 * n + n * p.g
    with pytest.raises(ValueError):
        p.l1[0] = 5.0  # read-only


def test_defaults_are_the_documented_ones():
    p = ControllerParams(n=2)
    d = p.as_dict()
    for key, value in DEFAULTS.items():
        got = d[key]
        if isinstance(value, (list, tuple)):
            assert tuple(got) == tuple(value), key
        elif isinstance(got, list):
            assert all(v == value for v in got), key
        else:
            assert got == value, key
    import ftcf_fmu.core.params as mod

    for key in DEFAULTS:
        assert key in mod.__doc__, f"default of {key} is not documented in the module docstring"


def test_replace_validates():
    p = ControllerParams(**CLEAN)
    assert p.replace(c1=5.0).c1[0] == 5.0
    with pytest.raises(ParameterError, match=r"alpha1\[1\] = 0.2"):
        p.replace(alpha1=0.2)
    with pytest.raises(ParameterError, match="unknown controller parameter"):
        p.replace(bogus=1.0)


def test_every_bad_parameter_is_named_not_only_the_first():
    with pytest.raises(ParameterError) as info:
        ControllerParams(alpha1=[1.2], eta=2.0, gamma1=-1.0, width=0.0)
    msg = str(info.value)
    for part in (
        "alpha1[1] = 1.2 is outside (0.5, 1)",
        "eta[1] = 2 is outside (0, 1)",
        "gamma1 = -1 is outside (0, 1)",
        "width = 0.0 is outside (0, inf)",
    ):
        assert part in msg, (part, msg)
