"""What running an FMU through FMPy here needs, made cheap: its extraction and its slave.

:func:`extract_runtime` unzips only what a run reads.

:class:`FMU2LeanSlave` is FMPy's ``FMU2Slave`` with its table of FMI function
signatures built once per process. FMPy builds the ctypes signature of each of its
~34 FMI 2.0 functions from the annotations of its wrapper methods
(``inspect.signature``) every time it loads an FMU: about 0.7 ms per FMU, as much as
a whole 2 s run of the native loop spends stepping. The table depends only on FMPy's
class, not on the FMU, so the lean slave takes it from FMPy's own ``_loadFunctions``
once (at the first FMU of the process) and reuses it: every later FMU gets the same
argtypes, restype and argnames FMPy would have given it, on its own library's functions.
"""
from __future__ import annotations

import threading
import zipfile
from pathlib import Path

from fmpy.fmi2 import FMU2Slave


def extract_runtime(fmu, dest: Path) -> str:
    """Extract what running the FMU here needs: ``modelDescription.xml``, ``resources/`` and
    this platform's ``binaries/`` (FMI 2.0's folder, e.g. ``linux64``, and FMI 3.0's, e.g.
    ``x86_64-linux``; not the other platforms' binaries, ``sources/`` or
    ``documentation/``, which made up most of the bytes and of the set-up time of a run).

    ``fmu`` is the FMU's path or an open :class:`zipfile.ZipFile` of it.
    """
    from fmpy import platform, platform_tuple

    folders = (f"binaries/{platform}/", f"binaries/{platform_tuple}/")
    with (zipfile.ZipFile(fmu) if not isinstance(fmu, zipfile.ZipFile) else fmu) as zf:
        names = [n for n in zf.namelist() if n == "modelDescription.xml" or n.startswith("resources/")
                 or n.startswith(folders)]
        zf.extractall(dest, members=names)     # zipfile keeps every member inside dest
    return str(dest)


_SPECS: dict[type, dict[str, tuple]] = {}
_LOCK = threading.Lock()


class FMU2LeanSlave(FMU2Slave):
    """``fmpy.fmi2.FMU2Slave`` (same constructor, same methods), loading faster.

    (FMPy picks the FMI version's function prefix from the class name: it starts with FMU2.)
    """

    def _loadFunctions(self) -> None:
        specs = _SPECS.get(type(self))
        if specs is None:
            super()._loadFunctions()            # FMPy's own: the reference for the table
            with _LOCK:
                _SPECS[type(self)] = {name: (f.argnames, f.argtypes, f.restype)
                                      for name, f in self._functions.items()}
            return
        dll = self.dll
        for name, (argnames, argtypes, restype) in specs.items():
            c_fun = getattr(dll, name)          # AttributeError for a missing function, as FMPy
            c_fun.argnames = argnames
            c_fun.argtypes = argtypes
            c_fun.restype = restype
            self._functions[name] = c_fun
