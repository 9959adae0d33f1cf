"""The statistics as text: summary.md's per-agent table, the CLI's shorter one and the RQ1 / AUROC lines."""

from __future__ import annotations

from collections.abc import Iterable

from certify.benchmark.records import BenchmarkResult


def fmt_estimate(est: dict, digits: int = 2, scale: float = 1.0) -> str:
    """``value [low, high]`` (scaled), ``value`` without an interval, ``n/a`` without a value."""
    v = est.get("value")
    if v is None:
        return "n/a"
    if est.get("low") is None:
        return f"{scale * v:.{digits}f}"
    return f"{scale * v:.{digits}f} [{scale * est['low']:.{digits}f}, {scale * est['high']:.{digits}f}]"


SUMMARY_COLUMNS = ["agent", "certificate", "test violation %", "test tasks passed", "test tasks solved",
                   "test trajectories solved %", "certified test trajectories", "training violations"]
"""The columns of ``summary_rows`` (summary.md's per-agent table)."""


def summary_rows(stats: dict, env: str) -> list[list[str]]:
    """The per-agent table of one env (also what the CLI prints)."""
    rows = []
    for r in stats["per_agent"]:
        if r["env"] != env:
            continue
        certified = r["test_certified"]
        rows.append([r["agent"] + ("*" if r["star"] else ""), f"{r['source']}-{r['kind']}",
                     fmt_estimate(r["test_violation_pct"]),
                     f"{fmt_estimate(r['test_tasks_passed'], 1)} / {r['test_tasks']}",
                     f"{fmt_estimate(r['test_tasks_solved'], 1)} / {r['test_tasks']}",
                     fmt_estimate(r["test_success"], 1, 100.0),
                     "n/a" if certified["value"] is None else fmt_estimate(certified, 1),
                     fmt_estimate(r["certificate_training_violations"], 1)])
    return rows


def why_suffix(est: dict) -> str:
    """`` (reason)`` where the estimate records why it is missing or partial, else empty."""
    return f" ({est['reason']})" if est.get("reason") else ""


def rq1_line(rq1: dict) -> str:
    """``Spearman rho = v [lo, hi] (p = ..), Kendall tau = ...`` over the runs, or why not."""
    parts = []
    for method, sym in (("spearman", "Spearman rho"), ("kendall", "Kendall tau")):
        c = rq1[method]
        if c["value"] is None:
            parts.append(f"{sym} n/a ({c['reason']})")
        else:
            p = f", p = {c['pvalue']:.2g}" if c.get("pvalue") is not None else ""
            parts.append(f"{sym} = {fmt_estimate(c)}{p}" + why_suffix(c))
    return f"RQ1 over {rq1['points']} runs: " + "; ".join(parts)


def auroc_line(est: dict) -> str:
    """``AUROC (n trajectories, p = ..)``, or why not."""
    if est["value"] is None:
        return f"n/a ({est['reason']})"
    return f"{est['value']:.2f} ({est['n']} trajectories, p = {est['pvalue']:.2g})"


CLI_COLUMNS = ["agent", "cert", "viol %", "95% CI", "passed", "solved", "succ %"]
"""The CLI's shorter table (summary.md has every column, with intervals everywhere)."""


def iter_env_tables(result: BenchmarkResult) -> Iterable[tuple[str, list[list[str]], list[str]]]:
    """Per env: its name, the CLI table's rows (``CLI_COLUMNS``) and its RQ1 / AUROC lines."""
    one_kind = len(result.config.certificate_kinds) == 1
    for env in result.config.envs:
        rows = []
        for r in result.statistics["per_agent"]:
            if r["env"] != env:
                continue
            cert = r["source"] if one_kind else f"{r['source']}-{r['kind']}"
            n = r["test_tasks"]
            v = r["test_violation_pct"]
            ci = "" if v["low"] is None else f"[{v['low']:.1f}, {v['high']:.1f}]"
            rows.append([r["agent"] + ("*" if r["star"] else ""), cert, fmt_estimate({"value": v["value"]}, 1), ci,
                         f"{fmt_estimate({'value': r['test_tasks_passed']['value']}, 1)}/{n}",
                         f"{fmt_estimate({'value': r['test_tasks_solved']['value']}, 1)}/{n}",
                         fmt_estimate({"value": r["test_success"]["value"]}, 0, 100.0)])
        lines = [f"{cert}: {rq1_line(s['rq1'])}; AUROC {auroc_line(s['auroc'])}"
                 for cert, s in result.statistics["per_env"][env].items()]
        yield env, rows, lines
