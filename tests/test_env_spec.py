"""One EnvSpec per environment: every spec's hooks resolve, a fourth environment plugs in by one spec, and a
missing extra is one line naming what to install."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import certify
from certify.envs import EnvSpec, MissingExtraError, env_names, env_spec, make_model, registry, spec_of
from certify.envs.spec import load, register
from certify.errors import CertifyError, UnknownNameError
from certify.policies import scripted_names, scripted_policy
from certify.rollout import rollout
from planners import get_planner, plan_tasks
from planners.adapter import PlanningAdapter, adapter_for

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
import own_environment  # noqa: E402  (registers "point" on import)

registry.pop("point", None)  # registered only while this module's tests run (other tests see the shipped three)


@pytest.fixture(autouse=True, scope="module")
def point_registered():
    register(own_environment.SPEC)
    yield
    registry.pop("point", None)


@pytest.mark.parametrize("name", ["parking", "reacher", "fetch"])
def test_every_shipped_spec_resolves_its_hooks(name):
    spec = env_spec(name)
    assert spec.name == name and env_spec(spec.id) is spec and spec.id in gym.registry
    for ref in (spec.model, spec.entry_point, spec.adapter, spec.tracker, spec.hold, *spec.scripted.values()):
        if ref is not None:
            assert callable(load(ref)), ref
    assert set(spec.scripted) <= set(scripted_names(name)) and "random" in scripted_names(name)


def test_lookup_by_name_or_id_and_unknown_names():
    assert {"parking", "reacher", "fetch", "point"} <= set(env_names())
    assert make_model("certify/Parking-v0").name == "parking"
    with pytest.raises(UnknownNameError, match="unknown environment 'nope'; choose one of: .*parking"):
        make_model("nope")


def test_specs_hold_what_the_tables_did():
    parking, reacher = make_model("parking"), make_model("reacher")
    assert spec_of(parking) is env_spec("parking") and spec_of(reacher).name == "reacher"
    assert not parking.needs_simulator and reacher.joint_space and not parking.joint_space
    state = np.array([0.0, 0.0, 0.0, 3.0])
    hold = load(env_spec("parking").hold)(parking, state)
    assert hold[0] < 0 and hold[1] == 0  # brakes, steering straight
    np.testing.assert_array_equal(load(env_spec("reacher").hold)(reacher, np.zeros(5)), np.zeros(2))
    with pytest.raises(TypeError, match="joint space"):
        get_planner("ompl-joint", parking)


def test_a_fourth_environment_plugs_in_by_one_spec():
    model = make_model("point", shift=0.4)
    assert isinstance(model, own_environment.PointModel) and model.params.shift == 0.4
    assert type(adapter_for(model)) is PlanningAdapter  # no adapter named: the generic one
    family = model.family()
    ts, results = plan_tasks(get_planner("casadi", model), model, [0, 4], episodes=2, seed=0)
    assert len(ts) == 4, [r.result.reason for r in results]
    for r in results:
        traj = r.result.trajectory
        assert family.task(r.task_index).goal.contains(traj.states[-1]) and not model.violates(traj.states).any()
    assert ts.meta["env"] == "point"
    assert scripted_names("point") == ["east", "random"]
    runs = rollout(model, scripted_policy("east", model), family.test_indices, episodes=2, seed=1)
    assert runs.solved.all() and len(runs) == 2 * len(family.test_indices)
    random = rollout(model, scripted_policy("random", model, seed=1), [0], episodes=3, seed=1)
    assert len(random) == 3
    with pytest.raises(UnknownNameError, match="written for point, not 'parking'"):
        scripted_policy("east", make_model("parking"))


def test_the_fourth_environments_gymnasium_env_replays_the_rollout():
    model = make_model("point")
    traj = rollout(model, scripted_policy("east", model), [2], seed=0)[0]
    env = gym.make(model.env_id, task_index=2).unwrapped
    env.reset(options={"state": traj.states[0]})
    for a in traj.actions:
        _, _, terminated, truncated, _ = env.step(a)
    np.testing.assert_array_equal(env.state, traj.states[-1])
    assert terminated and not truncated


def test_a_missing_extra_is_one_line_naming_the_pip_command(monkeypatch):
    spec = EnvSpec("needy", "certify-test/Needy-v0", own_environment.PointModel,
                   adapter="planners.arm:FetchAdapter", requires=("certify_no_such_module",), extra="robotics")
    monkeypatch.setitem(registry, spec.name, spec)
    with pytest.raises(MissingExtraError) as err:
        make_model("needy")
    assert isinstance(err.value, CertifyError) and isinstance(err.value, ImportError)
    assert str(err.value) == ("certify-test/Needy-v0 needs certify_no_such_module: "
                              "pip install 'certify[robotics]'")
    model = own_environment.PointModel()
    model.name = "needy"  # a model of the spec, made before the extra went missing
    with pytest.raises(MissingExtraError, match=r"pip install 'certify\[robotics\]'"):
        adapter_for(model)


def test_register_replaces_a_different_spec_with_a_warning(monkeypatch):
    first = EnvSpec("twin", "certify-test/Twin-v0", own_environment.PointModel)
    monkeypatch.setitem(registry, first.name, first)  # removed again after the test
    assert register(first) is first  # the same spec again: no warning
    with pytest.warns(UserWarning, match="overriding environment 'twin'"):
        register(EnvSpec("twin", "certify-test/Twin-v0", own_environment.PointModel, label="other"))
    assert registry["twin"].label == "other" and env_spec("certify-test/Twin-v0").label == "other"


def test_the_model_layer_never_imports_planners():
    code = ("import sys, certify, certify.policies; certify.make_model('reacher'); "
            "print(any(m == 'planners' or m.startswith('planners.') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_importing_certify_registers_every_spec_with_gymnasium():
    for name in ("parking", "reacher", "fetch"):
        assert env_spec(name).id in gym.registry
    assert certify.make_model("reacher").env_id == env_spec("reacher").id



def test_default_certificate_cover_starts_come_from_the_spec():
    import certify
    from certify.evaluation import OracleCertificateConfig

    parking, fetch = certify.make_model("parking"), certify.make_model("fetch")
    assert OracleCertificateConfig().resolved(parking).episodes == 8
    assert OracleCertificateConfig().resolved(fetch).episodes == 4
    assert OracleCertificateConfig(episodes=2).resolved(parking).episodes == 2
    # the resolved default and the explicit value are the same certificate (one cache entry)
    assert OracleCertificateConfig().resolved(parking).key(parking) == \
        OracleCertificateConfig(episodes=8).resolved(parking).key(parking)


def test_cover_perturbed_replays_come_from_the_spec():
    from certify.cover import CoverConfig, cover_starts
    from certify.evaluation import OracleCertificateConfig

    parking, fetch = certify.make_model("parking"), certify.make_model("fetch")
    assert (CoverConfig().resolved(fetch).perturbed, CoverConfig().resolved(fetch).action_noise) == (6, 0.6)
    assert (CoverConfig().resolved(parking).perturbed, CoverConfig().resolved(parking).action_noise) == (2, 0.3)
    own = CoverConfig(perturbed=1, action_noise=0.1)
    assert own.resolved(fetch) == own  # a value given is kept
    assert CoverConfig(perturbed=0).resolved(fetch).action_noise == 0.6
    assert OracleCertificateConfig().resolved(fetch).cover.perturbed == 6
    assert OracleCertificateConfig(cover=None).resolved(fetch).cover is None
    # the cache key hashes the numbers: the default and the explicit env values are one certificate
    assert OracleCertificateConfig().resolved(parking).key(parking) == OracleCertificateConfig(
        cover=CoverConfig(perturbed=2, action_noise=0.3)).resolved(parking).key(parking)
    assert OracleCertificateConfig().resolved(fetch).key(fetch) != OracleCertificateConfig(
        cover=CoverConfig(perturbed=2, action_noise=0.3)).resolved(fetch).key(fetch)
    # and the cover's starts read the resolved count: a Fetch nominal plan gets 6 perturbed starts, not None
    goal = np.asarray(fetch.family().task(0).goal.center[:3])

    def reach(obs):  # the greedy reach on the kinematic model's state (no MuJoCo)
        a = np.zeros((len(obs), 4))
        a[:, :3] = np.clip((goal - np.asarray(obs, float)[:, :3]) / 0.05, -1.0, 1.0)
        return a

    plan = rollout(fetch, reach, [0], episodes=1, seed=0)
    assert plan.solved.all()
    nominal = [(0, 0, plan.states[0], plan[0])]
    few = CoverConfig(scripted=0, random=0, relative=0)
    counts = [sum(s.source == "perturbed" for s in cover_starts(fetch, c, nominal, 1, 0))
              for c in (few, dataclasses.replace(few, perturbed=2))]
    assert counts[1] <= 2 < counts[0] <= 6
