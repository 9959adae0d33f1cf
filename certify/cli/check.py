"""``certify check``: check trajectories, or an agent's rollouts, against a certificate; print the table.

The work is the library's: ``certify.evaluation.check_trajectories`` and ``check_agent``
(report.json, counterexamples, plots, trajectories.npz).
"""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from certify.cli.common import (
    ZOO_ALGO,
    ZOO_EXP_ID,
    ZOO_FOLDER,
    ZOO_LOAD_BEST,
    ZOO_LOAD_CHECKPOINT,
    ZOO_LOAD_LAST_CHECKPOINT,
    agent_env,
    callbacks,
    console,
    fail,
    feed_choice,
    given,
    in_range,
    output_folder,
    say_chosen,
    show_warnings,
    tasks_option,
    zoo_agent,
)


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


def check_command(
    ctx: typer.Context,
    trajectories: Path | None = typer.Option(None, "--trajectories", help="trajectory set (.npz) to check"),
    agent: str | None = typer.Option(None, "--agent", help="agent to roll out and check: SB3 .zip, "
                                     "module:function, path.py:function, oracle:casadi|ompl, scripted:NAME"),
    folder: Path | None = ZOO_FOLDER,
    algo: str | None = ZOO_ALGO,
    exp_id: int = ZOO_EXP_ID,
    load_best: bool = ZOO_LOAD_BEST,
    load_checkpoint: int | None = ZOO_LOAD_CHECKPOINT,
    load_last_checkpoint: bool = ZOO_LOAD_LAST_CHECKPOINT,
    env: str | None = typer.Option(None, "--env", help="environment of the agent (default: the one an agent zip "
                                   "is for, else parking)"),
    certificate: Path | None = typer.Option(None, "--certificate",
                                            help="certificate file (.pt); with --agent, default: the env's "
                                                 "oracle-trained certificate (cached)"),
    output: Path = typer.Option(..., "-o", "--output", help="folder for report.json, counterexamples, plots"),
    tasks: str | None = typer.Option(None, "--tasks", help="tasks to roll out (--agent) or to check of the set "
                                     "(--trajectories); default: all"),
    episodes: int = typer.Option(2, "--episodes", min=1, help="with --agent: episodes per task"),
    seed: int = typer.Option(0, "--seed", min=0, help="with --agent: seeds start states and stochastic agents"),
    trust_agent: bool = typer.Option(False, "--trust-agent", help="plain SB3 loading (runs the zip's pickles)"),
    stochastic: bool = typer.Option(False, "--stochastic", help="sample the agent's actions (default: deterministic)"),
    threshold: float = typer.Option(10.0, "--threshold", callback=in_range(0, 100),
                                    help="pass at most this violation %"),
    fmt: str = typer.Option("parquet", "--format", help="counterexample file format: parquet or npz"),
    feed: str | None = typer.Option(None, "--feed", callback=feed_choice,
                                    help="LSTM certificates: feeding, single or concatenated"),
    fail_over: float | None = typer.Option(None, "--fail-over", callback=in_range(0, 100),
                                           help="exit 1 if the test violation % exceeds this (0 to 100) or a test "
                                                "task did not pass (a task passes when all its trajectories ended "
                                                "in the goal and its violations are within the threshold)"),
    plain: bool = typer.Option(False, "--plain", help="plain Definition 3.2: no reach-avoid (unsafe states are "
                               "neither lifted to the top level nor absorbing)"),
    absorbing: bool = typer.Option(False, "--absorbing", help="accepted alias of the default reach-avoid check "
                                   "(an episode ended by a constraint violation is absorbed there: a violation)"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress output"),
) -> None:
    """Check trajectories, or an agent's rollouts, against a certificate (Definition 3.2, reach-avoid by default)."""
    from certify.evaluation import check_feed, check_trajectories, load_certificate_file
    from certify.trajectories import TrajectorySet
    from verifiers.counterexamples import WRITERS

    if agent is not None and folder is not None:
        fail("give the agent once: --agent SPEC or -f/--folder LOGS --algo ALGO")
    if (trajectories is None) == (agent is None and folder is None):
        fail("give exactly one of --trajectories FILE or --agent SPEC (or -f/--folder LOGS --algo ALGO)")
    if fmt not in WRITERS:
        fail(f"--format: unknown format {fmt!r}; choose one of: {', '.join(sorted(WRITERS))}")
    if plain and absorbing:
        fail("--plain and --absorbing contradict each other (--absorbing is the default reach-avoid check)")
    if agent is not None or folder is not None:
        spec = agent or zoo_agent(folder, algo, env, exp_id, load_best, load_checkpoint, load_last_checkpoint)
        art, title = _check_agent(spec, *agent_env(env, [spec]), certificate, output, tasks, episodes, seed,
                                  trust_agent, stochastic, threshold, fmt, quiet, plain, feed, fail_over, algo)
    else:
        ignored = given(ctx, "env", "episodes", "seed", "trust_agent", "stochastic", "algo", "exp_id", "load_best",
                        "load_checkpoint", "load_last_checkpoint")
        if ignored:
            fail(f"{', '.join(ignored)}: only with --agent (with --trajectories the set is checked as it is)")
        if certificate is None:
            fail("--trajectories needs --certificate")
        output_folder(output)
        ts = _selected(TrajectorySet.load(trajectories), trajectories, tasks)
        cert = load_certificate_file(certificate)
        check_feed(cert, feed)
        if fail_over is not None and not (ts.task_index >= cert.family.n_train).any():
            fail(f"--fail-over gates on the test tasks' violation %, but {trajectories} holds no test-task "
                 f"trajectory (tasks {cert.family.n_train} and up)")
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


def _selected(ts, path: Path, tasks: str | None):
    """The trajectories of ``--tasks`` in the set (all without it); an empty selection or set is refused."""
    import numpy as np

    if len(ts) == 0:
        fail(f"--trajectories {path}: the set holds no trajectory, there is nothing to check")
    if tasks is None:
        return ts
    indices = tasks_option(None, tasks)
    sel = np.isin(ts.task_index, indices)
    if not sel.any():
        have = ",".join(str(i) for i in np.unique(ts.task_index))
        fail(f"--tasks {tasks}: {path} holds no trajectory of these tasks (its tasks: {have})")
    return ts.select(sel)


def _check_agent(spec, env, env_note, certificate, output, tasks, episodes, seed, trust, stochastic, threshold, fmt,
                 quiet, plain=False, feed=None, fail_over=None, algo=None):
    """Roll the agent out and check it (one agent, one certificate: files directly under ``output``)."""
    from certify.envs import make_model
    from certify.evaluation import OracleCertificateConfig, check_agent, check_feed, load_agents, resolve_certificates

    model = make_model(env)
    indices = tasks_option(model, tasks)
    if fail_over is not None and max(indices) < model.family().n_train:
        fail(f"--fail-over gates on the test tasks' violation %, but --tasks names only training tasks "
             f"(test tasks are {model.family().n_train} and up)")
    if feed is not None and certificate is None:
        fail(f"--feed {feed}: the feeding applies to LSTM certificates; the default certificate is an "
             f"{OracleCertificateConfig().network.upper()}")
    output_folder(output)
    (loaded,) = load_agents([spec], model, trust, stochastic, algo=algo)
    say_chosen(env_note)
    show_warnings([loaded])
    cb = callbacks(quiet)
    (bundle,) = resolve_certificates(model, [certificate] if certificate else [], cb["notify"])
    check_feed(bundle.certificate, feed)
    run = check_agent(loaded, model, bundle, indices, episodes, seed, output, threshold=threshold, fmt=fmt,
                      plain=plain, feed=feed, **cb)
    art = run.checks[bundle.label]
    return art, f"{run.name} on {env} against {bundle.label} {art.result.certificate_kind} " \
                f"(threshold {threshold:g} %)"


def register(app: typer.Typer) -> None:
    app.command("check")(check_command)
