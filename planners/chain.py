"""Planner chaining: a sampling planner finds a feasible plan, trajectory optimization refines it.

``ChainedPlanner`` runs OMPL's kinodynamic RRT, then the CasADi multiple-shooting
NLP warm-started from RRT's replayed trajectory (same step count). The refined
plan (smooth, minimum-effort) is preferred; if the NLP fails or its replay does not
verify, the RRT plan (already verified) is returned. Both candidates go through
``Planner.plan``'s replay verification.
"""

from __future__ import annotations

import time

import numpy as np

from certify.envs.base import EnvModel
from certify.errors import UnknownSettingError
from certify.tasks import ReachTask
from planners.adapter import PlanningAdapter, adapter_for
from planners.base import Candidate, Planner, SearchOutcome, verify_plan
from planners.kinodynamic import KinodynamicSettings, OmplPlanner
from planners.trajopt import CasadiPlanner, TrajOptSettings


class ChainedPlanner(Planner):
    """OMPL RRT followed by CasADi refinement ("ompl+casadi").

    Settings are those of both planners; a name both use is an error, there is none today.
    """

    name = "ompl+casadi"

    def __init__(self, model: EnvModel, adapter: PlanningAdapter | None = None, **settings):
        adapter = adapter or adapter_for(model)
        ompl_keys = set(KinodynamicSettings.__dataclass_fields__)
        casadi_keys = set(TrajOptSettings.__dataclass_fields__)
        unknown = sorted(set(settings) - ompl_keys - casadi_keys)
        if unknown:
            known = ", ".join(sorted(ompl_keys | casadi_keys))
            raise UnknownSettingError(f"unknown planner setting(s) {', '.join(unknown)}; known: {known}")
        self.first = OmplPlanner(model, adapter, **{k: v for k, v in settings.items() if k in ompl_keys})
        self.refine = CasadiPlanner(model, adapter, **{k: v for k, v in settings.items() if k in casadi_keys})
        super().__init__(model, {"ompl": self.first.settings_dict(), "casadi": self.refine.settings_dict()})
        self.adapter = adapter

    def _search(self, start: np.ndarray, task: ReachTask, seed: int) -> SearchOutcome:
        t0 = time.perf_counter()
        found = self.first._search(start, task, seed)
        info = {"ompl": found.info, "ompl_time_s": time.perf_counter() - t0}
        if not found.candidates:
            return SearchOutcome([], f"ompl: {found.reason}", info)
        rough = found.candidates[0]
        check = verify_plan(self.model, start, rough.actions, task)
        if not check.ok:
            return SearchOutcome([], f"ompl plan failed replay: {check.reason}", info)
        traj = check.trajectory
        t1 = time.perf_counter()
        refined = self.refine.search_from(start, task, traj.n_transitions, traj.actions, "ompl")
        info.update({"casadi": refined.info, "casadi_time_s": time.perf_counter() - t1})
        candidates = [Candidate(c.actions, {**c.info, "stage": "casadi"}) for c in refined.candidates]
        candidates.append(Candidate(traj.actions, {"stage": "ompl", "casadi_reason": refined.reason}))
        return SearchOutcome(candidates, "", info)
