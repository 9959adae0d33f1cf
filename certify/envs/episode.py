"""What the gymnasium environments of a task family share: the current task, the info dict, the step outcome."""

from __future__ import annotations

import numpy as np


class TaskEpisode:
    """Mixin for a ``gym.Env`` over one task of a family at a time.

    The env sets ``self.model`` (an ``EnvModel``), ``self._family`` (its ``TaskFamily``),
    ``self.state`` (the current state) and ``self.t`` (steps taken in the episode).
    """

    def _set_task(self, i: int) -> None:
        """Switch to task ``i`` of the family (its goal, start distribution and horizon)."""
        self.task = self._family.task(int(i))
        self.task_index = self.task.index

    def _info(self, success: bool, violated: bool, **extra) -> dict:
        """The step's ``info``: success, constraint violation, task, step count, distance to the goal."""
        return {"is_success": success, "violation": violated, "task_index": self.task_index, "t": self.t,
                "distance": float(self.task.goal.distance(self.state)), **extra}

    def _outcome(self, previous: np.ndarray, violated: bool):
        """The gymnasium step tuple after moving from ``previous`` to ``self.state``.

        ``terminated`` on entering the goal without a violation, or on a violation;
        ``truncated`` at the task's horizon otherwise; the model's shaped reward.
        """
        success = bool(self.task.goal.contains(self.state)) and not violated
        reward = float(self.model.reward(previous, self.state, success, violated))
        truncated = (not (success or violated)) and self.t >= self.task.horizon
        return self.model.observe(self.state), reward, success or violated, truncated, self._info(success, violated)
