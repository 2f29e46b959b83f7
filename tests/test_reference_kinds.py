"""The reference kinds are one table (``ftcf_fmu.core.reference.SIGNALS``): every FMU kind
runs every kind of it with the signal its entry computes, and no C names a kind.

What differs: the table's functions run by Python's ``math`` (:meth:`Reference.scalar`),
against the native reference FMUs (FMI 2.0 and 3.0: the same functions traced by CasADi
into C, dispatched by the table model.h is written from), each run by fmpy's
``simulate_fmu``. The pythonfmu reference FMU calls :meth:`Reference.scalar` itself: its
rows check its kind codes and variables, not a second computation of the signal."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from ci_skips import needs

from ftcf_fmu.core.reference import REFERENCE_CODES, REFERENCE_KINDS, Reference

ROOT = Path(__file__).resolve().parents[1]
C = ROOT / "ftcf_fmu" / "fmu" / "native" / "c"
VALUES = {"amplitude": 0.7, "frequency": 0.3, "phase": 0.2, "offset": 0.1}


@pytest.mark.parametrize("kind", REFERENCE_KINDS)
@pytest.mark.parametrize("fmu", ["FtcfReference", "FtcfReferenceNative", "FtcfReferenceNativeFmi3"])
def test_every_kind_of_the_table_runs_in_every_reference_fmu(built_fmus, fmu, kind):
    from fmpy import simulate_fmu

    if fmu not in built_fmus:  # the native FMUs are built where a C compiler is
        needs("cc", f"{fmu} is built only where a C compiler is")
    start = {"kind": REFERENCE_CODES[kind], **VALUES}
    res = simulate_fmu(
        str(built_fmus[fmu]),
        start_values=start,
        stop_time=2.0,
        step_size=0.1,
        output_interval=0.1,
        output=["xd", "xd_dot"],
    )
    ref = Reference(kind=kind, **VALUES)
    want = np.array([ref.scalar(float(t)) for t in res["time"]])
    assert len(res["time"]) == 21
    np.testing.assert_allclose(res["xd"], want[:, 0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(res["xd_dot"], want[:, 1], rtol=0, atol=1e-15)


def test_no_c_dispatches_on_a_kind_by_name():
    """The C of the FMUs and loops takes the kinds from the generated table: a kind's
    name in it would be a hand dispatch (a kind added to the table would run as
    another there)."""
    # a name as a word or inside an identifier (REF_KIND_COSINE), not inside a word
    names = re.compile(r"(?<![a-z])(" + "|".join(REFERENCE_KINDS) + r")(?![a-z])", re.IGNORECASE)
    found = {
        p.name: names.findall(re.sub(r"/\*.*?\*/", "", p.read_text(), flags=re.S))
        for p in sorted(C.glob("*.[ch]"))
    }
    assert not {k: v for k, v in found.items() if v}, found
