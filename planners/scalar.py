"""The model's dynamics over plain Python floats, for planners that step one state at a time.

A sampling planner calls the dynamics on one state per call, where numpy's
per-call overhead dominates (about 50 us per Car-Parking step against 6 us over
floats). ``SCALAR`` is an ``ArrayNamespace`` over Python floats (``math``), so the
planner still calls the environment's one ``step`` function, only with another
array library. Results agree with numpy to rounding (numpy's vectorized
transcendental functions may differ from ``math``'s by an ulp); the planners'
replay verification with the numpy step is what decides, so a plan that a
rounding difference would break is rejected, never returned.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from certify.arrays import NUMPY, namespace
from certify.envs.base import EnvModel

SCALAR = namespace("python")

StepFn = Callable[[list, list], list]


def scalar_step(model: EnvModel, low: np.ndarray, high: np.ndarray, probes: int = 64, seed: int = 0,
                tol: float = 1e-9) -> StepFn | None:
    """``model.step`` over floats, if it runs on them and agrees with numpy on random probes; else None."""
    rng = np.random.default_rng(seed)
    states = rng.uniform(low, high, size=(probes, model.state_dim))
    actions = rng.uniform(model.action_low, model.action_high, size=(probes, model.action_dim))

    def step(state: list, action: list) -> list:
        return model.step(state, action, xp=SCALAR)

    try:
        for s, a in zip(states, actions, strict=True):
            fast = np.asarray(step([float(v) for v in s], [float(v) for v in a]), dtype=np.float64)
            ref = np.asarray(model.step(s, a, xp=NUMPY), dtype=np.float64)
            if fast.shape != ref.shape or not np.allclose(fast, ref, rtol=tol, atol=tol):
                return None
    except Exception:  # noqa: BLE001 - a dynamics function that needs arrays: use numpy
        return None
    return step
