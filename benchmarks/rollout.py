"""Batched rollout throughput against a plain per-step loop over the gymnasium env.

Car-Parking (``--env parking``): same tasks, same start states, same policy (the
scripted path follower, called once per step on the whole batch vs. once per step
per env). Prints environment steps per second of both and their ratio for 1, 64
and 1024 parallel episodes.

Fetch (``--env fetch``, needs the robotics extra): ``env_rollout`` through
``FetchReachEnv`` instances (``stepper="envs"``, the baseline) against the batched
stand-ins on one MuJoCo model (``stepper="batch"``, ``certify.envs.fetch_batch``),
same tasks, starts and policy (the greedy baseline at gain 0.3, so episodes last
10-20 steps), wall time including making the envs; also prints whether the
trajectories are bit-identical.

Both sides run in this process, one after the other, so the ratio is what counts.

    python -m benchmarks.rollout [--env parking|fetch|all] [--episodes 1,64,1024] [--loop-cap 64]
        [--fetch-episodes 16,160]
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


def fetch(counts: list[int]) -> None:
    from certify.envs.fetch import GreedyReachPolicy
    from certify.simulator_rollout import env_rollout

    model = certify.make_model("fetch")
    policy = GreedyReachPolicy(gain=0.3)
    env_rollout(model, policy, [0], stepper="batch")  # warm-up: gymnasium-robotics' import and first model load
    print(f"{'episodes':>9} {'env instances steps/s':>22} {'batched steps/s':>16} {'ratio':>7}  identical")
    for n in counts:
        tasks = list(range(model.family().n_tasks))
        per_task = -(-n // len(tasks))
        rates, runs = {}, {}
        for stepper in ("envs", "batch"):
            t0 = time.perf_counter()
            runs[stepper] = ts = env_rollout(model, policy, tasks, episodes=per_task, seed=0, stepper=stepper)
            rates[stepper] = int((ts.lengths - 1).sum()) / (time.perf_counter() - t0)
        a, b = runs["envs"], runs["batch"]
        same = all(np.array_equal(getattr(a, k), getattr(b, k))
                   for k in ("states", "actions", "lengths", "solved", "task_index"))
        print(f"{len(a.lengths):>9} {rates['envs']:>22,.0f} {rates['batch']:>16,.0f} "
              f"{rates['batch'] / rates['envs']:>6.1f}x  {same}")


def parking(args) -> None:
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="parking", choices=("parking", "fetch", "all"))
    ap.add_argument("--episodes", default="1,64,1024")
    ap.add_argument("--loop-cap", type=int, default=64,
                    help="the per-step loop runs at most this many episodes (its rate is per step)")
    ap.add_argument("--fetch-episodes", default="16,160", help="Fetch episode counts (rounded up to 10 tasks)")
    args = ap.parse_args()
    if args.env in ("parking", "all"):
        print("Car-Parking: batched certify.rollout vs a per-step loop over the gymnasium env")
        parking(args)
    if args.env in ("fetch", "all"):
        print("Fetch: env_rollout through FetchReachEnv instances vs the batched stand-ins (certify.envs.fetch_batch)")
        fetch([int(x) for x in args.fetch_episodes.split(",")])


if __name__ == "__main__":
    main()
