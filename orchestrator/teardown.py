"""A workaround for pythonfmu 0.7's teardown abort, for any process that hosts its FMUs.

The abort ("corrupted double-linked list", "free(): corrupted unsorted chunks", SIGABRT at
process exit, a few percent of the processes that loaded pythonfmu FMUs): pythonfmu's library
holds a global ``std::shared_ptr<PyState>`` that an ELF destructor resets; the first copy of the
library a process loads cannot be unloaded (its std::regex symbols are STB_GNU_UNIQUE), so at
exit its static destructor frees the pointer's block and the ELF destructor then writes to it.
Resetting the pointer while it is still alive, through the library's exported
``finalizePythonInterpreter()``, leaves the destructors nothing to free twice.

:func:`finalize_loaded_pythonfmu` does that for every library still loaded in the process
(found in ``/proc/self/maps``, opened with ``RTLD_NOLOAD`` so that nothing is loaded anew); it is
registered with :mod:`atexit` when this module is imported, which :mod:`.fmu` does. When
Python runs it (at interpreter exit, before the C exit handlers), every FMU instance has been
freed; an instance still alive keeps its own reference to the state, so the call is safe
anyway (the state then goes with the instance). Linux only: elsewhere it does nothing.
"""

from __future__ import annotations

import atexit
import ctypes
import os
import sys

__all__ = ["finalize_loaded_pythonfmu"]

_SYMBOL = "finalizePythonInterpreter"


def _loaded_shared_objects() -> list[str]:
    """Paths of the shared objects mapped into this process (Linux /proc/self/maps)."""
    paths = []
    try:
        with open("/proc/self/maps") as maps:
            for line in maps:
                fields = line.split(maxsplit=5)
                if len(fields) == 6 and ".so" in fields[5]:
                    path = fields[5].strip().removesuffix(" (deleted)")
                    if path not in paths:
                        paths.append(path)
    except OSError:
        return []
    return paths


def finalize_loaded_pythonfmu() -> int:
    """Call ``finalizePythonInterpreter()`` of every loaded library that exports it (pythonfmu's
    and the project's status shim, which passes it on); return how many were called."""
    if not sys.platform.startswith("linux"):
        return 0
    called = 0
    for path in _loaded_shared_objects():
        try:
            library = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LOCAL)
        except OSError:  # not loaded under this name (or unloaded meanwhile): nothing to do
            continue
        function = getattr(library, _SYMBOL, None)
        if function is None:
            continue
        function.restype = None
        function()  # ctypes releases the GIL; PyState's destructor only joins a finished thread
        called += 1
    return called


atexit.register(finalize_loaded_pythonfmu)
