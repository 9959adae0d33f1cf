"""Checker throughput against the bare forward pass, and certificate training time.

For each certificate network (structured MLP and LSTM, trained on path-follower
trajectories of the Car-Parking training tasks), and for trajectory sets of about
1e5 and 1e6 transitions (path-follower test trajectories of tasks 5..19, tiled):

- forward: the bare batched forward pass of the network on the already encoded
  inputs, batched as the certificate batches them (the MLP in blocks of
  ``CHUNK`` = 65536 states, the LSTM on the same padded batches of sequences);
- check: ``verifiers.empirical.check`` end to end (input encoding, forward pass,
  every margin, per-task aggregation);

printing transitions per second and the ratio check / forward (aim: <= 1.5).
Then the training time to zero training violations (aim: MLP < 10 s, LSTM < 30 s
on two cores), over ``--seeds`` seeds. Timings: best of ``--repeat`` interleaved runs,
wall clock, torch intra-op threads as given by ``--threads``.

    python -m benchmarks.checker [--sizes 1e5,1e6] [--repeat 3] [--seeds 3] [--threads 1]
    python -m benchmarks.checker --quick        # 2e4 transitions, one repeat, one seed
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import certify
from certify.certificates import train_certificate
from certify.certificates.models import CHUNK
from certify.certificates.networks import sequence_layouts
from certify.policies import ParkingPathFollower
from certify.rollout import rollout
from certify.trajectories import TrajectorySet
from verifiers.empirical import check


def tiled(base: TrajectorySet, n_transitions: int) -> TrajectorySet:
    """Copies of ``base`` until the set has at least ``n_transitions`` transitions."""
    per = int((base.lengths - 1).sum())
    return TrajectorySet.concatenate([base] * max(1, -(-n_transitions // per)))


def best_of(fns, repeat: int) -> list[float]:
    """Best wall time of each function over ``repeat`` rounds, the functions interleaved within a round."""
    times = [[] for _ in fns]
    for _ in range(repeat):
        for t, fn in zip(times, fns, strict=True):
            t0 = time.perf_counter()
            fn()
            t.append(time.perf_counter() - t0)
    return [min(t) for t in times]


def bare_forward(cert, ts: TrajectorySet):
    """The network alone on the encoded inputs of every state (what the check cannot avoid)."""
    x = torch.from_numpy(cert.features(ts.states, np.repeat(ts.task_index, ts.lengths), cert.family))
    if not cert.network.sequential:  # in the certificate's blocks of CHUNK states
        blocks = list(torch.split(x, CHUNK))
        return lambda: _no_grad(lambda: [cert.network(b) for b in blocks])
    batches = [layout.gather(x) for layout in sequence_layouts(ts, cert.feed)]
    return lambda: _no_grad(lambda: [cert.network(b) for b in batches])


def _no_grad(fn):
    with torch.inference_mode():
        return fn()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1e5,1e6", help="comma-separated transition counts")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=3, help="trainings per network for the training time")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads for the timings")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    sizes = [int(float(s)) for s in ("2e4" if args.quick else args.sizes).split(",")]
    repeat, seeds = (1, 1) if args.quick else (args.repeat, args.seeds)
    torch.set_num_threads(args.threads)

    model = certify.make_model("parking")
    family = model.family()
    follower = ParkingPathFollower(model)
    train = rollout(model, follower, family.train_indices, episodes=5, seed=0)
    base = rollout(model, follower, family.test_indices, episodes=20, seed=1)
    print(f"Car-Parking; training set {len(train)} trajectories / {int((train.lengths - 1).sum())} transitions; "
          f"torch threads {torch.get_num_threads()}; best of {repeat}")

    print("\ntraining time to zero training violations (structured, path-follower tasks 0..4)")
    print(f"{'network':<8} {'seed':>4} {'epochs':>7} {'violations':>10} {'converged':>9} {'time s':>7}")
    certs = {}
    for net in ("mlp", "lstm"):
        for seed in range(seeds):
            t0 = time.perf_counter()
            cert, log = train_certificate(train, family, model=net, seed=seed, threads=args.threads)
            dt = time.perf_counter() - t0
            certs.setdefault(net, cert)
            print(f"{net:<8} {seed:>4} {log.epochs:>7} {log.violations:>10} {str(log.converged):>9} {dt:>7.2f}")

    print("\nchecking throughput")
    print(f"{'network':<8} {'transitions':>11} {'forward s':>9} {'check s':>8} {'ratio':>6} {'checked/s':>10} "
          f"{'viol. %':>7}")
    for n in sizes:
        ts = tiled(base, n)
        n_tr = int((ts.lengths - 1).sum())
        for net, cert in certs.items():
            fwd, chk = best_of([bare_forward(cert, ts), lambda c=cert, t=ts: check(c, t, family)], repeat)
            result = check(cert, ts, family)
            print(f"{net:<8} {n_tr:>11} {fwd:>9.3f} {chk:>8.3f} {chk / fwd:>6.2f} {n_tr / chk:>10.3g} "
                  f"{result.violation_pct:>7.2f}")


if __name__ == "__main__":
    main()
