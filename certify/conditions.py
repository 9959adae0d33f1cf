"""Definition 3.2 in one place: levels, margins, the condition-3 pairing and the margin formulas.

Every user of the definition calls this module: certificate training
(``certify.certificates.training``, torch), the empirical checker
(``verifiers.empirical``, numpy), the box conditions of region verification
(``verifiers.box_conditions``, bounds of C) and the convex LP
(``verifiers.convex``, cvxpy expressions). The formulas are pure functions that
use only ``+``, ``-``, ``*``, ``/`` and comparisons, so one definition serves
every array library (numpy and torch arrays, cvxpy expressions, lower/upper
bounds); nothing here imports torch, planners or verifiers.

- Levels x_i = 1 / (1 + i), positive and strictly decreasing, exact enough in
  float64 for thousands of tasks; gap x_i - x_{i+1} = 1 / ((1 + i)(2 + i)).
- The margin rule (``MarginRule``): epsV_i = f / N_i from the task's horizon N_i
  (RESEARCH.md section 2; f = 0.25 today, a parameter), eps_i = (x_i - x_{i+1})
  epsV_i. For the structured certificate C = x_{i+1} + (x_i - x_{i+1}) V
  (``structured_value``) condition 2 "C drops by more than eps_i" is "V drops by
  more than epsV_i". The ``paper`` parameterization uses the same eps_i.
- Condition 2 (``decrease_margin``): C(s_j, i) - C(s_{j+1}, i) - eps_i, for the
  transitions whose two states lie outside G_i (``decrease_transitions``).
- Condition 3 (``boundary_margin``): C(last state of a task-i trajectory, i) -
  C(first state of a task-(i+1) trajectory, i+1), no eps; the trajectories are
  paired by episode (``boundary_pairs``): the episode number the set records
  (``meta["episode_of"]``, written by ``planners.registry.plan_tasks``) where it
  has a valid one, else the trajectory's rank among those of its task.
- A margin <= 0 is a violation (``violated``; NaN counts as a violation).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from certify.errors import InvalidValueError
from certify.trajectories import TrajectorySet


# --- levels --------------------------------------------------------------------------------------------------
def level(i: Any) -> Any:
    """x_i = 1 / (1 + i) for a float array (numpy, torch) or a Python number."""
    return 1.0 / (1.0 + i)


def level_gap(i: Any) -> Any:
    """x_i - x_{i+1} = 1 / ((1 + i)(2 + i)), written so that it is exact where x_i - x_{i+1} would round."""
    return 1.0 / ((1.0 + i) * (2.0 + i))


def structured_value(progress: Any, i: Any) -> Any:
    """C(s, i) = x_{i+1} + (x_i - x_{i+1}) V(s, i) from the progress V in (0, 1) and the (float) task index.

    Then x_{i+1} < C < x_i: conditions 1 and 3 hold by construction. (The reach-avoid form will set C = x_i
    on unsafe states here: pass the unsafe mask to this function then.)
    """
    return 1.0 / (2.0 + i) + level_gap(i) * progress


def structured_range(task_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x_{i+1}, x_i): the exclusive bounds of a structured certificate's C, per task index (float64)."""
    i = np.asarray(task_index, dtype=np.float64)
    return level(i + 1.0), level(i)


# --- the margin rule -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MarginRule:
    """x_i = 1/(1+i), epsV_i = fraction / N_i, eps_i = (x_i - x_{i+1}) * epsV_i."""

    fraction: float = 0.25

    def __post_init__(self) -> None:
        if not 0.0 < self.fraction < 1.0:
            raise InvalidValueError(f"margin fraction must lie in (0, 1), got {self.fraction}")

    @staticmethod
    def level(i) -> np.ndarray | float:
        """x_i (vectorized over i, float64)."""
        return level(np.asarray(i, dtype=np.float64))

    @staticmethod
    def level_gap(i) -> np.ndarray | float:
        """x_i - x_{i+1} (vectorized over i, float64)."""
        return level_gap(np.asarray(i, dtype=np.float64))

    def eps_progress(self, horizon) -> np.ndarray | float:
        """epsV_i = fraction / N_i."""
        horizon = np.asarray(horizon, dtype=np.float64)
        if np.any(horizon <= 0):
            raise InvalidValueError("task horizons must be positive to derive a margin")
        return self.fraction / horizon

    def eps(self, i, horizon) -> np.ndarray | float:
        """eps_i = (x_i - x_{i+1}) * epsV_i."""
        return self.level_gap(i) * self.eps_progress(horizon)

    def to_dict(self) -> dict:
        return {"rule": "levels 1/(1+i), epsV_i = fraction / N_i, eps_i = (x_i - x_{i+1}) epsV_i", **asdict(self)}

    @classmethod
    def from_dict(cls, d: dict) -> MarginRule:
        return cls(fraction=float(d.get("fraction", 0.25)))


def eps_of_tasks(eps: Any, task_index: np.ndarray) -> np.ndarray:
    """eps_i for an array of task indices, calling ``eps(i)`` once per distinct task."""
    task_index = np.asarray(task_index, dtype=np.int64)
    uniq, inv = np.unique(task_index, return_inverse=True)
    return np.array([float(eps(int(i))) for i in uniq], dtype=np.float64)[inv.reshape(task_index.shape)]


# --- the margins ------------------------------------------------------------------------------------------------
def decrease_margin(c_now: Any, c_next: Any, eps: Any) -> Any:
    """Condition 2: C(s_j, i) - C(s_{j+1}, i) - eps_i (with lower bounds of C(s_j) and upper bounds of C(s_{j+1})
    it is a lower bound of the margin)."""
    return c_now - c_next - eps


def boundary_margin(c_last: Any, c_first: Any) -> Any:
    """Condition 3: C(last state of task i, i) - C(first state of task i+1, i+1) (the definition's strict
    decrease, no eps)."""
    return c_last - c_first


def violated(margin: Any) -> Any:
    """margin <= 0 (or NaN) is a violation (numpy or torch)."""
    return ~(margin > 0)


# --- which transitions and pairs are checked ----------------------------------------------------------------
def decrease_transitions(ts: TrajectorySet) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(state, trajectory, checked) for every transition of ``ts``: the flat index of s_j (s_{j+1} is the next),
    its trajectory, and whether condition 2 constrains it (both states outside G_i)."""
    state, traj = ts.transition_index()
    checked = ~ts.goal_mask[state] & ~ts.goal_mask[state + 1]
    return state, traj, checked


def recorded_episodes(ts: TrajectorySet) -> np.ndarray | None:
    """``meta["episode_of"]`` as int64 if it numbers every trajectory once per task (non-negative, unique per
    task), else None (a set that was filtered or joined after planning no longer matches its record)."""
    rec = (ts.meta or {}).get("episode_of")
    if not isinstance(rec, list) or len(rec) != len(ts):
        return None
    if not all(isinstance(e, int | np.integer) and not isinstance(e, bool) and e >= 0 for e in rec):
        return None
    episode = np.asarray(rec, dtype=np.int64).reshape(-1)
    if len(ts) and np.unique(np.stack([ts.task_index, episode]), axis=1).shape[1] != len(ts):
        return None
    return episode


def episode_ranks(task_index: np.ndarray) -> np.ndarray:
    """Each trajectory's rank among those of its task, in set order."""
    task_index = np.asarray(task_index, dtype=np.int64)
    episode = np.zeros(task_index.size, dtype=np.int64)
    for i in np.unique(task_index):
        ks = np.flatnonzero(task_index == i)
        episode[ks] = np.arange(ks.size)
    return episode


def episode_numbers(ts: TrajectorySet) -> np.ndarray:
    """The episode number of every trajectory: the recorded one (``recorded_episodes``), else its rank."""
    rec = recorded_episodes(ts)
    return rec if rec is not None else episode_ranks(ts.task_index)


def pair_by_episode(task_index: np.ndarray, episode: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(from, to) trajectory indices: every task-(i+1) trajectory ``to`` with the task-i trajectory ``from`` of
    the same episode, where there is one (at most one per (task, episode))."""
    task_index = np.asarray(task_index, dtype=np.int64)
    episode = np.asarray(episode, dtype=np.int64)
    if task_index.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    width = int(episode.max()) + 1
    key = task_index * width + episode
    order = np.argsort(key, kind="stable")
    want = (task_index - 1) * width + episode
    pos = np.minimum(np.searchsorted(key[order], want), len(order) - 1)
    found = (task_index >= 1) & (key[order][pos] == want)
    return order[pos[found]], np.flatnonzero(found)


@dataclass(frozen=True)
class BoundaryPairs:
    """The condition-3 checks of a trajectory set: trajectory pairs and their flat state indices."""

    from_traj: np.ndarray
    """task-i trajectory of each pair."""
    to_traj: np.ndarray
    """task-(i+1) trajectory of each pair (the check belongs to it and to task i+1)."""
    last_state: np.ndarray
    """flat index of the last state of ``from_traj``."""
    first_state: np.ndarray
    """flat index of the first state of ``to_traj``."""


def boundary_pairs(ts: TrajectorySet, episode: np.ndarray | None = None) -> BoundaryPairs:
    """Condition-3 pairs of ``ts`` by episode (``episode_numbers`` unless given)."""
    episode = episode_numbers(ts) if episode is None else episode
    src, dst = pair_by_episode(ts.task_index, episode)
    so = ts.state_offsets
    return BoundaryPairs(src, dst, so[src + 1] - 1, so[dst])
