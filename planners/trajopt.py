"""CasADi trajectory optimization: direct multiple shooting with IPOPT over the model's own dynamics.

Decision variables: states X_0..X_N and actions U_0..U_{N-1} of one step each
(the env's dt; the dynamics are ``model.step(x, u, xp=namespace("casadi"))``, the
same function the simulator steps). Constraints:

- X_0 = start, X_{k+1} = step(X_k, U_k) (the shooting gaps);
- U_k within the model's action box;
- X_k within the adapter's workspace box (speed limits included, so the
  dynamics' clip on speed stays inactive);
- the adapter's smooth conservative constraints g(X_k) >= 0 for k = 1..N
  (collision avoidance);
- X_N inside the goal box shrunk by ``goal_shrink`` (slack for replay).

Objective: sum |U_k|^2 + ``smooth_weight`` sum |U_{k+1} - U_k|^2.

The step count. With a fixed dt the final time is N dt, so "free final time" is a
choice of N: N = the warm start's step count (rounded up to a multiple of
``step_quantum``) when the warm start (the adapter's scripted controller) reaches
the goal within the horizon, else ``steps`` or the task horizon. If IPOPT fails
or its plan fails replay, N grows by ``step_growth`` (capped at the horizon) for
up to ``attempts`` tries. The NLP's structure depends only on N, so one solver
is built per N and reused (start state, goal box and workspace box are variable
bounds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from certify.arrays import namespace
from certify.envs.base import EnvModel
from certify.errors import InvalidValueError
from certify.tasks import ReachTask
from planners.adapter import PlanningAdapter, adapter_for, goal_box
from planners.base import Candidate, Planner, SearchOutcome, make_settings, verify_plan

_SUCCESS = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}
_WARM_STARTS = ("policy", "straight")


@dataclass(frozen=True)
class TrajOptSettings:
    """Settings of the CasADi planner.

    Attributes:
        warm_start: "policy" (the adapter's scripted controller, falling back to "straight") or
            "straight" (states interpolated from the start to the goal centre, zero actions).
        steps: the step count N when no warm start fixes it (None: the task horizon).
        step_growth: factor by which N grows after a failed attempt.
        attempts: how many step counts to try.
        step_quantum: the warm start's step count is rounded up to a multiple of this (capped at the
            horizon), so that plans of similar length share one built solver; the replay is cut at goal
            entry anyway.
        goal_shrink: the final state must lie in the goal box with half-widths scaled by this.
        smooth_weight: weight of the action-rate term of the objective.
        max_iter: IPOPT iteration limit per attempt.
        max_cpu_time: IPOPT time limit per attempt [s].
        tol: IPOPT convergence tolerance.
    """

    warm_start: str = "policy"
    steps: int | None = None
    step_growth: float = 1.25
    attempts: int = 3
    step_quantum: int = 8
    goal_shrink: float = 0.8
    smooth_weight: float = 1.0
    max_iter: int = 500
    max_cpu_time: float = 30.0
    tol: float = 1e-6

    def __post_init__(self) -> None:
        if self.warm_start not in _WARM_STARTS:
            raise InvalidValueError(f"warm_start must be one of {_WARM_STARTS}, got {self.warm_start!r}")
        if self.steps is not None and int(self.steps) < 1:
            raise InvalidValueError(f"steps must be >= 1, got {self.steps}")
        if not 0.0 < self.goal_shrink <= 1.0:
            raise InvalidValueError(f"goal_shrink must lie in (0, 1], got {self.goal_shrink}")
        if self.attempts < 1 or self.step_growth < 1.0 or self.step_quantum < 1:
            raise InvalidValueError("attempts and step_quantum must be >= 1 and step_growth >= 1")


@dataclass(frozen=True)
class _Solver:
    """A built NLP solver for one step count."""

    steps: int
    solver: object
    n_constraints: int


class CasadiPlanner(Planner):
    """Direct multiple shooting with IPOPT (see the module docstring)."""

    name = "casadi"

    def __init__(self, model: EnvModel, adapter: PlanningAdapter | None = None, **settings):
        super().__init__(model, make_settings(TrajOptSettings, settings))
        self.adapter = adapter or adapter_for(model)
        self._solvers: dict[int, _Solver] = {}

    # --- NLP construction --------------------------------------------------------------------
    def _build(self, n: int) -> _Solver:
        import casadi as ca

        if n in self._solvers:
            return self._solvers[n]
        d, m = self.model.state_dim, self.model.action_dim
        xs, us = ca.SX.sym("x", d), ca.SX.sym("u", m)
        f = ca.Function("f", [xs, us], [self.model.step(xs, us, xp=namespace("casadi"))])
        path_exprs = self.adapter.constraints(xs)
        g_fun = ca.Function("g", [xs], [ca.vertcat(*path_exprs)]) if path_exprs else None
        X = ca.SX.sym("X", d, n + 1)
        U = ca.SX.sym("U", m, n)
        gaps = f.map(n)(X[:, :-1], U) - X[:, 1:]
        cons = [ca.vec(gaps)]
        n_path = 0
        if g_fun is not None:
            path = g_fun.map(n)(X[:, 1:])
            n_path = int(path.numel())
            cons.append(ca.vec(path))
        dU = U[:, 1:] - U[:, :-1]
        obj = ca.sumsqr(U) + self.settings.smooth_weight * ca.sumsqr(dU)
        nlp = {"x": ca.vertcat(ca.vec(X), ca.vec(U)), "f": obj, "g": ca.vertcat(*cons)}
        opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
                "ipopt.max_iter": int(self.settings.max_iter), "ipopt.tol": float(self.settings.tol),
                "ipopt.max_cpu_time": float(self.settings.max_cpu_time)}
        solver = ca.nlpsol(f"ms{n}", "ipopt", nlp, opts)  # silent: print_level 0 and sb (no banner)
        built = _Solver(n, solver, n_path)
        self._solvers[n] = built
        return built

    # --- one solve ------------------------------------------------------------------------------
    def solve(self, start: np.ndarray, task: ReachTask, n: int, guess_actions: np.ndarray | None = None,
              guess_states: np.ndarray | None = None) -> tuple[np.ndarray | None, dict]:
        """Solve the NLP with N = ``n`` steps from ``start``; returns (actions or None, info)."""
        d, m = self.model.state_dim, self.model.action_dim
        built = self._build(n)
        lo, hi = self.adapter.state_bounds(start, task)
        g_lo, g_hi = goal_box(task).bounds(start, shrink=self.settings.goal_shrink)
        xl = np.tile(lo[:, None], (1, n + 1))
        xu = np.tile(hi[:, None], (1, n + 1))
        xl[:, 0] = xu[:, 0] = start
        xl[:, -1] = np.maximum(xl[:, -1], g_lo)
        xu[:, -1] = np.minimum(xu[:, -1], g_hi)
        if np.any(xl[:, -1] > xu[:, -1]):
            return None, {"status": "goal outside the workspace box", "steps": n}
        ul = np.tile(np.asarray(self.model.action_low, float)[:, None], (1, n))
        uu = np.tile(np.asarray(self.model.action_high, float)[:, None], (1, n))
        X0, U0 = self._initial_guess(start, task, n, guess_actions, guess_states)
        X0 = np.clip(X0, xl, xu)
        n_gap = d * n
        lbg = np.concatenate([np.zeros(n_gap), np.zeros(built.n_constraints)])
        ubg = np.concatenate([np.zeros(n_gap), np.full(built.n_constraints, np.inf)])
        sol = built.solver(x0=np.concatenate([X0.ravel(order="F"), U0.ravel(order="F")]),
                           lbx=np.concatenate([xl.ravel(order="F"), ul.ravel(order="F")]),
                           ubx=np.concatenate([xu.ravel(order="F"), uu.ravel(order="F")]),
                           lbg=lbg, ubg=ubg)
        stats = built.solver.stats()
        status = str(stats.get("return_status", "unknown"))
        info = {"status": status, "steps": n, "iterations": int(stats.get("iter_count", -1))}
        if status not in _SUCCESS:
            return None, info
        z = np.asarray(sol["x"]).ravel()
        U = z[d * (n + 1):].reshape((m, n), order="F").T
        return np.clip(U, self.model.action_low, self.model.action_high), info

    def _initial_guess(self, start, task, n, actions, states) -> tuple[np.ndarray, np.ndarray]:
        """Guess (X (d, N+1), U (m, N)): the given actions simulated (padded with zeros), else a straight line."""
        m = self.model.action_dim
        if actions is not None and len(actions) > 0:
            U = np.zeros((n, m))
            k = min(n, len(actions))
            U[:k] = actions[:k]
            if states is None or len(states) < n + 1:
                X = [np.asarray(start, float)]
                for a in U:
                    X.append(self.model.step(X[-1], a))
                states = np.asarray(X)
            return np.asarray(states[:n + 1], float).T, U.T
        goal = goal_box(task).near(start)
        w = np.linspace(0.0, 1.0, n + 1)[None, :]
        X = (1 - w) * np.asarray(start, float)[:, None] + w * goal[:, None]
        return X, np.zeros((m, n))

    # --- search -------------------------------------------------------------------------------
    def _search(self, start: np.ndarray, task: ReachTask, seed: int) -> SearchOutcome:
        """Try N = warm-start length (or ``steps``/horizon), growing N on failure; one candidate per success."""
        s = self.settings
        guess = self.adapter.warm_start(start, task) if s.warm_start == "policy" else None
        n0 = s.steps or task.horizon
        warm = "straight"
        if guess is not None and len(guess) > 0:
            warm = "policy"
            reached = self._reaches(start, guess, task)
            if reached is not None:
                n0 = -(-reached // s.step_quantum) * s.step_quantum  # round up: solvers are cached per N
        return self.search_from(start, task, n0, guess, warm)

    def search_from(self, start: np.ndarray, task: ReachTask, n0: int, guess: np.ndarray | None,
                    warm: str) -> SearchOutcome:
        """The attempts loop from step count ``n0`` and initial action guess ``guess`` (used by chaining)."""
        s = self.settings
        if task.horizon < 1:
            return SearchOutcome([], f"the horizon {task.horizon} leaves no step to plan")
        attempts, candidates = [], []
        n = max(1, min(int(n0), task.horizon))
        for _ in range(s.attempts):
            actions, info = self.solve(start, task, n, guess_actions=guess)
            attempts.append(info)
            if actions is not None:
                check = verify_plan(self.model, start, actions, task)
                if check.ok:
                    candidates.append(Candidate(actions, {"steps_planned": n, "status": info["status"]}))
                    break
                info["replay"] = check.reason
            if n >= task.horizon:
                break
            n = min(task.horizon, max(n + 1, int(math.ceil(n * s.step_growth))))
        info = {"warm_start": warm, "attempts": attempts, "iterations": sum(a.get("iterations", 0) for a in attempts)}
        if not candidates and any("replay" in a for a in attempts):
            steps = ", ".join(str(a["steps"]) for a in attempts)
            return SearchOutcome([], f"IPOPT plans failed replay verification (N = {steps}): "
                                     f"{attempts[-1].get('replay', attempts[-1]['status'])}", info)
        if not candidates:
            last = attempts[-1]["status"] if attempts else "not run"
            steps = ", ".join(str(a["steps"]) for a in attempts)
            return SearchOutcome([], f"IPOPT found no feasible plan (status {last}; tried N = {steps} "
                                     f"of horizon {task.horizon})", info)
        return SearchOutcome(candidates, "", info)

    def _reaches(self, start: np.ndarray, actions: np.ndarray, task: ReachTask) -> int | None:
        """Steps after which ``actions`` enter the goal (simulated), or None."""
        x = np.asarray(start, float)
        for k, a in enumerate(actions):
            x = self.model.step(x, a)
            if bool(task.goal.contains(x)):
                return k + 1
        return None
