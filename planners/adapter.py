"""Per-environment planning hooks, and their registry.

The planners' cores (``planners.trajopt``, ``planners.kinodynamic``) know nothing
about cars or arms: they take the dynamics from ``model.step`` and the exact
constraints from ``model.violates``. What else a planner needs about one
environment lives in a ``PlanningAdapter``:

- ``state_bounds``: a finite box around the task (sampling domain of OMPL, variable
  bounds of the optimizer; speed limits belong here);
- ``constraints``: smooth, *conservative* inequality constraints g(x) >= 0 over a
  casadi state (collision avoidance for the optimizer; exactness is restored by
  replay verification with ``model.violates``);
- ``warm_start``: an initial action sequence (e.g. a scripted controller's);
- ``certainly_valid``: a cheap sound pre-test that lets the sampling planner skip
  the exact (slower) ``model.violates`` call far from obstacles.

An environment names its adapter in its spec (``EnvSpec.adapter``, a
``"module:attr"`` string, ``certify.envs.spec``); environments without one
get ``PlanningAdapter`` itself (no extra constraints, bounds from the task's goal
and start distribution), which is enough for obstacle-free problems.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from certify.envs.base import EnvModel
from certify.envs.spec import load, spec_of
from certify.errors import UnsupportedError
from certify.tasks import BoxRegion, ReachTask


class PlanningAdapter:
    """Environment-specific knowledge a planner may use (defaults: none beyond the model)."""

    margin_default: float = 5.0

    def __init__(self, model: EnvModel):
        self.model = model

    # --- domain -----------------------------------------------------------------------
    def state_bounds(self, start: np.ndarray, task: ReachTask) -> tuple[np.ndarray, np.ndarray]:
        """A finite box (low, high) that contains every state a solution needs to visit."""
        g_lo, g_hi = goal_box(task).bounds(start, cap=1e3)
        start = np.asarray(start, float)
        return np.minimum(start, g_lo) - self.margin_default, np.maximum(start, g_hi) + self.margin_default

    # --- optimizer hooks ------------------------------------------------------------------
    def constraints(self, state: Any) -> list:
        """Smooth conservative constraints on one casadi state column: each expression must be >= 0."""
        return []

    def warm_start(self, start: np.ndarray, task: ReachTask) -> np.ndarray | None:
        """An initial guess of the action sequence (T, m), or None."""
        return None

    # --- sampling-planner hooks -------------------------------------------------------------
    def certainly_valid(self, state: np.ndarray) -> bool:
        """True only if ``state`` surely satisfies the constraints (False: ask ``model.violates``)."""
        return False

    def describe(self) -> dict:
        return {"adapter": type(self).__name__}


@dataclass(frozen=True)
class GoalBox:
    """A box goal as arrays: |s - center| <= half_width per coordinate (``angular`` ones modulo 2 pi)."""

    center: np.ndarray
    half_width: np.ndarray
    angular: tuple[int, ...] = ()

    def near(self, state: np.ndarray) -> np.ndarray:
        """The centre, with each angular coordinate moved by whole turns to lie within pi of ``state``'s."""
        c = self.center.copy()
        for k in self.angular:
            c[k] += 2 * np.pi * np.round((float(state[k]) - c[k]) / (2 * np.pi))
        return c

    def bounds(self, state: np.ndarray, shrink: float = 1.0, cap: float = 1e6) -> tuple[np.ndarray, np.ndarray]:
        """The box (low, high) near ``state``, half-widths scaled by ``shrink`` and capped (free coordinates)."""
        c = self.near(state)
        h = np.minimum(self.half_width * shrink, cap)
        return c - h, c + h


def goal_box(task: ReachTask) -> GoalBox:
    """The task's goal region as a ``GoalBox``; the planners here need box goals."""
    goal = task.goal
    if not isinstance(goal, BoxRegion):
        raise UnsupportedError(f"the planners need a BoxRegion goal; task {task.index} has {type(goal).__name__}")
    return GoalBox(np.asarray(goal.center, float).copy(), np.asarray(goal.half_width, float).copy(),
                   tuple(goal.angular))


def adapter_for(model: EnvModel) -> PlanningAdapter:
    """The adapter ``model``'s spec names (``EnvSpec.adapter``), else the generic ``PlanningAdapter``."""
    spec = spec_of(model)
    if spec is None or spec.adapter is None:
        return PlanningAdapter(model)
    spec.check_extras()
    return load(spec.adapter)(model)
