"""``certify compare``: several agents against the same certificate(s); Figure 2 of the paper."""

from __future__ import annotations

from pathlib import Path

import typer

from certify.cli.common import callbacks, comparison_table, console, fail, tasks_option


def compare_command(
    agent: list[str] = typer.Option([], "--agent", help="agent (repeat): SB3 .zip, module:function, oracle:casadi"),
    env: str = typer.Option("parking", "--env", help="environment name"),
    certificate: list[Path] = typer.Option([], "--certificate", help="certificate file(s); default: the env's"),
    rl_certificates: bool = typer.Option(False, "--rl-certificates",
                                         help="also train each agent's own certificate on its training tasks"),
    tasks: str | None = typer.Option(None, "--tasks", help="tasks to roll out (default: all tasks of the family)"),
    episodes: int = typer.Option(2, "--episodes", min=1, help="episodes per task"),
    seed: int = typer.Option(0, "--seed", help="seeds start states and stochastic agents"),
    threshold: float = typer.Option(10.0, "--threshold", min=0.0, max=100.0, help="pass at most this violation %"),
    trust_agent: bool = typer.Option(False, "--trust-agent", help="plain SB3 loading (runs the zip's pickles)"),
    stochastic: bool = typer.Option(False, "--stochastic", help="sample actions (default: deterministic)"),
    output: Path = typer.Option(..., "-o", "--output", help="folder for reports, counterexamples and plots"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress output"),
) -> None:
    """Check several agents against the same certificate(s) and draw the paper's Figure 2."""
    from certify.envs import make_model
    from certify.evaluation import evaluate_agents, load_agents, resolve_certificates
    from certify.reports import write_comparison

    if not agent:
        fail("give at least one --agent")
    model = make_model(env)
    indices = tasks_option(model, tasks)
    agents = load_agents(agent, model, trust_agent, stochastic)
    cb = callbacks(quiet)
    certs = resolve_certificates(model, certificate, cb["notify"])
    runs = evaluate_agents(agents, model, certs, indices, episodes, seed, output, threshold=threshold,
                           rl_certificates=rl_certificates, **cb)
    files = write_comparison(runs, output, env, threshold, {"rollout": seed}, title=f"certify compare ({env})")
    console.print(comparison_table(runs, threshold))
    console.print(f"wrote {output}/ ({', '.join(p.name for p in files)} and agents/)")


def register(app: typer.Typer) -> None:
    app.command("compare")(compare_command)
