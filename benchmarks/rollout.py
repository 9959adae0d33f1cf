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
trajectories are bit-identical. Then, for the record of why the library does not
use it, the same closed-loop episodes stepped by ``mujoco.rollout.Rollout`` (one
call of ``n_substeps`` steps per env step for all episodes, the mocap pose as its
control, ``nthread`` 0 and 2) against the batched stand-ins: steps per second and the
largest state difference (a call restarts the solver's warm start from what it is
given and never returns the final one, so the trajectories drift).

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


def _closed_loop(n: int, steps: int, nthread: int | None) -> tuple[np.ndarray, float]:
    """``n`` greedy episodes of ``steps`` env steps on ``FetchBatch`` stand-ins (``nthread`` None), or with each
    env step's ``n_substeps`` mj_steps done by ``mujoco.rollout`` for all episodes at once; (states, steps/s)."""
    import mujoco
    from mujoco import rollout as mj_rollout

    from certify.envs.fetch import GreedyReachPolicy
    from certify.envs.fetch_batch import FetchBatch

    full = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
    spec = int(mujoco.mjtState.mjSTATE_MOCAP_POS.value | mujoco.mjtState.mjSTATE_MOCAP_QUAT.value)
    policy, batch = GreedyReachPolicy(gain=0.3), FetchBatch(n)
    m, envs = batch.model, batch.envs
    obs = [e.reset(seed=k, options={"task_index": k % 10})[0] for k, e in enumerate(envs)]
    states = [[e.state.copy()] for e in envs]
    pool = mj_rollout.Rollout(nthread=nthread) if nthread is not None else None
    scratch = [mujoco.MjData(m) for _ in range(max(nthread or 1, 1))]
    nstate = mujoco.mj_stateSize(m, full)
    t0 = time.perf_counter()
    for _ in range(steps):
        a = policy({k: np.stack([o[k] for o in obs]) for k in obs[0]})
        if pool is None:
            obs = [e.step(a[j])[0] for j, e in enumerate(envs)]
        else:
            state0, warm, control = np.empty((n, nstate)), np.empty((n, m.nv)), np.empty((n, 1, 7))
            for j, e in enumerate(envs):  # the stand-in's action arithmetic, as controls
                aj = np.clip(np.clip(np.asarray(a[j], np.float32), -1.0, 1.0), batch.low, batch.high)
                pos = aj[:3].copy()
                pos *= 0.05
                control[j, 0, :3] = e.data.xpos[batch.welded] + pos.astype(np.float64)
                control[j, 0, 3:] = e.data.xquat[batch.welded] + np.array([1.0, 0.0, 1.0, 0.0])
                mujoco.mj_getState(m, e.data, state0[j], full)
                warm[j] = e.data.qacc_warmstart
            out, _ = pool.rollout([m] * n, scratch, state0, np.repeat(control, batch.n_substeps, axis=1),
                                  control_spec=spec, initial_warmstart=warm)
            obs = []
            for j, e in enumerate(envs):
                d = e.data
                d.mocap_pos[0], d.mocap_quat[0] = control[j, 0, :3], control[j, 0, 3:]
                mujoco.mj_setState(m, d, out[j, -1], full)  # the warm start of the last substep is not returned
                d.qpos[batch.fingers] = 0.0
                mujoco.mj_forward(m, d)
                o = e._observe()
                e.state = o["observation"][:8].copy()
                obs.append(o)
        for j, e in enumerate(envs):
            states[j].append(e.state.copy())
    rate = n * steps / (time.perf_counter() - t0)
    batch.close()
    return np.array(states), rate


def fetch_mujoco_rollout(n: int, steps: int = 50) -> None:
    exact, base = _closed_loop(n, steps, None)
    for nthread in (0, 2):
        states, rate = _closed_loop(n, steps, nthread)
        dev = np.abs(states - exact)
        print(f"mujoco.rollout nthread={nthread}, {n} episodes x {steps} steps: {rate:,.0f} vs {base:,.0f} steps/s "
              f"({rate / base:.2f}x the stand-ins); max |state difference| after 1 step {dev[:, 1].max():.1e}, "
              f"10 steps {dev[:, 10].max():.1e}, {steps} steps {dev.max():.1e}")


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
        print("Fetch: the same closed loop through mujoco.rollout (not used by certify: not bit-identical)")
        fetch_mujoco_rollout(40)


if __name__ == "__main__":
    main()
