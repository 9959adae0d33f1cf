"""Throughput and wall time of ``certify benchmark`` (the paper's protocol), measured, never asserted.

Two measurements (each from empty output folders, agent training excluded: the agents are
the shipped ones and the scripted baselines):

- ``throughput`` (default): the same small benchmark (Car-Parking, the default agents,
  ``--repetitions R``) run by the local backend in-process (1 job), by the local process
  pool (``--jobs J``) and by Ray on a local instance (``ray.init(num_cpus=J)``); prints
  shards per second of each and the ratios pool / in-process and Ray / pool, and checks
  that all three produced the same numbers (timings and certificate-file hashes aside).
- ``wall``: ``certify benchmark --env all --quick`` and ``--env all --repetitions 10``
  (``--jobs J``), printing their wall time against the targets (5 and 20 minutes on two
  cores).

    python -m benchmarks.protocol [throughput|wall|all] [--jobs 2] [--repetitions 2] [--out /tmp/protocol]
"""

from __future__ import annotations

import argparse
import importlib.util
import shutil
import time
from pathlib import Path

from certify.benchmark import BenchmarkConfig, run_benchmark

TIMING = {"seconds", "certificate_seconds", "certificate_sha256"}


def _numbers(result) -> list[dict]:
    return [{k: v for k, v in r.row().items() if k not in TIMING} for r in result.records]


def _run(cfg: BenchmarkConfig):
    shutil.rmtree(cfg.out_dir, ignore_errors=True)
    t0 = time.perf_counter()
    result = run_benchmark(cfg)
    return result, time.perf_counter() - t0


def throughput(out: Path, jobs: int, repetitions: int) -> None:
    base = dict(envs=("parking",), repetitions=repetitions, quick=True, plots=False, resamples=999)
    runs = {"local, 1 job": BenchmarkConfig(out_dir=out / "inprocess", **base),
            f"local pool, {jobs} jobs": BenchmarkConfig(out_dir=out / "pool", jobs=jobs, **base)}
    if importlib.util.find_spec("ray") is not None:
        runs[f"ray (local, {jobs} CPUs)"] = BenchmarkConfig(out_dir=out / "ray", backend="ray", jobs=jobs, **base)
    else:
        print("ray is not installed (pip install 'certify[ray]'): Ray not measured")
    rates, numbers = {}, {}
    for name, cfg in runs.items():
        result, wall = _run(cfg)
        rates[name] = result.computed / wall
        numbers[name] = _numbers(result)
        print(f"{name:24s} {result.computed:4d} shards in {wall:6.1f} s: {rates[name]:.3f} shards/s")
    names = list(rates)
    print(f"ratio pool / in-process: {rates[names[1]] / rates[names[0]]:.2f}")
    if len(names) > 2:
        print(f"ratio Ray / pool: {rates[names[2]] / rates[names[1]]:.2f}  (Ray / in-process: "
              f"{rates[names[2]] / rates[names[0]]:.2f})")
    same = all(v == numbers[names[0]] for v in numbers.values())
    print(f"same numbers on every backend: {same}")


def wall(out: Path, jobs: int) -> None:
    for label, kw, target in (("--env all --quick", {"quick": True}, 300),
                              ("--env all --repetitions 10", {"repetitions": 10}, 1200)):
        result, seconds = _run(BenchmarkConfig(out_dir=out / label.replace(" ", "").replace("-", ""),
                                               envs=("all",), jobs=jobs, **kw))
        print(f"certify benchmark {label} --jobs {jobs}: {result.computed} shards, {seconds:.0f} s "
              f"(target {target} s: {'met' if seconds <= target else 'missed'}; ratio {seconds / target:.2f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", nargs="?", default="throughput", choices=("throughput", "wall", "all"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--repetitions", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("/tmp/certify-protocol"))
    args = ap.parse_args()
    if args.what in ("throughput", "all"):
        throughput(args.out / "throughput", args.jobs, args.repetitions)
    if args.what in ("wall", "all"):
        wall(args.out / "wall", args.jobs)


if __name__ == "__main__":
    main()
