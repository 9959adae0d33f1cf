"""The paper's evaluation protocol (section 4) in one call: ``run_benchmark(config) -> BenchmarkResult``.

For every environment, agent, certificate source (``oracle``: trained on oracle
trajectories of the training tasks, the environment's default certificate;
``rl``: trained on the agent's own solving training-task trajectories, the
paper's "RL-trained" one), certificate kind (``structured-mlp``, ``paper-lstm``,
...) and repetition, one *shard* checks the agent's rollouts on all tasks against
that certificate and records the Figure 2 numbers (test violation %, test tasks
passed and solved, solved trajectories, the star, the certificate's training
violations, epochs and seconds, certified trajectories where the checker reports
them). A repetition varies the oracle's planning seed (which also seeds the
oracle-trained certificate's training), the RL-trained certificate's training
seed and the rollout start states (``repetition_seeds``); agent training seeds
are a separate, offline choice (``certify train-agent --seed``).

Work runs in two phases of independent units, each a pure function of its
arguments and its seeds (so every backend gives the same numbers):

1. ``OracleUnit`` (env, kind, repetition): plans the oracle and trains the
   oracle-trained certificate (``certify.evaluation.oracle_certificate``, cached
   under ``OUT/oracle/``);
2. ``AgentUnit`` (env, agent, repetition): rolls the agent out once and writes one
   shard per (source, kind) still missing.

Files under ``out_dir``::

    benchmark.json     config, records, statistics with intervals, provenance
    runs.parquet       one row per env x agent x certificate source and kind x repetition
    summary.md         the tables and figures
    figures/           fig2_ENV (Figure 2/3 with 95 % intervals), values_ENV and loss_ENV
                       (Figures 4-6), rq1_ENV and rq1_all (violation % against test success)
    shards/ENV/AGENT/SOURCE-KIND/rep-RR.json     one record each, written atomically
    runs/ENV/AGENT/rep-RR/trajectories.npz       the rollouts of that repetition
    runs/ENV/AGENT/rep-RR/SOURCE-KIND/           that check's report.json, counterexamples, plots (rep 0)
    oracle/ENV/rep-RR/                           oracle trajectories and certificates

A rerun with the same arguments skips every shard whose file records the same
fingerprint (the arguments that decide its numbers); an interrupted run loses at
most the shards in flight (``BenchmarkInterrupted`` says how many). Backends:
``local`` (a process pool of ``jobs`` workers; in-process for one) and ``ray``
(Ray tasks on ``ray_address``, else a local instance; the output folder must be
on a file system the workers share).

Modules, by role (each imports only those above it)::

    config      BenchmarkConfig, presets, certificate kinds, repetition_seeds
    agents      which agents run on which env (plan_agents)
    records     Record (one shard), its file, BenchmarkResult
    shard       the work units and what runs one (run_oracle_unit, run_agent_unit)
    plan        the shards a config asks for, their fingerprints, the units for the missing ones
    backends    local process pool / in-process, Ray
    aggregate   the statistics tables (compute_statistics)
    tables      the statistics as text (summary.md's table, the CLI's, RQ1 / AUROC lines)
    figures     Figures 2-6 and RQ1
    outputs     benchmark.json, runs.parquet, summary.md
    run         run_benchmark
"""

from certify.benchmark.agents import AgentEntry, default_agents, plan_agents, resolve_spec
from certify.benchmark.aggregate import SUMMARIZED, compute_statistics
from certify.benchmark.backends import Backend
from certify.benchmark.config import ENVS, FULL, QUICK, SOURCES, BenchmarkConfig, Notify, repetition_seeds, split_kind
from certify.benchmark.figures import (
    PAPER_FIGURE,
    draw_figures,
    figure_bars,
    figure_rq1,
    pick_agent,
    plot_values,
)
from certify.benchmark.outputs import write_outputs, write_parquet, write_summary_md
from certify.benchmark.plan import Shard, plan_shards
from certify.benchmark.records import BenchmarkResult, Record
from certify.benchmark.run import BenchmarkInterrupted, run_benchmark
from certify.benchmark.shard import AgentUnit, OracleUnit, run_agent_unit, run_oracle_unit
from certify.benchmark.tables import (
    CLI_COLUMNS,
    SUMMARY_COLUMNS,
    auroc_line,
    iter_env_tables,
    rq1_line,
    summary_rows,
)

__all__ = ["CLI_COLUMNS", "ENVS", "FULL", "PAPER_FIGURE", "QUICK", "SOURCES", "SUMMARIZED", "SUMMARY_COLUMNS",
           "AgentEntry", "AgentUnit", "Backend", "BenchmarkConfig", "BenchmarkInterrupted", "BenchmarkResult", "Notify",
           "OracleUnit", "Record", "Shard", "auroc_line", "compute_statistics", "default_agents", "draw_figures",
           "figure_bars", "figure_rq1", "iter_env_tables", "pick_agent", "plan_agents", "plan_shards", "plot_values",
           "repetition_seeds", "resolve_spec", "rq1_line", "run_agent_unit", "run_benchmark", "run_oracle_unit",
           "split_kind", "summary_rows", "write_outputs", "write_parquet", "write_summary_md"]
