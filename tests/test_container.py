"""The closed loop as one FMU container (fmu-manipulation-toolbox), run with fmpy.

The container runs in this test process, after the other tests have loaded and
freed pythonfmu FMUs: the segmentation fault that this once caused (a logger thunk
of ``ftcf_fmu.engines.master`` freed while fmpy's logger proxy still pointed at it) is
fixed, see ``ftcf_fmu/engines/master.py`` and ``docs/fmus.md``."""

from __future__ import annotations

import fmu_manipulation_toolbox  # noqa: F401 (required: a missing one fails, never skips)
import numpy as np
import pytest
from ci_skips import needs_native
from conftest import load
from fmpy.validation import validate_fmu

from ftcf_fmu.cli import main


@pytest.fixture(scope="module")
def container(tmp_path_factory):
    path = tmp_path_factory.mktemp("container") / "ex2_case1_loop.fmu"
    assert main(["container", "scenarios/ex2_case1.toml", "--out", str(path.parent)]) == 0
    return path


def test_container_is_valid(container):
    assert validate_fmu(str(container)) == []
    assert container.with_suffix(".csv").read_text().startswith("rule;from_fmu")


def test_container_agrees_with_ftcf_run(container):
    """The container steps its FMUs side by side, so u reaches the plant one step
    later than on the Gauss-Seidel master: measured 1.6e-3 at most (in the first
    second, where |u| is near 49) and 2.8e-4 for t >= 2 s; stated bounds 2.5e-3 and
    5e-4."""
    from fmpy import simulate_fmu

    from ftcf_fmu.engines.cosim import simulate_cosim

    res = simulate_fmu(str(container), stop_time=5.0, output_interval=1e-3)
    tr = simulate_cosim(load("ex2_case1"), stop_time=5.0, progress=False)
    d = np.abs(res["x[1]"] - tr.x[:, 0])
    r = dict(
        dt=float(np.abs(res["time"] - tr.time).max()),
        max=float(d.max()),
        late=float(d[tr.time >= 2.0].max()),
        xd=float(np.abs(res["xd"] - tr.xd).max()),
    )
    assert r["dt"] < 1e-9
    assert r["max"] < 2.5e-3
    assert r["late"] < 5e-4
    assert r["xd"] < 1e-12
    assert r["max"] > 1e-5  # a different coupling, not the same run read twice


def test_container_carries_the_scenario_start_values(tmp_path):
    import dataclasses

    from fmpy import simulate_fmu

    from ftcf_fmu.errors import ScenarioError
    from ftcf_fmu.interop.container import build_container

    sc = dataclasses.replace(load("ex2_case1"), x0=(0.3, -0.2))
    path = build_container(sc, tmp_path / "moved.fmu")
    res = simulate_fmu(str(path), stop_time=0.01, output_interval=1e-3)
    with pytest.raises(ScenarioError) as info:
        build_container(sc, tmp_path / "x.zip")
    r = dict(x1=float(res["x[1]"][0]), err=str(info.value))
    assert r["x1"] == 0.3
    assert "must end in .fmu" in r["err"]


def test_native_container_equals_the_pythonfmu_container(container, tmp_path):
    """The same loop of the native FMUs (no Python in the container): measured 2e-16."""
    from fmpy import simulate_fmu

    from ftcf_fmu.fmu.native.build import native_unavailable

    why = native_unavailable()
    if why:
        needs_native(f"native FMUs not built: {why}")
    path = tmp_path / "ex2_case1_loop.fmu"
    assert main(["container", "scenarios/ex2_case1.toml", "--native", "--out", str(tmp_path)]) == 0
    assert validate_fmu(str(path)) == []
    assert "FtcfController2Native.fmu" in path.with_suffix(".csv").read_text()
    a = simulate_fmu(str(container), stop_time=2.0, output_interval=1e-3)
    b = simulate_fmu(str(path), stop_time=2.0, output_interval=1e-3)
    assert np.max(np.abs(a["x[1]"] - b["x[1]"])) < 1e-9
    assert np.max(np.abs(a["u"] - b["u"])) < 1e-9 * np.max(np.abs(a["u"]))


def test_the_toolbox_s_expected_messages_become_one_note_and_others_pass(tmp_path, capsys):
    import logging

    from ftcf_fmu.interop.container import _ToolboxMessages

    assert main(["container", "scenarios/ex2_case1.toml", "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "is not connected" not in err and "Loop of links" not in err
    assert "ftcf: note: 19 messages of the toolbox" in err and err.count("\n") == 1
    # a message not in the expected list is passed on, with its level
    with _ToolboxMessages() as notes:
        logging.getLogger("fmu_manipulation_toolbox").error("Input 'Port a.fmu/u' is not connected")
        logging.getLogger("fmu_manipulation_toolbox").warning(
            "Output 'Port a.fmu/z' is not connected"
        )
    notes.report()
    err = capsys.readouterr().err
    assert "ftcf: fmu-manipulation-toolbox: error: Input 'Port a.fmu/u' is not connected" in err
    assert "1 messages of the toolbox" in err
