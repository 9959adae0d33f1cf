"""``certify train --model convex``: convex certificate synthesis (cvxpy + Clarabel), or the named conflicts.

``--param structured`` synthesizes the ``levels`` structure (conditions 1 and 3 by
construction, as the structured neural certificate), ``--param paper`` the
``offsets`` one; the feature basis is quadratic in the task-relative coordinates
(``verifiers.convex``). The certificate is written as JSON, which ``certify check``
and ``certify verify`` read like a neural certificate file. When no certificate
of the class exists, nothing is written but ``OUTPUT.conflicts.json``, the
conflicting transitions are listed, and the exit status is 1.
"""

from __future__ import annotations

import time
from pathlib import Path

import typer
from rich.table import Table

from certify.cli.common import console, fail, write_json

STRUCTURE_OF_PARAM = {"structured": "levels", "paper": "offsets"}


def train_convex(trajectories: Path, param: str, output: Path, tasks: str | None, env: str | None,
                 basis: str = "quadratic") -> None:
    """The ``--model convex`` branch of ``certify train``."""
    import numpy as np

    from certify.cli.train import training_set
    from verifiers.convex import synthesize_for_family

    if param not in STRUCTURE_OF_PARAM:
        fail(f"--param: unknown parameterization {param!r}; choose one of: {', '.join(sorted(STRUCTURE_OF_PARAM))}")
    train, family = training_set(trajectories, env, tasks)
    name = env or train.meta.get("env")
    params = train.meta.get("params") or {} if (env is None or env == train.meta.get("env")) else {}
    t0 = time.perf_counter()
    res = synthesize_for_family(train, family, basis=basis, env=name, structure=STRUCTURE_OF_PARAM[param],
                                family_params=params)
    elapsed = time.perf_counter() - t0
    if not res.feasible:
        path = write_json(Path(f"{output}.conflicts.json"), res.to_dict())
        table = Table(title=f"no convex certificate ({STRUCTURE_OF_PARAM[param]}, {basis}) orders these transitions")
        for col in ("kind", "trajectory", "task", "step", "slack"):
            table.add_column(col, justify="right")
        for c in res.conflicts[:50]:
            table.add_row(c.kind, str(c.trajectory), str(int(train.task_index[c.trajectory])), str(c.step),
                          f"{c.slack:.3g}")
        console.print(table)
        console.print(f"{len(res.conflicts)} conflicting constraints (best margin {res.margin:.3g}); wrote {path}")
        raise typer.Exit(1)
    res.certificate.save(output)
    console.print(f"certificate {res.certificate.kind}: margin {res.margin:.3g} over {len(train)} trajectories of "
                  f"tasks {','.join(map(str, np.unique(train.task_index)))} in {elapsed:.1f} s; wrote {output}")
