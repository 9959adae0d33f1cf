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
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from itertools import combinations_with_replacement
from pathlib import Path
from typing import Any

import numpy as np
import torch

from certify.certificates.features import task_runs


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
    """C(s, i) = w . phi(relative(s, i)) + b_i (b_i beyond the synthesized tasks: the last one's).

    With a ``family`` it also offers what ``verifiers.empirical.check`` needs (``kind``,
    ``check_input``, ``values``, ``eps_of``, ``bounds``), so the empirical checker takes it
    like a neural certificate; with the ``affine`` basis ``layered()`` gives it to region
    verification (``verifiers.box_conditions``).
    """

    weights: np.ndarray
    offsets: dict[int, float]
    basis: str
    relative: Callable[[np.ndarray, int], np.ndarray]
    eps: Callable[[int], float]
    family: Any = None
    state_dim: int | None = None
    env: str | None = None
    training: dict = field(default_factory=dict)
    structure: str = "offsets"
    """"offsets" or "levels" (``STRUCTURES``)."""
    family_params: dict = field(default_factory=dict)
    """The environment parameters the family was built with (rebuilds it on load)."""

    @property
    def kind(self) -> str:
        return f"convex-{self.structure}-{self.basis}"

    def offset(self, i: int) -> float:
        return self.offsets.get(int(i), self.offsets[max(self.offsets)])

    def values_at(self, states: np.ndarray, i: int) -> np.ndarray:
        phi = FEATURE_BASES[self.basis](self.relative(np.asarray(states, dtype=np.float64), int(i)))
        if self.structure == "levels":
            return level(i + 1) + level_gap(i) * (phi @ self.weights)
        return phi @ self.weights + self.offset(i)

    # --- what the empirical checker needs ----------------------------------------------------------
    def check_input(self, ts: Any) -> None:
        if self.state_dim is not None and ts.state_dim != self.state_dim:
            raise ValueError(f"the certificate ({self.kind}) expects states of dimension {self.state_dim}, "
                             f"the trajectory set has dimension {ts.state_dim}")

    def values(self, ts: Any, feed: str | None = None) -> np.ndarray:
        """C at every state of a trajectory set (flat, aligned with ``ts.states``)."""
        out = np.empty(len(ts.states), dtype=np.float64)
        for a, b, i in task_runs(np.repeat(ts.task_index, ts.lengths)):
            out[a:b] = self.values_at(ts.states[a:b], i)
        return out

    def eps_of(self, task_index: np.ndarray) -> np.ndarray:
        task_index = np.asarray(task_index, dtype=np.int64)
        uniq, inv = np.unique(task_index, return_inverse=True)
        return np.array([self.eps(int(i)) for i in uniq], dtype=np.float64)[inv.reshape(task_index.shape)]

    def bounds(self, task_index: np.ndarray) -> None:
        return None

    def eps_table(self, indices: Sequence[int]) -> dict[str, float]:
        return {str(i): float(self.eps(int(i))) for i in indices}

    # --- region verification --------------------------------------------------------------------------
    def layered(self) -> Any:
        """A ``LayeredCertificate`` for region verification: relative coordinates as an affine layer (read off
        where they are affine), the feature basis (``QuadraticFeatures`` for the quadratic one) and the linear
        read-out with the structure's levels or offset folded in."""
        from torch import nn

        from verifiers.bounds import QuadraticFeatures
        from verifiers.box_conditions import LayeredCertificate, affine_layer, check_affine

        if self.state_dim is None:
            raise ValueError("region verification of a convex certificate needs its state dimension")
        d = self.state_dim

        def layers(i: int) -> list:
            rel = affine_layer(lambda s: self.relative(s, i), d)
            n_z = rel.out_features
            basis = [] if self.basis == "affine" else [QuadraticFeatures(n_z)]
            w = torch.as_tensor(self.weights, dtype=torch.float64)
            if self.structure == "levels":
                weight, bias = level_gap(i) * w, level(i + 1)
            else:
                weight, bias = w, self.offset(i)
            if self.basis == "affine":  # phi = (1, z): the constant feature joins the bias
                bias, weight = bias + float(weight[0]), weight[1:]
            out = nn.Linear(weight.numel(), 1).double().requires_grad_(False)
            with torch.no_grad():
                out.weight.copy_(weight[None])
                out.bias.fill_(float(bias))
            return [rel, *basis, out]

        def domain_check(low: np.ndarray, high: np.ndarray, i: int) -> bool:
            rel = lambda s: self.relative(s, i)  # noqa: E731
            return check_affine(rel, affine_layer(rel, d), low, high)

        return LayeredCertificate(layers, self.eps, lambda s, i: self.values_at(s, i), domain_check)

    # --- files -------------------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {"kind": self.kind, "basis": self.basis, "structure": self.structure, "weights": self.weights.tolist(),
                "offsets": {str(k): v for k, v in self.offsets.items()}, "state_dim": self.state_dim,
                "env": self.env, "family_params": self.family_params, "training": self.training}

    def save(self, path: str | Path) -> Path:
        """JSON with the weights, offsets and basis (the family and the margin rule are rebuilt on load)."""
        from certify.files import atomic_path

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(self.to_dict(), indent=1))
        return path


def margin_eps(family: Any, margins: Any = None) -> Callable[[int], float]:
    """eps_i of the project's margin rule (``certify.certificates.MarginRule``) for a family's horizons."""
    from certify.certificates.margins import MarginRule

    rule = margins if margins is not None else MarginRule()
    return lambda i: float(rule.eps(int(i), family.horizon(int(i))))


def load_convex_certificate(path: str | Path, family: Any = None, margins: Any = None) -> ConvexCertificate:
    """Read ``save``'s JSON; the family is rebuilt from the file's env and parameters unless given."""
    d = json.loads(Path(path).read_text())
    if not isinstance(d, dict):
        raise ValueError(f"{path}: malformed convex certificate (not a JSON object)")
    if d.get("basis") not in FEATURE_BASES:
        raise ValueError(f"{path}: malformed convex certificate (basis {d.get('basis')!r}, not one of "
                         f"{', '.join(FEATURE_BASES)})")
    if d.get("structure", "offsets") not in STRUCTURES:
        raise ValueError(f"{path}: malformed convex certificate (structure {d.get('structure')!r}, not one of "
                         f"{', '.join(STRUCTURES)})")
    if family is None:
        if not d.get("env"):
            raise ValueError(f"{path}: the convex certificate names no environment; pass its task family")
        from certify.envs import make_model

        family = make_model(d["env"], **(d.get("family_params") or {})).family()
    try:
        return ConvexCertificate(np.asarray(d["weights"], dtype=np.float64).reshape(-1),
                                 {int(k): float(v) for k, v in d["offsets"].items()}, d["basis"],
                                 family.to_relative, margin_eps(family, margins), family, d.get("state_dim"),
                                 d.get("env"), d.get("training") or {}, d.get("structure", "offsets"),
                                 d.get("family_params") or {})
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise ValueError(f"{path}: malformed convex certificate ({type(e).__name__}: {e})") from None


def is_convex_file(path: str | Path) -> bool:
    """Whether ``path`` holds a convex certificate (JSON with a "convex-..." kind)."""
    try:
        with open(path, "rb") as f:
            if f.read(1) != b"{":
                return False
        return str(json.loads(Path(path).read_text()).get("kind", "")).startswith("convex-")
    except (OSError, ValueError, AttributeError):
        return False


def load_any_certificate(path: str | Path) -> Any:
    """A convex certificate (JSON) or a neural one (``certify.certificates.load_certificate``)."""
    if is_convex_file(path):
        return load_convex_certificate(path)
    from certify.certificates import load_certificate

    return load_certificate(path)


def synthesize_for_family(ts: Any, family: Any, basis: str = "quadratic", margins: Any = None,
                          env: str | None = None, structure: str = "offsets",
                          family_params: dict | None = None) -> SynthesisResult:
    """``synthesize`` over a trajectory set of a task family: its goal sets, relative coordinates and margins."""
    if family.relative is None:
        raise ValueError("convex synthesis works in task-relative coordinates; this family has none")
    segs = segments_from(ts, lambda s, i: family.task(i).goal.contains(s))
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


def level(i: int) -> float:
    """x_i = 1 / (1 + i): the levels of the ``levels`` structure (as in ``certify.certificates.MarginRule``)."""
    return 1.0 / (1.0 + i)


def level_gap(i: int) -> float:
    """x_i - x_{i+1}."""
    return 1.0 / ((1.0 + i) * (2.0 + i))


STRUCTURES = ("offsets", "levels")
"""``offsets``: C = w . phi + b_i (offsets learned per synthesized task; unseen tasks reuse the last);
``levels``: C = x_{i+1} + (x_i - x_{i+1}) V with V = w . phi kept in [delta, 1 - delta] at the training states,
so conditions 1 and 3 hold wherever V stays in that range, for every task index (the structured certificate's
construction, linear in w)."""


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
        raise ValueError(f"unknown feature basis {basis!r}; choose one of {sorted(FEATURE_BASES)}")
    if structure not in STRUCTURES:
        raise ValueError(f"unknown structure {structure!r}; choose one of {STRUCTURES}")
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

        decrease = diff_phi @ w - np.array([eps(i) for i in dec_task])  # per-task offsets cancel within a task
        pairs = [(k, m) for k, a in enumerate(segments) for m, c in enumerate(segments)
                 if c.task_index == a.task_index + 1]
        boundary = [value(k, -1) - value(m, 0) for k, m in pairs]
        all_col = np.concatenate([np.full(len(p), col[s.task_index]) for p, s in zip(phis, segments, strict=True)])
        base = [all_phi @ w + b[all_col] >= 0, cp.abs(w) <= 1, cp.abs(b) <= offset_bound]
    else:
        decrease = diff_phi @ w - np.array([eps(i) / level_gap(i) for i in dec_task])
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
