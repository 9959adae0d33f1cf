"""Agents' policies as boundable torch stacks over states: pi(s) for region verification.

``sb3_state_policy(policy, model)`` turns an SB3 policy as loaded by
``certify.agents`` (``SB3Policy``, or the ``PolicyAgent`` holding one) into an
``nn.Sequential`` of boundable layers from the *state* to the deterministic
action: the stored observation transform (clip, then scale), the VecNormalize
statistics in evaluation mode ((obs - mean) / sqrt(var + eps), clipped), SB3's
flatten extractor (the identity on Box observations) and the actor network:

- PPO / A2C (``ActorCriticPolicy``, Gaussian actions): action_net(policy_net(obs));
- TD3 / DDPG: actor.mu(obs) (ends in Tanh);
- SAC: tanh(actor.mu(actor.latent_pi(obs))).

Clipping is written exactly with ReLUs (``clip_layers``). Actions are then scaled
from SB3's [-1, 1] to the action space when the policy squashes them, and clipped
into the action box by the environment's step (for PPO, SB3's own clip to the
action space is the same clip on Car-Parking's [-1, 1]^2). What the stack does not
include, and the caller must respect: the environment's ``observe`` map (for
Car-Parking the angle wrap, the identity for theta in (-pi, pi]) and float32
rounding (the stack is verified in float64). Agents that observe the elapsed time
are refused (their action is not a function of the state).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from certify.errors import InvalidValueError, UnsupportedError
from verifiers.bounds import ElementwiseAffine


def _linear(weight: np.ndarray, bias: np.ndarray) -> nn.Linear:
    layer = nn.Linear(weight.shape[1], weight.shape[0]).double()
    with torch.no_grad():
        layer.weight.copy_(torch.as_tensor(weight, dtype=torch.float64))
        layer.bias.copy_(torch.as_tensor(bias, dtype=torch.float64))
    layer.requires_grad_(False)
    return layer


def clip_layers(low: Sequence[float | None] | np.ndarray, high: Sequence[float | None] | np.ndarray) -> list[nn.Module]:
    """Exact elementwise clip(x, low, high) as Linear-ReLU-Linear (None or +-inf: unbounded on that side).

    Per coordinate: both bounds l + relu(x - l) - relu(x - h); only l: l + relu(x - l);
    only h: relu(x) - relu(-x) - relu(x - h); none: relu(x) - relu(-x).
    """
    lo = np.array([-np.inf if v is None else v for v in low], dtype=np.float64)
    hi = np.array([np.inf if v is None else v for v in high], dtype=np.float64)
    d = lo.size
    rows, biases, out_cols, out_bias = [], [], [], np.zeros(d)

    def unit(k: int, sign: float, shift: float, weight: float) -> None:
        row = np.zeros(d)
        row[k] = sign
        rows.append(row)
        biases.append(shift)
        out_cols.append((k, weight))

    for k in range(d):
        if np.isfinite(lo[k]):
            out_bias[k] = lo[k]
            unit(k, 1.0, -lo[k], 1.0)
        else:
            unit(k, 1.0, 0.0, 1.0)
            unit(k, -1.0, 0.0, -1.0)
        if np.isfinite(hi[k]):
            unit(k, 1.0, -hi[k], -1.0)
    w_out = np.zeros((d, len(rows)))
    for j, (k, weight) in enumerate(out_cols):
        w_out[k, j] = weight
    return [_linear(np.array(rows), np.array(biases)), nn.ReLU(), _linear(w_out, out_bias)]


def _sb3_module(policy: Any) -> Any:
    """The SB3 policy object behind an ``SB3Policy`` (safe path: policy.predict; trusted: the algorithm's)."""
    owner = getattr(policy.predict, "__self__", None)
    if owner is None:
        raise UnsupportedError("this SB3 policy keeps no torch policy to rebuild (its predict is not a bound method)")
    return getattr(owner, "policy", owner) if not isinstance(owner, nn.Module) else owner


def _actor_layers(sb3: Any) -> list[nn.Module]:
    from stable_baselines3.common.policies import ActorCriticPolicy

    extractor = type(getattr(sb3, "features_extractor", None)).__name__
    if extractor not in ("FlattenExtractor", "NoneType"):
        raise UnsupportedError(f"the features extractor {extractor} is not supported by region verification")
    if isinstance(sb3, ActorCriticPolicy):
        if type(sb3.action_dist).__name__ != "DiagGaussianDistribution" or sb3.squash_output:
            raise UnsupportedError(f"only Gaussian, unsquashed actor-critic policies are supported, got "
                                   f"{type(sb3.action_dist).__name__}")
        return [*sb3.mlp_extractor.policy_net, sb3.action_net]
    actor = getattr(sb3, "actor", None)
    if actor is not None and hasattr(actor, "latent_pi"):  # SAC
        return [*actor.latent_pi, actor.mu, nn.Tanh()]
    if actor is not None and hasattr(actor, "mu"):  # TD3 / DDPG
        return [*actor.mu]
    raise UnsupportedError(f"cannot rebuild {type(sb3).__name__} as a feed-forward actor")


def sb3_state_policy(policy: Any, model: Any) -> nn.Sequential:
    """State -> deterministic action of an SB3 policy (or a ``PolicyAgent`` holding one), as boundable layers."""
    policy = getattr(policy, "policy", policy) if not hasattr(policy, "predict") else policy
    if getattr(policy, "observes_time", False):
        raise InvalidValueError("this agent observes the elapsed time: its action is not a function of the state, "
                                "so region verification cannot bound it")
    if getattr(policy, "observes_task", False):
        raise InvalidValueError("this agent observes its task (task-relative coordinates or the task index): its "
                                "layers are not a function of the state alone, so region verification cannot "
                                "bound it")
    sb3 = _sb3_module(policy)
    layers: list[nn.Module] = []
    transform = getattr(policy, "transform", None)
    if transform is not None:
        if transform.clip_low is not None or transform.clip_high is not None:
            d = transform.dim
            layers += clip_layers(transform.clip_low or [None] * d, transform.clip_high or [None] * d)
        if transform.scale is not None:
            layers.append(ElementwiseAffine(1.0 / np.asarray(transform.scale, dtype=np.float64), 0.0))
    normalizer = getattr(policy, "normalizer", None)
    if normalizer is not None and normalizer.norm_obs:
        std = np.sqrt(np.asarray(normalizer.var, dtype=np.float64) + normalizer.epsilon)
        layers.append(ElementwiseAffine(1.0 / std, -np.asarray(normalizer.mean, dtype=np.float64) / std))
        c = float(normalizer.clip_obs)
        layers += clip_layers([-c] * std.size, [c] * std.size)
    actor = [copy.deepcopy(m).double() for m in _actor_layers(sb3)]  # copies: the agent's own net stays float32
    for m in actor:
        m.requires_grad_(False)
    layers += actor
    if getattr(sb3, "squash_output", False) or hasattr(getattr(sb3, "actor", None), "mu"):
        low = np.asarray(policy.action_space.low, dtype=np.float64)
        high = np.asarray(policy.action_space.high, dtype=np.float64)
        if not (np.allclose(low, -1.0) and np.allclose(high, 1.0)):  # SB3's unscale_action
            layers.append(ElementwiseAffine((high - low) / 2, (high + low) / 2))
    return nn.Sequential(*layers)
