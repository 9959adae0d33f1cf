"""The README's Python API walk-through, runnable: oracle -> certificate -> check a shipped agent.

    python examples/python_api.py [--episodes 4]

Plans CasADi oracle trajectories on the Car-Parking training tasks, trains the
default certificate (structured MLP) on them, rolls the shipped x-clipped PPO agent
out on the test tasks and prints its per-task violation % and the test total.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import certify
from certify.agents import load_agent
from certify.certificates import load_certificate, train_certificate
from planners.registry import get_planner, plan_tasks
from verifiers.empirical import check

AGENT = Path(__file__).resolve().parent / "agents" / "ppo_clip_x.zip"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=4,
                    help="oracle trajectories per training task, agent episodes per test task")
    args = ap.parse_args()

    model = certify.make_model("parking")  # dynamics, constraints, task family
    family = model.family()
    oracle, _ = plan_tasks(get_planner("casadi", model), model, family.train_indices, episodes=args.episodes, seed=0)
    cert, log = train_certificate(oracle, family, model="mlp", param="structured", seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        cert.save(Path(tmp) / "cert.pt")  # a state dict + JSON header; loading never runs code
        cert = load_certificate(Path(tmp) / "cert.pt")

    agent = load_agent(str(AGENT), model)  # safe by default: nothing in the zip is unpickled
    runs = agent.rollout(model, family.test_indices, episodes=args.episodes, seed=0)
    result = check(cert, runs, family, threshold=10.0)
    print(f"certificate: {cert.kind}, {log.epochs} epochs, {log.violations} training violations")
    for t in result.tasks:
        print(f"task {t.index:2d}: {t.solved}/{t.trajectories} solved, {t.violation_pct:5.2f} % violations, "
              f"{'passed' if t.passed else 'FAILED'}")
    print(f"test violation %: {result.summary()['test']['violation_pct']:.2f}")


if __name__ == "__main__":
    main()
