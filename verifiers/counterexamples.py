"""Flagged transitions (counterexamples) as a table, written as Parquet or npz.

One row per violation found by ``verifiers.empirical.check``, D4RL-style:
``observations``, ``actions``, ``next_observations`` (list columns: the recorded
environment state s_j, the action a_j, the state s_{j+1}) plus ``agent``,
``task_index``, ``episode``, ``t``, ``condition``, ``cert_value``,
``next_cert_value``, ``margin``, ``eps`` and ``trajectory`` (index in the set):

- condition 2: the transition (s_j, a_j, s_{j+1}) of task i, margin
  C(s_j) - C(s_{j+1}) - eps_i, or, where the rule checks the deadline and it is
  smaller, the deadline margin of s_{j+1} (``certify.conditions.deadline_margin``);
- condition 3: observation = last state of the task-i trajectory, next
  observation = first state of the task-(i+1) trajectory (no action: NaN),
  task_index i+1, t = 0, margin C(last, i) - C(first, i+1), eps 0;
- condition 1: the state s_j (with a_j, s_{j+1} where they exist, NaN otherwise),
  margin = C(s_j), eps 0;
- condition 2, absorbing step (reach-avoid checks, the default): observation = next
  observation = a visited unsafe state s_t (an episode ended by a constraint
  violation: its last state), no action (NaN), t, margin -eps_i. (The transition
  into that state is a condition-2 row of its own when it is violated, which it
  always is for a structured certificate.)

Rows are ordered by trajectory, then t, then condition. The file's metadata
carries the certificate's sha256 and the env id.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from verifiers.empirical import CheckResult

COLUMNS = ("observations", "actions", "next_observations", "agent", "task_index", "episode", "t", "condition",
           "cert_value", "next_cert_value", "margin", "eps", "trajectory")


@dataclass
class Counterexamples:
    """Columns of the flagged transitions (arrays of equal length)."""

    observations: np.ndarray
    actions: np.ndarray
    next_observations: np.ndarray
    agent: np.ndarray
    task_index: np.ndarray
    episode: np.ndarray
    t: np.ndarray
    condition: np.ndarray
    cert_value: np.ndarray
    next_cert_value: np.ndarray
    margin: np.ndarray
    eps: np.ndarray
    trajectory: np.ndarray
    metadata: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.condition.size)

    def columns(self) -> dict[str, np.ndarray]:
        return {c: getattr(self, c) for c in COLUMNS}


def counterexamples(result: CheckResult, agent: str = "", certificate_sha256: str | None = None,
                    env_id: str | None = None) -> Counterexamples:
    """The flagged transitions of a check, one row per violation (see the module docstring)."""
    ts = result.ts
    d, m = ts.state_dim, ts.action_dim
    so, ao = ts.state_offsets, ts.action_offsets
    traj_of_state = np.repeat(np.arange(len(ts)), ts.lengths)
    pos_of_state = np.arange(ts.states.shape[0]) - so[traj_of_state]
    v = result.values

    # condition 2
    tr2 = np.flatnonzero(result.violated2)
    s2 = result.state2[tr2]
    # condition 3
    p3 = np.flatnonzero(result.violated3)
    # condition 2, absorbing steps at the visited unsafe states
    flagged = result.violated_absorbed
    ab, s_ab, ab_margin = result.absorbed[flagged], result.absorbed_state[flagged], result.margin_absorbed[flagged]
    # condition 1
    s1 = np.flatnonzero(result.violated1)
    k1 = traj_of_state[s1]
    has_next1 = pos_of_state[s1] < ts.lengths[k1] - 1
    a1 = np.where(has_next1, ao[k1] + pos_of_state[s1], 0)
    nan_a, nan_s = np.full((1, m), np.nan), np.full((1, d), np.nan)

    obs = np.concatenate([ts.states[s1], ts.states[s2], ts.states[result.last3[p3]], ts.states[s_ab]])
    act = np.concatenate([np.where(has_next1[:, None], ts.actions[a1] if ts.actions.size else nan_a, nan_a),
                          ts.actions[tr2], np.repeat(nan_a, p3.size + ab.size, axis=0)]).reshape(-1, m)
    nxt1 = np.where(has_next1[:, None], ts.states[np.minimum(s1 + 1, ts.states.shape[0] - 1)], nan_s)
    nxt = np.concatenate([nxt1, ts.states[s2 + 1], ts.states[result.first3[p3]], ts.states[s_ab]]).reshape(-1, d)
    traj = np.concatenate([k1, result.traj2[tr2], result.to3[p3], ab]).astype(np.int64)
    t = np.concatenate([pos_of_state[s1], pos_of_state[s2], np.zeros(p3.size, np.int64),
                        pos_of_state[s_ab]]).astype(np.int64)
    cond = np.concatenate([np.full(s1.size, 1), np.full(tr2.size, 2), np.full(p3.size, 3),
                           np.full(ab.size, 2)]).astype(np.int64)
    cv = np.concatenate([v[s1], v[s2], v[result.last3[p3]], v[s_ab]])
    ncv = np.concatenate([np.where(has_next1, v[np.minimum(s1 + 1, v.size - 1)], np.nan), v[s2 + 1],
                          v[result.first3[p3]], v[s_ab]])
    margin = np.concatenate([v[s1], result.margin2[tr2], result.margin3[p3], ab_margin])
    eps = np.concatenate([np.zeros(s1.size), result.eps2[tr2], np.zeros(p3.size), -ab_margin])
    order = np.lexsort((cond, t, traj))
    meta = {"certificate_sha256": certificate_sha256 or "", "env_id": env_id or ts.meta.get("env_id", ""),
            "certificate_kind": result.certificate_kind,
            "observations": "recorded environment states s_j (the trajectory set's states)"}
    return Counterexamples(
        observations=obs[order], actions=act[order], next_observations=nxt[order],
        agent=np.full(order.size, agent, dtype=object), task_index=ts.task_index[traj][order],
        episode=result.episode[traj][order], t=t[order], condition=cond[order], cert_value=cv[order],
        next_cert_value=ncv[order], margin=margin[order], eps=eps[order], trajectory=traj[order], metadata=meta)


def write_parquet(cx: Counterexamples, path: str | os.PathLike) -> Path:
    """Write the table as Parquet (pyarrow), atomically; metadata keys as in ``Counterexamples.metadata``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from certify.files import atomic_path

    cols = {}
    for name, arr in cx.columns().items():
        if arr.ndim == 2:
            flat = pa.array(np.ascontiguousarray(arr, dtype=np.float64).ravel())
            cols[name] = pa.FixedSizeListArray.from_arrays(flat, arr.shape[1]) if arr.shape[1] else \
                pa.array([[] for _ in range(len(arr))], type=pa.list_(pa.float64()))
        elif arr.dtype == object:
            cols[name] = pa.array(arr.astype(str).tolist(), type=pa.string())
        else:
            cols[name] = pa.array(arr)
    table = pa.table(cols).replace_schema_metadata({k: str(v) for k, v in cx.metadata.items()})
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return Path(path)


def write_npz(cx: Counterexamples, path: str | os.PathLike) -> Path:
    """The same columns as arrays in an ``.npz`` (``agent`` as unicode; ``metadata`` a JSON string)."""
    from certify.files import atomic_path

    arrays = {k: (v.astype(str) if v.dtype == object else v) for k, v in cx.columns().items()}
    arrays["metadata"] = np.array(json.dumps(cx.metadata, sort_keys=True))
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
    return Path(path)


WRITERS = {"parquet": write_parquet, "npz": write_npz}


def read_parquet(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict]:
    """(columns as numpy arrays, metadata) of a counterexample Parquet file."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    cols = {}
    for name in table.column_names:
        col = table.column(name).combine_chunks()
        if hasattr(col, "flatten") and str(col.type).startswith("fixed_size_list"):
            cols[name] = col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), col.type.list_size)
        else:
            cols[name] = col.to_numpy(zero_copy_only=False)
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    return cols, meta
