"""``certify demo``: the whole pipeline on embedded defaults.

Plans oracle trajectories on the training tasks, trains the default certificate
(structured MLP) on them, rolls out the shipped demo agents (or, for an env with
none shipped, its scripted baselines) and the oracle on all tasks of the family,
checks each against the oracle-trained certificate and against a certificate
trained on the agent's own training-task trajectories
(the paper's two bars), prints the table and writes reports, counterexamples,
Figure 2, certificate traces and a Markdown summary under ``-o``.
"""

from __future__ import annotations

import json
import time
import zipfile
from pathlib import Path

import typer

from certify.cli.common import console, counting, fail, progress_bar


def shipped_agents(env: str) -> list[Path]:
    """The demo agents shipped in ``examples/agents/`` that were trained on ``env``.

    A zip's environment is read from its ``certify.json`` member (plain JSON, written
    by ``certify train-agent``); zips without one are not demo agents.
    """
    folder = Path(__file__).resolve().parents[2] / "examples" / "agents"
    found = []
    for path in sorted(folder.glob("*.zip")) if folder.is_dir() else []:
        try:
            with zipfile.ZipFile(path) as z:
                doc = json.loads(z.read("certify.json"))
        except (OSError, KeyError, ValueError, zipfile.BadZipFile):
            continue
        if (doc.get("training") or {}).get("env") == env:
            found.append(path)
    return found


def demo_command(
    output: Path = typer.Option(Path("certify-demo"), "-o", "--output", help="folder for everything the demo writes"),
    env: str = typer.Option("parking", "--env", help="environment name"),
    planner: str = typer.Option("casadi", "--planner", help="oracle planner"),
    episodes: int = typer.Option(2, "--episodes", min=1, help="episodes per task for the agents"),
    oracle_episodes: int = typer.Option(4, "--oracle-episodes", min=1, help="oracle trajectories per training task"),
    tasks: str | None = typer.Option(None, "--tasks", help="tasks to check (default: all tasks of the family)"),
    seed: int = typer.Option(0, "--seed", help="seeds starts, planners and certificate training"),
    threshold: float = typer.Option(10.0, "--threshold", min=0.0, max=100.0, help="pass at most this violation %"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress output"),
) -> None:
    """Run the whole pipeline (oracle -> certificate -> check agents) and write reports and plots."""
    from certify.agents import load_agent
    from certify.certificates import train_certificate
    from certify.cli.evaluate import check_agents, print_comparison, say, write_comparison
    from certify.envs import make_model
    from certify.evaluation import CertificateBundle
    from certify.policies import scripted_names
    from certify.tasks import parse_task_range
    from planners.registry import get_planner, plan_tasks

    t0 = time.perf_counter()
    model = make_model(env)
    family = model.family()
    indices = parse_task_range(tasks) if tasks else list(range(family.n_tasks))
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)

    say(f"1/3 planning oracle trajectories ({planner}) on training tasks {family.train_indices}", quiet)
    with progress_bar(f"planning ({planner})", len(family.train_indices) * oracle_episodes, not quiet) as update:
        oracle, results = plan_tasks(get_planner(planner, model), model, family.train_indices,
                                     episodes=oracle_episodes, seed=seed, progress=counting(update))
    unsolved = [r for r in results if not r.result.success]
    if unsolved:
        fail(f"the {planner} oracle failed training task {unsolved[0].task_index}: {unsolved[0].result.reason}")
    oracle.save(output / "oracle.npz")

    say(f"2/3 training the default certificate on {len(oracle)} oracle trajectories", quiet)
    cert, log = train_certificate(oracle, family, model="mlp", param="structured", seed=seed)
    cert.save(output / "certificate.pt")
    say(f"    {log.epochs} epochs, final loss {log.loss[-1]:.3g}, {log.violations} training violations, "
        f"{log.seconds:.1f} s", quiet)
    bundle = CertificateBundle(cert, output / "certificate.pt", oracle, False, "oracle-trained")

    specs = [str(p) for p in shipped_agents(env)]
    if not specs:  # no trained agents shipped for this env: its scripted baselines stand in
        specs = [f"scripted:{n}" for n in scripted_names(env) if n != "random"]
        say(f"no shipped demo agents for {env!r} in examples/agents/: checking scripted baselines "
            f"({', '.join(specs) or 'none'}) and the oracle", quiet)
    specs.append(f"oracle:{planner}")
    agents = [load_agent(s, model) for s in specs]
    say(f"3/3 checking {', '.join(a.name for a in agents)} on tasks {indices[0]}..{indices[-1]}", quiet)
    checked = check_agents(agents, model, [bundle], indices, episodes, seed, threshold, output,
                           rl_certificates=True, quiet=quiet)
    notes = [f"Oracle: {len(oracle)} {planner} trajectories of training tasks {family.train_indices}; "
             f"certificate: structured MLP, {log.epochs} epochs, {log.violations} training violations.",
             f"Agents rolled out on tasks {indices[0]}..{indices[-1]}, {episodes} episode(s) each, seed {seed}; "
             "'RL-trained' bars use a certificate trained on the agent's own solving training trajectories."]
    write_comparison(checked, output, env, threshold, {"seed": seed}, title=f"certify demo ({env})", notes=notes)
    print_comparison(checked, threshold)
    console.print(f"wrote {output}/ (summary.md, violations.png, report.json, agents/) in "
                  f"{time.perf_counter() - t0:.0f} s")


def register(app: typer.Typer) -> None:
    app.command("demo")(demo_command)
