"""Counterexample-guided repair of an SB3 agent (``certify repair``), read top to bottom.

The loop, one round at a time (CleanRL-like; round 0 only evaluates the source agent):

1. roll out: the current agent on the training tasks and the repair tasks (``tasks`` minus
   ``holdout``), from start states seeded per round (never the evaluation starts);
2. check: those trajectories against the certificate (``check_trajectories``); the
   candidates are the flagged states (counterexample transitions) and every state of a
   failed episode, ``states_per_round`` of them drawn uniformly (seeded);
3. label: the oracle planner plans from each candidate state to its task's goal within
   the task's remaining horizon (``dataclasses.replace(task, horizon=N_i - t)``; the plan is
   replay-verified like every oracle trajectory). The state is labelled with the plan's
   first action (``label="first"``) or every state along the plan with the plan's action
   there (``label="plan"``, DAgger-style, the default). States the planner cannot solve
   from are skipped and counted; a round that labels nothing stops the repair;
   A round whose repair rollouts have no flagged or failed state ends the repair early (the
   previous round's agent is clean there; more cloning would only drift);
4. fine-tune: behaviour cloning on all labelled states so far (aggregated over rounds),
   in the policy's own observation space (transform, VecNormalize, elapsed time as the
   agent sees them), plus a regularization term that keeps the actions on the source
   agent's own solved, certified trajectories (zero violations; the first round's
   rollouts) close to the source's (``certify.agents.finetune``);
5. re-check: roll out on the evaluation starts (seed ``seed``, ``episodes`` per task) of the
   training tasks, the repair tasks and the held-out tasks, check, record a ``RoundRecord``,
   and write the round's zip.

Which round's agent becomes the output (``keep``): "best" (default) picks it on validation
rollouts, never on the evaluation: every round's agent (and the source) is also rolled out
from one fixed set of validation starts of the training and repair tasks (seeded apart from
the evaluation's and the repair rollouts'), and the best is the one that solves the most
validation episodes, then with the fewest violations (later rounds win ties).
Behaviour cloning can undo a good round with the next one's few new labels; this keeps
the good one without looking at the evaluation. "last" takes the last round's agent.

With ``holdout``, no state of a held-out task is ever labelled or regularized on: the
held-out tasks measure generalization and are reported separately.

Generalization (measured with ``benchmarks/repair.py``: ppo_time on Car-Parking, ``--holdout 13-19``,
labels from tasks 0-12 only). ppo_time observes the raw position and the elapsed time. Tasks 17-19 start
at x = -44..-50 m, beyond every state of tasks 0-12 (x >= -36.5), and every held-out task reaches the
spot 25-50 steps later than any allowed task, so both inputs are out of the labelled range there;
nothing in the labels covers those observations, and what the network does there is its extrapolation.
Two choices decide that extrapolation, and both defaults follow the measurement:

- ``reg_weight`` 0 (was 1): the keep-close anchors pin the fine-tuned network to the source's function
  on the allowed tasks, and the labels' correction then extrapolates in a seed-dependent direction
  beyond them (turning into the road edge, reversing, overshooting the spot). With a certificate under
  which the source has 574-638 anchor states (the nominal oracle-trained one), held-out tasks went from
  9.0 to 6.0 [0, 9] of 14 solved with anchors (every repaired round: 0-2), 8.3 [6, 10] with training-task
  anchors only, 13.3 [12, 14] without (3 seeds). Under the default certificate the source has 0-80
  anchor states, which is why the old defaults reached 14/14 there. Pure DAgger on the oracle's labels
  clones the oracle's lane driving, which extrapolates along the lane.
- ``time_shift`` 2 (was 0): without anchors, 2 of 5 seeds still failed tasks 17-19 in the manoeuvre,
  which they reach at elapsed times no label has (11.8 [9.4, 14.0] of 14); with time-shifted copies of
  the labels (valid because the dynamics do not read the clock, and bounded by the label tasks' own
  horizons) every seed solved all 14 (14.0 [14.0, 14.0]), and the all-test repair stayed at 30/30 with
  training tasks 10/10 on every seed. Under the nominal certificate the two together: 14 and 14 of 14
  (2 seeds only), tasks 5-12 16/16 with no violation.

What this does not show: that repair generalizes where the held-out tasks need behaviour the allowed
tasks never demonstrate (the lane driving from x = -50 is the oracle's behaviour from x = -36 repeated).
Round 1 without anchors clones 40 plans and fails nearly everything (0/26 validation episodes); round 2
labels those failures and recovers, and the output round is chosen on validation rollouts.

Files (``repair`` writes them; ``-o repaired.zip`` in the CLI):

    repaired.zip               the repaired agent (the kept round's): the source zip with policy.pth replaced
    repaired.json              the repair record (settings, seeds, hashes, rounds)
    vecnormalize.pkl           copied from the source's, when it has one (unchanged statistics)
    repaired-repair/           the report folder (``report_dir``)
        repair.json            the same record, with provenance
        repair.png|svg         the rounds as lines: solved and violation %, train / test / held out
        labels.npz             the aggregated labelled states
        round1.zip ...         each completed round's agent (vecnormalize.pkl beside them if any)
        round0/ ... roundN/    evaluation check (report.json, counterexamples, trajectories.npz),
                               the validation rollouts' check under validation/ and, for rounds
                               >= 1, the repair rollouts' check under repair/

Every file is written atomically; the source zip is only read. An interrupted repair
leaves the source and every completed round's zip and record intact.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from certify.envs.base import EnvModel
from certify.errors import CertifyError

__all__ = ["LabelSet", "RepairConfig", "RepairError", "RepairRun", "RoundRecord", "SplitScore",
           "UnsupportedAlgorithmError", "report_dir_for", "repair"]

Notify = Callable[[str], None]


class RepairError(CertifyError, ValueError):
    """A repair that cannot run: bad settings, an unwritable output, nothing the planner could label."""


try:  # re-exported: refusals of an agent's algorithm are repair errors to the caller too
    from certify.agents.finetune import UnsupportedAlgorithmError
except ImportError:  # pragma: no cover - torch missing
    UnsupportedAlgorithmError = RepairError  # type: ignore[misc,assignment]

LABELS = ("plan", "first")
KEEP = ("best", "last")
ANCHORS = ("states", "trajectories")
CANDIDATES = ("flagged", "all")
ANCHOR_TASKS = ("all", "train")


@dataclass(frozen=True)
class RepairConfig:
    """Settings of a repair (recorded in repair.json).

    Attributes:
        tasks: the tasks to repair and evaluate on (default: the family's test tasks); training
            tasks are always rolled out as well (for "training tasks still solved").
        holdout: tasks of ``tasks`` never labelled: evaluated and reported separately.
        rounds: repair rounds.
        seed: seeds the evaluation starts (as ``certify check --seed``), and, derived from it, the
            repair rollouts' starts, the subsampling, the planner and the fine-tuning.
        episodes: evaluation episodes per task.
        repair_episodes: rollouts per task and round that counterexamples come from.
        states_per_round: planning calls per round (candidates subsampled to this many).
        label: "plan" (every state along the plan, DAgger-style) or "first" (the first action).
        planner: the oracle planner (``planners.registry``).
        fit_steps, batch_size, lr, reg_weight: fine-tuning (``TunablePolicy.fit``).
        threshold: the pass rule's violation % (a task passes when every trajectory reached the goal and its
            violations are at most floor(threshold % x checks), at least 1).
        keep: which round's agent is written to the output: "best" (on validation rollouts) or "last".
        anchors: where the keep-close term keeps the source's actions (the first round's repair rollouts):
            "trajectories", every state of a solved rollout with no violation at all (none where the
            certificate flags every rollout somewhere); "states", every state of a solved rollout whose own
            transition is not flagged.
        anchor_tasks: the tasks whose states are anchors: "all" (training and repair tasks) or "train" (the
            training tasks only: the repair tasks' region is left to the labels).
        time_shift: for agents that observe elapsed time, this many copies of every labelled and anchor state
            at later elapsed steps (``_time_shifted``; 0: none).
        candidates: where labels are planned from: "flagged" (flagged states and failed episodes' states) or
            "all" (every state of the repair rollouts; the early stop still reads the flagged and failed ones).
        perturb, perturb_scale: per round, this many more planning calls from perturbed copies of states drawn
            anywhere on the label tasks' repair rollouts (Gaussian noise, ``perturb_scale`` times each state
            dimension's spread over those rollouts; ``_perturbed``); 0: none.
    """

    tasks: tuple[int, ...] | None = None
    holdout: tuple[int, ...] = ()
    rounds: int = 3
    seed: int = 0
    episodes: int = 2
    repair_episodes: int = 2
    states_per_round: int = 40
    label: str = "plan"
    planner: str = "casadi"
    fit_steps: int = 1500
    batch_size: int = 256
    lr: float = 1e-3
    reg_weight: float = 0.0
    threshold: float = 10.0
    keep: str = "best"
    anchors: str = "trajectories"
    time_shift: int = 2
    candidates: str = "flagged"
    perturb: int = 0
    anchor_tasks: str = "all"
    perturb_scale: float = 0.5

    def validate(self) -> None:
        if self.rounds < 1:
            raise RepairError(f"--rounds must be at least 1, got {self.rounds}")
        if self.episodes < 1 or self.repair_episodes < 1:
            raise RepairError("episodes and repair episodes must be at least 1")
        if self.states_per_round < 1:
            raise RepairError(f"--states-per-round must be at least 1, got {self.states_per_round}")
        if self.keep not in KEEP:
            raise RepairError(f"--keep must be one of {', '.join(KEEP)}, got {self.keep!r}")
        if self.time_shift < 0:
            raise RepairError(f"--time-shift must be non-negative, got {self.time_shift}")
        if self.perturb < 0 or not self.perturb_scale >= 0:
            raise RepairError(f"--perturb and --perturb-scale must be non-negative, got {self.perturb}, "
                              f"{self.perturb_scale}")
        if self.anchor_tasks not in ANCHOR_TASKS:
            raise RepairError(f"--anchor-tasks must be one of {', '.join(ANCHOR_TASKS)}, got {self.anchor_tasks!r}")
        if self.candidates not in CANDIDATES:
            raise RepairError(f"--candidates must be one of {', '.join(CANDIDATES)}, got {self.candidates!r}")
        if self.anchors not in ANCHORS:
            raise RepairError(f"--anchors must be one of {', '.join(ANCHORS)}, got {self.anchors!r}")
        if self.label not in LABELS:
            raise RepairError(f"--label must be one of {', '.join(LABELS)}, got {self.label!r}")
        if self.fit_steps < 1 or self.batch_size < 1 or not self.lr > 0 or self.reg_weight < 0:
            raise RepairError("fit steps, batch size and learning rate must be positive, reg weight non-negative")

    def repair_seed(self, round_index: int) -> int:
        """Start-state seed of round ``round_index``'s repair rollouts: disjoint from evaluation seeds 0..9999."""
        return 10_000 + 100 * int(self.seed) + int(round_index)

    @property
    def validation_seed(self) -> int:
        """Start-state seed of the validation rollouts that pick the output round (``keep="best"``)."""
        return 10_000 + 100 * int(self.seed) + 99


# --- records ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SplitScore:
    """One group of tasks (training, repair/test, held out) in one evaluation."""

    tasks: int
    tasks_solved: int
    trajectories: int
    solved: int
    transitions: int
    violations: int
    violation_pct: float
    certified: int


@dataclass
class RoundRecord:
    """One round: the evaluation after it (round 0: the source agent) and what the round did.

    Attributes:
        round: 0 for the source agent, then 1..rounds.
        train, test, holdout: evaluation scores (training tasks; repair tasks; held-out tasks or None).
        validation: the round's agent on the validation starts (training and repair tasks).
        candidates: candidate states found in the repair rollouts (flagged + failed-episode states).
        planned: planning calls (the subsample).
        labelled_from: states the planner solved from (each a labelled state, or a plan of them).
        skipped: states the planner could not solve from (counted, not labelled).
        perturbed: planning calls from perturbed copies of rollout states (``perturb``), besides ``planned``.
        labelled: labelled states added this round; labelled_total: aggregated so far.
        regularized: states of the regularization term.
        fit: the fine-tuning log (``certify.agents.finetune.FitLog``) as a dict.
        seconds: wall time of the round (rollouts, checks, planning, fine-tuning, evaluation).
        zip: the round's agent file (None for round 0: the source).
    """

    round: int
    train: SplitScore
    test: SplitScore
    holdout: SplitScore | None = None
    validation: SplitScore | None = None
    candidates: int = 0
    planned: int = 0
    labelled_from: int = 0
    skipped: int = 0
    perturbed: int = 0
    labelled: int = 0
    labelled_total: int = 0
    regularized: int = 0
    fit: dict | None = None
    seconds: float = 0.0
    zip: str | None = None


@dataclass
class LabelSet:
    """Labelled states aggregated over rounds: (state, elapsed step, task) -> the oracle's action."""

    states: np.ndarray
    steps: np.ndarray
    task_index: np.ndarray
    actions: np.ndarray
    round: np.ndarray

    @classmethod
    def empty(cls, state_dim: int, action_dim: int) -> LabelSet:
        return cls(np.zeros((0, state_dim)), np.zeros(0, np.int64), np.zeros(0, np.int64),
                   np.zeros((0, action_dim)), np.zeros(0, np.int64))

    def __len__(self) -> int:
        return int(self.steps.size)

    def extend(self, other: LabelSet) -> LabelSet:
        return LabelSet(*(np.concatenate([a, b]) for a, b in zip(dataclasses.astuple(self), dataclasses.astuple(other),
                                                                 strict=True)))

    def save(self, path: Path) -> Path:
        from certify.files import atomic_path

        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, **asdict(self))
        return path


@dataclass
class RepairRun:
    """What ``repair`` did: the records per round, the round written to ``output``, the files."""

    rounds: list[RoundRecord]
    kept: int
    output: Path
    report_dir: Path
    record: dict
    files: list[Path] = field(default_factory=list)
    seconds: float = 0.0


# --- small pieces ----------------------------------------------------------------------------------------------


def report_dir_for(output: str | os.PathLike) -> Path:
    """The default report folder of an output zip: ``repaired.zip`` -> ``repaired-repair/`` beside it."""
    output = Path(output)
    return output.with_name(f"{output.stem}-repair")


def _say(notify: Notify | None, message: str) -> None:
    if notify is not None:
        notify(message)


def _writable(folder: Path, what: str) -> None:
    """Refuse (one line) unless ``folder`` exists as a writable folder or can be made; nothing is created."""
    probe = folder.absolute()
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise RepairError(f"{what} {folder}: cannot write there ({probe} is not a folder)")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise RepairError(f"{what} {folder}: cannot write there (permission denied on {probe})")


def _split_score(result, ts, tasks: Sequence[int]) -> SplitScore:
    """Scores of the tasks ``tasks`` in one check (CheckResult ``result`` of trajectory set ``ts``)."""
    wanted = set(int(i) for i in tasks)
    rows = [t for t in result.tasks if t.index in wanted]
    sel = np.isin(ts.task_index, list(wanted))
    certified = (result.trajectory_violations == 0) & ts.solved
    v = sum(t.violations[2] + t.violations[3] for t in rows)
    n = sum(t.transitions for t in rows)
    return SplitScore(tasks=len(rows), tasks_solved=sum(t.solved == t.trajectories for t in rows),
                      trajectories=int(sel.sum()), solved=int(ts.solved[sel].sum()), transitions=int(n),
                      violations=int(v), violation_pct=100.0 * v / max(n, 1), certified=int(certified[sel].sum()))


def _states_at(ts, traj: np.ndarray, t: np.ndarray) -> np.ndarray:
    return ts.states[ts.state_offsets[traj] + t]


def _candidates(ts, result, model: EnvModel, allowed: Sequence[int],
                every: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(trajectory, t) of every flagged state and every state of a failed episode, of tasks ``allowed``
    (``every``: of every episode, solved and certified ones too: DAgger over the whole rollout distribution).

    Only states with an action after them (not the last state), that violate no constraint
    and lie outside the goal: the states a corrective action can be planned from.
    """
    from verifiers.counterexamples import counterexamples

    cx = counterexamples(result)
    traj, t = [cx.trajectory], [cx.t]
    for k in (np.arange(len(ts)) if every else np.flatnonzero(~ts.solved)):
        traj.append(np.full(ts.lengths[k] - 1, k))
        t.append(np.arange(ts.lengths[k] - 1))
    traj, t = np.concatenate(traj).astype(np.int64), np.concatenate(t).astype(np.int64)
    pairs = np.unique(np.stack([traj, t], axis=1), axis=0).reshape(-1, 2)
    traj, t = pairs[:, 0], pairs[:, 1]
    keep = (t < ts.lengths[traj] - 1) & np.isin(ts.task_index[traj], list(allowed))
    traj, t = traj[keep], t[keep]
    s = _states_at(ts, traj, t)
    ok = ~np.asarray(model.violates(s), dtype=bool) & ~ts.goal_mask[ts.state_offsets[traj] + t]
    return traj[ok], t[ok]


def _anchors(ts, result, how: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(states, elapsed steps, tasks) whose source actions the keep-close term keeps.

    ``how="states"``: every state of a solved trajectory whose transition the check did not flag
    (no violation of conditions 1-3 from it); ``how="trajectories"``: every state of a solved
    trajectory with no violation at all. Only states with an action after them.
    """
    flat, traj = ts.transition_index()
    if how == "trajectories":
        sel = (ts.solved & (result.trajectory_violations == 0))[traj]
    else:
        from verifiers.counterexamples import counterexamples

        cx = counterexamples(result)
        flagged = np.zeros(ts.states.shape[0], dtype=bool)
        flagged[ts.state_offsets[cx.trajectory] + cx.t] = True
        sel = ts.solved[traj] & ~flagged[flat]
    steps = flat[sel] - ts.state_offsets[traj[sel]]
    return ts.states[flat[sel]], steps, ts.task_index[traj[sel]]


def _perturbed(ts, model: EnvModel, traj: np.ndarray, t: np.ndarray, scale: float,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Copies of the states (trajectory, t) with Gaussian noise of ``scale`` times each state dimension's spread
    over those rollouts' states; the (trajectory, t, state) of the copies that violate no constraint and lie
    outside their task's goal (the others are dropped). No direction is preferred: the noise is isotropic in
    units of the spread, so it covers the neighbourhood of the label tasks' rollouts, not any other task's."""
    family = model.family()
    base = _states_at(ts, traj, t)
    spread = np.std(ts.states[np.isin(np.repeat(np.arange(len(ts)), ts.lengths), np.unique(traj))], axis=0)
    noisy = base + rng.normal(size=base.shape) * scale * spread
    ok = ~np.asarray(model.violates(noisy), dtype=bool)
    for i in np.unique(ts.task_index[traj]):
        sel = ts.task_index[traj] == i
        ok[sel] &= ~np.asarray(family.task(int(i)).goal.contains(noisy[sel]), dtype=bool)
    return traj[ok], t[ok], noisy[ok]


def _time_shifted(states: np.ndarray, steps: np.ndarray, tasks: np.ndarray, targets: np.ndarray,
                  horizon: dict[int, int], copies: int, rng: np.random.Generator):
    """The rows plus ``copies`` copies of each at a later elapsed step t + d, d uniform in 0..N_max - N_i.

    The dynamics do not read the clock, so the oracle's (or the source's certified) action at state s
    is as good at step t + d as at t for any task whose horizon leaves the same steps after it:
    with N_max the largest horizon of the tasks labels come from (never a held-out task's), a state of
    task i reached at t is shifted by at most N_max - N_i, so the plan left from it still fits.
    Only the elapsed-time feature of the observation changes (an agent that observes time).
    """
    n = int(steps.size)
    if n == 0 or copies < 1:
        return states, steps, tasks, targets
    n_max = max(horizon.values())
    room = n_max - np.array([horizon[int(i)] for i in tasks], dtype=np.int64)
    d = np.floor(rng.random((copies, n)) * (room + 1)).astype(np.int64).reshape(-1)
    rep = lambda a: np.concatenate([a] + [a] * copies)  # noqa: E731
    return rep(states), np.concatenate([steps, np.tile(steps, copies) + d]), rep(tasks), rep(targets)


def _subsample(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """``k`` of ``n`` candidates, uniformly without replacement (so trajectories with more flagged or failed
    states get more labels), in candidate order."""
    return np.sort(rng.permutation(n)[:k])


def _label(planner, model: EnvModel, ts, traj: np.ndarray, t: np.ndarray, how: str, seed: int,
           round_index: int, starts: np.ndarray | None = None, offset: int = 0) -> tuple[LabelSet, int]:
    """Plan from every (trajectory, t) state to its task's goal within the remaining horizon; (labels, skipped).

    ``starts``: plan from these states instead (one per (trajectory, t): perturbed copies); ``offset`` keeps
    their planner seeds apart from the round's other calls.
    """
    from planners.registry import episode_seed

    family = model.family()
    out = LabelSet.empty(model.state_dim, model.action_dim)
    skipped = 0
    for k, (j, tj) in enumerate(zip(traj.tolist(), t.tolist(), strict=True)):
        task = family.task(int(ts.task_index[j]))
        remaining = task.horizon - tj
        if remaining < 1:
            skipped += 1
            continue
        start = _states_at(ts, np.array([j]), np.array([tj]))[0] if starts is None else starts[k]
        try:
            res = planner.plan(start, dataclasses.replace(task, horizon=remaining),
                               seed=episode_seed(seed, task.index, 1000 * round_index + offset + k))
        except (RuntimeError, ValueError, ArithmeticError):  # a solver's failure on one state skips that state
            skipped += 1
            continue
        if not res.success or res.trajectory.n_transitions == 0:
            skipped += 1
            continue
        plan = res.trajectory
        n = plan.n_transitions if how == "plan" else 1
        out = out.extend(LabelSet(states=plan.states[:n], steps=tj + np.arange(n), task_index=np.full(n, task.index),
                                  actions=plan.actions[:n], round=np.full(n, round_index)))
    return out, skipped


def _rollout_check(agent, model: EnvModel, bundle, tasks: Sequence[int], episodes: int, seed: int,
                   threshold: float, out_dir: Path, label: str, save: bool = True):
    """Roll ``agent`` out on ``tasks`` from starts seeded by ``seed``, check it, write the check (and rollouts)."""
    from certify.evaluation import check_trajectories

    ts = agent.rollout(model, tasks, episodes=episodes, seed=seed)
    run = check_trajectories(ts, bundle.certificate, out_dir, threshold=threshold, agent=label,
                             certificate_path=bundle.path, seeds={"rollout": seed}, plots=False)
    if save:
        ts.save(out_dir / "trajectories.npz")
    return ts, run


def _evaluate(agent, model: EnvModel, bundle, config: RepairConfig, groups: dict[str, list[int]], out_dir: Path,
              label: str) -> dict[str, SplitScore | None]:
    """Evaluation (seed ``config.seed``) and validation (``config.validation_seed``) scores of one agent."""
    tasks = sorted({i for g in groups.values() for i in g})
    ts, run = _rollout_check(agent, model, bundle, tasks, config.episodes, config.seed, config.threshold, out_dir,
                             label)
    scores = {name: (_split_score(run.result, ts, g) if g else None) for name, g in groups.items()}
    known = sorted(set(groups["train"]) | set(groups["test"]))
    ts, run = _rollout_check(agent, model, bundle, known, config.repair_episodes, config.validation_seed,
                             config.threshold, out_dir / "validation", label, save=False)
    scores["validation"] = _split_score(run.result, ts, known)
    return scores


def _rank(rec: RoundRecord) -> tuple:
    """Validation ranking (never the evaluation's): episodes solved, then fewer violations, then the later round."""
    v = rec.validation
    return (v.solved, -v.violation_pct, rec.round) if v is not None else (-1, -100.0, rec.round)


# --- the repair ------------------------------------------------------------------------------------------------


def repair(agent_path: str | os.PathLike, model: EnvModel, output: str | os.PathLike,
           certificate: str | os.PathLike | None = None, config: RepairConfig | None = None,
           report_dir: str | os.PathLike | None = None, notify: Notify | None = None,
           on_round: Callable[[RoundRecord], None] | None = None) -> RepairRun:
    """Repair the SB3 agent at ``agent_path`` with counterexamples and oracle labels; write it to ``output``.

    Args:
        agent_path: the source agent zip (only read).
        model: its environment model.
        output: the repaired agent's zip (see the module docstring for the files beside it).
        certificate: a certificate file (default: the environment's oracle-trained one, cached).
        config: the settings (``RepairConfig``).
        report_dir: the report folder (default ``report_dir_for(output)``).
        notify: receives one-line progress messages; on_round: receives each ``RoundRecord`` as it completes.
    Raises ``RepairError`` (and ``UnsupportedAlgorithmError``, ``AgentLoadError``) with a one-line message.
    """
    import torch

    from certify.agents.finetune import load_tunable
    from certify.certificates import certificate_sha256
    from certify.evaluation import resolve_certificates, task_indices
    from certify.files import sha256_file
    from certify.reports import provenance, write_json
    from planners.registry import get_planner

    t_start = time.perf_counter()
    config = config or RepairConfig()
    config.validate()
    family = model.family()
    agent_path, output = Path(agent_path), Path(output)
    report_dir = Path(report_dir) if report_dir is not None else report_dir_for(output)

    # --- inputs and outputs, refused before any work -----------------------------------------------------------
    if output.suffix.lower() != ".zip":
        raise RepairError(f"-o {output}: the repaired agent's file must end in .zip")
    if not agent_path.is_file():
        raise RepairError(f"--agent {agent_path}: no such file")
    if output.resolve() == agent_path.resolve():
        raise RepairError(f"-o {output}: the output would overwrite the source agent")
    tasks = task_indices(model, list(config.tasks) if config.tasks is not None else None,
                         default=family.test_indices)
    holdout = sorted(set(config.holdout))
    if not set(holdout) <= set(tasks):
        raise RepairError(f"--holdout {holdout}: held-out tasks must be among --tasks {tasks[0]}..{tasks[-1]}")
    repair_tasks = [i for i in tasks if i not in holdout and i not in family.train_indices]
    train_tasks = family.train_indices
    if not repair_tasks:
        raise RepairError(f"no test task of --tasks {tasks[0]}..{tasks[-1]} is left outside --holdout to take "
                          "counterexamples from")
    _writable(output.parent, "-o")
    _writable(report_dir, "--report-dir")
    source_sha = sha256_file(agent_path)
    tunable = load_tunable(agent_path, model)
    vec_path = tunable.loaded.files.get("vecnormalize")
    if vec_path is not None:  # the statistics go beside every zip written; never over someone else's
        for folder in (output.parent, report_dir):
            there = folder / "vecnormalize.pkl"
            if there.is_file() and there.resolve() != Path(vec_path).resolve() \
                    and sha256_file(there) != sha256_file(vec_path):
                raise RepairError(f"{there} exists and differs from the source's {vec_path}: write the repaired "
                                  "agent to another folder")
    (bundle,) = resolve_certificates(model, [certificate] if certificate else [], notify=notify)
    planner = get_planner(config.planner, model)
    groups = {"train": train_tasks, "test": [i for i in tasks if i not in holdout and i not in train_tasks],
              "holdout": holdout}
    label_tasks = sorted(set(train_tasks) | set(repair_tasks))
    torch.manual_seed(config.seed)
    rng = np.random.default_rng([config.seed, 14])

    record: dict[str, Any] = {
        "source": {"path": str(agent_path), "sha256": source_sha, "algorithm": tunable.algorithm,
                   "description": tunable.loaded.describe()},
        "env": model.name,
        "certificate": {"path": str(bundle.path), "sha256": certificate_sha256(bundle.path), "label": bundle.label},
        "settings": {**asdict(config), "tasks": tasks, "holdout": holdout, "repair_tasks": repair_tasks,
                     "train_tasks": train_tasks},
        "seeds": {"evaluation": config.seed, "validation": config.validation_seed,
                  "repair_rollouts": [config.repair_seed(r) for r in range(1, config.rounds + 1)],
                  "fine_tuning": [config.seed * 1000 + r for r in range(1, config.rounds + 1)],
                  "subsampling": [config.seed, 14], "planner": "planners.registry.episode_seed(seed, task, "
                                                               "1000 * round + k)"},
        "output": str(output),
        "report_dir": str(report_dir),
        "rounds": [],
        "completed_rounds": 0,
        "stopped_early": None,
    }
    rounds: list[RoundRecord] = []
    files: list[Path] = []

    def save_record(final: bool) -> None:
        record["rounds"] = [asdict(r) for r in rounds]
        record["completed_rounds"] = len(rounds) - 1
        record["finished"] = final
        record["seconds"] = time.perf_counter() - t_start
        write_json(report_dir / "repair.json", {**record, "provenance": provenance(
            seeds=record["seeds"], inputs={"agent": agent_path, "certificate": bundle.path})})

    # --- round 0: the source agent, evaluated ----------------------------------------------------------------
    t0 = time.perf_counter()
    scores = _evaluate(tunable.agent(), model, bundle, config, groups, report_dir / "round0", "source")
    rounds.append(RoundRecord(0, scores["train"], scores["test"], scores["holdout"], scores["validation"],
                              seconds=time.perf_counter() - t0))
    save_record(False)
    _report(notify, rounds[-1], on_round)

    labels = LabelSet.empty(model.state_dim, model.action_dim)
    reg_obs = reg_targets = None
    reg_count = 0
    # time-shifted copies only change what an agent that observes elapsed time sees
    shift = config.time_shift > 0 and bool(getattr(tunable.loaded.policy, "observes_time", False))
    horizon = {i: family.task(i).horizon for i in label_tasks}
    shift_rng = np.random.default_rng([config.seed, 14, 1])
    for r in range(1, config.rounds + 1):
        t0 = time.perf_counter()
        current = tunable.agent(name=f"round{r - 1}")

        # 1. roll out (repair starts, never the evaluation's) and 2. check
        ts, check = _rollout_check(current, model, bundle, label_tasks, config.repair_episodes,
                                   config.repair_seed(r), config.threshold, report_dir / f"round{r}" / "repair",
                                   current.name)
        if reg_obs is None and config.reg_weight > 0:  # the source's own certified states: keep its actions there
            states, steps, task_of = _anchors(ts, check.result, config.anchors)
            if config.anchor_tasks == "train":  # only the training tasks' states keep the source's actions
                on = np.isin(task_of, train_tasks)
                states, steps, task_of = states[on], steps[on], task_of[on]
            reg_targets = tunable.mean_output(tunable.observations(states, steps, task_of))
            if shift:  # the same states seen later, with the source's action there
                states, steps, task_of, reg_targets = _time_shifted(states, steps, task_of, reg_targets, horizon,
                                                                    config.time_shift, shift_rng)
            reg_obs = tunable.observations(states, steps, task_of)
            reg_count = int(steps.size)
        cand_traj, cand_t = _candidates(ts, check.result, model, label_tasks)
        if cand_traj.size == 0 and len(labels):  # clean on its repair rollouts: more cloning would only drift
            _say(notify, f"round {r}: no flagged or failed state in the repair rollouts; stopping after round {r - 1}")
            record["stopped_early"] = r - 1
            break
        if config.candidates == "all":  # labels from anywhere on the rollouts, not only where they went wrong
            cand_traj, cand_t = _candidates(ts, check.result, model, label_tasks, every=True)

        # 3. label: the oracle's corrective actions from a subsample of the candidates
        pick = _subsample(cand_traj.size, config.states_per_round, rng)
        new, skipped = _label(planner, model, ts, cand_traj[pick], cand_t[pick], config.label, config.seed, r)
        n_perturbed = 0
        if config.perturb:  # and from perturbed copies of states anywhere on the label tasks' rollouts
            every_traj, every_t = _candidates(ts, check.result, model, label_tasks, every=True)
            near = _subsample(every_traj.size, config.perturb, rng)
            p_traj, p_t, p_states = _perturbed(ts, model, every_traj[near], every_t[near], config.perturb_scale, rng)
            more, more_skipped = _label(planner, model, ts, p_traj, p_t, config.label, config.seed, r,
                                        starts=p_states, offset=500)
            new, skipped, n_perturbed = new.extend(more), skipped + more_skipped, int(p_traj.size)
        labels = labels.extend(new)
        files.append(labels.save(report_dir / "labels.npz"))
        _say(notify, f"round {r}: {cand_traj.size} candidate states, planned from {pick.size}, {skipped} skipped, "
                     f"{len(new)} labelled ({len(labels)} in all)")
        if len(labels) == 0:
            raise RepairError(f"round {r}: the {config.planner} planner could not label any of {pick.size} "
                              f"candidate states ({cand_traj.size} found): nothing to fine-tune on")

        # 4. fine-tune on everything labelled so far, regularized towards the source's actions
        fit_states, fit_steps, fit_tasks, fit_actions = labels.states, labels.steps, labels.task_index, labels.actions
        if shift:
            fit_states, fit_steps, fit_tasks, fit_actions = _time_shifted(fit_states, fit_steps, fit_tasks,
                                                                          fit_actions, horizon, config.time_shift,
                                                                          shift_rng)
        obs = tunable.observations(fit_states, fit_steps, fit_tasks)
        fit = tunable.fit(obs, tunable.to_policy_units(fit_actions), reg_obs, reg_targets,
                          steps=config.fit_steps, batch_size=config.batch_size, lr=config.lr,
                          reg_weight=config.reg_weight, seed=config.seed * 1000 + r)

        # 5. re-check on the evaluation starts; write the round's agent
        round_zip = tunable.save(report_dir / f"round{r}.zip")
        if vec_path is not None:
            _copy_statistics(Path(vec_path), report_dir)
        scores = _evaluate(tunable.agent(name=f"round{r}"), model, bundle, config, groups, report_dir / f"round{r}",
                           f"round{r}")
        rounds.append(RoundRecord(r, scores["train"], scores["test"], scores["holdout"], scores["validation"],
                                  candidates=int(cand_traj.size),
                                  planned=int(pick.size), perturbed=n_perturbed,
                                  labelled_from=int(pick.size + n_perturbed - skipped), skipped=int(skipped),
                                  labelled=len(new), labelled_total=len(labels), regularized=reg_count,
                                  fit=asdict(fit), seconds=time.perf_counter() - t0, zip=str(round_zip)))
        files.append(round_zip)
        save_record(False)  # before the callback: an interrupt there keeps the round's record
        _report(notify, rounds[-1], on_round)

    # --- the final agent, its record, the figure ---------------------------------------------------------------
    kept = max(rounds, key=_rank).round if config.keep == "best" \
        else rounds[-1].round
    final = _copy_file(agent_path if kept == 0 else report_dir / f"round{kept}.zip", output)
    record["kept_round"] = kept
    _say(notify, f"writing round {kept}'s agent ({'best on validation' if config.keep == 'best' else 'last'})")
    if vec_path is not None:
        _copy_statistics(Path(vec_path), output.parent)
    record["output_sha256"] = sha256_file(final)
    save_record(True)
    beside = write_json(output.with_suffix(".json"), {k: v for k, v in record.items()})
    figure = plot_rounds(rounds, report_dir / "repair", title=f"repair of {agent_path.name} on {model.name}")
    files = [final, beside, report_dir / "repair.json", *figure, *files]
    return RepairRun(rounds=rounds, kept=kept, output=final, report_dir=report_dir, record=record,
                     files=list(dict.fromkeys(files)), seconds=time.perf_counter() - t_start)


def _copy_file(source: Path, dest: Path) -> Path:
    """Copy ``source`` to ``dest`` atomically (nothing to do where they are the same file)."""
    from certify.files import atomic_path

    if dest.exists() and dest.resolve() == source.resolve():
        return dest
    with atomic_path(dest) as tmp:
        shutil.copyfile(source, tmp)
    return dest


def _copy_statistics(vec_path: Path, folder: Path) -> None:
    """Copy the source's vecnormalize.pkl into ``folder`` (unchanged statistics: the network's input is the same)."""
    _copy_file(vec_path, folder / "vecnormalize.pkl")


def _report(notify: Notify | None, rec: RoundRecord, on_round: Callable[[RoundRecord], None] | None) -> None:
    if on_round is not None:
        on_round(rec)
    _say(notify, f"round {rec.round}: test {rec.test.solved}/{rec.test.trajectories} solved, "
                 f"{rec.test.violation_pct:.2f} % violations; training {rec.train.solved}/{rec.train.trajectories}"
                 + (f"; held out {rec.holdout.solved}/{rec.holdout.trajectories}, {rec.holdout.violation_pct:.2f} %"
                    if rec.holdout is not None else ""))


def plot_rounds(rounds: Sequence[RoundRecord], stem: str | os.PathLike, title: str = "repair") -> list[Path]:
    """Two panels over rounds: share of trajectories solved and violation %, for train, test and held-out tasks."""
    from certify.plots import FORMATS, pyplot, save_figure

    plt = pyplot()
    fig, (ax_s, ax_v) = plt.subplots(1, 2, figsize=(9, 3.4))
    x = [r.round for r in rounds]
    for name, color in (("train", "tab:blue"), ("test", "tab:green"), ("holdout", "tab:orange")):
        got = [getattr(r, name) for r in rounds]
        if any(g is None for g in got):
            continue
        ax_s.plot(x, [100.0 * g.solved / max(g.trajectories, 1) for g in got], "o-", color=color, label=name)
        ax_v.plot(x, [g.violation_pct for g in got], "o-", color=color, label=name)
    ax_s.set(xlabel="round", ylabel="trajectories solved (%)", ylim=(-5, 105), xticks=x)
    ax_v.set(xlabel="round", ylabel="violation %", xticks=x)
    ax_v.set_ylim(bottom=0)
    ax_s.legend(loc="lower right", fontsize=8)
    fig.suptitle(title, fontsize=10)
    try:
        return save_figure(fig, stem, FORMATS)
    finally:
        plt.close(fig)
