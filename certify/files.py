"""Files: atomic writes (a temporary name in the same folder, then a rename), writability checks before work,
hashing, JSON of numpy values."""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from certify.errors import OutputPathError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` only if the block succeeds.

    The file gets the permissions an ordinary ``open(path, "w")`` would give
    (``mkstemp`` alone makes it private to the user).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except OSError as e:
        if e.filename is None or os.fsdecode(e.filename) != tmp:
            raise
        # the temporary name is ours, not the user's: name the file they asked for
        raise OSError(e.errno, e.strerror, str(path)) from e
    finally:
        Path(tmp).unlink(missing_ok=True)


def ensure_writable(path: str | os.PathLike, what: str, folder: bool = False) -> Path:
    """``path``, after making sure certify can write there; refused with ``OutputPathError`` before any work.

    Called before planning, training or rollouts, so that a bad ``-o`` or cache folder is
    reported at once, naming the user's path, not after the work and not as an internal
    temporary file. Nothing is created: a probe file is made and removed in the nearest
    existing folder (write permission alone says nothing for root or a read-only mount).

    Args:
        path: a file to be written (its folder may not exist yet) or, with ``folder``, a folder to be
            created or written into.
        what: how the user named the place, for the message ("-o", "the cache folder (CERTIFY_CACHE)").
    """
    path = Path(path)
    if folder and path.exists() and not path.is_dir():
        raise OutputPathError(f"{what} {path}: a file is there, not a folder")
    if not folder and path.is_dir():
        raise OutputPathError(f"{what} {path}: a folder is there, not a file")
    if not folder and path.exists() and not os.access(path, os.W_OK):
        raise OutputPathError(f"{what} {path}: the file is not writable")
    where = path if folder else path.parent
    while not where.exists() and where != where.parent:  # the nearest folder that exists
        where = where.parent
    if not where.is_dir():
        raise OutputPathError(f"{what} {path}: {where} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=where, prefix=".certify-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OutputPathError(f"{what} {path}: cannot write in {where} ({e.strerror or e})") from None
    return path


def sha256_file(path: str | os.PathLike) -> str:
    """The sha256 of a file's bytes (how reports identify their inputs)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def json_default(o):
    """``json.dumps(default=...)`` for numpy scalars and arrays and paths."""
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON-serializable")
