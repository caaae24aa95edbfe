"""Errors the user is meant to read.

Every error raised for bad input is one line that names the offending value
and says how to fix it. The command line prints ``error: <message>`` for any
:class:`ChemcompactError` and exits with status 2, never a traceback.
"""

import errno


class ChemcompactError(Exception):
    """Base class of all errors that carry a user-facing one-line message."""


class InputError(ChemcompactError, ValueError):
    """A value given by the user (argument, config key, file) is invalid."""


class DamagedFileError(InputError):
    """A file of the code's own format that cannot be read whole (truncated, corrupt): deleting it
    and rerunning the step that writes it is the fix."""


class ConvergenceError(ChemcompactError):
    """An iterative procedure did not reach its tolerance within its budget."""


class MeshError(ChemcompactError, RuntimeError):
    """gmsh could not mesh a pore space (a self-intersecting surface mesh of a very dense pack,
    say): one line with gmsh's words and what to try; the stage's other results stand."""


class StudyError(ChemcompactError, RuntimeError):
    """A study of a sweep failed (the others finished; its folder is resumable)."""


class OutputError(ChemcompactError, OSError):
    """A file could not be written (read-only file system, disk full, no permission): ``path`` is the
    file, ``reason`` the system's words (``"Read-only file system"``); still an :class:`OSError`
    with the system's ``errno``. The message names the file and asks for a writable folder."""

    def __init__(self, path, exc: OSError):
        reason = exc.strerror or str(exc) or exc.__class__.__name__
        super().__init__(exc.errno, reason, str(path))
        self.path, self.reason = str(path), reason

    def __str__(self) -> str:
        fix = "free disk space or give a folder on another disk" if self.errno in _FULL else "give a writable folder"
        return f"cannot write {self.path}: {self.reason}: {fix}"


_FULL = (errno.ENOSPC, errno.EDQUOT)


class ImplausibleValueWarning(UserWarning):
    """A value given to an SI entry point of the library is legal but implausible in SI units
    (e.g. ``temperature=300``, meant as °C): the computation goes on, with one warning."""


def warn_implausible(message: str, stacklevel: int = 3) -> None:
    """Warn once per call site with an :class:`ImplausibleValueWarning` (never silence, never an error)."""
    import warnings

    warnings.warn(message, ImplausibleValueWarning, stacklevel=stacklevel)


def require(condition: bool, message: str, error=InputError) -> None:
    """Raise ``error(message)`` unless ``condition`` holds.

    ``message`` must be one line naming the problem and the fix, e.g.
    ``"radius -1e-4 m is not positive: give radii > 0"``.
    """
    if not condition:
        raise error(message)
