"""Affine arithmetic over torch float64: values as affine functions of the box's noise symbols, plus an error.

An ``AffineForm`` is x = c + sum_k g_k e_k + [-err, err] with noise symbols
e_k in [-1, 1] shared by every quantity computed from the same box (a box of
states [low, high] is s = mid + rad * e). Sums and scalar products are exact in
the symbols; a product of forms keeps its first-order part and moves the rest to
``err``; a nonlinear function f is replaced by its chord-slope relaxation
f(x) in k x + [b_lo, b_hi] over the form's range (offsets from the extremes of
f(x) - k x, found at the range's ends, at breakpoints, and where f'(x) = k), so
the result keeps the slope k times x's symbols. Every operation widens ``err``
by the rounding of the quantities involved.

Unlike interval arithmetic, correlations survive: x + dt * h(x) - x is
dt * h(x) up to rounding, not a box twice as wide. With ``affine_namespace()``
an environment's one dynamics definition maps a box of states to affine forms of
its successors in the state box's symbols: what condition 2's coupled bound
(C(s) - C(f(s)) with s and f(s) correlated) needs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import torch

from certify.arrays import ArrayNamespace
from verifiers.intervals import Interval

EPS64 = float(torch.finfo(torch.float64).eps)
ROUND = 16 * EPS64
"""Relative rounding allowance per operation (libm functions included)."""
_INF = float("inf")


@dataclass(frozen=True)
class AffineForm:
    """c + gens . e + [-err, err]: ``centre`` (...,), ``gens`` (..., n), ``err`` (...,) >= 0."""

    centre: torch.Tensor
    gens: torch.Tensor
    err: torch.Tensor

    __array_ufunc__ = None

    @property
    def radius(self) -> torch.Tensor:
        return self.gens.abs().sum(-1) + self.err

    @property
    def n_symbols(self) -> int:
        return self.gens.shape[-1]

    def interval(self) -> Interval:
        r = self.radius
        pad = ROUND * (self.centre.abs() + r)
        return Interval(self.centre - r - pad, self.centre + r + pad)

    def _rounded(self) -> AffineForm:
        pad = ROUND * (self.centre.abs() + self.radius) + 1e-300
        return AffineForm(self.centre, self.gens, self.err + pad)

    # --- arithmetic ----------------------------------------------------------------------------------
    def __add__(self, other: Any) -> AffineForm:
        o = _coerce(other, self)
        return AffineForm(self.centre + o.centre, self.gens + o.gens, self.err + o.err)._rounded()

    __radd__ = __add__

    def __neg__(self) -> AffineForm:
        return AffineForm(-self.centre, -self.gens, self.err)

    def __sub__(self, other: Any) -> AffineForm:
        return self + (-_coerce(other, self))

    def __rsub__(self, other: Any) -> AffineForm:
        return _coerce(other, self) - self

    def __mul__(self, other: Any) -> AffineForm:
        if not isinstance(other, AffineForm):
            s = torch.as_tensor(other, dtype=torch.float64)
            return AffineForm(self.centre * s, self.gens * s[..., None], self.err * s.abs())._rounded()
        rx, ry = self.radius, other.radius
        centre = self.centre * other.centre
        gens = self.gens * other.centre[..., None] + other.gens * self.centre[..., None]
        err = self.centre.abs() * other.err + other.centre.abs() * self.err + rx * ry
        return AffineForm(centre, gens, err)._rounded()

    __rmul__ = __mul__

    def __truediv__(self, other: Any) -> AffineForm:
        if not isinstance(other, AffineForm):
            return self * (1.0 / torch.as_tensor(other, dtype=torch.float64))
        return self * reciprocal(other)

    def __rtruediv__(self, other: Any) -> AffineForm:
        return _coerce(other, self) * reciprocal(self)


def _coerce(x: Any, like: AffineForm) -> AffineForm:
    if isinstance(x, AffineForm):
        return x
    if isinstance(x, Interval):
        c, r = x.mid, (x.hi - x.lo) / 2
        c, r = torch.broadcast_tensors(c, r)
        return AffineForm(c, torch.zeros(*c.shape, like.n_symbols, dtype=torch.float64), r + ROUND * c.abs())
    c = torch.as_tensor(x, dtype=torch.float64).expand_as(like.centre) if torch.as_tensor(x).ndim == 0 else \
        torch.as_tensor(x, dtype=torch.float64)
    return AffineForm(c, torch.zeros(*c.shape, like.n_symbols, dtype=torch.float64), torch.zeros_like(c))


def from_box(low: torch.Tensor, high: torch.Tensor) -> AffineForm:
    """The box (B, d) as forms: coordinate j is mid_j + rad_j e_j (d symbols)."""
    low, high = torch.as_tensor(low, dtype=torch.float64), torch.as_tensor(high, dtype=torch.float64)
    mid, rad = (low + high) / 2, (high - low) / 2
    gens = torch.diag_embed(rad)
    return AffineForm(mid, gens, ROUND * (mid.abs() + rad))


# --- nonlinear functions: chord-slope relaxations --------------------------------------------------------
Critical = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], list[torch.Tensor]]


def _apply(x: AffineForm, fn: Callable[[torch.Tensor], torch.Tensor], critical: Critical,
           fallback: Callable[[Interval], Interval]) -> AffineForm:
    """f(x) as k x + [b_lo, b_hi] on x's range; where that fails (narrow, unbounded), the interval ``fallback``."""
    rng = x.interval()
    lo, hi = rng.lo, rng.hi
    width = hi - lo
    flo, fhi = fn(lo), fn(hi)
    usable = torch.isfinite(lo) & torch.isfinite(hi) & (width > 1e-9 * (1 + torch.maximum(lo.abs(), hi.abs())))
    safe_w = torch.where(usable, width, torch.ones_like(width))
    k = torch.where(usable, (fhi - flo) / safe_w, torch.zeros_like(width))
    pts = [lo, hi] + [torch.minimum(torch.maximum(p, lo), hi) for p in critical(k, lo, hi)]
    pts_t = torch.stack(torch.broadcast_tensors(*pts))
    g = fn(pts_t) - k * pts_t
    b_lo, b_hi = g.min(0).values, g.max(0).values
    ok = usable & torch.isfinite(b_lo) & torch.isfinite(b_hi)
    scale = torch.maximum(flo.abs(), fhi.abs()) + k.abs() * torch.maximum(lo.abs(), hi.abs())
    pad = ROUND * scale + 1e3 * EPS64 * torch.where(ok, width, torch.zeros_like(width)) + 1e-300
    relaxed = AffineForm(k * x.centre + (b_lo + b_hi) / 2, x.gens * k[..., None],
                         k.abs() * x.err + (b_hi - b_lo) / 2 + pad)._rounded()
    iv = fallback(rng)
    box = _coerce(iv, x)
    ok_g = ok[..., None]
    return AffineForm(torch.where(ok, relaxed.centre, box.centre), torch.where(ok_g, relaxed.gens, box.gens),
                      torch.where(ok, relaxed.err, box.err))


def _shifted_points(base: torch.Tensor, period: float, lo: torch.Tensor, count: int = 4) -> list[torch.Tensor]:
    n0 = torch.floor((lo - period) / period)
    return [base + period * (n0 + j) for j in range(count + 1)]


def sin(x: Any) -> AffineForm:
    from verifiers.intervals import sin as isin

    def critical(k, lo, hi):
        a = torch.acos(torch.clamp(k, -1.0, 1.0))  # cos z = k
        return _shifted_points(a, 2 * math.pi, lo) + _shifted_points(-a, 2 * math.pi, lo)

    def guarded(rng: Interval) -> Interval:
        return isin(rng)

    x = _ensure(x)
    wide = x.interval().width >= 2 * math.pi
    out = _apply(x, torch.sin, critical, guarded)
    if bool(wide.any()):
        box = _coerce(isin(x.interval()), x)
        out = AffineForm(torch.where(wide, box.centre, out.centre), torch.where(wide[..., None], box.gens, out.gens),
                         torch.where(wide, box.err, out.err))
    return out


def cos(x: Any) -> AffineForm:
    return sin(_ensure(x) + math.pi / 2)


def tan(x: Any) -> AffineForm:
    from verifiers.intervals import tan as itan

    x = _ensure(x)
    pole = ~torch.isfinite(itan(x.interval()).hi)

    def critical(k, lo, hi):
        a = torch.acos(torch.clamp(1.0 / torch.sqrt(torch.clamp(k, min=1.0)), -1.0, 1.0))  # 1 / cos^2 z = k
        return _shifted_points(a, math.pi, lo) + _shifted_points(-a, math.pi, lo)

    out = _apply(x, torch.tan, critical, itan)
    inf = torch.full_like(out.err, _INF)
    return AffineForm(out.centre, torch.where(pole[..., None], torch.zeros_like(out.gens), out.gens),
                      torch.where(pole, inf, out.err))


def arctan(x: Any) -> AffineForm:
    from verifiers.intervals import arctan as iatan

    def critical(k, lo, hi):
        z = torch.sqrt(torch.clamp(1.0 / torch.clamp(k, min=1e-300) - 1.0, min=0.0))  # 1 / (1 + z^2) = k
        return [z, -z]

    return _apply(_ensure(x), torch.atan, critical, iatan)


def sqrt(x: Any) -> AffineForm:
    from verifiers.intervals import sqrt as isqrt

    x = _ensure(x)
    neg = x.interval().lo < 0

    def critical(k, lo, hi):
        return [1.0 / (4.0 * torch.clamp(k, min=1e-150) ** 2)]  # 1 / (2 sqrt z) = k

    out = _apply(x, lambda t: torch.sqrt(torch.clamp(t, min=0.0)), critical, isqrt)
    box = _coerce(isqrt(x.interval()), x)  # a range reaching below 0: the interval over the domain
    return AffineForm(torch.where(neg, box.centre, out.centre), torch.where(neg[..., None], box.gens, out.gens),
                      torch.where(neg, box.err, out.err))


def abs_(x: Any) -> AffineForm:
    from verifiers.intervals import abs_ as iabs

    return _apply(_ensure(x), torch.abs, lambda k, lo, hi: [torch.zeros_like(lo)], iabs)


def clip(x: Any, low: float, high: float) -> AffineForm:
    from verifiers.intervals import clip as iclip

    lo_c = torch.as_tensor(low, dtype=torch.float64)
    hi_c = torch.as_tensor(high, dtype=torch.float64)

    def critical(k, lo, hi):
        return [lo_c.expand_as(lo), hi_c.expand_as(lo)]

    x = _ensure(x)
    rng = x.interval()
    inside = (rng.lo >= lo_c) & (rng.hi <= hi_c)  # clip is the identity on the whole range: exact
    out = _apply(x, lambda t: torch.minimum(torch.maximum(t, lo_c), hi_c), critical, lambda r: iclip(r, low, high))
    return AffineForm(torch.where(inside, x.centre, out.centre), torch.where(inside[..., None], x.gens, out.gens),
                      torch.where(inside, x.err, out.err))


def reciprocal(x: AffineForm) -> AffineForm:
    rng = x.interval()
    ok = (rng.lo > 0) | (rng.hi < 0)

    def critical(k, lo, hi):
        z = 1.0 / torch.sqrt(torch.clamp(-k, min=1e-300))  # -1 / z^2 = k
        return [z, -z]

    out = _apply(x, lambda t: 1.0 / t, critical, lambda r: r.reciprocal())
    return AffineForm(out.centre, torch.where(ok[..., None], out.gens, torch.zeros_like(out.gens)),
                      torch.where(ok, out.err, torch.full_like(out.err, _INF)))


def _ensure(x: Any) -> AffineForm:
    if not isinstance(x, AffineForm):
        raise TypeError(f"expected an AffineForm, got {type(x).__name__}")
    return x


def unstack(x: AffineForm) -> list[AffineForm]:
    return [AffineForm(x.centre[..., j], x.gens[..., j, :], x.err[..., j]) for j in range(x.centre.shape[-1])]


def stack(parts: Sequence[AffineForm]) -> AffineForm:
    return AffineForm(torch.stack([p.centre for p in parts], -1), torch.stack([p.gens for p in parts], -2),
                      torch.stack([p.err for p in parts], -1))


def affine_namespace() -> ArrayNamespace:
    """The "affine" ``ArrayNamespace``: a dynamics function maps affine forms of a box to forms of the images."""
    return ArrayNamespace(name="affine", sin=sin, cos=cos, tan=tan, arctan=arctan, sqrt=sqrt, abs=abs_, clip=clip,
                          unstack=unstack, stack=stack)


def constant_forms(values: torch.Tensor, n_symbols: int) -> AffineForm:
    """Constants (..., m) as forms with ``n_symbols`` zero generators."""
    v = torch.as_tensor(values, dtype=torch.float64)
    return AffineForm(v, torch.zeros(*v.shape, n_symbols, dtype=torch.float64), torch.zeros_like(v))
