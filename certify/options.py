"""Building frozen option dataclasses from keyword arguments, with one clear error for unknown names."""

from __future__ import annotations

from dataclasses import fields
from typing import Any, TypeVar

from certify.errors import UnknownSettingError

T = TypeVar("T")


def from_kwargs(cls: type[T], kwargs: dict[str, Any], what: str) -> T:
    """``cls(**kwargs)`` after refusing names that are not fields (naming them and the known ones).

    Lists become tuples, so that values read from JSON (file metadata, certificate
    headers) rebuild the same frozen, hashable dataclass.
    """
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(kwargs) - names)
    if unknown:
        raise UnknownSettingError(f"unknown {what}(s) {unknown}; known: {sorted(names)}")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in kwargs.items()})
