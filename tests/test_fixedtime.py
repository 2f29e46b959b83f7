"""The fixed-time study: the two settling-time bounds and the study's table."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import load
from scipy.integrate import quad

from ftcf_fmu.errors import InputError, SimulationError
from ftcf_fmu.studies.fixedtime import (
    aldana_lopez_bound,
    bounds_for,
    comparison_settling_time,
    lemma3_bound,
    read_table,
    settling_times,
    study,
    write_table,
)


@pytest.mark.parametrize(
    "alpha, beta, p, q, k",
    [(8.0, 4.0, 0.7, 1.6, 1.0), (2.0, 3.0, 0.5, 2.0, 1.5), (1.0, 0.1, 0.2, 3.0, 0.8)],
)
def test_aldana_lopez_bound_is_the_supremum_of_the_settling_time(alpha, beta, p, q, k):
    def rate(x):
        return (alpha * x**p + beta * x**q) ** k

    exact = quad(lambda x: 1 / rate(x), 0, 1)[0] + quad(lambda x: 1 / rate(x), 1, math.inf)[0]
    assert aldana_lopez_bound(alpha, beta, p, q, k) == pytest.approx(exact, rel=1e-7)


def test_lemma3_bound_is_above_the_least_bound_for_the_paper_gains():
    b = bounds_for(load("ex2_case1"))
    assert b["lemma3"] == pytest.approx(1 / (8 * 2**0.85 * 0.15) + 1 / (4 * 2**1.3 * 0.3))
    assert b["aldana_lopez"] < b["lemma3"]


def test_comparison_settling_time_closed_forms():
    # Finite-time only (c = l3 = 0): T = (x0^(1-g) - b^(1-g)) / (l2 (1 - g)).
    t = comparison_settling_time(2.0, 0.01, c=0.0, l2=3.0, l3=0.0, gamma1=0.7, gamma2=1.6)
    assert t == pytest.approx((2.0**0.3 - 0.01**0.3) / (3.0 * 0.3), rel=1e-9)
    # Linear only: T = ln(x0 / b) / c.
    t = comparison_settling_time(5.0, 0.01, c=0.4, l2=0.0, l3=0.0, gamma1=0.7, gamma2=1.6)
    assert t == pytest.approx(math.log(500) / 0.4, rel=1e-9)
    # Fixed-time: bounded by the least bound for every x0.
    big = comparison_settling_time(1e8, 1e-9, c=0.0, l2=8.0, l3=4.0, gamma1=0.7, gamma2=1.6)
    assert big < aldana_lopez_bound(8.0, 4.0, 0.7, 1.6) and big > 0.99 * aldana_lopez_bound(
        8.0, 4.0, 0.7, 1.6
    )
    assert comparison_settling_time(0.001, 0.01, c=1, l2=1, l3=1, gamma1=0.5, gamma2=2) == 0.0


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: lemma3_bound(1.0, 1.0, 0.5, 0.9), "b3 k < 1 < b4 k"),
        (lambda: aldana_lopez_bound(1.0, 0.0, 0.5, 2.0), "alpha, beta, k > 0"),
    ],
)
def test_bounds_refuse_exponents_outside_their_conditions(call, message):
    with pytest.raises(InputError, match=message):
        call()


def test_study_table_shows_phi_settling_faster_than_kappa(tmp_path):
    sc = load("ex2_case1")
    rows = study(
        sc,
        e0=np.array([0.1, 3.0]),
        laws=("fixed_time", "fixed_time_l1_5"),
        stop_time=8.0,
        bands=(0.05,),
    )
    assert [(r["law"], r["e0"]) for r in rows] == [
        ("fixed_time", 0.1),
        ("fixed_time", 3.0),
        ("fixed_time_l1_5", 0.1),
        ("fixed_time_l1_5", 3.0),
    ]
    paper_big = rows[1]
    # docs/law.md §4: phi_1 settles quickly, kappa_1 = phi_1 + psi_1 waits for psi_1 (l1 = 0.15).
    assert paper_big["settle_phi1_0.05"] < 2.0
    assert paper_big["settle_kappa1_0.05"] > 2 * paper_big["settle_phi1_0.05"]
    # A larger l_{1,1} shortens the tail of kappa_1.
    assert rows[3]["settle_kappa1_0.05"] < paper_big["settle_kappa1_0.05"]
    write_table(rows, tmp_path / "t.csv")
    again = read_table(tmp_path / "t.csv")
    assert again[1]["settle_kappa1_0.05"] == pytest.approx(paper_big["settle_kappa1_0.05"], 1e-5)


def test_study_refuses_an_unknown_law():
    with pytest.raises(InputError, match="law 'fast' is not one of"):
        study(load("ex2_case1"), e0=[0.1], laws=("fast",), stop_time=0.1)


def test_study_settling_times_do_not_depend_on_the_step():
    # The study runs RK4 at h = 1 ms; at h = 0.25 ms the settling times move by < 10 ms
    # (docs/comparison.md), so they are the closed loop's and not the integrator's.
    sc = load("ex2_case1")
    kw = {
        "e0": np.array([0.1, 3.0]),
        "laws": ("fixed_time", "finite_time"),
        "stop_time": 3.0,
        "bands": (0.05,),
    }
    coarse, fine = study(sc, step=1e-3, **kw), study(sc, step=2.5e-4, **kw)
    for a, b in zip(coarse, fine, strict=True):
        for key in ("settle_phi1_0.05", "settle_kappa1_0.05"):
            same = a[key] == b[key]  # both inf: not settled within the horizon
            assert same or abs(a[key] - b[key]) < 0.01, (a["law"], a["e0"], key)
    assert coarse[1]["settle_phi1_0.05"] > 0.3  # the large error takes a while


def test_cli_fixed_time_writes_table_report_and_figures(tmp_path, capsys):
    from ftcf_fmu.cli import main

    out = tmp_path / "ft"
    assert main(["fixed-time", "--points", "2", "--stop-time", "0.5", "--out", str(out)]) == 0
    rows = read_table(out / "fixed_time.csv")
    assert len(rows) == 2 * 5 and {r["e0"] for r in rows} == {0.001, 10.0}
    for f in ("fixed_time.md", "fixed_time_0.01.png", "fixed_time_0.05.png"):
        assert (out / f).stat().st_size > 0
    # The report and the figures again from the table alone.
    (out / "fixed_time.md").unlink()
    assert (
        main(
            [
                "fixed-time",
                "--table",
                str(out / "fixed_time.csv"),
                "--stop-time",
                "0.5",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert "Lemma 3 (Polyakov) 0.800759 s" in (out / "fixed_time.md").read_text()
    assert main(["fixed-time", "--table", str(tmp_path / "none.csv")]) == 2
    assert "no such file" in capsys.readouterr().err


@pytest.mark.parametrize(
    "signal, expect",
    [
        ([0.0, 0.0, 0.0, 0.0], [0.0, 0.0]),  # never outside either band
        ([1.0, 0.2, 0.04, 0.0], [2.0, 3.0]),  # the sample after the last one outside
        ([1.0, 0.0, 0.0, 0.3], [math.inf, math.inf]),  # outside at the end: not settled
        ([1.0, math.nan, 0.02, 0.0], [2.0, 3.0]),  # a NaN counts as outside
        ([-1.0, -0.01, 0.0, 0.0], [1.0, 2.0]),  # the magnitude, and |.| = band is outside
    ],
)
def test_settling_times_on_samples(signal, expect):
    t = 10.0 + np.arange(4.0)  # measured from the first sample
    assert settling_times(t, np.array(signal), (0.05, 0.01)).tolist() == expect


def test_the_monolithic_study_agrees_with_the_batch_path_and_keeps_a_diverged_run(tmp_path):
    """What differs: RK4 at a fixed 1 ms over every run at once (batch) against each run
    on CVODE's adaptive steps, sampled every 1 ms (monolithic)."""
    sc = load("ex2_case1")
    kw = {"laws": ("fixed_time", "finite_time"), "stop_time": 3.0, "bands": (0.05,)}
    e0 = np.array([0.1, 3.0])
    batch = study(sc, e0=e0, engine="batch", **kw)
    mono = study(sc, e0=e0, engine="monolithic", **kw)
    for a, b in zip(batch, mono, strict=True):
        assert a["method"].startswith("batch: RK4") and b["method"].startswith("cvode ")
        assert a["status"] == b["status"] == "ok"
        for key in ("settle_phi1_0.05", "settle_kappa1_0.05"):
            same = a[key] == b[key]  # both inf: not settled within the horizon
            assert same or abs(a[key] - b[key]) < 0.01, (a["law"], a["e0"], key)
        assert b["peak_u"] == pytest.approx(a["peak_u"], rel=0.02)
    assert mono[1]["settle_phi1_0.05"] > 0.3  # the large error takes a while
    # e0 = 1e6 on the pulled car: the state overflows within 0.1 ms (docs/comparison.md).
    huge = {"e0": np.array([0.1, 1e6]), "laws": ("fixed_time",), "stop_time": 0.5}
    rows = study(sc, engine="monolithic", bands=(0.05,), **huge)
    assert rows[0]["status"] == "ok" and rows[0]["settle_phi1_0.05"] < 0.5
    assert rows[1]["status"].startswith("diverged at t = ")
    assert math.isinf(rows[1]["settle_phi1_0.05"]) and math.isinf(rows[1]["settle_kappa1_0.05"])
    with pytest.raises(SimulationError, match="non-finite"):
        study(sc, engine="batch", bands=(0.05,), **huge)
    # The table keeps the text columns.
    write_table(rows, tmp_path / "t.csv")
    again = read_table(tmp_path / "t.csv")
    assert [r["status"] for r in again] == [r["status"] for r in rows]
    assert again[0]["method"] == rows[0]["method"]


def test_study_refuses_an_unknown_engine():
    with pytest.raises(InputError, match="engine 'rk4' is not one of batch, monolithic"):
        study(load("ex2_case1"), e0=[0.1], engine="rk4", stop_time=0.1)
