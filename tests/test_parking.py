import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from certify.arrays import namespace


def test_registered_and_passes_check_env():
    env = gym.make("certify/Parking-v0", task_index=3)
    check_env(env.unwrapped)
    assert env.unwrapped.task_index == 3


def test_family_params_as_kwargs():
    env = gym.make("certify/Parking-v0", shift=3.0, horizon_base=50)
    fam = env.unwrapped.model.family()
    assert fam.task(2).init.center[0] == pytest.approx(-12 - 6.0) and fam.task(0).horizon == 50
    with pytest.raises(TypeError, match="unknown Car-Parking parameter"):
        gym.make("certify/Parking-v0", nonsense=1)


def test_reset_from_given_state_and_task():
    env = gym.make("certify/Parking-v0").unwrapped
    s = np.array([-5.0, 2.0, 0.1, 1.0])
    obs, info = env.reset(seed=0, options={"state": s, "task_index": 6})
    np.testing.assert_array_equal(env.state, s)
    assert info["task_index"] == 6 and env.task.horizon == 140
    np.testing.assert_allclose(obs, s.astype(np.float32))
    with pytest.raises(ValueError, match="options\\['state'\\]"):
        env.reset(options={"state": [1.0, 2.0]})


def test_seeded_reset_samples_the_task_start():
    env = gym.make("certify/Parking-v0", task_index=2).unwrapped
    env.reset(seed=5)
    a = env.state.copy()
    env.reset(seed=5)
    np.testing.assert_array_equal(a, env.state)
    init = env.task.init
    assert np.all((a >= init.low) & (a <= init.high))


def test_terminates_on_collision_and_success():
    env = gym.make("certify/Parking-v0").unwrapped
    # drive straight into the rear parked car (centre x = -10, y = 0)
    env.reset(options={"state": np.array([-16.0, 0.0, 0.0, 3.0])})
    for _ in range(30):
        _, r, term, trunc, info = env.step(np.array([0.0, 0.0]))
        if term:
            break
    assert term and info["violation"] and not info["is_success"] and r < 0
    # one step away from the goal, coasting in
    env.reset(options={"state": np.array([-0.8, 0.0, 0.0, 1.0])})
    _, r, term, trunc, info = env.step(np.array([-1.0, 0.0]))
    assert term and info["is_success"] and not info["violation"] and r > 5


def test_truncates_at_horizon():
    env = gym.make("certify/Parking-v0", horizon_base=5).unwrapped
    env.reset(options={"state": np.array([-20.0, 3.0, 0.0, 0.0])})
    for _ in range(5):
        _, _, term, trunc, _ = env.step(np.zeros(2))
    assert trunc and not term


def test_dynamics_agree_across_namespaces(parking):
    import casadi as ca

    rng = np.random.default_rng(0)
    s = rng.uniform([-30, -1, -np.pi, -5], [5, 5, np.pi, 5], size=(20, 4))
    a = rng.uniform(-1.5, 1.5, size=(20, 2))  # includes out-of-box actions: clipped the same way
    want = parking.step(s, a)
    got_t = parking.step(torch.tensor(s), torch.tensor(a), namespace("torch")).numpy()
    np.testing.assert_allclose(got_t, want, rtol=0, atol=1e-12)
    xs, us = ca.MX.sym("s", 4), ca.MX.sym("u", 2)
    f = ca.Function("f", [xs, us], [parking.step(xs, us, namespace("casadi"))])
    got_c = np.stack([np.asarray(f(si, ai)).ravel() for si, ai in zip(s, a, strict=True)])
    np.testing.assert_allclose(got_c, want, rtol=0, atol=1e-12)
    py = namespace("python")
    got_p = np.array([parking.step([float(v) for v in si], [float(v) for v in ai], py)
                      for si, ai in zip(s, a, strict=True)])
    np.testing.assert_allclose(got_p, want, rtol=0, atol=1e-12)


def test_bicycle_kinematics(parking):
    p = parking.params
    s = np.array([0.0, 0.0, 0.0, 2.0])
    s1 = parking.step(s, np.array([0.0, 0.0]))
    np.testing.assert_allclose(s1, [2.0 * p.dt, 0, 0, 2.0])
    s2 = parking.step(s, np.array([1.0, 1.0]))
    beta = np.arctan(0.5 * np.tan(p.steer_max))
    np.testing.assert_allclose(s2[2], 2.0 / p.l_r * np.sin(beta) * p.dt)
    np.testing.assert_allclose(s2[3], 2.0 + p.accel_max * p.dt)
    np.testing.assert_allclose(parking.step(np.array([0, 0, 0, 4.9]), np.array([1.0, 0]))[3], p.v_max)


def test_violations(parking):
    s = np.array([
        [-12.0, 2.5, 0.0, 0.0],   # task-0 start: free
        [-10.0, 0.0, 0.0, 0.0],   # on the rear parked car
        [0.0, 0.0, 0.0, 0.0],     # goal: free
        [0.0, -0.6, 0.0, 0.0],    # over the curb (y=-1.5) with half width 0.9
        [0.0, 5.2, 0.0, 0.0],     # over the road edge (y=6)
        [-5.0 + 1e-9, 0.0, 0.0, 0.0],  # bumper 1e-9 from the rear parked car: free
        [-5.0, 0.0, 0.0, 0.0],    # bumpers touch: violation
    ])
    assert parking.violates(s).tolist() == [False, True, False, True, True, False, True]


def test_render_rgb_array():
    env = gym.make("certify/Parking-v0", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3 and img.std() > 0


def test_potential_is_zero_only_at_the_goal_centre(parking):
    assert parking.potential(np.zeros(4)) == 0.0
    assert parking.potential(np.array([-12.0, 2.5, 0.0, 0.0])) < -10
