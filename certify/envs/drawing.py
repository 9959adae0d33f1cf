"""Headless pictures of environments (matplotlib's Agg canvas, no display needed)."""

from __future__ import annotations

import numpy as np


def draw_parking(model, states: np.ndarray, task=None, size: tuple[int, int] = (640, 320)) -> np.ndarray:
    """An RGB image (H, W, 3) uint8 of the road, parked cars, goal and the car at ``states`` (a path of states)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon
    from matplotlib.patches import Rectangle as MplRect

    p = model.params
    states = np.atleast_2d(np.asarray(states, float))
    fig = Figure(figsize=(size[0] / 80, size[1] / 80), dpi=80)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes([0, 0, 1, 1])
    x_lo = min(states[:, 0].min(), p.start[0] - (task.index if task else 0) * p.shift) - 6
    x_hi = p.gap / 2 + p.car_length + 4
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(p.curb_y - 1, p.road_edge_y + 1)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.add_patch(MplRect((x_lo, p.curb_y), x_hi - x_lo, p.road_edge_y - p.curb_y, color="0.85"))
    gx, gy = p.goal[0], p.goal[1]
    tx, ty = p.goal_tolerance[0], p.goal_tolerance[1]
    ax.add_patch(MplRect((gx - tx, gy - ty), 2 * tx, 2 * ty, color="tab:green", alpha=0.4))
    for ob in model.obstacles():
        ax.add_patch(Polygon(ob.corners(), color="0.3"))
    if len(states) > 1:
        ax.plot(states[:, 0], states[:, 1], color="tab:blue", lw=1)
    ax.add_patch(Polygon(model.car_corners(states[-1]), color="tab:red"))
    canvas.draw()
    img = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    return img
