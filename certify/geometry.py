"""Planar geometry of oriented rectangles, vectorized over leading axes.

Collision here is closed-set overlap: rectangles that only touch collide (a car
touching a parked car has hit it). The test is the separating axis theorem: two
convex polygons are disjoint iff their projections onto some edge normal of
either polygon are disjoint intervals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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


def _edge_normals(corners: np.ndarray) -> np.ndarray:
    """The two distinct edge normals of each rectangle: shape (..., 2, 2)."""
    e0 = corners[..., 1, :] - corners[..., 0, :]
    e1 = corners[..., 2, :] - corners[..., 1, :]
    edges = np.stack([e0, e1], axis=-2)
    return np.stack([-edges[..., 1], edges[..., 0]], axis=-1)


def _interval(axes: np.ndarray, corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Min and max of the corners' projections on each axis: (..., n_axes) each.

    Written as elementwise maxima over the four corners rather than a reduction over
    a length-4 axis: numpy's reductions over tiny trailing axes are several times
    slower, and this runs on every rollout step.
    """
    ax, ay = axes[..., 0], axes[..., 1]
    p = [ax * corners[..., j, 0][..., None] + ay * corners[..., j, 1][..., None] for j in range(4)]
    lo = np.minimum(np.minimum(p[0], p[1]), np.minimum(p[2], p[3]))
    hi = np.maximum(np.maximum(p[0], p[1]), np.maximum(p[2], p[3]))
    return lo, hi


def rectangles_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether rectangles with corners ``a`` and ``b`` (..., 4, 2) overlap or touch.

    Leading axes broadcast. Returns a bool array of the broadcast leading shape.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    shape = np.broadcast_shapes(a.shape, b.shape)
    a, b = np.broadcast_to(a, shape), np.broadcast_to(b, shape)
    axes = np.concatenate([_edge_normals(a), _edge_normals(b)], axis=-2)  # (..., 4, 2)
    lo_a, hi_a = _interval(axes, a)
    lo_b, hi_b = _interval(axes, b)
    separated = (hi_a < lo_b) | (hi_b < lo_a)
    return ~separated.any(-1)
