"""``certify plan``: oracle trajectories by a planner over the known dynamics, replay-verified.

Exit status: 0 when every (task, episode) pair was solved, 1 when some were not
(they are reported and left out of the file), 2 for bad input.
"""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from certify.cli.common import console, fail, progress_bar, tasks_option


def parse_settings(items: list[str]) -> dict:
    """``["time_limit=10", "warm_start=straight"]`` -> {"time_limit": 10, "warm_start": "straight"}."""
    out: dict = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not key:
            fail(f"--set: expected KEY=VALUE, got {item!r}")
        out[key] = _value(raw.strip())
    return out


def _value(raw: str):
    if raw.lower() in ("none", "null"):
        return None
    if raw.lower() in ("true", "false"):
        return raw.lower() == "true"
    for conv in (int, float):
        try:
            return conv(raw)
        except ValueError:
            pass
    return raw


def results_table(results, family, title: str) -> Table:
    """One row per (task, episode): solved, steps, horizon, planning time, reason."""
    table = Table(title=title)
    for col, just in (("task", "right"), ("split", "left"), ("episode", "right"), ("solved", "left"),
                      ("steps", "right"), ("horizon", "right"), ("time (s)", "right"), ("reason", "left")):
        table.add_column(col, justify=just)
    for r in results:
        res = r.result
        table.add_row(str(r.task_index), family.split(r.task_index), str(r.episode), "yes" if res.success else "NO",
                      str(res.steps) if res.success else "-", str(family.task(r.task_index).horizon),
                      f"{res.time_s:.2f}", res.reason)
    return table


def plan_command(
    env: str = typer.Option("parking", "--env", help="environment name"),
    planner: str = typer.Option("casadi", "--planner", help="planner: casadi, ompl or ompl+casadi"),
    tasks: str = typer.Option("0-4", "--tasks", help="task indices, e.g. 0-19 or 0,2,4"),
    episodes: int = typer.Option(1, "--episodes", help="start states per task"),
    seed: int = typer.Option(0, "--seed", help="seeds the start states and the planner"),
    settings: list[str] = typer.Option([], "--set", help="planner setting KEY=VALUE (repeatable)"),  # noqa: B008
    output: Path | None = typer.Option(None, "-o", "--output", help="write the solved trajectories (.npz) here"),  # noqa: B008
) -> None:
    """Plan oracle trajectories for tasks of an environment's family; print per task: solved, steps, time."""
    from certify.envs import make_model
    from certify.evaluation import counting
    from planners.registry import get_planner, plan_tasks

    if episodes < 1:
        fail(f"--episodes must be at least 1, got {episodes}")
    indices = tasks_option(None, tasks)
    model = make_model(env)
    family = model.family()
    options = parse_settings(settings)
    try:
        oracle = get_planner(planner, model, **options)
    except (TypeError, ValueError) as e:
        fail(f"--set: {e}")

    total = len(indices) * episodes
    with progress_bar(f"planning ({planner})", total) as update:
        ts, results = plan_tasks(oracle, model, indices, episodes, seed, family, progress=counting(update))
    console.print(results_table(results, family, f"{env}: {planner}, seed {seed}"))
    unsolved = [r for r in results if not r.result.success]
    console.print(f"solved {total - len(unsolved)}/{total} (task, episode) pairs, "
                  f"{int((ts.lengths - 1).sum())} transitions")
    if output is not None:
        ts.save(output)
        console.print(f"wrote {output}")
    if unsolved:
        listed = ", ".join(f"task {r.task_index} episode {r.episode}" for r in unsolved)
        console.print(f"unsolved (left out): {listed}")
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.command("plan")(plan_command)
