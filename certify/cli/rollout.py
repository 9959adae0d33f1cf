"""``certify rollout``: roll a policy on tasks of a family and write a trajectory set."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
import typer
from rich.table import Table

from certify.cli.common import console, fail


def summary_table(ts, family, title: str) -> Table:
    """Per task: episodes, solved, violations (constraint), steps, horizon."""
    table = Table(title=title)
    for col in ("task", "split", "episodes", "solved", "steps (mean)", "horizon"):
        table.add_column(col, justify="right")
    for i in np.unique(ts.task_index):
        sel = ts.task_index == i
        table.add_row(str(i), family.split(int(i)), str(int(sel.sum())), f"{int(ts.solved[sel].sum())}",
                      f"{(ts.lengths[sel] - 1).mean():.1f}", str(family.task(int(i)).horizon))
    return table


def rollout_command(
    env: str = typer.Option("parking", "--env", help="environment name"),
    policy: str = typer.Option("path-follower", "--policy", help="scripted policy: path-follower or random"),
    tasks: str = typer.Option("0-19", "--tasks", help="task indices, e.g. 5-19 or 0,2,4"),
    episodes: int = typer.Option(1, "--episodes", min=1, help="episodes per task"),
    seed: int = typer.Option(0, "--seed", help="seeds start states and random policies"),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="write the trajectory set (.npz) here"),
) -> None:
    """Roll a policy on tasks of an environment's family (batched) and print per-task results."""
    from certify.envs import make_model
    from certify.policies import scripted_policy
    from certify.rollout import rollout
    from certify.tasks import parse_task_range

    model = make_model(env)
    family = model.family()
    try:
        indices = parse_task_range(tasks)
    except ValueError as e:
        fail(f"--tasks: {e}")
    pol = scripted_policy(policy, model, seed)
    ts = rollout(model, pol, indices, episodes=episodes, seed=seed, meta={"policy": policy})
    console.print(summary_table(ts, family, f"{env}: {policy}, seed {seed}"))
    console.print(f"solved {int(ts.solved.sum())}/{len(ts)} episodes, {int((ts.lengths - 1).sum())} transitions")
    if output is not None:
        ts.save(output)
        console.print(f"wrote {output}")


def register(app: typer.Typer) -> None:
    app.command("rollout")(rollout_command)
