"""Interval arithmetic over torch float64 tensors, and the "interval" array namespace.

An ``Interval`` is a pair of tensors ``lo <= hi`` (any shape; batched boxes have
shape (B, d)). Sums, differences, products, quotients and the namespace's
functions (sin, cos, tan, arctan, sqrt, abs, clip, minimum, maximum, where_positive, rint) return
intervals that contain
the function's value at every point of the operands' intervals (for ``where_positive(g, a, b)``: the
hull of a and b where the sign of g is not known): every result is
rounded outward (``torch.nextafter`` after each arithmetic operation, a few ulps
for library functions), and sin/cos/tan are bounded on arbitrary-width intervals
(the extremes inside the interval are found from the periods, poles of tan give
an unbounded result). Interval arithmetic ignores correlations between operands
(x - x is [lo - hi, hi - lo]), so bounds are sound but widen with the box.

With ``interval_namespace()`` (passed as ``xp``; ``certify.arrays`` does not know it) an environment's one
dynamics definition ``step(state, action, xp)`` maps a box of states and a box of
actions to a box containing every successor state, and its one constraint margin
``constraint_margin(state, xp)`` maps a box of states to an interval containing every margin
(``verifiers.unsafe_sets``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch

from certify.arrays import ArrayNamespace

EPS64 = float(torch.finfo(torch.float64).eps)
LIBM_ULPS = 8.0
"""How many ulps a library function (sin, atan, ...) may be off; results are widened by this much."""
_INF = float("inf")


def _down(x: torch.Tensor) -> torch.Tensor:
    return torch.nextafter(x, torch.full_like(x, -_INF))


def _up(x: torch.Tensor) -> torch.Tensor:
    return torch.nextafter(x, torch.full_like(x, _INF))


def _libm(lo: torch.Tensor, hi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Widen results of library functions by a few ulps (plus the smallest normal number)."""
    pad_lo = LIBM_ULPS * EPS64 * lo.abs() + 1e-300
    pad_hi = LIBM_ULPS * EPS64 * hi.abs() + 1e-300
    return lo - pad_lo, hi + pad_hi


def _tensor(x: Any, like: torch.Tensor | None = None) -> torch.Tensor:
    t = torch.as_tensor(x, dtype=torch.float64)
    return t if like is None else t.to(like.device)


@dataclass(frozen=True)
class Interval:
    """The set of arrays between ``lo`` and ``hi`` (elementwise, float64)."""

    lo: torch.Tensor
    hi: torch.Tensor

    __array_ufunc__ = None  # numpy scalars on the left defer to our reflected operators

    def __post_init__(self) -> None:
        lo, hi = _tensor(self.lo), _tensor(self.hi)
        lo, hi = torch.broadcast_tensors(lo, hi)
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    # --- construction and queries ---------------------------------------------------------------
    @classmethod
    def point(cls, x: Any) -> Interval:
        t = _tensor(x)
        return cls(t, t)

    @classmethod
    def around(cls, center: Any, radius: Any) -> Interval:
        c, r = _tensor(center), _tensor(radius)
        return cls(_down(c - r), _up(c + r))

    @property
    def shape(self) -> torch.Size:
        return self.lo.shape

    @property
    def width(self) -> torch.Tensor:
        return self.hi - self.lo

    @property
    def mid(self) -> torch.Tensor:
        return (self.lo + self.hi) / 2

    def contains(self, x: Any) -> torch.Tensor:
        """Whether each x lies in the interval (elementwise, broadcasting)."""
        t = _tensor(x)
        return (t >= self.lo) & (t <= self.hi)

    def __getitem__(self, index: Any) -> Interval:
        return Interval(self.lo[index], self.hi[index])

    def __repr__(self) -> str:
        return f"Interval(lo={self.lo.tolist()}, hi={self.hi.tolist()})"

    # --- arithmetic ------------------------------------------------------------------------------
    def __add__(self, other: Any) -> Interval:
        o = as_interval(other)
        return Interval(_down(self.lo + o.lo), _up(self.hi + o.hi))

    __radd__ = __add__

    def __neg__(self) -> Interval:
        return Interval(-self.hi, -self.lo)

    def __sub__(self, other: Any) -> Interval:
        o = as_interval(other)
        return Interval(_down(self.lo - o.hi), _up(self.hi - o.lo))

    def __rsub__(self, other: Any) -> Interval:
        return as_interval(other) - self

    def __mul__(self, other: Any) -> Interval:
        o = as_interval(other)
        products = torch.stack(torch.broadcast_tensors(self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi))
        products = torch.nan_to_num(products, nan=0.0, posinf=_INF, neginf=-_INF)  # 0 * inf: the factor 0 is exact
        return Interval(_down(products.min(0).values), _up(products.max(0).values))

    __rmul__ = __mul__

    def reciprocal(self) -> Interval:
        """1 / x; unbounded where the interval contains 0."""
        has_zero = (self.lo <= 0) & (self.hi >= 0)
        lo = torch.where(has_zero, torch.full_like(self.lo, -_INF), _down(1.0 / self.hi))
        hi = torch.where(has_zero, torch.full_like(self.hi, _INF), _up(1.0 / self.lo))
        return Interval(lo, hi)

    def __truediv__(self, other: Any) -> Interval:
        o = as_interval(other)
        exact = (o.lo == o.hi) & (o.lo != 0)
        if bool(exact.all()):  # division by a constant: one rounding, not two
            q = torch.stack(torch.broadcast_tensors(self.lo / o.lo, self.hi / o.lo))
            return Interval(_down(q.min(0).values), _up(q.max(0).values))
        return self * o.reciprocal()

    def __rtruediv__(self, other: Any) -> Interval:
        return as_interval(other) / self

    def __pow__(self, exponent: int) -> Interval:
        if not isinstance(exponent, int) or exponent < 0:
            raise ValueError(f"intervals support non-negative integer powers only, got {exponent!r}")
        if exponent == 0:
            return Interval(torch.ones_like(self.lo), torch.ones_like(self.hi))
        if exponent % 2 == 1:
            lo, hi = self.lo**exponent, self.hi**exponent
        else:
            a, b = self.lo.abs() ** exponent, self.hi.abs() ** exponent
            straddles = (self.lo <= 0) & (self.hi >= 0)
            lo = torch.where(straddles, torch.zeros_like(a), torch.minimum(a, b))
            hi = torch.maximum(a, b)
        lo, hi = _libm(lo, hi)
        return Interval(lo, hi)


def as_interval(x: Any) -> Interval:
    """An interval as is; a number or array as the degenerate interval [x, x]."""
    return x if isinstance(x, Interval) else Interval.point(x)


# --- functions ------------------------------------------------------------------------------------
def _periodic(x: Interval, fn, peak: float, trough: float) -> Interval:
    """Bounds of a 2*pi-periodic fn in [-1, 1] with maxima at peak + 2 pi k and minima at trough + 2 pi k."""
    two_pi = 2.0 * math.pi
    lo, hi = x.lo, x.hi
    f_lo, f_hi = fn(lo), fn(hi)
    out_lo, out_hi = torch.minimum(f_lo, f_hi), torch.maximum(f_lo, f_hi)
    tol = 1e-9 * (1.0 + torch.maximum(lo.abs(), hi.abs()))  # include an extreme that rounding might push out
    first_peak = peak + two_pi * torch.ceil((lo - tol - peak) / two_pi)
    first_trough = trough + two_pi * torch.ceil((lo - tol - trough) / two_pi)
    out_hi = torch.where(first_peak <= hi + tol, torch.ones_like(out_hi), out_hi)
    out_lo = torch.where(first_trough <= hi + tol, -torch.ones_like(out_lo), out_lo)
    wide = ~torch.isfinite(lo) | ~torch.isfinite(hi) | (hi - lo >= two_pi)
    out_lo = torch.where(wide, -torch.ones_like(out_lo), out_lo)
    out_hi = torch.where(wide, torch.ones_like(out_hi), out_hi)
    out_lo, out_hi = _libm(out_lo, out_hi)
    return Interval(out_lo.clamp(min=-1.0), out_hi.clamp(max=1.0))


def sin(x: Any) -> Interval:
    return _periodic(as_interval(x), torch.sin, peak=math.pi / 2, trough=-math.pi / 2)


def cos(x: Any) -> Interval:
    return _periodic(as_interval(x), torch.cos, peak=0.0, trough=math.pi)


def tan(x: Any) -> Interval:
    """Monotone between poles; (-inf, inf) where [lo, hi] may contain a pole pi/2 + k pi."""
    x = as_interval(x)
    tol = 1e-9 * (1.0 + torch.maximum(x.lo.abs(), x.hi.abs()))
    first_pole = math.pi / 2 + math.pi * torch.ceil((x.lo - tol - math.pi / 2) / math.pi)
    pole = (first_pole <= x.hi + tol) | ~torch.isfinite(x.lo) | ~torch.isfinite(x.hi)
    lo, hi = _libm(torch.tan(x.lo), torch.tan(x.hi))
    return Interval(torch.where(pole, torch.full_like(lo, -_INF), lo), torch.where(pole, torch.full_like(hi, _INF), hi))


def _monotone(x: Any, fn) -> Interval:
    x = as_interval(x)
    lo, hi = _libm(fn(x.lo), fn(x.hi))
    return Interval(lo, hi)


def arctan(x: Any) -> Interval:
    out = _monotone(x, torch.atan)
    return Interval(out.lo.clamp(min=-math.pi / 2 - 1e-12), out.hi.clamp(max=math.pi / 2 + 1e-12))


def sqrt(x: Any) -> Interval:
    """sqrt over the part of the interval where x >= 0 (the function's domain)."""
    x = as_interval(x)
    out = _monotone(Interval(x.lo.clamp(min=0.0), x.hi.clamp(min=0.0)), torch.sqrt)
    return Interval(out.lo.clamp(min=0.0), out.hi)


def abs_(x: Any) -> Interval:
    x = as_interval(x)
    straddles = (x.lo < 0) & (x.hi > 0)
    a, b = x.lo.abs(), x.hi.abs()
    lo = torch.where(straddles, torch.zeros_like(a), torch.minimum(a, b))
    return Interval(lo, torch.maximum(a, b))


def clip(x: Any, low: Any, high: Any) -> Interval:
    """clip is monotone in x: clip the endpoints (bounds may be numbers, tensors or intervals)."""
    x, lo_b, hi_b = as_interval(x), as_interval(low), as_interval(high)
    lo = torch.minimum(torch.maximum(x.lo, lo_b.lo), hi_b.lo)
    hi = torch.minimum(torch.maximum(x.hi, lo_b.hi), hi_b.hi)
    return Interval(lo, hi)


def minimum(a: Any, b: Any) -> Interval:
    """min is monotone in both arguments: the minimum of the endpoints (exact, no rounding)."""
    a, b = as_interval(a), as_interval(b)
    return Interval(torch.minimum(*torch.broadcast_tensors(a.lo, b.lo)),
                    torch.minimum(*torch.broadcast_tensors(a.hi, b.hi)))


def maximum(a: Any, b: Any) -> Interval:
    a, b = as_interval(a), as_interval(b)
    return Interval(torch.maximum(*torch.broadcast_tensors(a.lo, b.lo)),
                    torch.maximum(*torch.broadcast_tensors(a.hi, b.hi)))


def where_positive(g: Any, a: Any, b: Any) -> Interval:
    """a where g > 0 for certain (g.lo > 0), b where g <= 0 for certain (g.hi <= 0), else the hull of both."""
    g, a, b = as_interval(g), as_interval(a), as_interval(b)
    pos, nonpos = g.lo > 0, g.hi <= 0
    lo = torch.where(pos, a.lo, torch.where(nonpos, b.lo, torch.minimum(a.lo, b.lo)))
    hi = torch.where(pos, a.hi, torch.where(nonpos, b.hi, torch.maximum(a.hi, b.hi)))
    return Interval(lo, hi)


def rint(x: Any) -> Interval:
    """Rounding is monotone: round the endpoints (exact)."""
    x = as_interval(x)
    return Interval(torch.round(x.lo), torch.round(x.hi))


def unstack(x: Any) -> list[Interval]:
    x = as_interval(x)
    return [Interval(x.lo[..., k], x.hi[..., k]) for k in range(x.shape[-1])]


def stack(parts: Sequence[Any]) -> Interval:
    ivs = [as_interval(p) for p in parts]
    los = torch.broadcast_tensors(*[iv.lo for iv in ivs])
    his = torch.broadcast_tensors(*[iv.hi for iv in ivs])
    return Interval(torch.stack(los, dim=-1), torch.stack(his, dim=-1))


def interval_namespace() -> ArrayNamespace:
    """The "interval" ``ArrayNamespace``: a dynamics function maps boxes to boxes containing every image."""
    return ArrayNamespace(name="interval", sin=sin, cos=cos, tan=tan, arctan=arctan, sqrt=sqrt, abs=abs_,
                          clip=clip, unstack=unstack, stack=stack, minimum=minimum, maximum=maximum,
                          where_positive=where_positive, rint=rint)


def successor_box(step, states: Interval, actions: Any) -> Interval:
    """The interval successor of ``step(state, action, xp)`` over a box of states and a box (or point) of actions."""
    return step(states, as_interval(actions), interval_namespace())
