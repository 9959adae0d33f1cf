"""OMPL geometric planning in the Reacher's joint space, time-parameterized into joint-increment actions.

The Reacher's model state (x, y, q1, q2, n) is redundant (x, y are the forward
kinematics of q) and its goal constrains only (x, y): a kinodynamic planner that
samples the full state wastes its samples on inconsistent states. This planner
searches where the problem lives, the joint square (q1, q2), with OMPL's
``RRTConnect``:

- valid configurations keep every link at least ``clearance`` metres from the
  floor and the stacks (``ReacherModel.clearance``, exact for the capsules), and
  lie in the adapter's joint bounds (checked by the validity checker itself:
  OMPL does not bounds-check interpolated states);
- the goal is a set of configurations: the inverse kinematics, elbow up and
  elbow down, of ``goal_samples`` points of the task's goal box shrunk by
  ``goal_shrink`` (the first one its centre), the valid ones kept;
- the path is simplified, then cut into steps of at most ``max_joint_step`` per
  joint (the action a = dq / max_joint_step is then within [-1, 1]).

The action sequence is verified like every plan: replayed through ``model.step``
with the exact collision test (``Planner.plan``); ``planners.arm.SimulatorPlanner``
then replays it in MuJoCo. OMPL checks motions at a finite resolution, so the
clearance margin covers what discrete checking misses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from certify.envs.base import EnvModel
from certify.errors import InvalidValueError, UnsupportedError
from certify.tasks import ReachTask
from planners.adapter import PlanningAdapter, adapter_for, goal_box
from planners.base import Candidate, Planner, SearchOutcome, make_settings


@dataclass(frozen=True)
class JointSpaceSettings:
    """Settings of the joint-space planner.

    Attributes:
        time_limit: seconds RRTConnect may search.
        clearance: the least link clearance of planned configurations [m].
        resolution: OMPL's motion-checking resolution (fraction of the joint square's extent).
        goal_samples: goal points whose inverse kinematics make the goal set.
        goal_shrink: goal points are drawn from the goal box with half-widths scaled by this.
        simplify_time: seconds spent simplifying the path.
    """

    time_limit: float = 5.0
    clearance: float = 0.004
    resolution: float = 0.002
    goal_samples: int = 16
    goal_shrink: float = 0.7
    simplify_time: float = 0.2

    def __post_init__(self) -> None:
        if self.time_limit <= 0 or self.simplify_time < 0:
            raise InvalidValueError("time_limit must be positive and simplify_time non-negative")
        if self.clearance < 0 or not 0 < self.resolution < 1:
            raise InvalidValueError("clearance must be >= 0 and resolution in (0, 1)")
        if self.goal_samples < 1 or not 0 < self.goal_shrink <= 1:
            raise InvalidValueError("goal_samples must be >= 1 and goal_shrink in (0, 1]")


def time_parameterize(waypoints: np.ndarray, max_step: float) -> np.ndarray:
    """Joint-increment actions (T, 2) following a joint path (K, 2), each step at most ``max_step`` per joint."""
    actions = []
    for a, b in zip(waypoints[:-1], waypoints[1:], strict=True):
        delta = b - a
        k = max(1, int(math.ceil(np.max(np.abs(delta)) / max_step - 1e-12)))
        actions.extend([delta / k / max_step] * k)
    return np.clip(np.asarray(actions, float).reshape(-1, 2), -1.0, 1.0)


class JointSpacePlanner(Planner):
    """RRTConnect over the Reacher's joint angles (see the module docstring)."""

    name = "ompl-joint"

    def __init__(self, model: EnvModel, adapter: PlanningAdapter | None = None, **settings):
        super().__init__(model, make_settings(JointSpaceSettings, settings))
        if not model.joint_space:
            raise UnsupportedError(f"the joint-space planner plans an arm in joint space (EnvModel.joint_space, e.g. "
                                   f"the Reacher), not {model.name!r}")
        self.adapter = adapter or adapter_for(model)

    def _valid_q(self, q: np.ndarray, n: float) -> np.ndarray:
        states = self.model.from_joints(q[..., 0], q[..., 1], n)
        return self.model.clearance(states) >= self.settings.clearance

    def goal_configurations(self, start: np.ndarray, task: ReachTask, rng: np.random.Generator) -> np.ndarray:
        """Valid joint configurations whose fingertip lies in the shrunk goal box (both elbow branches)."""
        st = self.settings
        lo, hi = goal_box(task).bounds(start, shrink=st.goal_shrink)
        pts = rng.uniform(lo[:2], hi[:2], size=(st.goal_samples, 2))
        pts[0] = 0.5 * (lo[:2] + hi[:2])
        q = np.concatenate([self.model.inverse_kinematics(pts, elbow) for elbow in (-1, 1)])
        q_lo, q_hi = (b[2:4] for b in self.adapter.state_bounds(start, task))
        inside = np.all((q >= q_lo) & (q <= q_hi), axis=1)
        q = q[inside]
        return q[self._valid_q(q, start[4])]

    def _search(self, start: np.ndarray, task: ReachTask, seed: int) -> SearchOutcome:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou

        from planners.kinodynamic import ompl_seed

        st = self.settings
        ou.setLogLevel(ou.LOG_NONE)
        ou.RNG.setSeed(ompl_seed(seed))
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 11])
        n = float(start[4])
        lo, hi = (b[2:4] for b in self.adapter.state_bounds(start, task))
        q0 = np.asarray(start[2:4], float)
        if not self._valid_q(q0, n):
            return SearchOutcome([], f"the start configuration has less than {st.clearance} m clearance")
        goals = self.goal_configurations(start, task, rng)
        if len(goals) == 0:
            return SearchOutcome([], "no valid joint configuration reaches the goal region")
        space = ob.RealVectorStateSpace(2)
        bounds = ob.RealVectorBounds(2)
        for k in range(2):
            bounds.setLow(k, float(lo[k]))
            bounds.setHigh(k, float(hi[k]))
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)
        checks = {"validity_checks": 0}
        params, clearance, model = self.model.params, st.clearance, self.model

        def valid(state) -> bool:
            checks["validity_checks"] += 1
            if not space.satisfiesBounds(state):
                return False
            return model.clearance_of(state[0], state[1], n) >= clearance

        ss.setStateValidityChecker(valid)
        ss.getSpaceInformation().setStateValidityCheckingResolution(st.resolution)
        s0 = space.allocState()
        s0[0], s0[1] = float(q0[0]), float(q0[1])
        ss.setStartState(s0)
        goal = ob.GoalStates(ss.getSpaceInformation())
        for q in goals:
            g = space.allocState()
            g[0], g[1] = float(q[0]), float(q[1])
            goal.addState(g)
        ss.setGoal(goal)
        ss.setPlanner(og.RRTConnect(ss.getSpaceInformation()))
        status = ss.solve(float(st.time_limit))
        info = {"status": str(status), "goal_configurations": int(len(goals)), **checks}
        if not ss.haveExactSolutionPath():
            return SearchOutcome([], f"RRTConnect found no path within {st.time_limit:g} s ({status})", info)
        if st.simplify_time > 0:
            ss.simplifySolution(float(st.simplify_time))
        path = ss.getSolutionPath()
        waypoints = np.array([[path.getState(k)[0], path.getState(k)[1]] for k in range(path.getStateCount())])
        actions = time_parameterize(waypoints, params.max_joint_step)
        info.update({"waypoints": int(len(waypoints)), "validity_checks": checks["validity_checks"]})
        return SearchOutcome([Candidate(actions, {"steps_planned": len(actions)})], "", info)
