"""Which agents a benchmark checks on which env: ``plan_agents`` loads each spec once per env it fits."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from certify.benchmark.config import BenchmarkConfig, Notify
from certify.errors import CertifyError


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
