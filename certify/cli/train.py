"""``certify train``: train a certificate (neural, or ``--model convex``) on trajectories solving the training tasks."""

from __future__ import annotations

import math
import time
from pathlib import Path

import typer
from rich.table import Table

from certify.cli.common import console, fail, feed_choice, output_file

STRUCTURE_OF_PARAM = {"structured": "levels", "paper": "offsets"}  # --model convex: --param -> structure


def _training_set(trajectories: Path, env: str | None, tasks: str | None):
    """``certify.evaluation.training_set``, a bad ``--tasks`` naming the option."""
    from certify.evaluation import TaskRangeError, training_set

    try:
        return training_set(trajectories, env, tasks)
    except TaskRangeError as e:
        fail(f"--tasks: {e}")


def train_convex(trajectories: Path, param: str, output: Path, tasks: str | None, env: str | None,
                 basis: str = "quadratic") -> None:
    """``--model convex``: convex certificate synthesis (cvxpy + Clarabel), or the named conflicts.

    ``--param structured`` synthesizes the ``levels`` structure (conditions 1 and 3 by
    construction, as the structured neural certificate), ``--param paper`` the
    ``offsets`` one; the feature basis is quadratic in the task-relative coordinates
    (``verifiers.convex``). The certificate is written as JSON, which ``certify check``
    and ``certify verify`` read like a neural certificate file. When no certificate
    of the class exists, nothing is written but ``OUTPUT.conflicts.json``, the
    conflicting transitions are listed, and the exit status is 1.
    """
    import numpy as np

    from certify.certificates.training import refuse_unsolved
    from certify.evaluation import trajectory_env
    from certify.files import ensure_writable
    from certify.reports import write_json
    from verifiers.convex import synthesize_for_family

    if param not in STRUCTURE_OF_PARAM:
        fail(f"--param: unknown parameterization {param!r}; choose one of: {', '.join(sorted(STRUCTURE_OF_PARAM))}")
    output_file(output)
    ensure_writable(Path(f"{output}.conflicts.json"), "-o")
    train, family = _training_set(trajectories, env, tasks)
    refuse_unsolved(train)  # as the neural models: a certificate is learned from solutions of the tasks
    name, params = trajectory_env(train, env)
    t0 = time.perf_counter()
    res = synthesize_for_family(train, family, basis=basis, env=name, structure=STRUCTURE_OF_PARAM[param],
                                family_params=params)
    elapsed = time.perf_counter() - t0
    if not res.feasible:
        path = write_json(Path(f"{output}.conflicts.json"), res.to_dict())
        table = Table(title=f"no convex certificate ({STRUCTURE_OF_PARAM[param]}, {basis}) orders these transitions")
        for col in ("kind", "trajectory", "task", "step", "slack"):
            table.add_column(col, justify="right")
        for c in res.conflicts[:50]:
            table.add_row(c.kind, str(c.trajectory), str(int(train.task_index[c.trajectory])), str(c.step),
                          f"{c.slack:.3g}")
        console.print(table)
        console.print(f"{len(res.conflicts)} conflicting constraints (best margin {res.margin:.3g}); wrote {path}")
        raise typer.Exit(1)
    res.certificate.save(output)
    console.print(f"certificate {res.certificate.kind}: margin {res.margin:.3g} over {len(train)} trajectories of "
                  f"tasks {','.join(map(str, np.unique(train.task_index)))} in {elapsed:.1f} s; wrote {output}")


def train_command(
    trajectories: Path = typer.Option(..., "--trajectories", help="trajectory set (.npz) that solves its tasks"),
    model: str = typer.Option("mlp", "--model", help="certificate network: mlp or lstm; or convex (LP synthesis)"),
    param: str | None = typer.Option(None, "--param", help="parameterization: structured, togo (time-to-go) or "
                                     "paper; default: the environment's (togo on Car-Parking, else structured)"),
    seed: int = typer.Option(0, "--seed", min=0, help="seeds the network initialization"),
    output: Path = typer.Option(..., "-o", "--output", help="write the certificate (.pt) here"),
    tasks: str | None = typer.Option(None, "--tasks", help="tasks to train on (default: the training tasks)"),
    env: str | None = typer.Option(None, "--env", help="environment, when the trajectory file does not name one"),
    max_steps: int = typer.Option(5000, "--max-steps", min=1, help="cap on training epochs"),
    min_steps: int = typer.Option(100, "--min-steps", min=0, help="epochs before the stopping test applies"),
    feed: str | None = typer.Option(None, "--feed", callback=feed_choice,
                                    help="--model lstm: feeding, single (each trajectory alone; the default) or "
                                         "concatenated"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress output (every command takes it; training "
                               "shows none)"),
    margin: str = typer.Option("deadline", "--margin", help="margin rule epsV_i = f / N_i: deadline (f = 0.05 "
                               "per step and V(s_t) < 1 - t / N_i: a certified trajectory provably reached the "
                               "goal; the default), sound (f = 1 per step: provably too) or lenient (f = 0.25, "
                               "no deadline: not sound)"),
    fraction: float | None = typer.Option(None, "--fraction", help="the margin fraction f itself (overrides "
                                          "--margin's f, keeps its deadline; f >= 1 is sound)"),
    inputs: str = typer.Option("family", "--inputs", help="state coordinates the certificate reads: family "
                               "(default: the env's progress coordinates; Fetch: the gripper position), all, or "
                               "indices such as 0,1,2"),
    members: int = typer.Option(1, "--members", min=1, help="MLP ensemble: V is the mean of this many members "
                                "trained with seeds derived from --seed (the default certificate has 3)"),
) -> None:
    """Train a certificate (Definition 3.2) and print epochs, final loss, training violations and time."""
    import numpy as np

    from certify.certificates import certificate_sha256, train_certificate
    from certify.certificates.models import PARAMETERIZATIONS
    from certify.certificates.networks import NETWORKS
    from certify.conditions import DEADLINE_PRESETS, MARGIN_PRESETS

    if feed is not None and model != "lstm":
        fail(f"--feed {feed}: the feeding applies to LSTM certificates (--model lstm), not --model {model}")
    if model == "convex":  # convex synthesis (verifiers.convex): its own small branch
        return train_convex(trajectories, param or "structured", output, tasks, env)
    if model not in NETWORKS:
        fail(f"--model: unknown model {model!r}; choose one of: {', '.join([*sorted(NETWORKS), 'convex'])}")
    if param is not None and param not in PARAMETERIZATIONS:
        fail(f"--param: unknown parameterization {param!r}; choose one of: {', '.join(sorted(PARAMETERIZATIONS))}")
    if members > 1 and model != "mlp":
        fail(f"--members {members}: ensembles are of MLP certificates (--model mlp), not --model {model}")
    if min_steps > max_steps:
        fail(f"--min-steps ({min_steps}) exceeds --max-steps ({max_steps})")
    if margin not in MARGIN_PRESETS:
        fail(f"--margin: unknown margin rule {margin!r}; choose one of: {', '.join(sorted(MARGIN_PRESETS))}")
    if fraction is not None and not (math.isfinite(fraction) and 0 < fraction <= 4):
        fail(f"--fraction: expected a margin fraction in (0, 4], got {fraction}")
    f = MARGIN_PRESETS[margin] if fraction is None else fraction
    read = _inputs(inputs)
    output_file(output)
    train, family = _training_set(trajectories, env, tasks)
    if param is None:
        from certify.envs.spec import lookup_spec

        spec = lookup_spec(env or train.meta.get("env") or "")
        param = spec.certificate if spec is not None else "structured"
    t0 = time.perf_counter()
    cert, log = train_certificate(train, family, model=model, param=param, seed=seed, max_steps=max_steps,
                                  min_steps=min_steps, feed=feed or "single", fraction=f,
                                  deadline=margin in DEADLINE_PRESETS, inputs=read)
    if members > 1:
        from certify.certificates.training import ensemble

        cert, logs = ensemble(cert, train, family, members, seed, max_steps=max_steps, min_steps=min_steps,
                              fraction=f, deadline=margin in DEADLINE_PRESETS, inputs=read)
        log.epochs += sum(m.epochs for m in logs)
        log.violations = int(cert.training["log"]["violations"])
        log.converged = log.converged and all(m.converged for m in logs)
    elapsed = time.perf_counter() - t0
    cert.save(output)
    rule = f"{cert.margins.name}, f = {f:g}" if cert.margins.name != f"f = {f:g}" else cert.margins.name
    table = Table(title=f"certificate {cert.kind}{f' x {members} members' if members > 1 else ''}, seed {seed}, "
                        f"margin {rule} "
                        f"({'sound' if cert.margins.sound else 'not sound'})")
    for col in ("traj.", "tasks", "transitions", "epochs", "final loss", "train viol.", "time s"):
        table.add_column(col, justify="right")
    table.add_row(str(len(train)), ",".join(map(str, np.unique(train.task_index))), str(log.transitions),
                  str(log.epochs), f"{log.final_loss:.3g}", str(log.violations), f"{elapsed:.1f}")
    console.print(table)
    if not log.converged:
        console.print(f"[yellow]stopped at the cap of {max_steps} epochs before reaching zero training violations[/]")
    console.print(f"wrote {output} (sha256 {certificate_sha256(output)[:16]})")


def _inputs(text: str) -> str | tuple[int, ...]:
    """--inputs: "family", "all" or comma-separated state coordinates (checked against the state when training)."""
    if text in ("family", "all"):
        return text
    try:
        out = tuple(int(k) for k in text.split(","))
    except ValueError:
        fail(f"--inputs: expected family, all or comma-separated state coordinates such as 0,1,2; got {text!r}")
    if not out or min(out) < 0:
        fail(f"--inputs: state coordinates are non-negative integers, got {text!r}")
    return out


def register(app: typer.Typer) -> None:
    app.command("train")(train_command)
