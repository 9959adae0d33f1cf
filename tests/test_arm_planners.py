"""Planning the MuJoCo arms: kinematic plans executed in MuJoCo, kept only if the simulator's replay solves the task."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import certify  # noqa: E402
from certify.tasks import start_states  # noqa: E402
from planners.arm import SimulatorPlanner, execute, open_loop  # noqa: E402
from planners.joint_space import time_parameterize  # noqa: E402
from planners.registry import get_planner, plan_tasks  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore")


@pytest.fixture(scope="module")
def reacher():
    return certify.make_model("reacher")


def check_in_simulator(planner, model, trajectory, task):
    """Replaying the returned actions in a fresh simulator gives the returned states and solves the task."""
    ex = execute(planner.env, model, trajectory.states[0], task, trajectory.states, trajectory.actions, open_loop)
    np.testing.assert_allclose(ex.trajectory.states, trajectory.states, atol=1e-9)
    assert ex.solved and trajectory.solved and trajectory.goal_mask[-1] and not trajectory.goal_mask[:-1].any()
    assert trajectory.n_transitions <= task.horizon


@pytest.mark.parametrize("inner", ["casadi", "ompl-joint"])
def test_reacher_planners_solve_the_tasks_the_naive_swing_fails(reacher, inner):
    planner = get_planner(inner, reacher, simulate=True)
    fam = reacher.family()
    for i in (0, 7, 9):
        task = fam.task(i)
        start = task.init.sample(1, np.random.default_rng(i))[0]
        res = planner.plan(start, task, seed=i)
        assert res.success, res.reason
        assert res.info["max_deviation"] < 1e-9  # position-driven joints: MuJoCo follows the kinematic plan
        assert not reacher.violates(res.trajectory.states).any()
        check_in_simulator(planner, reacher, res.trajectory, task)


def test_plan_tasks_builds_an_oracle_set_of_simulator_replays(reacher):
    planner = get_planner("ompl-joint", reacher, simulate=True)
    ts, results = plan_tasks(planner, reacher, [1, 8], episodes=2, seed=3)
    assert len(ts) == 4 and ts.solved.all() and ts.meta["planner"] == "ompl-joint+mujoco"
    starts = start_states(reacher.family(), [1, 8], 2, 3)
    np.testing.assert_allclose(ts.states[ts.state_offsets[:-1]], starts, atol=1e-12)


def test_time_parameterization_respects_the_joint_step():
    rng = np.random.default_rng(0)
    path = np.cumsum(rng.normal(size=(6, 2)), axis=0)
    actions = time_parameterize(path, 0.1)
    assert np.abs(actions).max() <= 1.0 + 1e-12
    np.testing.assert_allclose(path[0] + 0.1 * actions.sum(0), path[-1], atol=1e-9)


def test_fetch_plans_are_tracked_in_mujoco_and_open_loop_lag_is_rejected():
    pytest.importorskip("gymnasium_robotics")
    fetch = certify.make_model("fetch")
    fam = fetch.family()
    planner = get_planner("casadi", fetch)
    start = fam.task(0).init.sample(1, np.random.default_rng(0))[0]
    for i in (0, 9):
        res = planner.plan(start, fam.task(i), seed=i)
        assert res.success, res.reason
        traj = res.trajectory
        np.testing.assert_allclose(traj.states[0, :3], start[:3], atol=1e-6)
        assert fam.task(i).goal.contains(traj.states[-1])
    # the gripper lags its mocap target: the kinematic plan executed open loop falls short and is not kept
    lagging = SimulatorPlanner(fetch, get_planner("casadi", fetch, simulate=False), tracker=open_loop)
    res = lagging.plan(start, fam.task(0), seed=0)
    assert not res.success and "does not reach the goal" in res.reason


def test_oracle_certificate_of_the_training_tasks_separates_oracle_from_naive_swing(reacher):
    """End to end on Reacher: simulator-replayed oracles of tasks 0..3 train a certificate; on tasks 4..9
    the oracle's trajectories pass it and the straight joint-space swing (which hits the stacks) is flagged."""
    from certify.certificates.training import train_certificate
    from certify.envs.reacher import JointSwingPolicy
    from certify.simulator_rollout import rollout_any
    from verifiers.empirical import check

    fam = reacher.family()
    planner = get_planner("casadi", reacher, simulate=True)
    train, _ = plan_tasks(planner, reacher, fam.train_indices, episodes=1, seed=0)
    test, _ = plan_tasks(planner, reacher, fam.test_indices, episodes=1, seed=1)
    assert train.solved.all() and len(train) == 4 and test.solved.all() and len(test) == 6
    cert, _ = train_certificate(train, fam, model="mlp", seed=0)
    oracle = check(cert, test, fam)
    naive = check(cert, rollout_any(reacher, JointSwingPolicy(reacher), fam.test_indices, seed=1), fam)
    assert all(t.passed for t in oracle.tasks)
    mean = lambda r: np.mean([t.violation_pct for t in r.tasks])  # noqa: E731
    assert mean(naive) > mean(oracle) + 5.0
