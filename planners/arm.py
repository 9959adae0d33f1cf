"""Planning for the MuJoCo arms: planning hooks of Reacher and Fetch, and execution of plans in MuJoCo.

The planners proper (``planners.trajopt``, ``planners.kinodynamic``) plan over
the kinematic models' ``step``. For the MuJoCo environments a plan counts only
once the *simulator* has executed it: ``SimulatorPlanner`` runs an inner planner
on the kinematic model, executes its plan in the gymnasium env (open loop for
Reacher, whose joints are position-driven; by tracking the planned gripper
positions for Fetch, whose gripper lags its mocap target), and returns the
trajectory MuJoCo produced, only if it enters the task's goal within the horizon
without a violation. The oracle trajectory is that replay.

Adapters and trackers (the Reacher and Fetch specs name them, ``EnvSpec.adapter`` and
``EnvSpec.tracker`` in ``certify.envs``):

- ``ReacherAdapter``: joint-angle workspace, conservative smooth collision
  constraints (each capsule link covered by discs of radius sqrt(r^2 + (s/2)^2)
  around points s apart; a disc clears a stack box iff relu(|dx| - hx)^2 +
  relu(|dy| - hy)^2 >= R^2, the stack heights written in the state's n), the
  floor under the elbow and the fingertip, and the straight joint-space swing as
  warm start;
- ``FetchAdapter``: a box around the start and the goal (no obstacles), the
  fingers and velocities pinned to what the kinematic model can produce, and the
  straight-line displacement as warm start.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from certify.envs.base import EnvModel
from certify.envs.spec import load, spec_of
from certify.tasks import ReachTask
from certify.trajectories import Trajectory
from planners.adapter import PlanningAdapter, goal_box
from planners.base import Planner, PlanResult, SearchOutcome

_PIN = 1e-9  # half-width of a coordinate the dynamics keeps constant


class ReacherAdapter(PlanningAdapter):
    """Planning hooks of ``ReacherModel`` (see the module docstring).

    Args:
        model: the Reacher model.
        spacing: distance between the disc centres along each link [m].
        margin: extra clearance of the optimizer's constraints [m].
    """

    def __init__(self, model: EnvModel, spacing: float = 0.035, margin: float = 0.003):
        super().__init__(model)
        self.spacing = float(spacing)
        self.margin = float(margin)

    def state_bounds(self, start: np.ndarray, task: ReachTask) -> tuple[np.ndarray, np.ndarray]:
        p = self.model.params
        reach = p.link1 + p.link2
        # link 1 cannot point much below the shoulder (the elbow would hit the floor), and the elbow flips
        # through the stretched arm (q2 = 0): q1 in [-0.5, pi + 0.5], q2 in [-pi, pi], widened to hold the start
        q_lo = np.minimum([-0.5, -math.pi], start[2:4])
        q_hi = np.maximum([math.pi + 0.5, math.pi], start[2:4])
        lo = np.array([-reach, 0.0, q_lo[0], q_lo[1], start[4] - _PIN])
        hi = np.array([reach, p.base_height + reach, q_hi[0], q_hi[1], start[4] + _PIN])
        return lo, hi

    def disc_radius(self) -> float:
        return math.hypot(self.model.params.link_radius, self.spacing / 2) + self.margin

    def constraints(self, state: Any) -> list:
        import casadi as ca

        p = self.model.params
        q1, q2, n = state[2], state[3], state[4]
        base = (0.0, p.base_height)
        elbow = (p.link1 * ca.cos(q1), p.base_height + p.link1 * ca.sin(q1))
        tip = (elbow[0] + p.link2 * ca.cos(q1 + q2), elbow[1] + p.link2 * ca.sin(q1 + q2))
        points = []
        for a, b, length in ((base, elbow, p.link1), (elbow, tip, p.link2)):
            k = max(1, int(math.ceil(length / self.spacing)))
            for j in range(k + 1):
                t = j / k
                points.append((a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])))
        r = self.disc_radius()
        hx = p.box_width / 2
        stacks = ((p.source_x, (p.n_boxes - n - 1) * p.box_height), (p.target_x, n * p.box_height))
        out = [elbow[1] - (p.link_radius + self.margin), tip[1] - (p.link_radius + self.margin)]
        for cx, top in stacks:
            hy = top / 2
            for px, py in points:
                ex = ca.fmax(ca.fabs(px - cx) - hx, 0.0)
                ey = ca.fmax(ca.fabs(py - hy) - hy, 0.0)
                out.append(ex**2 + ey**2 - r**2)
        return out

    def warm_start(self, start: np.ndarray, task: ReachTask) -> np.ndarray | None:
        """Straight in joint space to the goal's elbow-up angles (the elbow flipping through the stretched arm).

        At full speed until goal entry or the horizon; q1 takes the short way round.
        """
        m = self.model
        qg = m.goal_joints(task.index)
        s = np.asarray(start, float)
        actions = []
        for _ in range(task.horizon):
            d = qg - s[2:4]
            d[0] = (d[0] + math.pi) % (2 * math.pi) - math.pi
            a = np.clip(d / m.params.max_joint_step, -1.0, 1.0)
            actions.append(a)
            s = m.step(s, a)
            if bool(task.goal.contains(s)):
                break
        return np.asarray(actions, float).reshape(-1, 2)

    def certainly_valid(self, state: np.ndarray) -> bool:
        return False

    def describe(self) -> dict:
        return {"adapter": type(self).__name__, "spacing": self.spacing, "margin": self.margin,
                "disc_radius": self.disc_radius()}


class FetchAdapter(PlanningAdapter):
    """Planning hooks of ``FetchModel``: no obstacles; a box around start and goal."""

    def __init__(self, model: EnvModel, margin: float = 0.1):
        super().__init__(model)
        self.margin = float(margin)

    def state_bounds(self, start: np.ndarray, task: ReachTask) -> tuple[np.ndarray, np.ndarray]:
        start = np.asarray(start, float)
        g_lo, g_hi = goal_box(task).bounds(start, cap=1.0)
        v = self.model.params.max_displacement
        lo = np.concatenate([np.minimum(start[:3], g_lo[:3]) - self.margin, start[3:5] - _PIN,
                             np.minimum(start[5:8], -v) - _PIN])
        hi = np.concatenate([np.maximum(start[:3], g_hi[:3]) + self.margin, start[3:5] + _PIN,
                             np.maximum(start[5:8], v) + _PIN])
        return lo, hi

    def warm_start(self, start: np.ndarray, task: ReachTask) -> np.ndarray | None:
        m = self.model
        goal = np.asarray(task.goal.center[:3], float)
        s = np.asarray(start, float)
        actions = []
        for _ in range(task.horizon):
            a = np.zeros(4)
            a[:3] = np.clip((goal - s[:3]) / m.params.max_displacement, -1.0, 1.0)
            actions.append(a)
            s = m.step(s, a)
            if bool(task.goal.contains(s)):
                break
        return np.asarray(actions, float).reshape(-1, 4)

    def certainly_valid(self, state: np.ndarray) -> bool:
        return True

    def describe(self) -> dict:
        return {"adapter": type(self).__name__, "margin": self.margin}


# --- execution in the simulator ------------------------------------------------------------
Tracker = Callable[[np.ndarray, np.ndarray, int, np.ndarray], np.ndarray]
"""(planned states, planned actions, step k, current simulator state) -> the action to apply at step k."""


def open_loop(states: np.ndarray, actions: np.ndarray, k: int, current: np.ndarray) -> np.ndarray:
    """The planned action (zero after the plan's end)."""
    return actions[k] if k < len(actions) else np.zeros(actions.shape[1])


@dataclass(frozen=True)
class GripperTracker:
    """Drives the gripper towards the next planned position: a = clip(gain (p_ref[k+1] - p) / 0.05)."""

    gain: float = 1.5
    max_displacement: float = 0.05

    def __call__(self, states: np.ndarray, actions: np.ndarray, k: int, current: np.ndarray) -> np.ndarray:
        ref = states[min(k + 1, len(states) - 1), :3]
        a = np.zeros(actions.shape[1])
        a[:3] = np.clip(self.gain * (ref - current[:3]) / self.max_displacement, -1.0, 1.0)
        return a


def open_loop_tracker(model: EnvModel) -> Tracker:
    """The Reacher's tracker: its joints are position-driven, so plans run open loop."""
    return open_loop


def gripper_tracker(model: EnvModel) -> Tracker:
    """Fetch's tracker: its gripper lags the mocap target, so the planned positions are tracked."""
    return GripperTracker(max_displacement=model.params.max_displacement)


def tracker_for(model: EnvModel) -> Tracker:
    """The tracker ``model``'s spec names (``EnvSpec.tracker``), else open loop."""
    spec = spec_of(model)
    return open_loop if spec is None or spec.tracker is None else load(spec.tracker)(model)


@dataclass(frozen=True)
class Execution:
    """What the simulator did with a plan: its trajectory, and whether it solved the task."""

    trajectory: Trajectory
    solved: bool
    violated: bool
    reason: str


def execute(env: gym.Env, model: EnvModel, start: np.ndarray, task: ReachTask, states: np.ndarray,
            actions: np.ndarray, tracker: Tracker) -> Execution:
    """Run a plan in the simulator from ``start`` (tracker in the loop) until its episode ends.

    ``env`` is an unwrapped certify env (its ``state``); it truncates at the task's horizon.
    """
    u = env.unwrapped
    u.reset(seed=0, options={"task_index": task.index, "state": np.asarray(start, float)})
    recorded, taken = [np.array(u.state, float)], []
    solved = bool(task.goal.contains(recorded[0]))
    violated, k = False, 0
    while not solved:
        a = model.clip_action(np.asarray(tracker(states, actions, k, recorded[-1]), float))
        _, _, terminated, truncated, info = u.step(a)
        taken.append(a)
        recorded.append(np.array(u.state, float))
        k += 1
        solved, violated = bool(info.get("is_success", False)), bool(info.get("violation", False))
        if terminated or truncated:
            break
    s = np.asarray(recorded)
    traj = Trajectory(states=s, actions=np.asarray(taken, float).reshape(-1, model.action_dim),
                      task_index=task.index, solved=solved, goal_mask=np.asarray(task.goal.contains(s), bool))
    if solved:
        reason = ""
    elif violated:
        reason = f"the simulator's replay violates the constraints at step {k}"
    else:
        reason = f"the simulator's replay of {k} steps does not reach the goal region"
    return Execution(traj, solved, violated, reason)


class SimulatorPlanner(Planner):
    """Plans on the kinematic model with ``inner`` (a built planner), keeps what MuJoCo's replay solves.

    By name: ``planners.get_planner("casadi", model, simulate=True)`` builds the inner planner and this.

    Args:
        model: a MuJoCo environment's model (``ReacherModel``, ``FetchModel``).
        inner: the planner on the kinematic model.
        tracker: how plans are executed (default: the spec's, ``tracker_for``: open loop for Reacher, gripper
            tracking for Fetch).
        env: the simulator (default ``gymnasium.make(model.env_id)``, family parameters from the model).
    """

    def __init__(self, model: EnvModel, inner: Planner, tracker: Tracker | None = None, env: gym.Env | None = None):
        if not isinstance(inner, Planner):
            raise TypeError(f"inner must be a built Planner (by name: planners.get_planner(name, model, "
                            f"simulate=True)), got {inner!r}")
        self.inner = inner
        super().__init__(model, self.inner.settings)
        self.name = f"{self.inner.name}+mujoco"
        self.tracker = tracker or tracker_for(model)
        self._env = env

    @property
    def env(self) -> gym.Env:
        if self._env is None:
            params = self.model.params
            kwargs = {} if params is None else {k: v for k, v in vars(params).items()}
            self._env = gym.make(self.model.env_id, **kwargs).unwrapped
        return self._env

    def describe(self) -> dict:
        return {"planner": self.name, "inner": self.inner.describe(), "executed_in": self.model.env_id,
                "tracker": getattr(self.tracker, "__name__", type(self.tracker).__name__)}

    def plan(self, start: np.ndarray, task: ReachTask, seed: int = 0) -> PlanResult:
        t0 = time.perf_counter()
        planned = self.inner.plan(start, task, seed=seed)
        if not planned.success:
            return PlanResult(False, None, f"kinematic plan: {planned.reason}", time.perf_counter() - t0,
                              {"inner": planned.info})
        ex = execute(self.env, self.model, start, task, planned.trajectory.states, planned.trajectory.actions,
                     self.tracker)
        info = {"inner": planned.info, "planned_steps": planned.steps, "executed_steps": ex.trajectory.n_transitions,
                "max_deviation": _max_deviation(planned.trajectory.states, ex.trajectory.states,
                                                self.model.position_dims)}
        if not ex.solved:
            return PlanResult(False, None, ex.reason, time.perf_counter() - t0, info)
        return PlanResult(True, ex.trajectory, "", time.perf_counter() - t0, info)

    def _search(self, start: np.ndarray, task: ReachTask, seed: int) -> SearchOutcome:  # pragma: no cover
        raise NotImplementedError("SimulatorPlanner.plan runs the inner planner and the simulator")


def _max_deviation(planned: np.ndarray, executed: np.ndarray, dims: int) -> float:
    """Largest distance between planned and executed positions (the first ``dims`` coordinates), over common steps."""
    k = min(len(planned), len(executed))
    return float(np.max(np.linalg.norm(planned[:k, :dims] - executed[:k, :dims], axis=1))) if k else 0.0
