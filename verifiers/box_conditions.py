"""The Definition 3.2 conditions as ``BoxProperty`` objects over boxes of states.

The certificate is seen through a small protocol, ``BoundableCertificate``:
``layers(i)`` is C(., i) as a feed-forward stack over *raw states* (input
normalization as an affine layer first, the parameterization's output transform
last, all of them layers ``verifiers.bounds`` can bound), and ``eps(i)`` the
margin. ``LayeredCertificate`` implements it from two callables; the one adapter
for the project's certificates, neural MLP (``certify.certificates.Certificate``)
and convex (``certify.certificates.ConvexCertificate``), is ``from_certificate``:
each certificate gives its input map and the boundable layers after it, so
nothing here knows a parameterization. The margins are ``certify.conditions``'s
``decrease_margin`` and ``boundary_margin`` applied to bounds of C.

What chooses the action (``ActionSource``): ``FixedAction`` (a trajectory's or a
planner's recorded action) or ``NetworkPolicy`` (a torch MLP of the state, e.g.
an SB3 policy rebuilt as a torch module; bounded with CROWN). The environment
step is the model's one dynamics definition, evaluated in the "interval"
namespace for bounds and in numpy for re-checking witnesses.

Conditions (each a function g that must be >= 0, or > 0, on the box):

- condition 1, ``nonnegativity``: g(s) = C(s, i), proved when g >= 0;
- condition 2, ``decrease``: g(s) = C(s, i) - C(f(s, pi(s)), i) - eps_i, proved
  when g > 0 (a margin <= 0 is a violation); only states s outside G_i whose
  successor is outside G_i are constrained: a box inside G_i, or whose
  successor box is inside G_i, is vacuous, and a witness must have s and f(s)
  outside G_i;
- condition 3, ``boundary``: over pairs (s, t) of a box of task i's last states
  and a box of task i+1's first states, g(s, t) = C(s, i) - C(t, i + 1) > 0.

Reach-avoid (the empirical checker's default; ``reach_avoid=True``, what
``verifiers.region_runs`` asks for unless told ``plain``). A structured certificate is
C = x_i on unsafe states (``certify.conditions.reach_avoid_lift``), so entering the
unsafe set is a condition-2 violation. The unsafe set over boxes is the environment's
one constraint margin in interval arithmetic (``verifiers.unsafe_sets``: certainly
safe, certainly unsafe, unknown):

- condition 2, reach-avoid (``DecreaseCondition(reach_avoid=True)``): only safe
  states s are constrained (a box of certainly unsafe states is vacuous: they are
  the business of the "unsafe" property), and every transition into the unsafe set
  is checked, from a goal state too. Where the successor box is certainly safe the
  bound is the plain one (C(f(s)) is not lifted there); where it is not, the bound
  is at most C(s) - x_i - eps_i < 0 (or -eps_i for a certificate without a top
  level, the absorbing check), so the box is split, and the falsifier, steered by
  the successor's margin, looks for a state whose successor is unsafe. A witness
  is re-checked in float64 through the numpy step, ``model.violates`` and the real
  (lifted) certificate: a transition into the unsafe set has margin
  min(C(s) - C(f(s)) - eps_i, -eps_i);
- "unsafe" (``unsafe_top``): g(s) = -|C(s, i) - x_i| >= 0 on the unsafe states of
  the box, i.e. C is at the top level there. Bounded through the same machinery:
  CROWN bounds of C over the box, then the lift with the mask at 1 (the unsafe
  states are the only ones the property constrains, and the certificate's mask is
  ``model.violates``, so the lift is exact on them); a box certainly safe is vacuous.

Condition 2's lower bound over a box S is the better of two sound bounds:

- decoupled: min_S C(., i) - max_{S'} C(., i) - eps_i, with S' the interval
  successor box (bounds of C by the chosen ``BOUND_METHODS`` entry). It ignores
  that s and f(s) are close: its loss is about Lipschitz(C) x (width(S) + width(S'));
- coupled (``coupling="affine"``, default): CROWN's linear lower bound of C on S
  and linear upper bound on S', with f(s) carried as affine forms in s's noise
  symbols (``verifiers.affine_forms``; the policy's actions as the middle of its
  CROWN bounds), so the difference a.s - a'.f(s) is minimized with s and f(s)
  correlated: its loss is about |a - a'| width(S) + dt-sized nonlinearity terms.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn

from certify.conditions import boundary_margin, decrease_margin, reach_avoid_lift
from certify.errors import InvalidValueError
from verifiers.affine_forms import AffineForm, affine_namespace, constant_forms, from_box
from verifiers.bounds import (
    BOUND_METHODS,
    ROUNDING,
    LinearBounds,
    compile_network,
    evaluate,
    linear_bounds,
)
from verifiers.intervals import Interval, successor_box
from verifiers.regions import BoxProperty
from verifiers.unsafe_sets import Safety, box_safety


class BoundableCertificate(Protocol):
    """A certificate region verification can bound."""

    def layers(self, i: int) -> list[nn.Module]:
        """C(., i) as a feed-forward stack of boundable layers over raw states: (n, d) -> (n, 1)."""

    def eps(self, i: int) -> float:
        """eps_i."""


@dataclass
class LayeredCertificate:
    """A ``BoundableCertificate`` from ``layers_for_task(i)`` and ``eps_for_task(i)`` (compiled once per task)."""

    layers_for_task: Callable[[int], Sequence[nn.Module]]
    eps_for_task: Callable[[int], float]
    reference: Callable[[np.ndarray, int], np.ndarray] | None = None
    """C(s, i) through the real input map (float64 numpy), used by ``values``; default: the layers."""
    domain_check: Callable[[np.ndarray, np.ndarray, int], bool] | None = None
    """Whether the layers equal the real certificate on the box [low, high] of task i (None: everywhere)."""
    lifted: Callable[[np.ndarray, int, np.ndarray], np.ndarray] | None = None
    """C(s, i) of the real certificate in the reach-avoid view, given the unsafe mask of the states (float64);
    default: ``values`` lifted with ``top``."""
    top_for_task: Callable[[int], float | None] | None = None
    """C on task i's unsafe states (x_i for a structured certificate), or None: no top level (default)."""
    _compiled: dict = field(default_factory=dict, repr=False)

    def valid_on(self, low: np.ndarray, high: np.ndarray, i: int) -> bool:
        """Whether region verification of task i may use the layers on [low, high] (see ``domain_check``)."""
        return True if self.domain_check is None else bool(self.domain_check(low, high, int(i)))

    def layers(self, i: int) -> list[nn.Module]:
        return list(self.layers_for_task(int(i)))

    def eps(self, i: int) -> float:
        return float(self.eps_for_task(int(i)))

    def ops(self, i: int) -> list:
        if i not in self._compiled:
            self._compiled[i] = compile_network(self.layers(i))
        return self._compiled[i]

    def torch_values(self, states: torch.Tensor, i: int) -> torch.Tensor:
        """C(s, i) in float64 torch (differentiable in the states): (n, d) -> (n,)."""
        return evaluate(self.ops(i), states)[..., 0]

    def top(self, i: int) -> float | None:
        """C on task i's unsafe states (the reach-avoid lift), or None where the certificate has no top level."""
        return None if self.top_for_task is None else self.top_for_task(int(i))

    def lifted_values(self, states: np.ndarray, i: int, unsafe: np.ndarray) -> np.ndarray:
        """C(s, i) in the reach-avoid view (x_i on the states ``unsafe`` marks, where there is a top level)."""
        unsafe = np.asarray(unsafe, dtype=bool).reshape(-1)
        if self.lifted is not None:
            return np.asarray(self.lifted(np.asarray(states, dtype=np.float64), int(i), unsafe), dtype=np.float64)
        c = self.values(states, i)
        return c if self.top(i) is None else np.where(unsafe, self.top(i), c)

    def values(self, states: np.ndarray, i: int) -> np.ndarray:
        """C(s, i) in float64 for numpy states (n, d) -> (n,): what witnesses are re-checked with."""
        if self.reference is not None:
            return np.asarray(self.reference(np.asarray(states, dtype=np.float64), int(i)), dtype=np.float64)
        with torch.no_grad():
            return self.torch_values(torch.as_tensor(np.asarray(states, dtype=np.float64)), i).numpy()


def _compiled(cert: BoundableCertificate | LayeredCertificate, i: int) -> LayeredCertificate:
    if isinstance(cert, LayeredCertificate):
        return cert
    return LayeredCertificate(cert.layers, cert.eps)


# --- what chooses the action ----------------------------------------------------------------------
class ActionSource(Protocol):
    name: str

    def action_box(self, low: torch.Tensor, high: torch.Tensor) -> Interval:
        """A box (B, m) containing the action at every state of each state box (B, d)."""

    def torch_actions(self, states: torch.Tensor) -> torch.Tensor:
        """Actions at states (n, d) -> (n, m), float64 torch."""

    def numpy_actions(self, states: np.ndarray) -> np.ndarray:
        """Actions at states (n, d) -> (n, m), float64 numpy (used to re-check witnesses)."""

    def action_forms(self, low: torch.Tensor, high: torch.Tensor) -> AffineForm:
        """Affine forms (B, m) in the state box's symbols (``affine_forms.from_box``) enclosing the actions."""


@dataclass(frozen=True)
class FixedAction:
    """The same action at every state (a trajectory's recorded action, a planner's open-loop control)."""

    action: tuple[float, ...]
    name: str = "fixed"

    def _t(self) -> torch.Tensor:
        return torch.tensor(self.action, dtype=torch.float64)

    def action_box(self, low: torch.Tensor, high: torch.Tensor) -> Interval:
        a = self._t().expand(low.shape[0], -1)
        return Interval(a, a)

    def torch_actions(self, states: torch.Tensor) -> torch.Tensor:
        return self._t().expand(states.shape[0], -1)

    def numpy_actions(self, states: np.ndarray) -> np.ndarray:
        return np.broadcast_to(np.asarray(self.action, dtype=np.float64), (np.shape(states)[0], len(self.action)))

    def action_forms(self, low: torch.Tensor, high: torch.Tensor) -> AffineForm:
        return constant_forms(self._t().expand(low.shape[0], -1), low.shape[1])


@dataclass
class NetworkPolicy:
    """A policy pi(s) given as a feed-forward torch network of the state (boundable layers only)."""

    network: nn.Module | Sequence[nn.Module]
    bounds: str = "crown"
    name: str = "policy"
    _ops: list = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        self._ops = compile_network(self.network)

    def action_box(self, low: torch.Tensor, high: torch.Tensor) -> Interval:
        lo, hi = BOUND_METHODS[self.bounds](self._ops, low, high)
        return Interval(lo, hi)

    def torch_actions(self, states: torch.Tensor) -> torch.Tensor:
        return evaluate(self._ops, states)

    def numpy_actions(self, states: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return evaluate(self._ops, torch.as_tensor(np.asarray(states, dtype=np.float64))).numpy()

    def action_forms(self, low: torch.Tensor, high: torch.Tensor) -> AffineForm:
        """The CROWN bounds' middle line as the form, half their largest gap over the box as its error."""
        lb, _ = linear_bounds(self._ops, low, high)
        mid, rad = (low + high) / 2, (high - low) / 2
        a_mid, c_mid = (lb.a_lo + lb.a_hi) / 2, (lb.c_lo + lb.c_hi) / 2
        a_half, c_half = (lb.a_hi - lb.a_lo) / 2, (lb.c_hi - lb.c_lo) / 2
        centre = (a_mid @ mid[..., None])[..., 0] + c_mid
        gens = a_mid * rad[:, None, :]
        gap = (a_half @ mid[..., None])[..., 0] + (a_half.abs() @ rad[..., None])[..., 0] + c_half
        mag = (lb.a_hi.abs() @ (mid.abs() + rad)[..., None])[..., 0] + lb.c_hi.abs() + lb.c_lo.abs()
        return AffineForm(centre, gens, gap.clamp(min=0.0) + lb.slack + ROUNDING * mag)


# --- goal sets over boxes ---------------------------------------------------------------------------
def box_inside_goal(goal: Any, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
    """Whether each box (B, d) lies inside a ``BoxRegion`` goal (angular coordinates modulo 2 pi)."""
    c = torch.as_tensor(goal.center, dtype=torch.float64)
    h = torch.as_tensor(goal.half_width, dtype=torch.float64)
    shift = torch.zeros_like(low)
    for k in getattr(goal, "angular", ()):
        shift[:, k] = 2 * np.pi * torch.round(((low[:, k] + high[:, k]) / 2 - c[k]) / (2 * np.pi))
    return torch.all((low - shift >= c - h) & (high - shift <= c + h), dim=-1)


def _goal_contains(goal: Any, states: np.ndarray) -> np.ndarray:
    return np.zeros(len(states), dtype=bool) if goal is None else np.asarray(goal.contains(states), dtype=bool)


# --- the conditions -----------------------------------------------------------------------------------
def nonnegativity(cert: BoundableCertificate, i: int, bounds: str = "crown") -> BoxProperty:
    """Condition 1: C(s, i) >= 0 on the box."""
    c = _compiled(cert, i)
    ops = c.ops(i)
    return BoxProperty(
        lower_bound=lambda lo, hi: BOUND_METHODS[bounds](ops, lo, hi)[0][:, 0],
        surrogate=lambda x: c.torch_values(x, i),
        check=lambda s: c.values(s, i),
        strict=False, name=f"condition 1 (task {i})")


@dataclass(frozen=True)
class DecreaseCondition:
    """Condition 2 on boxes of task i: g(s) = C(s, i) - C(f(s, pi(s)), i) - eps_i > 0 (see the module docstring)."""

    cert: LayeredCertificate
    task: int
    model: Any
    """An ``EnvModel``: ``step(state, action, xp)`` is the one dynamics definition."""
    policy: ActionSource
    goal: Any = None
    """The task's goal region G_i (a ``BoxRegion``), or None to constrain every state."""
    bounds: str = "crown"
    coupling: str = "affine"
    """"affine": also the coupled bound through affine forms (the better of the two is used); "interval": not."""
    reach_avoid: bool = False
    """The reach-avoid view (the module docstring): needs ``model.constraint_margin`` and ``model.violates``."""

    @property
    def eps(self) -> float:
        return self.cert.eps(self.task)

    def successor(self, low: torch.Tensor, high: torch.Tensor) -> Interval:
        return successor_box(self.model.step, Interval(low, high), self.policy.action_box(low, high))

    def lower_bound(self, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
        """The better of the decoupled and (``coupling="affine"``) the coupled bound; see the module docstring.
        With ``reach_avoid``, at most C(s) - x_i - eps_i (or -eps_i) where the successor box is not certainly
        safe."""
        bound, nxt = self._plain_bound(low, high)
        if not self.reach_avoid:
            return bound
        safe_next = self._next_safety(nxt) == int(Safety.SAFE)
        c_lo = BOUND_METHODS[self.bounds](self.cert.ops(self.task), low, high)[0][:, 0]
        top = self.cert.top(self.task)
        into = torch.full_like(c_lo, -self.eps)
        if top is not None:
            into = torch.minimum(into, decrease_margin(c_lo, top, self.eps))
        return torch.where(safe_next, bound, torch.minimum(bound, into))

    def _next_safety(self, nxt: Interval) -> torch.Tensor:
        finite = _finite(nxt)
        lo = torch.where(finite[:, None], nxt.lo, torch.zeros_like(nxt.lo))
        hi = torch.where(finite[:, None], nxt.hi, torch.zeros_like(nxt.hi))
        return torch.where(finite, box_safety(self.model, lo, hi), torch.full_like(finite, int(Safety.UNKNOWN),
                                                                                    dtype=torch.int64))

    def _plain_bound(self, low: torch.Tensor, high: torch.Tensor) -> tuple[torch.Tensor, Interval]:
        """The plain Definition 3.2 bound and the successor box it used (the interval one, intersected with the
        affine forms' hull when coupled)."""
        ops = self.cert.ops(self.task)
        bound = BOUND_METHODS[self.bounds]
        interval_next = self.successor(low, high)
        if self.coupling != "affine":
            return self._decoupled(bound(ops, low, high)[0][:, 0], interval_next, low, high), interval_next
        now, (c_now, _) = linear_bounds(ops, low, high)
        if self.bounds == "crown":  # the intersection with IBP, as crown_bounds does
            c_now = torch.maximum(c_now, BOUND_METHODS["ibp"](ops, low, high)[0])
        forms = self._affine_successor(low, high)
        hull = forms.interval()
        box = Interval(torch.maximum(hull.lo, interval_next.lo), torch.minimum(hull.hi, interval_next.hi))
        finite = _finite(box)
        n_lo = torch.where(finite[:, None], box.lo, low)
        n_hi = torch.where(finite[:, None], box.hi, high)
        then, (_, c_then) = linear_bounds(ops, n_lo, n_hi)
        if self.bounds == "crown":
            c_then = torch.minimum(c_then, BOUND_METHODS["ibp"](ops, n_lo, n_hi)[1])
        decoupled = decrease_margin(c_now[:, 0], c_then[:, 0], self.eps)
        coupled = self._coupled(now, then, forms, low, high)
        ok = finite & torch.isfinite(forms.gens).flatten(1).all(-1) & torch.isfinite(forms.err).all(-1)
        coupled = torch.where(ok, coupled, torch.full_like(coupled, -float("inf")))
        out = torch.where(finite, torch.fmax(decoupled, coupled), torch.full_like(decoupled, -float("inf")))
        return out, Interval(torch.where(finite[:, None], box.lo, interval_next.lo),
                             torch.where(finite[:, None], box.hi, interval_next.hi))

    def _affine_successor(self, low: torch.Tensor, high: torch.Tensor) -> AffineForm:
        return self.model.step(from_box(low, high), self.policy.action_forms(low, high), xp=affine_namespace())

    def _coupled(self, now: LinearBounds, then: LinearBounds, nxt: AffineForm, low: torch.Tensor,
                 high: torch.Tensor) -> torch.Tensor:
        """C(s) >= a.s + c on S and C(s') <= a'.s' + c' on a box containing f(S), with s' = f(s) as affine
        forms in s's symbols: g >= the minimum over the symbols of the difference of the two linear functions."""
        a, c = now.a_lo[:, 0], now.c_lo[:, 0]
        a2, c2 = then.a_hi[:, 0], then.c_hi[:, 0]
        mid, rad = (low + high) / 2, (high - low) / 2
        const = (a * mid).sum(-1) + c - (a2 * nxt.centre).sum(-1) - c2 - self.eps
        coef = a * rad - torch.einsum("bd,bdn->bn", a2, nxt.gens)
        err = (a2.abs() * nxt.err).sum(-1)
        mag = ((a.abs() * (mid.abs() + rad)).sum(-1) + c.abs() + (a2.abs() * (nxt.centre.abs() + nxt.radius)).sum(-1)
               + c2.abs() + self.eps)
        return const - coef.abs().sum(-1) - err - now.slack[:, 0] - then.slack[:, 0] - ROUNDING * mag

    def coupled_lower_bound(self, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
        """The coupled bound alone (for comparisons)."""
        ops = self.cert.ops(self.task)
        forms = self._affine_successor(low, high)
        box = forms.interval()
        finite = _finite(box) & torch.isfinite(forms.gens).flatten(1).all(-1) & torch.isfinite(forms.err).all(-1)
        now, _ = linear_bounds(ops, low, high)
        then, _ = linear_bounds(ops, torch.where(finite[:, None], box.lo, low),
                                torch.where(finite[:, None], box.hi, high))
        lb = self._coupled(now, then, forms, low, high)
        return torch.where(finite, lb, torch.full_like(lb, -float("inf")))

    def decoupled_lower_bound(self, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
        """min over S of C - max over the interval successor box of C - eps_i (for comparisons)."""
        c_lo = BOUND_METHODS[self.bounds](self.cert.ops(self.task), low, high)[0][:, 0]
        return self._decoupled(c_lo, self.successor(low, high), low, high)

    def _decoupled(self, c_lo: torch.Tensor, nxt: Interval, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
        finite = _finite(nxt)
        n_lo = torch.where(finite[:, None], nxt.lo, low)
        n_hi = torch.where(finite[:, None], nxt.hi, high)
        c_hi = BOUND_METHODS[self.bounds](self.cert.ops(self.task), n_lo, n_hi)[1][:, 0]
        return torch.where(finite, decrease_margin(c_lo, c_hi, self.eps), torch.full_like(c_lo, -float("inf")))

    def vacuous(self, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
        """Boxes where nothing needs proving: inside G_i or with the successor box inside G_i; with
        ``reach_avoid`` only where the successor box is certainly safe, and every box of unsafe states."""
        nxt = self.successor(low, high)
        in_goal = torch.zeros(low.shape[0], dtype=torch.bool)
        if self.goal is not None:
            in_goal = box_inside_goal(self.goal, low, high) | box_inside_goal(self.goal, nxt.lo, nxt.hi)
        if not self.reach_avoid:
            return in_goal
        unsafe_now = box_safety(self.model, low, high) == int(Safety.UNSAFE)
        return unsafe_now | (in_goal & (self._next_safety(nxt) == int(Safety.SAFE)))

    def _unsafe(self, margin: torch.Tensor) -> torch.Tensor:
        return margin <= 0 if getattr(self.model, "unsafe_at_zero", True) else margin < 0

    def surrogate(self, states: torch.Tensor) -> torch.Tensor:
        """g in torch (differentiable); with ``reach_avoid`` the lifted margin, also at most the successor's
        constraint margin (steering the falsifier to the unsafe set), and large at unsafe states (vacuous)."""
        a = self.policy.torch_actions(states)
        xp = _torch_namespace()
        nxt = self.model.step(states, a, xp=xp)
        c_now, c_next = self.cert.torch_values(states, self.task), self.cert.torch_values(nxt, self.task)
        if not self.reach_avoid:
            return decrease_margin(c_now, c_next, self.eps)
        h_next = self.model.constraint_margin(nxt, xp)
        into = self._unsafe(h_next)
        top = self.cert.top(self.task)
        if top is not None:
            c_next = torch.where(into, torch.full_like(c_next, top), c_next)
        g = decrease_margin(c_now, c_next, self.eps)
        g = torch.minimum(torch.where(into, torch.minimum(g, torch.full_like(g, -self.eps)), g), h_next)
        safe_now = ~self._unsafe(self.model.constraint_margin(states, xp))
        return torch.where(safe_now, g, torch.full_like(g, 1e3))

    def check(self, states: np.ndarray) -> np.ndarray:
        """g in float64 through the model's numpy step; NaN where the condition does not apply (s or f(s) in
        G_i; with ``reach_avoid``: s unsafe, or s or f(s) in G_i while f(s) is safe, and C lifted, a step
        into the unsafe set at most -eps_i)."""
        s = np.asarray(states, dtype=np.float64)
        nxt = self.model.step(s, self.model.clip_action(self.policy.numpy_actions(s)))
        if not self.reach_avoid:
            g = decrease_margin(self.cert.values(s, self.task), self.cert.values(nxt, self.task), self.eps)
            inside = _goal_contains(self.goal, s) | _goal_contains(self.goal, nxt)
            return np.where(inside, np.nan, g)
        un_now = np.asarray(self.model.violates(s), dtype=bool).reshape(-1)
        un_next = np.asarray(self.model.violates(nxt), dtype=bool).reshape(-1)
        g = decrease_margin(self.cert.lifted_values(s, self.task, un_now),
                            self.cert.lifted_values(nxt, self.task, un_next), self.eps)
        g = np.where(un_next, np.minimum(g, -self.eps), g)
        goal_now = _goal_contains(self.goal, s) & ~un_now
        goal_next = _goal_contains(self.goal, nxt) & ~un_next
        applies = ~un_now & (un_next | (~goal_now & ~goal_next))
        return np.where(applies, g, np.nan)

    def property(self) -> BoxProperty:
        mode = ", reach-avoid" if self.reach_avoid else ""
        return BoxProperty(self.lower_bound, self.surrogate, self.check, strict=True,
                           vacuous=self.vacuous if (self.goal is not None or self.reach_avoid) else None,
                           name=f"condition 2 (task {self.task}, action: {self.policy.name}{mode})")


@dataclass(frozen=True)
class UnsafeTopCondition:
    """The reach-avoid lift on boxes of task i: g(s) = -|C(s, i) - x_i| >= 0 on the box's unsafe states."""

    cert: LayeredCertificate
    task: int
    model: Any
    bounds: str = "crown"

    def lower_bound(self, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
        """CROWN bounds of C over the box, lifted with the mask at 1 (the only states constrained are unsafe,
        where the certificate's mask is set); -inf without a top level."""
        top = self.cert.top(self.task)
        lo, hi = BOUND_METHODS[self.bounds](self.cert.ops(self.task), low, high)
        if top is None:
            return torch.full_like(lo[:, 0], -float("inf"))
        i = float(self.task)
        c_lo, c_hi = reach_avoid_lift(lo[:, 0], i, 1.0), reach_avoid_lift(hi[:, 0], i, 1.0)
        return torch.minimum(c_lo - top, top - c_hi)

    def vacuous(self, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
        return box_safety(self.model, low, high) == int(Safety.SAFE)

    def surrogate(self, states: torch.Tensor) -> torch.Tensor:
        top = self.cert.top(self.task)
        h = self.model.constraint_margin(states, _torch_namespace())
        unsafe = h <= 0 if getattr(self.model, "unsafe_at_zero", True) else h < 0
        c = self.cert.torch_values(states, self.task)
        if top is None:  # (c * 0 keeps the graph the falsifier differentiates)
            return torch.where(unsafe, c * 0.0 - 1.0, c * 0.0 + 1.0)
        g = -(reach_avoid_lift(c, float(self.task), unsafe.to(c.dtype)) - top).abs()
        return torch.where(unsafe, g, torch.ones_like(g))

    def check(self, states: np.ndarray) -> np.ndarray:
        """-|C(s, i) - x_i| of the real certificate in the reach-avoid view at unsafe states (``model.violates``),
        NaN at safe ones; -inf at unsafe states of a certificate without a top level."""
        s = np.asarray(states, dtype=np.float64)
        unsafe = np.asarray(self.model.violates(s), dtype=bool).reshape(-1)
        top = self.cert.top(self.task)
        if top is None:
            return np.where(unsafe, -np.inf, np.nan)
        g = -np.abs(self.cert.lifted_values(s, self.task, unsafe) - top)
        return np.where(unsafe, g, np.nan)

    def property(self) -> BoxProperty:
        return BoxProperty(self.lower_bound, self.surrogate, self.check, strict=False, vacuous=self.vacuous,
                           name=f"unsafe top (task {self.task}): C = x_i on unsafe states")


def unsafe_top(cert: BoundableCertificate, i: int, model: Any, bounds: str = "crown") -> BoxProperty:
    """The "unsafe" property of task i as a ``BoxProperty`` (see ``UnsafeTopCondition``)."""
    return UnsafeTopCondition(_compiled(cert, i), int(i), model, bounds).property()


def _finite(box: Interval) -> torch.Tensor:
    return torch.isfinite(box.lo).all(-1) & torch.isfinite(box.hi).all(-1)


def _torch_namespace():
    from certify.arrays import namespace

    return namespace("torch")


def decrease(cert: BoundableCertificate, i: int, model: Any, policy: ActionSource, goal: Any = None,
             bounds: str = "crown", coupling: str = "affine", reach_avoid: bool = False) -> BoxProperty:
    """Condition 2 of task i as a ``BoxProperty`` (see ``DecreaseCondition``; ``reach_avoid``: the lifted view)."""
    return DecreaseCondition(_compiled(cert, i), int(i), model, policy, goal, bounds, coupling,
                             reach_avoid).property()


def boundary(cert: BoundableCertificate, i: int, state_dim: int, bounds: str = "crown") -> BoxProperty:
    """Condition 3 over boxes of pairs x = (s, t), s a last state of task i, t a first state of task i + 1."""
    c = _compiled(cert, i)
    d = int(state_dim)
    bound = BOUND_METHODS[bounds]

    def lower(lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
        return boundary_margin(bound(c.ops(i), lo[:, :d], hi[:, :d])[0][:, 0],
                               bound(c.ops(i + 1), lo[:, d:], hi[:, d:])[1][:, 0])

    return BoxProperty(
        lower_bound=lower,
        surrogate=lambda x: boundary_margin(c.torch_values(x[:, :d], i), c.torch_values(x[:, d:], i + 1)),
        check=lambda x: boundary_margin(c.values(np.asarray(x)[:, :d], i), c.values(np.asarray(x)[:, d:], i + 1)),
        strict=True, name=f"condition 3 (tasks {i} -> {i + 1})")


# --- the project's certificates ------------------------------------------------------------------------
def affine_layer(fn: Callable[[np.ndarray], np.ndarray], dim: int, probe: float = 0.5) -> nn.Linear:
    """An ``nn.Linear`` (float64) equal to the map ``fn`` (n, dim) -> (n, k), read off at 0 and probe * e_j.

    ``fn`` must be affine where it is used (task-relative coordinates with an angle wrap
    are affine on any box that stays within one branch of the wrap; the region checks
    this on its corners, see ``check_affine``).
    """
    pts = np.vstack([np.zeros(dim), probe * np.eye(dim)])
    out = np.asarray(fn(pts), dtype=np.float64)
    bias = out[0]
    weight = (out[1:] - bias).T / probe
    layer = nn.Linear(dim, out.shape[1]).double()
    with torch.no_grad():
        layer.weight.copy_(torch.as_tensor(weight))
        layer.bias.copy_(torch.as_tensor(bias))
    layer.requires_grad_(False)
    return layer


def check_affine(fn: Callable[[np.ndarray], np.ndarray], layer: nn.Linear, low: np.ndarray, high: np.ndarray,
                 tol: float = 1e-9) -> bool:
    """Whether ``fn`` equals ``layer`` at every corner of the box [low, high] (up to ``tol``)."""
    low, high = np.asarray(low, float), np.asarray(high, float)
    d = low.size
    corners = np.array([[high[k] if (m >> k) & 1 else low[k] for k in range(d)] for m in range(2**d)])
    with torch.no_grad():
        lin = layer(torch.as_tensor(corners)).numpy()
    ref = np.asarray(fn(corners), dtype=np.float64)
    return bool(np.all(np.abs(ref - lin) <= tol * (1.0 + np.abs(ref))))


class LayerSource(Protocol):
    """What a certificate gives region verification (``Certificate`` and ``ConvexCertificate`` have it)."""

    state_dim: int | None

    def input_map(self, i: int) -> Callable[[np.ndarray], np.ndarray]:
        """states (n, d) -> the inputs of ``head_layers(i)`` (float64; affine where verification uses it)."""

    def head_layers(self, i: int) -> list[nn.Module]:
        """C(., i) after the input map, as boundable layers (ValueError where the certificate has none)."""

    def eps(self, i: int) -> float: ...


def from_certificate(cert: LayerSource) -> LayeredCertificate:
    """Adapter: a certificate (neural MLP or convex) as a ``LayeredCertificate``.

    C(., i) = head_layers(i)(input_map(i)(s)): the input map read off as an affine layer in float64
    (task-relative coordinates, the task index feature, z-scoring; valid on boxes where it is affine,
    ``domain_check``), then the certificate's own layers (for an MLP its body and its parameterization's
    head). Witnesses are re-checked through the real input map, in the reach-avoid view through the
    certificate's own lift (``values_at(..., unsafe=mask)``, ``top_level``). A certificate without layers (an LSTM,
    whose value depends on the history) raises ValueError.
    """
    if cert.state_dim is None:
        raise InvalidValueError("region verification of this certificate needs its state dimension")
    d = int(cert.state_dim)
    cert.head_layers(0)  # refuse certificates without layers now, not at the first box

    def layers(i: int) -> list[nn.Module]:
        return [affine_layer(cert.input_map(i), d), *cert.head_layers(i)]

    def reference(states: np.ndarray, i: int) -> np.ndarray:
        ops = compile_network(cert.head_layers(i))
        with torch.no_grad():
            return evaluate(ops, torch.as_tensor(cert.input_map(i)(states)))[:, 0].numpy()

    def domain_check(low: np.ndarray, high: np.ndarray, i: int) -> bool:
        fn = cert.input_map(i)
        return check_affine(fn, affine_layer(fn, d), low, high)

    def lifted(states: np.ndarray, i: int, unsafe: np.ndarray) -> np.ndarray:
        return np.asarray(cert.values_at(states, i, reach_avoid=True, unsafe=unsafe), dtype=np.float64)

    def top(i: int) -> float | None:
        t = cert.top_level(np.array([int(i)])) if hasattr(cert, "top_level") else None
        return None if t is None else float(np.asarray(t).reshape(-1)[0])

    return LayeredCertificate(layers, cert.eps, reference, domain_check,
                              lifted if hasattr(cert, "values_at") else None, top)
