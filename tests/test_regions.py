"""Branch and bound over boxes: contracting systems are verified, planted violations never are."""

import numpy as np
import pytest
import torch
from torch import nn

from certify.tasks import BoxRegion
from verifiers.bounds import ElementwiseAffine
from verifiers.box_conditions import (
    FixedAction,
    LayeredCertificate,
    NetworkPolicy,
    boundary,
    box_inside_goal,
    decrease,
    nonnegativity,
)
from verifiers.regions import BoxProperty, SearchSettings, Status, verify_box

GOAL = BoxRegion(center=(0.0, 0.0), half_width=(0.1, 0.1))


class Contracting:
    """x_{t+1} = 0.5 x_t (the action is ignored), written once over any array namespace."""

    action_low, action_high = np.array([-1.0]), np.array([1.0])

    def step(self, state, action, xp=None):
        return 0.5 * state

    def clip_action(self, a):
        return np.clip(a, -1.0, 1.0)


def _linear(weight, bias) -> nn.Linear:
    w = torch.as_tensor(weight, dtype=torch.float64)
    layer = nn.Linear(w.shape[1], w.shape[0]).double()
    with torch.no_grad():
        layer.weight.copy_(w)
        layer.bias.copy_(torch.as_tensor(bias, dtype=torch.float64))
    return layer


def l1_layers(hill: tuple[float, float, float, float] | None = None) -> list[nn.Module]:
    """|x1| + |x2| (exact with ReLU), plus an optional planted hill h * relu(r - |x - p|_1) at p = (px, py)."""
    rows = [[1.0, 0], [-1, 0], [0, 1], [0, -1]]
    if hill is None:
        return [_linear(rows, [0.0] * 4), nn.ReLU(), _linear([[1.0] * 4], [0.0])]
    px, py, r, h = hill
    first = [_linear(rows + rows, [0.0] * 4 + [-px, px, -py, py]), nn.ReLU(),
             _linear([[1.0] * 4 + [0.0] * 4, [0.0] * 4 + [-1.0] * 4], [0.0, r]), nn.ReLU()]
    return first + [_linear([[1.0, h]], [0.0])]


def softplus_bowl() -> list[nn.Module]:
    """sum_k (softplus(4 x_k) + softplus(-4 x_k)) / 4: smooth, convex, minimal at 0."""
    return [_linear([[4.0, 0], [-4, 0], [0, 4], [0, -4]], [0.0] * 4), nn.Softplus(), _linear([[0.25] * 4], [0.0])]


@pytest.mark.parametrize("split", ["widest", "gradient"])
@pytest.mark.parametrize("layers,eps", [(l1_layers, 0.01), (softplus_bowl, 0.001)])
def test_contracting_linear_system_is_verified(split, layers, eps):
    cert = LayeredCertificate(lambda i: layers(), lambda i: eps)
    prop = decrease(cert, 0, Contracting(), FixedAction((0.0,)), GOAL)
    res = verify_box(prop, [-1, -1], [1, 1], SearchSettings(timeout_s=30, split=split))
    assert res.status is Status.VERIFIED
    assert res.lower_bound > 0 and res.witness is None and res.open_boxes == 0


def test_a_margin_larger_than_the_decrease_is_falsified_with_a_rechecked_witness():
    # outside the goal |x|_1 > 0.1, and V(x) - V(x / 2) = |x|_1 / 2 can be as small as 0.05
    cert = LayeredCertificate(lambda i: l1_layers(), lambda i: 0.2)
    prop = decrease(cert, 0, Contracting(), FixedAction((0.0,)), GOAL)
    res = verify_box(prop, [-1, -1], [1, 1], SearchSettings(timeout_s=30))
    assert res.status is Status.FALSIFIED
    w = res.witness
    assert np.all(np.abs(w) <= 1) and not GOAL.contains(w) and not GOAL.contains(0.5 * w)
    assert res.witness_value <= 0
    assert np.abs(w).sum() - np.abs(0.5 * w).sum() - 0.2 == pytest.approx(res.witness_value)


@pytest.mark.parametrize("seed", range(6))
def test_a_planted_violation_is_never_verified(seed):
    rng = np.random.default_rng(seed)
    px, py = rng.uniform(-0.4, 0.4, size=2)
    hill = (float(px), float(py), float(rng.uniform(0.05, 0.15)), float(rng.uniform(2.0, 12.0)))
    cert = LayeredCertificate(lambda i: l1_layers(hill), lambda i: 0.01)
    prop = decrease(cert, 0, Contracting(), FixedAction((0.0,)), GOAL)
    dense = rng.uniform(-1, 1, size=(200_000, 2))
    truly_violated = bool(prop.violated(prop.check(dense)).any())
    res = verify_box(prop, [-1, -1], [1, 1], SearchSettings(timeout_s=20, seed=seed))
    if truly_violated:
        assert res.status is not Status.VERIFIED
    if res.status is Status.FALSIFIED:
        assert prop.violated(prop.check(res.witness[None]))[0]


def test_a_failing_bound_without_a_witness_is_unknown_never_falsified():
    # g = 1 > 0 everywhere, but the "bound" is useless: the search runs out of boxes
    prop = BoxProperty(lower_bound=lambda lo, hi: torch.full((lo.shape[0],), -1.0, dtype=torch.float64),
                       surrogate=lambda x: torch.ones(x.shape[0], dtype=torch.float64) + 0 * x.sum(-1),
                       check=lambda x: np.ones(len(x)), strict=True)
    res = verify_box(prop, [0, 0], [1, 1], SearchSettings(max_boxes=200, timeout_s=30))
    assert res.status is Status.UNKNOWN and res.witness is None and res.open_boxes > 0


def test_a_surrogate_violation_that_the_recheck_refutes_is_not_a_witness():
    # the torch surrogate claims a violation everywhere; the float64 check says g = 1
    prop = BoxProperty(lower_bound=lambda lo, hi: torch.full((lo.shape[0],), -1.0, dtype=torch.float64),
                       surrogate=lambda x: -torch.ones(x.shape[0], dtype=torch.float64) + 0 * x.sum(-1),
                       check=lambda x: np.ones(len(x)))
    assert verify_box(prop, [0, 0], [1, 1], SearchSettings(max_boxes=50)).status is Status.UNKNOWN


def test_timeout_status():
    cert = LayeredCertificate(lambda i: softplus_bowl(), lambda i: 0.001)
    prop = decrease(cert, 0, Contracting(), FixedAction((0.0,)), GOAL)
    res = verify_box(prop, [-1, -1], [1, 1], SearchSettings(timeout_s=0.0))
    assert res.status is Status.TIMEOUT


def test_nonnegativity_and_boundary_conditions():
    lifted = LayeredCertificate(lambda i: l1_layers() + [ElementwiseAffine([1.0], [1.0 / (1 + i)])], lambda i: 0.0)
    assert verify_box(nonnegativity(lifted, 0), [-1, -1], [1, 1]).status is Status.VERIFIED
    shifted = LayeredCertificate(lambda i: l1_layers() + [ElementwiseAffine([1.0], [-0.5])], lambda i: 0.0)
    res = verify_box(nonnegativity(shifted, 0), [-1, -1], [1, 1])
    assert res.status is Status.FALSIFIED and np.abs(res.witness).sum() < 0.5
    # condition 3: task 0's end states near the origin, task 1's starts far away: C(s, 0) ~ 1 + |s|, C(t, 1) = 0.5 + |t|
    prop = boundary(lifted, 0, state_dim=2)
    assert verify_box(prop, [-0.1, -0.1, -0.2, -0.2], [0.1, 0.1, 0.2, 0.2]).status is Status.VERIFIED
    assert verify_box(prop, [-0.1, -0.1, 0.9, 0.9], [0.1, 0.1, 1.0, 1.0]).status is Status.FALSIFIED


def test_box_inside_goal_handles_angles():
    goal = BoxRegion(center=(0.0, 0.0), half_width=(1.0, 0.2), angular=(1,))
    low = torch.tensor([[0.0, 2 * np.pi - 0.1], [0.0, 0.1], [0.0, 3.0]], dtype=torch.float64)
    high = torch.tensor([[0.5, 2 * np.pi + 0.1], [0.5, 0.3], [0.5, 3.1]], dtype=torch.float64)
    assert box_inside_goal(goal, low, high).tolist() == [True, False, False]


# --- Car-Parking: the one dynamics definition through intervals, witnesses re-checked with the numpy step ---------
def forward_progress() -> list[nn.Module]:
    """C(s) = 100 - x: decreases by v cos(theta + beta) dt per step."""
    return [_linear([[-1.0, 0.0, 0.0, 0.0]], [100.0])]


BOX = ([-10.0, 2.0, -0.1, 1.0], [-9.0, 3.0, 0.1, 2.0])  # heading along +x at 1..2 m/s


@pytest.mark.parametrize("eps,expected", [(0.05, Status.VERIFIED), (0.3, Status.FALSIFIED)])
def test_parking_forward_progress_with_a_fixed_action(parking, eps, expected):
    cert = LayeredCertificate(lambda i: forward_progress(), lambda i: eps)
    prop = decrease(cert, 0, parking, FixedAction((0.5, 0.3)), parking.family().task(0).goal)
    res = verify_box(prop, *BOX, SearchSettings(timeout_s=30))
    assert res.status is expected
    if expected is Status.FALSIFIED:
        s = res.witness
        nxt = parking.step(s, np.array([0.5, 0.3]))
        assert (100 - s[0]) - (100 - nxt[0]) - eps == pytest.approx(res.witness_value) and res.witness_value <= 0


def test_parking_forward_progress_with_an_mlp_policy(parking):
    torch.manual_seed(0)
    policy = nn.Sequential(nn.Linear(4, 16), nn.Tanh(), nn.Linear(16, 2), nn.Tanh()).double()
    cert = LayeredCertificate(lambda i: forward_progress(), lambda i: 0.05)
    prop = decrease(cert, 0, parking, NetworkPolicy(policy), parking.family().task(0).goal)
    assert verify_box(prop, *BOX, SearchSettings(timeout_s=30)).status is Status.VERIFIED


@pytest.mark.parametrize("coupling", ["interval", "affine"])
def test_condition_2_lower_bounds_never_exceed_sampled_values(parking, coupling):
    """End to end: random tanh certificate and policy on Car-Parking boxes; the bound is below every sample."""
    torch.manual_seed(1)
    net = [ElementwiseAffine([1 / 12, 1 / 2.5, 1.0, 1 / 5], [0.0, 0.0, 0.0, 0.0]),
           nn.Linear(4, 16), nn.Tanh(), nn.Linear(16, 16), nn.Tanh(), nn.Linear(16, 1), nn.Sigmoid()]
    net = [m.double() for m in net]
    policy = nn.Sequential(nn.Linear(4, 8), nn.Tanh(), nn.Linear(8, 2)).double()
    cert = LayeredCertificate(lambda i: net, lambda i: 1e-3)
    prop = decrease(cert, 0, parking, NetworkPolicy(policy), goal=None, coupling=coupling)
    rng = np.random.default_rng(2)
    centre = np.array([-8.0, 2.0, 0.0, 1.0]) + rng.normal(size=(64, 4)) * np.array([3, 1, 0.5, 1])
    radius = rng.uniform(0, 1, size=(64, 4)) * np.array([0.5, 0.3, 0.3, 0.5])
    low, high = torch.tensor(centre - radius), torch.tensor(centre + radius)
    lb = prop.lower_bound(low, high).numpy()
    pts = centre[:, None] - radius[:, None] + 2 * radius[:, None] * rng.uniform(size=(64, 400, 4))
    g = prop.check(pts.reshape(-1, 4)).reshape(64, 400)
    assert np.all(lb[:, None] <= g)
    assert np.isfinite(lb).mean() > 0.5
