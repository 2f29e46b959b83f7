"""What every pythonfmu FMU of this project does about the faults of pythonfmu's binary.

pythonfmu 0.7.0 (PythonFMU commit f301adc, folder ``pythonfmu-export/src/pythonfmu/``)
has faults that can crash or slowly fill the host process. This module runs inside
the FMU (the generated slave script and :mod:`ftcf_fmu.fmi.slaves` call it); it
imports nothing but the standard library. ``docs/fmus.md`` lists the faults, with the
file and function, for reporting them upstream.

1. ``PySlaveInstance.cpp``: the interpreter state is a namespace-scope
   ``std::shared_ptr<PyState> pyState`` (destroyed by ``__cxa_atexit`` at exit), and
   ``onLibraryUnload`` (a ``__attribute__((destructor))``, run by ``_dl_fini``)
   calls ``finalizePythonInterpreter()``, which assigns the same, already destroyed
   pointer: a write into a freed control block at every normal exit of a process
   whose first pythonfmu binary stays mapped (its ``STB_GNU_UNIQUE`` symbols pin
   it). The heap is corrupted and some later ``free`` aborts ("corrupted
   double-linked list"). :func:`register_exit_finalizer` calls the binary's exported
   ``finalizePythonInterpreter()`` from a Python ``atexit`` handler, which runs
   before the C exit handlers: the pointer is empty by then, and the two later
   calls do nothing. Only in a Python host process (``sys.orig_argv`` is not empty);
   in a C host the interpreter belongs to the binary and is finalized by it.
2. ``PySlaveInstance.cpp``, ``findClass``: at every ``fmi2Instantiate`` the script
   is executed again (new class objects each time) with the module's dict as
   globals, and that dict, a borrowed reference, is ``Py_DECREF``-ed afterwards; the
   constructor inserts the resources folder into ``sys.path`` each time.
   :func:`on_reexecution` takes the one reference the binary will drop (no list that
   grows) and removes the path entry this instantiation added; the script reuses
   the class made at the first import.
3. ``fmi2.cpp`` (``Fmi2Logger::debugLog``) passes the message as the ``printf``
   format of the host's variadic logger, and so do the exception messages of every
   FMI call: a ``%s`` in a message makes the host read arguments that are not
   there. :func:`fmi_text` escapes ``%``.
"""

from __future__ import annotations

import atexit
import ctypes
import os
import sys

__all__ = ["fmi_text", "on_reexecution", "register_exit_finalizer"]

#: Linux binaries of the FMUs whose instances this copy of the package served.
#: Process-wide by nature: it mirrors the process-wide state of pythonfmu's binaries.
_BINARIES: list[str] = []
_REGISTERED: list[bool] = []


def fmi_text(message: object) -> str:
    """``message`` made safe as a printf format (``%`` doubled): pythonfmu hands every
    log and exception message to the host's logger as its format string."""
    return str(message).replace("%", "%%")


def on_reexecution(module_globals: dict, script_name: str) -> None:
    """Called by the generated script when pythonfmu's ``findClass`` executes it again.

    Adds the reference to ``module_globals`` that the binary drops after the
    execution, and removes ``sys.path[0]`` if it is the resources folder this
    instantiation inserted (the folder that holds ``script_name``); the modules it
    served are imported already.
    """
    incref = ctypes.pythonapi.Py_IncRef
    incref.argtypes = [ctypes.py_object]
    incref.restype = None
    incref(module_globals)
    if sys.path and os.path.isfile(os.path.join(str(sys.path[0]), script_name)):
        del sys.path[0]


def register_exit_finalizer(resources: str | None, model_identifier: str) -> None:
    """Make this FMU's Linux binary finalize its interpreter state before the C exit
    handlers run (fault 1 of the module docstring). Does nothing outside Linux,
    outside a Python host process, or without a resources folder."""
    if not sys.platform.startswith("linux") or not getattr(sys, "orig_argv", None):
        return
    if not resources:
        return
    root = os.path.dirname(os.path.abspath(str(resources).rstrip("/")))
    binary = os.path.join(root, "binaries", "linux64", f"{model_identifier}.so")
    if binary not in _BINARIES:
        _BINARIES.append(binary)
    if not _REGISTERED:
        atexit.register(_finalize_binaries)
        _REGISTERED.append(True)


def _finalize_binaries() -> None:
    """``finalizePythonInterpreter()`` of every recorded binary that is still loaded
    (``RTLD_NOLOAD``: a binary that was unloaded is left alone)."""
    mode = os.RTLD_NOW | os.RTLD_NOLOAD
    for binary in _BINARIES:
        try:
            lib = ctypes.CDLL(binary, mode=mode)
            fn = lib.finalizePythonInterpreter
        except (OSError, AttributeError):
            continue
        fn.argtypes = []
        fn.restype = None
        fn()
