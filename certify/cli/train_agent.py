"""``certify train-agent``: train an agent variant (SB3 PPO, sb3-contrib ARS, SB3 SAC + HER) on training tasks."""

from __future__ import annotations

from pathlib import Path

import typer

from certify.cli.common import console, fail, output_file, show_progress


def train_agent_command(
    env: str = typer.Option("parking", "--env", help="environment name (parking, reacher, fetch)"),
    algo: str = typer.Option("ppo", "--algo", help="training algorithm: ppo, ars or sac"),
    variant: str = typer.Option(..., "--variant", help="agent design (certify.agents.training.VARIANTS), e.g. "
                                                       "parking: ppo clip-x|time|relative, ars linear|aggregate|goal; "
                                                       "reacher: ppo raw|relative|relative-margin, ars aggregate; "
                                                       "fetch: sac her, ars goal|linear"),
    seed: int = typer.Option(0, "--seed", min=0, help="seeds the learner and the environment's task and start draws"),
    timesteps: int | None = typer.Option(None, "--timesteps", min=1,
                                         help="environment steps to train for (default: the variant's budget)"),
    output: Path = typer.Option(..., "-o", "--output", help="write the SB3 zip here"),  # noqa: B008
    eval_episodes: int = typer.Option(10, "--eval-episodes", min=0,
                                      help="episodes per training task for the success printed at the end (0: skip)"),
    test: bool = typer.Option(False, "--test", help="also print the success on the test tasks"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar"),
) -> None:
    """Train an agent variant on the training tasks (seeded, one torch thread) and save its zip."""
    from certify.agents.training import get_variant, success_rate, train
    from certify.envs import make_model

    model = make_model(env)
    get_variant(model.name, algo, variant)  # bad names fail before any work
    if output.suffix != ".zip":
        fail(f"-o {output}: the agent file must end in .zip")
    output_file(output)
    run = train(model, variant, seed, timesteps, output, algo=algo, progress=show_progress() and not quiet)
    console.print(f"trained {run.algo} variant {run.variant} (seed {run.seed}, {run.timesteps} steps) on tasks "
                  f"{run.tasks[0]}-{run.tasks[-1]}; wrote {output}")
    if eval_episodes:
        family = model.family()
        for label, tasks in (("training", run.tasks), ("test", family.test_indices) if test else (None, None)):
            if label is None:
                continue
            rates = success_rate(output, model, list(tasks), eval_episodes, seed=seed + 1)
            per_task = ", ".join(f"{i}: {r:.0%}" for i, r in zip(tasks, rates, strict=True))
            console.print(f"{label}-task success ({eval_episodes} episodes each, deterministic, start seed "
                          f"{seed + 1}): {rates.mean():.0%} ({per_task})")


def register(app: typer.Typer) -> None:
    app.command("train-agent")(train_agent_command)
