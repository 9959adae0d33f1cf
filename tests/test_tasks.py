import numpy as np
import pytest

from certify.tasks import BoxRegion, UniformBox, parse_task_range, start_states, wrap_angle


def test_goal_membership_is_closed_at_the_boundary(parking_family):
    g = parking_family.task(0).goal
    tol = np.array([0.75, 0.3, 0.15, 1.0])
    on_edge = np.array([tol * [1, 0, 0, 0], tol * [0, -1, 0, 0], tol * [0, 0, 1, 0], tol * [0, 0, 0, -1], tol])
    assert g.contains(on_edge).all()
    outside = on_edge * (1 + 1e-9)
    outside[:, :] = np.where(on_edge == 0, 0, outside)
    assert not g.contains(outside).any()
    assert (g.distance(on_edge) == 0).all()
    assert (g.distance(outside) > 0).all()


def test_goal_angle_wraps(parking_family):
    g = parking_family.task(0).goal
    s = np.array([[0.0, 0.0, 2 * np.pi + 0.1, 0.0], [0.0, 0.0, -2 * np.pi - 0.1, 0.0], [0, 0, 2 * np.pi + 0.2, 0]])
    assert g.contains(s).tolist() == [True, True, False]


def test_box_distance_is_scaled_excess():
    g = BoxRegion(center=(0.0, 0.0), half_width=(1.0, 1.0))
    np.testing.assert_allclose(g.distance(np.array([[4.0, 0.0], [4.0, 5.0]])), [3.0, 5.0])
    g2 = BoxRegion(center=(0.0, 0.0), half_width=(1.0, 1.0), scale=(3.0, 1.0))
    np.testing.assert_allclose(g2.distance(np.array([[4.0, 0.0]])), [1.0])


def test_family_update_functions_follow_the_appendix(parking, parking_family):
    """eta_{i+1}(s) = eta_i(s + (C, 0)) and G_{i+1} = G_i."""
    C = parking.params.shift
    t0, t1, t7 = parking_family.task(0), parking_family.task(1), parking_family.task(7)
    assert t1.goal == t0.goal == t7.goal
    np.testing.assert_allclose(np.subtract(t1.init.center, t0.init.center), [-C, 0, 0, 0])
    np.testing.assert_allclose(np.subtract(t7.init.center, t0.init.center), [-7 * C, 0, 0, 0])
    assert t7.init.half_width == t0.init.half_width
    # s ~ eta_1 iff s + (C, 0) ~ eta_0: shifted samples lie in the old support
    s1 = t1.init.sample(200, np.random.default_rng(0))
    shifted = s1 + [C, 0, 0, 0]
    assert np.all((shifted >= t0.init.low - 1e-12) & (shifted <= t0.init.high + 1e-12))
    assert [parking_family.task(i).horizon for i in (0, 4, 19)] == [80, 120, 270]


def test_split_and_indices(parking_family):
    assert parking_family.train_indices == [0, 1, 2, 3, 4]
    assert parking_family.test_indices == list(range(5, 20))
    assert parking_family.split(4) == "train" and parking_family.split(5) == "test"
    assert parking_family.task(1000).index == 1000  # any i >= 0 exists
    with pytest.raises(ValueError):
        parking_family.task(-1)


def test_relative_coordinates_make_starts_and_goal_task_invariant(parking, parking_family):
    for i in (0, 5, 19):
        task = parking_family.task(i)
        start = np.asarray(task.init.center)
        np.testing.assert_allclose(parking_family.to_relative(start[None], i), [[-1.0, 1.0, 0.0, 0.0]])
        np.testing.assert_allclose(parking_family.to_relative(np.zeros((1, 4)), i), [[0, 0, 0, 0]])


def test_start_states_are_seeded_and_per_task(parking_family):
    a = start_states(parking_family, [0, 3], 4, seed=7)
    b = start_states(parking_family, [3], 4, seed=7)
    np.testing.assert_array_equal(a[4:], b)  # task 3's starts do not depend on other tasks asked for
    assert not np.array_equal(a, start_states(parking_family, [0, 3], 4, seed=8))


def test_uniform_box_fixed_coordinates():
    box = UniformBox(center=(1.0, 2.0), half_width=(0.0, 0.5))
    s = box.sample(100, np.random.default_rng(0))
    assert (s[:, 0] == 1.0).all() and (np.abs(s[:, 1] - 2.0) <= 0.5).all()


def test_wrap_angle_range():
    a = wrap_angle(np.array([np.pi, -np.pi, 3 * np.pi, 0.1]))
    assert np.all((a >= -np.pi) & (a < np.pi))


@pytest.mark.parametrize("text,want", [("5-19", list(range(5, 20))), ("0,2,4", [0, 2, 4]), ("3", [3]),
                                       ("0-2,7", [0, 1, 2, 7])])
def test_parse_task_range(text, want):
    assert parse_task_range(text) == want


@pytest.mark.parametrize("text", ["", "a-b", "5-1", "-3", "1,,x"])
def test_parse_task_range_rejects(text):
    with pytest.raises(ValueError):
        parse_task_range(text)
