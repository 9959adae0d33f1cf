"""``certify compare``: several agents against the same certificate(s); Figure 2 of the paper."""

from __future__ import annotations

from pathlib import Path

import typer

from certify.cli.common import console, fail


def load_agents(specs: list[str], model, trust: bool, stochastic: bool, algo: str | None = None):
    """Load every ``--agent`` (safe by default); duplicate specs are refused."""
    from certify.agents import load_agent

    if not specs:
        fail("give at least one --agent")
    dup = sorted({s for s in specs if specs.count(s) > 1})
    if dup:
        fail(f"--agent given twice: {', '.join(dup)}")
    return [load_agent(s, model, trust=trust, deterministic=not stochastic, algo=algo) for s in specs]


def certificates_for(model, paths: list[Path], quiet: bool):
    """The certificates to check against: the given files, or the environment's default (oracle-trained)."""
    from certify.certificates import load_certificate
    from certify.cli.evaluate import say
    from certify.evaluation import CertificateBundle, oracle_certificate

    if paths:
        bundles = []
        for p in paths:
            cert = load_certificate(p)
            if cert.env and cert.env != model.name:
                fail(f"--certificate {p}: a certificate of environment {cert.env!r}, not {model.name!r}")
            bundles.append(CertificateBundle(cert, Path(p), None, False, Path(p).stem))
        return bundles
    bundle = oracle_certificate(model, progress=lambda m: say(m, quiet))
    say(f"default certificate: {bundle.path} ({'cached' if bundle.cached else 'trained now'})", quiet)
    return [bundle]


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
    from certify.cli.evaluate import check_agents, print_comparison, write_comparison
    from certify.envs import make_model
    from certify.tasks import parse_task_range

    model = make_model(env)
    indices = parse_task_range(tasks) if tasks else list(range(model.family().n_tasks))
    agents = load_agents(agent, model, trust_agent, stochastic)
    certs = certificates_for(model, certificate, quiet)
    results = check_agents(agents, model, certs, indices, episodes, seed, threshold, output,
                           rl_certificates=rl_certificates, quiet=quiet)
    files = write_comparison(results, Path(output), env, threshold, {"rollout": seed}, title=f"certify compare ({env})")
    print_comparison(results, threshold)
    console.print(f"wrote {output}/ ({', '.join(p.name for p in files)} and agents/)")


def register(app: typer.Typer) -> None:
    app.command("compare")(compare_command)
