"""Loading LAMMPS' Python module without LD_LIBRARY_PATH.

The ``lammps`` wheel's ``liblammps.so`` needs ``libmpi.so.12`` (the MPICH ABI), which the
``mpich`` wheel installs into ``<venv>/lib``: not on the loader's path, so creating an instance
fails unless LD_LIBRARY_PATH names that folder. ``load_libmpi`` loads the library once with
RTLD_GLOBAL before LAMMPS is used, which satisfies liblammps' dependency:

1. a ``libmpi.so.12`` that the system loader already finds (LD_LIBRARY_PATH set, a cluster's
   MPICH-ABI MPI module loaded: MPICH, Intel MPI, Cray MPICH, MVAPICH) wins;
2. otherwise the copy of the installed ``mpich`` wheel (found through importlib.metadata), or
   ``<sys.prefix>/lib/libmpi.so.12``.
"""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path

LIBMPI = "libmpi.so.12"
QUIET_ARGS = ["-log", "none", "-screen", "none", "-nocite"]
_loaded: str | None = None


class LammpsUnavailable(ImportError):
    """LAMMPS' Python module cannot be imported or cannot load its library."""


def libmpi_candidates() -> list[Path]:
    """Files that may be the mpich wheel's ``libmpi.so.12``, most specific first."""
    found = []
    try:
        from importlib import metadata

        for f in metadata.files("mpich") or []:
            if f.name == LIBMPI:
                found.append(Path(f.locate()).resolve())
    except metadata.PackageNotFoundError:
        pass
    found.append(Path(sys.prefix) / "lib" / LIBMPI)
    return found


def load_libmpi() -> str | None:
    """Load ``libmpi.so.12`` with RTLD_GLOBAL (once); the name or path loaded, None if none was found."""
    global _loaded
    if _loaded is not None:
        return _loaded
    for name in [LIBMPI, *map(str, libmpi_candidates())]:
        if name != LIBMPI and not Path(name).is_file():
            continue
        try:
            ctypes.CDLL(name, mode=ctypes.RTLD_GLOBAL)
        except OSError:
            continue
        _loaded = name
        return name
    return None


def open_lammps(cmdargs: list[str] | None = None):
    """A new ``lammps.lammps`` instance (quiet by default); LammpsUnavailable if it cannot be created."""
    load_libmpi()
    try:
        import lammps
    except ImportError as exc:
        raise LammpsUnavailable("the LAMMPS Python module is not installed (pip install 'jamstress[lammps]')") from exc
    try:
        return lammps.lammps(cmdargs=list(QUIET_ARGS if cmdargs is None else cmdargs))
    except OSError as exc:
        raise LammpsUnavailable(f"LAMMPS' library failed to load ({exc}); no {LIBMPI} was found "
                                "(install the mpich wheel, or load an MPICH-ABI MPI)") from exc


_available: bool | None = None


def lammps_available() -> bool:
    """True if a LAMMPS instance with ``pair_style gran/hertz/history`` can be created here."""
    global _available
    if _available is None:
        try:
            lmp = open_lammps()
        except ImportError:
            _available = False
        else:
            try:
                _available = bool(lmp.has_style("pair", "gran/hertz/history"))
            finally:
                lmp.close()
    return _available
