"""The C compilers of the native FMUs, per platform, and what is missing to use them.

Both builders (:mod:`ftcf_fmu.fmu.native.build`, :mod:`ftcf_fmu.compiled.cache`)
and the tests ask here: which compiler builds for which platform, what each needs, and
a one-line reason where the native FMUs cannot be built.
"""

from __future__ import annotations

import os
import shutil
import sys
import sysconfig
from dataclasses import dataclass
from pathlib import Path

from ftcf_fmu.errors import ParameterError

__all__ = [
    "HOST_PLATFORM",
    "PLATFORMS",
    "WARNINGS",
    "Platform",
    "buildable_platforms",
    "find_tool",
    "native_unavailable",
]

WARNINGS = ("-Wall", "-Wextra", "-Werror")


def find_tool(name: str) -> str | None:
    """The program ``name`` on PATH, else in the running Python's own scripts folder (a
    venv's ``bin/``, where ``pip install patchelf`` puts it, need not be on PATH), else
    None."""
    found = shutil.which(name)
    if found:
        return found
    for folder in (sysconfig.get_path("scripts"), str(Path(sys.executable).parent)):
        cand = Path(folder or ".") / name
        if folder and cand.is_file() and os.access(cand, os.X_OK):
            return str(cand)
    return None


@dataclass(frozen=True)
class Platform:
    """A platform the native FMUs carry a binary for.

    ``fmi2`` and ``fmi3`` are its folder names under ``binaries/`` (FMI 2.0 defines none
    for ARM Linux: ``None``), ``compilers`` the C compilers tried in order (``None``: this
    machine's own), ``package`` the Debian package that brings the cross compiler,
    ``compile_flags`` and ``link_flags`` what each needs besides ``-std=c99 -O2``.
    """

    name: str
    fmi2: str | None
    fmi3: str
    compilers: tuple[str, ...] | None
    package: str
    extension: str
    compile_flags: tuple[str, ...]
    link_flags: tuple[str, ...]


#: Every platform the build can produce here, this machine's first. Windows: MinGW-w64,
#: the FMI functions exported by the headers' ``__declspec(dllexport)`` (x64 Windows has
#: one calling convention), libgcc linked statically so the DLL needs only the C
#: runtime Windows ships (``msvcrt.dll``) and ``KERNEL32.dll``; no time stamp in the PE
#: header and the fixed image base of a 64-bit DLL (0x180000000, MSVC's default; ld's
#: automatic one is a hash of the output's path, which is a random build folder), so a
#: rebuild from the same sources gives the same bytes (tests/test_platforms.py).
PLATFORMS = {
    "x86_64-linux": Platform(
        "x86_64-linux",
        "linux64",
        "x86_64-linux",
        None,
        "gcc",
        ".so",
        ("-fPIC", "-fvisibility=hidden"),
        ("-shared", "-lm"),
    ),
    "x86_64-windows": Platform(
        "x86_64-windows",
        "win64",
        "x86_64-windows",
        ("x86_64-w64-mingw32-gcc",),
        "gcc-mingw-w64-x86-64",
        ".dll",
        (),
        (
            "-shared",
            "-static-libgcc",
            "-s",
            "-Wl,--no-insert-timestamp",
            "-Wl,--disable-auto-image-base",
        ),
    ),
    "aarch64-linux": Platform(
        "aarch64-linux",
        None,
        "aarch64-linux",
        ("aarch64-linux-gnu-gcc",),
        "gcc-aarch64-linux-gnu",
        ".so",
        ("-fPIC", "-fvisibility=hidden"),
        ("-shared", "-lm"),
    ),
}
HOST_PLATFORM = "x86_64-linux"


def _platform_compiler(p: Platform) -> str | None:
    if p.compilers is None:
        return _compiler()
    return next((c for c in p.compilers if find_tool(c)), None)


def buildable_platforms(requested=None, *, log=None) -> list[str]:
    """The platforms of ``requested`` (default: all of :data:`PLATFORMS`) that can be built
    here, this machine's always first; for each other one without its cross compiler,
    one line to ``log`` naming the Debian package that brings it. A name that is not a
    platform is a :class:`~ftcf_fmu.errors.ParameterError` naming the choices."""
    names = list(PLATFORMS) if requested is None else list(dict.fromkeys(requested))
    bad = [n for n in names if n not in PLATFORMS]
    if bad:
        raise ParameterError(
            f"platform(s) {', '.join(map(repr, bad))} not one of {', '.join(PLATFORMS)}"
        )
    out = [HOST_PLATFORM]
    for name in names:
        if name == HOST_PLATFORM:
            continue
        p = PLATFORMS[name]
        if _platform_compiler(p) is None:
            if log is not None:
                log(
                    f"skipped the {name} binaries of the native FMUs: no {p.compilers[0]} "
                    f"(apt-get install {p.package})"
                )
            continue
        out.append(name)
    return out


def _compiler() -> str | None:
    return find_tool("cc") or find_tool("gcc") or find_tool("clang")


def native_unavailable() -> str | None:
    """Why native FMUs cannot be built here (one line), or None if they can."""
    try:
        import casadi  # noqa: F401  # deferred: casadi, 19 ms at start-up
    except ImportError:
        return "CasADi is not installed (pip install casadi)"
    if _compiler() is None:
        return "no C compiler (cc, gcc or clang) on PATH"
    return None


def _fmi_headers() -> Path:
    import fmpy  # deferred: fmpy, 32 ms at start-up

    return Path(fmpy.__file__).resolve().parent / "c-code"
