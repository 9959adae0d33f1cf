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
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import sys
import time
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from certify.errors import CertifyError

__all__ = ["AgentUnit", "BenchmarkConfig", "BenchmarkInterrupted", "BenchmarkResult", "OracleUnit", "Record",
           "SOURCES", "default_agents", "repetition_seeds", "run_benchmark"]

SOURCES = ("oracle", "rl")
"""Certificate sources: oracle-trained (the default certificate) and RL-trained (the agent's own)."""
ENVS = ("parking", "reacher", "fetch")
"""What ``--env all`` means."""
QUICK = {"repetitions": 3, "episodes": 2, "oracle_episodes": 2}
"""``--quick``: fewer repetitions and episodes (each still overridable)."""
FULL = {"repetitions": 10, "episodes": 5, "oracle_episodes": 4}
"""The defaults: the paper's 10 repetitions."""

Notify = Callable[[str], None]


class BenchmarkInterrupted(CertifyError):
    """The run was interrupted (Ctrl-C); finished shards are kept and a rerun resumes."""

    def __init__(self, done: int, lost: int, total: int, out_dir: Path):
        self.done, self.lost, self.total = done, lost, total
        super().__init__(f"interrupted: {done} of {total} shards finished and kept under {out_dir}/shards; "
                         f"{lost} unit(s) in flight were lost; rerun the same command to resume")


# --- configuration ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BenchmarkConfig:
    """What ``run_benchmark`` runs. ``None`` fields take the ``FULL`` (or, with ``quick``, ``QUICK``) values.

    Attributes:
        out_dir: where everything is written.
        envs: environment names ("all" expands to ``ENVS``).
        agents: agent specs (``certify.agents.load_agent`` forms, or ``shipped:NAME``); empty: each env's
            ``default_agents``. A spec is used on every env it fits (spaces, or the env its zip names).
        repetitions, episodes, oracle_episodes: repetitions; rollouts per task; oracle plans per training task.
        certificate_kinds: "PARAM-NETWORK" kinds (structured-mlp, structured-lstm, paper-mlp, paper-lstm).
        sources: certificate sources (``SOURCES``).
        tasks: task range rolled out on each env (e.g. "0-7"; indices past an env's family are dropped);
            default: all tasks.
        planner: the oracle planner.
        threshold: a test task passes at at most this violation %.
        absorbing: count an episode ended by a constraint violation as one more violation (``check --absorbing``).
        seed: the base seed of ``repetition_seeds``.
        quick: the ``QUICK`` preset.
        backend, jobs, ray_address: how units run (see the module docstring).
        plots: draw each check's plots in repetition 0 and the benchmark's figures.
        resamples: bootstrap resamples of a mean.
    """

    out_dir: Path
    envs: tuple[str, ...] = ("parking",)
    agents: tuple[str, ...] = ()
    repetitions: int | None = None
    episodes: int | None = None
    oracle_episodes: int | None = None
    certificate_kinds: tuple[str, ...] = ("structured-mlp",)
    sources: tuple[str, ...] = SOURCES
    tasks: str | None = None
    planner: str = "casadi"
    threshold: float = 10.0
    absorbing: bool = False
    seed: int = 0
    quick: bool = False
    backend: str = "local"
    jobs: int = 1
    ray_address: str | None = None
    plots: bool = True
    resamples: int = 9999

    def resolved(self) -> BenchmarkConfig:
        """The config with presets filled in, "all" expanded and names checked (``CertifyError`` otherwise)."""
        preset = QUICK if self.quick else FULL
        filled = {k: getattr(self, k) if getattr(self, k) is not None else v for k, v in preset.items()}
        envs = tuple(dict.fromkeys(e for name in self.envs for e in (ENVS if name == "all" else (name,))))
        cfg = replace(self, out_dir=Path(self.out_dir).resolve(), envs=envs, **filled)
        if not envs:
            raise CertifyError("no environment to benchmark")
        for name in ("repetitions", "episodes", "oracle_episodes", "jobs"):
            if getattr(cfg, name) < 1:
                raise CertifyError(f"{name} must be at least 1, got {getattr(cfg, name)}")
        if cfg.backend not in ("local", "ray"):
            raise CertifyError(f"unknown backend {cfg.backend!r}; choose local or ray")
        bad = [s for s in cfg.sources if s not in SOURCES]
        if bad or not cfg.sources:
            raise CertifyError(f"unknown certificate source(s) {bad}; choose from {', '.join(SOURCES)}")
        for kind in cfg.certificate_kinds:
            split_kind(kind)
        if not cfg.certificate_kinds:
            raise CertifyError("no certificate kind given")
        return cfg

    def fingerprint_fields(self) -> dict:
        """The fields that decide a shard's numbers (not where or how it runs)."""
        return {"episodes": self.episodes, "oracle_episodes": self.oracle_episodes, "tasks": self.tasks,
                "planner": self.planner, "threshold": self.threshold, "absorbing": self.absorbing,
                "seed": self.seed}


def split_kind(kind: str) -> tuple[str, str]:
    """"structured-mlp" -> ("structured", "mlp"); ``CertifyError`` naming the choices otherwise."""
    param, sep, network = kind.partition("-")
    if not sep or param not in ("structured", "paper") or network not in ("mlp", "lstm"):
        raise CertifyError(f"unknown certificate kind {kind!r}; choose PARAM-NETWORK with PARAM structured or paper "
                           "and NETWORK mlp or lstm (e.g. structured-mlp)")
    return param, network


def repetition_seeds(seed: int, repetition: int) -> dict[str, int]:
    """The seeds of one repetition: oracle planning (and its certificate's training), RL-trained certificate
    training, rollout starts; drawn from ``numpy.random.SeedSequence([seed, repetition])`` so that repetitions
    and the three uses are independent streams."""
    oracle, certificate, rollout = np.random.SeedSequence([int(seed), int(repetition)]).generate_state(3)
    return {"oracle": int(oracle), "certificate": int(certificate), "rollout": int(rollout)}


def _hash(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


# --- agents ----------------------------------------------------------------------------------------------------


def default_agents(env: str) -> list[str]:
    """The agents benchmarked on ``env`` when none are given: its shipped agents, then its scripted baselines."""
    from certify.evaluation import shipped_agents
    from certify.policies import scripted_names

    return [str(p) for p in shipped_agents(env)] + [f"scripted:{n}" for n in scripted_names(env)]


def resolve_spec(spec: str) -> str:
    """``shipped:NAME`` -> the shipped zip's path (``certify.agents.shipped.resolve``); other specs unchanged."""
    from certify.agents.shipped import resolve

    return resolve(spec)


@dataclass(frozen=True)
class AgentEntry:
    """One agent on one env: its folder name, the spec workers load, what reports record of it."""

    env: str
    name: str
    spec: str
    description: dict
    sha256: str | None


def _zip_env(spec: str) -> str | None:
    """The env a certify-trained zip names in its certify.json (None: not one, or it names none)."""
    from certify.agents.shipped import read_member

    if not spec.lower().endswith(".zip") or not Path(spec).is_file():
        return None
    return ((read_member(spec) or {}).get("training") or {}).get("env")


def plan_agents(cfg: BenchmarkConfig, notify: Notify | None = None) -> list[AgentEntry]:
    """Load every agent on every env it belongs to (refusing what fits none), with unique folder names per env."""
    from certify.agents import AgentSpaceError, load_agent
    from certify.envs import make_model
    from certify.reports import safe_name

    # files by absolute path: workers (a process pool, Ray) may start in another folder
    given = [str(Path(p).resolve()) if Path(p).is_file() else p for p in (resolve_spec(s) for s in cfg.agents)]
    dup = sorted({s for s in given if given.count(s) > 1})
    if dup:
        raise CertifyError(f"--agent given twice: {', '.join(dup)}")
    entries: list[AgentEntry] = []
    used: set[str] = set()
    for env in cfg.envs:
        model = make_model(env)
        taken: set[str] = set()
        for spec in given or default_agents(env):
            named = _zip_env(spec)
            if named is not None and named != env:
                continue  # a zip trained on another env
            try:
                agent = load_agent(spec, model)
            except AgentSpaceError:
                if len(cfg.envs) == 1:
                    raise
                continue
            info = agent.describe()
            if agent.warnings and notify:
                for w in agent.warnings:
                    notify(f"{env}: {w}")
            entries.append(AgentEntry(env, safe_name(agent.name, taken), spec, info, info.get("sha256")))
            used.add(spec)
    unused = [s for s in given if s not in used]
    if unused:
        raise CertifyError(f"agent(s) {', '.join(unused)} fit none of the environments {', '.join(cfg.envs)}")
    return entries


# --- records ---------------------------------------------------------------------------------------------------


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


def _shard_path(out: Path, env: str, agent: str, source: str, kind: str, rep: int) -> Path:
    return out / "shards" / env / agent / f"{source}-{kind}" / f"rep-{rep:02d}.json"


def _read_shard(path: Path, fingerprint: str) -> Record | None:
    """The shard's record if its file exists, parses and has ``fingerprint``; else None (to be recomputed)."""
    try:
        doc = json.loads(path.read_text())
        if doc.get("fingerprint") != fingerprint:
            return None
        return Record(**{k: doc[k] for k in Record.__dataclass_fields__ if k in doc})
    except (OSError, ValueError, TypeError):
        return None


# --- units -----------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OracleUnit:
    """Plan the oracle and train the oracle-trained certificate of (env, kind, repetition)."""

    env: str
    kind: str
    repetition: int
    seeds: dict
    oracle_episodes: int
    planner: str
    out_dir: str


@dataclass(frozen=True)
class AgentUnit:
    """Roll one agent out in one repetition and write its missing shards (``jobs``: (source, kind, fingerprint))."""

    entry: AgentEntry
    repetition: int
    seeds: dict
    jobs: tuple[tuple[str, str, str], ...]
    oracle: dict
    """kind -> (certificate path) of this env and repetition, for the oracle-source jobs."""
    tasks: tuple[int, ...]
    episodes: int
    threshold: float
    absorbing: bool
    plots: bool
    out_dir: str


def _oracle_config(unit: OracleUnit):
    from certify.evaluation import OracleCertificateConfig

    param, network = split_kind(unit.kind)
    return OracleCertificateConfig(planner=unit.planner, episodes=unit.oracle_episodes, seed=unit.seeds["oracle"],
                                   network=network, param=param)


def _oracle_dir(out: Path, env: str, rep: int) -> Path:
    return out / "oracle" / env / f"rep-{rep:02d}"


def run_oracle_unit(unit: OracleUnit) -> dict:
    """Phase 1: the oracle-trained certificate (cached in its folder); returns its path and training log."""
    from certify.envs import make_model
    from certify.evaluation import oracle_certificate

    _one_thread()
    model = make_model(unit.env)
    bundle = oracle_certificate(model, _oracle_config(unit), cache_dir=_oracle_dir(Path(unit.out_dir), unit.env,
                                                                                   unit.repetition))
    return {"env": unit.env, "kind": unit.kind, "repetition": unit.repetition, "path": str(bundle.path)}


def _one_thread() -> None:
    """One torch thread in every worker: the numbers must not depend on the backend or the machine's cores."""
    import torch

    torch.set_num_threads(1)


def _certified(run, test: np.ndarray) -> int | None:
    """Certified test trajectories, where the check reports per-trajectory verdicts (else None)."""
    summary = (run.report.get("summary") or {}).get("test") or {}
    if isinstance(summary.get("certified"), (int, np.integer)):
        return int(summary["certified"])
    flags = getattr(run.result, "certified", None)
    if flags is not None and np.shape(flags) == test.shape:
        return int(np.asarray(flags, dtype=bool)[test].sum())
    return None


def _log_of(cert) -> dict:
    return dict((getattr(cert, "training", None) or {}).get("log") or {})


def run_agent_unit(unit: AgentUnit) -> list[dict]:
    """Phase 2: roll the agent out, check it against each certificate asked for, write one shard per check."""
    from certify.agents import load_agent
    from certify.certificates import certificate_sha256
    from certify.envs import make_model
    from certify.evaluation import agent_certificate, check_trajectories, load_certificate_file, solved_all_training
    from certify.reports import write_json

    _one_thread()
    e, rep, out = unit.entry, unit.repetition, Path(unit.out_dir)
    model = make_model(e.env)
    family = model.family()
    base = out / "runs" / e.env / e.name / f"rep-{rep:02d}"
    t0 = time.perf_counter()
    agent = load_agent(e.spec, model)
    ts = agent.rollout(model, list(unit.tasks), episodes=unit.episodes, seed=unit.seeds["rollout"])
    ts.save(base / "trajectories.npz")
    rollout_seconds = time.perf_counter() - t0
    train_sel = ts.task_index < family.n_train
    test = ~train_sel
    trained_ok = solved_all_training(ts, family.n_train)
    written = []
    for source, kind, fingerprint in unit.jobs:
        t1 = time.perf_counter()
        param, network = split_kind(kind)
        folder = base / f"{source}-{kind}"
        if source == "oracle":
            cert_path = Path(unit.oracle[kind])
            cert = load_certificate_file(cert_path)
        else:
            bundle = agent_certificate(ts, model, base / f"rl-{kind}.pt", network=network, param=param,
                                       seed=unit.seeds["certificate"])
            cert, cert_path = (None, None) if bundle is None else (bundle.certificate, bundle.path)
        common = dict(env=e.env, agent=e.name, agent_spec=e.spec, agent_sha256=e.sha256, source=source, kind=kind,
                      repetition=rep, seed_oracle=unit.seeds["oracle"], seed_certificate=unit.seeds["certificate"],
                      seed_rollout=unit.seeds["rollout"], test_trajectories=int(test.sum()),
                      test_trajectories_solved=int(ts.solved[test].sum()), train_trajectories=int(train_sel.sum()),
                      train_trajectories_solved=int(ts.solved[train_sel].sum()), solved_all_training=trained_ok,
                      fingerprint=fingerprint)
        if cert is None:
            test_tasks = sorted({int(i) for i in ts.task_index[test]})
            solved_tasks = sum(bool(ts.solved[ts.task_index == i].all()) for i in test_tasks)
            record = Record(**common, status="no-certificate", test_tasks=len(test_tasks), test_tasks_passed=0,
                            test_tasks_solved=solved_tasks, test_violations=0, test_transitions=0,
                            test_violation_pct=math.nan, test_certified=None, train_violation_pct=math.nan,
                            certificate_training_violations=None, certificate_epochs=None,
                            certificate_seconds=None, certificate_converged=None, certificate_final_loss=None,
                            certificate_sha256=None, check_dir=None, seconds=time.perf_counter() - t1)
        else:
            run = check_trajectories(ts, cert, folder, threshold=unit.threshold, agent=e.name,
                                     certificate_path=cert_path, seeds=unit.seeds,
                                     unsafe=model.violates if unit.absorbing else None,
                                     plots=unit.plots and rep == 0,
                                     inputs={"certificate": cert_path, **({"agent": Path(e.spec)}
                                                                         if Path(e.spec).is_file() else {})},
                                     extra={"agent_description": e.description,
                                            "certificate_label": f"{source}-{kind}", "repetition": rep})
            tasks = [t for t in run.result.tasks if t.split == "test"]
            totals = run.report["summary"]["test"]
            log = _log_of(cert)
            pct = run.result.trajectory_violation_pct
            record = Record(
                **common, status="ok", test_tasks=len(tasks), test_tasks_passed=sum(t.passed for t in tasks),
                test_tasks_solved=sum(t.solved == t.trajectories for t in tasks),
                test_violations=int(totals["violations"]), test_transitions=int(totals["transitions"]),
                test_violation_pct=float(totals["violation_pct"]), test_certified=_certified(run, test),
                train_violation_pct=float(run.report["summary"]["train"]["violation_pct"]),
                certificate_training_violations=log.get("violations"), certificate_epochs=log.get("epochs"),
                certificate_seconds=log.get("seconds"), certificate_converged=log.get("converged"),
                certificate_final_loss=(log.get("loss") or [math.nan])[-1],
                certificate_sha256=certificate_sha256(cert_path) if cert_path else None,
                check_dir=str(folder.relative_to(out)), seconds=time.perf_counter() - t1 + rollout_seconds,
                loss=[float(v) for v in log.get("loss") or []],
                trajectories={"task_index": ts.task_index[test].tolist(), "solved": ts.solved[test].tolist(),
                              "violation_pct": pct[test].tolist()})
        write_json(_shard_path(out, e.env, e.name, source, kind, rep), asdict(record))
        written.append(asdict(record))
        rollout_seconds = 0.0  # the rollout is counted once, in the unit's first shard
    return written


# --- backends --------------------------------------------------------------------------------------------------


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
                    path = os.pathsep.join(p for p in [str(Path(__file__).resolve().parents[1]), *sys.path] if p)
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


# --- the run ---------------------------------------------------------------------------------------------------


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


def _tasks_of(cfg: BenchmarkConfig, env: str) -> tuple[int, ...]:
    from certify.envs import make_model
    from certify.tasks import parse_task_range

    family = make_model(env).family()
    if cfg.tasks is None:
        return tuple(range(family.n_tasks))
    try:
        picked = tuple(i for i in parse_task_range(cfg.tasks) if i < family.n_tasks)
    except ValueError as e:
        raise CertifyError(f"--tasks: {e}") from None
    if not any(i >= family.n_train for i in picked):
        raise CertifyError(f"--tasks {cfg.tasks}: no test task of {env} (its test tasks are "
                           f"{family.n_train}..{family.n_tasks - 1})")
    return picked


def run_benchmark(config: BenchmarkConfig, notify: Notify | None = None) -> BenchmarkResult:
    """Run the protocol (see the module docstring); raises ``BenchmarkInterrupted`` on Ctrl-C."""
    t0 = time.perf_counter()
    cfg = config.resolved()
    out = cfg.out_dir
    out.mkdir(parents=True, exist_ok=True)
    say = notify or (lambda _m: None)
    entries = plan_agents(cfg, notify)
    tasks = {env: _tasks_of(cfg, env) for env in cfg.envs}
    common = cfg.fingerprint_fields()

    # which shards exist already (same fingerprint), which units are needed
    expected: list[tuple[AgentEntry, str, str, int, str]] = []
    for e in entries:
        for rep in range(cfg.repetitions):
            for source in cfg.sources:
                for kind in cfg.certificate_kinds:
                    fp = _hash({**common, "env": e.env, "tasks": tasks[e.env], "agent": e.spec, "sha256": e.sha256,
                                "source": source, "kind": kind, "repetition": rep})
                    expected.append((e, source, kind, rep, fp))
    found = {(e.env, e.name, s, k, r): _read_shard(_shard_path(out, e.env, e.name, s, k, r), fp)
             for e, s, k, r, fp in expected}
    missing = [x for x in expected if found[(x[0].env, x[0].name, x[1], x[2], x[3])] is None]
    skipped = len(expected) - len(missing)
    if skipped:
        say(f"resuming: {skipped} of {len(expected)} shards already finished under {out}/shards")

    oracle_units = sorted({(e.env, k, r) for e, s, k, r, _ in missing if s == "oracle"})
    o_units = [OracleUnit(env, k, r, repetition_seeds(cfg.seed, r), cfg.oracle_episodes, cfg.planner, str(out))
               for env, k, r in oracle_units]
    by_unit: dict[tuple[str, str, int], list] = defaultdict(list)
    entry_of = {(e.env, e.name): e for e in entries}
    for e, s, k, r, fp in missing:
        by_unit[(e.env, e.name, r)].append((s, k, fp))

    state = {"done": 0, "in_flight": 0}  # shards written and units running now (the interrupt message)
    try:
        with Backend(cfg) as backend:
            oracle_paths: dict[tuple, str] = {}
            if o_units:
                say(f"phase 1: {len(o_units)} oracle-trained certificate(s) ({cfg.planner}, {cfg.oracle_episodes} "
                    "plan(s) per training task)")
                state["in_flight"] = min(cfg.jobs, len(o_units))
                for res in backend.map(run_oracle_unit, o_units):
                    oracle_paths[(res["env"], res["kind"], res["repetition"])] = res["path"]
            a_units = [AgentUnit(entry_of[(env, name)], r, repetition_seeds(cfg.seed, r), tuple(jobs),
                                 {k: oracle_paths[(env, k, r)] for s, k, _ in jobs if s == "oracle"},
                                 tasks[env], cfg.episodes, cfg.threshold, cfg.absorbing, cfg.plots, str(out))
                       for (env, name, r), jobs in by_unit.items()]
            if a_units:
                say(f"phase 2: {len(a_units)} rollout unit(s) writing {len(missing)} shard(s) "
                    f"({cfg.backend} backend, {cfg.jobs} job(s))")
                state["in_flight"] = min(cfg.jobs, len(a_units))
                for k, rows in enumerate(backend.map(run_agent_unit, a_units), start=1):
                    state["in_flight"] = min(cfg.jobs, len(a_units) - k)
                    state["done"] += len(rows)
                    r0 = rows[0]
                    say(f"[{k}/{len(a_units)}] {r0['env']} {r0['agent']} rep {r0['repetition']}: " + ", ".join(
                        f"{r['source']}-{r['kind']} " + ("no certificate" if r["status"] != "ok"
                                                         else f"{r['test_violation_pct']:.2f} %") for r in rows))
    except KeyboardInterrupt:
        kept = sum(_read_shard(_shard_path(out, e.env, e.name, s, k, r), fp) is not None for e, s, k, r, fp in expected)
        raise BenchmarkInterrupted(kept, state["in_flight"], len(expected), out) from None

    records = []
    for e, s, k, r, fp in expected:
        rec = _read_shard(_shard_path(out, e.env, e.name, s, k, r), fp)
        if rec is None:
            raise CertifyError(f"shard {e.env}/{e.name}/{s}-{k}/rep-{r:02d} is missing after the run")
        records.append(rec)
    stats = compute_statistics(records, cfg)
    files = write_outputs(cfg, entries, records, stats)
    return BenchmarkResult(cfg, records, stats, files, len(missing), skipped, time.perf_counter() - t0)


# --- statistics ------------------------------------------------------------------------------------------------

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


# --- outputs ---------------------------------------------------------------------------------------------------


def write_outputs(cfg: BenchmarkConfig, entries: Sequence[AgentEntry], records: Sequence[Record],
                  stats: dict) -> list[Path]:
    """benchmark.json, runs.parquet, summary.md and the figures under ``cfg.out_dir``."""
    from certify.reports import provenance, write_json

    out = cfg.out_dir
    inputs = {f"{e.env}/{e.name}": Path(e.spec) for e in entries if Path(e.spec).is_file()}
    seeds = {"base": cfg.seed, "repetitions": {r: repetition_seeds(cfg.seed, r) for r in range(cfg.repetitions)}}
    doc = {
        "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(cfg).items()},
        "agents": [asdict(e) for e in entries],
        "records": [r.row() for r in records],
        "statistics": stats,
        "provenance": provenance(seeds=seeds, inputs=inputs),
    }
    files = [write_json(out / "benchmark.json", doc), write_parquet(out / "runs.parquet", records)]
    figures = draw_figures(cfg, records, stats) if cfg.plots else {}
    files += [p for paths in figures.values() for p in paths]
    files.append(write_summary_md(out / "summary.md", cfg, stats, figures))
    return files


def write_parquet(path: Path, records: Sequence[Record]) -> Path:
    """runs.parquet: one row per record (``Record.row``), atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from certify.files import atomic_path

    table = pa.Table.from_pylist([r.row() for r in records])
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return path


def _err(est: dict) -> tuple[float, float]:
    """Asymmetric error bar lengths of an estimate (0 where it has no interval)."""
    v, lo, hi = est.get("value"), est.get("low"), est.get("high")
    if v is None or lo is None or hi is None:
        return 0.0, 0.0
    return max(v - lo, 0.0), max(hi - v, 0.0)


def figure_bars(rows: Sequence[dict], stem: Path, threshold: float, title: str) -> list[Path]:
    """Figure 2/3: mean test violation % per agent and certificate, 95 % intervals, passed/tasks and the star."""
    from certify.plots import pyplot, save_figure

    plt = pyplot()
    agents = list(dict.fromkeys(r["agent"] for r in rows))
    certs = list(dict.fromkeys(f"{r['source']}-{r['kind']}" for r in rows))
    width = 0.8 / max(len(certs), 1)
    fig, ax = plt.subplots(figsize=(max(5.0, 1.7 * len(agents) + 1.5), 4.2))
    colors = {"oracle": ["tab:blue", "tab:cyan", "navy"], "rl": ["tab:orange", "gold", "tab:red"]}
    top = threshold
    for c, cert in enumerate(certs):
        source = cert.split("-", 1)[0]
        color = colors.get(source, ["tab:gray"])[c // 2 % 3]
        labelled = False
        for a, agent in enumerate(agents):
            row = next((r for r in rows if r["agent"] == agent and f"{r['source']}-{r['kind']}" == cert), None)
            if row is None or row["test_violation_pct"]["value"] is None:
                continue
            v = row["test_violation_pct"]["value"]
            lo, hi = _err(row["test_violation_pct"])
            x = a + (c - (len(certs) - 1) / 2) * width
            ax.bar(x, v, width=width * 0.95, color=color, label=None if labelled else cert,
                   yerr=[[lo], [hi]], capsize=3, error_kw={"lw": 0.8})
            labelled = True
            star = "*" if row["star"] else ""
            passed = row["test_tasks_passed"]["value"]
            ax.text(x, v + hi + 1.0, f"{passed:.1f}/{row['test_tasks']}{star}\n{v:.2f}%", ha="center",
                    va="bottom", fontsize=7)
            top = max(top, v + hi)
    ax.axhline(threshold, color="0.4", ls=":", lw=1, label=f"pass threshold {threshold:g}%")
    ax.set_xticks(range(len(agents)), agents, rotation=15)
    ax.set_ylabel("test violation % (mean, 95 % CI)")
    ax.set_ylim(0, top * 1.3 + 5)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    files = save_figure(fig, stem)
    plt.close(fig)
    return files


def figure_rq1(rows: Sequence[dict], stem: Path, corr: dict, title: str) -> list[Path]:
    """RQ1: each agent's mean test violation % against its mean test success (95 % intervals both ways)."""
    from certify.plots import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8.0 if len(rows) > 6 else 5.5, 4.2))
    for r in rows:
        x, y = r["test_violation_pct"]["value"], r["test_success"]["value"]
        if x is None or y is None:
            continue
        (xl, xh), (yl, yh) = _err(r["test_violation_pct"]), _err(r["test_success"])
        ax.errorbar(x, 100 * y, xerr=[[xl], [xh]], yerr=[[100 * yl], [100 * yh]], fmt="o", capsize=3, ms=5,
                    label=f"{r.get('env_label', '')}{r['agent']}" + ("*" if r["star"] else ""))
    sp = corr["spearman"]
    rho = "n/a" if sp["value"] is None else f"{sp['value']:.2f}"
    ci = "" if sp["low"] is None else f" [{sp['low']:.2f}, {sp['high']:.2f}]"
    kt = corr["kendall"]
    tau = "n/a" if kt["value"] is None else f"{kt['value']:.2f}"
    ax.set_title(f"{title}\nSpearman rho = {rho}{ci}, Kendall tau = {tau} ({corr['points']} runs)", fontsize=9)
    ax.set_xlabel("test violation % (mean, 95 % CI)")
    ax.set_ylabel("test trajectories solved % (mean, 95 % CI)")
    ax.set_ylim(-5, 105)
    if ax.get_legend_handles_labels()[0]:  # beside the axes: the points must stay visible
        ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    fig.tight_layout()
    files = save_figure(fig, stem)
    plt.close(fig)
    return files


PAPER_FIGURE = {"parking": (2, 4), "reacher": (2, 5), "fetch": (3, 6)}
"""The paper's figure numbers of each env's bars and of its certificate-value / loss panels."""


def draw_figures(cfg: BenchmarkConfig, records: Sequence[Record], stats: dict) -> dict[str, list[Path]]:
    """Every figure, by name: fig2_ENV, values_ENV, loss_ENV, rq1_ENV, rq1_all."""
    from certify.envs import env_spec
    from certify.plots import plot_training_loss

    folder = cfg.out_dir / "figures"
    folder.mkdir(parents=True, exist_ok=True)
    figures: dict[str, list[Path]] = {}
    main = f"oracle-{cfg.certificate_kinds[0]}" if "oracle" in cfg.sources else f"rl-{cfg.certificate_kinds[0]}"
    for env in cfg.envs:
        label = env_spec(env).label or env
        rows = [r for r in stats["per_agent"] if r["env"] == env]
        figures[f"fig2_{env}"] = figure_bars(rows, folder / f"fig2_{env}", cfg.threshold,
                                             f"{label}: test-task violations over {cfg.repetitions} repetitions")
        rs = [r for r in rows if f"{r['source']}-{r['kind']}" == main]
        figures[f"rq1_{env}"] = figure_rq1(rs, folder / f"rq1_{env}", stats["per_env"][env][main]["rq1"],
                                           f"{label} ({main} certificate)")
        # Figures 4-6: one agent's certificate values (repetition 0, checked again from its files) and the loss band
        env_records = [r for r in records if r.env == env and f"{r.source}-{r.kind}" == main]
        shown = pick_agent(env_records)
        if shown is not None and shown.check_dir:
            drawn = plot_values(cfg, shown, folder / f"values_{env}", label)
            if drawn:
                figures[f"values_{env}"] = drawn
        losses = _losses(env_records, main)
        if losses:
            figures[f"loss_{env}"] = plot_training_loss(
                losses, folder / f"loss_{env}",
                title=f"{label}: {main} certificate training loss ({len(losses)} repetitions)")
    pooled_rows = [{**r, "env_label": f"{r['env']}:"} for r in stats["per_agent"]
                   if f"{r['source']}-{r['kind']}" == main]
    figures["rq1_all"] = figure_rq1(pooled_rows, folder / "rq1_all", stats["pooled"][main],
                                    f"all environments ({main} certificate)")
    return figures


def pick_agent(records: Sequence[Record]) -> Record | None:
    """The repetition-0 record of the agent Figures 4-6 show: the best generalizing one (the paper shows such
    agents): highest mean test success, then lowest mean test violation %, among agents whose checks ran."""
    ok = [r for r in records if r.status == "ok"]
    if not ok:
        return None
    by_agent: dict[str, list[Record]] = defaultdict(list)
    for r in ok:
        by_agent[r.agent].append(r)

    def rank(agent: str) -> tuple[float, float]:
        rs = by_agent[agent]
        return (-float(np.mean([r.test_success for r in rs])), float(np.mean([r.test_violation_pct for r in rs])))

    best = min(by_agent, key=rank)
    rep0 = [r for r in by_agent[best] if r.repetition == 0]
    return rep0[0] if rep0 else by_agent[best][0]


def plot_values(cfg: BenchmarkConfig, record: Record, stem: Path, label: str) -> list[Path]:
    """Figure 4/5/6 left: the certificate along one check's trajectories, checked again from its saved files."""
    from certify.envs import make_model
    from certify.evaluation import load_certificate_file
    from certify.plots import plot_certificate_values
    from certify.trajectories import TrajectorySet
    from verifiers.empirical import check

    folder = cfg.out_dir / record.check_dir
    try:
        report = json.loads((folder / "report.json").read_text())
        cert = load_certificate_file(report["certificate"]["path"])
        ts = TrajectorySet.load(folder.parent / "trajectories.npz")
    except (OSError, KeyError, ValueError, CertifyError):
        return []
    result = check(cert, ts, cert.family, threshold=cfg.threshold,
                   unsafe=make_model(record.env).violates if cfg.absorbing else None)
    title = (f"{label}: {record.agent}, {record.source}-{record.kind} certificate, repetition {record.repetition}: "
             f"{result.violation_pct:.2f} % violations")
    return plot_certificate_values(result, stem, title=title)


def _losses(records: Sequence[Record], main: str) -> list[list[float]]:
    """One loss curve per repetition: the oracle certificate's (shared by every agent of a repetition), or for
    RL-trained certificates the first agent's."""
    seen, out = set(), []
    first_agent = records[0].agent if records else None
    for r in records:
        if r.repetition in seen or not r.loss or (main.startswith("rl") and r.agent != first_agent):
            continue
        seen.add(r.repetition)
        out.append(r.loss)
    return out


def _fmt(est: dict, digits: int = 2, scale: float = 1.0) -> str:
    v = est.get("value")
    if v is None:
        return "n/a"
    if est.get("low") is None:
        return f"{scale * v:.{digits}f}"
    return f"{scale * v:.{digits}f} [{scale * est['low']:.{digits}f}, {scale * est['high']:.{digits}f}]"


def summary_rows(stats: dict, env: str) -> list[list[str]]:
    """The per-agent table of one env (also what the CLI prints)."""
    rows = []
    for r in stats["per_agent"]:
        if r["env"] != env:
            continue
        certified = r["test_certified"]
        rows.append([r["agent"] + ("*" if r["star"] else ""), f"{r['source']}-{r['kind']}",
                     _fmt(r["test_violation_pct"]), f"{_fmt(r['test_tasks_passed'], 1)} / {r['test_tasks']}",
                     f"{_fmt(r['test_tasks_solved'], 1)} / {r['test_tasks']}",
                     _fmt(r["test_success"], 1, 100.0),
                     "n/a" if certified["value"] is None else _fmt(certified, 1),
                     _fmt(r["certificate_training_violations"], 1)])
    return rows


SUMMARY_COLUMNS = ["agent", "certificate", "test violation %", "test tasks passed", "test tasks solved",
                   "test trajectories solved %", "certified test trajectories", "training violations"]


def write_summary_md(path: Path, cfg: BenchmarkConfig, stats: dict, figures: dict[str, list[Path]]) -> Path:
    """summary.md: per env the table, RQ1 and AUROC, oracle-minus-RL differences, the figures."""
    from certify.envs import env_spec
    from certify.files import atomic_path

    lines = [f"# certify benchmark ({', '.join(cfg.envs)})", "",
             f"{cfg.repetitions} repetitions, {cfg.episodes} episode(s) per task, oracle {cfg.planner} with "
             f"{cfg.oracle_episodes} plan(s) per training task, base seed {cfg.seed}. Means over repetitions with "
             f"95 % bootstrap intervals in brackets. A test task passes at <= {cfg.threshold:g} % violations; "
             "a star marks an agent that failed some training-task episode (the paper's star).", ""]
    for env in cfg.envs:
        label = env_spec(env).label or env
        bars, panels = PAPER_FIGURE.get(env, ("", ""))
        lines += [f"## {label} ({env})", "", "| " + " | ".join(SUMMARY_COLUMNS) + " |",
                  "|" + "---|" * len(SUMMARY_COLUMNS)]
        lines += ["| " + " | ".join(row) + " |" for row in summary_rows(stats, env)]
        lines.append("")
        for cert, s in stats["per_env"][env].items():
            lines.append(f"- {cert}: " + rq1_line(s["rq1"]) + f"; trajectory AUROC of violation % for failure "
                         f"{auroc_line(s['auroc'])}")
        for d in stats["oracle_minus_rl"]:
            if d["env"] == env:
                lines.append(f"- {d['agent']} ({d['kind']}): oracle-trained minus RL-trained violation % "
                             f"{_fmt(d['oracle_minus_rl'])}" + _why(d["oracle_minus_rl"]))
        lines.append("")
        for name, caption in ((f"fig2_{env}", f"Figure {bars} (test-task violations)"),
                              (f"values_{env}", f"Figure {panels} left (certificate values, repetition 0)"),
                              (f"loss_{env}", f"Figure {panels} right (training loss, min-max band)"),
                              (f"rq1_{env}", "RQ1 (violation % against test success)")):
            if name in figures:
                lines += [f"![{caption}]({os.path.relpath(figures[name][0], path.parent)})", ""]
    lines += ["## All environments", ""]
    for cert, s in stats["pooled"].items():
        lines.append(f"- {cert}: " + rq1_line(s))
    lines.append("")
    if "rq1_all" in figures:
        lines += [f"![RQ1 pooled]({os.path.relpath(figures['rq1_all'][0], path.parent)})", ""]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines))
    return path


def _why(est: dict) -> str:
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
            parts.append(f"{sym} = {_fmt(c)}{p}" + _why(c))
    return f"RQ1 over {rq1['points']} runs: " + "; ".join(parts)


def auroc_line(est: dict) -> str:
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
            rows.append([r["agent"] + ("*" if r["star"] else ""), cert, _fmt({"value": v["value"]}, 1), ci,
                         f"{_fmt({'value': r['test_tasks_passed']['value']}, 1)}/{n}",
                         f"{_fmt({'value': r['test_tasks_solved']['value']}, 1)}/{n}",
                         _fmt({"value": r["test_success"]["value"]}, 0, 100.0)])
        lines = [f"{cert}: {rq1_line(s['rq1'])}; AUROC {auroc_line(s['auroc'])}"
                 for cert, s in result.statistics["per_env"][env].items()]
        yield env, rows, lines
