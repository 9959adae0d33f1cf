"""The agents shipped with certify: SB3 zips trained by ``certify train-agent``, as package data.

Each zip carries a ``certify.json`` member (its environment, variant, seed, budget and
observation transform); ``manifest.json`` beside them records how each was made and what
it measured (training and test success, the command that reproduces it), and README.md
says the same for people. Address one as ``shipped:NAME`` (``resolve``); ``certify agents``
lists them.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

from certify.errors import CertifyError

FOLDER = Path(__file__).resolve().parent
"""Where the zips live (inside the installed package)."""
MANIFEST = FOLDER / "manifest.json"
PREFIX = "shipped"


def read_member(path: str | Path) -> dict | None:
    """A zip's ``certify.json`` (None when it is not a certify-trained zip)."""
    try:
        with zipfile.ZipFile(path) as z:
            doc = json.loads(z.read("certify.json"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None
    return doc if isinstance(doc, dict) else None


def manifest() -> dict[str, dict]:
    """name -> the manifest entry (description, reproduce command, measured success); {} without a manifest."""
    try:
        doc = json.loads(MANIFEST.read_text())
    except (OSError, ValueError):
        return {}
    return {a["name"]: a for a in doc.get("agents", []) if isinstance(a, dict) and "name" in a}


def names() -> list[str]:
    """The shipped agents' names (zip stems)."""
    return sorted(p.stem for p in FOLDER.glob("*.zip") if read_member(p) is not None)


def resolve(spec: str) -> str:
    """``shipped:NAME`` -> the zip's path (``CertifyError`` naming the choices); any other spec unchanged."""
    prefix, sep, name = str(spec).partition(":")
    if not (sep and prefix.lower() == PREFIX):
        return spec
    path = FOLDER / f"{name}.zip"
    if not name or not path.is_file():
        raise CertifyError(f"agent {spec!r}: no shipped agent {name!r}; shipped: {', '.join(names()) or 'none'}")
    return str(path)

