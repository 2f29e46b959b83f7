"""Each FMU's own copy of the project's code, under a package name private to that FMU.

All pythonfmu FMUs in a process share one interpreter and so one ``sys.modules``
(pythonfmu issue #228). An FMU that imported ``ftcf_fmu`` under that public name
would use whatever ``ftcf_fmu`` the host or an earlier FMU imported first, and, once
fmpy's ``simulate_fmu`` had deleted that earlier FMU's folder, fail on the next
module it had not imported yet. So the builder copies what an FMU's slave needs
(:data:`VENDORED`) into ``resources/<private>/`` and rewrites the imports of those
packages to ``<private>.<package>``; ``<private>`` is the model identifier and a
digest of the copied sources, so two builds of different code never share a name,
and two copies of the same build share identical modules. Every module the slave
uses is imported when the script is first imported (nothing is imported lazily
from a folder that a host may delete).
"""

from __future__ import annotations

import hashlib
import importlib
import re
from pathlib import Path

from ftcf_fmu.errors import FtcfError

__all__ = ["VENDORED", "private_name", "rewrite_imports", "vendor"]

#: What a slave needs, per package: files relative to the package folder (a name
#: ending in ``/``: every .py file of that folder). ``ftcf_fmu.plants`` is a package of
#: its own here: in a source checkout its folder is the repository's ``plants/``.
VENDORED: dict[str, tuple[str, ...]] = {
    "ftcf_fmu": (
        "__init__.py",
        "errors.py",
        "core/",  # every module of the core
        "fmu/__init__.py",
        "fmu/names.py",
        "compiled/__init__.py",
        "compiled/cache.py",
        "fmu/pythonfmu/__init__.py",
        "fmu/pythonfmu/faults.py",
        "fmu/pythonfmu/plant_slaves.py",
        "fmu/pythonfmu/slave_base.py",
        "fmu/pythonfmu/slaves.py",
    ),
    "ftcf_fmu.plants": ("__init__.py", "base.py", "equations.py", "models.py"),
}
#: Added to ``ftcf_fmu``'s files when a baseline's package (simple-pid, pyadrc) is vendored.
BASELINE_FILES = ("baselines.py", "fmu/pythonfmu/baseline_slaves.py")
BASELINE_PACKAGES = ("simple_pid", "pyadrc")

_IMPORT = re.compile(r"^(?P<indent>\s*)(?P<kw>from|import)\s+(?P<mod>[A-Za-z_][\w.]*)(?P<rest>.*)$")


def _package_dir(name: str) -> Path:
    return Path(importlib.import_module(name).__file__).resolve().parent


def _files(packages: tuple[str, ...]) -> dict[str, dict[str, str]]:
    """``{package: {relative path: source}}`` for the packages to vendor."""
    out: dict[str, dict[str, str]] = {}
    for pkg in packages:
        root = _package_dir(pkg)
        rels = VENDORED.get(pkg)
        if pkg == "ftcf_fmu" and any(b in packages for b in BASELINE_PACKAGES):
            rels = rels + BASELINE_FILES
        if rels is None:  # a third-party package: every .py file of it
            rels = ("",)
        rels = tuple(
            r2
            for r in rels
            for r2 in (
                sorted(str(p.relative_to(root)) for p in (root / r).rglob("*.py"))
                if r == "" or r.endswith("/")
                else [r]
            )
        )
        out[pkg] = {rel: (root / rel).read_text(encoding="utf-8") for rel in rels}
    return out


def private_name(model_identifier: str, packages: tuple[str, ...]) -> str:
    """``_<model identifier>_<12 hex digits of the sources' digest>``."""
    h = hashlib.sha256()
    for pkg, files in sorted(_files(packages).items()):
        for rel, src in sorted(files.items()):
            h.update(f"{pkg}/{rel}\0".encode())
            h.update(src.encode())
    return f"_{model_identifier}_{h.hexdigest()[:12]}"


def rewrite_imports(source: str, private: str, packages: tuple[str, ...], where: str) -> str:
    """``from P...`` becomes ``from <private>.P...`` and ``import P`` becomes
    ``import <private>.P as P`` for every P in ``packages``.

    Raises
    ------
    FtcfError
        An import of one of ``packages`` in a form this does not rewrite
        (``import P.sub``, ``import P, Q``): it would escape the private name.
    """
    tops = {p.split(".")[0] for p in packages}
    lines = source.splitlines(keepends=True)
    for i, line in enumerate(lines):
        m = _IMPORT.match(line.rstrip("\r\n"))
        if m is None:
            continue
        top = m["mod"].split(".")[0]
        if top not in tops:
            continue
        end = line[len(line.rstrip("\r\n")) :]
        if m["kw"] == "from":
            lines[i] = f"{m['indent']}from {private}.{m['mod']}{m['rest']}{end}"
        elif m["mod"] == top and m["rest"].split("#", 1)[0].strip() == "":
            said = m["rest"][m["rest"].find("#") :] if "#" in m["rest"] else ""  # a comment
            lines[i] = f"{m['indent']}import {private}.{top} as {top}{'  ' * bool(said)}{said}{end}"
        else:
            raise FtcfError(
                f"{where}:{i + 1}: {line.strip()!r} imports {top} in a form the FMU builder "
                "does not rewrite; write 'from {top}... import ...' or 'import {top}'"
            )
    return "".join(lines)


def vendor(dest: Path, private: str, packages: tuple[str, ...]) -> Path:
    """Write ``dest/<private>/<package>/...`` with the imports rewritten; returns
    ``dest/<private>``."""
    top = Path(dest) / private
    top.mkdir(parents=True, exist_ok=True)
    (top / "__init__.py").write_text(
        f'"""Private copy of ftcf-fmu\'s code for one FMU ({", ".join(packages)})."""\n'
    )
    for pkg, files in _files(packages).items():
        for rel, src in files.items():
            path = top / pkg.replace(".", "/") / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(rewrite_imports(src, private, packages, f"{pkg}/{rel}"))
    return top
