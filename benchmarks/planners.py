"""Oracle planners on the Car-Parking family: success rate, planning time, trajectory length.

For each planner, plans every task of ``--tasks`` (default 0-19) from ``--episodes``
seeded start states (the starts agents are evaluated from) and prints a table:
solved pairs, success rate, median and max planning time (replay verification
included) and median / max trajectory length in steps. Timings are wall-clock on
this machine, one process, one planner after the other.

    python benchmarks/planners.py [--planners casadi,ompl] [--tasks 0-19] [--episodes 3] [--seed 0]
    python benchmarks/planners.py --quick      # tasks 0,5,10,19, one start each
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# run as a script, this file's folder comes first on sys.path and its name would shadow the package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

import certify  # noqa: E402
from certify.tasks import parse_task_range  # noqa: E402
from planners import get_planner, plan_tasks  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planners", default="casadi,ompl", help="comma-separated planner names")
    ap.add_argument("--tasks", default="0-19")
    ap.add_argument("--episodes", type=int, default=3, help="start states per task")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="tasks 0,5,10,19 with one start each")
    args = ap.parse_args()
    tasks = parse_task_range("0,5,10,19" if args.quick else args.tasks)
    episodes = 1 if args.quick else args.episodes
    model = certify.make_model("parking")
    listed = ",".join(map(str, tasks)) if len(tasks) <= 6 else f"{tasks[0]}..{tasks[-1]} ({len(tasks)})"
    print(f"Car-Parking, tasks {listed}, {episodes} start(s) each, seed {args.seed}")
    header = f"{'planner':<12} {'solved':>8} {'rate':>6} {'t median':>9} {'t max':>8} {'steps med':>9} {'steps max':>9}"
    rows = []
    for name in args.planners.split(","):
        planner = get_planner(name.strip(), model)
        ts, results = plan_tasks(planner, model, tasks, episodes, args.seed)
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
    print("\n".join(rows))


if __name__ == "__main__":
    main()
