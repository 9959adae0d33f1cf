"""The margin rule: task levels x_i and per-task margins eps_i, from the task's horizon.

One rule serves training and unseen tasks alike; it depends only on the task
index and the task's horizon N_i (part of the task's definition, known before any
test trajectory is seen), never on the trajectory being checked.

- Levels: x_i = 1 / (1 + i), positive and strictly decreasing, exact enough in
  float64 for thousands of tasks (x_i - x_{i+1} = 1 / ((1 + i)(2 + i))).
- Progress margin: epsV_i = f / N_i with f = 0.25 (RESEARCH.md section 2). A
  progress V in (0, 1) that drops by epsV_i per step reaches the goal within
  N_i / f steps at most; f < 1 leaves room for trajectories up to 4x shorter
  than the horizon to still need every step's decrease.
- Certificate margin: eps_i = (x_i - x_{i+1}) * epsV_i. For the ``structured``
  certificate C = x_{i+1} + (x_i - x_{i+1}) V this makes condition 2 ("C drops
  by more than eps_i") the same as "V drops by more than epsV_i".
- The ``paper`` parameterization uses the very same eps_i (so both are checked at
  equal margins). Because sum_i eps_i * N_i = f * x_0 is finite, the chaining
  argument that forbids a fixed eps over an unbounded family does not apply to
  this rule; what goes wrong for the free certificate on unseen tasks is then
  a matter of extrapolation, measured by benchmarks/litmus.py.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class MarginRule:
    """x_i = 1/(1+i), epsV_i = fraction / N_i, eps_i = (x_i - x_{i+1}) * epsV_i."""

    fraction: float = 0.25

    def __post_init__(self) -> None:
        if not 0.0 < self.fraction < 1.0:
            raise ValueError(f"margin fraction must lie in (0, 1), got {self.fraction}")

    @staticmethod
    def level(i) -> np.ndarray | float:
        """x_i (vectorized over i)."""
        return 1.0 / (1.0 + np.asarray(i, dtype=np.float64))

    def level_gap(self, i) -> np.ndarray | float:
        """x_i - x_{i+1} = 1 / ((1 + i)(2 + i))."""
        i = np.asarray(i, dtype=np.float64)
        return 1.0 / ((1.0 + i) * (2.0 + i))

    def eps_progress(self, horizon) -> np.ndarray | float:
        """epsV_i = fraction / N_i."""
        horizon = np.asarray(horizon, dtype=np.float64)
        if np.any(horizon <= 0):
            raise ValueError("task horizons must be positive to derive a margin")
        return self.fraction / horizon

    def eps(self, i, horizon) -> np.ndarray | float:
        """eps_i = (x_i - x_{i+1}) * epsV_i."""
        return self.level_gap(i) * self.eps_progress(horizon)

    def to_dict(self) -> dict:
        return {"rule": "levels 1/(1+i), epsV_i = fraction / N_i, eps_i = (x_i - x_{i+1}) epsV_i", **asdict(self)}

    @classmethod
    def from_dict(cls, d: dict) -> MarginRule:
        return cls(fraction=float(d.get("fraction", 0.25)))
