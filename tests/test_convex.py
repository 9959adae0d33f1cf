"""Convex certificate synthesis: Theorem 3.3's construction is found, a planted loop is named."""

import numpy as np
import pytest

from certify.certificates.margins import MarginRule
from verifiers.convex import Segment, synthesize

RULE = MarginRule()


def relative(states, i):
    return states / (1.0 + i)  # D_i = 1 + i: every task's start sits at z = -1


def eps(i):
    return float(RULE.eps(i, 10 * (1 + i)))


def straight(i: int) -> Segment:
    """Task i: from x = -(1 + i) to the goal 0 in steps of 0.2 (Theorem 3.3's trajectories: no state repeats)."""
    n = 5 * (1 + i)
    states = np.linspace(-(1.0 + i), 0.0, n + 1)[:, None]
    return Segment(states, i, np.abs(states[:, 0]) <= 0.05)


@pytest.mark.parametrize("basis", ["affine", "quadratic"])
def test_a_certificate_is_found_for_the_theorem_3_3_construction(basis):
    segs = [straight(i) for i in range(5)]
    res = synthesize(segs, relative, eps, basis=basis)
    assert res.feasible and res.margin > 0 and not res.conflicts
    c = res.certificate
    for seg in segs:
        v = c.values_at(seg.states, seg.task_index)
        assert np.all(v >= 0)
        out = ~seg.in_goal[:-1] & ~seg.in_goal[1:]
        assert np.all((v[:-1] - v[1:] - eps(seg.task_index))[out] > 0)
    for a, b in zip(segs[:-1], segs[1:], strict=True):  # condition 3
        assert c.values_at(a.states[-1:], a.task_index)[0] > c.values_at(b.states[:1], b.task_index)[0]


def test_a_planted_loop_is_reported_as_the_conflict():
    segs = [straight(i) for i in range(3)]
    x = [-1.0, -0.8, -0.6, -0.8, -0.6, -0.4, -0.2, 0.0]  # returns to -0.8: steps 1 -> 2 -> 3 form a loop
    looped = np.array(x)[:, None]
    segs.append(Segment(looped, 0, np.abs(looped[:, 0]) <= 0.05))
    res = synthesize(segs, relative, eps, basis="quadratic")
    assert not res.feasible and res.certificate is None
    assert res.conflicts
    assert all(c.kind == "decrease" and c.trajectory == 3 and c.step in (1, 2, 3) for c in res.conflicts)
