"""certify: certificate-guided evaluation of RL generalization on inductive reachability task families.

Importing certify registers its gymnasium environments (``certify/Parking-v0``, ...).
Heavy parts (torch certificates, planners, verifiers) are imported only when used.
"""

from certify.envs import make_model, register_envs
from certify.tasks import BoxRegion, ReachTask, TaskFamily, UniformBox, parse_task_range, start_states
from certify.trajectories import Trajectory, TrajectorySet

__version__ = "0.1.0"

register_envs()

__all__ = [
    "BoxRegion",
    "ReachTask",
    "TaskFamily",
    "Trajectory",
    "TrajectorySet",
    "UniformBox",
    "make_model",
    "parse_task_range",
    "register_envs",
    "start_states",
    "__version__",
]
