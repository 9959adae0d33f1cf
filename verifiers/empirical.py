"""The empirical checker of Definition 3.2: margins of every transition, violations per task.

Given a certificate C and a trajectory set, ``check`` evaluates C once at every
state (one batched forward pass) and then, with array operations only:

- condition 1 (non-negativity) at every visited state: violated where C < 0
  (or C is not finite);
- condition 2 (strict decrease within task i) for every transition (s_j, s_{j+1})
  whose two states lie outside G_i (transitions with a state in the goal are not
  checked, as the definition says): margin C(s_j, i) - C(s_{j+1}, i) - eps_i,
  violated where margin <= 0; eps_i comes from the certificate's rule (the task's
  horizon), never from the trajectory;
- condition 3 (decrease across tasks): a trajectory set holds separate episodes,
  so the task sequence is formed by episode number (the one the set records in
  ``meta["episode_of"]``, else a trajectory's rank among those of its task, in set
  order; ``certify.conditions.episode_numbers``): for every trajectory of task i+1 with episode
  e, and the trajectory of task i with the same episode e if the set has one,
  margin C(last state of the task-i trajectory, i) - C(first state of the
  task-(i+1) trajectory, i+1), violated where margin <= 0 (the definition's
  strict decrease, with no eps). Each such check belongs to task i+1 and to its
  task-(i+1) trajectory (t = 0).

Violation % of a task (or trajectory) = violations of conditions 2 and 3 /
checks of conditions 2 and 3; N_pi (the paper's total) is the number of
condition 2 and 3 violations. Condition 1 is counted per state and reported
beside them. A task passes when its violation % is at most the threshold and it
has no condition-1 violation. Whether each trajectory solved its task (ground
truth from the environment) is reported beside its violations, not mixed in.

Optional absorbing failures (``unsafe=``, off by default; an extension, not part
of Definition 3.2): an episode that ends in a state violating the task's
constraints (a collision) is, in the MDP, absorbed there. Given the constraint
predicate, the checker checks that absorbing step (s_T, s_T) for condition 2,
and its margin is C(s_T) - C(s_T) - eps_i = -eps_i, always a violation. So every
episode ended by a collision has at least one flagged step, while its earlier
transitions are checked as usual. Without ``unsafe`` such an episode can show
zero violations: each of its steps made certificate progress.

For the ``structured`` certificate conditions 1 and 3 hold by construction
(x_{i+1} < C(s, i) < x_i); ``check`` asserts this bound on every state and
raises if it ever fails.

The margins, the checked transitions and the pairing are ``certify.conditions``'s,
shared with certificate training and the formal verifiers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Protocol

import numpy as np

from certify.certificates.models import Certificate, CertificateError
from certify.conditions import (
    boundary_margin,
    boundary_pairs,
    decrease_margin,
    decrease_transitions,
    episode_numbers,
    violated,
)
from certify.errors import InvalidValueError
from certify.tasks import TaskFamily
from certify.trajectories import TrajectorySet

CONDITIONS = (1, 2, 3)


class CertificateLike(Protocol):
    """What ``check`` needs of a certificate (``certify.certificates.Certificate`` has it; so can a table)."""

    kind: str
    family: TaskFamily

    def check_input(self, ts: TrajectorySet) -> None: ...

    def values(self, ts: TrajectorySet, feed: str | None = None) -> np.ndarray: ...

    def eps_of(self, task_index: np.ndarray) -> np.ndarray: ...

    def bounds(self, task_index: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None: ...


@dataclass(frozen=True)
class TaskCheck:
    """Per-task results (one row of the report's ``tasks``)."""

    index: int
    split: str
    trajectories: int
    solved: int
    transitions: int
    """checks of conditions 2 and 3."""
    violations: dict[int, int]
    violation_pct: float
    passed: bool
    min_margin: float | None

    def to_dict(self) -> dict:
        return {"index": self.index, "split": self.split, "trajectories": self.trajectories, "solved": self.solved,
                "transitions": self.transitions,
                "violations": {f"condition_{c}": int(self.violations[c]) for c in CONDITIONS},
                "violation_pct": self.violation_pct, "passed": self.passed, "min_margin": self.min_margin}


@dataclass
class CheckResult:
    """Everything ``check`` computed; arrays are aligned with the trajectory set.

    Attributes:
        ts: the trajectory set checked.
        certificate_kind: e.g. "structured-mlp".
        threshold: pass threshold in violation % (per task).
        values: C at every state (flat, aligned with ``ts.states``).
        violated1: condition-1 violation at every state.
        state2, traj2: for every transition of ts, the flat index of s_j and its trajectory.
        checked2: whether the transition is checked for condition 2 (both states outside the goal).
        eps2: eps_i of the transition's task.
        margin2: condition-2 margin (NaN where not checked).
        last3, first3: flat state indices of condition-3 pairs (last of task i, first of task i+1).
        from3, to3: their trajectories (task i, task i+1).
        margin3: condition-3 margins.
        episode: episode number of every trajectory.
        absorbed: trajectories that end in an unsafe state (checked with ``unsafe=``), one absorbing step each.
        margin_absorbed: margins of those absorbing steps (-eps_i).
        tasks: per-task results, by increasing index.
    """

    ts: TrajectorySet = field(repr=False)
    certificate_kind: str
    threshold: float
    values: np.ndarray = field(repr=False)
    violated1: np.ndarray = field(repr=False)
    state2: np.ndarray = field(repr=False)
    traj2: np.ndarray = field(repr=False)
    checked2: np.ndarray = field(repr=False)
    eps2: np.ndarray = field(repr=False)
    margin2: np.ndarray = field(repr=False)
    last3: np.ndarray = field(repr=False)
    first3: np.ndarray = field(repr=False)
    from3: np.ndarray = field(repr=False)
    to3: np.ndarray = field(repr=False)
    margin3: np.ndarray = field(repr=False)
    episode: np.ndarray = field(repr=False)
    absorbed: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), repr=False)
    margin_absorbed: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    tasks: list[TaskCheck] = field(default_factory=list)

    # --- violation masks ------------------------------------------------------------------
    @cached_property
    def violated2(self) -> np.ndarray:
        """Condition-2 violation of every recorded transition (False where not checked; absorbing steps apart)."""
        return self.checked2 & violated(self.margin2)

    @cached_property
    def violated3(self) -> np.ndarray:
        return violated(self.margin3)

    # --- per trajectory -------------------------------------------------------------------
    @property
    def trajectory_checks(self) -> np.ndarray:
        k = len(self.ts)
        return (np.bincount(self.traj2[self.checked2], minlength=k) + np.bincount(self.to3, minlength=k)
                + np.bincount(self.absorbed, minlength=k))

    @property
    def trajectory_violations(self) -> np.ndarray:
        """Condition 2 and 3 violations of every trajectory."""
        k = len(self.ts)
        return (np.bincount(self.traj2[self.violated2], minlength=k)
                + np.bincount(self.to3[self.violated3], minlength=k)
                + np.bincount(self.absorbed[violated(self.margin_absorbed)], minlength=k))

    @property
    def trajectory_violation_pct(self) -> np.ndarray:
        checks = self.trajectory_checks
        return 100.0 * self.trajectory_violations / np.maximum(checks, 1)

    @property
    def zero_violation_share(self) -> float:
        """Share of trajectories with no violation of conditions 2 and 3."""
        return float(np.mean(self.trajectory_violations == 0)) if len(self.ts) else 1.0

    # --- totals ---------------------------------------------------------------------------
    def count(self, condition: int) -> int:
        if condition == 2:
            return int(self.violated2.sum()) + int(np.sum(violated(self.margin_absorbed)))
        return {1: int(self.violated1.sum()), 3: int(self.violated3.sum())}[condition]

    @property
    def n_violations(self) -> int:
        """N_pi: violations of conditions 2 and 3 over all tasks of the set."""
        return self.count(2) + self.count(3)

    @property
    def n_checks(self) -> int:
        return int(self.checked2.sum()) + int(self.margin3.size) + int(self.absorbed.size)

    @property
    def violation_pct(self) -> float:
        return 100.0 * self.n_violations / max(self.n_checks, 1)

    @property
    def min_margin(self) -> float | None:
        m = np.concatenate([self.margin2[self.checked2], self.margin3, self.margin_absorbed])
        return float(m.min()) if m.size else None

    @property
    def passed(self) -> bool:
        return all(t.passed for t in self.tasks)

    @property
    def solved(self) -> np.ndarray:
        return self.ts.solved

    def split_totals(self, split: str) -> dict:
        """N_pi, checks and violation % over the tasks of one split ("train" or "test")."""
        rows = [t for t in self.tasks if t.split == split]
        v = sum(t.violations[2] + t.violations[3] for t in rows)
        n = sum(t.transitions for t in rows)
        return {"tasks": len(rows), "violations": v, "transitions": n, "violation_pct": 100.0 * v / max(n, 1)}

    def summary(self) -> dict:
        """The report's ``summary``: counts over all tasks of the set (N_pi = ``violations``)."""
        return {
            "tasks": len(self.tasks),
            "trajectories": len(self.ts),
            "solved": int(self.ts.solved.sum()),
            "passed": sum(t.passed for t in self.tasks),
            "violations": self.n_violations,
            "violations_by_condition": {f"condition_{c}": self.count(c) for c in CONDITIONS},
            "transitions": self.n_checks,
            "violation_pct": self.violation_pct,
            "min_margin": self.min_margin,
            "zero_violation_share": self.zero_violation_share,
            "absorbed": int(self.absorbed.size),
            "test": self.split_totals("test"),
            "train": self.split_totals("train"),
        }

    def to_report(self, agent: str | None = None, env: str | None = None, certificate_path: str | None = None,
                  certificate_sha256: str | None = None, eps: dict | None = None,
                  provenance: dict | None = None) -> dict:
        """The ``report.json`` object of DESIGN.md."""
        return {
            "agent": agent,
            "env": env if env is not None else self.ts.meta.get("env_id", self.ts.meta.get("env")),
            "certificate": {"kind": self.certificate_kind, "path": certificate_path, "sha256": certificate_sha256,
                            "eps": eps or {}},
            "threshold": self.threshold,
            "tasks": [t.to_dict() for t in self.tasks],
            "summary": self.summary(),
            "provenance": provenance or {},
        }


def check(cert: Certificate | CertificateLike, ts: TrajectorySet, family: TaskFamily | None = None,
          threshold: float = 10.0, feed: str | None = None,
          unsafe: Callable[[np.ndarray], np.ndarray] | None = None) -> CheckResult:
    """Check ``ts`` against ``cert`` (Definition 3.2); see the module docstring for what is counted.

    Args:
        cert: the certificate.
        ts: the trajectories (any tasks, any number of episodes per task).
        family: the task family (default: the certificate's); gives the train/test split.
        threshold: a task passes with a violation % of at most this.
        feed: LSTM feeding ("single" default, or "concatenated").
        unsafe: the task constraints' violation predicate on states (e.g. ``model.violates``): enables
            the absorbing-failure check of the module docstring. None (default): Definition 3.2 only.
    """
    family = family or cert.family
    if not 0.0 <= threshold <= 100.0:
        raise InvalidValueError(f"threshold must be a percentage in [0, 100], got {threshold}")
    cert.check_input(ts)
    values = cert.values(ts, feed)
    bounds = cert.bounds(ts.task_index)
    if bounds is not None and values.size:
        lo, hi = (np.repeat(x, ts.lengths) for x in bounds)
        bad = ~((values > lo) & (values < hi))
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            raise CertificateError(f"structured certificate out of its bounds at state {j}: C = {values[j]!r} not in "
                                   f"({lo[j]!r}, {hi[j]!r}); conditions 1 and 3 no longer hold by construction")
    violated1 = ~(values >= 0)

    state2, traj2, checked2 = decrease_transitions(ts)
    eps_traj = cert.eps_of(ts.task_index)
    eps2 = eps_traj[traj2]  # per trajectory, then per transition
    margin2 = np.where(checked2, decrease_margin(values[state2], values[state2 + 1], eps2), np.nan)

    episode = episode_numbers(ts)
    pairs = boundary_pairs(ts, episode)
    from3, to3, last3, first3 = pairs.from_traj, pairs.to_traj, pairs.last_state, pairs.first_state
    margin3 = boundary_margin(values[last3], values[first3])
    so = ts.state_offsets

    absorbed = np.zeros(0, np.int64)
    if unsafe is not None and len(ts):
        last = so[1:] - 1
        absorbed = np.flatnonzero(np.asarray(unsafe(ts.states[last]), dtype=bool) & ~ts.goal_mask[last])
    at = values[so[absorbed + 1] - 1]
    margin_absorbed = decrease_margin(at, at, eps_traj[absorbed])  # the absorbing step (s_T, s_T)

    result = CheckResult(ts=ts, certificate_kind=cert.kind, threshold=float(threshold), values=values,
                         violated1=violated1, state2=state2, traj2=traj2, checked2=checked2, eps2=eps2,
                         margin2=margin2, last3=last3, first3=first3, from3=from3, to3=to3, margin3=margin3,
                         episode=episode, absorbed=absorbed, margin_absorbed=margin_absorbed)
    result.tasks = per_task(result, family)
    if bounds is not None and (result.count(1) or result.count(3)):
        raise CertificateError("structured certificate broke condition 1 or 3, which hold by construction")
    return result


def per_task(r: CheckResult, family: TaskFamily) -> list[TaskCheck]:
    """Aggregate the per-transition results by task (bincount over the task indices present)."""
    ts = r.ts
    tasks = np.unique(ts.task_index)
    if tasks.size == 0:
        return []
    pos = {int(i): n for n, i in enumerate(tasks)}
    slot = np.searchsorted(tasks, ts.task_index)  # task slot of every trajectory
    m = tasks.size
    n_traj = np.bincount(slot, minlength=m)
    n_solved = np.bincount(slot, weights=ts.solved, minlength=m).astype(int)
    t2 = slot[r.traj2]
    absorbed_violated = r.absorbed[violated(r.margin_absorbed)]
    checks = (np.bincount(t2[r.checked2], minlength=m) + np.bincount(slot[r.to3], minlength=m)
              + np.bincount(slot[r.absorbed], minlength=m))
    v1 = np.bincount(np.repeat(slot, ts.lengths)[r.violated1], minlength=m)
    v2 = np.bincount(t2[r.violated2], minlength=m) + np.bincount(slot[absorbed_violated], minlength=m)
    v3 = np.bincount(slot[r.to3][r.violated3], minlength=m)
    # minimum margin: per trajectory over its contiguous transitions (reduceat), then per task
    per_traj = np.full(len(ts), np.inf)
    has = ts.lengths > 1
    if has.any():
        m2 = np.where(r.checked2, r.margin2, np.inf)
        per_traj[has] = np.minimum.reduceat(m2, ts.action_offsets[:-1][has])
    np.minimum.at(per_traj, r.to3, r.margin3)
    np.minimum.at(per_traj, r.absorbed, r.margin_absorbed)
    mins = np.full(m, np.inf)
    np.minimum.at(mins, slot, per_traj)
    out = []
    for i in tasks:
        n = pos[int(i)]
        pct = 100.0 * (v2[n] + v3[n]) / max(int(checks[n]), 1)
        out.append(TaskCheck(index=int(i), split=family.split(int(i)), trajectories=int(n_traj[n]),
                             solved=int(n_solved[n]), transitions=int(checks[n]),
                             violations={1: int(v1[n]), 2: int(v2[n]), 3: int(v3[n])}, violation_pct=float(pct),
                             passed=bool(pct <= r.threshold and v1[n] == 0),
                             min_margin=None if not np.isfinite(mins[n]) else float(mins[n])))
    return out
