"""The old import paths of modules that moved when the package was arranged by role
(docs/api.md): each old module is three lines that call :func:`moved`. Kept for the
0.x releases; importing one warns (DeprecationWarning) and gives the new module's names."""

from __future__ import annotations

import importlib
import warnings


def moved(old: str, new: str, namespace: dict, **extra: str) -> None:
    """Fill the old module's ``namespace`` with every name of module ``new`` (and
    ``extra``: name -> "module:attribute" of names that moved elsewhere), and warn."""
    module = importlib.import_module(new)
    namespace.update({k: v for k, v in vars(module).items() if not k.startswith("__")})
    for name, where in extra.items():
        mod, _, attr = where.partition(":")
        namespace[name] = getattr(importlib.import_module(mod), attr)
    warnings.warn(f"{old} moved to {new}", DeprecationWarning, stacklevel=3)
