"""The planner interface: plan one task from one start state, and replay-verify the plan.

A planner searches for an open-loop action sequence over an environment's known
dynamics. Whatever it finds is *never* returned as is: ``Planner.plan`` replays
the actions through ``model.step`` from the start state (``certify.rollout.replay``)
and returns a trajectory only if the replayed states enter the task's goal region
within its horizon without violating a constraint. The states of a returned
trajectory are the replayed ones, so an oracle trajectory is bit-for-bit what the
environment produces for those actions.

Subclasses implement ``_search`` (the planner proper) and may return several
candidate action sequences in order of preference (e.g. one per attempt); the
first candidate that passes verification wins.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from typing import Any, ClassVar

import numpy as np

from certify.envs.base import EnvModel
from certify.errors import InvalidValueError, UnknownSettingError
from certify.rollout import replay
from certify.tasks import ReachTask
from certify.trajectories import Trajectory


@dataclass(frozen=True)
class PlanResult:
    """The outcome of planning one (start, task) pair.

    Attributes:
        success: whether a replay-verified trajectory was found.
        trajectory: the replayed trajectory (None on failure); it enters the goal and violates nothing.
        reason: why planning failed ("" on success).
        time_s: wall-clock planning time, verification included.
        info: planner-specific details (iterations, attempts, settings, solver status).
    """

    success: bool
    trajectory: Trajectory | None
    reason: str
    time_s: float
    info: dict = field(default_factory=dict)

    @property
    def steps(self) -> int:
        """Number of actions of the trajectory (0 on failure)."""
        return 0 if self.trajectory is None else self.trajectory.n_transitions


@dataclass(frozen=True)
class Candidate:
    """An unverified plan: an action sequence (T, m) from the start, with what produced it."""

    actions: np.ndarray
    info: dict = field(default_factory=dict)


@dataclass(frozen=True)
class SearchOutcome:
    """What ``_search`` returns: candidates to verify (best first), or a reason for finding none."""

    candidates: list[Candidate]
    reason: str = ""
    info: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Verification:
    """The replay check of one action sequence."""

    ok: bool
    trajectory: Trajectory | None
    reason: str


def verify_plan(model: EnvModel, start: np.ndarray, actions: np.ndarray, task: ReachTask) -> Verification:
    """Replay ``actions`` from ``start`` and accept them only if the replay solves ``task``.

    The replay is cut at goal entry (shorter plans than planned are fine) and must
    use at most ``task.horizon`` steps; the start itself must not violate the constraints.
    """
    start = np.asarray(start, dtype=np.float64).reshape(model.state_dim)
    if bool(model.violates(start)):
        return Verification(False, None, "the start state violates the task's constraints")
    states, taken, reached, violated_at = replay(model, start, actions, task.index, task=task)
    if violated_at is not None:
        return Verification(False, None, f"replay violates the constraints at step {violated_at}")
    if not reached:
        return Verification(False, None, f"replay of {len(taken)} steps does not reach the goal region")
    steps = len(states) - 1
    if steps > task.horizon:
        return Verification(False, None,
                            f"replay reaches the goal after {steps} steps, beyond the horizon {task.horizon}")
    goal_mask = np.asarray(task.goal.contains(states), dtype=bool)
    traj = Trajectory(states=states, actions=taken.reshape(-1, model.action_dim), task_index=task.index,
                      solved=True, goal_mask=goal_mask)
    return Verification(True, traj, "")


def make_settings(cls: type, settings: dict) -> Any:
    """Build the settings dataclass ``cls``; an unknown name raises TypeError listing the known ones."""
    known = sorted(f.name for f in fields(cls))
    unknown = sorted(set(settings) - set(known))
    if unknown:
        raise UnknownSettingError(f"unknown planner setting(s) {', '.join(unknown)}; known: {', '.join(known)}")
    return cls(**settings)


class Planner(ABC):
    """Plans a task of an environment's family from a start state; returns only replay-verified trajectories.

    Attributes:
        name: the registry name ("casadi", "ompl", ...).
        model: the environment model whose ``step`` and ``violates`` define the problem.
        settings: the planner's settings (a dataclass), recorded in trajectory-set metadata.
    """

    name: ClassVar[str]

    def __init__(self, model: EnvModel, settings: Any):
        self.model = model
        self.settings = settings

    def settings_dict(self) -> dict:
        """The settings as a JSON-ready dict."""
        return asdict(self.settings) if is_dataclass(self.settings) else dict(self.settings or {})

    def describe(self) -> dict:
        """Name, settings and the environment adapter's description, for metadata."""
        out = {"planner": self.name, "settings": self.settings_dict()}
        adapter = getattr(self, "adapter", None)
        if adapter is not None:
            out["adapter"] = adapter.describe()
        return out

    def plan(self, start: np.ndarray, task: ReachTask, seed: int = 0) -> PlanResult:
        """Plan ``task`` from ``start`` (seeded); verify every candidate by replay; never return an unverified one."""
        t0 = time.perf_counter()
        start = np.asarray(start, dtype=np.float64).reshape(self.model.state_dim)
        if not np.isfinite(start).all():
            raise InvalidValueError(f"start state must be finite, got {start.tolist()}")
        if bool(self.model.violates(start)):
            return PlanResult(False, None, "the start state violates the task's constraints",
                              time.perf_counter() - t0, {"seed": int(seed)})
        outcome = self._search(start, task, int(seed))
        rejected: list[str] = []
        for k, cand in enumerate(outcome.candidates):
            check = verify_plan(self.model, start, cand.actions, task)
            if check.ok:
                info = {"seed": int(seed), **outcome.info, **cand.info, "candidate": k, "rejected": rejected}
                return PlanResult(True, check.trajectory, "", time.perf_counter() - t0, info)
            rejected.append(check.reason)
        if outcome.candidates:
            reason = f"no candidate passed replay verification ({'; '.join(rejected)})"
            if outcome.reason:
                reason = f"{outcome.reason}; {reason}"
        else:
            reason = outcome.reason or "the planner found no plan"
        info = {"seed": int(seed), **outcome.info, "rejected": rejected}
        return PlanResult(False, None, reason, time.perf_counter() - t0, info)

    @abstractmethod
    def _search(self, start: np.ndarray, task: ReachTask, seed: int) -> SearchOutcome:
        """Search for action sequences that solve ``task`` from ``start`` (unverified)."""
