"""Train the demo agents: SB3 PPO on the Car-Parking training tasks (read top to bottom).

Two variants, both PPO with the same network (ReLU 256x256, see ``PPOConfig``) and
budget; they differ only in what the network observes (``VARIANTS``):

- ``clip-x``: x is clipped to the range the training starts cover, so a far test
  start looks like the farthest training start until the car has driven into the
  training range: the agent generalizes to the shifted test starts *by construction*
  (if it has learnt the training tasks).
- ``time``: the raw observation plus the elapsed time t / 100, a common practice;
  at test tasks the manoeuvre happens later than any training episode saw, so the
  time feature leaves the training range (RESEARCH.md section 3 measured it failing
  on tasks >= 12 on the obstacle-free prototype).

Both scale observations to order one, (x / 5, y / 2, theta, v / 2). The transform
is stored in the zip (``certify.json``, see ``certify.agents.observations``) so that
``certify rollout --agent NAME.zip`` applies it with no extra flags. Episodes run
batched (``certify.agents.vec_env.TaskFamilyVecEnv``); torch uses one thread.
Every random choice flows from ``seed``: PPO's torch/numpy seeding and the
environment's task and start draws.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from certify.agents.observations import CERTIFY_MEMBER, ObservationTransform
from certify.envs.base import EnvModel
from certify.errors import InvalidValueError, UnknownNameError

SCALE = (5.0, 2.0, 1.0, 2.0)


ACTIVATIONS = {"relu": "ReLU", "tanh": "Tanh"}
"""Activation names -> torch.nn class names (SB3 stores the class; certify's safe loader reads it by name)."""


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyperparameters (SB3 names; SB3's defaults except where noted).

    The rollout sizes follow RESEARCH.md section 3 (8 envs, n_steps 256, batch 256).
    The network is ReLU 256x256: with SB3's default 64x64 tanh net, 1 M steps left
    every training task unsolved here (the car stops beside the goal with its heading
    0.23 rad off, outside the 0.15 tolerance; 0 % success; ent_coef 0.01 did not help
    within 0.25 M steps), while ReLU 256x256 (RESEARCH.md's best) reached ~100 %
    training success within 0.3 M steps (seed 0). The choice was made on training
    tasks only; see examples/agents/README.md for what the test tasks then measured.
    """

    n_envs: int = 8
    n_steps: int = 256
    batch_size: int = 256
    n_epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    net_arch: tuple[int, ...] = (256, 256)
    activation: str = "relu"


@dataclass(frozen=True)
class Variant:
    """A named agent design: what it observes (built from the env model) and its PPO settings."""

    description: str
    observation: Callable[[EnvModel], ObservationTransform]
    ppo: PPOConfig = field(default_factory=PPOConfig)


def clip_x_observation(model: EnvModel) -> ObservationTransform:
    """Clip x below at the farthest training start (lowest x any training start can have), then scale."""
    family = model.family()
    x_min = min(float(family.task(i).init.low[0]) for i in family.train_indices)
    return ObservationTransform(dim=4, clip_low=(x_min, None, None, None), scale=SCALE)


def time_observation(model: EnvModel) -> ObservationTransform:
    """The scaled raw observation plus elapsed time t / 100."""
    return ObservationTransform(dim=4, scale=SCALE, time_scale=0.01)


VARIANTS: dict[str, Variant] = {
    "clip-x": Variant("PPO on observations with x clipped to the training range (generalizes by construction)",
                      clip_x_observation),
    "time": Variant("PPO on the raw observation plus elapsed time t/100 (keyed on time: does not generalize)",
                    time_observation),
}


def get_variant(name: str) -> Variant:
    if name not in VARIANTS:
        raise UnknownNameError(f"unknown agent variant {name!r}; choose one of: {', '.join(sorted(VARIANTS))}")
    return VARIANTS[name]


@dataclass(frozen=True)
class TrainingRun:
    """What ``train`` did: for the report and ``certify.json``."""

    variant: str
    algo: str
    seed: int
    timesteps: int
    env: str
    tasks: list[int]
    observation: dict
    ppo: dict


def train(model: EnvModel, variant: str, seed: int, timesteps: int, output: str | os.PathLike,
          algo: str = "ppo", progress: bool = False) -> TrainingRun:
    """Train ``variant`` with PPO on the model's training tasks and write an SB3 zip (plus ``certify.json``).

    The zip is written under a temporary name and renamed when complete.
    """
    import torch
    from stable_baselines3 import PPO

    from certify.agents.vec_env import TaskFamilyVecEnv
    from certify.files import atomic_path

    if algo != "ppo":
        raise UnknownNameError(f"unknown training algorithm {algo!r}; choose one of: ppo")
    if timesteps < 1:
        raise InvalidValueError(f"timesteps must be positive, got {timesteps}")
    spec = get_variant(variant)
    torch.set_num_threads(1)
    transform = spec.observation(model)
    family = model.family()
    cfg = spec.ppo

    # 1. batched environment on the training tasks, seeded
    env = TaskFamilyVecEnv(model, family.train_indices, n_envs=cfg.n_envs, seed=seed, transform=transform)

    # 2. PPO with SB3's MLP policy (separate policy and value networks, ReLU 256x256)
    policy_kwargs = {"net_arch": list(cfg.net_arch), "activation_fn": getattr(torch.nn, ACTIVATIONS[cfg.activation])}
    agent = PPO(
        "MlpPolicy", env, n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs,
        learning_rate=cfg.learning_rate, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range,
        ent_coef=cfg.ent_coef, policy_kwargs=policy_kwargs, seed=seed, device="cpu", verbose=0,
    )

    # 3. learn
    agent.learn(total_timesteps=int(timesteps), callback=progress_callback(timesteps) if progress else None)

    # 4. save the zip (without Adam's moment estimates: they do not affect predictions and are two
    #    thirds of the file; the zip still loads with plain PPO.load), then add the certify member
    #    that records the observation transform
    agent.policy.optimizer = agent.policy.optimizer_class(agent.policy.parameters(), lr=cfg.learning_rate,
                                                          **agent.policy.optimizer_kwargs)
    run = TrainingRun(variant=variant, algo=algo, seed=int(seed), timesteps=int(timesteps), env=model.name,
                      tasks=family.train_indices, observation=transform.to_json(), ppo=asdict(cfg))
    with atomic_path(output) as tmp:
        tmp_zip = tmp.with_name(tmp.name + ".zip")
        try:
            agent.save(tmp_zip)
            write_certify_member(tmp_zip, transform, {"training": asdict(run)})
            os.replace(tmp_zip, tmp)
        finally:
            tmp_zip.unlink(missing_ok=True)
    return run


def write_certify_member(path: str | os.PathLike, transform: ObservationTransform, extra: dict | None = None) -> None:
    """Add ``certify.json`` (format 1: the observation transform, plus ``extra``) to an SB3 zip."""
    doc = {"format": 1, "observation": transform.to_json(), **(extra or {})}
    with zipfile.ZipFile(path, "a", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr(CERTIFY_MEMBER, json.dumps(doc, indent=2, sort_keys=True))


def progress_callback(total: int):
    """An SB3 callback showing a rich progress bar over training timesteps."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from stable_baselines3.common.callbacks import BaseCallback

    class RichProgress(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = Progress(TextColumn("training"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                                transient=True)
            self.bar.start()
            self.task = self.bar.add_task("training", total=total)

        def _on_step(self) -> bool:
            self.bar.update(self.task, completed=min(self.num_timesteps, total))
            return True

        def _on_training_end(self) -> None:
            self.bar.stop()

    return RichProgress()


def success_rate(path: str | Path, model: EnvModel, tasks: list[int], episodes: int, seed: int) -> np.ndarray:
    """Per-task success of a saved agent (safe loading, deterministic) from seeded starts."""
    from certify.agents import load_agent

    agent = load_agent(str(path), model)
    ts = agent.rollout(model, tasks, episodes, seed)
    return np.array([ts.solved[ts.task_index == i].mean() for i in tasks])
