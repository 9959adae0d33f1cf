"""The ``togo`` (time-to-go) parameterization: a structured certificate whose progress is g(s) / N_i."""

import numpy as np
import pytest
import torch

from certify.certificates import load_certificate, train_certificate
from certify.certificates.features import goal_centred
from certify.certificates.models import PARAMETERIZATIONS, TOGO_UNIT
from certify.conditions import DELTA, MarginRule, structured_range, top_level
from certify.policies import ParkingPathFollower
from certify.rollout import rollout
from verifiers.bounds import compile_network, evaluate
from verifiers.empirical import check

FAST = {"min_steps": 20, "max_steps": 3000}


@pytest.fixture(scope="module")
def train_set(parking):
    return rollout(parking, ParkingPathFollower(parking), range(5), episodes=2, seed=0)


@pytest.fixture(scope="module")
def togo(train_set, parking_family):
    cert, log = train_certificate(train_set, parking_family, model="mlp", param="togo", seed=0, **FAST)
    assert log.converged and log.violations == 0  # decrease and deadline, counted as the checker counts
    return cert


def test_togo_is_a_relu_net_over_goal_centred_coordinates(togo, train_set, parking_family):
    assert togo.kind == "togo-mlp" and togo.network.activation == "relu"
    assert togo.features.goal_centred and not togo.features.use_relative and not togo.features.use_index
    assert togo.margins == MarginRule() and togo.margins.deadline  # the default rule
    # the same state relative to the goal gets the same time-to-go g in every task (g = V N_i below the clamp)
    s = train_set.states[:20]
    for i, j in [(0, 7), (3, 19)]:
        vi = (togo.values_at(s, i) - 1 / (2 + i)) * (1 + i) * (2 + i)
        vj = (togo.values_at(s, j) - 1 / (2 + j)) * (1 + j) * (2 + j)
        gi, gj = (vi - DELTA) / (1 - 2 * DELTA) * parking_family.horizon(i), \
            (vj - DELTA) / (1 - 2 * DELTA) * parking_family.horizon(j)
        below = (gi < parking_family.horizon(i) - 1e-6) & (gj < parking_family.horizon(j) - 1e-6)
        assert below.any()
        np.testing.assert_allclose(gi[below], gj[below], rtol=1e-9)


def test_goal_centred_wraps_angles(parking_family):
    goal = parking_family.task(0).goal
    s = np.array([[1.0, 2.0, 3.0 * np.pi, 0.5]])
    out = goal_centred(s, goal)
    assert -np.pi <= out[0, 2] <= np.pi and np.isclose(np.cos(out[0, 2]), np.cos(3 * np.pi - goal.center[2]))


def test_togo_bounds_and_lift_hold_for_unseen_tasks(togo, train_set):
    for i in (0, 4, 19, 100):
        c = togo.values_at(train_set.states, i, unsafe=np.zeros(len(train_set.states), bool))
        lo, hi = structured_range(np.array([i]))
        assert np.all((c > lo) & (c < hi))
        lifted = togo.values_at(train_set.states[:3], i, unsafe=np.ones(3, bool))
        assert np.all(lifted == top_level(np.array([i])))


@pytest.mark.parametrize("horizon", [20, 80, 270])
def test_togo_head_layers_match_the_transform(horizon):
    par = PARAMETERIZATIONS["togo"]
    out = np.linspace(-30, 30, 301)  # g from ~0 to 300 steps: both sides of the clamp at N_i
    x = torch.tensor(out, dtype=torch.float64)
    for i in (0, 3, 50):
        c = par.transform(x, torch.full_like(x, i, dtype=torch.int64), MarginRule(),
                          horizon=torch.full_like(x, float(horizon)))
        head = evaluate(compile_network(par.head(i, horizon)), x[:, None])[:, 0]
        torch.testing.assert_close(head, c, rtol=1e-12, atol=1e-15)
        g = TOGO_UNIT * torch.nn.functional.softplus(x)
        assert torch.all(c[g >= horizon] == c[g >= horizon][0])  # past the horizon V is at its top
    with pytest.raises(Exception, match="horizon"):
        par.transform(x, torch.zeros_like(x, dtype=torch.int64), MarginRule())


def test_togo_roundtrip_and_generalization(togo, parking, parking_family, tmp_path):
    togo.save(tmp_path / "t.pt")
    back = load_certificate(tmp_path / "t.pt")
    test = rollout(parking, ParkingPathFollower(parking), [5, 9, 14], episodes=1, seed=3)
    np.testing.assert_array_equal(back.values(test), togo.values(test))
    r = check(back, test, parking_family)
    # the path-follower's unseen tasks, farther away, are solved and certified (the structured default
    # over relative coordinates flags one of the three: the point of the parameterization)
    assert r.sound and r.deadline and r.certified.all() and r.violation_pct == 0.0


def test_togo_stall_and_loop_are_violations(togo, parking, parking_family):
    t = rollout(parking, ParkingPathFollower(parking), [6], episodes=1, seed=4)
    tr = t[0]
    # stall: every state repeated once
    stalled = np.repeat(tr.states, 2, axis=0)[:-1]
    vals = togo.values_at(stalled, 6)
    assert np.any(vals[1:] >= vals[:-1] - togo.eps(6))
    # loop: back to the start after half the way
    half = tr.states[: len(tr.states) // 2]
    loop = np.concatenate([half, half[::-1]])
    v = togo.values_at(loop, 6)
    assert np.any(v[1:] - v[:-1] > -togo.eps(6))
