"""``certify check``: check trajectories against a certificate; report, counterexamples and plots.

``run_check`` is the command's core (a trajectory set and a certificate in,
artefacts out), so that other commands (checking an agent's rollouts) reuse it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import typer
from rich.table import Table

from certify.cli.common import console, fail, provenance, write_json


@dataclass
class CheckArtefacts:
    """What ``run_check`` produced."""

    result: object
    report: dict
    files: list[Path]


def result_table(result, title: str) -> Table:
    """Per task: split, trajectories, solved, checks, violations by condition, violation %, passed, min margin."""
    table = Table(title=title)
    for col in ("task", "split", "traj.", "solved", "checks", "c1", "c2", "c3", "viol. %", "passed", "min margin"):
        table.add_column(col, justify="right")
    for t in result.tasks:
        table.add_row(str(t.index), t.split, str(t.trajectories), str(t.solved), str(t.transitions),
                      str(t.violations[1]), str(t.violations[2]), str(t.violations[3]), f"{t.violation_pct:.2f}",
                      "yes" if t.passed else "[red]no[/]", "-" if t.min_margin is None else f"{t.min_margin:.3g}")
    return table


def run_check(ts, cert, out_dir: Path, threshold: float = 10.0, agent: str | None = None,
              certificate_path: Path | None = None, fmt: str = "parquet", feed: str | None = None,
              inputs: dict | None = None, seeds: dict | None = None, plots: bool = True,
              unsafe=None, extra: dict | None = None) -> CheckArtefacts:
    """Check ``ts`` against ``cert`` and write ``report.json``, the counterexamples and the plots under ``out_dir``.

    ``unsafe`` (a constraint-violation predicate on states, e.g. ``model.violates``) turns on the
    absorbing-failure check of ``verifiers.empirical`` (an episode ended by a collision is one
    condition-2 violation more); the report says whether it was on (``absorbing_failures``).
    """
    from certify.certificates import certificate_sha256
    from certify.plots import plot_certificate_values, plot_training_loss
    from verifiers.counterexamples import WRITERS, counterexamples
    from verifiers.empirical import check

    if fmt not in WRITERS:
        fail(f"--format: unknown format {fmt!r}; choose one of: {', '.join(sorted(WRITERS))}")
    if cert.env and ts.meta.get("env") and ts.meta["env"] != cert.env:
        fail(f"the trajectories are of environment {ts.meta['env']!r}, the certificate of {cert.env!r}")
    differ = _differing_params(ts.meta.get("params"), getattr(cert, "family_params", None))
    if differ:
        fail(f"the trajectories' task family differs from the certificate's ({'; '.join(differ)}): the certificate's "
             "tasks (goals, starts, horizons, eps) are not those the trajectories were made on")
    result = check(cert, ts, cert.family, threshold=threshold, feed=feed, unsafe=unsafe)
    sha = certificate_sha256(certificate_path) if certificate_path else None
    agent = agent if agent is not None else str(ts.meta.get("agent", ts.meta.get("policy", "")))
    env_id = ts.meta.get("env_id") or ts.meta.get("env")
    tasks_present = [t.index for t in result.tasks]
    cpath = str(certificate_path) if certificate_path else None
    report = result.to_report(agent=agent, env=env_id, certificate_path=cpath,
                              certificate_sha256=sha, eps=cert.eps_table(tasks_present),
                              provenance=provenance(seeds=seeds, inputs=inputs))
    report["absorbing_failures"] = unsafe is not None
    report.update(extra or {})
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = [write_json(out_dir / "report.json", report)]
    cx = counterexamples(result, agent=agent, certificate_sha256=sha, env_id=env_id)
    files.append(WRITERS[fmt](cx, out_dir / f"counterexamples.{fmt}"))
    if plots:
        files += plot_certificate_values(result, out_dir / "certificate_values")
        loss = (cert.training.get("log") or {}).get("loss") or []
        if loss:
            files += plot_training_loss([loss], out_dir / "training_loss", title=f"{cert.kind} training loss")
    return CheckArtefacts(result, report, files)


def _differing_params(ts_params, cert_params) -> list[str]:
    """``name: trajectories vs certificate`` for family parameters that both record and that differ."""
    import numpy as np

    if not isinstance(ts_params, dict) or not isinstance(cert_params, dict):
        return []
    out = []
    for k in sorted(set(ts_params) & set(cert_params)):
        a, b = ts_params[k], cert_params[k]
        try:
            same = np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float), equal_nan=True)
        except (TypeError, ValueError):
            same = a == b
        if not same:
            out.append(f"{k}: {a!r} vs {b!r}")
    return out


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
    fail_over: float | None = typer.Option(None, "--fail-over", help="exit 1 if the test violation % exceeds this"),
    absorbing: bool = typer.Option(False, "--absorbing", help="count an episode ended by a constraint violation "
                                   "as absorbed there: one condition-2 violation (an extension of Definition 3.2)"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress output"),
) -> None:
    """Check trajectories, or an agent's rollouts, against a certificate (Definition 3.2)."""
    from certify.certificates import load_certificate
    from certify.trajectories import TrajectorySet

    if (trajectories is None) == (agent is None):
        fail("give exactly one of --trajectories FILE or --agent SPEC")
    if agent is not None:
        art, title = _check_agent(agent, env, certificate, output, tasks, episodes, seed, trust_agent, stochastic,
                                  threshold, fmt, quiet, absorbing, feed)
    else:
        if certificate is None:
            fail("--trajectories needs --certificate")
        ts = TrajectorySet.load(trajectories)
        from verifiers.convex import is_convex_file, load_convex_certificate  # convex certificates are JSON

        cert = load_convex_certificate(certificate) if is_convex_file(certificate) else load_certificate(certificate)
        unsafe = None
        if absorbing:
            from certify.envs import make_model

            if not cert.env:
                fail("--absorbing needs the environment's constraints; the certificate names no environment")
            unsafe = make_model(cert.env, **cert.family_params).violates
        art = run_check(ts, cert, output, threshold=threshold, certificate_path=certificate, fmt=fmt, feed=feed,
                        inputs={"trajectories": trajectories, "certificate": certificate}, unsafe=unsafe)
        title = f"{trajectories.name} against {cert.kind} (threshold {threshold:g} %)"
    console.print(result_table(art.result, title))
    s = art.report["summary"]
    console.print(f"N_pi = {s['violations']} violations in {s['transitions']} checks ({s['violation_pct']:.2f} %), "
                  f"test {s['test']['violation_pct']:.2f} %; {s['passed']}/{s['tasks']} tasks passed; "
                  f"{s['solved']}/{s['trajectories']} trajectories solved; "
                  f"{100 * s['zero_violation_share']:.0f} % of trajectories without violation")
    console.print(f"wrote {', '.join(str(f) for f in art.files)}")
    if fail_over is not None and s["test"]["transitions"] == 0:
        fail("--fail-over gates on the test tasks' violation %, but no test-task transition was checked")
    if fail_over is not None and s["test"]["violation_pct"] > fail_over:
        console.print(f"test violation % {s['test']['violation_pct']:.2f} exceeds --fail-over {fail_over:g}")
        raise typer.Exit(1)


def _check_agent(spec, env, certificate, output, tasks, episodes, seed, trust, stochastic, threshold, fmt, quiet,
                 absorbing=False, feed=None):
    """Roll the agent out and check it (one agent, one certificate: files directly under ``output``)."""
    from certify.cli.compare import certificates_for, load_agents
    from certify.cli.evaluate import check_agents
    from certify.envs import make_model
    from certify.tasks import parse_task_range

    model = make_model(env)
    indices = parse_task_range(tasks) if tasks else list(range(model.family().n_tasks))
    agents = load_agents([spec], model, trust, stochastic)
    bundles = certificates_for(model, [certificate] if certificate else [], quiet)
    (res,) = check_agents(agents, model, bundles, indices, episodes, seed, threshold, output, quiet=quiet,
                          single=True, fmt=fmt, unsafe=model.violates if absorbing else None, feed=feed)
    art = next(iter(res.checks.values()))
    res.trajectories.save(Path(output) / "trajectories.npz")
    art.files.append(Path(output) / "trajectories.npz")
    return art, f"{res.name} on {env} against {bundles[0].label} {art.result.certificate_kind} " \
                f"(threshold {threshold:g} %)"


def register(app: typer.Typer) -> None:
    app.command("check")(check_command)
