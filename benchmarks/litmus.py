"""The litmus measurement behind the paper's RQ1 and RQ2, on Car-Parking, Reacher and Fetch Reach.

Per environment (``--env parking|reacher|fetch|all``, default all), certificates
are trained on oracle trajectories of the training tasks (both parameterizations x
both networks x ``--seeds`` seeds) and checked on a test set of the test tasks
made of

- ``oracle``: oracle trajectories (should pass: few violations);
- ``perturbed s``: the oracle's actions replayed open loop with Gaussian noise of
  standard deviation s added (clipped to the action box); where the noisy replay
  has neither reached the goal nor violated a constraint when the oracle's actions
  run out, it continues with the env's hold action until goal entry, a violation
  or the task's horizon, as an episode of an agent would: some solve, some fail;
- ``controls``: the actions of an oracle trajectory of the last training task
  replayed from the test starts, then the hold action until the horizon (a
  memorized training solution: fails);
- the env's scripted baseline (``certify.policies``), rolled out from the oracle's
  test starts: ``path-follower`` (Car-Parking: a closed-loop controller that solves
  every task), ``joint-swing`` (Reacher: straight in joint space, hits the stacks in
  the high tasks), ``greedy`` (Fetch: straight at the goal, solves every task);
- ``random``: uniform random actions (fails, mostly).

Replays run in the simulator (``gymnasium.make(env_id)``, through
``planners.arm.execute``): the analytic Car-Parking step, MuJoCo for Reacher and
Fetch, so a replay's states and its success are the simulator's.

How the parking recipe transfers:

- All three action boxes are [-1, 1]^m, so the noise levels are stds on the
  normalized actions, chosen per env (``RECIPES``) to give both solved and failed
  perturbed trajectories: 0.005-0.05 for Car-Parking; 0.02-0.2 for Reacher (an
  action of 1 is a 0.1 rad joint increment, a tip move of up to 7 cm, against a
  2 x 1.2 cm goal box); 0.05-0.5 for Fetch (an action of 1 is a 5 cm gripper
  displacement target, against a 2.5 cm goal box). ``--noise`` overrides them.
- Hold action: Car-Parking brakes (steering straight); the arms take the zero
  action (no joint increment; no gripper displacement), i.e. they stay where the
  replay left them.
- Fetch Reach has one fixed start state (eta_{i+1} = eta_i) and no constraints: its
  test episodes of one task start from the same state (CasADi's plans are then
  identical; the perturbations and the noise differ), no failure is ever a
  collision, so the "absorbing" and "no crash" columns equal the plain ones, and
  ``controls`` replays from the very same start as the training trajectory.
- Reacher collisions are the simulator's (MuJoCo contacts); "ended by a collision"
  and the absorbing check use the model's analytic ``violates`` at the last state,
  which the MuJoCo model matches up to contact tolerances.

Printed per env and certificate kind (mean and min..max over seeds): training
violation %, violation % per kind of test trajectory, the AUROC of a trajectory's
violation % as a detector of failed trajectories (all test trajectories), the same
for near misses (the perturbed trajectories cut at their oracle's length, failed =
not in the goal by then), the share of failed trajectories without any violation,
and the oracle violation % by test task index. Because Car-Parking and Reacher
have obstacles, a failure can be a collision that ends the episode while every
transition before it made certificate progress; Definition 3.2 does not see
constraints, so the AUROCs are also printed with the collision-ended failures
left out ("no crash"). Each kind is checked as its own trajectory set (condition 3
pairs tasks i, i+1 of the same episode within a kind).

The oracle is a flag (``--oracle``): a planner name (``casadi``, default, for every
env; ``ompl``; ``ompl-joint`` for Reacher; replay-verified, executed in MuJoCo for
Fetch) or ``scripted:NAME`` (the solving rollouts of a scripted policy, e.g.
``scripted:path-follower`` on Car-Parking).

    python -m benchmarks.litmus [--env all] [--oracle casadi] [--seeds 3] [--episodes 2] [--json out.json]
    python -m benchmarks.litmus --quick         # one seed, one test episode per task, two noise levels per env
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import certify
from certify.certificates import train_certificate
from certify.envs import env_names
from certify.envs.base import EnvModel
from certify.envs.spec import MissingExtraError, env_spec, load
from certify.policies import scripted_policy
from certify.simulator_rollout import rollout_any
from certify.tasks import TaskFamily
from certify.trajectories import Trajectory, TrajectorySet
from planners.arm import execute
from verifiers.empirical import check

# --- per-environment recipe ----------------------------------------------------------------------

HoldAction = Callable[[EnvModel, np.ndarray], np.ndarray]
"""(model, current state) -> the action a replay continues with once its own actions run out (``EnvSpec.hold``)."""


@dataclass(frozen=True)
class EnvRecipe:
    """How the parking recipe is instantiated on one environment (the rest comes from its ``EnvSpec``:
    label, hold action, required extras).

    Attributes:
        noise: default perturbation levels (std of Gaussian noise on the normalized actions in [-1, 1]).
        quick_noise: the levels of ``--quick``.
        scripted: the scripted baseline rolled out on the test tasks (one of the spec's ``scripted``).
    """

    noise: str
    quick_noise: str
    scripted: str


RECIPES: dict[str, EnvRecipe] = {
    "parking": EnvRecipe("0.005,0.01,0.02,0.05", "0.01,0.05", "path-follower"),
    "reacher": EnvRecipe("0.02,0.05,0.1,0.2", "0.05,0.2", "joint-swing"),
    "fetch": EnvRecipe("0.05,0.1,0.2,0.5", "0.1,0.5", "greedy"),
}


# --- oracle sources -----------------------------------------------------------------------------

OracleSource = Callable[[EnvModel, list[int], int, int], TrajectorySet]
"""(model, task indices, episodes, seed) -> solving trajectories."""


def planner_oracle(name: str) -> OracleSource:
    """Trajectories of a planner (``planners.get_planner``; replay-verified, in MuJoCo for Fetch)."""
    def make(model: EnvModel, tasks: list[int], episodes: int, seed: int) -> TrajectorySet:
        from planners import get_planner, plan_tasks

        ts, results = plan_tasks(get_planner(name, model), model, tasks, episodes, seed)
        unsolved = [r for r in results if not r.result.success]
        if unsolved:
            print(f"  oracle {name}: {len(unsolved)} of {len(results)} (task, episode) pairs unsolved, left out")
        return ts

    return make


def scripted_oracle(name: str) -> OracleSource:
    """The solving trajectories of a scripted policy (e.g. ``path-follower`` on Car-Parking)."""
    def make(model: EnvModel, tasks: list[int], episodes: int, seed: int) -> TrajectorySet:
        ts = scripted_rollout(model, name, tasks, episodes, seed)
        if not ts.solved.all():
            print(f"  oracle scripted:{name}: {int((~ts.solved).sum())} of {len(ts)} episodes unsolved, left out")
        return ts.select(ts.solved)

    return make


def oracle_source(spec: str) -> OracleSource:
    """``scripted:NAME`` (a scripted policy) or a planner name."""
    prefix, sep, name = spec.partition(":")
    return scripted_oracle(name) if sep and prefix == "scripted" else planner_oracle(spec)


def scripted_rollout(model: EnvModel, name: str, tasks: list[int], episodes: int, seed: int) -> TrajectorySet:
    """Roll a scripted policy out (through the simulator where the model needs one), seeded."""
    return rollout_any(model, scripted_policy(name, model, seed=seed), tasks, episodes=episodes, seed=seed,
                       meta={"policy": name})


# --- test trajectories ----------------------------------------------------------------------------

@dataclass(frozen=True)
class ContinuedActions:
    """A ``planners.arm`` tracker: the given actions open loop, then the env's hold action."""

    model: EnvModel
    hold: HoldAction

    def __call__(self, states: np.ndarray, actions: np.ndarray, k: int, current: np.ndarray) -> np.ndarray:
        return actions[k] if k < len(actions) else self.hold(self.model, current)


def replay_with_continuation(model: EnvModel, family: TaskFamily, start: np.ndarray, actions: np.ndarray, i: int,
                             hold: HoldAction | None = None, env: gym.Env | None = None) -> Trajectory:
    """Replay ``actions`` from ``start`` in the simulator until goal entry, a violation or the horizon.

    Once the actions run out the episode goes on with ``hold`` (default: the env spec's).
    ``env`` is a simulator instance to reuse (default: one made, and closed, for this replay).
    """
    hold = hold or load(env_spec(model.name).hold)
    own = env is None
    env = gym.make(model.env_id).unwrapped if own else env
    try:
        ex = execute(env, model, start, family.task(i), np.asarray(start, float)[None], np.asarray(actions, float),
                     ContinuedActions(model, hold))
    finally:
        if own:
            env.close()
    return ex.trajectory


def cut(t: Trajectory, n_transitions: int) -> Trajectory:
    """The trajectory cut after ``n_transitions`` steps (solved only if it is in the goal by then).

    Replays stop at goal entry, so a trajectory longer than ``n_transitions`` was not in the goal by then.
    """
    if t.n_transitions <= n_transitions:
        return t
    return Trajectory(t.states[:n_transitions + 1], t.actions[:n_transitions], t.task_index, False,
                      t.goal_mask[:n_transitions + 1])


@dataclass
class TestSet:
    """The test trajectories by kind, and the near misses (perturbed trajectories cut at the oracle's length)."""

    kinds: dict[str, TrajectorySet]
    near_miss: dict[str, TrajectorySet]


def build_test_set(model: EnvModel, recipe: EnvRecipe, family: TaskFamily, oracle_test: TrajectorySet,
                   oracle_train: TrajectorySet, noise: list[float], episodes: int, seed: int,
                   scripted_seed: int) -> TestSet:
    """Oracle, perturbed, replayed-control, scripted-baseline and random test trajectories (see the docstring)."""
    meta = oracle_test.meta
    kinds = {"oracle": oracle_test}
    near = {}
    rng = np.random.default_rng([seed, 7])
    env = gym.make(model.env_id).unwrapped
    try:
        def replay(start: np.ndarray, actions: np.ndarray, i: int) -> Trajectory:
            return replay_with_continuation(model, family, start, actions, i, load(env_spec(model.name).hold), env)

        for sigma in noise:
            full, short = [], []
            for t in oracle_test:
                p = replay(t.states[0], t.actions + sigma * rng.standard_normal(t.actions.shape), t.task_index)
                full.append(p)
                short.append(cut(p, t.n_transitions))
            kinds[f"perturbed {sigma:g}"] = TrajectorySet.from_trajectories(full, meta)
            near[f"perturbed {sigma:g}"] = TrajectorySet.from_trajectories(short, meta)
        last = oracle_train[int(np.flatnonzero(oracle_train.task_index == oracle_train.task_index.max())[0])]
        kinds["controls"] = TrajectorySet.from_trajectories(
            [replay(t.states[0], last.actions, t.task_index) for t in oracle_test], meta)
    finally:
        env.close()
    kinds[recipe.scripted] = scripted_rollout(model, recipe.scripted, family.test_indices, episodes, scripted_seed)
    kinds["random"] = rollout_any(model, scripted_policy("random", model, seed=seed), family.test_indices,
                                  episodes=episodes, seed=seed + 100)
    return TestSet(kinds, near)


# --- metrics -----------------------------------------------------------------------------------------

def auroc(scores: np.ndarray, positive: np.ndarray) -> float:
    """P(score of a positive > score of a negative), ties counting one half (NaN without both classes)."""
    scores, positive = np.asarray(scores, float), np.asarray(positive, bool)
    n_pos, n_neg = int(positive.sum()), int((~positive).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    order = np.argsort(scores, kind="mergesort")
    ranks = np.empty(scores.size)
    sorted_scores = scores[order]
    # average ranks over ties
    _, first, counts = np.unique(sorted_scores, return_index=True, return_counts=True)
    avg = first + (counts - 1) / 2.0 + 1.0
    ranks[order] = np.repeat(avg, counts)
    return float((ranks[positive].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def crashed(model, ts: TrajectorySet) -> np.ndarray:
    """Whether each trajectory ends in a state that violates the constraints (a collision ended it)."""
    last = ts.state_offsets[1:] - 1
    return model.violates(ts.states[last]) if len(ts) else np.zeros(0, bool)


def evaluate(cert, model, family, train: TrajectorySet, tests: TestSet) -> dict:
    """Violation % per kind, AUROCs (all failures; failures not ended by a collision), per-task oracle numbers."""
    out: dict = {"train_violation_pct": check(cert, train, family).violation_pct, "kinds": {}}
    scores, scores_abs, failed, crash = [], [], [], []
    for kind, ts in tests.kinds.items():
        r = check(cert, ts, family)
        scores_abs.append(check(cert, ts, family, unsafe=model.violates).trajectory_violation_pct)
        out["kinds"][kind] = {"violation_pct": r.violation_pct, "solved_pct": 100.0 * float(ts.solved.mean()),
                              "trajectories": len(ts)}
        scores.append(r.trajectory_violation_pct)
        failed.append(~ts.solved)
        crash.append(crashed(model, ts))
        if kind == "oracle":
            out["oracle_by_task"] = {t.index: t.violation_pct for t in r.tasks}
        zero = r.trajectory_violations == 0
        out["kinds"][kind]["failed_without_violation"] = int(np.sum(zero & ~ts.solved))
    s, f, c = np.concatenate(scores), np.concatenate(failed), np.concatenate(crash)
    sa = np.concatenate(scores_abs)
    out["auroc"] = auroc(s, f)
    out["auroc_absorbing"] = auroc(sa, f)
    out["absorbing_failed_without_violation_pct"] = 100.0 * float(np.mean(sa[f] == 0)) if f.any() else float("nan")
    out["auroc_no_crash"] = auroc(s[~c], f[~c])
    out["failed"], out["crashed"] = int(f.sum()), int(c.sum())
    out["failed_without_violation_pct"] = 100.0 * float(np.mean(s[f] == 0)) if f.any() else float("nan")
    nf_ = f & ~c
    out["no_crash_failed_without_violation_pct"] = 100.0 * float(np.mean(s[nf_] == 0)) if nf_.any() else float("nan")
    ns, nsa, nf, nc = [], [], [], []
    for ts in tests.near_miss.values():
        r = check(cert, ts, family)
        ns.append(r.trajectory_violation_pct)
        nsa.append(check(cert, ts, family, unsafe=model.violates).trajectory_violation_pct)
        nf.append(~ts.solved)
        nc.append(crashed(model, ts))
    if ns:
        s, f, c = np.concatenate(ns), np.concatenate(nf), np.concatenate(nc)
        out["near_miss_auroc"], out["near_miss_auroc_no_crash"] = auroc(s, f), auroc(s[~c], f[~c])
        out["near_miss_auroc_absorbing"] = auroc(np.concatenate(nsa), f)
        out["near_miss_failed"], out["near_miss_crashed"] = int(f.sum()), int(c.sum())
    return out


def fmt(values: list[float], pct: bool = False) -> str:
    v = np.asarray(values, float)
    if np.all(np.isnan(v)):
        return "n/a"
    m, lo, hi = np.nanmean(v), np.nanmin(v), np.nanmax(v)
    d = 1 if pct else 2
    return f"{m:.{d}f}" if f"{lo:.{d}f}" == f"{hi:.{d}f}" else f"{m:.{d}f} ({lo:.{d}f}-{hi:.{d}f})"


def write_value_plots(cert, family, train: TrajectorySet, tests: TestSet, folder: Path) -> None:
    """Certificate values along one episode per task: training oracle + test oracle, and the noisiest perturbation."""
    from certify.plots import plot_certificate_values

    folder.mkdir(parents=True, exist_ok=True)
    noisiest = [k for k in tests.kinds if k.startswith("perturbed")][-1:]
    for kind in ["oracle", *noisiest, "random"]:
        ts = TrajectorySet.concatenate([train, tests.kinds[kind]]) if kind == "oracle" else tests.kinds[kind]
        plot_certificate_values(check(cert, ts, family), folder / f"values_{kind.replace(' ', '_')}")


def table(header: list[str], rows: list[list[str]]) -> None:
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows, strict=True)]
    for row in [header] + rows:
        print("  ".join(str(x).rjust(w) for x, w in zip(row, widths, strict=True)))


def run_env(env: str, args: argparse.Namespace) -> dict | None:
    """Build the test set of ``env``, train and evaluate every certificate kind, print the tables."""
    recipe = RECIPES[env]
    spec = env_spec(env)
    try:
        spec.check_extras()
    except MissingExtraError as e:
        print(f"{spec.label}: skipped ({e})\n")
        return None
    noise = [float(x) for x in (args.noise or (recipe.quick_noise if args.quick else recipe.noise)).split(",")]
    model = certify.make_model(env)
    family = model.family()
    source = oracle_source(args.oracle)
    t0 = time.perf_counter()
    train = source(model, family.train_indices, args.train_episodes, args.seed)
    test_oracle = source(model, family.test_indices, args.episodes, args.seed + 1)
    tests = build_test_set(model, recipe, family, test_oracle, train, noise, args.episodes, args.seed + 2,
                           scripted_seed=args.seed + 1)
    built = time.perf_counter() - t0
    print(f"{spec.label} litmus (--env {env}); oracle {args.oracle}: {len(train)} training trajectories (tasks "
          f"{family.train_indices[0]}..{family.train_indices[-1]}), test set (tasks {family.test_indices[0]}.."
          f"{family.test_indices[-1]}) built in {built:.0f} s:")
    for kind, ts in tests.kinds.items():
        print(f"  {kind:<15} {len(ts):>4} trajectories, {100 * ts.solved.mean():5.1f} % solved")
    nm = np.concatenate([ts.solved for ts in tests.near_miss.values()])
    print(f"  near misses     {nm.size:>4} trajectories, {100 * nm.mean():5.1f} % solved by the oracle's length")

    results: dict[str, list[dict]] = {}
    losses: dict[str, list[list[float]]] = {}
    plots = args.plots / env if args.plots else None
    for kind in args.kinds.split(","):
        name, _, feed = kind.partition(":")
        param, net = name.split("-")
        for seed in range(args.seeds):
            t1 = time.perf_counter()
            cert, log = train_certificate(train, family, model=net, param=param, seed=seed, feed=feed or "single")
            res = evaluate(cert, model, family, train, tests)
            res.update(seed=seed, train_seconds=log.seconds, epochs=log.epochs, converged=log.converged,
                       train_violations=log.violations)
            results.setdefault(kind, []).append(res)
            losses.setdefault(kind, []).append(log.loss)
            if plots and seed == 0:
                write_value_plots(cert, family, train, tests, plots / kind.replace(":", "-"))
            print(f"  {kind} seed {seed}: {log.epochs} epochs, {log.seconds:.1f} s, training violations "
                  f"{log.violations}; evaluated in {time.perf_counter() - t1:.1f} s")
    print_tables(family, list(tests.kinds), results)
    if plots:
        from certify.plots import plot_training_loss

        for kind, runs in losses.items():
            plot_training_loss(runs, plots / kind.replace(":", "-") / "training_loss",
                               title=f"{spec.label}, {kind}: training loss over {len(runs)} seeds")
        print(f"\nwrote plots under {plots}")
    print()
    return {"noise": noise, "results": results}


def print_tables(family: TaskFamily, kinds: list[str], results: dict[str, list[dict]]) -> None:
    """Violation % by kind, the detection table and the oracle violation % per test task."""
    print("\nviolation % by kind of test trajectory (mean over seeds, min-max in brackets)")
    table(["certificate", "train"] + kinds,
          [[kind, fmt([r["train_violation_pct"] for r in runs], True)]
           + [fmt([r["kinds"][k]["violation_pct"] for r in runs], True) for k in kinds]
           for kind, runs in results.items()])
    r0 = next(iter(results.values()))[0]
    print(f"\ndetection of failed trajectories by violation % ({r0['failed']} failed, {r0['crashed']} of them ended "
          f"by a collision; near misses: {r0.get('near_miss_failed', 0)} failed, {r0.get('near_miss_crashed', 0)} "
          f"by a collision).\n'absorbing': checked with absorbing failures (an episode ended by a collision "
          f"counts one condition-2 violation); 'no crash': failures ended by a collision left out")
    keys = {"AUROC": "auroc", "absorbing": "auroc_absorbing", "no crash": "auroc_no_crash",
            "near-miss AUROC": "near_miss_auroc", "near-miss absorbing": "near_miss_auroc_absorbing",
            "near-miss no crash": "near_miss_auroc_no_crash", "failed w/o viol. %": "failed_without_violation_pct",
            "absorbing failed w/o viol. %": "absorbing_failed_without_violation_pct"}
    table(["certificate", *keys], [[kind] + [fmt([r.get(key, np.nan) for r in runs], pct=key.endswith("pct"))
                                             for key in keys.values()] for kind, runs in results.items()])

    print("\noracle violation % by test task index (mean over seeds)")
    idx = family.test_indices
    w = max(len("certificate"), *(len(k) for k in results)) + 2
    print("certificate".ljust(w) + "".join(f"{i:>6}" for i in idx))
    for kind, runs in results.items():
        print(kind.ljust(w) + "".join(f"{np.mean([r['oracle_by_task'].get(i, np.nan) for r in runs]):>6.1f}"
                                       for i in idx))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="all", choices=[*env_names(), "all"])
    ap.add_argument("--oracle", default="casadi",
                    help="source of oracle trajectories: a planner name or scripted:NAME (e.g. scripted:path-follower)")
    ap.add_argument("--seeds", type=int, default=3, help="certificate seeds per kind")
    ap.add_argument("--episodes", type=int, default=2, help="test episodes per test task")
    ap.add_argument("--train-episodes", type=int, default=3, help="oracle episodes per training task")
    ap.add_argument("--noise", default=None,
                    help="perturbation levels (action noise std), for every env (default: per env, see RECIPES)")
    ap.add_argument("--kinds", default="structured-mlp,structured-lstm,paper-mlp,paper-lstm",
                    help="certificates: PARAM-NET[:FEED], e.g. paper-lstm:concatenated (the paper's LSTM feeding)")
    ap.add_argument("--seed", type=int, default=0, help="seeds the starts and the noise")
    ap.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    ap.add_argument("--plots", type=Path, default=None,
                    help="write the paper's two panels per env and certificate kind here (values: seed 0; loss: all "
                         "seeds)")
    ap.add_argument("--quick", action="store_true", help="1 seed, 1 test episode, two noise levels per env")
    args = ap.parse_args()
    if args.quick:
        args.seeds, args.episodes, args.train_episodes = 1, 1, 2
    torch.set_num_threads(1)
    out = {}
    for env in (list(RECIPES) if args.env == "all" else [args.env]):
        res = run_env(env, args)
        if res is not None:
            out[env] = res
    if args.json:
        args.json.write_text(json.dumps({"oracle": args.oracle, "args": vars(args) | {"json": str(args.json)},
                                         "envs": out}, indent=1,
                                         default=lambda o: o.item() if hasattr(o, "item") else str(o)))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
