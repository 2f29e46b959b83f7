"""The few array operations of the law that numpy's ufuncs do not cover for every
element type.

The law, the fuzzy basis and the command filter are written once, in numpy, and run
unchanged on float arrays (the FMUs, the engines, the batch path) and on numpy
object arrays of symbols (``ftcf_fmu.fmu.native.codegen`` traces them into CasADi to
generate the native FMU's C code). Three things differ between the two: ``sign``
and the max-reduction (numpy's object loops compare elements, which symbols cannot
answer) and the creation of a new array of the element type. They are the methods
of an ``ops`` object; :data:`NUMPY` is the default everywhere.
"""

from __future__ import annotations

import numpy as np

__all__ = ["NUMPY", "NumpyOps"]


class NumpyOps:
    """The float backend: plain numpy."""

    sign = staticmethod(np.sign)

    @staticmethod
    def max_last(a: np.ndarray) -> np.ndarray:
        """Maximum over the last axis, keeping it (for the log-sum-exp shift)."""
        return a.max(axis=-1, keepdims=True)

    @staticmethod
    def clip(a, limit):
        """``a`` clipped to ``[-limit, limit]``: ``a`` itself, bit for bit, when ``limit``
        is inf; a NaN stays NaN."""
        return np.minimum(np.maximum(a, -limit), limit)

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
