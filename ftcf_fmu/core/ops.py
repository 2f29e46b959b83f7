"""The few array operations of the law that numpy's ufuncs do not cover for every
element type.

The law, the fuzzy basis and the command filter are written once, in numpy, and run
unchanged on float arrays (the FMUs, the engines, the batch path) and on numpy
object arrays of symbols (``ftcf_fmu.compiled.codegen`` traces them into CasADi to
generate the native FMU's C code). Three things differ between the two: ``sign``
and the max-reduction (numpy's object loops compare elements, which symbols cannot
answer) and the creation of a new array of the element type. They are the methods
of an ``ops`` object; :data:`NUMPY` is the default everywhere.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CLIP_RULE", "NUMPY", "NumpyOps"]

#: The actuator clip's one rule, for every engine, loop and FMU (numpy here; CasADi's
#: selects in the generated C, ``ftcf_clip`` in c/loop.h and the master's C and Python
#: loops spell the same operation): ``-m`` below ``-m``, ``m`` above ``m``, else ``u + 0``.
#: So a NaN stays NaN (the state check after it stops the run, where C's
#: ``fmin(fmax(nan, -m), m)`` would have given a finite ``-m``), an infinity is clipped,
#: and ``-0`` comes out ``+0`` (the generated code's selects add a zero), everywhere alike.
CLIP_RULE = "-m below -m, m above m, else u + 0: NaN stays NaN, -0 reads +0"


class NumpyOps:
    """The float backend: plain numpy."""

    sign = staticmethod(np.sign)

    @staticmethod
    def max_last(a: np.ndarray) -> np.ndarray:
        """Maximum over the last axis, keeping it (for the log-sum-exp shift)."""
        return a.max(axis=-1, keepdims=True)

    @staticmethod
    def clip(a, limit):
        """``a`` clipped to ``[-limit, limit]``, the project's one clip (:func:`clip`)."""
        return np.minimum(np.maximum(a, -limit), limit) + 0.0

    @staticmethod
    def float_array(x) -> np.ndarray:
        """A new float array with the values of ``x`` (a copy)."""
        return np.array(x, dtype=float, copy=True)

    @staticmethod
    def empty(shape) -> np.ndarray:
        return np.empty(shape)

    @staticmethod
    def zeros(shape) -> np.ndarray:
        return np.zeros(shape)


#: The default backend of the core.
NUMPY = NumpyOps()
