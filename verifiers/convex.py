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

A second structure, ``levels`` (``STRUCTURES``), is the structured certificate's
construction made linear: C(s, i) = x_{i+1} + (x_i - x_{i+1}) V(s, i) with fixed
levels x_i = 1/(1+i) and V = w . phi(z) constrained to [delta, 1 - delta] at every
training state; condition 2 becomes w . (phi_j - phi_{j+1}) >= eps_i / (x_i - x_{i+1}) + t
and conditions 1 and 3 hold wherever V stays in range, for unseen task indices too
(the ``offsets`` structure reuses the last synthesized offset for unseen tasks, so its
condition 3 fails across test-task boundaries).

t* > 0 gives a certificate satisfying every constraint strictly. When t* <= 0 no
certificate of the class orders the transitions with their margins; the
elastic problem (minimize the total slack that the decrease and boundary
constraints need, same normalization) names the transitions whose slack must be
positive: the trajectory segments that no certificate of the class can order
(for example a trajectory that returns to a state it visited).

The certificate's value model and file format (``ConvexCertificate``,
``FEATURE_BASES``, ``STRUCTURES``, loading) live in the model layer,
``certify.certificates.convex``; the margins, the levels and the condition-3
pairing (by episode, as the checker pairs) are ``certify.conditions``'s.
"""

from __future__ import annotations

import json  # noqa: F401  (tests patch verifiers.convex.json, the module saving used to live in)
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from certify.certificates import convex as model
from certify.certificates.convex import (  # noqa: F401  (imported from here by older callers)
    FEATURE_BASES,
    STRUCTURES,
    affine_features,
    is_convex_file,
    margin_eps,
    quadratic_features,
)
from certify.conditions import (
    boundary_margin,
    decrease_margin,
    episode_numbers,
    episode_ranks,
    level_gap,
    pair_by_episode,
)
from certify.errors import InvalidValueError
from verifiers.box_conditions import LayeredCertificate, from_certificate


@dataclass(frozen=True)
class Segment:
    """A training trajectory as the synthesis sees it."""

    states: np.ndarray
    task_index: int
    in_goal: np.ndarray
    """Per state: whether it lies in G_i."""
    episode: int | None = None
    """Its episode number (condition-3 pairing); None: its rank among the segments of its task."""


@dataclass
class ConvexCertificate(model.ConvexCertificate):
    """``certify.certificates.ConvexCertificate`` with ``layered()``, for callers that still use it
    (the adapter is ``verifiers.box_conditions.from_certificate``)."""

    def layered(self) -> LayeredCertificate:
        return from_certificate(self)


def _with_layered(c: model.ConvexCertificate) -> ConvexCertificate:
    return ConvexCertificate(**{f.name: getattr(c, f.name) for f in fields(c)})


def load_convex_certificate(path: str | Path, family: Any = None, margins: Any = None) -> ConvexCertificate:
    """``certify.certificates.convex.load_convex_certificate``, with ``layered()``."""
    return _with_layered(model.load_convex_certificate(path, family, margins))


def load_any_certificate(path: str | Path) -> Any:
    """A convex certificate (JSON) or a neural one: ``certify.certificates.load_certificate``."""
    from certify.certificates import load_certificate

    return load_certificate(path)


def synthesize_for_family(ts: Any, family: Any, basis: str = "quadratic", margins: Any = None,
                          env: str | None = None, structure: str = "offsets",
                          family_params: dict | None = None) -> SynthesisResult:
    """``synthesize`` over a trajectory set of a task family: its goal sets, relative coordinates and margins."""
    if family.relative is None:
        raise InvalidValueError("convex synthesis works in task-relative coordinates; this family has none")
    segs = segments_from(ts, lambda s, i: family.task(i).goal.contains(s), episodes=episode_numbers(ts))
    eps = margin_eps(family, margins)
    res = synthesize(segs, family.to_relative, eps, basis=basis, structure=structure)
    if res.certificate is not None:
        c = res.certificate
        res.certificate = ConvexCertificate(c.weights, c.offsets, basis, family.to_relative, eps, family,
                                            int(ts.state_dim), env, {"margin": res.margin, "status": res.status},
                                            structure, dict(family_params or {}))
    return res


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


def segments_from(trajectories: Iterable, goal_contains: Callable[[np.ndarray, int], np.ndarray] | None = None,
                  episodes: Sequence[int] | None = None) -> list[Segment]:
    """Segments from objects with ``states``, ``task_index`` and ``goal_mask`` (a ``TrajectorySet``'s items),
    with their episode numbers if given (``certify.conditions.episode_numbers`` of the set)."""
    out = []
    for k, tr in enumerate(trajectories):
        states = np.asarray(tr.states, dtype=np.float64)
        if goal_contains is not None:
            mask = np.asarray(goal_contains(states, int(tr.task_index)), dtype=bool)
        else:
            mask = np.asarray(tr.goal_mask, dtype=bool)
        out.append(Segment(states, int(tr.task_index), mask, None if episodes is None else int(episodes[k])))
    return out


def boundary_segment_pairs(segments: Sequence[Segment]) -> list[tuple[int, int]]:
    """(task-i segment, task-(i+1) segment) pairs of condition 3, by episode as the checker pairs trajectories
    (their ranks within their tasks where a segment has no episode number)."""
    task = np.array([s.task_index for s in segments], dtype=np.int64)
    if any(s.episode is None for s in segments):
        episode = episode_ranks(task)
    else:
        episode = np.array([s.episode for s in segments], dtype=np.int64)
    src, dst = pair_by_episode(task, episode)
    return sorted(zip(src.tolist(), dst.tolist(), strict=True))


def synthesize(segments: Sequence[Segment], relative: Callable[[np.ndarray, int], np.ndarray],
               eps: Callable[[int], float], basis: str = "quadratic", structure: str = "offsets",
               offset_bound: float = 10.0, weight_bound: float = 100.0, delta: float = 1e-3,
               slack_tol: float = 1e-7) -> SynthesisResult:
    """The LP of the module docstring; on infeasibility the elastic problem's conflicting constraints.

    ``structure`` (``STRUCTURES``): "offsets" (|w| <= 1, |b_i| <= offset_bound, condition 3 as constraints
    between consecutive tasks' trajectories) or "levels" (|w| <= weight_bound, V in [delta, 1 - delta] at every
    training state, the decrease measured in V: w . (phi_j - phi_{j+1}) - eps_i / (x_i - x_{i+1}) >= t).
    """
    import cvxpy as cp

    if basis not in FEATURE_BASES:
        raise InvalidValueError(f"unknown feature basis {basis!r}; choose one of {sorted(FEATURE_BASES)}")
    if structure not in STRUCTURES:
        raise InvalidValueError(f"unknown structure {structure!r}; choose one of {STRUCTURES}")
    feats = FEATURE_BASES[basis]
    tasks = sorted({s.task_index for s in segments})
    col = {i: k for k, i in enumerate(tasks)}
    phis = [feats(relative(s.states, s.task_index)) for s in segments]
    n_w = phis[0].shape[1]
    w, b, t = cp.Variable(n_w), cp.Variable(len(tasks)), cp.Variable()

    dec_rows: list[tuple[int, int]] = []  # (trajectory, step j) of every constrained transition j -> j + 1
    for k, seg in enumerate(segments):
        both_out = ~seg.in_goal[:-1] & ~seg.in_goal[1:]
        dec_rows.extend((k, int(j)) for j in np.flatnonzero(both_out))
    diff_phi = np.array([phis[k][j] - phis[k][j + 1] for k, j in dec_rows]).reshape(-1, n_w)
    dec_task = [segments[k].task_index for k, _ in dec_rows]
    all_phi = np.concatenate(phis)
    pairs: list[tuple[int, int]] = []
    boundary: list = []
    if structure == "offsets":
        def value(k: int, row: int):
            return phis[k][row] @ w + b[col[segments[k].task_index]]

        # per-task offsets cancel within a task: C_j - C_{j+1} = (phi_j - phi_{j+1}) . w
        decrease = decrease_margin(diff_phi @ w, 0.0, np.array([eps(i) for i in dec_task]))
        pairs = boundary_segment_pairs(segments)
        boundary = [boundary_margin(value(k, -1), value(m, 0)) for k, m in pairs]
        all_col = np.concatenate([np.full(len(p), col[s.task_index]) for p, s in zip(phis, segments, strict=True)])
        base = [all_phi @ w + b[all_col] >= 0, cp.abs(w) <= 1, cp.abs(b) <= offset_bound]
    else:
        # condition 2 divided by x_i - x_{i+1}: the decrease of V against epsV_i
        decrease = decrease_margin(diff_phi @ w, 0.0, np.array([eps(i) / level_gap(i) for i in dec_task]))
        v = all_phi @ w
        base = [v >= delta, v <= 1 - delta, cp.abs(w) <= weight_bound, b == 0]

    cons = [*base, t <= 1]
    if len(dec_rows):
        cons.append(decrease >= t)
    cons += [e >= t for e in boundary]
    prob = cp.Problem(cp.Maximize(t), cons)
    prob.solve(solver=cp.CLARABEL)
    margin = float(t.value) if t.value is not None else float("-inf")
    if prob.status in ("optimal", "optimal_inaccurate") and margin > slack_tol:
        offsets = {i: float(b.value[col[i]]) for i in tasks}
        cert = ConvexCertificate(np.asarray(w.value), offsets, basis, relative, eps, structure=structure)
        return SynthesisResult(True, margin, cert, status=prob.status)

    # elastic: the least total slack that makes every decrease and boundary constraint hold with margin 0
    s_dec = cp.Variable(len(dec_rows), nonneg=True)
    s_bnd = cp.Variable(len(pairs), nonneg=True)
    cons = list(base)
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
