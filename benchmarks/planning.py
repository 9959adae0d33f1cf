"""Oracle planners on the three task families: success rate, planning time, trajectory length.

For each environment of ``--env`` (default all three) and each of its planners,
plans every task (default: all tasks of the family's default evaluation) from
``--episodes`` seeded start states (the starts agents are evaluated from) and
prints a table: solved pairs, success rate, median and max planning time (replay
verification included; for Fetch the MuJoCo execution of the kinematic plan) and
median / max trajectory length in steps. Timings are wall-clock on this machine,
one process, one planner after the other.

Planners per environment (``--planners`` overrides them for every env):

- Car-Parking: ``casadi``, ``ompl``;
- Reacher: ``casadi``, ``ompl-joint``. The generic kinodynamic ``ompl`` RRT is left
  out by default: on Reacher it needs most of its 30 s time limit per plan and runs
  out of it on some tasks (measured with ``--quick``: 3 of 4 tasks solved, 17-30 s
  each, against 0.2 s for ``ompl-joint``); ``--env reacher --planners ompl``
  measures it;
- Fetch Reach: ``casadi``, ``ompl`` (both plan on the kinematic model and keep what
  MuJoCo's replay solves; Fetch has a single start state, so episodes differ only in
  the planner's seed).

    python -m benchmarks.planning [--env parking|reacher|fetch|all] [--planners casadi,ompl] [--tasks 0-19]
                                  [--episodes 3] [--seed 0]
    python -m benchmarks.planning --quick      # per env: tasks 0, first test, middle test, last; one start each
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np

import certify
from certify.envs import env_names
from certify.envs.spec import MissingExtraError
from certify.tasks import TaskFamily, parse_task_range
from planners import get_planner, plan_tasks


@dataclass(frozen=True)
class EnvPlanners:
    """What this benchmark runs on one environment.

    The label and the extras come from the environment's ``EnvSpec``.

    Attributes:
        planners: default planner names.
        note: printed before the table (why a planner is left out), or "".
    """

    planners: tuple[str, ...]
    note: str = ""


ENVS: dict[str, EnvPlanners] = {
    "parking": EnvPlanners(("casadi", "ompl")),
    "reacher": EnvPlanners(("casadi", "ompl-joint"),
                           note="the kinodynamic `ompl` RRT is left out (tens of seconds per Reacher plan, some "
                                "unsolved within its 30 s; `--planners ompl` measures it); `ompl-joint` is "
                                "RRTConnect in joint space"),
    "fetch": EnvPlanners(("casadi", "ompl"),
                         note="plans on the kinematic model, executed in MuJoCo; one fixed start state"),
}


def quick_tasks(family: TaskFamily) -> list[int]:
    """Task 0, the first test task, the middle test task and the last task."""
    last = family.n_tasks - 1
    return sorted({0, family.n_train, (family.n_train + last) // 2, last})


def benchmark_env(env: str, planners: list[str] | None, tasks_spec: str | None, episodes: int, seed: int,
                  quick: bool) -> None:
    """Plan the tasks of ``env`` with each planner and print the table."""
    spec, env_spec = ENVS[env], certify.envs.env_spec(env)
    try:
        env_spec.check_extras()
    except MissingExtraError as e:
        print(f"{env_spec.label}: skipped ({e})\n")
        return
    model = certify.make_model(env)
    family = model.family()
    if quick:
        tasks = quick_tasks(family)
    elif tasks_spec:
        tasks = parse_task_range(tasks_spec)
    else:
        tasks = list(range(family.n_tasks))
    listed = ",".join(map(str, tasks)) if len(tasks) <= 6 else f"{tasks[0]}..{tasks[-1]} ({len(tasks)})"
    print(f"{env_spec.label} (--env {env}), tasks {listed}, {episodes} start(s) each, seed {seed}")
    names = planners or list(spec.planners)
    if spec.note and planners is None:
        print(f"  note: {spec.note}")
    header = f"{'planner':<12} {'solved':>8} {'rate':>6} {'t median':>9} {'t max':>8} {'steps med':>9} {'steps max':>9}"
    rows = []
    for name in names:
        ts, results = plan_tasks(get_planner(name, model), model, tasks, episodes, seed)
        times = np.array([r.result.time_s for r in results])
        steps = ts.lengths - 1
        for r in results:
            if not r.result.success:
                print(f"  {name}: task {r.task_index} episode {r.episode} unsolved: {r.result.reason}")
        n = len(results)
        med_steps = np.median(steps) if len(ts) else float("nan")
        max_steps = int(steps.max()) if len(ts) else 0
        rows.append(f"{name:<12} {len(ts):>4}/{n:<3} {len(ts) / n:>6.0%} {np.median(times):>8.2f}s "
                    f"{times.max():>7.2f}s {med_steps:>9.0f} {max_steps:>9d}")
    print(header)
    print("\n".join(rows) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="all", choices=[*env_names(), "all"])
    ap.add_argument("--planners", default=None, help="comma-separated planner names (default: per env)")
    ap.add_argument("--tasks", default=None, help="task range (default: all tasks of each family)")
    ap.add_argument("--episodes", type=int, default=3, help="start states per task")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="four tasks per env with one start each")
    args = ap.parse_args()
    planners = [p.strip() for p in args.planners.split(",")] if args.planners else None
    episodes = 1 if args.quick else args.episodes
    for env in (list(ENVS) if args.env == "all" else [args.env]):
        benchmark_env(env, planners, args.tasks, episodes, args.seed, args.quick)


if __name__ == "__main__":
    main()
