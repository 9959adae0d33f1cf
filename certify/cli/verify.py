"""``certify verify``: region verification of an MLP certificate's conditions with known dynamics.

For every region (``--region tube:R`` around each transition of ``--trajectories``,
``start`` = each task's start set, or ``box:LOW/HIGH``) and every task asked for,
condition 2 (and, with ``--conditions 1,2``, condition 1; with ``unsafe``, the
reach-avoid lift C = x_i on the region's unsafe states) is proved, falsified
with a re-checked witness, or left unknown / timed out. Condition 2 is checked in
the reach-avoid view, as ``certify check`` does by default: a transition into the
unsafe set (``model.violates``) is a violation, so a region whose successors may
be unsafe is searched for a state whose successor is (``--plain``: plain
Definition 3.2); ``verify.json`` holds
every verdict and ``regions.png`` draws them in the (x, y) projection. The
action is the agent's (an SB3 zip, rebuilt as a torch network) or, without an
agent, each trajectory's recorded action. LSTM certificates are refused: their
value depends on the history, so region verification covers MLP certificates
(and convex certificates, ``certify train --model convex``).
"""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from certify.cli.common import console, fail, in_range, output_folder, progress_bar, show_warnings, tasks_option


def verify_command(
    certificate: Path = typer.Option(..., "--certificate", help="certificate file (.pt) from certify train (MLP)"),
    output: Path = typer.Option(..., "-o", "--output", help="folder for verify.json and regions.png"),
    region: str = typer.Option(..., "--region", help="tube:R (around each transition), start, or box:LOW/HIGH"),
    env: str | None = typer.Option(None, "--env", help="environment (default: the certificate's)"),
    agent: str | None = typer.Option(None, "--agent", help="SB3 agent zip whose policy chooses the action"),
    trajectories: Path | None = typer.Option(None, "--trajectories", help="trajectory set (.npz) for tube regions"),
    tasks: str | None = typer.Option(None, "--tasks", help="task indices, e.g. 5-9 (default: the trajectories' "
                                     "tasks, or the family's test tasks)"),
    conditions: str = typer.Option("2", "--conditions", help="conditions to check, comma-separated: 1, 2, 3 "
                                   "(G_i against task i+1's start set, whatever --region says) and unsafe (C = x_i "
                                   "on the region's unsafe states), e.g. 2,unsafe"),
    plain: bool = typer.Option(False, "--plain", help="condition 2 as plain Definition 3.2 (without the "
                               "reach-avoid part: successors may be unsafe)"),
    timeout: float = typer.Option(10.0, "--timeout", callback=in_range(0, None), help="seconds per region and "
                                  "condition"),
    max_boxes: int = typer.Option(200_000, "--max-boxes", min=1, help="boxes per region before 'unknown'"),
    bounds: str = typer.Option("crown", "--bounds", help="bound method: crown, crown-ibp or ibp"),
    seed: int = typer.Option(0, "--seed", min=0, help="seed of the falsifier"),
    trust_agent: bool = typer.Option(False, "--trust-agent", help="load the agent zip with pickle (trusted files)"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress output"),
) -> None:
    """Prove or falsify the certificate's conditions on whole regions of states (MLP certificates)."""
    from certify.certificates import certificate_sha256
    from certify.envs import env_spec, make_model
    from certify.errors import CertifyError
    from certify.evaluation import counting, ensure_same_env, load_certificate_file
    from certify.reports import provenance
    from certify.trajectories import TrajectorySet
    from verifiers.bounds import BOUND_METHODS
    from verifiers.box_conditions import NetworkPolicy, from_certificate
    from verifiers.region_runs import (
        RunSettings,
        plot_regions,
        regions_from_spec,
        run_boundary,
        run_regions,
        write_verify_json,
    )
    from verifiers.regions import SearchSettings

    if bounds not in BOUND_METHODS:
        fail(f"--bounds: unknown method {bounds!r}; choose one of: {', '.join(sorted(BOUND_METHODS))}")
    conds = _parse_conditions(conditions)
    _check_region(region)
    output_folder(output)
    cert = load_certificate_file(certificate)
    if getattr(cert, "model", None) == "lstm":
        fail(f"region verification covers MLP certificates (and convex ones); this is a {cert.kind} certificate, whose "
             "value depends on the states before it in its sequence (use certify check for it)")
    try:
        layered = from_certificate(cert)
    except ValueError as e:
        fail(str(e))
    if env is not None and cert.env and env_spec(env).name != env_spec(cert.env).name:
        fail(f"--env {env}: the certificate {certificate} is of environment {cert.env!r} "
             f"({env_spec(cert.env).label or cert.env}); verify it on that environment")
    env_name = env or cert.env
    if not env_name:
        fail("the certificate names no environment; give --env")
    model = make_model(env_name, **cert.family_params)
    family = model.family()
    ts = TrajectorySet.load(trajectories) if trajectories is not None else None
    if ts is not None:
        ensure_same_env(ts, cert, what=f"the trajectories {trajectories}")
    task_list = tasks_option(model, tasks, sorted({int(i) for i in ts.task_index}) if ts is not None
                             else family.test_indices)
    policy = None
    agent_info = None
    if agent is not None:
        from certify.agents.loader import load_agent
        from verifiers.policy_networks import sb3_state_policy

        loaded = load_agent(agent, model, trust=trust_agent)
        show_warnings([loaded])
        if getattr(loaded, "kind", None) != "sb3":
            fail(f"region verification needs the agent's policy as a network (an SB3 zip); {agent!r} is a "
                 f"{getattr(loaded, 'kind', type(loaded).__name__)} agent; give --trajectories to use its "
                 "recorded actions instead")
        try:
            policy = NetworkPolicy(sb3_state_policy(loaded, model), bounds=bounds, name=loaded.name)
        except CertifyError as e:
            fail(f"agent {agent!r}: {e}")
        agent_info = loaded.describe()
    state_conds = tuple(c for c in conds if c != 3)
    try:
        regs = regions_from_spec(region, task_list, family, trajectories=ts, has_agent=policy is not None) \
            if state_conds else []
    except CertifyError as e:
        fail(f"--region {region}: {e}")
    if state_conds and not regs:
        fail(f"no regions: {region!r} over tasks {task_list} gave none")
    if any(r.low.size != model.state_dim for r in regs):
        fail(f"--region {region!r}: regions of {env_name} states need {model.state_dim} numbers per bound")
    settings = RunSettings(conditions=state_conds, bounds=bounds, reach_avoid=not plain,
                           search=SearchSettings(timeout_s=timeout, max_boxes=max_boxes, seed=seed))
    if not quiet:
        console.print(f"verifying {len(regs)} regions x {len(state_conds)} condition(s) ({region}, tasks "
                      f"{task_list})" + (f" and condition 3 on {len(task_list)} task boundaries" if 3 in conds else ""))
    with progress_bar("verifying regions", len(regs) * len(state_conds), enabled=not quiet) as update:
        records = run_regions(layered, model, regs, agent=policy, settings=settings,
                              progress=counting(update)) if state_conds else []
    if 3 in conds:
        records += run_boundary(layered, model, task_list, settings)
    out = Path(output)
    meta = {"certificate": str(certificate), "certificate_sha256": certificate_sha256(certificate),
            "certificate_kind": cert.kind, "env": env_name, "region": region, "tasks": task_list,
            "agent": agent_info, "trajectories": None if trajectories is None else str(trajectories),
            "conditions": list(conds), "reach_avoid": not plain, "timeout_s": timeout, "max_boxes": max_boxes,
            "bounds": bounds,
            "eps": cert.eps_table(task_list),
            "provenance": provenance(seeds={"falsifier": seed},
                                     inputs={k: p for k, p in (("certificate", certificate),
                                                               ("trajectories", trajectories)) if p is not None})}
    files = [write_verify_json(records, out / "verify.json", meta), plot_regions(records, out / "regions.png")]
    table = Table(title=f"{cert.kind}: region verification ({region})")
    for col in ("task", "condition", "regions", "verified", "falsified", "unknown", "timeout", "time s"):
        table.add_column(col, justify="right")
    for i in task_list:
        for c in conds:
            rs = [r for r in records if r.task == i and r.condition == c]
            if rs:
                table.add_row(str(i), str(c), str(len(rs)),
                              *(str(sum(r.status == s for r in rs)) for s in ("verified", "falsified", "unknown",
                                                                             "timeout")),
                              f"{sum(r.time_s for r in rs):.1f}")
    console.print(table)
    console.print(f"wrote {', '.join(str(f) for f in files)}")


CONDITION_NAMES = {"1": 1, "2": 2, "3": 3, "unsafe": "unsafe"}


def _parse_conditions(text: str) -> tuple[int | str, ...]:
    """``--conditions``: comma-separated 1, 2, 3 and unsafe (one line and exit 2 for anything else)."""
    names = [c.strip().lower() for c in text.split(",") if c.strip()]
    bad = [c for c in names if c not in CONDITION_NAMES]
    if not names or bad:
        fail(f"--conditions: region verification checks conditions 1, 2, 3 and unsafe (comma-separated), "
             f"got {text!r}")
    return tuple(sorted({CONDITION_NAMES[c] for c in names}, key=str))


def _check_region(region: str) -> None:
    """Refuse a ``tube:R`` whose radius is not a finite number >= 0, before anything is loaded."""
    import math

    kind, _, arg = region.partition(":")
    if kind == "tube":
        try:
            radius = float(arg)
        except ValueError:
            fail(f"--region {region}: the tube radius R of tube:R must be a number, got {arg!r}")
        if not (math.isfinite(radius) and radius >= 0):
            fail(f"--region {region}: the tube radius R of tube:R must be a finite number >= 0, got {arg!r}")


def register(app: typer.Typer) -> None:
    app.command("verify")(verify_command)
