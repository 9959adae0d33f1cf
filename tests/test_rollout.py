import gymnasium as gym
import numpy as np
import pytest

from certify.policies import ParkingPathFollower, RandomPolicy, scripted_policy
from certify.rollout import PolicyOutputError, replay, rollout


def env_rollout(start, task_index, policy):
    """The reference: step the gymnasium env one episode with a batch policy of size 1."""
    env = gym.make("certify/Parking-v0").unwrapped
    obs, _ = env.reset(options={"state": start, "task_index": task_index})
    states, actions = [env.state.copy()], []
    while True:
        a = np.asarray(policy(obs[None]))[0]
        obs, _, term, trunc, info = env.step(a)
        actions.append(np.clip(a, -1, 1))
        states.append(env.state.copy())
        if term or trunc:
            return np.array(states), np.array(actions), info["is_success"]


class _ReplayActions:
    def __init__(self, actions):
        self._it = iter(actions)

    def __call__(self, obs):
        return next(self._it)[None]


@pytest.mark.parametrize("policy_name", ["path-follower", "random"])
def test_batched_rollout_equals_stepping_the_env(parking, policy_name):
    tasks = [0, 3, 9]
    ts = rollout(parking, scripted_policy(policy_name, parking, seed=3), tasks, episodes=3, seed=11)
    # the random policy is stateful: replay its recorded actions through the env instead
    for traj in ts:
        if policy_name == "random":
            pol = _ReplayActions(traj.actions)
        else:
            pol = ParkingPathFollower(parking)
        s, a, success = env_rollout(traj.states[0], traj.task_index, pol)
        np.testing.assert_array_equal(s, traj.states)
        np.testing.assert_array_equal(a, traj.actions)
        assert success == traj.solved


def test_episode_ends_and_goal_mask(parking, follower_set):
    fam = parking.family()
    for traj in follower_set:
        assert traj.solved
        assert traj.goal_mask[-1] and not traj.goal_mask[:-1].any()  # ends at goal entry
        assert not parking.violates(traj.states).any()
        assert traj.n_transitions <= fam.task(traj.task_index).horizon


def test_random_policy_ends_at_violation_or_horizon(parking):
    ts = rollout(parking, RandomPolicy(2, seed=0), [0, 1], episodes=8, seed=0)
    fam = parking.family()
    for traj in ts:
        ended_by_violation = parking.violates(traj.states[-1])
        assert not parking.violates(traj.states[:-1]).any()  # nothing recorded after a violation
        assert ended_by_violation or traj.solved or traj.n_transitions == fam.task(traj.task_index).horizon
    assert not ts.solved.all()


def test_start_in_goal_is_a_solved_trajectory_without_transitions(parking):
    ts = rollout(parking, RandomPolicy(2), [0], episodes=2, starts=np.zeros((2, 4)))
    assert ts.lengths.tolist() == [1, 1] and ts.solved.all() and ts.actions.shape == (0, 2)


def test_seeded_and_ordered(parking):
    pol = ParkingPathFollower(parking)
    a = rollout(parking, pol, [2, 0], episodes=2, seed=4)
    b = rollout(parking, pol, [2, 0], episodes=2, seed=4)
    np.testing.assert_array_equal(a.states, b.states)
    assert a.task_index.tolist() == [2, 2, 0, 0]
    assert a.meta["seed"] == 4 and a.meta["env"] == "parking"


def test_bad_policy_output(parking):
    with pytest.raises(PolicyOutputError, match="shape"):
        rollout(parking, lambda obs: np.zeros((len(obs), 3)), [0])
    with pytest.raises(PolicyOutputError, match="non-finite"):
        rollout(parking, lambda obs: np.full((len(obs), 2), np.nan), [0])


def test_replay_reproduces_a_rollout(parking, follower_set):
    traj = follower_set[5]
    states, actions, solved, violated_at = replay(parking, traj.states[0], traj.actions, traj.task_index)
    np.testing.assert_array_equal(states, traj.states)
    assert solved and violated_at is None
    # replay stops at the first violation
    crash = np.tile([1.0, 0.0], (60, 1))
    states, _, solved, violated_at = replay(parking, np.array([-16.0, 0.0, 0.0, 0.0]), crash, 0)
    assert not solved and violated_at == len(states) - 1 and parking.violates(states[-1])


def test_path_follower_solves_every_default_task(parking):
    ts = rollout(parking, ParkingPathFollower(parking), range(20), episodes=4, seed=1)
    assert ts.solved.all()
