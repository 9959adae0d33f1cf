"""Car-Parking planning hooks: workspace box, smooth collision constraints, warm start, fast validity test.

Collision constraints for the optimizer (conservative, C1):

- the car's 5.0 x 1.8 rectangle is covered by ``n_circles`` discs of radius
  r = sqrt((L / 2n)^2 + (W / 2)^2) centred on its axis (each disc covers one of n
  equal slices of the rectangle), inflated by ``margin``;
- a disc clears a parked car (a rectangle of half-extents (hx, hy), any heading)
  iff the distance of its centre to the rectangle, written in the rectangle's
  frame as relu(|dx| - hx)^2 + relu(|dy| - hy)^2, is at least r^2 (exact for a disc;
  differentiable, as the squared relu is C1);
- the curb and the road edge bound every corner's y coordinate (exact, smooth).

The car inside all discs cannot touch a parked car; replay with the exact
``ParkingModel.violates`` is the final word anyway.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from certify.envs.parking import ParkingModel
from certify.policies import ParkingPathFollower
from certify.tasks import ReachTask
from planners.adapter import PlanningAdapter, goal_box


class ParkingAdapter(PlanningAdapter):
    """Planning hooks of ``ParkingModel``.

    Args:
        model: the Car-Parking model.
        n_circles: discs covering the car in the optimizer's collision constraints.
        margin: extra clearance of the optimizer's constraints [m].
        x_margin: how far beyond the start and the goal the workspace box extends along x [m].
        max_heading: heading bound of the workspace box [rad] (the manoeuvre never turns around).
    """

    def __init__(self, model: ParkingModel, n_circles: int = 4, margin: float = 0.05, x_margin: float = 5.0,
                 max_heading: float = math.pi / 2):
        super().__init__(model)
        self.n_circles = int(n_circles)
        self.margin = float(margin)
        self.x_margin = float(x_margin)
        self.max_heading = float(max_heading)
        p = model.params
        self._half = (p.car_length / 2, p.car_width / 2)
        self._obstacles = model.obstacles()
        self._obstacle_corners = [[(float(u), float(v)) for u, v in ob.corners()] for ob in self._obstacles]
        self._obstacle_aabb = [(min(xs), max(xs), min(ys), max(ys))
                               for xs, ys in (zip(*cs, strict=True) for cs in self._obstacle_corners)]
        self._obstacle_axes = [((math.cos(ob.theta), math.sin(ob.theta)), (-math.sin(ob.theta), math.cos(ob.theta)))
                               for ob in self._obstacles]

    def state_bounds(self, start: np.ndarray, task: ReachTask) -> tuple[np.ndarray, np.ndarray]:
        p = self.model.params
        g_lo, g_hi = goal_box(task).bounds(start)
        hw = p.car_width / 2
        lo = np.array([min(start[0], g_lo[0]) - self.x_margin, p.curb_y + hw, -self.max_heading, -p.v_max])
        hi = np.array([max(start[0], g_hi[0]) + self.x_margin, p.road_edge_y - hw, self.max_heading, p.v_max])
        return lo, hi

    # --- optimizer -----------------------------------------------------------------------
    def circle_radius(self) -> float:
        hl, hw = self._half
        return math.hypot(hl / self.n_circles, hw) + self.margin

    def constraints(self, state: Any) -> list:
        import casadi as ca

        p = self.model.params
        x, y, th = state[0], state[1], state[2]
        c, s = ca.cos(th), ca.sin(th)
        hl, hw = self._half
        out = []
        r = self.circle_radius()
        offsets = [-hl + hl / self.n_circles * (2 * j + 1) for j in range(self.n_circles)]
        for ob in self._obstacles:
            co, so = math.cos(ob.theta), math.sin(ob.theta)
            for d in offsets:
                px, py = x + d * c - ob.x, y + d * s - ob.y
                lx, ly = co * px + so * py, -so * px + co * py  # disc centre in the obstacle's frame
                ex = ca.fmax(ca.fabs(lx) - ob.length / 2, 0.0)
                ey = ca.fmax(ca.fabs(ly) - ob.width / 2, 0.0)
                out.append(ex**2 + ey**2 - r**2)
        # |corner offset in y| = hl |sin| + hw |cos|; written per corner to stay smooth
        for sl in (-1.0, 1.0):
            for sw in (-1.0, 1.0):
                cy = y + sl * hl * s + sw * hw * c
                out.append(cy - (p.curb_y + self.margin))
                out.append((p.road_edge_y - self.margin) - cy)
        return out

    def warm_start(self, start: np.ndarray, task: ReachTask) -> np.ndarray | None:
        """The scripted ``ParkingPathFollower``'s actions from ``start`` until goal entry or the horizon."""
        policy = ParkingPathFollower(self.model)
        s = np.asarray(start, float)
        actions = []
        for _ in range(task.horizon):
            a = self.model.clip_action(policy(self.model.observe(s[None]))[0])
            actions.append(a)
            s = self.model.step(s, a)
            if bool(task.goal.contains(s)):
                break
        return np.asarray(actions, float).reshape(-1, self.model.action_dim)

    # --- sampling planner -----------------------------------------------------------------
    def certainly_valid(self, state) -> bool:
        """Road limits, then per parked car bounding boxes or separating axes, in floats with 1e-9 clearance: sound."""
        p = self.model.params
        x, y, th = float(state[0]), float(state[1]), float(state[2])
        hl, hw = self._half
        c, s = math.cos(th), math.sin(th)
        ey = hl * abs(s) + hw * abs(c)
        eps = 1e-9
        if y - ey <= p.curb_y + eps or y + ey >= p.road_edge_y - eps:
            return False
        ex = hl * abs(c) + hw * abs(s)
        car = None
        for (x0, x1, y0, y1), obstacle, axes_ob in zip(self._obstacle_aabb, self._obstacle_corners,
                                                       self._obstacle_axes, strict=True):
            if x + ex < x0 - eps or x - ex > x1 + eps or y + ey < y0 - eps or y - ey > y1 + eps:
                continue  # bounding boxes apart: the common case, far from the parked cars
            if car is None:
                car = [(x + sl * hl * c - sw * hw * s, y + sl * hl * s + sw * hw * c)
                       for sl, sw in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            if not any(_separated(car, obstacle, axis, eps) for axis in ((c, s), (-s, c), *axes_ob)):
                return False
        return True

    def describe(self) -> dict:
        return {"adapter": type(self).__name__, "n_circles": self.n_circles, "margin": self.margin,
                "x_margin": self.x_margin, "max_heading": self.max_heading}


def _separated(a: list, b: list, axis: tuple[float, float], eps: float) -> bool:
    """Whether the projections of corner lists ``a`` and ``b`` on ``axis`` are apart by more than ``eps``."""
    ux, uy = axis
    pa = [ux * px + uy * py for px, py in a]
    pb = [ux * px + uy * py for px, py in b]
    return max(pa) < min(pb) - eps or max(pb) < min(pa) - eps
