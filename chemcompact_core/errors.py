"""Errors the user is meant to read.

Every error raised for bad input is one line that names the offending value
and says how to fix it. The command line prints ``error: <message>`` for any
:class:`ChemcompactError` and exits with status 2, never a traceback.
"""


class ChemcompactError(Exception):
    """Base class of all errors that carry a user-facing one-line message."""


class InputError(ChemcompactError, ValueError):
    """A value given by the user (argument, config key, file) is invalid."""


class ConvergenceError(ChemcompactError):
    """An iterative procedure did not reach its tolerance within its budget."""


class StudyError(ChemcompactError, RuntimeError):
    """A study of a sweep failed (the others finished; its folder is resumable)."""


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
