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

Reach-avoid (the empirical checker's default) is not modeled here yet: these
proofs are about C as the network computes it, i.e. plain Definition 3.2. Under
the reach-avoid lift (C = x_i on unsafe states) a proof of condition 2 on a box S
carries over only where the successor box of S is certainly safe (else C(f(s))
may be x_i, and the step a violation); boxes that can reach the unsafe set need
an interval version of each environment's constraint predicate, which the models
do not have yet.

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

from certify.conditions import boundary_margin, decrease_margin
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

    @property
    def eps(self) -> float:
        return self.cert.eps(self.task)

    def successor(self, low: torch.Tensor, high: torch.Tensor) -> Interval:
        return successor_box(self.model.step, Interval(low, high), self.policy.action_box(low, high))

    def lower_bound(self, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
        """The better of the decoupled and (``coupling="affine"``) the coupled bound; see the module docstring."""
        ops = self.cert.ops(self.task)
        bound = BOUND_METHODS[self.bounds]
        interval_next = self.successor(low, high)
        if self.coupling != "affine":
            return self._decoupled(bound(ops, low, high)[0][:, 0], interval_next, low, high)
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
        return torch.where(finite, torch.fmax(decoupled, coupled), torch.full_like(decoupled, -float("inf")))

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
        if self.goal is None:
            return torch.zeros(low.shape[0], dtype=torch.bool)
        nxt = self.successor(low, high)
        return box_inside_goal(self.goal, low, high) | box_inside_goal(self.goal, nxt.lo, nxt.hi)

    def surrogate(self, states: torch.Tensor) -> torch.Tensor:
        a = self.policy.torch_actions(states)
        nxt = self.model.step(states, a, xp=_torch_namespace())
        return decrease_margin(self.cert.torch_values(states, self.task), self.cert.torch_values(nxt, self.task),
                               self.eps)

    def check(self, states: np.ndarray) -> np.ndarray:
        """g in float64 through the model's numpy step; NaN where s or f(s) lies in G_i."""
        s = np.asarray(states, dtype=np.float64)
        nxt = self.model.step(s, self.model.clip_action(self.policy.numpy_actions(s)))
        g = decrease_margin(self.cert.values(s, self.task), self.cert.values(nxt, self.task), self.eps)
        inside = _goal_contains(self.goal, s) | _goal_contains(self.goal, nxt)
        return np.where(inside, np.nan, g)

    def property(self) -> BoxProperty:
        return BoxProperty(self.lower_bound, self.surrogate, self.check, strict=True,
                           vacuous=self.vacuous if self.goal is not None else None,
                           name=f"condition 2 (task {self.task}, action: {self.policy.name})")


def _finite(box: Interval) -> torch.Tensor:
    return torch.isfinite(box.lo).all(-1) & torch.isfinite(box.hi).all(-1)


def _torch_namespace():
    from certify.arrays import namespace

    return namespace("torch")


def decrease(cert: BoundableCertificate, i: int, model: Any, policy: ActionSource, goal: Any = None,
             bounds: str = "crown", coupling: str = "affine") -> BoxProperty:
    """Condition 2 of task i as a ``BoxProperty`` (see ``DecreaseCondition``)."""
    return DecreaseCondition(_compiled(cert, i), int(i), model, policy, goal, bounds, coupling).property()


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
    head). Witnesses are re-checked through the real input map. A certificate without layers (an LSTM,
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

    return LayeredCertificate(layers, cert.eps, reference, domain_check)
