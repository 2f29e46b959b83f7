"""The co-simulation engine: a scenario mapped to FMUs and connections, run by the master.

It runs FMUs that are built already (:func:`ftcf_fmu.fmu.build.ensure_fmus`, which
``ftcf run`` and the studies call once before running): by default those in
:func:`ftcf_fmu.paths.fmu_dir`. A missing or broken FMU is an
:class:`~ftcf_fmu.errors.FmuFileError` that names it and the rebuild command.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np

from ftcf_fmu.core.law import Signals
from ftcf_fmu.core.params import ControllerParams
from ftcf_fmu.core.reference import reference_code
from ftcf_fmu.engines.master import (
    ALGORITHMS,
    Component,
    Connection,
    CosimError,
    Master,
    check_fmu_file,
)
from ftcf_fmu.errors import FmuFileError, ScenarioError
from ftcf_fmu.fmu.names import _camel, baseline_start_values, controller_start_values
from ftcf_fmu.paths import fmu_dir
from ftcf_fmu.scenario import Scenario
from ftcf_fmu.trajectory import Trajectory, nan_signals, signal_columns

__all__ = ["check_scenario_fmus", "scenario_system", "simulate_cosim"]


def check_scenario_fmus(
    sc: Scenario, fmus: Path, *, native: bool = False, interface: str = "coSimulation"
) -> None:
    """Check every FMU file the scenario's closed loop will load (the controller, plant
    and reference FMUs, their native twins with ``native``) before anything runs: an
    :class:`~ftcf_fmu.errors.FmuFileError` names the scenario, the file and the rebuild."""

    try:
        components, _, _ = scenario_system(sc, fmus, native=native)
    except ScenarioError as exc:  # a missing native twin
        raise FmuFileError(f"scenario {sc.name!r}: {exc}") from None
    for comp in components:
        # a plant FMU run through its Model Exchange interface (me_slave) needs that one
        own = "modelExchange" if comp.interface == "me" else interface
        try:
            check_fmu_file(comp.fmu, own)
        except FmuFileError as exc:
            raise FmuFileError(f"scenario {sc.name!r}: {exc}") from None


def _controller_component(sc: Scenario, fmus: Path, controller):
    """The controller FMU and its start values for ``controller``: None (the scenario's
    law), ControllerParams (a variant of the law: same FMU, other parameters),
    PidParams or AdrcParams (the baseline FMUs)."""
    from ftcf_fmu.baselines import AdrcParams, PidParams  # deferred: 1 ms at start-up

    n = sc.n
    if controller is None or isinstance(controller, ControllerParams):
        p = sc.controller if controller is None else controller
        if p.n != n:
            raise ScenarioError(f"controller is for n = {p.n}, scenario {sc.name!r} has n = {n}")
        return fmus / f"FtcfController{n}.fmu", controller_start_values(p), True
    if isinstance(controller, (PidParams, AdrcParams)):
        kind = "pid" if isinstance(controller, PidParams) else "adrc"
        if n != 2:
            raise ScenarioError(
                f"the {kind} baseline FMU is built for n = 2; scenario {sc.name!r} has n = {n}"
            )
        h = sc.experiment.step  # a sampled baseline's sample time is the loop's period
        start = baseline_start_values(controller, h * sc.loop.period_steps(h))
        return fmus / f"Ftcf{kind.capitalize()}{n}.fmu", start, False
    raise ScenarioError(
        f"controller = {controller!r} is not ControllerParams, PidParams or AdrcParams"
    )


def _twin(path: Path, native: bool) -> Path:
    """The native twin of an FMU file when ``native`` (the baselines have none)."""
    from ftcf_fmu.fmu.native.build import native_identifier  # deferred: 12 ms at start-up

    if not native or path.stem.startswith(("FtcfPid", "FtcfAdrc")):
        return path
    twin = path.with_name(native_identifier(path.stem) + ".fmu")
    if not twin.is_file():
        from ftcf_fmu.fmu.native.build import native_unavailable  # deferred: 12 ms at start-up

        why = native_unavailable() or "it was not built (ftcf build)"
        raise ScenarioError(f"no native FMU {twin}: {why}")
    return twin


def require_native_output(law) -> None:
    """Refuse (ScenarioError) a law on the output that the native FMUs do not have: they
    are generated for a differentiator of order n (a structural size, docs/law.md §9.5)."""
    if law.measurement == "output" and law.differentiator.order != law.n:
        raise ScenarioError(
            f"the native FMU of the law on the output is generated for differentiator order "
            f"n = {law.n}; order = {law.differentiator.order} runs in the pythonfmu FMU "
            "(without --native)"
        )


def _output_twin(path: Path, law) -> Path:
    """The native twin of the law on the output (docs/law.md §9.5) of the controller FMU
    ``path``."""
    from ftcf_fmu.fmu.native.build import native_identifier  # deferred: 12 ms at start-up

    require_native_output(law)
    twin = path.with_name(native_identifier(path.stem, output=True) + ".fmu")
    if not twin.is_file():
        from ftcf_fmu.fmu.native.build import native_unavailable  # deferred: 12 ms at start-up

        why = native_unavailable() or "it was not built (ftcf build)"
        raise ScenarioError(f"no native FMU {twin}: {why}")
    return twin


def scenario_system(sc: Scenario, fmus: Path, controller=None, *, native: bool = False):
    """Components, connections and recorded variables of a scenario's closed loop
    (``controller``: see :func:`_controller_component`); ``native``: the native twins
    of the controller, plant and reference FMUs (``ftcf_fmu.fmu.native.build``)."""
    n = sc.n
    c_fmu, c_start, has_signals = _controller_component(sc, fmus, controller)
    if sc.plant_fmu is not None:  # the user's plant FMU, as it is
        plant_path, plant_start = sc.plant_fmu.path, dict(sc.plant_fmu.start_values)
    else:
        plant_path, plant_start = _builtin_plant(sc, fmus, native)
    r = sc.reference

    ref_start = {
        "kind": reference_code(r.kind),
        "amplitude": r.amplitude,
        "frequency": r.frequency,
        "phase": r.phase,
        "offset": r.offset,
    }
    law = sc.controller if controller is None else controller
    if native and getattr(law, "measurement", "state") == "output":
        c_path = _output_twin(c_fmu, law)
    else:
        c_path = _twin(c_fmu, native)
    components = [
        Component("reference", _twin(fmus / "FtcfReference.fmu", native), ref_start),
        Component("controller", c_path, c_start),
        # x of a strict-feedback plant are its states: no direct feedthrough from u
        # (a plant FMU that declares one is refused when the scenario is read)
        Component(
            "plant", plant_path, plant_start, state_outputs=sc.plant_x_names, **_plant_interface(sc)
        ),
    ]
    xs = [f"plant.{x}" for x in sc.plant_x_names]
    connections = [Connection(x, f"controller.x[{m}]") for m, x in enumerate(xs, start=1)]
    connections += [
        Connection("reference.xd", "controller.xd"),
        Connection("reference.xd_dot", "controller.xd_dot"),
        Connection("controller.u", f"plant.{sc.plant_u_name}"),
    ]
    record = list(xs)
    record += ["reference.xd", "reference.xd_dot", "controller.u"]
    if has_signals:
        record += [f"controller.{c}" for c in signal_columns(n)]
    return components, connections, record


def require_cosimulation_plant(sc: Scenario, what: str) -> None:
    """Refuse (ScenarioError, one line) a plant FMU run through its Model Exchange
    interface where ``what`` (an SSP package, a container FMU) hands the FMUs to another
    host, which steps co-simulation FMUs only."""
    spec = sc.plant_fmu
    if spec is not None and spec.interface == "me":
        raise ScenarioError(
            f"scenario {sc.name!r}: {what} holds co-simulation FMUs for another host, and the "
            f"plant FMU {spec.path.name} is run through its Model Exchange interface here "
            "(ftcf integrates it between communication points; the other host would not): "
            "use ftcf run, or export the plant as a co-simulation FMU from its tool"
        )


def _plant_interface(sc: Scenario) -> dict:
    """The plant component's interface and integrator (a user's Model Exchange FMU)."""
    spec = sc.plant_fmu
    if spec is None or spec.interface != "me":
        return {}
    return {"interface": "me", "integrator": spec.integrator, "x0_states": spec.x0_states}


def _builtin_plant(sc: Scenario, fmus: Path, native: bool):
    """The built-in plant's FMU and its start values: x0, the true parameters (the
    scenario's times [loop.mismatch]) and the disturbance."""
    plant_start: dict = {f"x0[{m + 1}]": v for m, v in enumerate(sc.x0)}
    plant_start.update(sc.true_parameters if sc.loop.mismatch else sc.plant_parameters)
    d = sc.disturbance
    for m in range(sc.n):
        plant_start[f"d_amplitude[{m + 1}]"] = d.amplitude[m]
        plant_start[f"d_frequency[{m + 1}]"] = d.frequency[m]
        plant_start[f"d_phase[{m + 1}]"] = d.phase[m]
        plant_start[f"d_ext[{m + 1}]"] = 0.0
    if sc.from_equations:  # built on demand by ensure_plant_fmus (ftcf run does it)
        from ftcf_fmu.fmu.build import equation_plant_model_identifier  # deferred: 8 ms at start-up

        path = fmus / f"{equation_plant_model_identifier(sc.plant_class)}.fmu"
        if not path.is_file():
            raise ScenarioError(
                f"scenario {sc.name!r}: the FMU of its plant from equations, {path}, is not "
                "built: ftcf run builds it, or ftcf_fmu.fmu.build.ensure_plant_fmus(sc)"
            )
        return _twin(path, native), plant_start
    return _twin(fmus / f"FtcfPlant{_camel(sc.plant_model)}.fmu", native), plant_start


def simulate_cosim(
    scenario: Scenario,
    *,
    step: float | None = None,
    stop_time: float | None = None,
    algorithm: str = "gauss-seidel",
    fmus: Path | None = None,
    log=None,
    progress: bool | None = None,
    controller=None,
    native: bool = False,
    call_timeout: float | None = None,
    on_hang=None,
    loop: str | None = None,
) -> Trajectory:
    """Run a scenario as a co-simulation of its FMUs; returns the same Trajectory as the
    monolithic engine, sampled at ``t_k = t0 + k h``. ``native``: the native FMUs.
    ``call_timeout``, ``on_hang``: the master's watchdog (:meth:`Master.run`).
    ``loop``: the master's stepping loop, ``"c"``, ``"python"`` or None (C where it can
    run, :mod:`ftcf_fmu.engines.kernel`)."""
    sc = scenario
    if algorithm not in ALGORITHMS:
        raise ScenarioError(f"algorithm = {algorithm!r} is not one of {ALGORITHMS}")
    fmus = Path(fmus) if fmus else fmu_dir()
    components, connections, record = scenario_system(sc, fmus, controller, native=native)
    exp = sc.experiment
    t0, h, steps = exp.grid(step, stop_time)
    t_end = t0 + steps * h
    if sc.loop.u_max is not None:  # record what acts on the plant: u after the saturation
        pu = f"plant.{sc.plant_u_name}"
        record = [(pu if r == "controller.u" else r) for r in record]
    master = Master(
        components,
        connections,
        step=h,
        start_time=exp.start_time,
        algorithm=algorithm,
        record=record,
        log=log or (lambda m: print(f"ftcf: {sc.name}: fmu: {m}", file=sys.stderr)),
        loop=loop,
        **loop_arguments(sc, h, t_end),
    )
    bar = None
    show = sys.stdout.isatty() if progress is None else progress
    callback = None
    if show and steps >= 20000:  # about 5 s of wall time and more
        from tqdm import tqdm  # deferred: tqdm, 20 ms at start-up

        bar = tqdm(total=steps, desc=sc.name, unit="step", mininterval=0.5, leave=False)

        def callback(k, total):
            if k % 500 == 0 or k == total:
                bar.update(k - bar.n)

    try:
        data = master.run(t_end, progress=callback, call_timeout=call_timeout, on_hang=on_hang)
    except CosimError as exc:
        rows = exc.rows
        err = CosimError(
            f"scenario {sc.name!r}: {exc}{_step_hint(h, exc)}",
            instance=exc.instance,
            call=exc.call,
            time=exc.time,
            rows=rows,
        )
        if rows is not None and len(rows):
            err.partial = trajectory_from_record(sc, rows)
        raise err from None
    finally:
        if bar is not None:
            bar.close()
    how = {"c": "the master's loop in C", "python": "the master's loop in Python"}
    return dataclasses.replace(trajectory_from_record(sc, data), method=how[master.loop])


def _step_hint(h: float, exc) -> str:
    """A hint when a run with a large communication step fails at once: the step is the
    first suspect (the paper's cases run at 1 ms)."""
    if exc.time is not None and h >= 0.01 and exc.time <= 20 * h:
        return (
            f" (within the first 20 steps of h = {h:g} s: the step may be too large for "
            "this loop; try a smaller experiment.step, the paper's cases use 0.001 s)"
        )
    return ""


def _u_column(sc: Scenario, data) -> str:
    """The plant's ``u`` (after the loop's saturation) where it was recorded, else the
    controller's ``u``."""
    pu = f"plant.{sc.plant_u_name}"
    return pu if pu in data.dtype.names else "controller.u"


def loop_arguments(sc: Scenario, h: float, t_end: float) -> dict:
    """The master's arguments for the scenario's ``[loop]``: the controller's period,
    the measurement noise on its inputs ``x[m]``, and the saturation of the plant's
    ``u``; the mismatch is in the plant's start values (:func:`scenario_system`)."""
    loop = sc.loop
    out: dict = {}
    if loop.period_steps(h) > 1:
        out["periods"] = {"controller": loop.period_steps(h)}
    if loop.noisy:
        steps = int(round((t_end - sc.experiment.start_time) / h))
        noise = loop.noise(steps + 1, sc.n)
        out["input_noise"] = {
            f"controller.x[{m + 1}]": noise[:, m] for m in range(sc.n) if loop.noise_std[m] > 0
        }
    if loop.u_max is not None:
        out["input_limits"] = {f"plant.{sc.plant_u_name}": (-loop.u_max, loop.u_max)}
    return out


def trajectory_from_record(sc: Scenario, data: np.ndarray) -> Trajectory:
    n = sc.n
    col = lambda name: np.asarray(data[name])  # noqa: E731
    N = len(data)
    x = np.stack([col(f"plant.{name}") for name in sc.plant_x_names], axis=-1)
    if "controller.kappa[1]" not in data.dtype.names:  # a baseline: no law signals
        return Trajectory(
            name=sc.name,
            time=col("time"),
            x=x,
            xd=col("reference.xd"),
            xd_dot=col("reference.xd_dot"),
            u=col(_u_column(sc, data)),
            signals=nan_signals(N, n, x[:, 0] - col("reference.xd")),
            engine="cosim",
        )

    def block(label, rng):
        return (
            np.stack([col(f"controller.{label}[{m}]") for m in rng], axis=-1)
            if rng
            else (np.empty((N, 0)))
        )

    sig = Signals(
        kappa=block("kappa", range(1, n + 1)),
        phi=block("phi", range(1, n + 1)),
        psi=block("psi", range(1, n + 1)),
        vartheta=block("vartheta", range(1, n)),
        pi=block("pi", range(2, n + 1)),
        pi_dot=block("pi_dot", range(2, n + 1)),
        A_hat=block("A_hat", range(1, n + 1)),
        h_hat=block("h_hat", range(1, n + 1)),
    )
    return Trajectory(
        name=sc.name,
        time=col("time"),
        x=x,
        xd=col("reference.xd"),
        xd_dot=col("reference.xd_dot"),
        u=col(_u_column(sc, data)),
        signals=sig,
        engine="cosim",
    )
