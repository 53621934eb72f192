"""The exception tree of ncbf-gym.

Every error the package raises on purpose derives from :class:`NCBFError`, so callers can
catch the whole family at once. Each message names the offending value and what was
expected.
"""

from __future__ import annotations

__all__ = [
    "NCBFError",
    "ConfigError",
    "InputError",
    "SolverError",
    "SolverUnavailableError",
    "MissingRecordError",
]


class NCBFError(Exception):
    """Root of every error raised on purpose by ncbf-gym."""


class ConfigError(NCBFError, ValueError):
    """An invalid parameter, configuration key or name (barrier, guard, solver, ...)."""


class InputError(NCBFError, ValueError):
    """An invalid run-time input: a NaN or infinite state, a wrong shape, a negative speed."""


class SolverError(NCBFError, RuntimeError):
    """A QP backend failed and the caller asked for failures to raise."""


class SolverUnavailableError(SolverError, ImportError):
    """A QP backend was requested that is not installed; the message says what to install."""


class MissingRecordError(NCBFError, KeyError):
    """A consumer read a key of the safety record from an ``info`` that has none: the env
    is not wrapped by a safety filter. The message names the key."""

    def __str__(self) -> str:
        # KeyError's own str() would show the message as a quoted repr.
        return str(self.args[0]) if self.args else ""
