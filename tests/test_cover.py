"""The oracle cover (certify.cover): solving, replay-consistent, filtered by the margin rule, deterministic."""

import numpy as np
import pytest

from certify.cover import (
    CoverConfig,
    CoverStart,
    checked_transitions,
    feasible,
    invert_relative,
    max_feasible_length,
    new_relative_starts,
    oracle_cover,
    plan_start,
    sound_fraction,
)
from certify.rollout import replay

# a small cover of Car-Parking: one nominal start per training task, one perturbed and one random start each
SMALL = CoverConfig(planners=("casadi",), perturbed=1, scripted=0, random=1, relative=0, shorten=0)


@pytest.fixture(scope="module")
def small_cover(parking):
    return oracle_cover(parking, SMALL, episodes=1, seed=0)


def test_every_cover_trajectory_solves_its_task_and_replays_bit_for_bit(parking, small_cover):
    family = parking.family()
    sources = small_cover.meta["cover"]["source"]
    assert {"nominal", "perturbed", "random"} <= set(sources)
    assert len(small_cover.meta["episode_of"]) == len(small_cover)
    for k, traj in enumerate(small_cover):
        task = family.task(traj.task_index)
        assert traj.task_index in family.train_indices
        assert traj.solved and traj.goal_mask[-1] and not traj.goal_mask[:-1].any()
        assert traj.n_transitions <= task.horizon
        assert not parking.violates(traj.states).any()
        states, _, reached, violated_at = replay(parking, traj.states[0], traj.actions, traj.task_index, task=task)
        assert reached and violated_at is None
        np.testing.assert_array_equal(states, traj.states)
        if sources[k] != "nominal":  # cover starts are off the nominal start, outside the goal, safe
            assert not task.goal.contains(traj.states[0])


def test_episode_numbers_are_unique_per_task_and_never_pair_cover_trajectories(small_cover):
    ep = np.asarray(small_cover.meta["episode_of"])
    src = np.asarray(small_cover.meta["cover"]["source"])
    pairs = set(zip(small_cover.task_index.tolist(), ep.tolist(), strict=True))
    assert len(pairs) == len(small_cover)
    assert (ep[src == "nominal"] == 0).all()
    cover = {(i, e) for i, e, s in zip(small_cover.task_index, ep, src, strict=True) if s != "nominal"}
    assert not any((i + 1, e) in cover for i, e in cover)  # condition-3 pairing by episode: none between cover plans


def test_the_feasibility_rule_is_the_margin_rule_bound():
    # (1 + slack) f l / N < 1 - 2 delta: f = 1, slack 0.25, N = 80 admits l <= 63 (63 * 1.25 / 80 = 0.984)
    assert max_feasible_length(80, 1.0, 0.25) == 63
    assert feasible(63, 80, 1.0, 0.25) and not feasible(64, 80, 1.0, 0.25)
    # the lenient rule (f = 0.25, slack 3) admits everything short of the horizon
    assert max_feasible_length(80, 0.25, 3.0) == 79
    assert 1.0 - 2e-6 < sound_fraction() <= 1.0


def test_the_filter_drops_exactly_the_infeasible_plans(parking, small_cover):
    # a strict rule (f = 1, slack 1: (k + l) / N < 1/2) drops the nominal parking plans (about 0.65 N);
    # every kept plan, with the steps its start was reached in, is feasible; every dropped one is not,
    # or found no plan within the room the rule leaves it
    f, slack = 1.0 - 1e-6, 1.0
    ts = oracle_cover(parking, SMALL, episodes=1, seed=0, fraction=f, slack=slack)
    family = parking.family()
    cover = ts.meta["cover"]
    for traj, k in zip(ts, cover["elapsed"], strict=True):
        assert feasible(k + checked_transitions(traj), family.task(traj.task_index).horizon, f, slack)
    dropped = cover["dropped"]
    assert any(d["source"] == "nominal" for d in dropped)
    for d in dropped:
        horizon = family.task(d["task_index"]).horizon
        if d["reason"].startswith("infeasible for the margin rule"):
            assert d["steps"] == 0 or not feasible(d["elapsed"] + d["checked"], horizon, f, slack)
        else:
            assert d["reason"].startswith("no plan within the rule's room")
    counts = cover["counts"]
    assert sum(c["kept"] for c in counts.values()) == len(ts)
    assert sum(c["infeasible"] + c["unsolved"] for c in counts.values()) == len(dropped)
    # the same starts under the sound rule (slack 0.25: (k + l) / N < 0.8) keep every nominal plan
    assert small_cover.meta["cover"]["counts"]["nominal"]["kept"] == family.n_train



def test_plan_start_keeps_a_feasible_plan_and_reports_an_infeasible_one(parking):
    from certify.cover import _Planners
    from certify.tasks import start_states

    family = parking.family()
    planners = _Planners(parking, SMALL)
    start = start_states(family, [0], 1, 0)[0]
    cs = CoverStart(0, "nominal", start, 0)
    ok = plan_start(planners, cs, family.task(0), 1, SMALL, 1.0, 0.25)
    assert ok.trajectory is not None and ok.reason == ""
    strict = plan_start(planners, cs, family.task(0), 1, SMALL, 1.0, 3.0)  # l / N < 1/4: no parking plan fits
    assert strict.trajectory is None and strict.planned is not None and strict.reason.startswith("infeasible")


def test_the_cover_is_deterministic_for_a_seed(parking, small_cover):
    again = oracle_cover(parking, SMALL, episodes=1, seed=0)
    np.testing.assert_array_equal(again.states, small_cover.states)
    np.testing.assert_array_equal(again.actions, small_cover.actions)
    assert again.meta["episode_of"] == small_cover.meta["episode_of"]
    assert again.meta["cover"]["source"] == small_cover.meta["cover"]["source"]


def test_oracle_certificate_trains_on_a_small_cover_with_zero_training_violations(parking, tmp_path):
    from certify.cover import sound_training
    from certify.evaluation import OracleCertificateConfig, oracle_certificate

    cfg = OracleCertificateConfig(episodes=1, cover=SMALL, training=sound_training())
    bundle = oracle_certificate(parking, cfg, cache_dir=tmp_path)
    assert not bundle.cached and bundle.trajectories.meta["producer"] == "certify.cover"
    assert bundle.certificate.training["log"]["violations"] == 0
    assert bundle.certificate.margins.fraction == sound_training()["fraction"]
    again = oracle_certificate(parking, cfg, cache_dir=tmp_path)
    assert again.cached and again.path == bundle.path
    # the cover is part of the cache key
    assert OracleCertificateConfig(cover=None).key(parking) != OracleCertificateConfig().key(parking)
    lenient = OracleCertificateConfig(episodes=1, cover=SMALL, training={"fraction": 0.25})
    assert cfg.key(parking) != lenient.key(parking)


def test_relative_starts_of_fetch_are_the_test_goals_mirrored_into_training_tasks():
    # Fetch's goal offset changes sign in y on the test tasks: their relative starts are new, and each one
    # maps to an exact state of every training task (affine map, a state at rest)
    from certify.envs import make_model

    fetch = make_model("fetch")
    family = fetch.family()
    targets = new_relative_starts(fetch, family, 2, 0, 0.05)
    assert len(targets) == len(family.test_indices)  # one fixed start: one target per test task
    start = np.asarray(fetch.params.start, float)
    for i in family.train_indices:
        for r in targets:
            s = invert_relative(family, r, i, start)
            assert s is not None
            np.testing.assert_allclose(family.to_relative(s, i), r, atol=1e-9)


def test_relative_starts_of_parking_are_none(parking):
    assert len(new_relative_starts(parking, parking.family(), 4, 0, 0.05)) == 0


@pytest.mark.slow
@pytest.mark.parametrize("env", ["parking", "reacher", "fetch"])
def test_the_default_cover_of_every_env_solves_and_is_feasible(env):
    from certify.cover import sound_training
    from certify.envs import make_model

    model = make_model(env)
    family = model.family()
    rule = sound_training()
    ts = oracle_cover(model, CoverConfig(), episodes=4, seed=0, fraction=rule["fraction"], slack=rule["slack"])
    assert len(ts) > 4 * family.n_train
    for traj, k in zip(ts, ts.meta["cover"]["elapsed"], strict=True):
        assert traj.solved and traj.goal_mask[-1]
        assert feasible(k + checked_transitions(traj), family.task(traj.task_index).horizon, rule["fraction"],
                        rule["slack"])


def test_scripted_runs_are_solving_feasible_cover_trajectories_apart_from_the_nominal_episodes(parking, small_cover):
    from certify.agents import load_agent

    cover = small_cover.meta["cover"]
    sources = np.asarray(cover["source"])
    runs = np.flatnonzero(sources == "run:path-follower")
    family = parking.family()
    # the path-follower from the nominal starts: kept where it solved within the rule's room, else dropped
    ts = load_agent("scripted:path-follower", parking).rollout(parking, family.train_indices, episodes=1, seed=0)
    expect = [k for k in range(len(ts)) if ts.solved[k] and feasible(
        checked_transitions(ts[k]), family.horizon(int(ts.task_index[k])), sound_fraction(), 0.25)]
    assert len(runs) == len(expect) > 0
    for k, j in zip(runs, expect, strict=True):
        np.testing.assert_array_equal(small_cover[int(k)].states, ts[j].states)
    dropped = [d for d in cover["dropped"] if d["source"] == "run:path-follower"]
    assert len(dropped) == len(ts) - len(expect)
    episodes = np.asarray(small_cover.meta["episode_of"])
    pairs = set(zip(small_cover.task_index.tolist(), episodes.tolist(), strict=True))
    assert episodes[runs].min() >= 1 and len(pairs) == len(episodes)  # the nominal starts are episode 0
    assert "run:path-follower" in cover["counts"]


def test_no_scripted_runs_when_switched_off(parking):
    import dataclasses

    cover = oracle_cover(parking, dataclasses.replace(SMALL, random=0, perturbed=0, scripted_runs=False),
                         episodes=1, seed=0)
    assert not any(s.startswith("run:") for s in cover.meta["cover"]["source"])
