"""Agents certify evaluates: SB3 zips (loaded safely), Python callables, planners as oracles, scripted policies.

``load_agent(spec, model, trust=False, deterministic=True)`` is the one entry point
(``certify.agents.loader`` lists the spec forms); every agent has ``name``,
``describe()`` and ``rollout(model, task_indices, episodes, seed, starts=None)``.
"""

from certify.agents.base import Agent, AgentSpaceError, PolicyAgent
from certify.agents.loader import load_agent
from certify.agents.sb3 import AgentLoadError

__all__ = ["Agent", "AgentLoadError", "AgentSpaceError", "PolicyAgent", "load_agent"]
