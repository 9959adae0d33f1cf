"""``certify train``: train a certificate on trajectories that solve the training tasks."""

from __future__ import annotations

import time
from pathlib import Path

import typer
from rich.table import Table

from certify.cli.common import console, fail


def family_of(ts, env: str | None = None):
    """The task family a trajectory set was made on (its meta's env and params), or ``env``'s default."""
    from certify.envs import make_model

    name = env or ts.meta.get("env")
    if not name:
        fail("the trajectory file names no environment (meta 'env'); pass --env")
    params = ts.meta.get("params") or {} if (env is None or env == ts.meta.get("env")) else {}
    model = make_model(name, **params)
    if ts.state_dim != model.state_dim:
        fail(f"the trajectories have states of dimension {ts.state_dim}, environment {name!r} has {model.state_dim}")
    return model.family()


def training_set(trajectories: Path, env: str | None, tasks: str | None):
    """(training trajectories, family): the file's trajectories of ``tasks`` (default: the training tasks)."""
    import numpy as np

    from certify.tasks import parse_task_range
    from certify.trajectories import TrajectorySet

    ts = TrajectorySet.load(trajectories)
    family = family_of(ts, env)
    try:
        indices = parse_task_range(tasks) if tasks else family.train_indices
    except ValueError as e:
        fail(f"--tasks: {e}")
    sel = np.isin(ts.task_index, indices)
    if not sel.any():
        fail(f"{trajectories}: no trajectory of tasks {indices[0]}..{indices[-1]}")
    return ts.select(sel), family


def train_command(
    trajectories: Path = typer.Option(..., "--trajectories", help="trajectory set (.npz) that solves its tasks"),
    model: str = typer.Option("mlp", "--model", help="certificate network: mlp or lstm; or convex (LP synthesis)"),
    param: str = typer.Option("structured", "--param", help="parameterization: structured (default) or paper"),
    seed: int = typer.Option(0, "--seed", help="seeds the network initialization"),
    output: Path = typer.Option(..., "-o", "--output", help="write the certificate (.pt) here"),
    tasks: str | None = typer.Option(None, "--tasks", help="tasks to train on (default: the training tasks)"),
    env: str | None = typer.Option(None, "--env", help="environment, when the trajectory file does not name one"),
    max_steps: int = typer.Option(5000, "--max-steps", min=1, help="cap on training epochs"),
    min_steps: int = typer.Option(100, "--min-steps", min=0, help="epochs before the stopping test applies"),
    feed: str = typer.Option("single", "--feed", help="LSTM feeding: single (each trajectory alone) or concatenated"),
) -> None:
    """Train a certificate (Definition 3.2) and print epochs, final loss, training violations and time."""
    import numpy as np

    from certify.certificates import certificate_sha256, train_certificate
    from certify.certificates.models import PARAMETERIZATIONS
    from certify.certificates.networks import NETWORKS

    if model == "convex":  # convex synthesis (verifiers.convex): its own small branch
        from certify.cli.convex_train import train_convex

        return train_convex(trajectories, param, output, tasks, env)
    if model not in NETWORKS:
        fail(f"--model: unknown network {model!r}; choose one of: {', '.join(sorted(NETWORKS))}")
    if param not in PARAMETERIZATIONS:
        fail(f"--param: unknown parameterization {param!r}; choose one of: {', '.join(sorted(PARAMETERIZATIONS))}")
    if min_steps > max_steps:
        fail(f"--min-steps ({min_steps}) exceeds --max-steps ({max_steps})")
    train, family = training_set(trajectories, env, tasks)
    t0 = time.perf_counter()
    cert, log = train_certificate(train, family, model=model, param=param, seed=seed, max_steps=max_steps,
                                  min_steps=min_steps, feed=feed)
    elapsed = time.perf_counter() - t0
    cert.save(output)
    table = Table(title=f"certificate {cert.kind}, seed {seed}")
    for col in ("traj.", "tasks", "transitions", "epochs", "final loss", "train viol.", "time s"):
        table.add_column(col, justify="right")
    table.add_row(str(len(train)), ",".join(map(str, np.unique(train.task_index))), str(log.transitions),
                  str(log.epochs), f"{log.final_loss:.3g}", str(log.violations), f"{elapsed:.1f}")
    console.print(table)
    if not log.converged:
        console.print(f"[yellow]stopped at the cap of {max_steps} epochs before reaching zero training violations[/]")
    console.print(f"wrote {output} (sha256 {certificate_sha256(output)[:16]})")


def register(app: typer.Typer) -> None:
    app.command("train")(train_command)
