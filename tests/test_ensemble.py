"""Ensemble certificates: V is the mean of members trained with other seeds on the same data."""

import numpy as np
import pytest
import torch

from certify.certificates import load_certificate, train_certificate
from certify.certificates.networks import MLPNet, merge_mlps
from certify.certificates.training import ensemble, member_seed
from certify.conditions import top_level
from certify.errors import InvalidValueError
from certify.policies import ParkingPathFollower
from certify.rollout import rollout
from verifiers.bounds import compile_network, evaluate
from verifiers.empirical import check

FAST = {"min_steps": 20, "max_steps": 3000}


@pytest.fixture(scope="module")
def train_set(parking):
    return rollout(parking, ParkingPathFollower(parking), range(5), episodes=2, seed=0)


@pytest.fixture(scope="module", params=["structured", "togo"])
def members(request, train_set, parking_family):
    certs = [train_certificate(train_set, parking_family, model="mlp", param=request.param,
                               seed=member_seed(0, k), **FAST)[0] for k in range(3)]
    merged, logs = ensemble(certs[0], train_set, parking_family, 3, seed=0, **FAST)
    return certs, merged, logs


def test_merged_mlp_gives_each_members_output():
    torch.manual_seed(0)
    nets = [MLPNet(5, 8, 2, "relu") for _ in range(3)]
    merged = merge_mlps(nets)
    assert merged.outputs == 3
    x = torch.randn(50, 5)
    with torch.no_grad():
        torch.testing.assert_close(merged(x), torch.stack([n(x) for n in nets], dim=1))
    with pytest.raises(ValueError, match="one shape"):
        merge_mlps([MLPNet(5, 8, 2), MLPNet(5, 4, 2)])


def test_ensemble_is_the_members_mean_and_keeps_the_training_conditions(members, train_set, parking_family):
    certs, merged, logs = members
    assert len(logs) == 2 and merged.training["members"]["count"] == 3
    assert merged.training["members"]["seeds"][0] == 0
    # C is affine in V between the levels, so the mean of the members' C is the ensemble's C
    c = merged.values(train_set)
    np.testing.assert_allclose(c, np.mean([m.values(train_set) for m in certs], axis=0), rtol=1e-6, atol=1e-9)
    # every member has zero training violations, so the mean has none (conditions linear in V)
    assert all(v == 0 for v in merged.training["members"]["violations"])
    assert merged.training["log"]["violations"] == 0
    assert check(merged, train_set, parking_family).n_violations == 0


def test_ensemble_keeps_the_levels_and_the_lift(members, train_set):
    _, merged, _ = members
    s = train_set.states[:9]
    for i in (0, 6, 19):
        lifted = merged.values_at(s, i, unsafe=np.ones(len(s), bool))
        assert np.all(lifted == top_level(np.array([i])))
        v = merged.values_at(s, i, unsafe=np.zeros(len(s), bool))
        lo, hi = merged.bounds(np.array([i]))
        assert np.all((v > lo) & (v < hi))


def test_ensemble_file_round_trip_and_boundable_head(members, train_set, tmp_path):
    _, merged, _ = members
    loaded = load_certificate(merged.save(tmp_path / "e.pt"))
    assert loaded.network.outputs == 3
    np.testing.assert_array_equal(loaded.values(train_set), merged.values(train_set))
    s = train_set.states[:15]
    for i in (0, 7):
        ops = compile_network(loaded.head_layers(i))
        with torch.no_grad():
            head = evaluate(ops, torch.as_tensor(loaded.input_map(i)(s)))[:, 0].numpy()
        np.testing.assert_allclose(head, loaded.values_at(s, i, reach_avoid=False), rtol=1e-6, atol=1e-9)


def test_one_member_is_the_certificate_itself(train_set, parking_family):
    cert, _ = train_certificate(train_set, parking_family, model="mlp", seed=0, **FAST)
    same, logs = ensemble(cert, train_set, parking_family, 1, seed=0, **FAST)
    assert same is cert and logs == []
    with pytest.raises(InvalidValueError, match="at least one member"):
        ensemble(cert, train_set, parking_family, 0)


def test_lstm_ensembles_are_refused(train_set, parking_family):
    cert, _ = train_certificate(train_set, parking_family, model="lstm", seed=0, min_steps=0, max_steps=3)
    with pytest.raises(InvalidValueError, match="ensembles are of MLP"):
        ensemble(cert, train_set, parking_family, 2)
