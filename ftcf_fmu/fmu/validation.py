"""``ftcf build``'s check of each FMU: fmpy's ``validate_fmu``, with the structured
variable names matched by a regular expression first.

fmpy checks each name of a ``variableNamingConvention="structured"`` FMU against the
FMI grammar with a Lark Earley parser: 7 ms a name, 16 s of the 29 FMUs of
``ftcf build --order 3 4`` (cProfile). :data:`STRUCTURED` is the same grammar without
quoted names (``'...'``), which this project never writes, as a regular expression: a
name it matches is one the grammar accepts (``tests/test_fmus.py`` checks that against
fmpy's parser on legal and illegal names). Every other name goes to fmpy's parser, so a
problem is reported in fmpy's words. The other checks (the schema, unique names,
causality and variability, start values, units, the model structure, a backslash in a
file path) are fmpy's own, run as ``validate_fmu`` runs them.
"""

from __future__ import annotations

import copy
import os
import re
import zipfile
from pathlib import Path

__all__ = ["STRUCTURED", "validate"]

_B = r"[_a-zA-Z][_a-zA-Z0-9]*"  # bname without qname
_A = r"(?:\[[0-9]+(?:,[0-9]+)*\])?"  # arrayindices?
_I = rf"{_B}{_A}(?:\.{_B}{_A})*"  # identifier
#: name : identifier | "der(" identifier ("," unsignedinteger)? ")" (FMI 2.0, 2.2.9;
#: without quoted names)
STRUCTURED = re.compile(rf"{_I}|der\({_I}(?:,[0-9]+)?\)")


def _name_problems(md) -> list[str]:
    """fmpy's ``_validate_variable_names`` on the names :data:`STRUCTURED` does not match
    (on every name of a flat FMU, whose check is cheap)."""
    # (validate: without it, fmpy's)
    from fmpy.validation import _validate_variable_names  # deferred: fmpy, 32 ms at start-up

    if md.variableNamingConvention == "flat":
        return _validate_variable_names(md)
    rest = [v for v in md.modelVariables if not STRUCTURED.fullmatch(v.name)]
    if not rest:
        return []
    sub = copy.copy(md)
    sub.modelVariables = rest
    return _validate_variable_names(sub)


def validate(path: str | Path) -> list[str]:
    """The problems fmpy's ``validate_fmu`` finds in the FMU ``path`` (a file or an
    unzipped folder; an empty list when there are none), in its order. As there, a
    backslash in a file path is reported only when the model description has no
    problem."""
    from fmpy import read_model_description  # deferred: fmpy, 35 ms at start-up
    from fmpy.model_description import ValidationError  # deferred: fmpy, 45 ms at start-up
    from fmpy.validation import validate_model_description  # deferred: fmpy, 34 ms at start-up

    path = str(path)
    try:
        from fmpy.validation import _validate_variable_names  # noqa: F401  # deferred: fmpy, 43 ms at start-up
    except ImportError:  # an fmpy without it (a private function): its validate_fmu
        from fmpy.validation import validate_fmu  # deferred: fmpy, 43 ms at start-up

        return validate_fmu(path)
    problems = []
    if os.path.isfile(path):
        with zipfile.ZipFile(path) as zf:
            for f in zf.filelist:
                if "\\" in f.orig_filename:
                    problems.append(f'The file path "{f.orig_filename}" contains a backslash.')
    kw = {"validate_variable_names": False, "validate_model_structure": True}
    try:
        md = read_model_description(path, validate=True, **kw)
    except ValidationError as exc:
        md = read_model_description(path, validate=False)
        if exc.problems != validate_model_description(md, **kw):  # the schema's
            return exc.problems  # (fmpy checks no name then)
        return _name_problems(md) + exc.problems
    except Exception as exc:  # noqa: BLE001  (fmpy's validate_fmu reports any failure)
        return [str(exc)]
    found = _name_problems(md)
    return found if found else problems
