"""Planners as agents: ``oracle:casadi``, ``oracle:ompl``.

An oracle agent plans every (task, episode) pair from its start state with a
planner of the ``planners`` package (imported only when an oracle is asked for)
over the environment's known dynamics. Its trajectory is the planner's replayed
trajectory (``PlanResult.trajectory``, verified by replay through ``model.step``);
where the planner finds no plan, the agent's trajectory is the start state alone
(one state, no transition, not solved), so that every pair has a trajectory.
Each pair is planned with the planners' per-episode seed (``episode_seed``), as
``planners.registry.plan_tasks`` does: the same starts give the same trajectories.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from certify.agents.base import Agent, Progress
from certify.envs.base import EnvModel
from certify.trajectories import Trajectory, TrajectorySet


@dataclass
class OracleAgent(Agent):
    """A planner used as an agent (see the module docstring)."""

    name: str
    planner: str
    settings: dict = field(default_factory=dict)
    spec: str = ""

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "spec": self.spec or f"oracle:{self.planner}", "kind": "oracle",
                "algorithm": self.planner, "settings": dict(self.settings), "sha256": None, "deterministic": True,
                "vecnormalize": None}

    def make_planner(self, model: EnvModel):
        from planners.registry import get_planner

        return get_planner(self.planner, model, **self.settings)

    def rollout(self, model: EnvModel, task_indices: Sequence[int], episodes: int = 1, seed: int = 0,
                starts: np.ndarray | None = None, progress: Progress | None = None) -> TrajectorySet:
        from certify.rollout import episode_layout

        family = model.family()
        task_indices = [int(i) for i in task_indices]
        tasks, task_of, starts = episode_layout(model, family, task_indices, episodes, seed, starts)
        planner = self.make_planner(model)
        seed_of = _episode_seed()
        trajectories, reasons = [], []
        for k, (start, i) in enumerate(zip(starts, task_of, strict=True)):
            task = tasks[int(i)]
            result = planner.plan(start, task, seed=seed_of(seed, int(i), k % episodes))
            if result.success and result.trajectory is not None:
                trajectories.append(result.trajectory)
                reasons.append("")
            else:
                trajectories.append(Trajectory(states=start[None], actions=np.zeros((0, model.action_dim)),
                                               task_index=int(i), solved=False,
                                               goal_mask=np.asarray(task.goal.contains(start[None]), bool)))
                reasons.append(result.reason)
            if progress is not None:
                progress(len(trajectories))
        meta = {"producer": "certify.agents.oracle", "seed": int(seed), "episodes": int(episodes),
                "tasks": task_indices, "agent": self.describe(), "plan_failures": reasons, **model.describe()}
        return TrajectorySet.from_trajectories(trajectories, meta, model.state_dim, model.action_dim)


def _episode_seed():
    """The planners' per-episode seed rule (``planners.registry.episode_seed``), so that an oracle agent's
    trajectories are those ``certify plan`` writes for the same starts; the run seed where it is absent."""
    import planners.registry as registry

    return getattr(registry, "episode_seed", lambda seed, task_index, episode: seed)
