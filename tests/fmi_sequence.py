"""One random sequence of FMI 2.0 calls on one FMU, in this process.

    python tests/fmi_sequence.py FMU SEED CALLS

Calls the FMU's fmi2 functions through ctypes, legal and illegal ones for the state the
FMI 2.0 co-simulation state machine (section 4.2.4; the masks of the Reference FMUs'
fmi2Functions.c) says it is in, with random values (NaN, Inf, huge, negative steps,
unknown value references) and FMU-state round trips. Prints one JSON object: the
calls made, each with its state, whether it was legal, its status and whether the FMU
logged something; and the violations of the properties of tests/test_fuzz_fmi.py.
"""

from __future__ import annotations

import ctypes as C
import json
import math
import random
import sys
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

OK, WARNING, DISCARD, ERROR, FATAL = range(5)  # noqa: E741 (the next line)
I, N, S, F, T, E = "instantiated", "init", "step", "step failed", "terminated", "error"  # noqa: E741
#: Where each call is legal (Reference FMUs, fmi2Functions.c, the MASK_fmi2* of CS).
LEGAL = {
    "fmi2SetupExperiment": {I},
    "fmi2EnterInitializationMode": {I},
    "fmi2ExitInitializationMode": {N},
    "fmi2DoStep": {S},
    "fmi2GetReal": {N, S, F, T, E},
    "fmi2GetInteger": {N, S, F, T, E},
    "fmi2GetBoolean": {N, S, F, T, E},
    "fmi2SetReal": {I, N, S},
    "fmi2SetInteger": {I, N, S},
    "fmi2SetBoolean": {I, N, S},
    "fmi2Terminate": {S, F},
    "state round trip": {I, N, S, F, T},
    "serialize round trip": {I, N, S, F, T},
    "fmi2Reset": {I, N, S, F, T, E},
}
#: Accepted although the standard does not list it (docs/fmus.md says why).
DEVIATIONS = {("fmi2Terminate", I)}
ODD = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-308, -1.0, 0.0, 1e9]


class Sequence:
    def __init__(self, path: str, seed: int) -> None:
        self.rng = random.Random(seed)
        md = read_model_description(path)
        self.md = md
        self.dll = C.CDLL(
            str(
                Path(extract(path))
                / "binaries"
                / "linux64"
                / f"{md.coSimulation.modelIdentifier}.so"
            )
        )
        self.unzip = Path(self.dll._name).parents[2]
        self.vars = md.modelVariables
        self.messages: list[str] = []

        def logger(env, name, status, category, message):
            self.messages.append(message.decode(errors="replace") if message else "")

        self._logger = fmi2CallbackLoggerTYPE(logger)
        self.cb = fmi2CallbackFunctions()
        self.cb.logger = self._logger
        from fmpy import calloc, free

        self._alloc = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._free = fmi2CallbackFreeMemoryTYPE(free)
        self.cb.allocateMemory, self.cb.freeMemory = self._alloc, self._free
        d = self.dll
        d.fmi2Instantiate.restype = C.c_void_p
        d.fmi2Instantiate.argtypes = [
            C.c_char_p,
            C.c_int,
            C.c_char_p,
            C.c_char_p,
            C.POINTER(fmi2CallbackFunctions),
            C.c_int,
            C.c_int,
        ]
        for name in ("fmi2FreeInstance",):
            getattr(d, name).argtypes = [C.c_void_p]
        self.c = d.fmi2Instantiate(
            b"fz",
            1,
            md.guid.encode(),
            (self.unzip / "resources").as_uri().encode(),
            C.byref(self.cb),
            0,
            1,
        )
        self.state = I
        self.t_next = 0.0
        self.clean = True  # no odd value set yet: outputs must be finite
        self.calls: list[dict] = []
        self.violations: list[str] = []

    # ------------------------------------------------------------------ helpers
    def _fn(self, name, argtypes):
        f = getattr(self.dll, name)
        f.argtypes, f.restype = [C.c_void_p, *argtypes], C.c_int
        return f

    def _vrs(self, typ=None, causality=None):
        return [
            v
            for v in self.vars
            if (typ is None or v.type == typ) and (causality is None or v.causality in causality)
        ]

    def _pick_vrs(self, typ):
        vs = self._vrs(typ)
        if self.rng.random() < 0.04 or not vs:
            return [len(self.vars) + self.rng.randrange(1000)], "unknown vr"
        chosen = self.rng.sample(vs, min(len(vs), self.rng.randint(1, 4)))
        return [v.valueReference for v in chosen], chosen

    # ------------------------------------------------------------------ calls
    def call(self) -> bool:
        """Make one call; False when the sequence must end (fmi2Fatal or freed)."""
        menu = list(LEGAL) + ["fmi2FreeInstance"]
        if self.state == E:  # after fmi2Error the standard allows reset and free only
            menu = ["fmi2Reset", "fmi2FreeInstance", "fmi2GetReal"]
        has = {v.type for v in self.vars}
        if self.rng.random() < 0.95:  # calls on a type the FMU has no variable of: rarely
            menu = [
                m
                for m in menu
                if not m.startswith(("fmi2Get", "fmi2Set"))
                or m[7:] in has
                or m == "fmi2SetupExperiment"
            ]
        legal_here = [m for m in menu if self.state in LEGAL.get(m, {self.state})]
        # mostly legal calls (so a sequence gets far), one in ten anything
        name = self.rng.choice(legal_here if self.rng.random() < 0.9 else menu)
        if name == "fmi2FreeInstance" and self.rng.random() < 0.95:
            name = self.rng.choice(legal_here)
        legal = (
            self.state in LEGAL.get(name, {I, N, S, F, T, E}) or (name, self.state) in DEVIATIONS
        )
        seen = len(self.messages)
        odd_args = False
        before = self.state
        if name == "fmi2FreeInstance":
            self.dll.fmi2FreeInstance(self.c)
            self.calls.append({"call": name, "state": before, "legal": True, "status": OK})
            return False
        status, odd_args, bad_ref, values = self._do(name)
        logged = len(self.messages) > seen
        rec = {
            "call": name,
            "state": before,
            "legal": legal,
            "status": status,
            "logged": logged,
            "odd": odd_args or bad_ref,
        }
        self.calls.append(rec)
        if not legal or bad_ref:
            if status == OK or status == WARNING:
                self.violations.append(
                    f"{name} in {before} (illegal{', bad vr' if bad_ref else ''}) returned {status}"
                )
            elif not logged:
                self.violations.append(f"{name} in {before}: status {status} with no log message")
        elif status > WARNING and not logged:
            self.violations.append(f"{name} in {before}: status {status} with no log message")
        if status == FATAL:
            return False
        if status == OK and legal and not bad_ref:
            self._advance(name)
            if name.startswith("fmi2GetReal") and values is not None and self.clean:
                outs = [
                    x
                    for x, v in zip(values, self._last_vars, strict=True)
                    if getattr(v, "causality", "") == "output"
                ]
                if before in (S, T) and not all(math.isfinite(x) for x in outs):
                    self.violations.append(f"non-finite output {outs} from a clean sequence")
        elif status == DISCARD and name == "fmi2DoStep" and legal:
            self.state = F
        elif status == ERROR and legal and not bad_ref:
            self.state = E
        if odd_args and status == OK:
            self.clean = False
        return True

    def _advance(self, name: str) -> None:
        nxt = {
            "fmi2EnterInitializationMode": N,
            "fmi2ExitInitializationMode": S,
            "fmi2Terminate": T,
            "fmi2Reset": I,
        }.get(name)
        if name == "fmi2Reset":
            self.t_next, self.clean = 0.0, True
        if nxt:
            self.state = nxt

    def _do(self, name: str):
        rng = self.rng
        if name == "fmi2SetupExperiment":
            t0 = 0.0
            self.t_next = t0
            return (
                self._fn(name, [C.c_int, C.c_double, C.c_double, C.c_int, C.c_double])(
                    self.c, 0, 0.0, t0, 0, 0.0
                ),
                False,
                False,
                None,
            )
        if name in (
            "fmi2EnterInitializationMode",
            "fmi2ExitInitializationMode",
            "fmi2Terminate",
            "fmi2Reset",
        ):
            return self._fn(name, [])(self.c), False, False, None
        if name == "fmi2DoStep":
            h = 1e-3 if rng.random() < 0.8 else rng.choice(ODD)
            t = self.t_next if rng.random() < 0.85 else self.t_next + rng.choice([-1e-3, 0.5, 1e3])
            st = self._fn(name, [C.c_double, C.c_double, C.c_int])(self.c, t, h, 1)
            if st == OK:
                self.t_next = t + h
            return st, not (h == 1e-3 and t == self.t_next - h), False, None
        if name.startswith("fmi2Get"):
            typ = name[7:]
            vrs, chosen = self._pick_vrs(typ)
            ctype = {"Real": C.c_double, "Integer": C.c_int, "Boolean": C.c_int}[typ]
            arr, out = (C.c_uint * len(vrs))(*vrs), (ctype * len(vrs))()
            st = self._fn(name, [C.c_void_p, C.c_size_t, C.c_void_p])(self.c, arr, len(vrs), out)
            self._last_vars = chosen if chosen != "unknown vr" else [None] * len(vrs)
            return st, False, chosen == "unknown vr", list(out)
        if name.startswith("fmi2Set"):
            typ = name[7:]
            allowed = (
                {"input", "parameter"} if self.state in (I, N) or rng.random() < 0.05 else {"input"}
            )
            settable = self._vrs(typ, allowed)
            if rng.random() < 0.04 or not settable:
                vrs, chosen = self._pick_vrs(typ)
            else:
                chosen = rng.sample(settable, min(len(settable), rng.randint(1, 3)))
                vrs = [v.valueReference for v in chosen]
            bad_ref = chosen == "unknown vr" or any(v.causality == "output" for v in chosen)
            fixed = chosen != "unknown vr" and any(v.causality == "parameter" for v in chosen)
            if fixed and self.state not in (I, N):
                bad_ref = True  # a fixed parameter after initialization: illegal
            odd = rng.random() < 0.15
            if typ == "Real":
                vals = [
                    rng.choice(ODD)
                    if odd
                    else (
                        v.start
                        if chosen != "unknown vr"
                        and v.start is not None
                        and v.causality == "parameter"
                        else 0.1
                    )
                    for v in (chosen if chosen != "unknown vr" else [None] * len(vrs))
                ]
                vals = [float(x) for x in vals]
                arr = (C.c_double * len(vrs))(*vals)
            else:
                vals = [
                    rng.choice([0, 1, -5, 2**31 - 1])
                    if odd
                    else (_int(v.start) if chosen != "unknown vr" and v.start is not None else 1)
                    for v in (chosen if chosen != "unknown vr" else [None] * len(vrs))
                ]
                arr = (C.c_int * len(vrs))(*vals)
            st = self._fn(name, [C.c_void_p, C.c_size_t, C.c_void_p])(
                self.c, (C.c_uint * len(vrs))(*vrs), len(vrs), arr
            )
            return st, odd, bad_ref, None
        if name == "state round trip":
            return self._round_trip(serialize=False), False, False, None
        if name == "serialize round trip":
            return self._round_trip(serialize=True), False, False, None
        raise AssertionError(name)

    def _round_trip(self, *, serialize: bool) -> int:
        """Save the state, step (if stepping), restore, step again with the same inputs:
        the outputs must be bit-identical (a violation otherwise)."""
        get = self._fn("fmi2GetFMUstate", [C.POINTER(C.c_void_p)])
        put = self._fn("fmi2SetFMUstate", [C.c_void_p])
        free = self._fn("fmi2FreeFMUstate", [C.POINTER(C.c_void_p)])
        s = C.c_void_p()
        st = get(self.c, C.byref(s))
        if st != OK:
            return st
        if serialize:
            size = C.c_size_t()
            st = self._fn("fmi2SerializedFMUstateSize", [C.c_void_p, C.POINTER(C.c_size_t)])(
                self.c, s, C.byref(size)
            )
            if st == OK:
                buf = (C.c_char * size.value)()
                st = self._fn("fmi2SerializeFMUstate", [C.c_void_p, C.c_void_p, C.c_size_t])(
                    self.c, s, buf, size.value
                )
                s2 = C.c_void_p()
                if st == OK:
                    st = self._fn(
                        "fmi2DeSerializeFMUstate", [C.c_void_p, C.c_size_t, C.POINTER(C.c_void_p)]
                    )(self.c, buf, size.value, C.byref(s2))
                if st == OK:
                    free(self.c, C.byref(s))
                    s = s2
            if st != OK:
                return st
        if self.state == S and self.clean:
            outs = [v.valueReference for v in self._vrs("Real", {"output"})]
            arr = (C.c_uint * len(outs))(*outs)
            step = self._fn("fmi2DoStep", [C.c_double, C.c_double, C.c_int])
            getr = self._fn("fmi2GetReal", [C.c_void_p, C.c_size_t, C.c_void_p])
            res = []
            for _ in range(2):
                a = (C.c_double * len(outs))()
                r1 = step(self.c, self.t_next, 1e-3, 1)
                r2 = getr(self.c, arr, len(outs), a)
                res.append((r1, r2, bytes(a)))
                st = put(self.c, s)
                if st != OK:
                    break
            if st == OK and res[0] != res[1]:
                self.violations.append("a step repeated after fmi2SetFMUstate differs")
        else:
            st = put(self.c, s)
        free(self.c, C.byref(s))
        return st


def _int(v) -> int:
    return (
        {"true": 1, "false": 0}.get(str(v).lower(), None)
        if str(v).lower() in ("true", "false")
        else int(v)
    )


def main() -> None:
    path, seed, calls = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    seq = Sequence(path, seed)
    if not seq.c:
        print(json.dumps({"calls": [], "violations": ["fmi2Instantiate returned NULL"]}))
        return
    for _ in range(calls):
        if not seq.call():
            break
    print(json.dumps({"calls": seq.calls, "violations": seq.violations}))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
