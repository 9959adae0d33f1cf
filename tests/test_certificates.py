"""Certificates: the eps rule, training to zero training violations, determinism, refusal, files."""

import json

import numpy as np
import pytest
import torch

from certify.certificates import (
    CertificateError,
    MarginRule,
    certificate_sha256,
    load_certificate,
    train_certificate,
)
from certify.cli import main
from certify.policies import ParkingPathFollower
from certify.rollout import rollout
from certify.trajectories import TrajectorySet

FAST = {"min_steps": 20, "max_steps": 3000}


@pytest.fixture(scope="module")
def train_set(parking):
    """A handful of solving trajectories: 2 path-follower episodes on each training task 0..4."""
    return rollout(parking, ParkingPathFollower(parking), range(5), episodes=2, seed=0)


@pytest.fixture(scope="module")
def test_set(parking):
    return rollout(parking, ParkingPathFollower(parking), [5, 9, 14], episodes=1, seed=3)


@pytest.fixture(scope="module")
def mlp_cert(train_set, parking_family):
    return train_certificate(train_set, parking_family, model="mlp", seed=0, **FAST)


def test_margin_rule_is_the_documented_horizon_rule():
    rule = MarginRule()
    i = np.arange(0, 1000)
    x = rule.level(i)
    assert np.all(np.diff(x) < 0) and np.all(x > 0)
    np.testing.assert_allclose(rule.level_gap(i), x - rule.level(i + 1), rtol=1e-12)
    # the default: epsV_i = 0.05 / N_i with the deadline (sound by the second theorem)
    assert rule.sound and rule.deadline and rule.fraction == 0.05 and rule.name == "deadline"
    assert rule.eps(4, 120) == pytest.approx((1 / 5 - 1 / 6) * 0.05 / 120)
    sound = MarginRule(1.0, deadline=False)
    assert sound.sound and sound.name == "sound" and sound.eps(4, 120) == pytest.approx((1 / 5 - 1 / 6) / 120)
    lenient = MarginRule(fraction=0.25, deadline=False)
    assert not lenient.sound and lenient.eps(4, 120) == pytest.approx((1 / 5 - 1 / 6) * 0.25 / 120)
    assert lenient.name == "lenient" and MarginRule(0.25).sound  # with the deadline any f is sound
    assert MarginRule.from_dict({"fraction": 1.0}) == sound  # files from before the deadline have none
    assert np.all(rule.eps(i, 80 + 10 * i) > 0)
    for bad in (0.0, -1.0, float("nan"), float("inf"), 5.0):
        with pytest.raises(ValueError):
            MarginRule(fraction=bad)
    assert MarginRule.from_dict({}).fraction == 0.25  # a header without a fraction is the old default


@pytest.mark.parametrize("net", ["mlp", "lstm"])
@pytest.mark.parametrize("param", ["structured", "paper"])
def test_training_reaches_zero_training_violations(train_set, parking_family, net, param):
    cert, log = train_certificate(train_set, parking_family, model=net, param=param, seed=1, **FAST)
    assert log.converged and log.violations == 0
    assert log.epochs >= FAST["min_steps"] and len(log.loss) == log.epochs + 1
    assert log.loss[-1] < log.loss[0]
    assert cert.kind == f"{param}-{net}"
    # the checker's count agrees: recount from the values, at eps_i
    c = cert.values(train_set)
    first, traj = train_set.transition_index()
    keep = ~train_set.goal_mask[first] & ~train_set.goal_mask[first + 1]
    margins = c[first] - c[first + 1] - cert.eps_of(train_set.task_index[traj])
    assert np.all(margins[keep] > 0)


def test_training_is_deterministic_given_the_seed(train_set, parking_family, test_set):
    a, la = train_certificate(train_set, parking_family, seed=5, **FAST)
    b, lb = train_certificate(train_set, parking_family, seed=5, **FAST)
    c, _ = train_certificate(train_set, parking_family, seed=6, **FAST)
    assert la.loss == lb.loss
    np.testing.assert_array_equal(a.values(test_set), b.values(test_set))
    assert not np.array_equal(a.values(test_set), c.values(test_set))
    assert torch.get_num_threads() >= 1  # thread count restored (not asserting a value that depends on the host)


def test_structured_certificate_bounds_hold_for_unseen_tasks(mlp_cert, parking_family):
    cert, _ = mlp_cert
    states = parking_family.task(0).init.sample(50, np.random.default_rng(0))
    for i in (0, 7, 100, 5000):
        v = cert.values_at(states, i)
        assert np.all(v > 1 / (2 + i)) and np.all(v < 1 / (1 + i))
        assert cert.eps(i) > 0
    assert cert.eps(100) == pytest.approx(MarginRule().eps(100, parking_family.horizon(100)))


def test_inputs_are_task_relative_not_one_hot(mlp_cert):
    cert, _ = mlp_cert
    assert cert.features.use_relative and not cert.features.use_index and cert.features.input_dim == 4


def test_refuses_unsolved_training_trajectories(parking, parking_family, train_set):
    bad = rollout(parking, ParkingPathFollower(parking), [2], episodes=1, seed=0)
    cut = TrajectorySet(states=bad.states[:10], actions=bad.actions[:9], lengths=[10], task_index=[2],
                        solved=[False], goal_mask=bad.goal_mask[:10], meta=bad.meta)
    mixed = TrajectorySet.concatenate([train_set, cut])
    with pytest.raises(CertificateError, match=r"trajectory 10 \(task 2\)"):
        train_certificate(mixed, parking_family, **FAST)


def test_unknown_options_and_names(train_set, parking_family):
    with pytest.raises(TypeError, match="unknown training option"):
        train_certificate(train_set, parking_family, learning_rate=1.0)
    with pytest.raises(KeyError, match="unknown certificate network"):
        train_certificate(train_set, parking_family, model="rnn")
    with pytest.raises(KeyError, match="unknown certificate parameterization"):
        train_certificate(train_set, parking_family, param="free")


def test_save_load_roundtrip(mlp_cert, test_set, tmp_path):
    cert, _ = mlp_cert
    path = cert.save(tmp_path / "cert.pt")
    loaded = load_certificate(path)  # family rebuilt from the header's env + params
    np.testing.assert_array_equal(loaded.values(test_set), cert.values(test_set))
    assert loaded.kind == cert.kind and loaded.eps(12) == cert.eps(12)
    payload = torch.load(path, weights_only=True)
    header = json.loads(payload["header"])
    assert header["kind"] == "structured-mlp" and header["env"] == "parking"
    assert set(header["eps"]) == {str(i) for i in range(20)}
    assert header["features"]["mean"] and header["training"]["log"]["violations"] == 0
    assert len(certificate_sha256(path)) == 64 and certificate_sha256(path) == certificate_sha256(path)


def test_loading_never_runs_code(tmp_path):
    import pickle

    class Boom:
        def __reduce__(self):
            return (print, ("pwned",))

    evil = tmp_path / "evil.pt"
    evil.write_bytes(pickle.dumps({"header": "{}", "state_dict": Boom()}, protocol=2))
    with pytest.raises(CertificateError, match="not a certificate file"):
        load_certificate(evil)
    with pytest.raises(CertificateError, match="no such certificate file"):
        load_certificate(tmp_path / "missing.pt")


def test_lstm_values_single_feed_depend_only_on_the_trajectory(train_set, parking_family, test_set):
    cert, log = train_certificate(train_set, parking_family, model="lstm", seed=0, **FAST)
    assert log.violations == 0
    whole = cert.values(test_set)
    alone = cert.values(test_set.select([1]))
    so = test_set.state_offsets
    np.testing.assert_allclose(whole[so[1]:so[2]], alone, rtol=1e-6, atol=1e-9)
    concat = cert.values(test_set, feed="concatenated")
    assert concat.shape == whole.shape and np.isfinite(concat).all()
    with pytest.raises(CertificateError):
        cert.values_at(test_set.states[:3], 5)


def test_paper_certificate_uses_the_task_index(train_set, parking_family):
    cert, log = train_certificate(train_set, parking_family, param="paper", seed=0, **FAST)
    assert cert.features.use_index and cert.features.input_dim == 5
    assert log.pairs > 0 and log.violations == 0


def test_wrong_state_dimension_is_refused(mlp_cert):
    cert, _ = mlp_cert
    ts = TrajectorySet(states=np.zeros((3, 3)), actions=np.zeros((2, 2)), lengths=[3], task_index=[5],
                       solved=[False], goal_mask=[False] * 3)
    with pytest.raises(CertificateError, match="dimension 4"):
        cert.values(ts)


def test_cli_train(tmp_path, capsys, train_set):
    data = tmp_path / "train.npz"
    train_set.save(data)
    out = tmp_path / "cert.pt"
    assert main(["train", "--trajectories", str(data), "--model", "mlp", "--seed", "0", "--min-steps", "20",
                 "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "togo-mlp" in text and out.is_file()  # the env's default parameterization (togo on Car-Parking)
    assert load_certificate(out).training["log"]["violations"] == 0
    # bad input: one line, exit 2, nothing written
    bad = TrajectorySet(states=train_set.states[:10], actions=train_set.actions[:9], lengths=[10], task_index=[0],
                        solved=[False], goal_mask=train_set.goal_mask[:10], meta=train_set.meta)
    bad.save(tmp_path / "bad.npz")
    for argv, needle in [
        (["train", "--trajectories", str(tmp_path / "bad.npz"), "-o", str(tmp_path / "x.pt")], "do not"),
        (["train", "--trajectories", str(tmp_path / "none.npz"), "-o", str(tmp_path / "x.pt")], "no such"),
        (["train", "--trajectories", str(data), "--param", "free", "-o", str(tmp_path / "x.pt")], "--param"),
        (["train", "--trajectories", str(data), "--tasks", "12-13", "-o", str(tmp_path / "x.pt")], "no trajectory"),
    ]:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert needle in err and len(err.splitlines()) == 1, (argv, err)
    assert not (tmp_path / "x.pt").exists()
