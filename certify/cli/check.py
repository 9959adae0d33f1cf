"""``certify check``: check trajectories, or an agent's rollouts, against a certificate; print the table.

The work is the library's: ``certify.evaluation.check_trajectories`` and ``check_agent``
(report.json, counterexamples, plots, trajectories.npz).
"""

from __future__ import annotations

import math
from pathlib import Path

import typer
from rich.table import Table

from certify.cli.common import callbacks, console, fail, tasks_option


def ended_label(ended: dict) -> str:
    """e.g. "3 goal, 1 unsafe": the non-zero ``ended`` counts."""
    return ", ".join(f"{n} {e}" for e, n in ended.items() if n) or "-"


def result_table(result, title: str) -> Table:
    """Per task: split, trajectories, solved, certified, ended, checks, violations by condition, violation %,
    passed, min margin."""
    table = Table(title=title)
    for col in ("task", "split", "traj.", "solved", "certified", "ended", "checks", "c1", "c2", "c3", "viol. %",
                "passed", "min margin"):
        table.add_column(col, justify="right")
    for t in result.tasks:
        table.add_row(str(t.index), t.split, str(t.trajectories), str(t.solved), str(t.certified),
                      ended_label(t.ended), str(t.transitions), str(t.violations[1]), str(t.violations[2]),
                      str(t.violations[3]), f"{t.violation_pct:.2f}", "yes" if t.passed else "[red]no[/]",
                      "-" if t.min_margin is None else f"{t.min_margin:.3g}")
    return table


def percentage(value: float | None) -> float | None:
    """``--fail-over``: a percentage, refused at parse time when NaN or negative."""
    if value is not None and (math.isnan(value) or value < 0):
        raise typer.BadParameter(f"expected a percentage >= 0, got {value}")
    return value


def check_command(
    trajectories: Path | None = typer.Option(None, "--trajectories", help="trajectory set (.npz) to check"),
    agent: str | None = typer.Option(None, "--agent", help="agent to roll out and check: SB3 .zip, "
                                     "module:function, path.py:function, oracle:casadi|ompl, scripted:NAME"),
    env: str = typer.Option("parking", "--env", help="environment of the agent"),
    certificate: Path | None = typer.Option(None, "--certificate",
                                            help="certificate file (.pt); with --agent, default: the env's "
                                                 "oracle-trained certificate (cached)"),
    output: Path = typer.Option(..., "-o", "--output", help="folder for report.json, counterexamples, plots"),
    tasks: str | None = typer.Option(None, "--tasks", help="with --agent: tasks to roll out (default: all)"),
    episodes: int = typer.Option(1, "--episodes", min=1, help="with --agent: episodes per task"),
    seed: int = typer.Option(0, "--seed", help="with --agent: seeds start states and stochastic agents"),
    trust_agent: bool = typer.Option(False, "--trust-agent", help="plain SB3 loading (runs the zip's pickles)"),
    stochastic: bool = typer.Option(False, "--stochastic", help="sample the agent's actions (default: deterministic)"),
    threshold: float = typer.Option(10.0, "--threshold", min=0.0, max=100.0, help="pass at most this violation %"),
    fmt: str = typer.Option("parquet", "--format", help="counterexample file format: parquet or npz"),
    feed: str | None = typer.Option(None, "--feed", help="LSTM feeding: single or concatenated"),
    fail_over: float | None = typer.Option(None, "--fail-over", callback=percentage,
                                           help="exit 1 if the test violation % exceeds this or a test task did "
                                                "not pass (a task passes when all its trajectories ended in the "
                                                "goal and its violations are within the threshold)"),
    plain: bool = typer.Option(False, "--plain", help="plain Definition 3.2: no reach-avoid (unsafe states are "
                               "neither lifted to the top level nor absorbing)"),
    absorbing: bool = typer.Option(False, "--absorbing", help="accepted alias of the default reach-avoid check "
                                   "(an episode ended by a constraint violation is absorbed there: a violation)"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress output"),
) -> None:
    """Check trajectories, or an agent's rollouts, against a certificate (Definition 3.2)."""
    from certify.evaluation import check_trajectories, load_certificate_file
    from certify.trajectories import TrajectorySet
    from verifiers.counterexamples import WRITERS

    if (trajectories is None) == (agent is None):
        fail("give exactly one of --trajectories FILE or --agent SPEC")
    if fmt not in WRITERS:
        fail(f"--format: unknown format {fmt!r}; choose one of: {', '.join(sorted(WRITERS))}")
    if plain and absorbing:
        fail("--plain and --absorbing contradict each other (--absorbing is the default reach-avoid check)")
    if agent is not None:
        art, title = _check_agent(agent, env, certificate, output, tasks, episodes, seed, trust_agent, stochastic,
                                  threshold, fmt, quiet, plain, feed)
    else:
        if certificate is None:
            fail("--trajectories needs --certificate")
        ts = TrajectorySet.load(trajectories)
        cert = load_certificate_file(certificate)
        art = check_trajectories(ts, cert, output, threshold=threshold, certificate_path=certificate, fmt=fmt,
                                 feed=feed, inputs={"trajectories": trajectories, "certificate": certificate},
                                 plain=plain)
        title = f"{trajectories.name} against {cert.kind} (threshold {threshold:g} %)"
    console.print(result_table(art.result, title))
    s = art.report["summary"]
    console.print(f"N_pi = {s['violations']} violations in {s['transitions']} checks ({s['violation_pct']:.2f} %), "
                  f"test {s['test']['violation_pct']:.2f} %; {s['passed']}/{s['tasks']} tasks passed; "
                  f"{s['solved']}/{s['trajectories']} trajectories solved; "
                  f"{100 * s['zero_violation_share']:.0f} % of trajectories without violation")
    console.print(f"{s['certified']}/{s['trajectories']} trajectories certified ({s['certified_unsolved']} of them "
                  f"unsolved); ended: {ended_label(s['ended'])}; verdict "
                  f"{'sound' if s['sound'] else '[yellow]not sound[/] (a certified trajectory need not have solved)'}")
    console.print(f"wrote {', '.join(str(f) for f in art.files)}")
    if fail_over is not None and s["test"]["transitions"] == 0:
        fail("--fail-over gates on the test tasks' violation %, but no test-task transition was checked")
    if fail_over is not None and s["test"]["violation_pct"] > fail_over:
        console.print(f"test violation % {s['test']['violation_pct']:.2f} exceeds --fail-over {fail_over:g}")
        raise typer.Exit(1)
    failed = [t.index for t in art.result.tasks if t.split == "test" and not t.passed]
    if fail_over is not None and failed:
        console.print(f"--fail-over: test tasks {', '.join(map(str, failed))} did not pass")
        raise typer.Exit(1)


def _check_agent(spec, env, certificate, output, tasks, episodes, seed, trust, stochastic, threshold, fmt, quiet,
                 plain=False, feed=None):
    """Roll the agent out and check it (one agent, one certificate: files directly under ``output``)."""
    from certify.envs import make_model
    from certify.evaluation import check_agent, load_agents, resolve_certificates

    model = make_model(env)
    indices = tasks_option(model, tasks)
    (loaded,) = load_agents([spec], model, trust, stochastic)
    cb = callbacks(quiet)
    (bundle,) = resolve_certificates(model, [certificate] if certificate else [], cb["notify"])
    run = check_agent(loaded, model, bundle, indices, episodes, seed, output, threshold=threshold, fmt=fmt,
                      plain=plain, feed=feed, **cb)
    art = run.checks[bundle.label]
    return art, f"{run.name} on {env} against {bundle.label} {art.result.certificate_kind} " \
                f"(threshold {threshold:g} %)"


def register(app: typer.Typer) -> None:
    app.command("check")(check_command)
