"""The environments' constraint predicates over boxes of states: certainly unsafe, certainly safe, or unknown.

Each environment writes its constraint predicate once, as a signed margin
``model.constraint_margin(states, xp)`` over an array namespace (Car-Parking: the
separating-axis gap between the car and each parked car and the distances to the
curb and the road edge; Reacher: the distance between each capsule link and the
floor and the stacks; Fetch: +inf, no constraints), and ``model.violates`` is
``margin <= 0`` (``model.unsafe_at_zero``) or ``margin < 0`` on the numpy value.
Evaluated in the interval namespace (``verifiers.intervals``) the same function
bounds the margin over a box, and ``box_safety`` reads the bounds:

- ``SAFE``: the lower bound is > 0 (>= 0 where 0 is safe): every state of the box is safe;
- ``UNSAFE``: the upper bound is <= 0 (< 0 where 0 is safe): every state is unsafe;
- ``UNKNOWN``: neither (the box straddles the boundary, or the bounds are too loose).

Sound for the float64 predicate, not only for the real one: every interval
operation rounds outward from the float result of its endpoints and rounding is
monotone, so the box of each step contains the float value numpy computes at any
state of the box (library functions are widened by a few ulps,
``intervals.LIBM_ULPS``). The property tests (tests/test_unsafe_regions.py) sample
states of boxes and compare with ``model.violates``.
"""

from __future__ import annotations

from enum import IntEnum
from typing import Any

import numpy as np
import torch

from verifiers.intervals import Interval, as_interval, interval_namespace


class Safety(IntEnum):
    """The three-valued answer of ``box_safety`` for one box."""

    SAFE = 0
    UNSAFE = 1
    UNKNOWN = 2


def has_margin(model: Any) -> bool:
    """Whether the model writes its constraint predicate as a margin over array namespaces."""
    try:
        model.constraint_margin(np.zeros((1, model.state_dim)))
    except NotImplementedError:
        return False
    return True


def margin_bounds(model: Any, low: Any, high: Any) -> Interval:
    """Bounds (B,) of ``model.constraint_margin`` over each box [low, high] (B, d) of states."""
    lo = torch.as_tensor(np.asarray(low, dtype=np.float64) if not isinstance(low, torch.Tensor) else low,
                         dtype=torch.float64)
    hi = torch.as_tensor(np.asarray(high, dtype=np.float64) if not isinstance(high, torch.Tensor) else high,
                         dtype=torch.float64)
    return as_interval(model.constraint_margin(Interval(lo.reshape(-1, lo.shape[-1]), hi.reshape(-1, hi.shape[-1])),
                                               interval_namespace()))


def safety_of_bounds(model: Any, bounds: Interval) -> torch.Tensor:
    """``Safety`` codes (int64, (B,)) from margin bounds; NaN bounds are ``UNKNOWN``."""
    lo, hi = bounds.lo, bounds.hi
    if getattr(model, "unsafe_at_zero", True):
        safe, unsafe = lo > 0, hi <= 0
    else:
        safe, unsafe = lo >= 0, hi < 0
    out = torch.full(lo.shape, int(Safety.UNKNOWN), dtype=torch.int64)
    out[safe] = int(Safety.SAFE)
    out[unsafe & ~safe] = int(Safety.UNSAFE)
    return out


def box_safety(model: Any, low: Any, high: Any) -> torch.Tensor:
    """For each box [low, high] (B, d): ``Safety.SAFE``, ``UNSAFE`` or ``UNKNOWN`` (int64 codes, (B,))."""
    return safety_of_bounds(model, margin_bounds(model, low, high))


def violates_box(model: Any, low: Any, high: Any) -> list[Safety]:
    """``box_safety`` as ``Safety`` members (one per box): the three-valued ``model.violates`` over boxes."""
    return [Safety(int(k)) for k in box_safety(model, low, high).tolist()]
