"""A batched SB3 ``VecEnv`` over an environment model's numpy dynamics, for training agents.

``TaskFamilyVecEnv`` runs ``n_envs`` copies of the gymnasium environment at once
with one call to the model's vectorized ``step`` per time step (the gymnasium
env steps one state at a time). Each episode draws its task uniformly from
``task_indices`` and its start from that task's initial distribution, both from
one seeded generator; it ends like the gymnasium env's (terminated on goal entry
or violation, truncated at the task's horizon) and resets automatically, with
SB3's ``terminal_observation`` / ``TimeLimit.truncated`` conventions. Rewards are
the model's ``reward`` (what the gymnasium env pays). With ``margin`` > 0 (training only,
models with a ``clearance``: Reacher), a state whose clearance to the obstacles is below
``margin`` counts as a violation: the episode ends with the violation's penalty, so the
agent learns to keep that distance. An ``ObservationTransform``
(see ``certify.agents.observations``), given the elapsed step count and the task
index, is applied to every observation the agent sees.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from certify.agents.observations import ObservationTransform
from certify.envs.base import EnvModel
from certify.errors import InvalidValueError


class TaskFamilyVecEnv(VecEnv):
    """``n_envs`` batched episodes on tasks drawn from ``task_indices`` (see the module docstring)."""

    render_mode = None

    def __init__(self, model: EnvModel, task_indices: Sequence[int], n_envs: int, seed: int = 0,
                 transform: ObservationTransform | None = None, margin: float = 0.0):
        if margin < 0 or (margin > 0 and not hasattr(model, "clearance")):
            raise InvalidValueError(f"a training margin ({margin}) must be >= 0 and needs a model with a clearance; "
                             f"{model.name} has {'one' if hasattr(model, 'clearance') else 'none'}")
        self.margin = float(margin)
        self.model = model
        self.family = model.family()
        self.task_indices = np.asarray(list(task_indices), dtype=np.int64)
        self.tasks = {int(i): self.family.task(int(i)) for i in self.task_indices}
        self.transform = transform
        base = model.observation_space()
        obs_space = transform.space(base) if transform is not None else base
        act_space = spaces.Box(np.asarray(model.action_low, np.float32), np.asarray(model.action_high, np.float32),
                               dtype=np.float32)
        self.rng = np.random.default_rng(seed)
        super().__init__(n_envs, obs_space, act_space)
        d = model.state_dim
        self.states = np.zeros((n_envs, d))
        self.task_of = np.zeros(n_envs, dtype=np.int64)
        self.horizon = np.zeros(n_envs, dtype=np.int64)
        self.t = np.zeros(n_envs, dtype=np.int64)
        self.ep_return = np.zeros(n_envs)
        self._actions = np.zeros((n_envs, model.action_dim))

    # --- episodes -------------------------------------------------------------
    def _observe(self, states: np.ndarray, steps: np.ndarray, tasks: np.ndarray) -> np.ndarray:
        obs = self.model.observe(states)
        return obs if self.transform is None else self.transform(obs, steps, tasks, self.family.relative)

    def _start(self, envs: np.ndarray) -> None:
        """Draw a task and a start state for each env in ``envs``."""
        tasks = self.rng.choice(self.task_indices, size=envs.size)
        for k, i in zip(envs, tasks, strict=True):
            task = self.tasks[int(i)]
            self.task_of[k] = i
            self.horizon[k] = task.horizon
            self.states[k] = task.init.sample(1, self.rng)[0]
        self.t[envs] = 0
        self.ep_return[envs] = 0.0

    def _in_goal(self, states: np.ndarray) -> np.ndarray:
        out = np.zeros(len(states), dtype=bool)
        for i in np.unique(self.task_of):
            sel = self.task_of == i
            out[sel] = self.tasks[int(i)].goal.contains(states[sel])
        return out

    def reset(self) -> np.ndarray:
        if self._seeds[0] is not None:
            self.rng = np.random.default_rng(self._seeds[0])
        self._reset_seeds()
        self._start(np.arange(self.num_envs))
        return self._observe(self.states, self.t, self.task_of)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1)

    def step_wait(self):
        a = self.model.clip_action(self._actions)
        s0 = self.states
        s1 = self.model.step(s0, a)
        violated = self.model.violates(s1)
        if self.margin > 0:
            violated = violated | (self.model.clearance(s1) < self.margin)
        success = self._in_goal(s1) & ~violated
        reward = self.model.reward(s0, s1, success, violated)
        self.states = s1
        self.t += 1
        self.ep_return += reward
        terminated = success | violated
        truncated = ~terminated & (self.t >= self.horizon)
        done = terminated | truncated
        obs = self._observe(s1, self.t, self.task_of)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        ended = np.flatnonzero(done)
        for k in ended:
            infos[k] = {
                "terminal_observation": obs[k].copy(),
                "TimeLimit.truncated": bool(truncated[k]),
                "is_success": bool(success[k]),
                "episode": {"r": float(self.ep_return[k]), "l": int(self.t[k]), "t": 0.0},
            }
        if ended.size:
            self._start(ended)
            obs[ended] = self._observe(self.states[ended], self.t[ended], self.task_of[ended])
        return obs, reward.astype(np.float32), done, infos

    # --- VecEnv plumbing (there are no sub-environments) ------------------------
    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"{type(self).__name__} has no per-environment attribute {attr_name!r}")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise AttributeError(f"{type(self).__name__} has no per-environment method {method_name!r}")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
