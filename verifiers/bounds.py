"""Sound bounds of feed-forward networks over input boxes: interval (IBP) and linear (CROWN-style).

A network here is a stack of ``nn.Linear`` layers and elementwise activations
(``nn.ReLU``, ``nn.Tanh``, ``nn.Sigmoid``, ``nn.Softplus``), plus the fixed
``ElementwiseAffine`` of ``certify.certificates.networks`` (input normalization, output scaling) and
``QuadraticFeatures`` (the quadratic basis of convex certificates: 1, z, z_k z_l;
McCormick planes for products, tangent and chord for squares), given
as an ``nn.Sequential`` (nested ones are flattened) or a list of layers. Inputs
are batches of boxes ``low <= x <= high`` of shape (B, d); every bound is
computed in float64 and is sound for the network evaluated in float64: each
activation's relaxation and each final bound is widened outward by a small
multiple of the float64 rounding error of the quantities involved.

- ``interval_bounds``: interval bound propagation (IBP), cheap and loose.
- ``linear_bounds``: CROWN-style backward linear relaxation. Every activation
  z -> f(z) on its pre-activation interval [l, u] is enclosed between two parallel
  lines of the chord's slope, k z + b_lo <= f(z) <= k z + b_hi, whose offsets are
  the exact extremes of f(z) - k z over [l, u] (found at the endpoints and at the
  points where f'(z) = k, known in closed form for every supported activation);
  ReLU uses the usual chord above and the adaptive 0/1 slope below.
  Pre-activation intervals come from the same backward pass on the prefix of the
  network (intersected with IBP), so the result is the full CROWN bound. The
  linear functions themselves (``LinearBounds``) are returned for callers that
  combine them with other bounds before concretizing over the box.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import torch
from torch import nn

from certify.certificates.networks import ElementwiseAffine, QuadraticFeatures  # the fixed layers live with the models
from certify.errors import UnsupportedError

EPS64 = float(torch.finfo(torch.float64).eps)
ROUNDING = 64 * EPS64
"""Relative outward widening applied to each relaxation offset and each final bound."""
TINY = 1e-300


# --- the internal form of a network: affine maps and elementwise activations -----------------------
@dataclass(frozen=True)
class AffineOp:
    """x -> x W^T + b (float64)."""

    weight: torch.Tensor  # (n_out, n_in)
    bias: torch.Tensor  # (n_out,)


@dataclass(frozen=True)
class Activation:
    """A monotone non-decreasing elementwise activation and what its relaxation needs.

    Attributes:
        name: for messages.
        fn: the activation in float64.
        derivative: f'.
        critical: given slopes k (a tensor), the points z >= 0 where f'(z) = k (``symmetric``: also -z),
            or None when f is ReLU (piecewise linear, handled by ``relu_relaxation``).
        symmetric: whether f' is even, so -critical(k) are critical points too.
        slack: an absolute error of torch's implementation beyond rounding (Softplus's linear threshold).
        curvature: an upper bound of |f''|.
    """

    name: str
    fn: Callable[[torch.Tensor], torch.Tensor]
    derivative: Callable[[torch.Tensor], torch.Tensor]
    critical: Callable[[torch.Tensor], torch.Tensor] | None
    symmetric: bool = False
    slack: float = 0.0
    curvature: float = 1.0
    """An upper bound of |f''| (widens the relaxation of very narrow intervals)."""


@dataclass(frozen=True)
class ActivationOp:
    activation: Activation


@dataclass(frozen=True)
class QuadraticOp:
    """z -> (1, z_1..z_n, z_k z_l for the listed pairs): a fixed quadratic feature map."""

    pairs: tuple[tuple[int, int], ...]
    n_in: int

    @property
    def n_out(self) -> int:
        return 1 + self.n_in + len(self.pairs)


Op = AffineOp | ActivationOp | QuadraticOp


def _tanh_critical(k: torch.Tensor) -> torch.Tensor:
    # 1 - tanh(z)^2 = k  ->  z = atanh(sqrt(1 - k))
    t = torch.sqrt(torch.clamp(1.0 - k, min=0.0, max=1.0))
    return torch.atanh(torch.clamp(t, max=1.0 - EPS64))


def _sigmoid_critical(k: torch.Tensor) -> torch.Tensor:
    # s (1 - s) = k  ->  s = (1 + sqrt(1 - 4k)) / 2, z = logit(s)
    s = 0.5 * (1.0 + torch.sqrt(torch.clamp(1.0 - 4.0 * k, min=0.0, max=1.0)))
    s = torch.clamp(s, max=1.0 - EPS64)
    return torch.log(s) - torch.log1p(-s)


def _softplus_activation(beta: float, threshold: float) -> Activation:
    def fn(z: torch.Tensor) -> torch.Tensor:
        return nn.functional.softplus(z, beta=beta, threshold=threshold)

    def derivative(z: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(beta * z)

    def critical(k: torch.Tensor) -> torch.Tensor:
        # sigmoid(beta z) = k  ->  z = logit(k) / beta
        kk = torch.clamp(k, min=TINY, max=1.0 - EPS64)
        return (torch.log(kk) - torch.log1p(-kk)) / beta

    # torch switches to the identity where beta z > threshold: an error of at most log1p(exp(-threshold)) / beta
    slack = float(torch.log1p(torch.exp(torch.tensor(-threshold, dtype=torch.float64)))) / beta
    return Activation(f"Softplus(beta={beta})", fn, derivative, critical, symmetric=False, slack=slack,
                      curvature=beta / 4.0)


RELU = Activation("ReLU", torch.relu, lambda z: (z > 0).to(z.dtype), None)
TANH = Activation("Tanh", torch.tanh, lambda z: 1.0 - torch.tanh(z) ** 2, _tanh_critical, symmetric=True,
                  curvature=0.8)
SIGMOID = Activation("Sigmoid", torch.sigmoid, lambda z: torch.sigmoid(z) * (1.0 - torch.sigmoid(z)),
                     _sigmoid_critical, symmetric=True, curvature=0.1)


def _linear_op(layer: nn.Linear) -> list[Op]:
    w = layer.weight.detach().to(torch.float64)
    b = (layer.bias.detach().to(torch.float64) if layer.bias is not None
         else torch.zeros(w.shape[0], dtype=torch.float64))
    return [AffineOp(w, b)]


def _elementwise_affine_op(layer: ElementwiseAffine) -> list[Op]:
    scale, shift = layer.scale.detach().to(torch.float64), layer.shift.detach().to(torch.float64)
    n = max(scale.numel(), shift.numel())
    return [AffineOp(torch.diag(scale.expand(n)), shift.expand(n).clone())]


LAYER_CONVERTERS: dict[type, Callable[[nn.Module], list[Op]]] = {
    nn.Linear: _linear_op,
    ElementwiseAffine: _elementwise_affine_op,
    nn.ReLU: lambda m: [ActivationOp(RELU)],
    nn.Tanh: lambda m: [ActivationOp(TANH)],
    nn.Sigmoid: lambda m: [ActivationOp(SIGMOID)],
    nn.Softplus: lambda m: [ActivationOp(_softplus_activation(float(m.beta), float(m.threshold)))],
    nn.Identity: lambda m: [],
    QuadraticFeatures: lambda m: [QuadraticOp(m.pairs, m.n_in)],
}
"""How each supported layer type becomes internal ops; add a type here to support it."""


def flatten_layers(network: nn.Module | Iterable[nn.Module]) -> list[nn.Module]:
    """The layers of a (nested) ``nn.Sequential`` or list of layers, in order."""
    if isinstance(network, nn.Sequential):
        items: Iterable[nn.Module] = network.children()
    elif isinstance(network, nn.Module):
        return [network]
    else:
        items = network
    out: list[nn.Module] = []
    for layer in items:
        out.extend(flatten_layers(layer) if isinstance(layer, nn.Sequential) else [layer])
    return out


def compile_network(network: nn.Module | Iterable[nn.Module]) -> list[Op]:
    """The network as internal ops (weights copied to float64, consecutive affine layers composed);
    raises TypeError for unsupported layers."""
    ops: list[Op] = []
    for layer in flatten_layers(network):
        converter = LAYER_CONVERTERS.get(type(layer))
        if converter is None:
            supported = ", ".join(sorted(t.__name__ for t in LAYER_CONVERTERS))
            raise UnsupportedError(f"bound propagation does not support the layer {type(layer).__name__}; "
                                   f"supported: {supported}")
        ops.extend(converter(layer))
    return _merge_affine(ops)


def _merge_affine(ops: list[Op]) -> list[Op]:
    """Consecutive affine maps composed into one (exact in real arithmetic; IBP of one affine map is exact)."""
    out: list[Op] = []
    for op in ops:
        if isinstance(op, AffineOp) and out and isinstance(out[-1], AffineOp):
            prev = out.pop()
            op = AffineOp(op.weight @ prev.weight, op.weight @ prev.bias + op.bias)
        out.append(op)
    return out


def evaluate(ops: Sequence[Op], x: torch.Tensor) -> torch.Tensor:
    """The compiled network at points x (..., d), float64."""
    x = x.to(torch.float64)
    for op in ops:
        if isinstance(op, AffineOp):
            x = x @ op.weight.T + op.bias
        elif isinstance(op, QuadraticOp):
            prods = [x[..., k] * x[..., m] for k, m in op.pairs]
            x = torch.cat([torch.ones_like(x[..., :1]), x, torch.stack(prods, -1)], -1)
        else:
            x = op.activation.fn(x)
    return x


def _as_ops(network: nn.Module | Iterable[nn.Module] | Sequence[Op]) -> list[Op]:
    if isinstance(network, (list, tuple)) and all(isinstance(o, (AffineOp, ActivationOp, QuadraticOp))
                                                  for o in network):
        return list(network)
    return compile_network(network)


def _boxes(low: torch.Tensor, high: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    low = torch.as_tensor(low, dtype=torch.float64)
    high = torch.as_tensor(high, dtype=torch.float64)
    if low.shape != high.shape:
        raise ValueError(f"low and high differ in shape: {tuple(low.shape)} vs {tuple(high.shape)}")
    if low.ndim == 1:
        low, high = low[None], high[None]
    if not bool(torch.all(low <= high)):
        raise ValueError("every box needs low <= high")
    return low, high


def _widen(lo: torch.Tensor, hi: torch.Tensor, magnitude: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    pad = ROUNDING * magnitude + TINY
    return lo - pad, hi + pad


# --- interval bound propagation -----------------------------------------------------------------
def _ibp_affine(op: AffineOp, lo: torch.Tensor, hi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    c, r = (lo + hi) / 2, (hi - lo) / 2
    mid = c @ op.weight.T + op.bias
    rad = r @ op.weight.abs().T
    mag = c.abs() @ op.weight.abs().T + op.bias.abs() + rad
    return _widen(mid - rad, mid + rad, mag)


def _ibp_activation(act: Activation, lo: torch.Tensor, hi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    flo, fhi = act.fn(lo), act.fn(hi)
    return _widen(flo - act.slack, fhi + act.slack, torch.maximum(flo.abs(), fhi.abs()))


def _ibp_quadratic(op: QuadraticOp, lo: torch.Tensor, hi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    p_lo, p_hi = [], []
    for k, m in op.pairs:
        if k == m:
            a, b = lo[:, k], hi[:, k]
            sq = torch.maximum(a * a, b * b)
            p_lo.append(torch.where((a <= 0) & (b >= 0), torch.zeros_like(a), torch.minimum(a * a, b * b)))
            p_hi.append(sq)
        else:
            c = torch.stack([lo[:, k] * lo[:, m], lo[:, k] * hi[:, m], hi[:, k] * lo[:, m], hi[:, k] * hi[:, m]])
            p_lo.append(c.min(0).values)
            p_hi.append(c.max(0).values)
    one = torch.ones_like(lo[:, :1])
    out_lo = torch.cat([one, lo, torch.stack(p_lo, -1)], -1)
    out_hi = torch.cat([one, hi, torch.stack(p_hi, -1)], -1)
    return _widen(out_lo, out_hi, torch.maximum(out_lo.abs(), out_hi.abs()))


def _ibp_op(op: Op, lo: torch.Tensor, hi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    if isinstance(op, AffineOp):
        return _ibp_affine(op, lo, hi)
    if isinstance(op, QuadraticOp):
        return _ibp_quadratic(op, lo, hi)
    return _ibp_activation(op.activation, lo, hi)


def interval_bounds(network, low: torch.Tensor, high: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """IBP bounds (B, n_out) of the network's outputs over each box [low, high] (B, d)."""
    lo, hi = _boxes(low, high)
    for op in _as_ops(network):
        lo, hi = _ibp_op(op, lo, hi)
    return lo, hi


# --- linear relaxations of activations ---------------------------------------------------------------
@dataclass(frozen=True)
class Relaxation:
    """slope_lo z + off_lo <= f(z) <= slope_hi z + off_hi for z in [l, u], elementwise (B, n)."""

    slope_lo: torch.Tensor
    off_lo: torch.Tensor
    slope_hi: torch.Tensor
    off_hi: torch.Tensor


def relu_relaxation(lo: torch.Tensor, hi: torch.Tensor) -> Relaxation:
    """The triangle relaxation: chord above, slope 0 or 1 below (whichever leaves less area)."""
    active, dead = lo >= 0, hi <= 0
    width = torch.clamp(hi - lo, min=TINY)
    chord = torch.where(active, torch.ones_like(lo), torch.where(dead, torch.zeros_like(lo), hi / width))
    chord_off = torch.where(active | dead, torch.zeros_like(lo), -chord * lo)
    lower = torch.where(active | (~dead & (hi >= -lo)), torch.ones_like(lo), torch.zeros_like(lo))
    pad = ROUNDING * (chord_off.abs() + chord.abs() * torch.maximum(lo.abs(), hi.abs())) + TINY
    return Relaxation(lower, torch.zeros_like(lo) - TINY, chord, chord_off + pad)


def parallel_relaxation(act: Activation, lo: torch.Tensor, hi: torch.Tensor) -> Relaxation:
    """Two lines of the chord's slope enclosing f on [lo, hi], offsets exact up to rounding."""
    if act.critical is None:
        return relu_relaxation(lo, hi)
    width = hi - lo
    flo, fhi = act.fn(lo), act.fn(hi)
    narrow = width <= 1e-9 * (1.0 + torch.maximum(lo.abs(), hi.abs()))
    chord = (fhi - flo) / torch.where(narrow, torch.ones_like(width), width)
    k = torch.where(narrow, act.derivative((lo + hi) / 2), torch.clamp(chord, min=0.0))
    z = act.critical(k)
    candidates = [lo, hi, torch.clamp(z, lo, hi)]
    if act.symmetric:
        candidates.append(torch.clamp(-z, lo, hi))
    pts = torch.stack(candidates)
    g = act.fn(pts) - k * pts
    off_lo, off_hi = g.min(dim=0).values, g.max(dim=0).values
    # the extremes of g may sit at a critical point computed with rounding error, where g is flat
    # to second order; and in narrow intervals the slope is a derivative, not the chord: widen by
    # curvature * width^2 plus rounding.
    scale = torch.maximum(flo.abs(), fhi.abs()) + k * torch.maximum(lo.abs(), hi.abs())
    pad = ROUNDING * scale + act.slack + TINY + torch.where(narrow, act.curvature * width**2, 1e3 * EPS64 * width)
    return Relaxation(k, off_lo - pad, k, off_hi + pad)


@dataclass(frozen=True)
class MatrixRelaxation:
    """a_lo z + c_lo <= q(z) <= a_hi z + c_hi over the input box, for a vector map q: a (B, n_out, n_in)."""

    a_lo: torch.Tensor
    c_lo: torch.Tensor
    a_hi: torch.Tensor
    c_hi: torch.Tensor


def quadratic_relaxation(op: QuadraticOp, lo: torch.Tensor, hi: torch.Tensor) -> MatrixRelaxation:
    """McCormick planes for z_k z_l (below c z_k + a z_l - a c, above d z_k + a z_l - a d with z_k in [a, b],
    z_l in [c, d]); for z_k^2 the tangent at the midpoint below and the chord above; 1 and z exactly."""
    batch, n = lo.shape
    n_out = op.n_out
    a_lo = torch.zeros(batch, n_out, n, dtype=torch.float64)
    c_lo = torch.zeros(batch, n_out, dtype=torch.float64)
    c_lo[:, 0] = 1.0
    idx = torch.arange(n)
    a_lo[:, 1 + idx, idx] = 1.0
    a_hi, c_hi = a_lo.clone(), c_lo.clone()
    scale = torch.maximum(lo.abs(), hi.abs())
    for u, (k, m) in enumerate(op.pairs, start=1 + n):
        a, b, c, d = lo[:, k], hi[:, k], lo[:, m], hi[:, m]
        if k == m:
            mid = (a + b) / 2
            a_lo[:, u, k], c_lo[:, u] = 2 * mid, -mid * mid
            a_hi[:, u, k], c_hi[:, u] = a + b, -a * b
        else:
            a_lo[:, u, k], a_lo[:, u, m], c_lo[:, u] = c, a, -a * c
            a_hi[:, u, k], a_hi[:, u, m], c_hi[:, u] = d, a, -a * d
        pad = ROUNDING * (2 * scale[:, k] * scale[:, m] + c_lo[:, u].abs() + c_hi[:, u].abs()) + TINY
        c_lo[:, u] -= pad
        c_hi[:, u] += pad
    return MatrixRelaxation(a_lo, c_lo, a_hi, c_hi)


# --- CROWN -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LinearBounds:
    """For every box b: A_lo[b] x + c_lo[b] <= net(x) <= A_hi[b] x + c_hi[b] for x in box b.

    Shapes: A (B, m, d), c (B, m); ``slack`` (B, m) is the rounding allowance added on concretizing.
    """

    a_lo: torch.Tensor
    c_lo: torch.Tensor
    a_hi: torch.Tensor
    c_hi: torch.Tensor
    slack: torch.Tensor

    def concretize(self, low: torch.Tensor, high: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The lowest lower and highest upper value of the two linear functions over each box (B, m)."""
        low, high = _boxes(low, high)
        c, r = ((low + high) / 2)[:, :, None], ((high - low) / 2)[:, :, None]
        lo = (self.a_lo @ c).squeeze(-1) - (self.a_lo.abs() @ r).squeeze(-1) + self.c_lo
        hi = (self.a_hi @ c).squeeze(-1) + (self.a_hi.abs() @ r).squeeze(-1) + self.c_hi
        extent = c.abs() + r
        mag = torch.maximum((self.a_lo.abs() @ extent).squeeze(-1), (self.a_hi.abs() @ extent).squeeze(-1))
        pad = ROUNDING * (mag + self.c_lo.abs() + self.c_hi.abs()) + self.slack + TINY
        return lo - pad, hi + pad


def _backward(ops: Sequence[Op], relaxations: Sequence[Relaxation | MatrixRelaxation | None],
              batch: int) -> LinearBounds:
    """Linear bounds of the outputs of ``ops`` in terms of its input, given each activation's relaxation.

    Until the first activation (from the output back) the lower and upper functions coincide and
    are computed once; the identity the pass starts from is never materialized.
    """
    if not any(isinstance(op, AffineOp) for op in ops):
        raise ValueError("a network needs at least one affine layer")
    a_lo: torch.Tensor | None = None  # None: the identity
    a_hi: torch.Tensor | None = None
    c_lo = c_hi = mag = torch.zeros((), dtype=torch.float64)
    for op, rel in zip(reversed(ops), reversed(relaxations), strict=True):
        if isinstance(op, AffineOp):
            if a_lo is None:
                a_lo = a_hi = op.weight.expand(batch, *op.weight.shape)
                c_lo, c_hi, mag = c_lo + op.bias, c_hi + op.bias, mag + op.bias.abs()
            elif a_lo is a_hi:
                c = a_lo @ op.bias
                c_lo, c_hi = c_lo + c, c_hi + c
                mag = mag + a_lo.abs() @ op.bias.abs()
                a_lo = a_hi = a_lo @ op.weight
            else:
                c_lo, c_hi = c_lo + a_lo @ op.bias, c_hi + a_hi @ op.bias
                mag = mag + torch.maximum(a_lo.abs() @ op.bias.abs(), a_hi.abs() @ op.bias.abs())
                a_lo, a_hi = a_lo @ op.weight, a_hi @ op.weight
            continue
        assert rel is not None
        if isinstance(rel, MatrixRelaxation):
            if a_lo is None:  # the network ends in the feature map
                a_lo = a_hi = torch.eye(op.n_out, dtype=torch.float64).expand(batch, op.n_out, op.n_out)
            off_mag = torch.maximum(rel.c_lo.abs(), rel.c_hi.abs())[..., None]
            pos_lo = a_lo.clamp(min=0)
            neg_lo = a_lo - pos_lo
            pos_hi = a_hi.clamp(min=0)
            neg_hi = a_hi - pos_hi
            c_lo = c_lo + (pos_lo @ rel.c_lo[..., None] + neg_lo @ rel.c_hi[..., None])[..., 0]
            c_hi = c_hi + (pos_hi @ rel.c_hi[..., None] + neg_hi @ rel.c_lo[..., None])[..., 0]
            mag = mag + torch.maximum((a_lo.abs() @ off_mag)[..., 0], (a_hi.abs() @ off_mag)[..., 0])
            a_lo, a_hi = pos_lo @ rel.a_lo + neg_lo @ rel.a_hi, pos_hi @ rel.a_hi + neg_hi @ rel.a_lo
            continue
        if a_lo is None:  # the network ends in an activation
            n = rel.slope_lo.shape[-1]
            a_lo = a_hi = torch.eye(n, dtype=torch.float64).expand(batch, n, n)
        sl, ol, sh, oh = (t[:, None, :] for t in (rel.slope_lo, rel.off_lo, rel.slope_hi, rel.off_hi))
        off_mag = torch.maximum(ol.abs(), oh.abs())
        pos_lo = a_lo.clamp(min=0)
        neg_lo = a_lo - pos_lo
        if a_lo is a_hi:
            pos_hi, neg_hi = pos_lo, neg_lo
            mag = mag + ((pos_lo - neg_lo) * off_mag).sum(-1)
        else:
            pos_hi = a_hi.clamp(min=0)
            neg_hi = a_hi - pos_hi
            mag = mag + torch.maximum(((pos_lo - neg_lo) * off_mag).sum(-1), ((pos_hi - neg_hi) * off_mag).sum(-1))
        c_lo = c_lo + (pos_lo * ol + neg_lo * oh).sum(-1)
        c_hi = c_hi + (pos_hi * oh + neg_hi * ol).sum(-1)
        a_lo = pos_lo * sl + neg_lo * sh
        a_hi = pos_hi * sh + neg_hi * sl
    assert a_lo is not None and a_hi is not None
    shape = a_lo.shape[:2]
    c_lo, c_hi, mag = (t.expand(shape).clone() for t in (c_lo, c_hi, mag))
    return LinearBounds(a_lo, c_lo, a_hi, c_hi, ROUNDING * mag)


def linear_bounds(network, low: torch.Tensor, high: torch.Tensor,
                  intermediate: str = "crown") -> tuple[LinearBounds, tuple[torch.Tensor, torch.Tensor]]:
    """CROWN: linear bounds of the outputs over each box, and their concretization (lower, upper) (B, n_out).

    ``intermediate``: how pre-activation intervals are found, "crown" (a backward pass per
    activation layer, intersected with IBP; tighter) or "ibp" (CROWN-IBP; cheaper).
    """
    if intermediate not in ("crown", "ibp"):
        raise ValueError(f"intermediate must be 'crown' or 'ibp', got {intermediate!r}")
    ops = _as_ops(network)
    low, high = _boxes(low, high)
    batch = low.shape[0]
    relaxations: list[Relaxation | MatrixRelaxation | None] = []
    ibp_lo, ibp_hi = low, high
    for j, op in enumerate(ops):
        if isinstance(op, AffineOp):
            ibp_lo, ibp_hi = _ibp_affine(op, ibp_lo, ibp_hi)
            relaxations.append(None)
            continue
        pre_lo, pre_hi = ibp_lo, ibp_hi
        if intermediate == "crown" and any(not isinstance(o, AffineOp) for o in ops[:j]):  # else IBP is exact
            lo, hi = _backward(ops[:j], relaxations, batch).concretize(low, high)
            pre_lo, pre_hi = torch.maximum(pre_lo, lo), torch.minimum(pre_hi, hi)
        if isinstance(op, QuadraticOp):
            relaxations.append(quadratic_relaxation(op, pre_lo, pre_hi))
        else:
            relaxations.append(parallel_relaxation(op.activation, pre_lo, pre_hi))
        ibp_lo, ibp_hi = _ibp_op(op, pre_lo, pre_hi)
    lb = _backward(ops, relaxations, batch)
    lo, hi = lb.concretize(low, high)
    if not isinstance(ops[-1], AffineOp):  # a final nonlinearity: its relaxation is applied, IBP may be tighter
        lo, hi = torch.maximum(lo, ibp_lo), torch.minimum(hi, ibp_hi)
    return lb, (lo, hi)


def crown_bounds(network, low: torch.Tensor, high: torch.Tensor,
                 intermediate: str = "crown") -> tuple[torch.Tensor, torch.Tensor]:
    """CROWN bounds (B, n_out) of the network's outputs over each box, intersected with IBP."""
    _, (lo, hi) = linear_bounds(network, low, high, intermediate)
    ilo, ihi = interval_bounds(network, low, high)
    return torch.maximum(lo, ilo), torch.minimum(hi, ihi)


BOUND_METHODS: dict[str, Callable[..., tuple[torch.Tensor, torch.Tensor]]] = {
    "ibp": interval_bounds,
    "crown": crown_bounds,
    "crown-ibp": lambda net, low, high: crown_bounds(net, low, high, intermediate="ibp"),
}
"""Bound methods by name (the CLI's ``--bounds``)."""
