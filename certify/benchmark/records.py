"""What a benchmark records: one ``Record`` per shard (its file under ``shards/``) and the run's
``BenchmarkResult``."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

from certify.benchmark.config import BenchmarkConfig


@dataclass
class Record:
    """One shard: an agent's check against one certificate in one repetition (a row of runs.parquet).

    Test numbers are over the test tasks rolled out; ``solved_all_training`` False is the paper's star.
    ``status`` is "ok", or "no-certificate" (RL-trained: the agent solved no training trajectory to train
    on; the violation numbers are then NaN). ``test_certified`` is None where the checker gives no verdict.
    """

    env: str
    agent: str
    agent_spec: str
    agent_sha256: str | None
    source: str
    kind: str
    repetition: int
    seed_oracle: int
    seed_certificate: int
    seed_rollout: int
    status: str
    test_tasks: int
    test_tasks_passed: int
    test_tasks_solved: int
    test_trajectories: int
    test_trajectories_solved: int
    test_violations: int
    test_transitions: int
    test_violation_pct: float
    test_certified: int | None
    train_trajectories: int
    train_trajectories_solved: int
    solved_all_training: bool | None
    train_violation_pct: float
    certificate_training_violations: int | None
    certificate_epochs: int | None
    certificate_seconds: float | None
    certificate_converged: bool | None
    certificate_final_loss: float | None
    certificate_sha256: str | None
    check_dir: str | None
    seconds: float
    fingerprint: str
    loss: list[float] = field(default_factory=list)
    """The certificate's training loss per epoch (shards and Figures 4-6 only, not runs.parquet)."""
    trajectories: dict = field(default_factory=dict)
    """Per test trajectory: ``task_index``, ``solved``, ``violation_pct`` (for the AUROC; shards only)."""

    @property
    def test_success(self) -> float:
        """Share of test trajectories that solved their task."""
        return self.test_trajectories_solved / self.test_trajectories if self.test_trajectories else math.nan

    def row(self) -> dict:
        """The runs.parquet / benchmark.json row (without the per-epoch and per-trajectory lists)."""
        out = {k: v for k, v in asdict(self).items() if k not in ("loss", "trajectories")}
        out["test_success"] = self.test_success
        return out


def shard_path(out: Path, env: str, agent: str, source: str, kind: str, rep: int) -> Path:
    """Where the shard of (env, agent, certificate source and kind, repetition) lives under ``out``."""
    return out / "shards" / env / agent / f"{source}-{kind}" / f"rep-{rep:02d}.json"


def read_shard(path: Path, fingerprint: str) -> Record | None:
    """The shard's record if its file exists, parses and has ``fingerprint``; else None (to be recomputed)."""
    try:
        doc = json.loads(path.read_text())
        if doc.get("fingerprint") != fingerprint:
            return None
        return Record(**{k: doc[k] for k in Record.__dataclass_fields__ if k in doc})
    except (OSError, ValueError, TypeError):
        return None


@dataclass
class BenchmarkResult:
    """What ``run_benchmark`` made.

    Attributes:
        config: the resolved config.
        records: every shard's record (finished earlier or now), in (env, agent, source, kind, rep) order.
        statistics: ``benchmark.json``'s statistics (see ``compute_statistics``).
        files: benchmark.json, runs.parquet, summary.md and the figures.
        computed, skipped: shards computed now and shards found finished.
        seconds: wall time.
    """

    config: BenchmarkConfig
    records: list[Record]
    statistics: dict
    files: list[Path]
    computed: int
    skipped: int
    seconds: float
