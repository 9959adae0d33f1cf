"""Oracle trajectory generators over an environment's known dynamics (CasADi, OMPL), replay-verified.

``get_planner(name, model, **settings)`` picks a planner by name ("casadi",
"ompl", "ompl+casadi"); ``Planner.plan(start, task, seed)`` returns a
``PlanResult`` whose trajectory, if any, is the replayed one; ``plan_tasks``
plans many (task, episode) pairs into a ``certify.TrajectorySet``. CasADi and
OMPL are imported only when their planner is built. Environment-specific
constraints live in adapters, named by the environments' specs (``EnvSpec.adapter``).
"""

from planners.base import Planner, PlanResult, verify_plan
from planners.registry import EpisodeResult, get_planner, plan_tasks, planner_names

__all__ = ["EpisodeResult", "PlanResult", "Planner", "get_planner", "plan_tasks", "planner_names", "verify_plan"]
