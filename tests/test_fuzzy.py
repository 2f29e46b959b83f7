import numpy as np
import pytest

from ftcf_fmu.core.fuzzy import FuzzySystem, basis_all
from ftcf_fmu.errors import InputError, ParameterError

CENTRES = np.array([-2.0, -1.0, 0.0, 1.0, 2.0])


def naive_basis(x, centres, width):
    """Direct evaluation of Lemma 4 (no log-sum-exp): fine for moderate x."""
    out = []
    for m in range(1, len(x) + 1):
        mu = np.array([np.prod(np.exp(-((x[:m] - c) ** 2) / width**2)) for c in centres])
        out.append(mu / mu.sum())
    return np.array(out)


@pytest.mark.parametrize(
    "x", [[0.0, 0.0], [0.3, -0.7], [1.5, 2.5, -0.5], [-1.0], [0.1, 0.2, 0.3, 0.4]]
)
def test_basis_equals_direct_formula(x):
    x = np.array(x)
    got = basis_all(x, CENTRES, 1.0)
    np.testing.assert_allclose(got, naive_basis(x, CENTRES, 1.0), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e2, 1e4, 1e6, -1e6])
@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_basis_finite_and_sums_to_one_far_from_centres(scale, n):
    rng = np.random.default_rng(n)
    x = scale * rng.uniform(-1, 1, size=(50, n))
    x[0] = scale  # every coordinate at the extreme
    b = basis_all(x, CENTRES, 1.0)
    assert b.shape == (50, n, CENTRES.size)
    assert np.all(np.isfinite(b))
    assert np.all(b >= 0)
    np.testing.assert_allclose(b.sum(axis=-1), 1.0, rtol=0, atol=1e-12)


def test_basis_far_away_selects_nearest_centre():
    b = basis_all(np.array([1e6]), CENTRES, 1.0)
    assert b[0, -1] == pytest.approx(1.0)


def test_naive_formula_would_fail_where_ours_does_not():
    # The reason for log-sum-exp: exp underflows to 0 for every rule at x = 50.
    with np.errstate(invalid="ignore"):
        naive = naive_basis(np.array([50.0]), CENTRES, 1.0)
    assert np.all(np.isnan(naive))
    assert np.all(np.isfinite(basis_all(np.array([50.0]), CENTRES, 1.0)))


@pytest.mark.parametrize(
    "centres, width, match",
    [
        ([], 1.0, "non-empty"),
        ([0.0, 0.0], 1.0, "strictly increasing"),
        ([1.0, 0.0], 1.0, "strictly increasing"),
        ([0.0, np.nan], 1.0, "finite"),
        ([0.0, 1.0], 0.0, r"width = 0.0 is outside \(0, inf\)"),
        ([0.0, 1.0], -1.0, r"width = -1.0 is outside"),
    ],
)
def test_fuzzy_parameter_errors(centres, width, match):
    with pytest.raises(ParameterError, match=match):
        FuzzySystem(centres, width)


def test_fuzzy_validated_tier_rejects_nan():
    fs = FuzzySystem(CENTRES, 1.0)
    with pytest.raises(InputError, match="finite"):
        fs.basis([0.0, np.nan])
    assert fs.g == 5
