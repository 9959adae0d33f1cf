"""Batched rollout throughput against a plain per-step loop over the gymnasium env.

Same tasks, same start states, same policy (the scripted path follower, called
once per step on the whole batch vs. once per step per env). Prints environment
steps per second of both and their ratio for 1, 64 and 1024 parallel episodes.
Both run in this process, one after the other, so the ratio is what counts.

    python -m benchmarks.rollout [--episodes 1,64,1024] [--loop-cap 64]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import certify
from certify.policies import ParkingPathFollower
from certify.rollout import rollout
from certify.tasks import start_states


def gym_loop(model, policy, task_of, starts):
    env = gym.make("certify/Parking-v0").unwrapped
    steps = 0
    for i, s in zip(task_of, starts, strict=True):
        obs, _ = env.reset(options={"state": s, "task_index": int(i)})
        done = False
        while not done:
            obs, _, term, trunc, _ = env.step(policy(obs[None])[0])
            done = term or trunc
            steps += 1
    return steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", default="1,64,1024")
    ap.add_argument("--loop-cap", type=int, default=64,
                    help="the per-step loop runs at most this many episodes (its rate is per step)")
    args = ap.parse_args()
    model = certify.make_model("parking")
    family = model.family()
    policy = ParkingPathFollower(model)
    rollout(model, policy, [0], episodes=2)  # warm-up: first calls pay for numpy's lazy set-up
    gym_loop(model, policy, [0], start_states(family, [0], 1, seed=0))
    print(f"{'episodes':>9} {'batched steps/s':>16} {'gym loop steps/s':>17} {'ratio':>7}")
    for n in [int(x) for x in args.episodes.split(",")]:
        tasks = np.arange(n) % family.n_tasks
        task_list = sorted(set(tasks.tolist()))
        per_task = -(-n // len(task_list))
        starts_all = start_states(family, task_list, per_task, seed=0)
        task_of = np.repeat(task_list, per_task)[:n]
        starts = starts_all[:n]
        t0 = time.perf_counter()
        ts = rollout(model, policy, task_list, episodes=per_task, starts=starts_all)
        t_batch = time.perf_counter() - t0
        batch_rate = int((ts.lengths - 1).sum()) / t_batch
        m = min(n, args.loop_cap)
        pick = np.linspace(0, n - 1, m).astype(int)
        t0 = time.perf_counter()
        steps = gym_loop(model, policy, task_of[pick], starts[pick])
        loop_rate = steps / (time.perf_counter() - t0)
        print(f"{n:>9} {batch_rate:>16,.0f} {loop_rate:>17,.0f} {batch_rate / loop_rate:>6.1f}x")


if __name__ == "__main__":
    main()
