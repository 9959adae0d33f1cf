"""Checking agents against certificates: the shared core of ``check --agent``, ``compare`` and ``demo``.

Layout under ``-o DIR`` for several agents (``compare``, ``demo``)::

    DIR/report.json              all agents: their scores per certificate, provenance
    DIR/violations.png|svg       Figure 2 of the paper
    DIR/summary.md               the table and the pictures
    DIR/agents/NAME/trajectories.npz
    DIR/agents/NAME/CERT/report.json, counterexamples.parquet, certificate_values.png|svg

A single agent against a single certificate (``check --agent``) writes
``report.json``, ``counterexamples.parquet`` and the plots directly under DIR.
Every file is written to a temporary name and renamed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from certify.cli.common import console, err_console, provenance, write_json
from certify.evaluation import CertificateBundle, safe_name, solved_all_training
from certify.summary import AgentScore


@dataclass
class AgentResult:
    """One agent's trajectories and its check against each certificate."""

    name: str
    description: dict
    trajectories: object
    checks: dict = field(default_factory=dict)  # certificate label -> CheckArtefacts
    scores: list = field(default_factory=list)


def score(name: str, label: str, art, solved_training: bool) -> AgentScore:
    """The Figure 2 bar of one check: test tasks passed, solved test trajectories, test violation %."""
    test = [t for t in art.result.tasks if t.split == "test"]
    return AgentScore(agent=name, certificate=label, passed=sum(t.passed for t in test), tasks=len(test),
                      violation_pct=float(art.report["summary"]["test"]["violation_pct"]),
                      solved=sum(t.solved for t in test), trajectories=sum(t.trajectories for t in test),
                      solved_all_training=solved_training)


def say(message: str, quiet: bool) -> None:
    if not quiet:
        err_console.print(f"[dim]{message}[/]")


def check_agents(agents, model, certificates: list[CertificateBundle], tasks: list[int], episodes: int, seed: int,
                 threshold: float, out_dir: Path, rl_certificates: bool = False, quiet: bool = False,
                 single: bool = False, fmt: str = "parquet", unsafe=None,
                 feed: str | None = None) -> list[AgentResult]:
    """Roll out every agent on ``tasks`` and check it against every certificate (and its own, if asked).

    ``unsafe`` (the env's constraint predicate) turns on the absorbing-failure check (``check --absorbing``);
    ``feed`` is the LSTM feeding (``check --feed``).
    """
    from certify.cli.check import run_check
    from certify.cli.common import progress_bar
    from certify.evaluation import agent_certificate

    family = model.family()
    out_dir = Path(out_dir)
    taken: set[str] = set()
    results = []
    for agent in agents:
        name = safe_name(agent.name, taken)
        total = len(tasks) * episodes
        with progress_bar(f"rollout {agent.name}", total, not quiet) as progress:
            ts = agent.rollout(model, tasks, episodes=episodes, seed=seed, progress=progress)
        res = AgentResult(name, agent.describe(), ts)
        trained_ok = solved_all_training(ts, family.n_train)
        base = out_dir if single else out_dir / "agents" / name
        if not single:
            ts.save(base / "trajectories.npz")
        bundles = list(certificates)
        if rl_certificates and res.description.get("kind") != "oracle":  # an oracle's own is the oracle's
            own = agent_certificate(ts, model, base / "rl-certificate.pt", seed=seed)
            if own is None:
                say(f"{agent.name}: no solved training trajectory, no RL-trained certificate", quiet)
            else:
                bundles.append(own)
        for b in bundles:
            where = base if single else base / safe_name(b.label, set())
            art = run_check(ts, b.certificate, where, threshold=threshold, agent=agent.name,
                            certificate_path=b.path, fmt=fmt, seeds={"rollout": seed}, unsafe=unsafe, feed=feed,
                            inputs=_inputs(agent.describe(), b.path),
                            extra={"agent_description": agent.describe(), "certificate_label": b.label})
            res.checks[b.label] = art
            res.scores.append(score(name, b.label, art, trained_ok))  # unique: the figure keys bars by it
        results.append(res)
    return results


def _inputs(description: dict, cert_path: Path) -> dict:
    inputs = {"certificate": cert_path}
    spec = description.get("spec", "")
    if spec.endswith(".zip") and Path(spec).is_file():
        inputs["agent"] = Path(spec)
    return inputs


def write_comparison(results: list[AgentResult], out_dir: Path, env: str, threshold: float, seeds: dict,
                     title: str, notes: list[str] | None = None) -> list[Path]:
    """Figure 2, the Markdown summary and the combined report.json of several agents."""
    from certify.summary import figure_violations, write_summary

    scores = [s for r in results for s in r.scores]
    figure = figure_violations(scores, out_dir / "violations", threshold, title=f"{title}: test-task violations")
    traces = [p for r in results for art in r.checks.values() for p in art.files
              if p.suffix == ".png" and "certificate_values" in p.name]
    summary = write_summary(out_dir / "summary.md", title, scores, threshold, images=[figure[0], *traces],
                            notes=notes or [])
    report = {
        "env": env,
        "threshold": threshold,
        "agents": [{"name": r.name, "description": r.description,
                    "solved_all_training": s.solved_all_training,
                    "certificate": s.certificate, "test_tasks": s.tasks, "passed": s.passed,
                    "solved": s.solved, "test_trajectories": s.trajectories, "violation_pct": s.violation_pct,
                    "report": str(Path("agents") / r.name / safe_name(s.certificate, set()) / "report.json")}
                   for r in results for s in r.scores],
        "provenance": provenance(seeds=seeds),
    }
    return [*figure, summary, write_json(out_dir / "report.json", report)]


def comparison_table(results: list[AgentResult], threshold: float):
    from rich.table import Table

    from certify.summary import training_label

    table = Table(title=f"test tasks (a task passes at <= {threshold:g} % violations)")
    for col in ("agent", "certificate", "solved", "passed", "violation %", "training solved"):
        table.add_column(col, justify="right", no_wrap=col in ("agent", "certificate"))
    for r in results:
        for s in r.scores:
            table.add_row(s.agent, s.certificate, f"{s.solved}/{s.trajectories}", f"{s.passed}/{s.tasks}",
                          f"{s.violation_pct:.2f}", training_label(s.solved_all_training, "[red]no *[/]"))
    return table


def print_comparison(results, threshold: float) -> None:
    console.print(comparison_table(results, threshold))
