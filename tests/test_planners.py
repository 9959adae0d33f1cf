"""Oracle planners: replay-verified solutions, clear failures, seeding, the adapter's constraints, the CLI."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from certify.arrays import NUMPY
from certify.cli import main
from certify.envs.base import EnvModel
from certify.envs.spec import EnvSpec, registry
from certify.errors import UnknownNameError
from certify.tasks import BoxRegion, TaskFamily, UniformBox, start_states
from certify.trajectories import TrajectorySet
from planners import get_planner, plan_tasks, planner_names, verify_plan
from planners.adapter import PlanningAdapter, adapter_for
from planners.base import Candidate, Planner, SearchOutcome
from planners.scalar import scalar_step


@pytest.fixture(scope="module")
def casadi(parking):
    return get_planner("casadi", parking)


@pytest.fixture(scope="module")
def ompl(parking):
    return get_planner("ompl", parking, time_limit=60.0)


def assert_solves(model, task, start, traj):
    """The trajectory starts at ``start``, replays exactly, never violates, ends in the goal within the horizon."""
    assert traj is not None and traj.solved
    np.testing.assert_array_equal(traj.states[0], start)
    s = traj.states[0]
    for k, a in enumerate(traj.actions):  # bit-for-bit the environment's own stepping
        s = model.step(s, a)
        np.testing.assert_array_equal(traj.states[k + 1], s)
    assert not model.violates(traj.states).any()
    assert bool(task.goal.contains(traj.states[-1]))
    assert not task.goal.contains(traj.states[:-1]).any()  # cut at goal entry
    assert traj.n_transitions <= task.horizon
    np.testing.assert_array_equal(traj.goal_mask, task.goal.contains(traj.states))
    assert np.all(np.abs(traj.actions) <= 1.0)


def bad_tasks(family):
    t0 = family.task(0)
    goal_in_car = replace(t0, goal=replace(t0.goal, center=(10.0, 0.0, 0.0, 0.0)))  # the front parked car
    too_short = replace(t0, horizon=5)  # 12 m in 0.5 s from standstill
    return goal_in_car, too_short


# --- the planners solve tasks ------------------------------------------------------------------
@pytest.mark.parametrize("task_index", [0, 7])
def test_casadi_solves_with_replayed_trajectory(parking, parking_family, casadi, task_index):
    task = parking_family.task(task_index)
    for e, start in enumerate(start_states(parking_family, [task_index], 2, seed=3)):
        res = casadi.plan(start, task, seed=e)
        assert res.success, res.reason
        assert res.reason == "" and res.time_s > 0
        assert_solves(parking, task, start, res.trajectory)
        assert res.info["attempts"][0]["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def test_casadi_straight_line_warm_start_also_solves(parking, parking_family):
    planner = get_planner("casadi", parking, warm_start="straight")
    task = parking_family.task(1)
    start = start_states(parking_family, [1], 1, seed=0)[0]
    res = planner.plan(start, task)
    assert res.success, res.reason
    assert res.info["warm_start"] == "straight"
    assert_solves(parking, task, start, res.trajectory)


def test_ompl_solves_with_replayed_trajectory(parking, parking_family, ompl):
    task = parking_family.task(1)
    start = start_states(parking_family, [1], 1, seed=5)[0]
    res = ompl.plan(start, task, seed=2)
    assert res.success, res.reason
    assert_solves(parking, task, start, res.trajectory)
    assert res.info["propagations"] > 0 and res.info["exact_checks"] <= res.info["validity_checks"]


def test_chained_planner_refines_the_rrt_plan(parking, parking_family):
    planner = get_planner("ompl+casadi", parking, time_limit=60.0)
    task = parking_family.task(0)
    start = start_states(parking_family, [0], 1, seed=0)[0]
    res = planner.plan(start, task, seed=1)
    assert res.success, res.reason
    assert res.info["stage"] in ("casadi", "ompl")
    assert_solves(parking, task, start, res.trajectory)


# --- seeding --------------------------------------------------------------------------------------
def test_same_seed_same_trajectory(parking, parking_family, ompl, casadi):
    task = parking_family.task(0)
    start = start_states(parking_family, [0], 1, seed=1)[0]
    a, b = ompl.plan(start, task, seed=11), ompl.plan(start, task, seed=11)
    assert a.success and b.success
    np.testing.assert_array_equal(a.trajectory.actions, b.trajectory.actions)
    np.testing.assert_array_equal(a.trajectory.states, b.trajectory.states)
    c = ompl.plan(start, task, seed=12)
    assert c.success
    assert c.trajectory.actions.shape != a.trajectory.actions.shape or \
        not np.array_equal(c.trajectory.actions, a.trajectory.actions)
    x, y = casadi.plan(start, task, seed=0), get_planner("casadi", parking).plan(start, task, seed=0)
    np.testing.assert_array_equal(x.trajectory.states, y.trajectory.states)


# --- clear failures ---------------------------------------------------------------------------------
def test_infeasible_tasks_fail_with_a_reason(parking, parking_family, casadi):
    goal_in_car, too_short = bad_tasks(parking_family)
    start = start_states(parking_family, [0], 1, seed=0)[0]
    for task in (goal_in_car, too_short):
        res = casadi.plan(start, task)
        assert not res.success and res.trajectory is None
        assert "IPOPT found no feasible plan" in res.reason and "Infeasible" in res.reason
    ompl = get_planner("ompl", parking, time_limit=0.5)
    res = ompl.plan(start, goal_in_car)
    assert not res.success and "inside an obstacle" in res.reason
    res = ompl.plan(start, too_short)
    assert not res.success and res.trajectory is None and "no exact solution within 0.5 s" in res.reason


def test_start_in_collision_fails(parking, parking_family, casadi):
    task = parking_family.task(0)
    res = casadi.plan(np.array([-10.0, 0.0, 0.0, 0.0]), task)  # on the rear parked car
    assert not res.success and "start state violates" in res.reason


class _Scripted(Planner):
    """A fake planner proposing given action sequences (tests the verification gate)."""

    name = "scripted"

    def __init__(self, model, candidates):
        super().__init__(model, {})
        self._candidates = candidates

    def _search(self, start, task, seed):
        return SearchOutcome([Candidate(np.asarray(a, float)) for a in self._candidates])


def test_unverified_candidates_are_never_returned(parking, parking_family):
    task = parking_family.task(0)
    start = start_states(parking_family, [0], 1, seed=0)[0]
    into_curb = np.tile([1.0, -1.0], (60, 1))  # full throttle, hard right: hits the curb or the parked car
    stand_still = np.zeros((30, 2))
    res = _Scripted(parking, [into_curb, stand_still]).plan(start, task)
    assert not res.success and res.trajectory is None
    assert "violates the constraints at step" in res.reason and "does not reach the goal" in res.reason
    good = get_planner("casadi", parking).plan(start, task).trajectory.actions
    res = _Scripted(parking, [into_curb, np.vstack([good, np.zeros((5, 2))])]).plan(start, task)
    assert res.success and res.info["candidate"] == 1
    assert res.trajectory.n_transitions == len(good)  # cut at goal entry
    assert_solves(parking, task, start, res.trajectory)


def test_casadi_retries_longer_plans_when_replay_fails(parking, parking_family, monkeypatch):
    planner = get_planner("casadi", parking, attempts=3)
    tried = []

    def standing_still(start, task, n, guess_actions=None, guess_states=None):
        tried.append(n)
        return np.zeros((n, 2)), {"status": "Solve_Succeeded", "steps": n, "iterations": 0}

    monkeypatch.setattr(planner, "solve", standing_still)
    task = parking_family.task(0)
    res = planner.plan(start_states(parking_family, [0], 1, seed=0)[0], task)
    assert not res.success and res.trajectory is None
    assert "failed replay verification" in res.reason and "does not reach the goal" in res.reason
    assert len(tried) == 3 and tried == sorted(tried) and tried[-1] <= task.horizon


def test_verify_plan_rejects_plans_beyond_the_horizon(parking, parking_family):
    task = parking_family.task(0)
    start = start_states(parking_family, [0], 1, seed=0)[0]
    good = get_planner("casadi", parking).plan(start, task).trajectory.actions
    assert verify_plan(parking, start, good, task).ok
    check = verify_plan(parking, start, good, replace(task, horizon=len(good) - 1))
    assert not check.ok and "beyond the horizon" in check.reason


# --- the adapter: constraints are conservative, the fast validity test is sound ---------------------
def test_parking_constraints_are_conservative(parking):
    import casadi as ca

    adapter = adapter_for(parking)
    x = ca.SX.sym("x", 4)
    g = ca.Function("g", [x], [ca.vertcat(*adapter.constraints(x))])
    rng = np.random.default_rng(0)
    states = np.column_stack([rng.uniform(-16, 16, 4000), rng.uniform(-1.5, 6, 4000),
                              rng.uniform(-np.pi, np.pi, 4000), np.zeros(4000)])
    values = np.asarray(g.map(len(states))(states.T))
    feasible = np.all(values >= 0, axis=0)
    assert 200 < feasible.sum() < len(states)  # the sample tests both sides
    assert not parking.violates(states[feasible]).any()
    sure = np.array([adapter.certainly_valid(s) for s in states])
    assert sure.sum() > 200
    assert not parking.violates(states[sure]).any()  # sound
    np.testing.assert_array_equal(sure, ~parking.violates(states))  # and tight (separating axes, 1e-9 clearance)


def test_scalar_dynamics_match_numpy_or_are_refused(parking, parking_family):
    lo, hi = adapter_for(parking).state_bounds(np.array([-20.0, 2.5, 0.0, 0.0]), parking_family.task(4))
    step = scalar_step(parking, lo, hi)
    assert step is not None
    rng = np.random.default_rng(1)
    for s, a in zip(rng.uniform(lo, hi, (50, 4)), rng.uniform(-1, 1, (50, 2)), strict=True):
        np.testing.assert_allclose(step(s.tolist(), a.tolist()), parking.step(s, a), rtol=0, atol=1e-12)

    class ArrayOnly(_PointMass):
        def step(self, state, action, xp=NUMPY):  # numpy only: ellipsis indexing
            pos, vel = state[..., :2], state[..., 2:]
            return np.concatenate([pos + self.dt * vel, vel + self.dt * np.asarray(action)], axis=-1)

    assert scalar_step(ArrayOnly(), -np.ones(4), np.ones(4)) is None
    planner = get_planner("ompl", ArrayOnly(), time_limit=0.3)
    res = planner.plan(np.zeros(4), ArrayOnly().family().task(0), seed=0)
    assert res.info["dynamics"] == "numpy"  # fell back to the numpy step


def test_unregistered_models_get_the_generic_adapter(parking):
    class Other:
        name = "no-such-env"

    adapter = adapter_for(Other())
    assert type(adapter) is PlanningAdapter and adapter.constraints(None) == []


class _PointMass(EnvModel):
    """A toy double integrator in the plane with a wall at x = 3: planners must plug it in without parking code."""

    name = "toy-point-mass"
    env_id = "none"
    state_dim, action_dim, dt = 4, 2, 0.1
    action_low, action_high = -np.ones(2), np.ones(2)

    def step(self, state, action, xp=NUMPY):
        x, y, vx, vy = xp.unstack(state)
        ax, ay = xp.unstack(action)
        return xp.stack([x + vx * self.dt, y + vy * self.dt, vx + ax * self.dt, vy + ay * self.dt])

    def violates(self, states):
        return np.asarray(states)[..., 0] >= 3.0

    def observe(self, states):
        return np.asarray(states, np.float32)

    def family(self):
        goal = BoxRegion(center=(2.0, 1.0, 0.0, 0.0), half_width=(0.2, 0.2, 0.3, 0.3))
        return TaskFamily("toy", goal, UniformBox((0.0, 0.0, 0.0, 0.0), (0.1, 0.1, 0.0, 0.0)),
                          lambda g: g, lambda e: e, lambda i: 60, 1, 2)


class _WallAdapter(PlanningAdapter):
    """The toy's wall as an optimizer constraint (x <= 2.9)."""

    def constraints(self, state):
        return [2.9 - state[0]]


@pytest.mark.parametrize("name", ["casadi", "ompl"])
def test_a_new_environment_plugs_in_through_an_adapter(name, monkeypatch):
    monkeypatch.setitem(registry, _PointMass.name, EnvSpec(_PointMass.name, _PointMass.env_id, _PointMass,
                                                           adapter=_WallAdapter))
    toy = _PointMass()
    assert isinstance(adapter_for(toy), _WallAdapter)
    planner = get_planner(name, toy, **({"time_limit": 30.0} if name == "ompl" else {}))
    ts, results = plan_tasks(planner, toy, [0], episodes=2, seed=0)
    assert len(ts) == 2, [r.result.reason for r in results]
    for r in results:
        assert_solves(toy, toy.family().task(0), r.start, r.result.trajectory)


# --- registry and batch planning ------------------------------------------------------------------------
def test_registry(parking):
    assert {"casadi", "ompl", "ompl+casadi"} <= set(planner_names())
    with pytest.raises(UnknownNameError, match="unknown planner"):
        get_planner("nope", parking)
    with pytest.raises(TypeError, match="known: "):
        get_planner("casadi", parking, bogus=1)
    with pytest.raises(ValueError, match="warm_start"):
        get_planner("casadi", parking, warm_start="magic")


def test_importing_planners_loads_neither_casadi_nor_ompl():
    code = "import sys, planners, planners.registry; print('casadi' in sys.modules, 'ompl' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


def test_plan_tasks_uses_the_agents_start_states(parking, parking_family, casadi, tmp_path):
    ts, results = plan_tasks(casadi, parking, [0, 2], episodes=2, seed=4)
    np.testing.assert_array_equal(np.array([r.start for r in results]), start_states(parking_family, [0, 2], 2, seed=4))
    assert [(r.task_index, r.episode) for r in results] == [(0, 0), (0, 1), (2, 0), (2, 1)]
    assert len(ts) == 4 and ts.solved.all() and list(ts.task_index) == [0, 0, 2, 2]
    assert ts.meta["planner"] == "casadi" and ts.meta["settings"]["warm_start"] == "policy"
    assert ts.meta["unsolved"] == [] and ts.meta["seed"] == 4
    for traj, r in zip(ts, results, strict=True):
        np.testing.assert_array_equal(traj.states[0], r.start)
    loaded = TrajectorySet.load(ts.save(tmp_path / "oracle.npz"))
    np.testing.assert_array_equal(loaded.states, ts.states)


# --- command line -------------------------------------------------------------------------------------
def test_cli_plan_writes_the_oracle_set(tmp_path, capsys):
    out = tmp_path / "oracle.npz"
    assert main(["plan", "--env", "parking", "--planner", "casadi", "--tasks", "0,3", "--seed", "2",
                 "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "solved 2/2" in text
    ts = TrajectorySet.load(out)
    assert list(ts.task_index) == [0, 3] and ts.meta["planner"] == "casadi"


def test_cli_plan_exit_status_1_when_unsolved(tmp_path, capsys):
    out = tmp_path / "oracle.npz"
    # 5 steps cannot reach the goal: IPOPT proves it infeasible quickly
    status = main(["plan", "--planner", "casadi", "--tasks", "0", "--set", "warm_start=straight",
                   "--set", "steps=5", "--set", "attempts=1", "-o", str(out)])
    assert status == 1
    text = capsys.readouterr().out
    assert "unsolved (left out): task 0 episode 0" in text
    ts = TrajectorySet.load(out)
    assert len(ts) == 0 and ts.meta["unsolved"][0]["task_index"] == 0


@pytest.mark.parametrize("args", [
    ["plan", "--tasks", "x"],
    ["plan", "--planner", "nope"],
    ["plan", "--env", "nope"],
    ["plan", "--set", "bogus=1"],
    ["plan", "--set", "novalue"],
    ["plan", "--episodes", "0"],
])
def test_cli_plan_bad_input_exits_2(args, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("certify: error:") and len(err.strip().splitlines()) == 1


# --- the full family (slow) ------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("name", ["casadi", "ompl"])
def test_every_task_solved_from_several_starts(parking, parking_family, name):
    planner = get_planner(name, parking)
    ts, results = plan_tasks(planner, parking, range(20), episodes=2, seed=0)
    failed = [(r.task_index, r.episode, r.result.reason) for r in results if not r.result.success]
    assert not failed
    for r in results:
        assert_solves(parking, parking_family.task(r.task_index), r.start, r.result.trajectory)
