"""Fetch Reach family over the stock FetchReach-v4 (skipped where gymnasium-robotics is not installed)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("gymnasium_robotics")

import gymnasium as gym  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import certify  # noqa: E402
from certify.arrays import namespace  # noqa: E402
from certify.envs.fetch import STOCK_START, GreedyReachPolicy, make_stock_env, state_of_observation  # noqa: E402
from certify.simulator_rollout import env_rollout  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore")


@pytest.fixture(scope="module")
def fetch():
    return certify.make_model("fetch")


@pytest.fixture(scope="module")
def env():
    e = gym.make("certify/FetchReach-v0").unwrapped
    yield e
    e.close()


greedy = GreedyReachPolicy()


def test_spaces_are_the_stock_ones_and_check_env(env):
    stock = make_stock_env()
    assert env.observation_space == stock.observation_space
    assert env.action_space == stock.action_space
    assert certify.make_model("fetch").observation_space() == stock.observation_space
    check_env(env)
    stock.close()


def test_stock_start_is_the_family_start(env, fetch):
    obs, _ = env.reset(seed=3)
    np.testing.assert_allclose(env.state[:5], np.asarray(STOCK_START[:5]), atol=1e-6)
    np.testing.assert_allclose(state_of_observation(obs), env.state)
    assert np.abs(env.state[5:]).max() < 1e-4
    task = fetch.family().task(0)
    np.testing.assert_array_equal(task.init.sample(2, np.random.default_rng(0)), np.tile(STOCK_START, (2, 1)))


def test_goal_update_moves_along_y(fetch, env):
    fam = fetch.family()
    p = fetch.params
    assert fam.train_indices == [0, 1, 2, 3] and fam.test_indices == [4, 5, 6, 7, 8, 9]
    for i in range(10):
        task = fam.task(i)
        expected = np.asarray(p.start[:3]) + p.goal_offset + np.array([0, p.shift * i, 0])
        np.testing.assert_allclose(task.goal.center[:3], expected)
        assert task.init == fam.task(0).init and task.horizon == 50
        obs, _ = env.reset(seed=0, options={"task_index": i})
        np.testing.assert_allclose(obs["desired_goal"], task.goal.center[:3])
        assert env.sim.goal is not None and np.allclose(env.sim.goal, task.goal.center[:3])
    # the goal box lies inside the stock success ball
    assert p.goal_tolerance * np.sqrt(3) < 0.05


def test_relative_coordinates_put_every_goal_at_the_origin(fetch):
    fam = fetch.family()
    for i in (0, 5, 9):
        g = np.asarray(fam.task(i).goal.center)
        np.testing.assert_allclose(fam.to_relative(g, i)[:3], 0.0, atol=1e-12)
        start = np.asarray(STOCK_START)
        assert np.linalg.norm(fam.to_relative(start, i)[:3]) == pytest.approx(1.0)


def test_kinematic_model_over_namespaces(fetch):
    import casadi as ca
    import torch

    s = np.asarray(STOCK_START)
    a = np.array([0.5, -2.0, 0.1, 0.7])
    ref = fetch.step(s, a)
    np.testing.assert_allclose(ref[:3], s[:3] + 0.05 * np.array([0.5, -1.0, 0.1]))
    np.testing.assert_allclose(ref[5:], 0.05 * np.array([0.5, -1.0, 0.1]))
    np.testing.assert_allclose(fetch.step(torch.tensor(s), torch.tensor(a), namespace("torch")).numpy(), ref)
    x, u = ca.MX.sym("x", 8), ca.MX.sym("u", 4)
    f = ca.Function("f", [x, u], [fetch.step(x, u, namespace("casadi"))])
    np.testing.assert_allclose(np.asarray(f(s, a)).ravel(), ref)


def test_greedy_controller_reaches_every_goal_in_the_simulator(fetch):
    ts = env_rollout(fetch, greedy, range(10), episodes=1, seed=0, n_envs=5)
    assert ts.solved.all()
    assert (ts.lengths <= 12).all()
    for traj in ts:
        assert traj.goal_mask[-1] and not traj.goal_mask[:-1].any()
        np.testing.assert_allclose(traj.states[0, :3], STOCK_START[:3], atol=1e-6)


def test_reset_from_a_given_state_drives_the_gripper_there(env):
    target = np.array([1.30, 0.70, 0.60, 0, 0, 0, 0, 0])
    env.reset(seed=0, options={"state": target, "task_index": 2})
    assert np.linalg.norm(env.state[:3] - target[:3]) < 1e-3
    assert np.abs(env.state[5:]).max() < 1e-9
    with pytest.raises(ValueError, match="8 finite numbers"):
        env.reset(options={"state": [1.0, 2.0]})


def test_truncates_at_the_horizon(env):
    env.reset(seed=0, options={"task_index": 0})
    for _ in range(env.task.horizon):
        _, _, term, trunc, info = env.step(np.zeros(4))
    assert trunc and not term and not info["is_success"]


def test_rgb_array_rendering_headless():
    env = gym.make("certify/FetchReach-v0", task_index=9, render_mode="rgb_array", width=96, height=96).unwrapped
    env.reset(seed=0)
    img = env.render()
    env.close()
    assert img.shape == (96, 96, 3) and img.dtype == np.uint8 and img.std() > 5


def test_stock_sb3_her_agent_runs_on_the_family(stock_fetch_zip, fetch):
    """An SB3 SAC + HER MultiInputPolicy zip written on stock FetchReach-v4 loads and acts without conversion."""
    sb3 = pytest.importorskip("stable_baselines3")
    path = stock_fetch_zip
    loaded = sb3.SAC.load(path, env=gym.make("certify/FetchReach-v0"), device="cpu")
    ts = env_rollout(fetch, lambda obs: loaded.predict(obs, deterministic=True)[0], [0, 4, 9], episodes=1,
                     seed=0, n_envs=3)
    assert len(ts) == 3 and ts.state_dim == 8 and ts.action_dim == 4
    assert (ts.lengths <= 51).all() and np.isfinite(ts.states).all()


def test_rollout_any_goes_through_the_simulator_for_fetch(fetch):
    from certify.simulator_rollout import rollout_any

    ts = rollout_any(fetch, greedy, [3], episodes=1, seed=0, n_envs=1)
    assert ts.meta["producer"] == "certify.simulator_rollout" and ts.solved.all()


def _same_trajectories(a, b) -> None:
    for k in ("states", "actions", "lengths", "solved", "goal_mask", "task_index"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)


@pytest.mark.parametrize("policy", ["greedy", "shipped-sac-her", "random"])
def test_batched_stepper_gives_the_env_instances_trajectories_bit_for_bit(fetch, policy):
    """certify.envs.fetch_batch (the default stepper) against FetchReachEnv instances: same bits, including starts
    away from the stock start (driven there by the template env) and pools that run several chunks."""
    if policy == "greedy":
        pol = GreedyReachPolicy(gain=0.3)  # slower than the baseline: episodes of 10-20 steps
    elif policy == "random":
        rng = np.random.default_rng(0)
        pol = lambda obs: rng.uniform(-1.5, 1.5, size=(len(obs["observation"]), 4))  # noqa: E731 (clipped)
    else:
        from certify.agents import load_agent

        pol = load_agent("shipped:fetch_sac_her", fetch).policy
    starts = np.tile(np.asarray(STOCK_START), (6, 1))
    starts[1, :3] += (0.03, -0.02, 0.04)
    starts[4, :3] += (-0.05, 0.05, 0.0)
    kw = dict(episodes=2, seed=3, starts=starts, n_envs=4)
    if policy == "random":
        rng = np.random.default_rng(0)
        envs = env_rollout(fetch, pol, [0, 5, 9], stepper="envs", **kw)
        rng = np.random.default_rng(0)
        batch = env_rollout(fetch, pol, [0, 5, 9], stepper="batch", **kw)
    else:
        envs = env_rollout(fetch, pol, [0, 5, 9], stepper="envs", **kw)
        batch = env_rollout(fetch, pol, [0, 5, 9], **kw)
    _same_trajectories(envs, batch)
    assert (envs.lengths > 2).any()


def test_unknown_stepper_is_refused(fetch):
    with pytest.raises(ValueError, match="unknown stepper 'fast'"):
        env_rollout(fetch, greedy, [0], stepper="fast")
