"""The law and the project's plants as python-control systems (python-control 0.10).

A python-control user interconnects the law with a plant of their own and runs
``control.input_output_response`` (docs/api.md)::

    law = law_iosystem(sc.controller)          # inputs x1..xn, xd, xd_dot; output u
    plant = plant_iosystem(sc)                 # input u; outputs x1..xn
    loop = control.interconnect([plant, law], inplist=["xd", "xd_dot"],
                                outlist=["x1", "x2", "u"])

Signal names: ``x1..xn`` (the plant's state, the law's measured inputs), ``xd``,
``xd_dot`` (the reference and its derivative), ``u`` (the control). The law's states are
its flat state vector (:class:`ftcf_fmu.core.ControllerState`), named ``z1[m]``,
``z2[m]``, ``psi[m]``, ``xi[m]``, ``theta_hat[m,j]`` (1-based, as in docs/law.md), with
:func:`law_initial_state` its initial value (docs/law.md §6.6). The law runs in
continuous time here, as in the monolithic engine (:func:`ftcf_fmu.simulate_monolithic`),
not sampled with a held ``u`` as in the FMUs and the sampled engine.
"""

from __future__ import annotations

import numpy as np

from ftcf_fmu.compiled.cache import fast_law
from ftcf_fmu.core import ControllerParams, Law
from ftcf_fmu.errors import ParameterError

__all__ = ["law_initial_state", "law_iosystem", "plant_iosystem", "reference_inputs"]


def _control():
    try:
        import control  # deferred: control, 1145 ms at start-up
    except ImportError:  # pragma: no cover - a dependency of the package
        raise ImportError("ftcf_fmu.control needs python-control: pip install control") from None
    return control


def _state_names(law: Law) -> list[str]:
    n, g = law.n, law.g
    names = [f"z1[{m}]" for m in range(1, n)] + [f"z2[{m}]" for m in range(1, n)]
    names += [f"psi[{m}]" for m in range(1, n + 1)] + [f"xi[{m}]" for m in range(1, n + 1)]
    names += [f"theta_hat[{m},{j}]" for m in range(1, n + 1) for j in range(1, g + 1)]
    return names


def law_iosystem(params: ControllerParams, *, name: str = "law"):
    """The law of ``params`` as a ``control.NonlinearIOSystem``.

    It evaluates the generated C of the law where a C compiler is there (the same
    functions as the native FMUs), else the numpy law (:class:`~ftcf_fmu.core.Law`).
    Inputs ``x1..xn``, ``xd``, ``xd_dot``; output ``u`` (52); states the law's flat
    state (module docstring). ``params`` is validated when it is built
    (:class:`~ftcf_fmu.core.ControllerParams`).

    Raises
    ------
    ParameterError
        ``params`` is not a ControllerParams.
    """
    control = _control()
    if not isinstance(params, ControllerParams):
        raise ParameterError(
            f"params = {params!r} is not a ControllerParams (scenario.controller, or "
            "ControllerParams(n=..., ...))"
        )

    law = Law(params)  # the names and sizes; the evaluations in C where it can be had
    fast = fast_law(params) or law
    n = law.n
    last: list = [None, None, None]  # python-control asks for u and ds at the same point

    def evaluate(s, v):
        if last[0] is None or not (np.array_equal(last[0], s) and np.array_equal(last[1], v)):
            u, ds, _ = fast.rhs(s, v[:n], v[n], v[n + 1])
            last[:] = [np.array(s), np.array(v), (np.atleast_1d(u), ds)]
        return last[2]

    def update(t, s, v, _params):
        return evaluate(s, v)[1]

    def output(t, s, v, _params):
        return evaluate(s, v)[0]

    return control.nlsys(
        update,
        output,
        name=name,
        states=_state_names(law),
        outputs=["u"],
        inputs=[f"x{m}" for m in range(1, n + 1)] + ["xd", "xd_dot"],
    )


def law_initial_state(params: ControllerParams, x0, xd0: float, xd_dot0: float) -> np.ndarray:
    """The law's initial state for the plant's ``x0`` and the reference at the start
    (docs/law.md §6.6; the same as every engine's)."""
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (params.n,) or not np.all(np.isfinite(x0)):
        raise ParameterError(f"x0 = {x0.tolist()} is not {params.n} finite numbers")
    return Law(params).initial_state(x0, float(xd0), float(xd_dot0))


def plant_iosystem(scenario, *, name: str = "plant"):
    """The plant of a scenario (a built-in plant or one from equations; its parameters
    and disturbance ``d(t)``) as a ``control.NonlinearIOSystem``: input ``u``, states
    and outputs ``x1..xn``.

    Raises
    ------
    ParameterError
        The scenario's plant is an FMU (run it with the engines, or wrap its ODE).
    """
    control = _control()
    if scenario.plant_fmu is not None:
        raise ParameterError(
            f"scenario {scenario.name!r}: its plant is an FMU, which plant_iosystem does not "
            "wrap; plant_iosystem takes a built-in plant or one from equations"
        )
    plant = scenario.make_plant()
    names = [f"x{m}" for m in range(1, scenario.n + 1)]

    def update(t, x, v, _params):
        return plant.rhs(t, x, v[0])

    return control.nlsys(update, None, name=name, inputs=["u"], states=names, outputs=names)


def reference_inputs(scenario, time) -> np.ndarray:
    """``[xd(t), xd_dot(t)]`` of the scenario's reference at the times ``time``, shape
    (2, len(time)): the ``U`` of ``control.input_output_response``."""
    xd, xd_dot = scenario.reference.evaluate(np.asarray(time, dtype=float))
    return np.vstack([xd, xd_dot])
