"""``certify rollout``: roll an agent (or a scripted policy) on tasks of a family and write a trajectory set."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer
from rich.table import Table

from certify.cli.common import console, fail, progress_bar, show_progress, tasks_option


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
    agent: str | None = typer.Option(
        None, "--agent", help="agent: an SB3 .zip, module:function, path.py:function, oracle:casadi|ompl, "
                              "scripted:NAME"),
    policy: str | None = typer.Option(None, "--policy", help="scripted policy: path-follower (default) or random"),
    trust_agent: bool = typer.Option(False, "--trust-agent",
                                     help="load the SB3 zip with plain SB3 loading (runs its pickled code)"),
    algo: str | None = typer.Option(None, "--algo", help="SB3 algorithm of the zip, if certify cannot tell"),
    stochastic: bool = typer.Option(False, "--stochastic", help="sample the agent's actions (default: deterministic)"),
    tasks: str = typer.Option("0-19", "--tasks", help="task indices, e.g. 5-19 or 0,2,4"),
    episodes: int = typer.Option(1, "--episodes", min=1, help="episodes per task"),
    seed: int = typer.Option(0, "--seed", help="seeds start states, random policies and stochastic agents"),
    output: Path | None = typer.Option(None, "-o", "--output", help="write the trajectory set (.npz) here"),  # noqa: B008
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar and no table"),
) -> None:
    """Roll an agent on tasks of an environment's family (batched) and print per-task results."""
    from certify.envs import make_model

    model = make_model(env)
    family = model.family()
    indices = tasks_option(model, tasks)
    if agent is not None and policy is not None:
        fail("give either --agent or --policy, not both")
    if agent is None and (trust_agent or stochastic or algo):
        fail("--trust-agent, --stochastic and --algo apply to --agent")
    if agent is not None:
        from certify.agents import load_agent

        loaded = load_agent(agent, model, trust=trust_agent, deterministic=not stochastic, algo=algo)
        total = len(indices) * episodes
        with progress_bar(f"rollout {loaded.name}", total, show_progress() and not quiet) as progress:
            ts = loaded.rollout(model, indices, episodes=episodes, seed=seed, progress=progress)
        mode = "stochastic" if stochastic else "deterministic"
        title = f"{env}: {loaded.name} ({loaded.describe().get('kind')}, {mode}), seed {seed}"
    else:
        from certify.simulator_rollout import rollout_any
        from certify.policies import scripted_policy

        name = policy or "path-follower"
        pol = scripted_policy(name, model, seed)
        # through the simulator where the model needs one (Fetch), as agents are rolled out
        ts = rollout_any(model, pol, indices, episodes=episodes, seed=seed, meta={"policy": name})
        title = f"{env}: {name}, seed {seed}"
    if not quiet:
        console.print(summary_table(ts, family, title))
    console.print(f"solved {int(ts.solved.sum())}/{len(ts)} episodes, {int((ts.lengths - 1).sum())} transitions")
    if output is not None:
        ts.save(output)
        console.print(f"wrote {output}")


def register(app: typer.Typer) -> None:
    app.command("rollout")(rollout_command)
