"""``certify train-agent``: train a demo agent (SB3 PPO) on the training tasks of an environment's family."""

from __future__ import annotations

from pathlib import Path

import typer

from certify.cli.common import console, fail, output_file, show_progress


def train_agent_command(
    env: str = typer.Option("parking", "--env", help="environment name"),
    algo: str = typer.Option("ppo", "--algo", help="training algorithm (ppo)"),
    variant: str = typer.Option(..., "--variant", help="agent design: clip-x (generalizes) or time (does not)"),
    seed: int = typer.Option(0, "--seed", min=0, help="seeds PPO and the environment's task and start draws"),
    timesteps: int = typer.Option(1_000_000, "--timesteps", min=1, help="environment steps to train for"),
    output: Path = typer.Option(..., "-o", "--output", help="write the SB3 zip here"),  # noqa: B008
    eval_episodes: int = typer.Option(10, "--eval-episodes", min=0,
                                      help="episodes per training task for the success printed at the end (0: skip)"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar"),
) -> None:
    """Train an agent variant with SB3 on the training tasks (seeded, one torch thread) and save its zip."""
    from certify.agents.training import get_variant, success_rate, train
    from certify.envs import make_model

    model = make_model(env)
    get_variant(variant)  # bad names fail before any work
    if output.suffix != ".zip":
        fail(f"-o {output}: the agent file must end in .zip")
    output_file(output)
    run = train(model, variant, seed, timesteps, output, algo=algo, progress=show_progress() and not quiet)
    console.print(f"trained {run.algo} variant {run.variant} (seed {run.seed}, {run.timesteps} steps) on tasks "
                  f"{run.tasks[0]}-{run.tasks[-1]}; wrote {output}")
    if eval_episodes:
        rates = success_rate(output, model, run.tasks, eval_episodes, seed=seed + 1)
        per_task = ", ".join(f"{i}: {r:.0%}" for i, r in zip(run.tasks, rates, strict=True))
        console.print(f"training-task success ({eval_episodes} episodes each, deterministic, start seed {seed + 1}): "
                      f"{rates.mean():.0%} ({per_task})")


def register(app: typer.Typer) -> None:
    app.command("train-agent")(train_agent_command)
