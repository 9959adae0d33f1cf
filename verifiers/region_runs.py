"""Region verification runs: which regions, what chooses the action, the verdicts, ``verify.json`` and a picture.

Region kinds (``REGION_KINDS``; the CLI's ``--region``):

- ``tube:R``: a box of half-width R around each state s_j of each trajectory of a
  trajectory set, with the trajectory's recorded action a_j (or the agent's, when
  an agent is given);
- ``start``: each task's whole start set (the initial distribution's box), with the agent's action;
- ``box:LOW/HIGH``: a user box (comma-separated coordinates), with the agent's action,
  for every task asked for.

``run_regions`` checks condition 2 (and, on request, condition 1 and "unsafe", the
reach-avoid lift C = x_i on the region's unsafe states) on each region with
``verifiers.regions.verify_box`` and returns ``RegionRecord``s. Condition 2 is
checked in the reach-avoid view by default (``RunSettings.reach_avoid``; the
empirical checker's default): a transition into the unsafe set is a violation, so
a region whose successors may be unsafe is split and searched for such a state
(``verifiers.box_conditions``); ``reach_avoid=False`` checks plain Definition 3.2; ``run_boundary``
checks condition 3 on pairs (s, t) of G_i and task i+1's start set (``boundary_regions``);
``write_verify_json`` writes them; ``plot_regions`` draws them in a 2-D projection
coloured by status, with witnesses marked.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from certify.errors import InvalidValueError
from verifiers.box_conditions import (
    ActionSource,
    FixedAction,
    LayeredCertificate,
    boundary,
    decrease,
    nonnegativity,
    unsafe_top,
)
from verifiers.regions import RegionResult, SearchSettings, Status, verify_box


@dataclass(frozen=True)
class Region:
    """A box of states of one task and what chooses the action there."""

    task: int
    low: np.ndarray
    high: np.ndarray
    action: tuple[float, ...] | None
    """The fixed action, or None: the agent's."""
    label: str


@dataclass
class RegionRecord:
    """One verdict: the region, the condition, and ``RegionResult``'s fields (plus the witness's transition)."""

    task: int
    label: str
    low: list[float]
    high: list[float]
    action: str | list[float]
    condition: int | str
    """1, 2, 3, or "unsafe" (the reach-avoid lift on the region's unsafe states)."""
    status: str
    lower_bound: float
    boxes: int
    time_s: float
    open_boxes: int
    witness: list[float] | None = None
    witness_action: list[float] | None = None
    witness_next: list[float] | None = None
    cert_value: float | None = None
    next_cert_value: float | None = None
    margin: float | None = None
    eps: float | None = None
    witness_next_unsafe: bool | None = None
    """Condition 2 in the reach-avoid view: whether the witness's successor is unsafe (``model.violates``)."""
    reach_avoid: bool | None = None
    """Condition 2: whether it was checked in the reach-avoid view."""
    reason: str | None = None
    """Why a region is ``unknown`` without a search, where it is."""

    def to_dict(self) -> dict:
        return asdict(self)


# --- region specifications ----------------------------------------------------------------------------
def _tube(arg: str, tasks: Sequence[int], family: Any, trajectories: Any, has_agent: bool) -> list[Region]:
    try:
        r = float(arg)
    except ValueError:
        r = float("nan")
    if not r >= 0:
        raise InvalidValueError(f"tube radius must be a non-negative number, got {arg!r}")
    if trajectories is None:
        raise InvalidValueError("tube regions need a trajectory set (--trajectories)")
    out = []
    for k, tr in enumerate(trajectories):
        if tasks and int(tr.task_index) not in tasks:
            continue
        for j in range(len(tr.actions)):
            s = np.asarray(tr.states[j], dtype=np.float64)
            a = None if has_agent else tuple(float(x) for x in tr.actions[j])
            out.append(Region(int(tr.task_index), s - r, s + r, a, f"trajectory {k} step {j} tube {r:g}"))
    return out


def _start(arg: str, tasks: Sequence[int], family: Any, trajectories: Any, has_agent: bool) -> list[Region]:
    if not has_agent:
        raise InvalidValueError("start regions need an agent (--agent): a trajectory's fixed action does not cover "
                                "a start set")
    out = []
    for i in tasks:
        init = family.task(int(i)).init
        out.append(Region(int(i), np.asarray(init.low, float), np.asarray(init.high, float), None,
                          f"start set of task {i}"))
    return out


def parse_box(text: str) -> tuple[np.ndarray, np.ndarray]:
    """``LOW/HIGH``, each comma-separated: e.g. ``-12,2,-0.1,0/-11,3,0.1,1``."""
    try:
        lo_text, hi_text = text.split("/")
        low = np.array([float(v) for v in lo_text.split(",")])
        high = np.array([float(v) for v in hi_text.split(",")])
    except ValueError:
        raise InvalidValueError(f"a box is LOW/HIGH with comma-separated numbers, got {text!r}") from None
    if low.shape != high.shape or not np.all(low <= high):
        raise InvalidValueError(f"box {text!r}: LOW and HIGH need the same length and LOW <= HIGH")
    return low, high


def _box(arg: str, tasks: Sequence[int], family: Any, trajectories: Any, has_agent: bool) -> list[Region]:
    if not has_agent:
        raise InvalidValueError("box regions need an agent (--agent)")
    low, high = parse_box(arg)
    return [Region(int(i), low, high, None, f"box {arg} task {i}") for i in tasks]


REGION_KINDS: dict[str, Callable[..., list[Region]]] = {"tube": _tube, "start": _start, "box": _box}


def regions_from_spec(spec: str, tasks: Sequence[int], family: Any, trajectories: Any = None,
                      has_agent: bool = False) -> list[Region]:
    """The regions of ``tube:R``, ``start`` or ``box:LOW/HIGH`` (see the module docstring)."""
    kind, _, arg = spec.partition(":")
    if kind not in REGION_KINDS:
        raise InvalidValueError(f"unknown region {spec!r}; use one of tube:R, start, box:LOW/HIGH")
    return REGION_KINDS[kind](arg, list(tasks), family, trajectories, has_agent)


# --- runs --------------------------------------------------------------------------------------------------
@dataclass
class RunSettings:
    """What to check and the per-region budget."""

    conditions: tuple[int | str, ...] = (2,)
    """1, 2 and "unsafe" (condition 3 is ``run_boundary``'s)."""
    search: SearchSettings = field(default_factory=SearchSettings)
    bounds: str = "crown"
    coupling: str = "affine"
    angle_dims: tuple[int, ...] | None = None
    """State coordinates that certificates and agents see wrapped to (-pi, pi] (default: the goal's angular ones)."""
    angle_margin: float = 0.5
    """A region must keep this far from the wrap at +-pi, so that its successors do not cross it either."""
    reach_avoid: bool = True
    """Condition 2 in the reach-avoid view (successors must be safe); False: plain Definition 3.2."""


def _wrap_safe(region: Region, angle_dims: Sequence[int], margin: float) -> bool:
    return all(-np.pi + margin < region.low[k] and region.high[k] < np.pi - margin
               for k in angle_dims if k < region.low.size)


def run_regions(cert: LayeredCertificate, model: Any, regions: Sequence[Region], agent: ActionSource | None = None,
                settings: RunSettings = RunSettings(),
                progress: Callable[[RegionRecord], None] | None = None) -> list[RegionRecord]:
    """Verify each region's conditions.

    A region within ``angle_margin`` of an angle wrap, or where the certificate's input map is not
    affine (``LayeredCertificate.valid_on``, checked at the box's corners), is ``unknown`` without a
    search: the certificate's and the agent's input maps are affine only on one branch of the wrap.
    """
    family = model.family()
    records = []
    for reg in regions:
        source: ActionSource
        if reg.action is not None:
            source = FixedAction(reg.action)
        elif agent is not None:
            source = agent
        else:
            raise ValueError(f"region {reg.label!r} has no fixed action and no agent was given")
        for cond in settings.conditions:
            t0 = time.perf_counter()
            goal = family.task(reg.task).goal
            angles = settings.angle_dims if settings.angle_dims is not None else tuple(getattr(goal, "angular", ()))
            reason = None
            if not _wrap_safe(reg, angles, settings.angle_margin) or not cert.valid_on(reg.low, reg.high, reg.task):
                reason = ("the region crosses the angle wrap at +-pi, or the certificate's input map is not affine "
                          "on it")
            elif cond == "unsafe" and cert.top(reg.task) is None:
                reason = "the certificate has no top level (paper parameterization): the reach-avoid lift is absent"
            if reason is not None:
                res = RegionResult(Status.UNKNOWN, float("nan"), 0, time.perf_counter() - t0,
                                   details={"reason": reason})
                prop = None
            elif cond == 1:
                prop = nonnegativity(cert, reg.task, settings.bounds)
            elif cond == 2:
                prop = decrease(cert, reg.task, model, source, goal, settings.bounds,
                                settings.coupling, reach_avoid=settings.reach_avoid)
            elif cond == "unsafe":
                prop = unsafe_top(cert, reg.task, model, settings.bounds)
            else:
                raise ValueError(f"run_regions checks conditions 1, 2 and 'unsafe' on state regions (condition 3 "
                                 f"pairs regions of two tasks: run_boundary), got {cond!r}")
            if prop is not None:
                res = verify_box(prop, reg.low, reg.high, settings.search)
            rec = RegionRecord(reg.task, reg.label, reg.low.tolist(), reg.high.tolist(),
                               "agent" if reg.action is None else list(reg.action), cond, res.status.value,
                               res.lower_bound, res.boxes, res.time_s, res.open_boxes, reason=reason,
                               reach_avoid=settings.reach_avoid if cond == 2 else None)
            if res.witness is not None:
                _fill_witness(rec, res, cert, model, source, cond, settings.reach_avoid)
            records.append(rec)
            if progress is not None:
                progress(rec)
    return records


def _fill_witness(rec: RegionRecord, res: RegionResult, cert: LayeredCertificate, model: Any,
                  source: ActionSource, cond: int | str, reach_avoid: bool = False) -> None:
    s = np.asarray(res.witness, dtype=np.float64)[None]
    rec.witness = s[0].tolist()
    rec.margin = res.witness_value
    if cond == "unsafe":
        rec.cert_value = float(cert.lifted_values(s, rec.task, np.ones(1, dtype=bool))[0])
        rec.eps = 0.0
        return
    rec.cert_value = float(cert.values(s, rec.task)[0])
    if cond == 2:
        a = model.clip_action(source.numpy_actions(s))
        nxt = model.step(s, a)
        rec.witness_action, rec.witness_next = a[0].tolist(), nxt[0].tolist()
        rec.next_cert_value = float(cert.values(nxt, rec.task)[0])
        if reach_avoid:
            into = np.asarray(model.violates(nxt), dtype=bool).reshape(-1)
            rec.witness_next_unsafe = bool(into[0])
            rec.next_cert_value = float(cert.lifted_values(nxt, rec.task, into)[0])
        rec.eps = cert.eps(rec.task)
    else:
        rec.eps = 0.0


def boundary_regions(family: Any, tasks: Sequence[int]) -> list[Region]:
    """Condition 3's regions: pairs (s, t), s in G_i (where a solving trajectory of task i ends) and t in
    task i+1's start set, as one box of twice the state dimension per task i."""
    out = []
    for i in tasks:
        goal, init = family.task(int(i)).goal, family.task(int(i) + 1).init
        g_lo = np.subtract(goal.center, goal.half_width)
        g_hi = np.add(goal.center, goal.half_width)
        if not (np.isfinite(g_lo).all() and np.isfinite(g_hi).all()):
            raise InvalidValueError(f"task {i}'s goal set is unbounded: condition 3 needs a bounded box of end states")
        out.append(Region(int(i), np.concatenate([g_lo, init.low]), np.concatenate([g_hi, init.high]), None,
                          f"goal of task {i} x start set of task {int(i) + 1}"))
    return out


def run_boundary(cert: LayeredCertificate, model: Any, tasks: Sequence[int], settings: RunSettings = RunSettings(),
                 progress: Callable[[RegionRecord], None] | None = None) -> list[RegionRecord]:
    """Condition 3 on ``boundary_regions``: C(s, i) > C(t, i + 1) for every s in G_i and t in the next start set."""
    family = model.family()
    d = model.state_dim
    records = []
    for reg in boundary_regions(family, tasks):
        t0 = time.perf_counter()
        goal = family.task(reg.task).goal
        angles = settings.angle_dims if settings.angle_dims is not None else tuple(getattr(goal, "angular", ()))
        halves = [Region(reg.task, reg.low[k * d:(k + 1) * d], reg.high[k * d:(k + 1) * d], None, "") for k in (0, 1)]
        if not all(_wrap_safe(h, angles, settings.angle_margin) and cert.valid_on(h.low, h.high, h.task + k)
                   for k, h in enumerate(halves)):
            res = RegionResult(Status.UNKNOWN, float("nan"), 0, time.perf_counter() - t0)
        else:
            res = verify_box(boundary(cert, reg.task, d, settings.bounds), reg.low, reg.high, settings.search)
        rec = RegionRecord(reg.task, reg.label, reg.low.tolist(), reg.high.tolist(), "none", 3, res.status.value,
                           res.lower_bound, res.boxes, res.time_s, res.open_boxes)
        if res.witness is not None:
            w = np.asarray(res.witness, dtype=np.float64)
            rec.witness, rec.witness_next = w[:d].tolist(), w[d:].tolist()
            rec.cert_value = float(cert.values(w[None, :d], reg.task)[0])
            rec.next_cert_value = float(cert.values(w[None, d:], reg.task + 1)[0])
            rec.margin, rec.eps = res.witness_value, 0.0
        records.append(rec)
        if progress is not None:
            progress(rec)
    return records


def summarize(records: Sequence[RegionRecord]) -> dict:
    """Counts and shares per status, time per verdict, and the counts per condition (``by_condition``)."""
    n = len(records)
    counts = {s.value: sum(r.status == s.value for r in records) for s in Status}
    times = [r.time_s for r in records]
    by_condition = {str(c): {s.value: sum(r.status == s.value for r in records if r.condition == c) for s in Status}
                    for c in dict.fromkeys(r.condition for r in records)}
    return {"regions": n, "counts": counts, "shares": {k: (v / n if n else 0.0) for k, v in counts.items()},
            "time_s": float(np.sum(times)) if times else 0.0, "max_time_s": float(np.max(times)) if times else 0.0,
            "boxes": int(sum(r.boxes for r in records)), "by_condition": by_condition}


def write_verify_json(records: Sequence[RegionRecord], path: str | Path, meta: dict | None = None) -> Path:
    """``verify.json``: ``{"meta": ..., "summary": ..., "regions": [record, ...]}`` (NaN and inf as null)."""
    def clean(x: Any) -> Any:
        if isinstance(x, float) and not np.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list):
            return [clean(v) for v in x]
        return x

    from certify.files import atomic_path

    path = Path(path)
    doc = {"meta": meta or {}, "summary": summarize(records), "regions": [clean(r.to_dict()) for r in records]}
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(clean(doc), indent=1))
    return path


STATUS_COLOURS = {"verified": "tab:green", "falsified": "tab:red", "unknown": "tab:orange", "timeout": "tab:gray"}


def plot_regions(records: Sequence[RegionRecord], path: str | Path, dims: tuple[int, int] = (0, 1),
                 labels: tuple[str, str] = ("x [m]", "y [m]")) -> Path:
    """The regions as rectangles in the (dims) projection, coloured by status; witnesses as crosses."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch, Rectangle

    fig, ax = plt.subplots(figsize=(8, 4))
    i, j = dims
    for r in records:
        colour = STATUS_COLOURS[r.status]
        ax.add_patch(Rectangle((r.low[i], r.low[j]), r.high[i] - r.low[i], r.high[j] - r.low[j],
                               facecolor=colour, edgecolor=colour, alpha=0.35, linewidth=0.5))
        if r.witness is not None:
            ax.plot(r.witness[i], r.witness[j], "x", color="black", markersize=4)
    k = max(dims) + 1  # condition-3 records hold two states (2 d numbers): plot their first, the goal end
    lows = np.array([r.low[:k] for r in records]) if records else np.zeros((1, k))
    highs = np.array([r.high[:k] for r in records]) if records else np.ones((1, k))
    pad = 0.05 * max(1e-6, float(np.ptp(np.r_[lows[:, i], highs[:, i]])))
    ax.set_xlim(lows[:, i].min() - pad, highs[:, i].max() + pad)
    pad = 0.05 * max(1e-6, float(np.ptp(np.r_[lows[:, j], highs[:, j]])))
    ax.set_ylim(lows[:, j].min() - pad, highs[:, j].max() + pad)
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    counts = summarize(records)["counts"]
    ax.legend(handles=[Patch(color=c, alpha=0.5, label=f"{s} ({counts[s]})") for s, c in STATUS_COLOURS.items()],
              loc="best", fontsize=8)
    ax.set_title("region verification: condition verdicts")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    from certify.files import atomic_path

    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120, format="png")
    finally:
        plt.close(fig)
    return path
