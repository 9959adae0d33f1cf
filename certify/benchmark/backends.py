"""Where work units run: ``local`` (in this process for one job, else a spawn process pool of ``jobs``
workers) or ``ray`` (Ray tasks on ``ray_address``, else a local instance; the output folder must then be on a
file system the workers share). Every backend runs the same pure units, so the numbers do not depend on it."""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from certify.benchmark.config import BenchmarkConfig
from certify.errors import CertifyError


def _ignore_sigint() -> None:
    """Pool workers ignore Ctrl-C: the driver decides (it terminates them and reports what was lost)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class Backend:
    """Runs units and yields their results in completion order; one pool or Ray instance for the whole run.

    ``local`` with one job runs in this process; with more, a spawn process pool whose workers
    ignore Ctrl-C (the driver terminates them). ``ray`` starts a local instance of ``jobs`` CPUs
    unless given an address (then the cluster's own resources; certify must be installed there and
    the output folder shared). Use as a context manager.
    """

    def __init__(self, cfg: BenchmarkConfig):
        self.kind, self.jobs, self.address = cfg.backend, cfg.jobs, cfg.ray_address
        self._pool = None
        self._ray = None
        self._started_ray = False

    def __enter__(self) -> Backend:
        if self.kind == "ray":
            try:
                import ray
            except ImportError:
                raise CertifyError("--backend ray needs Ray: pip install 'certify[ray]'") from None
            self._ray = ray
            if not ray.is_initialized():
                if self.address:
                    ray.init(address=self.address, log_to_driver=False)
                else:  # workers import certify from wherever this process does
                    path = os.pathsep.join(p for p in [str(Path(__file__).resolve().parents[2]), *sys.path] if p)
                    ray.init(num_cpus=self.jobs, include_dashboard=False, log_to_driver=False,
                             runtime_env={"env_vars": {"PYTHONPATH": path}})
                self._started_ray = True
        elif self.jobs > 1:
            import multiprocessing as mp

            self._pool = mp.get_context("spawn").Pool(self.jobs, initializer=_ignore_sigint)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._pool is not None:
            if exc_type is None:
                self._pool.close()
            else:
                self._pool.terminate()
            self._pool.join()
        if self._started_ray:
            self._ray.shutdown()

    def map(self, fn: Callable, units: Sequence) -> Iterator[Any]:
        if self._ray is not None:
            yield from self._ray_map(fn, units)
        elif self._pool is not None:
            yield from self._pool.imap_unordered(fn, units)
        else:
            for u in units:
                yield fn(u)

    def _ray_map(self, fn: Callable, units: Sequence) -> Iterator[Any]:
        ray = self._ray
        task = ray.remote(num_cpus=1, max_retries=0)(fn)
        pending = [task.remote(u) for u in units]
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    yield ray.get(ref)
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
