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

Models whose simulator is not ``model.step`` (``needs_simulator``: Fetch, whose
MuJoCo gripper lags the kinematic step, so a prediction misses margins of the size of
eps_i) are searched in the simulator: one episode at a time, ``model.step`` ranks the
candidates (then a linear one-step model fitted to the real steps seen so far), the
best few are stepped in the simulator from a snapshot of its physics,
and the mode picks among their real successors; an episode dies when no real
successor is a safe, goal-free decrease by more than eps_i. Survivors are replayed
from a fresh reset and checked.
Certificates that are not functions of (s, i) (LSTM) are skipped.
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
    if getattr(cert.network, "sequential", False):
        return AdversaryResult(mode, 0, 0, 0, None)
    if model.needs_simulator:
        return _search_simulated(cert, model, task, tries, mode, seed, candidates)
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


class _SimulatorSnapshot:
    """Save and restore a MuJoCo-backed certify env (its physics, its recorded ``state`` and step count ``t``)."""

    def __init__(self, env):
        import mujoco

        self.env, self.mujoco = env, mujoco
        sim = getattr(env, "sim", env)
        self.m, self.d = sim.model, sim.data
        self.spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self.buf = np.empty(mujoco.mj_stateSize(self.m, self.spec))
        self.state, self.t = None, 0

    def save(self) -> None:
        self.mujoco.mj_getState(self.m, self.d, self.buf, self.spec)
        self.state, self.t = np.array(self.env.state, float), self.env.t

    def restore(self) -> None:
        self.mujoco.mj_setState(self.m, self.d, self.buf, self.spec)
        self.mujoco.mj_forward(self.m, self.d)
        self.env.state, self.env.t = self.state.copy(), self.t


class _LinearPredictor:
    """One-step predictions for the search in a simulator: ``model.step`` until enough real steps were seen, then a
    least-squares fit of the state change on (action, state, 1) over every real step of this search (a gripper
    that lags its mocap target moves partly along its previous velocity, which ``model.step`` leaves out)."""

    def __init__(self, model: EnvModel, warmup: int = 32):
        self.model, self.warmup = model, warmup
        self.x: list[np.ndarray] = []
        self.y: list[np.ndarray] = []
        self.w: np.ndarray | None = None

    @staticmethod
    def features(state: np.ndarray, actions: np.ndarray) -> np.ndarray:
        n = len(actions)
        return np.hstack([actions, np.repeat(state[None], n, axis=0), np.ones((n, 1))])

    def observe(self, state: np.ndarray, actions: np.ndarray, successors: np.ndarray) -> None:
        self.x.append(self.features(state, actions))
        self.y.append(successors - state)
        if sum(len(x) for x in self.x) >= self.warmup:
            x, y = np.concatenate(self.x), np.concatenate(self.y)
            self.w = np.linalg.lstsq(x, y, rcond=None)[0]

    def predict(self, state: np.ndarray, actions: np.ndarray) -> np.ndarray:
        if self.w is None:
            return self.model.step(np.repeat(state[None], len(actions), axis=0), actions)
        return state + self.features(state, actions) @ self.w


def _search_simulated(cert, model: EnvModel, task: int, tries: int, mode: str, seed: int, candidates: int,
                      lookahead: int = 4) -> AdversaryResult:
    """``search`` in the simulator (module docstring): ``model.step`` ranks the candidates, the best
    ``lookahead`` of them are tried in the simulator from a snapshot, and the mode picks among the real successors."""
    import gymnasium as gym

    from planners.arm import execute

    rng = np.random.default_rng(seed)
    family = model.family()
    t_def = family.task(task)
    horizon, eps = int(t_def.horizon), cert.eps(task)
    bottom = float(level(task + 1))
    starts = start_states(family, [task], tries, seed)
    low, high = np.asarray(model.action_low, float), np.asarray(model.action_high, float)
    env = gym.make(model.env_id).unwrapped
    snap = _SimulatorSnapshot(env)
    predictor = _LinearPredictor(model)
    kept_starts, kept_actions = [], []

    def score(margin: np.ndarray, ok: np.ndarray, c_next: np.ndarray, target: float) -> np.ndarray:
        return np.where(ok, margin if mode == "slow" else np.abs(c_next - target), np.inf)

    try:
        for start in starts:
            env.reset(seed=0, options={"task_index": task, "state": start})
            state = np.array(env.state, float)
            c0 = c = float(cert.values_at(state[None], task)[0])
            taken, alive = [], True
            for t in range(horizon):
                target = c0 - (t + 1) * (c0 - bottom) / horizon
                cand = model.clip_action(rng.uniform(low, high, size=(candidates, model.action_dim)))
                nxt = predictor.predict(state, cand)
                c_pred = cert.values_at(nxt, task)
                ranked = np.argsort(score(c - c_pred, np.ones(candidates, bool), c_pred, target), kind="stable")
                ranked = ranked[(c - c_pred[ranked]) > 0][:lookahead]  # predicted decreases first
                if ranked.size == 0:
                    ranked = np.argsort(c_pred)[:lookahead]
                snap.save()
                real = []
                for k in ranked:
                    snap.restore()
                    env.step(cand[k])
                    real.append(np.array(env.state, float))
                real = np.asarray(real)
                predictor.observe(state, cand[ranked], real)
                c_real = cert.values_at(real, task)
                margin = c - c_real - eps
                ok = (margin > 0) & ~np.asarray(model.violates(real)) & ~np.asarray(t_def.goal.contains(real))
                if not ok.any():
                    alive = False
                    break
                j = int(np.argmin(score(margin, ok, c_real, target)))
                snap.restore()
                env.step(cand[ranked[j]])
                state, c = np.array(env.state, float), float(c_real[j])
                taken.append(cand[ranked[j]])
            if alive:
                kept_starts.append(start)
                kept_actions.append(np.asarray(taken))
        survived = len(kept_starts)
        if not survived:
            return AdversaryResult(mode, tries, 0, 0, None)
        replays = [execute(env, model, s, t_def, s[None], a, lambda _s, acts, k, _c: acts[min(k, len(acts) - 1)])
                   .trajectory for s, a in zip(kept_starts, kept_actions, strict=True)]
    finally:
        env.close()
    from verifiers.empirical import check

    ts = TrajectorySet.from_trajectories(replays, {"producer": "benchmarks.adversary", **model.describe()})
    result = check(cert, ts, cert.family)
    fails = ~ts.solved & (result.trajectory_violations == 0) & (result.ended == "horizon")
    return AdversaryResult(mode, tries, survived, int(fails.sum()), ts.select(fails) if fails.any() else None)


def _recheck(cert, model, task, starts, actions, mode, tries, survived) -> AdversaryResult:
    """Replay the survivors in the simulator and keep those that failed with zero violations."""
    from verifiers.empirical import check

    # survivors never end early (safe, outside the goal), so they run in lockstep with their action rows
    ts = rollout(model, ReplayPolicy(actions), [task], episodes=len(starts), starts=starts)
    result = check(cert, ts, cert.family)
    fails = ~ts.solved & (result.trajectory_violations == 0)
    return AdversaryResult(mode, tries, survived, int(fails.sum()), ts.select(fails) if fails.any() else None)
