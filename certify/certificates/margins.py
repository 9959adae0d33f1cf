"""The margin rule now lives with the rest of Definition 3.2 in ``certify.conditions`` (kept for old imports)."""

from certify.conditions import MarginRule

__all__ = ["MarginRule"]
