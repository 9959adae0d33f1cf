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


# --- the reach-avoid region properties (verifiers.box_conditions) ------------------------------------------
@pytest.fixture(scope="module")
def parking_cert(follower_set):
    from certify.certificates import train_certificate

    train = follower_set.select(follower_set.task_index < 5)
    cert, _ = train_certificate(train, MODELS["parking"].family(), model="mlp", seed=0)
    cert.env = "parking"
    return cert


NEAR_LOW = np.array([-10.1, 1.95, -0.06, 4.8])  # beside the rear parked car, heading a little towards it
NEAR_HIGH = np.array([-9.9, 2.05, -0.04, 5.0])
RIGHT = (0.0, -1.0)  # full right steer: the next state touches the parked car


def test_a_box_whose_step_can_collide_is_falsified_with_a_rechecked_witness(parking_cert):
    from certify.trajectories import TrajectorySet
    from verifiers.box_conditions import FixedAction, decrease, from_certificate
    from verifiers.empirical import check
    from verifiers.regions import SearchSettings, Status, verify_box

    m, i = MODELS["parking"], 5
    cert = from_certificate(parking_cert)
    goal = m.family().task(i).goal
    assert violates_box(m, [NEAR_LOW], [NEAR_HIGH]) == [Safety.SAFE]
    plain = verify_box(decrease(cert, i, m, FixedAction(RIGHT), goal), NEAR_LOW, NEAR_HIGH,
                       SearchSettings(timeout_s=10))
    assert plain.status is Status.VERIFIED  # plain Definition 3.2 does not see the collision
    res = verify_box(decrease(cert, i, m, FixedAction(RIGHT), goal, reach_avoid=True), NEAR_LOW, NEAR_HIGH,
                     SearchSettings(timeout_s=10))
    assert res.status is Status.FALSIFIED and res.witness_value < 0
    w = res.witness
    assert np.all((w >= NEAR_LOW) & (w <= NEAR_HIGH)) and not m.violates(w[None])[0]
    nxt = m.step(w[None], np.array([RIGHT]))
    assert m.violates(nxt)[0]
    # the empirical checker flags the same transition
    ts = TrajectorySet(np.vstack([w, nxt]), np.array([RIGHT]), [2], [i], [False], np.zeros(2, bool),
                       {"env": "parking"})
    result = check(parking_cert, ts)
    assert result.checked2.all() and (result.margin2 <= 0).all()
    assert result.margin2[0] == pytest.approx(res.witness_value)


def test_a_box_far_from_obstacles_verifies_in_the_reach_avoid_view(parking_cert, follower_set):
    from verifiers.box_conditions import FixedAction, decrease, from_certificate
    from verifiers.regions import SearchSettings, Status, verify_box

    m = MODELS["parking"]
    cert = from_certificate(parking_cert)
    tr = next(t for t in follower_set if t.task_index == 5)
    s, a = tr.states[3], tuple(tr.actions[3])
    assert violates_box(m, [s - 0.01], [s + 0.01]) == [Safety.SAFE]
    prop = decrease(cert, 5, m, FixedAction(a), m.family().task(5).goal, reach_avoid=True)
    res = verify_box(prop, s - 0.01, s + 0.01, SearchSettings(timeout_s=10))
    assert res.status is Status.VERIFIED and res.lower_bound > 0


def test_unsafe_top_is_proved_on_unsafe_and_straddling_boxes_and_absent_without_a_top_level(parking_cert):
    from verifiers.box_conditions import LayeredCertificate, from_certificate, unsafe_top
    from verifiers.regions import SearchSettings, Status, verify_box

    m = MODELS["parking"]
    cert = from_certificate(parking_cert)
    rear = m.obstacles()[0]
    inside = (np.array([rear.x - 0.2, -0.1, -0.05, 0.0]), np.array([rear.x + 0.2, 0.1, 0.05, 1.0]))
    straddle = (np.array([rear.x + 4.5, -0.5, -0.1, 0.0]), np.array([rear.x + 5.5, 0.5, 0.1, 1.0]))
    assert violates_box(m, [inside[0], straddle[0]], [inside[1], straddle[1]]) == [Safety.UNSAFE, Safety.UNKNOWN]
    for box in (inside, straddle, (NEAR_LOW, NEAR_HIGH)):
        res = verify_box(unsafe_top(cert, 7, m), *box, SearchSettings(timeout_s=5))
        assert res.status is Status.VERIFIED and res.lower_bound == 0.0
    # the property's re-check is the real certificate, lifted: C = x_7 = 1/8 on unsafe states
    prop = unsafe_top(cert, 7, m)
    pts = straddle[0] + (straddle[1] - straddle[0]) * np.random.default_rng(0).uniform(size=(200, 4))
    g = prop.check(pts)
    assert np.all(np.isnan(g) == ~m.violates(pts)) and np.all(g[~np.isnan(g)] == 0.0)
    # a certificate without a top level (paper) cannot have the lift: never proved
    no_top = LayeredCertificate(cert.layers_for_task, cert.eps_for_task)
    res = verify_box(unsafe_top(no_top, 7, m), *inside, SearchSettings(timeout_s=2, max_boxes=50))
    assert res.status is not Status.VERIFIED


def test_run_regions_reports_unsafe_and_reach_avoid(parking_cert):
    from verifiers.box_conditions import from_certificate
    from verifiers.region_runs import Region, RunSettings, run_regions, summarize
    from verifiers.regions import SearchSettings

    m = MODELS["parking"]
    reg = Region(5, NEAR_LOW, NEAR_HIGH, RIGHT, "near the rear car")
    recs = run_regions(from_certificate(parking_cert), m, [reg],
                       settings=RunSettings(conditions=(2, "unsafe"), search=SearchSettings(timeout_s=10)))
    assert [(r.condition, r.status) for r in recs] == [(2, "falsified"), ("unsafe", "verified")]
    assert recs[0].witness_next_unsafe is True and recs[0].reach_avoid is True
    assert recs[0].next_cert_value == pytest.approx(1 / 6) and recs[0].margin < 0
    assert summarize(recs)["by_condition"] == {
        "2": {"verified": 0, "falsified": 1, "unknown": 0, "timeout": 0},
        "unsafe": {"verified": 1, "falsified": 0, "unknown": 0, "timeout": 0}}
