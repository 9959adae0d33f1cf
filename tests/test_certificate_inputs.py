"""Which state coordinates a certificate reads (``FeatureMap.inputs``, the family's ``progress_coordinates``)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import certify
from certify.certificates import load_certificate, train_certificate
from certify.certificates.features import FeatureMap, check_inputs
from certify.certificates.training import TrainingConfig
from certify.errors import InvalidValueError
from certify.policies import ParkingPathFollower
from certify.rollout import rollout
from verifiers.empirical import check

FAST = {"min_steps": 20, "max_steps": 2000}


class _KinematicGreedy:
    """Fetch's greedy reach on the kinematic model's state (a = clip((g - p) / 0.05)): trajectories without MuJoCo."""

    observes_task = True

    def __init__(self, family):
        self.family = family

    def __call__(self, obs, steps, tasks):
        goals = np.stack([self.family.task(int(i)).goal.center[:3] for i in tasks])
        a = np.zeros((len(obs), 4))
        a[:, :3] = np.clip((goals - np.asarray(obs, float)[:, :3]) / 0.05, -1.0, 1.0)
        return a


@pytest.fixture(scope="module")
def fetch():
    return certify.make_model("fetch")


@pytest.fixture(scope="module")
def fetch_cert(fetch):
    family = fetch.family()
    ts = rollout(fetch, _KinematicGreedy(family), family.train_indices, episodes=2, seed=0)
    assert ts.solved.all()
    cert, log = train_certificate(ts, family, model="mlp", param="structured", seed=0, **FAST)
    assert log.violations == 0
    return cert, ts


def test_fetch_certificates_read_the_gripper_position_only(fetch, fetch_cert):
    cert, _ = fetch_cert
    assert fetch.family().progress_coordinates == (0, 1, 2)
    assert cert.features.inputs == (0, 1, 2) and cert.features.input_dim == 3


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-0.2, 0.2), min_size=3, max_size=3), st.integers(0, 9))
def test_fetch_certificate_values_do_not_depend_on_velocity(fetch_cert, velocity, task):
    cert, ts = fetch_cert
    s = ts.states[:12].copy()
    moved = s.copy()
    moved[:, 5:8] = velocity
    np.testing.assert_array_equal(cert.values_at(s, task), cert.values_at(moved, task))


def test_inputs_survive_save_and_load(fetch_cert, tmp_path):
    cert, ts = fetch_cert
    loaded = load_certificate(cert.save(tmp_path / "c.pt"))
    assert loaded.features.inputs == (0, 1, 2)
    np.testing.assert_array_equal(loaded.values(ts), cert.values(ts))
    assert check(loaded, ts, loaded.family).n_violations == 0


def test_input_map_selects_the_same_columns_as_the_features(fetch_cert):
    cert, ts = fetch_cert
    s = ts.states[:7]
    np.testing.assert_allclose(cert.input_map(2)(s), cert.features(s, np.full(7, 2), cert.family), rtol=1e-6)


def test_parking_reads_every_coordinate_and_all_overrides_the_family(parking, parking_family, fetch):
    assert parking_family.progress_coordinates is None
    ts = rollout(parking, ParkingPathFollower(parking), [0], episodes=1, seed=0)
    tasks = np.repeat(ts.task_index, ts.lengths)
    assert FeatureMap.fit(ts.states, tasks, parking_family).inputs is None
    fam = fetch.family()
    fts = rollout(fetch, _KinematicGreedy(fam), [0], episodes=1, seed=0)
    ftasks = np.repeat(fts.task_index, fts.lengths)
    assert FeatureMap.fit(fts.states, ftasks, fam, inputs=None).input_dim == 8
    assert TrainingConfig.from_kwargs(inputs="all").inputs == "all"
    assert TrainingConfig.from_kwargs(inputs=[2, 0]).inputs == (2, 0)


def test_old_feature_maps_read_every_coordinate():
    d = {"state_dim": 4, "use_relative": True, "use_index": False, "mean": [0.0] * 4, "scale": [1.0] * 4}
    fm = FeatureMap.from_dict(d)
    assert fm.inputs is None and fm.input_dim == 4
    assert FeatureMap.from_dict(fm.to_dict()) == fm
    sel = FeatureMap(4, True, False, (0.0,) * 2, (1.0,) * 2, False, (1, 3))
    assert FeatureMap.from_dict(sel.to_dict()) == sel and sel.input_dim == 2


@pytest.mark.parametrize("bad", [[], [-1], [4], [0, 9]])
def test_bad_inputs_are_refused(bad):
    with pytest.raises(InvalidValueError, match="certificate inputs"):
        check_inputs(bad, 4)


@pytest.mark.parametrize("bad", ["some", ["x"], 3])
def test_bad_training_inputs_are_refused(bad):
    with pytest.raises(InvalidValueError, match="inputs must be"):
        TrainingConfig.from_kwargs(inputs=bad)


# --- Reacher: the fingertip and the box count, not the wrapped joint angles ---------------------------------
@pytest.fixture(scope="module")
def reacher_cert():
    from certify.policies import scripted_policy

    reacher = certify.make_model("reacher")
    family = reacher.family()
    ts = rollout(reacher, scripted_policy("joint-swing", reacher), family.train_indices, episodes=2, seed=0)
    assert ts.solved.all()
    cert, log = train_certificate(ts, family, model="mlp", param="structured", seed=0, **FAST)
    assert log.violations == 0
    return reacher, cert


def test_reacher_certificates_read_the_fingertip_and_box_count(reacher_cert):
    reacher, cert = reacher_cert
    assert reacher.family().progress_coordinates == (0, 1, 4)
    assert cert.features.inputs == (0, 1, 4) and cert.features.input_dim == 3


@settings(max_examples=40, deadline=None)
@given(st.floats(-0.55, 0.55), st.floats(0.05, 0.6), st.integers(0, 9), st.integers(-2, 2))
def test_reacher_values_agree_across_elbow_branches_and_turns(reacher_cert, x, y, task, turns):
    """Both inverse-kinematics branches of one fingertip, and the joint angles plus whole turns, are one value:
    no seam where the wrapped joint difference jumps from -pi to pi (the map reads no joint angle). V alone: the
    reach-avoid lift reads the whole state, and one branch may touch a stack where the other does not."""
    from certify.envs.reacher import inverse_kinematics

    reacher, cert = reacher_cert
    p = reacher.params
    try:
        up, down = (inverse_kinematics(p, np.array([x, y]), elbow=e) for e in (1, -1))
    except ValueError:  # out of reach
        return
    n = float(min(task, p.n_boxes))
    states = np.array([[x, y, *up, n], [x, y, *down, n], [x, y, up[0] + 2 * np.pi * turns, up[1] - 2 * np.pi, n]])
    inputs = cert.features(states, np.full(3, task), cert.family)
    np.testing.assert_array_equal(inputs[1:], inputs[[0, 0]])
    v = cert.values_at(states, task, reach_avoid=False)
    np.testing.assert_allclose(v[1:], v[[0, 0]], rtol=0, atol=1e-7)  # (float32 network, rows of one batch)
