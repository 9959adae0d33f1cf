"""The constraint predicates over boxes (verifiers.unsafe_sets) and the reach-avoid region properties."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import certify
from certify.arrays import namespace
from verifiers.unsafe_sets import Safety, box_safety, violates_box

MODELS = {name: certify.make_model(name) for name in ("parking", "reacher")}


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Small interval batches: more torch threads only contend (5-20x slower on a loaded 2-core machine)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _reacher_states(rng, n):
    m = MODELS["reacher"]
    q = rng.uniform(-np.pi, np.pi, size=(n, 2))
    return m.from_joints(q[:, 0], q[:, 1], rng.integers(0, 10, n).astype(float))


def _parking_states(rng, n):
    return np.c_[rng.uniform(-16, 16, n), rng.uniform(-2.5, 7, n), rng.uniform(-np.pi, np.pi, n),
                 rng.uniform(-5, 5, n)]


STATES = {"parking": _parking_states, "reacher": _reacher_states}


@settings(max_examples=50, deadline=None)
@given(env=st.sampled_from(sorted(MODELS)), seed=st.integers(0, 2**31 - 1),
       radius=st.sampled_from([1e-3, 0.02, 0.1, 0.4]))
def test_box_safety_is_sound(env, seed, radius):
    """Sampled states of a box marked certainly safe never violate, of one certainly unsafe always do."""
    m = MODELS[env]
    rng = np.random.default_rng(seed)
    centres = STATES[env](rng, 64)
    widths = radius * rng.uniform(0.0, 1.0, size=centres.shape)
    if env == "reacher":
        widths[:, 4] = np.minimum(widths[:, 4], 0.45)  # n's box may straddle a rounding step too
    low, high = centres - widths, centres + widths
    code = box_safety(m, low, high).numpy()
    pts = low[:, None] + (high - low)[:, None] * rng.uniform(size=(64, 40, m.state_dim))
    pts = np.concatenate([pts, low[:, None], high[:, None]], axis=1)  # corners of the box too
    v = m.violates(pts.reshape(-1, m.state_dim)).reshape(64, -1)
    assert not v[code == Safety.SAFE].any()
    assert v[code == Safety.UNSAFE].all()


def test_box_safety_decides_most_small_boxes():
    """Small boxes away from the boundary get an answer (the predicate is not vacuously 'unknown')."""
    for env, m in MODELS.items():
        c = STATES[env](np.random.default_rng(0), 400)
        code = box_safety(m, c - 1e-3, c + 1e-3).numpy()
        assert (code != Safety.UNKNOWN).mean() > 0.9, env
        assert (code == Safety.SAFE).any() and (code == Safety.UNSAFE).any(), env


def test_point_boxes_agree_with_violates_and_namespaces_agree():
    for env, m in MODELS.items():
        c = STATES[env](np.random.default_rng(1), 300)
        code = box_safety(m, c, c).numpy()
        decided = code != Safety.UNKNOWN
        assert decided.mean() > 0.99
        np.testing.assert_array_equal(code[decided] == Safety.UNSAFE, m.violates(c)[decided])
        import torch

        h_t = m.constraint_margin(torch.as_tensor(c), namespace("torch")).numpy()
        np.testing.assert_allclose(h_t, m.constraint_margin(c), atol=1e-12)
        h_py = [m.constraint_margin(list(s), namespace("python")) for s in c[:20]]
        np.testing.assert_allclose(h_py, m.constraint_margin(c[:20]), atol=1e-12)


def test_parking_boxes_by_hand():
    m = MODELS["parking"]
    rear = m.obstacles()[0]
    inside = np.array([rear.x, 0.0, 0.0, 0.0])
    lane = np.array([-12.0, 2.5, 0.0, 0.0])
    wide = np.array([0.5, 0.5, 0.05, 0.1])
    assert violates_box(m, [inside - wide, lane - wide], [inside + wide, lane + wide]) == [Safety.UNSAFE,
                                                                                          Safety.SAFE]
    edge = np.array([rear.x + 5.0, 0.0, 0.0, 0.0])  # the car's rear bumper right at the parked car's front
    assert violates_box(m, [edge - wide], [edge + wide]) == [Safety.UNKNOWN]


def test_fetch_has_no_unsafe_states():
    fetch = certify.make_model("fetch")
    s = np.tile(np.asarray(fetch.params.start), (3, 1))
    assert violates_box(fetch, s - 1.0, s + 1.0) == [Safety.SAFE] * 3


@pytest.mark.parametrize("env", ["parking", "reacher"])
def test_violates_is_the_margin_test(env):
    m = MODELS[env]
    c = STATES[env](np.random.default_rng(2), 2000)
    h = m.constraint_margin(c)
    want = h <= 0 if m.unsafe_at_zero else h < 0
    np.testing.assert_array_equal(m.violates(c), want)
