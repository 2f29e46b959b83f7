"""Reference-signal source: ``xd(t)`` and ``xd_dot(t)``.

``kind = "sine"``:     ``xd = offset + amplitude * sin(frequency * t + phase)``
``kind = "cosine"``:   ``xd = offset + amplitude * cos(frequency * t + phase)``
``kind = "constant"``: ``xd = offset`` (amplitude, frequency and phase unused)

``frequency`` is an angular frequency in rad/s, as in the paper's
``0.5 sin(0.1 t)``; ``xd_dot`` is the exact derivative.

The kinds are one table, :data:`SIGNALS`: every engine and FMU kind takes its kinds, their
codes and their signals from it (numpy here, ``math`` in :meth:`Reference.scalar`, the
generated C of the native FMUs and the compiled loops, traced from the same functions),
and no code dispatches on a kind's name by hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ftcf_fmu.errors import ParameterError

__all__ = [
    "Reference",
    "SIGNALS",
    "REFERENCE_KINDS",
    "REFERENCE_CODES",
    "REFERENCE_LAYOUT",
    "reference_code",
    "reference_kind",
]


def _sine(m, t, a, w, phase, offset):
    arg = w * t + phase
    return offset + a * m.sin(arg), a * w * m.cos(arg)


def _cosine(m, t, a, w, phase, offset):
    arg = w * t + phase
    return offset + a * m.cos(arg), -a * w * m.sin(arg)


def _constant(m, t, a, w, phase, offset):
    z = 0.0 * t + 0.0  # zero (+0, also at t < 0) of t's shape: an array, a float, a symbol
    return z + offset, z


#: The reference kinds: name -> ``signal(m, t, amplitude, frequency, phase, offset) ->
#: (xd, xd_dot)``, with ``m`` the module whose ``sin`` and ``cos`` it calls (numpy,
#: ``math``, or the code generator's tracer). Their order gives their codes.
SIGNALS = {"sine": _sine, "cosine": _cosine, "constant": _constant}

REFERENCE_KINDS = tuple(SIGNALS)

#: The generated reference functions' parameter vector (compiled/codegen.py): its
#: entries and their sizes, in order (:meth:`Reference.values`).
REFERENCE_LAYOUT = (("amplitude", 1), ("frequency", 1), ("phase", 1), ("offset", 1))

#: The reference FMUs' integer parameter ``kind``: its value for each kind. The one
#: numbering: the pythonfmu and native reference FMUs, the master's start values and the
#: native FMU's C (``REF_KIND_*`` in its generated model.h) all read it from here.
REFERENCE_CODES = {kind: code for code, kind in enumerate(REFERENCE_KINDS, start=1)}

#: ``"1 = sine, 2 = cosine, 3 = constant"``, for variable descriptions and messages.
REFERENCE_CODES_TEXT = ", ".join(f"{c} = {k}" for k, c in REFERENCE_CODES.items())


def reference_code(kind: str) -> int:
    """The value of the FMUs' ``kind`` for a reference kind (``"sine"`` -> 1)."""
    try:
        return REFERENCE_CODES[kind]
    except KeyError:
        raise ParameterError(f"reference kind = {kind!r} is not one of {REFERENCE_KINDS}") from None


def reference_kind(code: int) -> str:
    """The reference kind of the FMUs' ``kind`` value (1 -> ``"sine"``)."""
    for kind, c in REFERENCE_CODES.items():
        if c == code:
            return kind
    raise ParameterError(f"kind = {code!r} is not one of {REFERENCE_CODES_TEXT}")


@dataclass(frozen=True)
class Reference:
    """Validated reference signal.

    Parameters
    ----------
    kind : {"sine", "cosine", "constant"}
    amplitude : float
        Any finite value (the sign is the user's).
    frequency : float
        Angular frequency in rad/s, ``>= 0``.
    phase : float
        Phase in rad.
    offset : float
        Constant added to the signal.
    """

    kind: str = "sine"
    amplitude: float = 0.5
    frequency: float = 0.1
    phase: float = 0.0
    offset: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in REFERENCE_KINDS:
            raise ParameterError(f"reference kind = {self.kind!r} is not one of {REFERENCE_KINDS}")
        for name in ("amplitude", "frequency", "phase", "offset"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise ParameterError(f"reference {name} = {v!r} must be a number")
            if not math.isfinite(v):
                raise ParameterError(f"reference {name} = {v!r} is outside (-inf, inf)")
            object.__setattr__(self, name, float(v))
        if self.frequency < 0:
            raise ParameterError(f"reference frequency = {self.frequency:g} is outside [0, inf)")

    def values(self) -> np.ndarray:
        """The generated reference functions' parameter vector (:data:`REFERENCE_LAYOUT`)."""
        return np.array([getattr(self, name) for name, _ in REFERENCE_LAYOUT], dtype=float)

    def evaluate(self, t, m=np):
        """``(xd, xd_dot)`` at time(s) ``t`` (float or array; ``m``: the module of
        ``sin`` and ``cos``, the code generator's tracer when it traces)."""
        return SIGNALS[self.kind](m, t, self.amplitude, self.frequency, self.phase, self.offset)

    def scalar(self, t: float) -> tuple[float, float]:
        """``(xd, xd_dot)`` at a float ``t``, with ``math`` (fast path of an FMU step)."""
        return SIGNALS[self.kind](math, t, self.amplitude, self.frequency, self.phase, self.offset)
