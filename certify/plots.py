"""The two panels of the paper's Figures 4-6, drawn with matplotlib (Agg, headless), as PNG and SVG.

- ``plot_certificate_values``: the certificate value along the trajectories, step by
  step (trajectories laid end to end in task order), violations of condition 2
  (the transition's first state) and 3 (the first state of the later task) in red,
  dashed lines at task transitions, the training tasks shaded blue and the test
  tasks green (each in the legend), the test tasks' violation % in the title (the
  number the check's table and its --fail-over gate use) and the all-task one beside
  it, each labelled. A log value axis when the values span more than
  ``LOG_SPAN``: the structured certificate's levels x_i = 1/(1+i) would otherwise
  squash the test tasks' values near 0.
- ``plot_training_loss``: the loss per epoch over repeated trainings: the mean
  line and the min-max band (runs that stopped earlier keep their final loss); a
  single run is one line.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

FORMATS = ("png", "svg")
LOG_SPAN = 5.0
"""``plot_certificate_values`` uses a log value axis when max/min of the (all positive) values exceeds this."""


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed); every figure of certify is drawn with it."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, stem: str | os.PathLike, formats: Sequence[str] = ("png", "svg")) -> list[Path]:
    """Write ``fig`` as ``stem.FMT`` for each format, each atomically; returns the paths."""
    from certify.files import atomic_path

    out = []
    for fmt in formats:
        path = Path(f"{stem}.{fmt}")
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=fmt, dpi=120, bbox_inches="tight")
        out.append(path)
    return out


def plot_certificate_values(result, stem: str | os.PathLike, per_task: int = 1, log_scale: bool | None = None,
                            title: str | None = None, formats: Sequence[str] = FORMATS) -> list[Path]:
    """Certificate values along the checked trajectories (``result`` from ``verifiers.empirical.check``).

    Args:
        result: a CheckResult.
        stem: output path without suffix (``stem.png``, ``stem.svg``).
        per_task: how many trajectories of each task to draw (episodes 0..per_task-1).
        log_scale: log y axis (default: when all values are positive and max/min exceeds ``LOG_SPAN``).
    Returns the files written.
    """
    plt = pyplot()
    ts = result.ts
    keep = np.flatnonzero(result.episode < per_task)
    keep = keep[np.lexsort((result.episode[keep], ts.task_index[keep]))]
    so = ts.state_offsets
    bad_state = np.zeros(ts.states.shape[0], dtype=bool)
    bad_state[result.state2[result.violated2]] = True
    bad_state[result.first3[result.violated3]] = True
    splits = {t.index: t.split for t in result.tasks}
    fig, ax = plt.subplots(figsize=(10, 4))
    x0 = 0
    boundaries, spans = [], []
    prev_task = None
    xs, ys, bx, by = [], [], [], []
    for k in keep:
        i = int(ts.task_index[k])
        n = int(ts.lengths[k])
        if prev_task is not None and i != prev_task:
            boundaries.append(x0 - 0.5)
        spans.append((x0 - 0.5, x0 + n - 0.5, splits.get(i, "test")))
        steps = np.arange(x0, x0 + n)
        vals = result.values[so[k]:so[k] + n]
        xs.append(steps), ys.append(vals)
        b = bad_state[so[k]:so[k] + n]
        bx.append(steps[b]), by.append(vals[b])
        x0 += n
        prev_task = i
    shaded: set[str] = set()  # one legend entry per split, on its first span
    for a, b, split in spans:
        label = None if split in shaded else ("training tasks" if split == "train" else "test tasks")
        shaded.add(split)
        ax.axvspan(a, b, color="tab:blue" if split == "train" else "tab:green", alpha=0.08, lw=0, label=label)
    if xs:
        ax.scatter(np.concatenate(xs), np.concatenate(ys), s=4, color="tab:blue", label="C(s, i)")
        ax.scatter(np.concatenate(bx), np.concatenate(by), s=10, color="red", label="violation", zorder=3)
    for k, b in enumerate(boundaries):
        ax.axvline(b, color="purple", ls="--", lw=0.8, label="task transition" if k == 0 else None)
    drawn = np.concatenate(ys) if ys else np.zeros(0)
    drawn = drawn[np.isfinite(drawn)]
    if log_scale is None:  # a log axis hides values <= 0, so only when every value is positive
        log_scale = drawn.size > 0 and drawn.min() > 0 and drawn.max() / drawn.min() > LOG_SPAN
    if log_scale:
        ax.set_yscale("log")
    ax.set_xlabel("trajectory step (trajectories end to end, task order)")
    ax.set_ylabel("certificate value C(s, i)" + (" (log scale)" if log_scale else ""))
    ax.set_title(title or _values_title(result))
    ax.legend(loc="best", fontsize=8)
    files = save_figure(fig, stem, formats)
    plt.close(fig)
    return files


def _values_title(result) -> str:
    """The test tasks' violation % (the table's and --fail-over's number), then all tasks', each labelled."""
    test = result.split_totals("test")
    whole = f"all tasks {result.violation_pct:.2f} % ({result.n_violations} of {result.n_checks} checks)"
    if not test["transitions"]:
        return f"{result.certificate_kind}: violations, {whole}"
    return (f"{result.certificate_kind}: violations, test tasks {test['violation_pct']:.2f} % "
            f"({test['violations']} of {test['transitions']} checks); {whole}")


def plot_training_loss(losses: Sequence[Sequence[float]], stem: str | os.PathLike, title: str | None = None,
                       log_scale: bool = True, formats: Sequence[str] = FORMATS) -> list[Path]:
    """Loss per epoch over repeated trainings: mean line, min-max band (shorter runs padded with their last loss)."""
    plt = pyplot()
    runs = [np.asarray(run, dtype=float) for run in losses if len(run)]
    fig, ax = plt.subplots(figsize=(5, 4))
    if runs:
        n = max(r.size for r in runs)
        grid = np.stack([np.concatenate([r, np.full(n - r.size, r[-1])]) for r in runs])
        epochs = np.arange(n)
        floor = 1e-12
        lo, hi, mean = grid.min(0), grid.max(0), grid.mean(0)
        if log_scale:
            lo, hi, mean = np.maximum(lo, floor), np.maximum(hi, floor), np.maximum(mean, floor)
            ax.set_yscale("log")
        if len(runs) > 1:  # one run has no spread: a band would be an empty legend entry
            ax.fill_between(epochs, lo, hi, color="tab:blue", alpha=0.25, lw=0, label=f"min-max of {len(runs)} runs")
            ax.plot(epochs, mean, color="tab:blue", label=f"mean of {len(runs)} runs")
        else:
            ax.plot(epochs, mean, color="tab:blue", label="loss (1 run)")
    ax.set_xlabel("epoch")
    ax.set_ylabel("training loss")
    ax.set_title(title or "certificate training loss")
    ax.legend(fontsize=8)
    files = save_figure(fig, stem, formats)
    plt.close(fig)
    return files
