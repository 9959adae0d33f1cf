"""The statistics tables of a benchmark (``benchmark.json``'s ``statistics``) from its records: a pure
function of the records and the config's seed, every estimate ``certify.statistics``'s."""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

from certify.benchmark.config import BenchmarkConfig
from certify.benchmark.records import Record

SUMMARIZED = ("test_violation_pct", "test_tasks_passed", "test_tasks_solved", "test_trajectories_solved",
              "test_success", "test_certified", "train_violation_pct", "certificate_training_violations",
              "certificate_epochs", "certificate_seconds")
"""Record fields summarized over repetitions (mean and 95 % interval)."""


def _num(v: Any) -> float:
    return math.nan if v is None else float(v)


def compute_statistics(records: Sequence[Record], cfg: BenchmarkConfig) -> dict:
    """Means with intervals per (env, agent, source, kind); RQ1 correlations per env and pooled; AUROC per env;
    oracle-trained minus RL-trained violation % per agent. Every estimate is ``certify.statistics``'s."""
    from certify.statistics import auroc, correlation, mean_ci, paired_difference

    seed = cfg.seed
    groups: dict[tuple, list[Record]] = defaultdict(list)
    for r in records:
        groups[(r.env, r.agent, r.source, r.kind)].append(r)
    per_agent = []
    for (env, agent, source, kind), rs in groups.items():
        row = {"env": env, "agent": agent, "source": source, "kind": kind, "repetitions": len(rs),
               "test_tasks": rs[0].test_tasks, "test_trajectories": rs[0].test_trajectories,
               "star": any(r.solved_all_training is False for r in rs),
               "no_certificate": sum(r.status == "no-certificate" for r in rs)}
        for name in SUMMARIZED:
            row[name] = mean_ci([_num(getattr(r, name)) for r in rs], seed=seed,
                                n_resamples=cfg.resamples).to_dict()
        per_agent.append(row)

    def rq1(rs: Sequence[Record]) -> dict:
        x = [r.test_violation_pct for r in rs]
        y = [r.test_success for r in rs]
        return {"points": len(rs), "spearman": correlation(x, y, "spearman", seed=seed).to_dict(),
                "kendall": correlation(x, y, "kendall", seed=seed).to_dict()}

    certs = sorted({(r.source, r.kind) for r in records})
    per_env: dict[str, dict] = {}
    for env in cfg.envs:
        per_env[env] = {}
        for source, kind in certs:
            rs = [r for r in records if r.env == env and r.source == source and r.kind == kind]
            scores = [v for r in rs for v in r.trajectories.get("violation_pct", [])]
            failed = [not s for r in rs for s in r.trajectories.get("solved", [])]
            per_env[env][f"{source}-{kind}"] = {"rq1": rq1(rs), "auroc": auroc(scores, failed).to_dict()}
    pooled = {f"{s}-{k}": rq1([r for r in records if r.source == s and r.kind == k]) for s, k in certs}
    differences = []
    if {"oracle", "rl"} <= {r.source for r in records}:
        for env, agent, kind in sorted({(r.env, r.agent, r.kind) for r in records}):
            by_rep = {(r.source, r.repetition): r.test_violation_pct for r in records
                      if (r.env, r.agent, r.kind) == (env, agent, kind)}
            reps = sorted({rep for _, rep in by_rep})
            a = [by_rep.get(("oracle", rep), math.nan) for rep in reps]
            b = [by_rep.get(("rl", rep), math.nan) for rep in reps]
            differences.append({"env": env, "agent": agent, "kind": kind,
                                "oracle_minus_rl": paired_difference(a, b, seed=seed,
                                                                     n_resamples=cfg.resamples).to_dict()})
    return {"confidence": 0.95, "bootstrap": {"method": "BCa (means), percentile (correlations)",
                                              "seed": seed, "resamples": cfg.resamples},
            "per_agent": per_agent, "per_env": per_env, "pooled": pooled, "oracle_minus_rl": differences}
