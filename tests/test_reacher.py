"""Reacher tower destacking: kinematics against MuJoCo, collisions, the family's update functions, the env."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import certify  # noqa: E402
from certify.arrays import namespace  # noqa: E402
from certify.envs.reacher import (  # noqa: E402
    JointSwingPolicy,
    ReacherParams,
    forward_kinematics,
    inverse_kinematics,
    segment_box_distance,
    state_from_joints,
)
from certify.rollout import rollout  # noqa: E402
from certify.simulator_rollout import env_rollout  # noqa: E402


@pytest.fixture(scope="module")
def reacher():
    return certify.make_model("reacher")


@pytest.fixture(scope="module")
def env():
    return gym.make("certify/Reacher-v0").unwrapped


def random_states(model, n, seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (n, 2))
    return state_from_joints(model.params, q[:, 0], q[:, 1], rng.integers(0, model.params.n_tasks + 1, n))


def test_forward_kinematics_equals_mujoco(reacher, env):
    states = random_states(reacher, 300, seed=0)
    for s in states:
        env.reset(options={"state": s})
        np.testing.assert_allclose(env.state, s, atol=1e-12)
        tip = env.mj_data.site_xpos[env._tip]
        np.testing.assert_allclose([tip[0], tip[2]], s[:2], atol=1e-12)


def test_model_step_equals_mujoco_step(reacher, env):
    rng = np.random.default_rng(1)
    s = reacher.family().task(2).init.sample(1, rng)[0]
    env.reset(options={"state": s, "task_index": 2})
    for _ in range(20):
        a = rng.uniform(-1.2, 1.2, 2)
        s = reacher.step(s, reacher.clip_action(a))
        env.step(a)
        np.testing.assert_allclose(env.state, s, atol=1e-12)


def test_inverse_kinematics_round_trip(reacher):
    p = reacher.params
    for elbow in (1, -1):
        xy = np.array([[-0.3, 0.4], [0.3, 0.1], [0.1, 0.6]])
        q = inverse_kinematics(p, xy, elbow)
        assert np.all(np.sign(q[:, 1]) == elbow)
        np.testing.assert_allclose(np.stack(forward_kinematics(p, q[:, 0], q[:, 1]), -1), xy, atol=1e-12)
    with pytest.raises(ValueError, match="out of the arm's reach"):
        inverse_kinematics(p, np.array([2.0, 0.0]))


def test_collision_test_agrees_with_mujoco_contacts(reacher, env):
    states = random_states(reacher, 1500, seed=2)
    ours = reacher.violates(states)
    assert 0.2 < ours.mean() < 0.9  # both outcomes are well represented
    theirs = np.zeros_like(ours)
    for k, s in enumerate(states):
        env.reset(options={"state": s})
        theirs[k] = env.mujoco_contact()
    np.testing.assert_array_equal(ours, theirs)


def test_segment_box_distance_cases():
    # crossing the box with both endpoints outside, parallel above, and corner-nearest
    assert segment_box_distance(-2.0, 0.5, 2.0, 0.5, 0.0, 1.0, 0.0, 1.0) == 0.0
    assert segment_box_distance(-2.0, 1.5, 2.0, 1.5, 0.0, 1.0, 0.0, 1.0) == pytest.approx(0.5)
    assert segment_box_distance(2.5, 0.0, 0.0, 2.5, 0.0, 1.0, 0.0, 1.0) == pytest.approx(0.5 / np.sqrt(2))
    assert segment_box_distance(0.5, 0.5, 0.5, 0.5, 0.0, 1.0, 0.0, 1.0) == 0.0


def test_family_update_functions(reacher):
    p = reacher.params
    fam = reacher.family()
    h = p.box_height
    assert fam.train_indices == [0, 1, 2, 3] and fam.test_indices == [4, 5, 6, 7, 8, 9]
    for i in range(10):
        task = fam.task(i)
        # start on the top of a source stack of H - i boxes, goal on a target stack of i boxes (box units)
        assert task.init.center == pytest.approx((p.source_x, (p.n_boxes - i) * h))
        assert task.goal.center[:2] == pytest.approx((p.target_x, (i + 1) * h))
        assert task.horizon == p.horizon_base + p.horizon_per_task * i
        starts = task.init.sample(20, np.random.default_rng(i))
        assert np.all(starts[:, 4] == i) and not reacher.violates(starts).any()
        assert np.all(starts[:, 3] > 0)  # elbow up over the source stack
        np.testing.assert_allclose(np.stack(forward_kinematics(p, starts[:, 2], starts[:, 3]), -1), starts[:, :2])
        assert task.goal.contains(np.array([*p.goal_xy(i), 5.0, -7.0, i])).item()
        assert not task.goal.contains(np.array([*p.goal_xy(i), 0.0, 0.0, i + 1])).item()
    # the update functions shift by one box height per task
    assert fam.task(4).init.center[1] - fam.task(5).init.center[1] == pytest.approx(h)
    assert fam.task(5).goal.center[1] - fam.task(4).goal.center[1] == pytest.approx(h)


def test_relative_coordinates_align_tasks(reacher):
    fam = reacher.family()
    p = reacher.params
    for i in (0, 4, 9):
        start = np.array([*p.start_xy(i), 0.0, 0.0, i])
        goal = np.array([*p.goal_xy(i), *reacher.goal_joints(i), i])
        np.testing.assert_allclose(fam.to_relative(start, i)[[0, 1, 4]], [-1.0, 0.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(fam.to_relative(goal, i), np.zeros(5), atol=1e-12)


def test_casadi_and_torch_dynamics_match_numpy(reacher):
    import casadi as ca
    import torch

    rng = np.random.default_rng(3)
    s = random_states(reacher, 5, seed=3)
    a = rng.uniform(-1, 1, (5, 2))
    ref = reacher.step(s, a)
    out_t = reacher.step(torch.tensor(s), torch.tensor(a), namespace("torch")).numpy()
    np.testing.assert_allclose(out_t, ref, atol=1e-12)
    x, u = ca.MX.sym("x", 5), ca.MX.sym("u", 2)
    f = ca.Function("f", [x, u], [reacher.step(x, u, namespace("casadi"))])
    for k in range(5):
        np.testing.assert_allclose(np.asarray(f(s[k], a[k])).ravel(), ref[k], atol=1e-12)


def test_env_passes_check_env_and_is_seeded():
    env = gym.make("certify/Reacher-v0", task_index=5)
    check_env(env.unwrapped)
    u = env.unwrapped
    u.reset(seed=7)
    a = u.state.copy()
    u.reset(seed=7)
    np.testing.assert_array_equal(a, u.state)
    assert a[4] == 5


def test_env_terminates_on_collision_success_and_truncates(reacher, env):
    p = reacher.params
    # swing link 2 down into the source stack
    s = reacher.family().task(0).init.sample(1, np.random.default_rng(0))[0]
    env.reset(options={"state": s, "task_index": 0})
    for _ in range(40):
        _, r, term, trunc, info = env.step(np.array([0.0, 1.0]))
        if term:
            break
    assert term and info["violation"] and not info["is_success"]
    # one step from the goal
    q = inverse_kinematics(p, np.array([p.target_x, 0.04 + 0.005]), elbow=-1)
    env.reset(options={"state": state_from_joints(p, q[0], q[1] - 0.05, 0), "task_index": 0})
    _, r, term, trunc, info = env.step(np.array([0.0, 0.5]))
    assert term and info["is_success"] and not info["violation"] and r > 5
    # standing still truncates at the horizon
    env.reset(options={"state": s, "task_index": 0})
    for _ in range(env.task.horizon):
        _, _, term, trunc, _ = env.step(np.zeros(2))
    assert trunc and not term


def test_reset_rejects_inconsistent_state(env):
    with pytest.raises(ValueError, match="not the fingertip"):
        env.reset(options={"state": [0.0, 0.0, 0.0, 0.0, 0.0]})
    with pytest.raises(ValueError, match="5 finite numbers"):
        env.reset(options={"state": [0.0, 0.0]})


def test_batched_model_rollout_equals_mujoco_rollout(reacher):
    policy = JointSwingPolicy(reacher)
    fast = rollout(reacher, policy, range(10), episodes=2, seed=4)
    sim = env_rollout(reacher, policy, range(10), episodes=2, seed=4, n_envs=5)
    np.testing.assert_array_equal(fast.lengths, sim.lengths)
    np.testing.assert_array_equal(fast.solved, sim.solved)
    np.testing.assert_array_equal(fast.goal_mask, sim.goal_mask)
    np.testing.assert_allclose(fast.states, sim.states, atol=1e-10)
    np.testing.assert_allclose(fast.actions, sim.actions)
    # the naive joint-space controller solves the low tasks and hits the stacks in the high ones
    assert fast.solved[:8].all() and not fast.solved[-4:].any()


def test_rgb_array_rendering():
    env = gym.make("certify/Reacher-v0", task_index=3, render_mode="rgb_array", width=160, height=120).unwrapped
    env.reset(seed=0)
    img = env.render()
    env.close()
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8 and img.std() > 10


def test_params_validation():
    with pytest.raises(TypeError, match="unknown Reacher parameter"):
        certify.make_model("reacher", nonsense=1)
    with pytest.raises(ValueError, match="n_tasks"):
        ReacherParams(n_boxes=5, n_tasks=10)


def test_scalar_clearance_equals_vectorized(reacher):
    states = random_states(reacher, 500, seed=5)
    scalar = np.array([reacher.clearance_of(*s[2:5]) for s in states])
    np.testing.assert_allclose(scalar, reacher.clearance(states), atol=1e-12)


def test_rollout_any_uses_the_exact_batched_rollout(reacher):
    from certify.simulator_rollout import rollout_any

    ts = rollout_any(reacher, JointSwingPolicy(reacher), [0], episodes=2, seed=0)
    assert ts.meta["producer"] == "certify.rollout" and ts.solved.all()
