"""Scripted batch policies: baselines and test fixtures that need no training.

``ParkingPathFollower`` drives the Car-Parking car along a smooth reference path
(the lane, then a cosine S-curve into the spot) with a Stanley-style steering law
and a braking-distance speed profile. It solves the default family's tasks
without knowing the task index: it is a closed-loop controller of the state, so
it generalizes to far starts by construction. ``RandomPolicy`` is the
uninformed baseline of every environment. The other baselines are named by
the environments' specs (``EnvSpec.scripted``, ``certify.envs.spec``); the
Reacher and Fetch ones live beside their environments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from certify.envs.spec import load, lookup_spec, registry, spec_of
from certify.errors import UnknownNameError


@dataclass
class ParkingPathFollower:
    """A hand-written closed-loop parking controller (batch policy over Car-Parking observations).

    Args:
        model: a ``ParkingModel`` (its geometry and limits).
        curve_length: length along x of the S-curve that ends ``end_offset`` before the goal [m].
        brake: fraction of the maximal deceleration the speed profile plans with.
    """

    model: object
    curve_length: float = 9.5
    end_offset: float = 0.0
    brake: float = 0.5
    gain_lateral: float = 0.8
    gain_speed: float = 2.0
    curve_speed: float = 3.0

    def reference(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Reference lateral position y_ref(x) and its slope."""
        p = self.model.params
        gx, gy, y0 = p.goal[0], p.goal[1], p.start[1]
        x1 = gx - self.end_offset
        x0 = x1 - self.curve_length
        u = np.clip((x - x0) / (x1 - x0), 0.0, 1.0)
        amp = (y0 - gy) / 2
        y_ref = gy + amp * (1 + np.cos(np.pi * u))
        inside = (x > x0) & (x < x1)
        slope = np.where(inside, -amp * np.pi / (x1 - x0) * np.sin(np.pi * u), 0.0)
        return y_ref, slope

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        p = self.model.params
        obs = np.asarray(obs, dtype=np.float64)
        x, y, th, v = obs[:, 0], obs[:, 1], obs[:, 2], obs[:, 3]
        y_ref, slope = self.reference(x)
        heading = np.arctan(slope) + np.arctan(self.gain_lateral * (y_ref - y) / (np.abs(v) + 1.0))
        # steering that makes the heading error decay within about one car length of travel
        dth = (heading - th + np.pi) % (2 * np.pi) - np.pi
        steer = np.clip(dth * 2.0, -p.steer_max, p.steer_max)
        dist = p.goal[0] - x
        x_curve = p.goal[0] - self.end_offset - self.curve_length
        cap = np.where(x > x_curve - 3.0, self.curve_speed, p.v_max * 0.9)  # slow down before the S-curve
        v_ref = np.sign(dist) * np.minimum(cap, np.sqrt(2 * self.brake * p.accel_max * np.abs(dist)))
        accel = np.clip(self.gain_speed * (v_ref - v) / p.accel_max, -1.0, 1.0)
        return np.stack([accel, steer / p.steer_max], axis=1)


@dataclass
class RandomPolicy:
    """Uniform random actions in [-1, 1]^m, seeded."""

    action_dim: int
    seed: int = 0

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)

    def __call__(self, obs: np.ndarray | dict) -> np.ndarray:
        # goal-conditioned envs (Fetch) batch observations as a dict of arrays: count rows, not keys
        n = len(next(iter(obs.values()))) if isinstance(obs, dict) else len(obs)
        return self._rng.uniform(-1.0, 1.0, size=(n, self.action_dim))


def path_follower(model, seed: int = 0) -> ParkingPathFollower:
    """The "path-follower" scripted baseline of Car-Parking (deterministic: ``seed`` is unused)."""
    return ParkingPathFollower(model)


RANDOM = "random"
"""The one scripted baseline of every environment; the others come from the environments' specs."""


def scripted_names(env: str | None = None) -> list[str]:
    """Scripted policies (for ``env`` only, if given: its spec's baselines and "random")."""
    if env is None:
        specs = list(registry.values())
    else:
        spec = lookup_spec(env)
        specs = [] if spec is None else [spec]
    return sorted({RANDOM, *(name for spec in specs for name in spec.scripted)})


def scripted_policy(name: str, model, seed: int = 0):
    """A scripted policy by name: "path-follower" (Car-Parking), "joint-swing" (Reacher: straight in
    joint space, hits the stacks in the high tasks), "greedy" (Fetch: straight at the goal) or "random"."""
    if name == RANDOM:
        return RandomPolicy(model.action_dim, seed)
    own = spec_of(model)
    if own is not None and name in own.scripted:
        return load(own.scripted[name])(model, seed)
    envs = [spec.name for spec in registry.values() if name in spec.scripted]
    if not envs:
        raise UnknownNameError(f"unknown scripted policy {name!r}; choose one of: {', '.join(scripted_names())}")
    raise UnknownNameError(f"scripted policy {name!r} is written for {', '.join(envs)}, not {model.name!r}; "
                           f"for {model.name} choose one of: {', '.join(scripted_names(model.name))}")
