"""SB3 policies rebuilt as boundable state -> action stacks agree with the loaded agent."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import certify  # noqa: F401  (registers certify/Parking-v0)
from verifiers.bounds import crown_bounds
from verifiers.policy_networks import clip_layers, sb3_state_policy


def test_clip_layers_are_exact():
    layers = torch.nn.Sequential(*clip_layers([-1.0, None, 0.0, None], [2.0, 3.0, None, None]))
    x = torch.linspace(-5, 5, 401, dtype=torch.float64)[:, None].expand(-1, 4)
    want = torch.stack([x[:, 0].clamp(-1, 2), x[:, 1].clamp(max=3), x[:, 2].clamp(min=0), x[:, 3]], 1)
    with torch.no_grad():
        assert torch.allclose(layers(x), want, atol=1e-12, rtol=0)


def _train(algo_name: str, path: Path, **kwargs) -> Path:
    import stable_baselines3

    settings = {"PPO": {"n_steps": 32, "batch_size": 16, "n_epochs": 1},
                "TD3": {"learning_starts": 16, "batch_size": 16, "buffer_size": 200},
                "SAC": {"learning_starts": 16, "batch_size": 16, "buffer_size": 200}}[algo_name]
    algo = getattr(stable_baselines3, algo_name)
    agent = algo("MlpPolicy", gym.make("certify/Parking-v0"), seed=0, device="cpu", **settings, **kwargs)
    agent.learn(40)
    agent.save(path)
    return path


@pytest.mark.parametrize("algo", ["PPO", "TD3", "SAC"])
def test_rebuilt_policy_matches_the_loaded_agent(tmp_path, parking, algo):
    from certify.agents.loader import load_sb3_agent

    path = _train(algo, tmp_path / f"{algo.lower()}.zip", policy_kwargs={"net_arch": [16, 16]})
    agent = load_sb3_agent(str(path), parking)
    net = sb3_state_policy(agent, parking)
    rng = np.random.default_rng(0)
    states = rng.uniform([-25, -1, -3, -5], [2, 5, 3, 5], size=(256, 4))
    want = agent.policy(parking.observe(states))
    with torch.no_grad():
        got = np.clip(net(torch.as_tensor(states)).numpy(), -1, 1)
    assert np.allclose(got, want, atol=1e-5)
    # and the agent itself is untouched (still float32, same predictions)
    assert np.array_equal(agent.policy(parking.observe(states)), want)
    lo, hi = crown_bounds(net, torch.as_tensor(states - 0.1), torch.as_tensor(states + 0.1))
    with torch.no_grad():
        inner = net(torch.as_tensor(states + rng.uniform(-0.1, 0.1, size=states.shape)))
    assert torch.all((inner >= lo) & (inner <= hi))


def test_observation_transform_and_vecnormalize_are_part_of_the_stack(tmp_path, parking):
    from certify.agents.loader import load_sb3_agent
    from certify.agents.observations import ObservationTransform
    from certify.agents.vecnormalize import ObservationNormalizer

    agent = load_sb3_agent(str(_train("PPO", tmp_path / "ppo.zip")), parking)
    agent.policy.transform = ObservationTransform(dim=4, clip_low=(-20.0, None, None, -2.0),
                                                  clip_high=(0.0, None, None, 2.0), scale=(5.0, 2.0, 1.0, 2.0))
    agent.policy.normalizer = ObservationNormalizer(mean=np.array([-1.0, 0.5, 0.0, 0.1]),
                                                    var=np.array([2.0, 0.5, 0.3, 0.2]), epsilon=1e-8,
                                                    clip_obs=1.5, norm_obs=True, path="")
    net = sb3_state_policy(agent, parking)
    states = np.random.default_rng(1).uniform([-30, -1, -3, -5], [5, 5, 3, 5], size=(256, 4))
    want = agent.policy(parking.observe(states))
    with torch.no_grad():
        got = np.clip(net(torch.as_tensor(states)).numpy(), -1, 1)
    assert np.allclose(got, want, atol=1e-5)
