"""Soundness of the bound engine: sampled values always lie within the IBP and CROWN bounds (float64)."""

import math

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from torch import nn

from verifiers.bounds import (
    BOUND_METHODS,
    RELU,
    SIGMOID,
    TANH,
    ElementwiseAffine,
    QuadraticFeatures,
    compile_network,
    crown_bounds,
    evaluate,
    interval_bounds,
    linear_bounds,
    parallel_relaxation,
)
from verifiers.intervals import Interval, cos, interval_namespace, sin, tan

ACTIVATIONS = [nn.ReLU, nn.Tanh, nn.Sigmoid, nn.Softplus]


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Small batched ops: several torch threads only contend on the shared 2-core machine."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def random_network(seed: int, dims: list[int], act: type, final_act: bool) -> nn.Sequential:
    torch.manual_seed(seed)
    layers: list[nn.Module] = [ElementwiseAffine(torch.rand(dims[0]) + 0.5, torch.randn(dims[0]))]
    for a, b in zip(dims[:-1], dims[1:], strict=True):
        layers += [nn.Linear(a, b), act()]
    layers = layers if final_act else layers[:-1]
    return nn.Sequential(*layers).double()


def sample_boxes(seed: int, batch: int, dim: int, max_radius: float):
    g = torch.Generator().manual_seed(seed)
    centre = 2 * torch.randn(batch, dim, generator=g, dtype=torch.float64)
    radius = max_radius * torch.rand(batch, dim, generator=g, dtype=torch.float64)
    radius[0] = 0.0  # a degenerate box
    return centre - radius, centre + radius, g


def points_in(low, high, n, g):
    u = torch.rand(low.shape[0], n, low.shape[1], generator=g, dtype=torch.float64)
    corners = torch.stack([low, high], 1)  # include the two extreme corners
    return torch.cat([corners, low[:, None] + (high - low)[:, None] * u], 1)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), act=st.sampled_from(ACTIVATIONS), final_act=st.booleans(),
       width=st.integers(1, 12), depth=st.integers(1, 3), dim=st.integers(1, 4),
       max_radius=st.sampled_from([1e-12, 1e-3, 0.3, 3.0]))
def test_sampled_values_lie_within_ibp_and_crown(seed, act, final_act, width, depth, dim, max_radius):
    net = random_network(seed, [dim] + [width] * depth + [2], act, final_act)
    low, high, g = sample_boxes(seed, 16, dim, max_radius)
    with torch.no_grad():
        y = net(points_in(low, high, 64, g))
    for name, method in BOUND_METHODS.items():
        lo, hi = method(net, low, high)
        assert torch.all(y >= lo[:, None]), name
        assert torch.all(y <= hi[:, None]), name


@pytest.mark.parametrize("act", ACTIVATIONS)
def test_crown_linear_functions_enclose_the_network(act):
    net = random_network(3, [3, 16, 16, 1], act, final_act=False)
    low, high, g = sample_boxes(3, 32, 3, 0.5)
    lb, _ = linear_bounds(net, low, high)
    x = points_in(low, high, 128, g)
    with torch.no_grad():
        y = net(x)[..., 0]
    lin_lo = torch.einsum("bd,bnd->bn", lb.a_lo[:, 0], x) + lb.c_lo[:, :1]
    lin_hi = torch.einsum("bd,bnd->bn", lb.a_hi[:, 0], x) + lb.c_hi[:, :1]
    slack = 1e-12 * (1 + y.abs())
    assert torch.all(lin_lo <= y + slack) and torch.all(y <= lin_hi + slack)


@pytest.mark.parametrize("act", [RELU, TANH, SIGMOID])
@pytest.mark.parametrize("box", [(-3.0, -1.0), (-2.0, 0.5), (-0.5, 4.0), (1.0, 1.0), (-30.0, 30.0), (2.0, 2.0 + 1e-11)])
def test_activation_relaxations_enclose_the_function(act, box):
    lo, hi = torch.tensor([box[0]], dtype=torch.float64), torch.tensor([box[1]], dtype=torch.float64)
    rel = parallel_relaxation(act, lo, hi)
    z = torch.linspace(box[0], box[1], 10_001, dtype=torch.float64)
    f = act.fn(z)
    assert torch.all(rel.slope_lo * z + rel.off_lo <= f)
    assert torch.all(f <= rel.slope_hi * z + rel.off_hi)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), dim=st.integers(1, 4), width=st.integers(1, 4),
       act=st.sampled_from([None, nn.Tanh]), max_radius=st.sampled_from([1e-9, 0.1, 1.0, 3.0]))
def test_quadratic_features_are_bounded_soundly(seed, dim, width, act, max_radius):
    torch.manual_seed(seed)
    quad = QuadraticFeatures(width)
    layers = [nn.Linear(dim, width).double(), quad, nn.Linear(1 + width + len(quad.pairs), 2).double()]
    if act is not None:
        layers += [act(), nn.Linear(2, 1).double()]
    net = nn.Sequential(*layers)
    low, high, g = sample_boxes(seed, 16, dim, max_radius)
    with torch.no_grad():
        y = net(points_in(low, high, 64, g))
    for name, method in BOUND_METHODS.items():
        lo, hi = method(net, low, high)
        assert torch.all(y >= lo[:, None]) and torch.all(y <= hi[:, None]), name


def test_crown_is_tighter_than_ibp_on_average():
    """Reported, not a soundness claim: CROWN's mean width is below IBP's on small boxes."""
    net = random_network(0, [4, 32, 32, 1], nn.Tanh, final_act=False)
    low, high, _ = sample_boxes(0, 64, 4, 0.2)
    ilo, ihi = interval_bounds(net, low, high)
    clo, chi = crown_bounds(net, low, high)
    assert float((chi - clo).mean()) <= float((ihi - ilo).mean())


def test_evaluate_matches_the_module():
    net = random_network(5, [3, 8, 2], nn.Softplus, final_act=True)
    x = torch.randn(10, 3, dtype=torch.float64)
    with torch.no_grad():
        assert torch.allclose(evaluate(compile_network(net), x), net(x), rtol=0, atol=1e-14)


def test_unsupported_layers_are_named():
    with pytest.raises(TypeError, match="Dropout"):
        compile_network(nn.Sequential(nn.Linear(2, 2), nn.Dropout()))


# --- interval arithmetic -----------------------------------------------------------------------------
finite = st.floats(-50, 50, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(a=finite, w=st.floats(0, 20), seed=st.integers(0, 1000))
def test_trigonometric_intervals_are_sound_on_any_width(a, w, seed):
    iv = Interval(torch.tensor(a, dtype=torch.float64), torch.tensor(a + w, dtype=torch.float64))
    x = torch.cat([torch.tensor([a, a + w], dtype=torch.float64),
                   a + w * torch.rand(2000, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)])
    for fn, ref in ((sin, torch.sin), (cos, torch.cos)):
        out = fn(iv)
        assert torch.all(out.contains(ref(x)))
    t = tan(iv)
    assert torch.all(t.contains(torch.tan(x)))


def test_trigonometric_extremes_are_found():
    iv = Interval(torch.tensor(1.0, dtype=torch.float64), torch.tensor(2.0, dtype=torch.float64))
    assert float(sin(iv).hi) == 1.0 and float(sin(iv).lo) == pytest.approx(math.sin(1.0), abs=1e-12)
    assert float(cos(Interval(torch.tensor(3.0), torch.tensor(3.3))).lo) == -1.0
    pole = tan(Interval(torch.tensor(1.5), torch.tensor(1.6)))
    assert math.isinf(float(pole.lo)) and math.isinf(float(pole.hi))


@settings(max_examples=100, deadline=None)
@given(a=finite, w=st.floats(0, 10), b=finite, v=st.floats(0, 10), seed=st.integers(0, 1000))
def test_interval_arithmetic_is_sound(a, w, b, v, seed):
    x = Interval(torch.tensor(a, dtype=torch.float64), torch.tensor(a + w, dtype=torch.float64))
    y = Interval(torch.tensor(b, dtype=torch.float64), torch.tensor(b + v, dtype=torch.float64))
    g = torch.Generator().manual_seed(seed)
    xs = a + w * torch.rand(500, generator=g, dtype=torch.float64)
    ys = b + v * torch.rand(500, generator=g, dtype=torch.float64)
    ivx = interval_namespace()
    assert torch.all((x + y).contains(xs + ys))
    assert torch.all((x - y).contains(xs - ys))
    assert torch.all((x * y).contains(xs * ys))
    assert torch.all((2.5 * x - 1.0).contains(2.5 * xs - 1.0))
    assert torch.all((x / 3.0).contains(xs / 3.0))
    assert torch.all(ivx.arctan(x).contains(torch.atan(xs)))
    assert torch.all(ivx.abs(x).contains(xs.abs()))
    assert torch.all(ivx.clip(x, -1.0, 2.0).contains(xs.clamp(-1.0, 2.0)))
    assert torch.all((x ** 2).contains(xs ** 2))
    if b > 0:
        assert torch.all((x / y).contains(xs / ys))


def test_parking_interval_successors_contain_every_sampled_successor(parking):
    rng = np.random.default_rng(0)
    n = 300
    centre = rng.normal(size=(n, 4)) * np.array([10, 3, 3, 3])
    radius = rng.uniform(0, 1, size=(n, 4)) * np.array([1, 1, 4, 2])
    a_centre, a_radius = rng.uniform(-1.5, 1.5, size=(n, 2)), rng.uniform(0, 0.5, size=(n, 2))
    states = Interval(torch.tensor(centre - radius), torch.tensor(centre + radius))
    actions = Interval(torch.tensor(a_centre - a_radius), torch.tensor(a_centre + a_radius))
    box = parking.step(states, actions, xp=interval_namespace())
    s = centre[:, None] - radius[:, None] + 2 * radius[:, None] * rng.uniform(size=(n, 500, 4))
    a = a_centre[:, None] - a_radius[:, None] + 2 * a_radius[:, None] * rng.uniform(size=(n, 500, 2))
    nxt = parking.step(s, a)  # the numpy step: the same one definition
    assert np.all(nxt >= box.lo.numpy()[:, None]) and np.all(nxt <= box.hi.numpy()[:, None])
    # and the box is not vacuous: its width is close to the sampled spread
    assert float((box.hi - box.lo).mean()) < 1.2 * float((nxt.max(1) - nxt.min(1)).mean()) + 0.1


# --- affine arithmetic -------------------------------------------------------------------------------
from verifiers import affine_forms as af  # noqa: E402


def _forms_contain(form, eps_samples, values):
    """values (B, n) at symbols eps (B, n, k) lie within c + g . eps +- err."""
    lin = form.centre[:, None] + torch.einsum("bk,bnk->bn", form.gens, eps_samples)
    return torch.all((values >= lin - form.err[:, None]) & (values <= lin + form.err[:, None]))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), scale=st.sampled_from([1e-6, 0.05, 1.0, 5.0]))
def test_affine_functions_contain_the_function_at_every_symbol(seed, scale):
    g = torch.Generator().manual_seed(seed)
    mid = 3 * torch.randn(32, 1, generator=g, dtype=torch.float64)
    rad = scale * torch.rand(32, 1, generator=g, dtype=torch.float64)
    x = af.unstack(af.from_box(mid - rad, mid + rad))[0]
    e = 2 * torch.rand(32, 200, 1, generator=g, dtype=torch.float64) - 1
    xs = (mid + rad * e[..., 0])
    cases = {
        "sin": (af.sin(x), torch.sin(xs)), "cos": (af.cos(x), torch.cos(xs)),
        "arctan": (af.arctan(x), torch.atan(xs)), "abs": (af.abs_(x), xs.abs()),
        "clip": (af.clip(x, -1.0, 0.5), xs.clamp(-1.0, 0.5)),
        "sqrt": (af.sqrt(x * x + 0.1), torch.sqrt(xs * xs + 0.1)),
        "square": (x * x, xs * xs), "affine": (2.0 * x - x / 4.0 + 1.0, 2 * xs - xs / 4 + 1),
        "tan": (af.tan(x * 0.2), torch.tan(xs * 0.2)),
    }
    for name, (form, ys) in cases.items():
        finite = torch.isfinite(form.err)
        assert _forms_contain(af.AffineForm(form.centre[finite], form.gens[finite], form.err[finite]),
                              e[finite], ys[finite]), name


def test_parking_affine_successors_contain_the_successor_at_every_symbol(parking):
    rng = np.random.default_rng(1)
    n = 200
    centre = rng.normal(size=(n, 4)) * np.array([10, 3, 3, 3])
    radius = rng.uniform(0, 1, size=(n, 4)) * np.array([1, 1, 4, 2])
    low, high = torch.tensor(centre - radius), torch.tensor(centre + radius)
    action = rng.uniform(-1.5, 1.5, size=(n, 2))
    forms = parking.step(af.from_box(low, high), af.constant_forms(torch.tensor(action), 4), xp=af.affine_namespace())
    e = rng.uniform(-1, 1, size=(n, 300, 4))
    nxt = parking.step(centre[:, None] + radius[:, None] * e, action[:, None])
    lin = forms.centre.numpy()[:, None] + np.einsum("bdk,bnk->bnd", forms.gens.numpy(), e)
    err = forms.err.numpy()[:, None]
    assert np.all(np.abs(nxt - lin) <= err)
