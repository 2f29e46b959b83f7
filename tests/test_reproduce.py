"""ftcf reproduce: the paper's five cases through the co-simulation master."""

import json
import re

import pytest
from conftest import ROOT

from ftcf_fmu.cli import main
from ftcf_fmu.studies.reproduce import PAPER_CASES, PAPER_FIGURES


@pytest.mark.slow
def test_reproduce_writes_figures_and_a_report_and_the_claims_hold(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out)]) == 0
    numbers = sorted(n for figs in PAPER_FIGURES.values() for n in figs.values())
    assert numbers == list(range(2, 16))  # the paper's Figures 2-15
    for case, figs in PAPER_FIGURES.items():
        for panel, num in figs.items():
            png = out / f"fig{num:02d}_{case}_{panel}.png"
            head = png.read_bytes()[:24]
            assert head[:8] == b"\x89PNG\r\n\x1a\n", png
            # a whole-run panel and a zoom of the first seconds: wider than the old 640 px
            width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
            assert (width, height) == (1200, 456), png
    report = (out / "report.md").read_text()
    for case, figs in PAPER_FIGURES.items():
        for panel, num in figs.items():  # the caption names the figure the file is
            assert f"**Figure {num} of the paper: {panel}**" in report
            assert f"(fig{num:02d}_{case}_{panel}.png)" in report
    assert re.search(r"every signal at every step, \d+ MB", report)
    rows = [line for line in report.splitlines() if line.startswith("| ex")]
    assert [r.split("|")[1].strip() for r in rows] == list(PAPER_CASES)
    for case, row in zip(PAPER_CASES, rows, strict=True):
        s = json.loads((out / f"{case}.json").read_text())
        assert s["engine"] == "cosim"
        assert s["claim_holds"], case
        assert row.rstrip().endswith("| pass |")
        measured = float(row.split("|")[3])
        assert measured == pytest.approx(s["max_abs_error_after"], rel=1e-3)
        assert measured < s["band"]
    assert re.search(r"communication step h = 0.001 s", report)
    # docs/results.md quotes these five figures of the co-simulation, in this order
    quoted = re.search(
        r"h = 1 ms\) the same five rows read ([\d.e+\-, and]+?), all pass",
        " ".join((ROOT / "docs" / "results.md").read_text().split()),
    )
    figures = re.findall(r"\d\.\d{3}e-\d\d", quoted.group(1))
    got = [json.loads((out / f"{c}.json").read_text())["max_abs_error_after"] for c in PAPER_CASES]
    assert figures == [f"{v:.3e}" for v in got]
    assert "pass" in capsys.readouterr().out


def test_the_error_panels_draw_the_envelope_not_the_dives_to_zero():
    """The error panels plot log |x1 - xd|: every zero crossing drew a spike towards
    1e-12 (one fell on the claim line of Figure 11). The envelope has none."""
    import numpy as np

    from ftcf_fmu.studies.reproduce import envelope

    t = np.linspace(0.0, 10.0, 10001)
    e = np.abs(1e-3 * np.sin(7 * t))  # crosses zero every 0.45 s
    env = envelope(t, e, 0.5)
    assert np.all(env >= e)
    assert env[100:-100].min() > 0.5e-3 and e.min() < 1e-6
    np.testing.assert_array_equal(envelope(t, e, 0.0), e)
