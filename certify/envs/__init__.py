"""Environments: a registry of environment models by short name, and gymnasium registration.

``make_model("parking")`` gives the model (dynamics, constraints, family) the
rollouts, planners and verifiers use; ``gymnasium.make("certify/Parking-v0")``
gives the simulator. Models are imported lazily, so that a MuJoCo environment's
dependencies load only when it is asked for.
"""

from __future__ import annotations

import importlib
from typing import Any

from certify.errors import UnknownNameError

# short name -> (module, factory, gymnasium id, gymnasium entry point)
_ENVS: dict[str, tuple[str, str, str, str]] = {
    "parking": ("certify.envs.parking", "make_model", "certify/Parking-v0", "certify.envs.parking:ParkingEnv"),
    "reacher": ("certify.envs.reacher", "make_model", "certify/Reacher-v0", "certify.envs.reacher:ReacherEnv"),
    "fetch": ("certify.envs.fetch", "make_model", "certify/FetchReach-v0", "certify.envs.fetch:FetchReachEnv"),
}


def env_names() -> list[str]:
    return sorted(_ENVS)


def make_model(name: str, **params: Any):
    """The ``EnvModel`` registered as ``name`` (e.g. "parking"), with family parameters overridden by ``params``."""
    key = str(name).lower()
    if key not in _ENVS:
        # also accept the gymnasium id
        by_id = {v[2].lower(): k for k, v in _ENVS.items()}
        key = by_id.get(key, key)
    if key not in _ENVS:
        raise UnknownNameError(f"unknown environment {name!r}; choose one of: {', '.join(env_names())}")
    module, factory, _, _ = _ENVS[key]
    return getattr(importlib.import_module(module), factory)(**params)


def register_envs() -> None:
    """Register the gymnasium ids (idempotent); called on ``import certify``."""
    import gymnasium as gym

    for _, _, env_id, entry in _ENVS.values():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry)
