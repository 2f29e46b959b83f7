"""Random FMI 2.0 call sequences on every FMU the project builds, each in a fresh process
(the sequence generator is tests/fmi_sequence.py).

Properties, per sequence: the process neither crashes nor aborts (exit code 0); an
illegal call (for the state of the FMI 2.0 co-simulation state machine, or with an
unknown value reference, an output or a fixed parameter after initialization) returns
fmi2Error, fmi2Discard or fmi2Fatal, with a log message; a legal call that fails logs
why; a clean sequence (no odd value set) never reads a non-finite output; after a
rollback with fmi2SetFMUstate (or a serialize round trip) the same step gives
bit-identical outputs. Budget: ``FTCF_FUZZ_SEQUENCES`` sequences per FMU (default 1)
of up to 400 calls; docs/reliability.md has the long run.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import Counter

import pytest
from ci_skips import needs
from conftest import ROOT
from fuzzing import report

pytestmark = pytest.mark.fuzz

DRIVER = ROOT / "tests" / "fmi_sequence.py"
SEQUENCES = int(os.environ.get("FTCF_FUZZ_SEQUENCES", 1))
STATUS = {0: "fmi2OK", 1: "fmi2Warning", 2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal"}
TOTALS: Counter = Counter()
FATAL_WHERE: Counter = Counter()


def _run(path, seed: int) -> dict:
    r = subprocess.run(
        [sys.executable, str(DRIVER), str(path), str(seed), "400"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, f"seed {seed}: exit {r.returncode}\n{r.stderr[-2000:]}"
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def every_fmu(built_fmus):
    return built_fmus


@pytest.mark.parametrize(
    "name",
    [
        "FtcfController2",
        "FtcfController3",
        "FtcfPid2",
        "FtcfAdrc2",
        "FtcfPlantVanDerPol",
        "FtcfPlantPulledCar",
        "FtcfPlantTunnelDiode",
        "FtcfReference",
        "FtcfController2Native",
        "FtcfController3Native",
        "FtcfPlantVanDerPolNative",
        "FtcfPlantPulledCarNative",
        "FtcfPlantTunnelDiodeNative",
        "FtcfReferenceNative",
    ],
)
def test_random_call_sequences(every_fmu, name):
    if name not in every_fmu:
        needs("cc", "no native FMUs on this machine (CasADi or a C compiler missing)")
    kind = "native" if name.endswith("Native") else "pythonfmu"
    for seed in range(SEQUENCES):
        out = _run(every_fmu[name], 1000 + seed)
        assert out["violations"] == [], (name, seed, out["violations"])
        TOTALS[f"{kind}: sequences"] += 1
        for c in out["calls"]:
            TOTALS[f"{kind}: calls"] += 1
            what = (
                "illegal"
                if not c["legal"]
                else "legal, odd values or reference"
                if c.get("odd")
                else "legal"
            )
            TOTALS[f"{kind}: {what} -> {STATUS.get(c['status'], c['status'])}"] += 1
            if c["status"] == 4:
                FATAL_WHERE[f"{kind} {c['call']} in {c['state']}"] += 1
    if kind == "native":
        assert not any(k.startswith("native") for k in FATAL_WHERE), FATAL_WHERE
    report("fmi_fuzz", {**TOTALS, **{f"fatal: {k}": v for k, v in FATAL_WHERE.items()}})
