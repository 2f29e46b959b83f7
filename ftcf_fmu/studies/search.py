"""The tuner's search, a generation at a time, and its checkpoints.

:func:`evolve` is scipy's ``differential_evolution`` driven one generation at a time
(docs/decisions.md row 50), so that after every generation the whole state of the
search is written to a checkpoint (:class:`Generations`) and a search stopped at any
point and resumed from it (:func:`read_checkpoint`) ends where the uninterrupted one
ends, to the bit. :func:`identity` is what a checkpoint must match to be resumed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ftcf_fmu import __version__
from ftcf_fmu.errors import ParameterError

__all__ = ["Generations", "evolve", "identity", "read_checkpoint"]


def identity(kind, box: dict, seed, scenarios, popsize, stop_time, updating) -> dict:
    """What a checkpoint must match to be resumed: the tuning (its gains' search ``box``,
    ``{name: (lo, hi)}``), its scenarios' files (their text's digest), its options and
    the versions of this package and of scipy. Not ``maxiter``: the generations do not
    depend on it, so a search resumed with more goes on as the longer search would have."""
    import hashlib  # deferred: 6 ms at start-up

    import scipy  # deferred: scipy, 8 ms at start-up

    digests = []
    for sc in scenarios:
        text = Path(sc.path).read_bytes() if sc.path else repr(sc).encode()
        digests.append(hashlib.sha256(text).hexdigest()[:16])
    ident = {
        "kind": kind,
        "names": list(box),
        "box": {k: list(v) for k, v in box.items()},
        "seed": seed,
        "scenarios": [sc.name for sc in scenarios],
        "scenario_digests": digests,
        "popsize": popsize,
        "stop_time": stop_time,
        "updating": updating,
        "ftcf_fmu": __version__,
        "scipy": scipy.__version__,
    }
    return json.loads(json.dumps(ident))  # as a checkpoint reads back


def evolve(cost, bounds, *, seed, maxiter, popsize, init, workers, updating, generations, state):
    """scipy's ``differential_evolution(cost, bounds, seed=seed, maxiter=maxiter,
    popsize=popsize, polish=False, tol=1e-6, init=init, workers=workers,
    updating=updating)``, driven a generation at a time: the same steps as its
    ``solve`` (the first population's costs, then per generation one ``next`` and the
    convergence test), so the same result to the bit, with the solver's whole state
    restored from ``state`` (a checkpoint) before the generations left. It relies on
    ``scipy.optimize._differentialevolution.DifferentialEvolutionSolver``, private:
    docs/decisions.md row 50 says what of it and which versions (pyproject.toml pins
    them). Returns the best ``x``."""
    from scipy.optimize._differentialevolution import (
        DifferentialEvolutionSolver,  # deferred: scipy, 348 ms at start-up
    )

    with DifferentialEvolutionSolver(
        cost,
        bounds,
        rng=seed,
        maxiter=maxiter,
        popsize=popsize,
        polish=False,
        tol=1e-6,
        init=init,
        workers=workers,
        updating=updating,
    ) as de:
        if state is not None:
            nit = _restore(de, state)
            generations.count[0] = int(state["runs"])
            generations.done = nit
        else:
            nit = 0
            de.feasible, de.constraint_violation = de._calculate_population_feasibilities(
                de.population
            )
            de.population_energies[de.feasible] = de._calculate_population_energies(
                de.population[de.feasible]
            )
            de._promote_lowest_energy()
        while nit < maxiter and not (nit and de.converged()):
            next(de)
            nit += 1
            generations(de)
        return de.x


def _solver_state(de) -> dict:
    """The whole state of ``de`` between two generations, as JSON."""
    rs = de.random_number_generator.get_state(legacy=False)
    return {
        "population": de.population.tolist(),
        "population_energies": [float(v) for v in de.population_energies],
        "feasible": [bool(v) for v in de.feasible],
        "constraint_violation": np.asarray(de.constraint_violation).tolist(),
        "nfev": int(de._nfev),
        # shuffled in place to draw each mutation's members: part of the random state
        "random_population_index": [int(v) for v in de._random_population_index],
        "rng": {
            "bit_generator": rs["bit_generator"],
            "key": [int(v) for v in rs["state"]["key"]],
            "pos": int(rs["state"]["pos"]),
            "has_gauss": int(rs["has_gauss"]),
            "gauss": float(rs["gauss"]),
        },
    }


def _restore(de, state: dict) -> int:
    """Put a checkpoint's solver state into ``de``; returns its generation."""
    s = state["solver"]
    de.population = np.array(s["population"], dtype=float)
    de.population_energies = np.array(s["population_energies"], dtype=float)
    de.feasible = np.array(s["feasible"], dtype=bool)
    de.constraint_violation = np.array(s["constraint_violation"], dtype=float)
    de._nfev = int(s["nfev"])
    de._random_population_index = np.array(s["random_population_index"], dtype=int)
    r = s["rng"]
    de.random_number_generator.set_state(
        {
            "bit_generator": r["bit_generator"],
            "state": {"key": np.array(r["key"], dtype=np.uint32), "pos": r["pos"]},
            "has_gauss": r["has_gauss"],
            "gauss": r["gauss"],
        }
    )
    return int(state["generation"])


class Generations:
    """The optimiser's callback: counts the generations (``done``, from a resumed
    checkpoint's on), writes the checkpoint and tells ``progress`` after each."""

    def __init__(self, ident: dict, maxiter: int, count: list, checkpoint, progress) -> None:
        self.ident, self.maxiter, self.count = ident, maxiter, count
        self.checkpoint, self.progress, self.done = checkpoint, progress, 0

    def __call__(self, de) -> None:
        """After a generation of the solver ``de``."""
        self.done += 1
        best = float(de.population_energies[0])
        if self.checkpoint is not None:
            names = self.ident["names"]
            state = {
                "generation": self.done,
                "runs": self.count[0],
                "best_cost": best,
                "best": {k: float(10.0**v) for k, v in zip(names, de.x, strict=True)},
                "solver": _solver_state(de),
            }
            _write_checkpoint(self.checkpoint, self.ident | state)
        if self.progress is not None:
            self.progress(self.done, self.maxiter, best, self.count[0])


def read_checkpoint(path, identity: dict | None = None) -> dict | None:
    """The checkpoint :func:`fair_tune` wrote at ``path`` (a dict), or None if there is
    none. With ``identity``, one of another tuning is refused naming what differs.

    Raises
    ------
    ParameterError
        The file is not a whole checkpoint (truncated, corrupted, not JSON), or differs
        from ``identity``; the message names the file and what to do.
    """
    path = Path(path)
    if not path.exists():
        return None
    again = "delete it to start the tuning again, or run without --resume"
    try:
        state = json.loads(path.read_text(encoding="utf-8"))
        int(state["generation"]), int(state["runs"]), state["solver"]["population"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ParameterError(
            f"{path}: not a readable fair-tune checkpoint ({type(exc).__name__}: {exc}); {again}"
        ) from None
    for key, value in (identity or {}).items():
        if state.get(key) != value:
            raise ParameterError(
                f"{path}: a checkpoint of another tuning: {key} is {state.get(key)!r} "
                f"there and {value!r} here; {again}"
            )
    return state


def _write_checkpoint(path, state: dict) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(json.dumps(state, indent=1))
        f.flush()
        os.fsync(f.fileno())  # on disk before it replaces the last one
    os.replace(tmp, path)  # whole or not at all: a stop mid-write keeps the last one
