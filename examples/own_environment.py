"""Your own environment: a 2-D point mass whose goal moves one step further per task, in one module and one spec.

The environment is written once: ``PointModel.step(state, action, xp)`` over an
array namespace (numpy for rollouts, casadi for the trajectory optimizer), a task
family, the unsafe set (``violates``: leaving the corridor |y| <= 1) and the
agent's observation. ``register(EnvSpec(...))`` at the bottom is all the rest of
certify needs: ``make_model("point")``, ``gymnasium.make("certify-example/Point-v0")``,
the planners (no adapter: the generic one suffices without obstacles) and the
scripted baselines ("east", and "random" as for every environment) then know it.

State (x, y) [m], action (ax, ay) in [-1, 1]^2, step p' = p + 0.1 a. Task i: start
uniform in a 0.1 m box around the origin, goal the 0.2 m box around (1 + 0.5 i, 0),
horizon 20 + 5 i steps; tasks 0..2 train, 3..5 test.

    python examples/own_environment.py      # plans tasks 0-5 with CasADi, rolls out "east"
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from certify.arrays import NUMPY, ArrayNamespace
from certify.envs import EnvSpec, register
from certify.envs.base import EnvModel, FamilyParams
from certify.envs.episode import TaskEpisode
from certify.tasks import BoxRegion, TaskFamily, UniformBox


@dataclass(frozen=True)
class PointParams(FamilyParams):
    """Constants of the point-mass family (metres, steps)."""

    label: ClassVar[str] = "point mass"

    step_size: float = 0.1
    goal_x: float = 1.0
    shift: float = 0.5
    """C: how far each task moves the goal along x [m]."""
    goal_tolerance: float = 0.1
    corridor: float = 1.0
    horizon_base: int = 20
    horizon_per_task: int = 5
    n_train: int = 3
    n_tasks: int = 6


class PointModel(EnvModel):
    """A point mass in a corridor; see the module docstring."""

    name = "point"
    env_id = "certify-example/Point-v0"
    state_dim = 2
    action_dim = 2

    def __init__(self, params: PointParams | None = None, **kwargs: Any):
        self.params = params if params is not None else PointParams.from_kwargs(**kwargs)
        self.dt = 1.0
        self.action_low, self.action_high = -np.ones(2), np.ones(2)

    def step(self, state, action, xp: ArrayNamespace = NUMPY):
        x, y = xp.unstack(state)
        ax, ay = xp.unstack(action)
        h = self.params.step_size
        return xp.stack([x + h * xp.clip(ax, -1.0, 1.0), y + h * xp.clip(ay, -1.0, 1.0)])

    def violates(self, states: np.ndarray) -> np.ndarray:
        return np.abs(np.asarray(states, float)[..., 1]) > self.params.corridor

    def observe(self, states: np.ndarray) -> np.ndarray:
        return np.asarray(states, np.float32)

    def reward(self, state, next_state, success, violated) -> np.ndarray:
        """The gymnasium env's reward: +1 on goal entry, -1 on leaving the corridor."""
        return 1.0 * np.asarray(success) - 1.0 * np.asarray(violated)

    def family(self) -> TaskFamily:
        p = self.params
        tol = p.goal_tolerance
        return TaskFamily(
            name="point",
            goal=BoxRegion(center=(p.goal_x, 0.0), half_width=(tol, tol)),
            init=UniformBox(center=(0.0, 0.0), half_width=(0.05, 0.05)),
            update_goal=lambda g: g.shifted((p.shift, 0.0)),  # G_{i+1} = G_i + (C, 0)
            update_init=lambda eta: eta,  # eta_{i+1} = eta_i
            horizon=p.horizon,
            n_train=p.n_train,
            n_tasks=p.n_tasks,
            params=asdict(p),
        )


class PointEnv(TaskEpisode, gym.Env):
    """Gymnasium env ``certify-example/Point-v0``: task ``task_index``, steps through ``PointModel.step``."""

    def __init__(self, task_index: int = 0, **params: Any):
        self.model = PointModel(PointParams.from_kwargs(**params))
        self._family = self.model.family()
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._set_task(task_index)
        self.state, self.t = np.zeros(2), 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        if "task_index" in options:
            self._set_task(options["task_index"])
        given = options.get("state")
        start = given if given is not None else self.task.init.sample(1, self.np_random)[0]
        self.state = np.array(start, float)
        self.t = 0
        return self.model.observe(self.state), self._info(False, False)

    def step(self, action):
        s0 = self.state
        self.state = self.model.step(s0, self.model.clip_action(np.asarray(action, float).reshape(2)))
        self.t += 1
        return self._outcome(s0, bool(self.model.violates(self.state)))


@dataclass(frozen=True)
class EastPolicy:
    """The scripted baseline: full speed along +x, steering back to the corridor's centre line."""

    gain: float = 5.0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, float)
        return np.stack([np.ones(len(obs)), np.clip(-self.gain * obs[:, 1], -1.0, 1.0)], axis=1)


def east(model: PointModel, seed: int = 0) -> EastPolicy:
    return EastPolicy()


SPEC = register(EnvSpec(
    name="point", id=PointModel.env_id, label="Point mass",
    model=PointModel, entry_point=PointEnv,
    scripted={"east": east},
))


if __name__ == "__main__":
    import certify
    from certify.policies import scripted_policy
    from certify.rollout import rollout
    from planners import get_planner, plan_tasks

    model = certify.make_model("point")
    tasks = list(range(model.family().n_tasks))
    oracle, _ = plan_tasks(get_planner("casadi", model), model, tasks, episodes=1, seed=0)
    runs = rollout(model, scripted_policy("east", model), tasks, episodes=2, seed=0)
    print(f"casadi solved {len(oracle)} of {len(tasks)} tasks; 'east' solved {int(runs.solved.sum())} of {len(runs)}")
