"""Convex certificate synthesis (cvxpy + Clarabel): a certificate linear in its parameters, or a named conflict.

The class: C(s, i) = w . phi(z) + b_i with z = the task-relative coordinates of s
(``relative(states, i)``), phi a fixed feature basis (``FEATURE_BASES``: affine or
quadratic monomials of z) and a per-task offset b_i. The synthesis is one linear
program (solved by Clarabel) over w, b and a margin t:

    maximize t  subject to
      C(s_j, i) - C(s_{j+1}, i) - eps_i >= t   every training transition with both states outside G_i
      C(s, i) >= 0                          at every training state (condition 1 where it is checked)
      C(last of i, i) - C(first of i+1, i+1) >= t   every pair of trajectories of consecutive tasks (condition 3)
      -1 <= w <= 1,  -B <= b_i <= B,  t <= 1     (normalization: the class is bounded)

t* > 0 gives a certificate satisfying every constraint strictly. When t* <= 0 no
certificate of the class orders the transitions with their margins; the
elastic problem (minimize the total slack that the decrease and boundary
constraints need, same normalization) names the transitions whose slack must be
positive: the trajectory segments that no certificate of the class can order
(for example a trajectory that returns to a state it visited).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from itertools import combinations_with_replacement

import numpy as np


def affine_features(z: np.ndarray) -> np.ndarray:
    """(1, z_1, ..., z_d)."""
    return np.concatenate([np.ones((len(z), 1)), z], axis=1)


def quadratic_features(z: np.ndarray) -> np.ndarray:
    """(1, z_k, z_k z_l for k <= l)."""
    pairs = [z[:, k] * z[:, m] for k, m in combinations_with_replacement(range(z.shape[1]), 2)]
    return np.concatenate([affine_features(z), np.stack(pairs, axis=1)], axis=1)


FEATURE_BASES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "affine": affine_features,
    "quadratic": quadratic_features,
}


@dataclass(frozen=True)
class Segment:
    """A training trajectory as the synthesis sees it."""

    states: np.ndarray
    task_index: int
    in_goal: np.ndarray
    """Per state: whether it lies in G_i."""


@dataclass
class ConvexCertificate:
    """C(s, i) = w . phi(relative(s, i)) + b_i (b_i beyond the training tasks: the last one's)."""

    weights: np.ndarray
    offsets: dict[int, float]
    basis: str
    relative: Callable[[np.ndarray, int], np.ndarray]
    eps: Callable[[int], float]

    def values_at(self, states: np.ndarray, i: int) -> np.ndarray:
        phi = FEATURE_BASES[self.basis](self.relative(np.asarray(states, dtype=np.float64), int(i)))
        b = self.offsets.get(int(i), self.offsets[max(self.offsets)])
        return phi @ self.weights + b


@dataclass(frozen=True)
class Conflict:
    """A constraint that needs positive slack in the elastic problem."""

    kind: str
    """"decrease" (trajectory, step j -> j + 1) or "boundary" (trajectory of task i -> trajectory of task i + 1)."""
    trajectory: int
    step: int
    other: int | None
    slack: float


@dataclass
class SynthesisResult:
    feasible: bool
    margin: float
    """t*: the least slack of the decrease and boundary constraints beyond eps_i."""
    certificate: ConvexCertificate | None
    conflicts: list[Conflict] = field(default_factory=list)
    status: str = ""

    def to_dict(self) -> dict:
        return {"feasible": self.feasible, "margin": self.margin, "status": self.status,
                "conflicts": [c.__dict__ for c in self.conflicts]}


def segments_from(trajectories: Iterable, goal_contains: Callable[[np.ndarray, int], np.ndarray] | None = None
                  ) -> list[Segment]:
    """Segments from objects with ``states``, ``task_index`` and ``goal_mask`` (a ``TrajectorySet``'s items)."""
    out = []
    for tr in trajectories:
        states = np.asarray(tr.states, dtype=np.float64)
        if goal_contains is not None:
            mask = np.asarray(goal_contains(states, int(tr.task_index)), dtype=bool)
        else:
            mask = np.asarray(tr.goal_mask, dtype=bool)
        out.append(Segment(states, int(tr.task_index), mask))
    return out


def synthesize(segments: Sequence[Segment], relative: Callable[[np.ndarray, int], np.ndarray],
               eps: Callable[[int], float], basis: str = "quadratic", offset_bound: float = 10.0,
               slack_tol: float = 1e-7) -> SynthesisResult:
    """The LP of the module docstring; on infeasibility the elastic problem's conflicting constraints."""
    import cvxpy as cp

    if basis not in FEATURE_BASES:
        raise ValueError(f"unknown feature basis {basis!r}; choose one of {sorted(FEATURE_BASES)}")
    feats = FEATURE_BASES[basis]
    tasks = sorted({s.task_index for s in segments})
    col = {i: k for k, i in enumerate(tasks)}
    phis = [feats(relative(s.states, s.task_index)) for s in segments]
    n_w = phis[0].shape[1]
    w, b, t = cp.Variable(n_w), cp.Variable(len(tasks)), cp.Variable()

    def value(k: int, rows) -> cp.Expression:
        return phis[k][rows] @ w + b[col[segments[k].task_index]]

    dec_rows: list[tuple[int, int]] = []  # (trajectory, step j) of every constrained transition j -> j + 1
    for k, seg in enumerate(segments):
        both_out = ~seg.in_goal[:-1] & ~seg.in_goal[1:]
        dec_rows.extend((k, int(j)) for j in np.flatnonzero(both_out))
    diff_phi = np.array([phis[k][j] - phis[k][j + 1] for k, j in dec_rows]).reshape(-1, n_w)
    dec_eps = np.array([eps(segments[k].task_index) for k, _ in dec_rows])
    decrease = diff_phi @ w - dec_eps  # per-task offsets cancel within a task
    pairs = [(k, m) for k, a in enumerate(segments) for m, c in enumerate(segments) if c.task_index == a.task_index + 1]
    boundary = [value(k, -1) - value(m, 0) for k, m in pairs]
    all_phi = np.concatenate(phis)
    all_col = np.concatenate([np.full(len(p), col[s.task_index]) for p, s in zip(phis, segments, strict=True)])
    nonneg = all_phi @ w + b[all_col] >= 0
    norm = [cp.abs(w) <= 1, cp.abs(b) <= offset_bound]

    cons = [nonneg, t <= 1, *norm]
    if len(dec_rows):
        cons.append(decrease >= t)
    cons += [e >= t for e in boundary]
    prob = cp.Problem(cp.Maximize(t), cons)
    prob.solve(solver=cp.CLARABEL)
    margin = float(t.value) if t.value is not None else float("-inf")
    if prob.status in ("optimal", "optimal_inaccurate") and margin > slack_tol:
        cert = ConvexCertificate(np.asarray(w.value), {i: float(b.value[col[i]]) for i in tasks}, basis, relative, eps)
        return SynthesisResult(True, margin, cert, status=prob.status)

    # elastic: the least total slack that makes every decrease and boundary constraint hold with margin 0
    s_dec = cp.Variable(len(dec_rows), nonneg=True)
    s_bnd = cp.Variable(len(pairs), nonneg=True)
    cons = [nonneg, *norm]
    if len(dec_rows):
        cons.append(decrease + s_dec >= 0)
    cons += [e + s_bnd[q] >= 0 for q, e in enumerate(boundary)]
    elastic = cp.Problem(cp.Minimize(cp.sum(s_dec) + cp.sum(s_bnd)), cons)
    elastic.solve(solver=cp.CLARABEL)
    conflicts: list[Conflict] = []
    if s_dec.value is not None:
        conflicts += [Conflict("decrease", k, j, None, float(v))
                      for (k, j), v in zip(dec_rows, s_dec.value, strict=True) if v > slack_tol]
    if len(pairs) and s_bnd.value is not None:
        conflicts += [Conflict("boundary", k, -1, m, float(v))
                      for (k, m), v in zip(pairs, s_bnd.value, strict=True) if v > slack_tol]
    return SynthesisResult(False, margin, None, conflicts, status=f"{prob.status}; elastic {elastic.status}")
