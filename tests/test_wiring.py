"""The closed loop's connections are read off ``core/loop.py``'s ``closed_loop``
(``wiring``), and both engines that connect the loop's parts as components make their
calls from that reading: the sampled engine's kernel plan and the Model Exchange
engine's connections (its Python path and its C driver). What differs between the two
engines: the components (generated C or Python objects against three Model Exchange
FMUs) and the integration (RK4 held over a step against CVODE); what they share is the
one reading of the wiring, which a change of ``closed_loop`` changes for both."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import load

import ftcf_fmu.core.loop as core_loop
import ftcf_fmu.engines.kernel as kernel
from ftcf_fmu.core.loop import Link, wiring
from ftcf_fmu.engines.sampled import simulate_sampled
from ftcf_fmu.scenario import Loop


def test_the_wiring_follows_closed_loop_and_changes_with_it(monkeypatch):
    """The links as closed_loop's calls make them; a closed_loop that gave the plant the
    law's u unclipped, or the law the reference before the state, reads differently."""
    want = (
        Link(("plant", "x"), ("controller", "x")),
        Link(("reference", "xd"), ("controller", "xd")),
        Link(("reference", "xd_dot"), ("controller", "xd_dot")),
        Link(("controller", "u"), ("plant", "u"), clipped=True),
    )
    assert wiring() == want

    def unclipped(t, x, s, *, law, plant, reference, clip):
        xd, xd_dot = reference(t)
        u, ds, out = law(s, x, xd, xd_dot)
        return plant(t, x, u), ds, u, out

    monkeypatch.setattr(core_loop, "closed_loop", unclipped)
    assert wiring() == (*want[:3], Link(("controller", "u"), ("plant", "u"), clipped=False))


@pytest.mark.parametrize("engine", ["sampled", "me"])
def test_both_engines_clip_where_the_wiring_says(engine, monkeypatch, built_fmus):
    """With the loop's u_max = 5 the plant gets |u| <= 5 on both engines; with a wiring
    whose last link is not clipped (the same closed_loop otherwise), it gets the law's
    u, which passes 5 on ex2_case1's first second: the engines take the clip from the
    wiring, not from a line of their own."""
    from ftcf_fmu.engines.modelexchange import simulate_me

    sc = dataclasses.replace(load("ex2_case1"), loop=Loop(u_max=5.0))
    fmus = built_fmus["FtcfController2Native"].parent

    def run():
        if engine == "sampled":
            return simulate_sampled(sc, stop_time=1.0)
        return simulate_me(sc, fmus=fmus, stop_time=1.0)

    clipped = run()
    assert np.max(np.abs(clipped.u)) <= 5.0
    links = wiring()
    monkeypatch.setattr(kernel, "wiring", lambda: (*links[:3], links[3]._replace(clipped=False)))
    free = run()
    assert np.max(np.abs(free.u)) > 5.0
