"""Exceptions that the command line turns into one line on stderr and exit status 2."""


class CertifyError(Exception):
    """Base class: a problem with the user's input, reported without a traceback."""


class TrajectoryFileError(CertifyError, ValueError):
    """A trajectory set (in memory or on disk) breaks the data contract."""


class UnknownNameError(CertifyError, KeyError):
    """A name (environment, planner, model, ...) that no registry knows."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""
