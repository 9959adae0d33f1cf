"""Definition 3.2 in one module: the pairing, margins and levels shared by training, checking and verification."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from test_checker import TableCertificate  # a certificate given by its values at every state

from certify.certificates.models import PARAMETERIZATIONS
from certify.certificates.training import count_training_violations
from certify.conditions import (
    MarginRule,
    boundary_pairs,
    episode_numbers,
    episode_ranks,
    level,
    level_gap,
    pair_by_episode,
    structured_value,
)
from certify.trajectories import Trajectory, TrajectorySet
from verifiers.bounds import compile_network, evaluate
from verifiers.empirical import check


class Family:
    def split(self, i):
        return "train" if i < 2 else "test"

    def horizon(self, i):
        return 80 + 10 * i


@st.composite
def trajectory_sets(draw, recorded: bool | None = None):
    """Random sets: tasks 0..3, a few episodes each (some missing), random goal masks, random C values."""
    rows = draw(st.lists(st.tuples(st.integers(0, 3), st.integers(0, 4), st.integers(1, 6)), min_size=0,
                         max_size=12, unique_by=lambda r: (r[0], r[1])))
    rows = draw(st.permutations(rows))
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    trajs = [Trajectory(rng.normal(size=(n, 2)), rng.normal(size=(n - 1, 1)), i, True, rng.random(n) < 0.3)
             for i, _, n in rows]
    use = draw(st.booleans()) if recorded is None else recorded
    meta = {"episode_of": [e for _, e, _ in rows]} if use else {}
    ts = TrajectorySet.from_trajectories(trajs, meta, 2, 1)
    return ts, rng.random(len(ts.states))


def brute_pairs(task, episode):
    return sorted((a, b) for b in range(len(task)) for a in range(len(task))
                  if task[b] >= 1 and task[a] == task[b] - 1 and episode[a] == episode[b])


@given(trajectory_sets())
@settings(max_examples=60, deadline=None)
def test_pairing_by_episode_is_the_brute_force_pairing(data):
    ts, _ = data
    episode = episode_numbers(ts)
    src, dst = pair_by_episode(ts.task_index, episode)
    assert sorted(zip(src.tolist(), dst.tolist(), strict=True)) == brute_pairs(ts.task_index, episode)
    p = boundary_pairs(ts)
    assert np.array_equal(p.last_state, ts.state_offsets[p.from_traj + 1] - 1)
    assert np.array_equal(p.first_state, ts.state_offsets[p.to_traj])


@given(trajectory_sets(recorded=True))
@settings(max_examples=40, deadline=None)
def test_recorded_episodes_win_over_ranks_and_follow_a_subset(data):
    ts, _ = data
    assert np.array_equal(episode_numbers(ts), np.asarray(ts.meta["episode_of"], dtype=np.int64).reshape(-1))
    keep = np.flatnonzero(np.arange(len(ts)) % 2 == 0)
    sub = ts.select(keep)
    assert np.array_equal(episode_numbers(sub), episode_numbers(ts)[keep])


def test_an_invalid_record_falls_back_to_ranks():
    t = [Trajectory(np.zeros((2, 1)), np.zeros((1, 1)), i, True, np.zeros(2, bool)) for i in (0, 0, 1)]
    for bad in ([0, 1], [0, 0, 0], [0, -1, 0], [0, True, 0], "01"):
        ts = TrajectorySet.from_trajectories(t, {"episode_of": bad}, 1, 1)
        assert episode_numbers(ts).tolist() == episode_ranks(ts.task_index).tolist() == [0, 1, 0]
    ts = TrajectorySet.from_trajectories(t, {"episode_of": [3, 5, 5]}, 1, 1)
    assert episode_numbers(ts).tolist() == [3, 5, 5]
    assert boundary_pairs(ts).from_traj.tolist() == [1]  # task 1 episode 5 follows task 0 episode 5, not rank 0


@given(trajectory_sets())
@settings(max_examples=60, deadline=None)
def test_training_counts_what_the_checker_counts(data):
    ts, values = data
    cert = TableCertificate(values, Family())
    r = check(cert, ts, Family())
    assert count_training_violations(cert, ts) == r.count(2) + r.count(3)


@given(st.lists(st.floats(-30, 30), min_size=1, max_size=20), st.integers(0, 500))
@settings(max_examples=60, deadline=None)
def test_structured_head_layers_equal_the_transform_within_the_levels(out, i):
    par = PARAMETERIZATIONS["structured"]
    x = torch.tensor(out, dtype=torch.float64)
    c = par.transform(x, torch.full_like(x, i, dtype=torch.int64), MarginRule())
    head = evaluate(compile_network(par.head(i)), x[:, None])[:, 0]
    torch.testing.assert_close(head, c, rtol=1e-12, atol=1e-15)
    lo, hi = par.value_range(np.full(len(out), i))
    assert np.all((c.numpy() > lo) & (c.numpy() < hi))
    assert PARAMETERIZATIONS["paper"].value_range(np.array([i])) is None


@given(st.integers(0, 10_000))
def test_levels_gaps_and_eps_agree_across_array_libraries(i):
    assert level_gap(float(i)) == pytest.approx(level(float(i)) - level(float(i + 1)), rel=1e-9)
    t = torch.tensor([float(i)], dtype=torch.float64)
    assert float(level_gap(t)) == MarginRule.level_gap(i) and float(level(t)) == MarginRule.level(i)
    assert structured_value(0.0, float(i)) == MarginRule.level(i + 1)
    assert MarginRule(1.0, deadline=False).eps(i, 100) == MarginRule.level_gap(i) * (1 / 100)  # sound, f = 1
    assert MarginRule(fraction=0.25).eps(i, 100) == MarginRule.level_gap(i) * (0.25 / 100)
    assert MarginRule().eps(i, 100) == MarginRule.level_gap(i) * (0.05 / 100)  # the default: deadline, f = 0.05
