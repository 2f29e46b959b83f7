"""The FMU files the engines load: checked before anything runs (:func:`check_fmu_file`),
and the logging callbacks every FMI 2.0 instance gets (:func:`fmi2_callbacks`)."""

from __future__ import annotations

import atexit
import os
import shutil
import zipfile
from ctypes import byref
from pathlib import Path

from ftcf_fmu.errors import FmuFileError

__all__ = ["check_fmu_file", "fmi2_callbacks", "remove_at_exit"]


#: fmpy's ``addLoggerProxy`` keeps ONE process-wide target, the logger registered
#: last, and every proxied FMU calls it. The target is therefore one ctypes thunk that
#: lives as long as the process (made once, below) and forwards to the Python logger
#: registered last: no FMU can call into a thunk that was freed with its host.
_PROXY: dict[str, object] = {}


def _proxy_thunk():
    if "thunk" not in _PROXY:
        from fmpy.fmi2 import fmi2CallbackLoggerTYPE  # deferred: fmpy, 31 ms at start-up

        def forward(env, instance, status, category, message):
            target = _PROXY.get("target")
            if target is not None:
                target(env, instance, status, category, message)

        _PROXY["thunk"] = fmi2CallbackLoggerTYPE(forward)
    return _PROXY["thunk"]


def fmi2_callbacks(logger):
    """fmi2CallbackFunctions with ``logger(env, instance, status, category, message)``.

    Keep the returned object alive as long as the FMU instance. Through fmpy's proxy
    (which formats the variadic message) every FMU's messages reach the logger
    registered last, whichever FMU sent them: attribute them by ``instance``.
    """
    from fmpy.fmi2 import (  # deferred: fmpy, 31 ms at start-up
        calloc,
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        free,
    )

    cb = fmi2CallbackFunctions()
    cb.logger = _proxy_thunk()
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    _PROXY["target"] = logger
    try:  # fmpy's proxy formats the variadic message
        from fmpy.logging import addLoggerProxy  # deferred: fmpy, 30 ms at start-up

        addLoggerProxy(byref(cb))
    except Exception:  # pragma: no cover - the proxy is an optimisation
        pass
    return cb


def _rebuild_hint(folder: Path) -> str:
    env = os.environ.get("FTCF_FMU_DIR")
    where = (
        " (the folder FTCF_FMU_DIR names)"
        if env and Path(env).resolve() == folder.resolve()
        else ""
    )
    return f"rebuild the FMUs with `ftcf build --out {folder}`{where}"


#: The files :func:`check_fmu_file` passed in this process, by their identity on disk (a
#: command checks its FMUs first, then the engine loads them: one check and parse each).
_CHECKED: dict[tuple, object] = {}


def check_fmu_file(path, interface: str = "coSimulation"):
    """The model description of the FMU file ``path`` after checking that it can be
    loaded here: a zip archive with a readable ``modelDescription.xml``, the
    ``interface`` (``"coSimulation"`` or ``"modelExchange"``), and a binary for this
    platform. Raises :class:`~ftcf_fmu.errors.FmuFileError` naming the file, what is
    wrong and the rebuild command. A file checked before in this process, not changed
    since (its inode, size and modification time), is not read again."""
    path = Path(path)
    if not path.is_file():
        raise FmuFileError(f"FMU {path} does not exist; {_rebuild_hint(path.parent)}")
    st = path.stat()
    key = (str(path.resolve()), interface, st.st_ino, st.st_size, st.st_mtime_ns)
    if key not in _CHECKED:
        _CHECKED[key] = _check_fmu_file(path, interface)
    return _CHECKED[key]


def _check_fmu_file(path: Path, interface: str):
    from fmpy import (  # deferred: fmpy, 31 ms at start-up
        platform,
        read_model_description,
        sharedLibraryExtension,
    )

    hint = _rebuild_hint(path.parent)
    if not zipfile.is_zipfile(path):
        raise FmuFileError(
            f"FMU {path} is not a zip archive ({path.stat().st_size} bytes: "
            f"truncated or not an FMU); {hint}"
        )
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            bad = zf.testzip()
        if bad is not None:
            raise zipfile.BadZipFile(f"{bad} is damaged")
        if "modelDescription.xml" not in names:
            raise FmuFileError(f"FMU {path} has no modelDescription.xml; {hint}")
        md = read_model_description(str(path))
    except FmuFileError:
        raise
    except Exception as exc:  # zipfile, lxml and fmpy's own errors
        raise FmuFileError(f"FMU {path} cannot be read ({exc}); {hint}") from None
    part = getattr(md, interface, None)
    if part is None:
        kind = "co-simulation" if interface == "coSimulation" else "Model Exchange"
        raise FmuFileError(f"FMU {path} has no {kind} interface; {hint}")
    binary = f"binaries/{platform}/{part.modelIdentifier}{sharedLibraryExtension}"
    if str(md.fmiVersion).startswith("3"):
        from fmpy import platform_tuple  # deferred: fmpy, 30 ms at start-up

        binary = f"binaries/{platform_tuple}/{part.modelIdentifier}{sharedLibraryExtension}"
    if binary not in names:
        raise FmuFileError(f"FMU {path} has no binary for this platform ({binary}); {hint}")
    return md


#: A pythonfmu FMU's content digest -> its one extraction folder in this process.
_EXTRACTED: dict[str, str] = {}


def extract_pythonfmu(path) -> str:
    """The extraction folder of the pythonfmu FMU ``path``, one per content in this
    process: the first run extracts it (removed at exit, :func:`remove_at_exit`); every
    later run of the same bytes, from any path, is instantiated from that folder and so
    from the binary already loaded. pythonfmu's binary stays mapped for the life of the
    process once loaded (``faults.py`` pins it), and its Python package stays imported:
    a new folder per run kept a new copy of both, about 0.8 MB a run on ex2_case1
    (``tests/test_memory.py``). Several instances at once (threads) share the folder, as
    FMI lets a host instantiate an FMU many times from one extraction."""
    import hashlib  # deferred: 6 ms at start-up

    from fmpy import extract  # deferred: fmpy, 36 ms at start-up

    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    folder = _EXTRACTED.get(digest)
    if folder is None or not Path(folder).is_dir():
        folder = _EXTRACTED[digest] = extract(str(path))
        remove_at_exit(folder)
    return folder


#: The pythonfmu FMUs' extraction folders of this process, removed when it exits: the
#: one process-wide record of the master, as the folders are the process's (a sweep of
#: thousands of runs left thousands of 1 MB folders in the temporary folder).
_AT_EXIT: set[str] = set()


def remove_at_exit(folder: str) -> None:
    """Remove ``folder`` (an FMU's extraction folder) when this process exits."""
    if not _AT_EXIT:
        atexit.register(_remove_left)
    _AT_EXIT.add(str(folder))


def _remove_left() -> None:
    while _AT_EXIT:
        shutil.rmtree(_AT_EXIT.pop(), ignore_errors=True)
