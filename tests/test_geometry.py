import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from certify.geometry import Rectangle, rectangle_corners, rectangles_overlap


def corners(x, y, th, length=2.0, w=1.0):
    return Rectangle(x, y, th, length, w).corners()


def test_corners_of_axis_aligned_rectangle():
    c = corners(1.0, 2.0, 0.0, 4.0, 2.0)
    np.testing.assert_allclose(c, [[-1, 1], [3, 1], [3, 3], [-1, 3]])


def test_rotated_corners_keep_side_lengths():
    c = corners(0.3, -0.2, 0.7, 5.0, 1.8)
    sides = np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1)
    np.testing.assert_allclose(sides, [5.0, 1.8, 5.0, 1.8])


def test_disjoint_overlapping_and_touching():
    a = corners(0, 0, 0)
    assert not rectangles_overlap(a, corners(3.0, 0, 0))  # gap of 1
    assert rectangles_overlap(a, corners(1.5, 0, 0))  # overlap of 0.5
    assert rectangles_overlap(a, corners(2.0, 0, 0))  # edges touch: a collision
    assert not rectangles_overlap(a, corners(2.0 + 1e-9, 0, 0))


def test_rotated_rectangles_where_axis_aligned_boxes_would_overlap():
    # a diamond whose bounding box overlaps the square's corner region, but the shapes do not
    square = corners(0, 0, 0, 2.0, 2.0)
    diamond = corners(2.05, 2.05, np.pi / 4, 2.0, 2.0)
    assert not rectangles_overlap(square, diamond)
    diamond_close = corners(1.6, 1.6, np.pi / 4, 2.0, 2.0)
    assert rectangles_overlap(square, diamond_close)


def test_rotated_corner_touching_edge_collides():
    square = corners(0, 0, 0, 2.0, 2.0)
    # diamond with its left vertex exactly on the square's right edge x = 1
    half_diag = np.sqrt(2.0)
    diamond = corners(1.0 + half_diag, 0.0, np.pi / 4, 2.0, 2.0)
    assert rectangles_overlap(square, diamond)
    assert not rectangles_overlap(square, corners(1.0 + half_diag + 1e-6, 0.0, np.pi / 4, 2.0, 2.0))


def test_batched_matches_scalar():
    rng = np.random.default_rng(0)
    xs = rng.uniform(-3, 3, size=(50, 3))
    batch = rectangle_corners(xs[:, 0], xs[:, 1], xs[:, 2], 2.0, 1.0)
    other = corners(0.0, 0.0, 0.3)
    got = rectangles_overlap(batch, other)
    want = [rectangles_overlap(corners(*x), other) for x in xs]
    assert got.tolist() == [bool(w) for w in want]


@settings(max_examples=200, deadline=None)
@given(st.floats(-4, 4), st.floats(-4, 4), st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi))
def test_sat_agrees_with_dense_point_sampling(x, y, th_a, th_b):
    """If sampled interior points of one rectangle lie inside the other, SAT must report overlap."""
    a = corners(0.0, 0.0, th_a, 3.0, 1.0)
    b = corners(x, y, th_b, 2.0, 1.5)
    u = np.linspace(0, 1, 15)
    uu, vv = np.meshgrid(u, u)
    pts = (b[0] + uu[..., None] * (b[1] - b[0]) + vv[..., None] * (b[3] - b[0])).reshape(-1, 2)
    # inside a: project on a's local axes
    ax = (a[1] - a[0]) / 3.0
    ay = (a[3] - a[0]) / 1.0
    rel = pts - a[0]
    pu, pv = rel @ ax / 3.0, rel @ ay / 1.0
    any_inside = np.any((pu >= 0) & (pu <= 1) & (pv >= 0) & (pv <= 1))
    if any_inside:
        assert rectangles_overlap(a, b)
    # and separation along a random axis that splits them means no overlap
    d = np.array([np.cos(th_a), np.sin(th_a)])
    if (b @ d).min() > (a @ d).max() + 1e-9:
        assert not rectangles_overlap(a, b)
