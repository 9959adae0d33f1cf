"""Exceptions that the command line turns into one line on stderr and exit status 2.

Every refusal of the user's input (a value out of range, a name nobody registered, files
that do not belong together, a place that cannot be written) is a ``CertifyError``; the
command line reports anything else as an internal error (exit status 1). Each subclass
is also the built-in exception its callers caught before (``ValueError``, ``TypeError``,
``KeyError``), so library code that catches those keeps working.
"""

from __future__ import annotations


class CertifyError(Exception):
    """Base class: a problem with the user's input, reported without a traceback."""


class InvalidValueError(CertifyError, ValueError):
    """A value the user gave (an option, a setting, a family parameter) outside what it may be."""


class UnsupportedError(CertifyError, TypeError):
    """Input of a kind a step does not handle (a network layer, a policy, a planner for another kind of env)."""


class UnknownSettingError(CertifyError, TypeError):
    """Setting names (``--set KEY=VALUE``, config keys) that the receiving dataclass does not have."""


class TrajectoryFileError(CertifyError, ValueError):
    """A trajectory set (in memory or on disk) breaks the data contract."""


class UnknownNameError(CertifyError, KeyError):
    """A name (environment, planner, model, ...) that no registry knows."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class OutputPathError(CertifyError):
    """A place the user asked certify to write to (``-o``, the cache folder) that cannot be written."""
