"""What every command shares: the rich consoles, one-line errors, atomic file writes, provenance."""

from __future__ import annotations

import contextlib
import json
import os
import platform
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

from rich.console import Console

from certify.errors import CertifyError
from certify.files import atomic_path, json_default, sha256_file  # noqa: F401  (atomic_path re-exported)

console = Console()
err_console = Console(stderr=True)


class UsageError(CertifyError):
    """Bad command-line input (exit status 2)."""


def fail(message: str) -> None:
    """Stop the command with one line on stderr and exit status 2."""
    raise UsageError(message)


def write_json(path: str | os.PathLike, obj) -> Path:
    """Write JSON atomically (sorted keys, indented)."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=json_default) + "\n")
    return Path(path)


def versions() -> dict:
    """Versions of Python and the libraries whose behaviour a result depends on (those importable)."""
    from importlib import metadata

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for dist in ("certify", "numpy", "torch", "gymnasium", "mujoco", "casadi", "ompl", "cvxpy",
                 "stable-baselines3", "sb3-contrib"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    return out


def provenance(seeds: dict | None = None, inputs: dict | None = None) -> dict:
    """What a report records about how it was made: command line, versions, seeds, input hashes."""
    return {
        "command": sys.argv[:],
        "versions": versions(),
        "seeds": seeds or {},
        "inputs": {k: {"path": str(p), "sha256": sha256_file(p)} for k, p in (inputs or {}).items()},
    }


@contextlib.contextmanager
def progress_bar(label: str, total: int, enabled: bool = True) -> Iterator[Callable[[int], None] | None]:
    """A rich progress bar over ``total`` items, or None when disabled (not a terminal, or --quiet).

    Yields a callable taking the number of items done so far.
    """
    if not (enabled and show_progress()):
        yield None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=console,
                  transient=True) as bar:
        task = bar.add_task(label, total=total)
        yield lambda done: bar.update(task, completed=done)


def counting(update: Callable[[int], None] | None) -> Callable[..., None] | None:
    """A progress callback that counts its calls (for callers that report each finished item)."""
    if update is None:
        return None
    done = [0]

    def tick(*_args) -> None:
        done[0] += 1
        update(done[0])

    return tick


def show_progress() -> bool:
    """Progress bars only on a terminal."""
    return console.is_terminal
