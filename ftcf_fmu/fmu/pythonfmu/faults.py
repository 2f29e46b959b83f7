"""What every pythonfmu FMU of this project does about the faults of pythonfmu's binary.

pythonfmu 0.7.0 (PythonFMU commit f301adc, folder ``pythonfmu-export/src/pythonfmu/``)
has faults that can crash or slowly fill the host process. This module runs inside
the FMU (the generated slave script and :mod:`ftcf_fmu.fmu.pythonfmu.slaves` call it); it
imports nothing but the standard library. ``docs/fmus.md`` lists the faults, with the
file and function, for reporting them upstream.

1. ``PySlaveInstance.cpp``: the interpreter state is a namespace-scope
   ``std::shared_ptr<PyState> pyState`` (destroyed by ``__cxa_atexit`` at exit), and
   ``onLibraryUnload`` (a ``__attribute__((destructor))``, run by ``_dl_fini``)
   calls ``finalizePythonInterpreter()``, which assigns the same, already destroyed
   pointer: a write into a freed control block at every normal exit of a process
   whose first pythonfmu binary stays mapped (its ``STB_GNU_UNIQUE`` symbols pin
   it). The heap is corrupted and some later ``free`` aborts ("corrupted
   double-linked list", "corrupted unsorted chunks"). :func:`register_exit_finalizer`
   registers the binary's exported ``finalizePythonInterpreter()`` with the C runtime
   (``__cxa_atexit``) at the first instantiation, in every host, Python or C. Exit
   handlers run in the reverse order of their registration, so it runs before the
   static destructor that the binary registered when it was loaded: the pointer is
   empty by then, and the two later calls (the destructor, ``onLibraryUnload``) do
   nothing. The binary is pinned in memory (``RTLD_NODELETE``) so that the handler's
   code is still mapped at exit after a host's ``dlclose``.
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
4. ``PySlaveInstance.cpp``, ``handle_py_exception``: a Python exception in any FMI
   call (pythonfmu's only way to refuse, fmi2Fatal) runs ``cleanPyObject``, which
   ``Py_XDECREF``-s the instance's class, its slave object and its log queue
   without clearing the pointers; ``~PySlaveInstance`` (``fmi2FreeInstance``) and
   ``fmi2Reset`` release them again. A host that frees an instance after fmi2Fatal
   (the standard forbids it, but hosts do), or calls it again, frees the slave twice
   and takes one reference too many from the class that every instance shares: the
   heap is corrupted and the process crashes later, anywhere. :func:`guard_exceptions`
   wraps the slave's FMI methods so that every exception leaving them first adds the
   references that the exception path will drop.
"""

from __future__ import annotations

import ctypes
import functools
import os
import sys
from collections.abc import Iterator

__all__ = ["fmi_text", "guard_exceptions", "on_reexecution", "register_exit_finalizer"]

#: The slave methods pythonfmu's binary calls (an exception in any of them is fatal).
PYTHONFMU_CALLS = (
    "setup_experiment",
    "enter_initialization_mode",
    "exit_initialization_mode",
    "terminate",
    "do_step",
    "get_real",
    "get_integer",
    "get_boolean",
    "get_string",
    "set_real",
    "set_integer",
    "set_boolean",
    "set_string",
    "_get_fmu_state",
    "_set_fmu_state",
)

#: Linux binaries whose finalizer this copy of the package registered with the C runtime.
#: Process-wide by nature: it mirrors the process-wide state of pythonfmu's binaries.
_BINARIES: list[str] = []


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


def _incref(obj) -> None:
    incref = ctypes.pythonapi.Py_IncRef
    incref.argtypes = [ctypes.py_object]
    incref.restype = None
    incref(obj)


def _keep_for_pythonfmu(slave) -> None:
    """The references ``cleanPyObject`` drops at an exception (fault 4): the class, the
    slave and its log queue keep one each, which the instance's later release (at
    ``fmi2FreeInstance`` or ``fmi2Reset``) then balances. A host that never frees the
    instance, as the standard asks after fmi2Fatal, leaves that one slave alive."""
    _incref(type(slave))
    _incref(slave)
    _incref(slave._get_log_queue())


def guard_exceptions(cls) -> None:
    """Wrap the methods of :data:`PYTHONFMU_CALLS` that ``cls`` defines itself so that an
    exception leaving them (fmi2Fatal) first takes the references pythonfmu will drop."""
    for name in PYTHONFMU_CALLS:
        fn = cls.__dict__.get(name)
        if fn is None or getattr(fn, "_guarded", False):
            continue

        def guarded(self, *args, _fn=fn):
            try:
                return _fn(self, *args)
            except BaseException:
                _keep_for_pythonfmu(self)
                raise

        guarded = functools.wraps(fn)(guarded)
        guarded._guarded = True
        setattr(cls, name, guarded)


def register_exit_finalizer(resources: str | None, model_identifier: str) -> None:
    """Make this FMU's Linux binary finalize its interpreter state before the C exit
    handlers that would destroy it twice run (fault 1 of the module docstring).

    Registers the binary's own ``finalizePythonInterpreter`` with ``__cxa_atexit``, once
    per binary, and pins the binary (``RTLD_NODELETE``) so that the function is still
    mapped at exit. Works in any host process, Python or C: the handler is C code and
    needs no interpreter. Does nothing outside Linux or when the binary cannot be found
    among the loaded libraries (then nothing is changed).
    """
    if not sys.platform.startswith("linux"):
        return
    for binary in _candidate_binaries(resources, model_identifier):
        if binary in _BINARIES:
            return
        if _register(binary):
            _BINARIES.append(binary)
            return


def _candidate_binaries(resources: str | None, model_identifier: str) -> Iterator[str]:
    """Where this FMU's binary may be loaded from, in order: next to its resources folder
    (the layout of an unzipped FMU), then any loaded file of its name (a host that loads
    the binary from elsewhere), read from ``/proc/self/maps`` only when the caller asks
    for more than the first (the file has thousands of lines where numpy and scipy are
    loaded: reading it took 5.6 ms an instance)."""
    name = f"{model_identifier}.so"
    found = []
    if resources:
        root = os.path.dirname(os.path.abspath(str(resources).rstrip("/")))
        found.append(os.path.join(root, "binaries", "linux64", name))
        yield found[0]
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as maps:
            lines = maps.readlines()
    except OSError:
        return
    for line in lines:
        fields = line.split(maxsplit=5)  # address perms offset dev inode [path]
        path = fields[5].strip() if len(fields) == 6 else ""
        if os.path.basename(path) == name and path not in found:
            found.append(path)
            yield path


def _register(binary: str) -> bool:
    """``__cxa_atexit(finalizePythonInterpreter, NULL, NULL)`` for ``binary`` if it is
    loaded in this process; True when registered."""
    mode = os.RTLD_NOW | os.RTLD_NOLOAD | getattr(os, "RTLD_NODELETE", 0x1000)
    try:
        lib = ctypes.CDLL(binary, mode=mode)  # only if loaded already; pins it
        fn = lib.finalizePythonInterpreter
        cxa_atexit = ctypes.CDLL(None).__cxa_atexit
    except (OSError, AttributeError):
        return False
    cxa_atexit.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    cxa_atexit.restype = ctypes.c_int
    # finalizePythonInterpreter takes no argument; the NULL that the C runtime passes
    # to an exit handler is ignored by the x86-64 and AArch64 calling conventions.
    return cxa_atexit(ctypes.cast(fn, ctypes.c_void_p), None, None) == 0
