"""An adversary for the verdict: failing full-horizon episodes that a certificate does not flag.

A verdict is sound when no trajectory that fails its task shows zero violations.
This search tries to build such a trajectory with the certificate and the real
dynamics (``model.step``, the function the simulator steps with): from a task's
start state, at every step it samples candidate actions, keeps those whose
successor is safe, outside the goal and makes the certificate fall by more than
eps_i (a margin > 0: no violation), and picks one by its mode:

- ``slow``: the candidate with the smallest positive margin (creep: as little
  certificate progress as the rule allows);
- ``paced``: the candidate whose certificate value is closest to a schedule that
  spreads the task's level range evenly over the horizon.

An episode that keeps this up for the task's whole horizon N_i has failed (it
never entered the goal) with zero violations: a *find*. Each find is re-checked by
replaying its actions through ``certify.rollout.rollout`` (the batched simulator)
and the empirical checker, and counted only if the replay agrees (the
alpha-beta-CROWN rule: a counterexample is kept only after it is re-checked).
With the sound margin rule (epsV_i >= 1/N_i) no find can exist; with the lenient
rule (1/4 of it) the prototype found 28-30 of 30.

Models whose simulator is not ``model.step`` (``needs_simulator``, Fetch) and
certificates that are not functions of (s, i) (LSTM) are skipped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from certify.conditions import level
from certify.envs.base import EnvModel
from certify.rollout import rollout
from certify.tasks import start_states
from certify.trajectories import TrajectorySet

MODES = ("slow", "paced")


@dataclass(frozen=True)
class AdversaryResult:
    """What the search found on one certificate.

    Attributes:
        mode: "slow" or "paced".
        tries: episodes searched.
        survived: episodes that kept zero violations outside the goal for the whole horizon.
        finds: survivors whose replay in the simulator also failed with zero violations (re-checked).
        trajectories: the re-checked finds.
    """

    mode: str
    tries: int
    survived: int
    finds: int
    trajectories: TrajectorySet | None


class ReplayPolicy:
    """Replays fixed action sequences (one per episode, in rollout order), then holds the last action."""

    def __init__(self, actions: np.ndarray):
        self.actions = actions  # (episodes, horizon, action_dim)
        self.t = 0

    def reset(self) -> None:
        self.t = 0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        a = self.actions[:, min(self.t, self.actions.shape[1] - 1)]
        self.t += 1
        return a


def search(cert, model: EnvModel, task: int, tries: int, mode: str, seed: int = 0,
           candidates: int = 64) -> AdversaryResult:
    """Search ``tries`` episodes of ``task`` for failing full-horizon runs with zero violations."""
    if mode not in MODES:
        raise ValueError(f"unknown adversary mode {mode!r}; choose one of: {', '.join(MODES)}")
    if model.needs_simulator or getattr(cert.network, "sequential", False):
        return AdversaryResult(mode, 0, 0, 0, None)
    rng = np.random.default_rng(seed)
    family = model.family()
    t_def = family.task(task)
    horizon = int(t_def.horizon)
    eps = cert.eps(task)
    states = start_states(family, [task], tries, seed)
    c0 = cert.values_at(states, task)
    top, bottom = float(level(task)), float(level(task + 1))
    alive = np.ones(tries, dtype=bool)
    actions = np.zeros((tries, horizon, model.action_dim))
    low, high = np.asarray(model.action_low, float), np.asarray(model.action_high, float)
    for t in range(horizon):
        cand = rng.uniform(low, high, size=(tries, candidates, model.action_dim))
        nxt = model.step(np.repeat(states, candidates, axis=0), cand.reshape(-1, model.action_dim))
        c_now = np.repeat(cert.values_at(states, task), candidates)
        c_next = cert.values_at(nxt, task)
        margin = (c_now - c_next - eps).reshape(tries, candidates)
        ok = (margin > 0) & ~np.asarray(model.violates(nxt)).reshape(tries, candidates) \
            & ~np.asarray(t_def.goal.contains(nxt)).reshape(tries, candidates)
        if mode == "slow":
            score = np.where(ok, margin, np.inf)
        else:  # paced: C follows a straight line from its start value to the bottom of the task's range
            target = c0 - (t + 1) * (c0 - bottom) / horizon
            score = np.where(ok, np.abs(c_next.reshape(tries, candidates) - target[:, None]), np.inf)
        pick = np.argmin(score, axis=1)
        alive &= ok[np.arange(tries), pick]
        actions[:, t] = cand[np.arange(tries), pick]
        states = nxt.reshape(tries, candidates, -1)[np.arange(tries), pick]
        if not alive.any():
            break
    survived = int(alive.sum())
    if not survived:
        return AdversaryResult(mode, tries, 0, 0, None)
    assert top > bottom  # levels are strictly decreasing
    starts = start_states(family, [task], tries, seed)[alive]
    return _recheck(cert, model, task, starts, actions[alive], mode, tries, survived)


def _recheck(cert, model, task, starts, actions, mode, tries, survived) -> AdversaryResult:
    """Replay the survivors in the simulator and keep those that failed with zero violations."""
    from verifiers.empirical import check

    # survivors never end early (safe, outside the goal), so they run in lockstep with their action rows
    ts = rollout(model, ReplayPolicy(actions), [task], episodes=len(starts), starts=starts)
    result = check(cert, ts, cert.family)
    fails = ~ts.solved & (result.trajectory_violations == 0)
    return AdversaryResult(mode, tries, survived, int(fails.sum()), ts.select(fails) if fails.any() else None)
