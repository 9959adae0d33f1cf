"""Errors of agent loading (the command line turns them into one line on stderr and exit status 2)."""

import re

from certify.errors import CertifyError


class AgentLoadError(CertifyError, ValueError):
    """An agent file certify cannot load (or refuses to load safely)."""


class RunFolderError(AgentLoadError):
    """An rl-zoo log folder / algorithm / env / experiment id combination that names no agent zip."""


class EnvInferenceError(AgentLoadError):
    """The environment an agent is for cannot be told from the agent alone (none or several fit)."""


TRUST_HINT = "pass --trust-agent to load it with plain SB3 loading (runs the zip's pickled code)"

_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def one_line(text: str, limit: int = 200) -> str:
    """``text`` without terminal escape codes, on one line, cut at a word boundary (with "...") past ``limit``."""
    flat = " ".join(_ANSI.sub("", str(text)).split())
    if len(flat) <= limit:
        return flat
    cut = flat[:limit].rsplit(" ", 1)[0]  # never mid-word
    return cut.rstrip(".,;:") + " ..."
