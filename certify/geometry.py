"""Planar geometry of oriented rectangles, vectorized over leading axes.

Collision here is closed-set overlap: rectangles that only touch collide (a car
touching a parked car has hit it). The test is the separating axis theorem: two
convex polygons are disjoint iff their projections onto some edge normal of
either polygon are disjoint intervals.

``rectangle_separation`` is that test written once over an array namespace
(``certify.arrays``): the largest gap between the two projections over the four
edge normals, positive iff the rectangles are disjoint. A rectangle's projection
onto a unit axis u is its centre's +- (half-length |u . e| + half-width |u . n|)
(e its heading, n its normal), so each centre coordinate enters once: over boxes of
states (the interval namespace) the gap's bounds stay as tight as the heading's.
``rectangles_overlap`` (corners in, numpy) is ``rectangle_separation <= 0``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from certify.arrays import NUMPY, ArrayNamespace

# Corner order: rear-right, front-right, front-left, rear-left (counter-clockwise).
_UNIT_CORNERS = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])


@dataclass(frozen=True)
class Rectangle:
    """A rectangle with centre (x, y), heading theta (radians), length along the heading and width."""

    x: float
    y: float
    theta: float
    length: float
    width: float

    def corners(self) -> np.ndarray:
        """The four corners, shape (4, 2), counter-clockwise."""
        return rectangle_corners(
            np.array([self.x]), np.array([self.y]), np.array([self.theta]), self.length, self.width
        )[0]


def rectangle_corners(x, y, theta, length: float, width: float) -> np.ndarray:
    """Corners of rectangles centred at (x, y) with heading theta: shape (..., 4, 2)."""
    x, y, theta = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float), np.asarray(theta, float))
    local = _UNIT_CORNERS * np.array([length, width])  # (4, 2)
    c, s = np.cos(theta)[..., None], np.sin(theta)[..., None]
    cx = x[..., None] + c * local[:, 0] - s * local[:, 1]
    cy = y[..., None] + s * local[:, 0] + c * local[:, 1]
    return np.stack([cx, cy], axis=-1)


def rectangles_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether rectangles with corners ``a`` and ``b`` (..., 4, 2) overlap or touch.

    Leading axes broadcast. Returns a bool array of the broadcast leading shape.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    shape = np.broadcast_shapes(a.shape, b.shape)
    a, b = np.broadcast_to(a, shape), np.broadcast_to(b, shape)
    return rectangle_separation(*_oriented(a), *_oriented(b)) <= 0


def _oriented(corners: np.ndarray) -> tuple:
    """(x, y, cos, sin, half-length, half-width) of rectangles given by their corners (..., 4, 2)."""
    e0 = corners[..., 1, :] - corners[..., 0, :]
    e1 = corners[..., 2, :] - corners[..., 1, :]
    length, width = np.hypot(e0[..., 0], e0[..., 1]), np.hypot(e1[..., 0], e1[..., 1])
    centre = (corners[..., 0, :] + corners[..., 2, :]) / 2
    safe = np.where(length > 0, length, 1.0)
    return centre[..., 0], centre[..., 1], e0[..., 0] / safe, e0[..., 1] / safe, length / 2, width / 2


def half_extent(c: Any, s: Any, half_length: Any, half_width: Any, ux: Any, uy: Any, xp: ArrayNamespace = NUMPY):
    """Half the length of the projection onto the unit axis (ux, uy) of a rectangle with heading (c, s)."""
    return half_length * xp.abs(ux * c + uy * s) + half_width * xp.abs(uy * c - ux * s)


def rectangle_separation(ax: Any, ay: Any, ac: Any, as_: Any, a_half_length: Any, a_half_width: Any,
                         bx: Any, by: Any, bc: Any, bs: Any, b_half_length: Any, b_half_width: Any,
                         xp: ArrayNamespace = NUMPY):
    """The separating-axis gap of rectangles a and b: centre (x, y), heading (cos, sin), half extents.

    max over the four edge normals u of |u . (centre_a - centre_b)| - (half-extent of a + of b along u):
    positive iff the closed rectangles are disjoint (touching gives 0). On its own axes a rectangle's
    half-extent is its half-length or half-width exactly. Written over ``xp`` (numpy, torch, intervals).
    """
    dx, dy = ax - bx, ay - by
    axes = (  # (unit axis, half-extent of a along it, of b along it)
        ((ac, as_), a_half_length, None), ((-as_, ac), a_half_width, None),
        ((bc, bs), None, b_half_length), ((-bs, bc), None, b_half_width),
    )
    gap = None
    for (ux, uy), ra, rb in axes:
        ra = half_extent(ac, as_, a_half_length, a_half_width, ux, uy, xp) if ra is None else ra
        rb = half_extent(bc, bs, b_half_length, b_half_width, ux, uy, xp) if rb is None else rb
        g = xp.abs(ux * dx + uy * dy) - (ra + rb)
        gap = g if gap is None else xp.maximum(gap, g)
    return gap
