"""Errors of agent loading (the command line turns them into one line on stderr and exit status 2)."""

from certify.errors import CertifyError


class AgentLoadError(CertifyError, ValueError):
    """An agent file certify cannot load (or refuses to load safely)."""


TRUST_HINT = "pass --trust-agent to load it with plain SB3 loading (runs the zip's pickled code)"
