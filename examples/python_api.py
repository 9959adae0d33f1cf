"""The README's Python API walk-through, runnable: roll out a shipped agent, check it, get the report files.

    python examples/python_api.py [--episodes 4] [-o FOLDER]

Makes (or reads from the cache) Car-Parking's default certificate, trained on
CasADi oracle trajectories of the training tasks, rolls the shipped x-clipped PPO
agent out on the test tasks, checks its trajectories against the certificate and
writes what ``certify check`` writes (report.json, counterexamples.parquet, plots),
then prints its per-task violation % and the test total. Only the library is
used (``certify.evaluation``), never ``certify.cli``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import certify
from certify.agents import load_agent
from certify.agents.shipped import resolve
from certify.evaluation import OracleCertificateConfig, check_trajectories, oracle_certificate

AGENT = Path(resolve("shipped:ppo_clip_x"))  # a demo agent shipped with certify (package data)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=4,
                    help="oracle trajectories per training task, agent episodes per test task")
    ap.add_argument("-o", "--output", type=Path, default=None,
                    help="folder for report.json and counterexamples (default: a temporary one)")
    args = ap.parse_args()

    model = certify.make_model("parking")  # dynamics, constraints, task family
    family = model.family()
    # the default certificate: oracle trajectories of the training tasks -> structured MLP (cached by its inputs)
    default = oracle_certificate(model, OracleCertificateConfig(planner="casadi", episodes=args.episodes, seed=0),
                                 notify=lambda message: print(message, file=sys.stderr))
    cert = default.certificate

    agent = load_agent(str(AGENT), model)  # safe by default: nothing in the zip is unpickled
    runs = agent.rollout(model, family.test_indices, episodes=args.episodes, seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.output or Path(tmp)
        run = check_trajectories(runs, cert, out, threshold=10.0, agent=agent.name, certificate_path=default.path)
        report = json.loads((out / "report.json").read_text())  # the same file certify check writes
        print(f"certificate: {cert.kind}, {default.label}, {'cached' if default.cached else 'trained now'}")
        for t in run.result.tasks:
            print(f"task {t.index:2d}: {t.solved}/{t.trajectories} solved, {t.violation_pct:5.2f} % violations, "
                  f"{'passed' if t.passed else 'FAILED'}")
        print(f"wrote {', '.join(p.name for p in run.files)}")
        print(f"test violation %: {report['summary']['test']['violation_pct']:.2f}")


if __name__ == "__main__":
    main()
