"""Issue 13, agent loading: rl-zoo run folders, env inference, HER under trust, refusal messages, warnings, inputs.

The rl-zoo run folder is hand-made in rl-zoo's layout (``rl_zoo3.exp_manager``): stock SB3
PPO under VecNormalize saved as ``ENV.zip``, ``best_model.zip`` and two checkpoints, with
``ENV/vecnormalize.pkl`` and ``ENV/args.yml`` / ``ENV/config.yml`` (``tests/data/rlzoo/``,
written by ``yaml.dump`` of rl-zoo's OrderedDicts, as rl-zoo's train does).
"""

from __future__ import annotations

import pickle
import shutil
import zipfile
from pathlib import Path

import gymnasium as gym
import pytest
import torch
from test_agents import _rewrite_data  # one copy of the zip-editing helper

import certify
from certify.agents import AgentLoadError, load_agent
from certify.agents.errors import EnvInferenceError, RunFolderError
from certify.agents.infer import infer_env
from certify.agents.rlzoo import read_zoo_yaml, resolve_run_zip, run_params
from certify.cli import main

torch.set_num_threads(1)
DATA = Path(__file__).parent / "data" / "rlzoo"
ENV = "certify-Parking-v0"


def _ppo(env, **kwargs):
    from stable_baselines3 import PPO

    return PPO("MlpPolicy", env, n_steps=32, batch_size=16, n_epochs=1, seed=0, device="cpu",
               policy_kwargs={"net_arch": [16]}, **kwargs)


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    """logs/ppo/certify-Parking-v0_1 (full run) and _2 (final model only), as rl-zoo's train lays them out."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    root = tmp_path_factory.mktemp("zoo") / "logs"
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("certify/Parking-v0")]), norm_obs=True, norm_reward=False)
    model = _ppo(venv)
    for exp in (1, 2):
        run = root / "ppo" / f"{ENV}_{exp}"
        (run / ENV).mkdir(parents=True)
        model.learn(32)
        model.save(run / f"{ENV}.zip")
        venv.save(str(run / ENV / "vecnormalize.pkl"))
        for name in ("args.yml", "config.yml"):
            shutil.copy(DATA / name, run / ENV / name)
    run1 = root / "ppo" / f"{ENV}_1"
    for name in ("best_model.zip", "rl_model_64_steps.zip", "rl_model_128_steps.zip"):
        shutil.copy(run1 / f"{ENV}.zip", run1 / name)
    return root


def _copy_run(logs: Path, dst: Path) -> Path:
    shutil.copytree(logs / "ppo" / f"{ENV}_1", dst)
    return dst


# --- 1. VecNormalize of a renamed run folder; a warning when none is found ---------------------------
def test_renamed_run_folder_still_finds_vecnormalize_through_the_env_id(logs, tmp_path, parking):
    run = _copy_run(logs, tmp_path / "my-best-run")
    agent = load_agent(str(run / "best_model.zip"), parking)
    assert agent.describe()["vecnormalize"]["path"] == str(run / ENV / "vecnormalize.pkl")
    assert agent.describe()["rl_zoo"]["env_id"] == "certify/Parking-v0" and not agent.warnings
    # the statistics are found from the env id even with no rl-zoo yml beside them
    for name in ("args.yml", "config.yml"):
        (run / ENV / name).unlink()
    (run / "other").mkdir()
    (run / "other" / "config.yml").write_text("normalize: false\n")
    assert load_agent(str(run / "best_model.zip"), parking).describe()["vecnormalize"] is not None


def test_agent_that_looks_normalized_without_statistics_warns(logs, tmp_path, parking):
    run = _copy_run(logs, tmp_path / "run")
    (run / ENV / "vecnormalize.pkl").unlink()
    agent = load_agent(str(run / f"{ENV}.zip"), parking)
    assert agent.describe()["vecnormalize"] is None
    assert len(agent.warnings) == 1 and "config.yml says normalize" in agent.warnings[0]
    assert agent.describe()["warnings"] == list(agent.warnings)
    # a bare zip: the data's _last_original_obs says it trained under VecNormalize
    bare = tmp_path / "bare" / "ppo.zip"
    bare.parent.mkdir()
    shutil.copy(run / f"{ENV}.zip", bare)
    (w,) = load_agent(str(bare), parking).warnings
    assert "_last_original_obs" in w and "no vecnormalize.pkl was found" in w
    # an agent trained without normalization: no warning
    plain = tmp_path / "plain.zip"
    m = _ppo(gym.make("certify/Parking-v0"))
    m.learn(32)
    m.save(plain)
    assert load_agent(str(plain), parking).warnings == ()


def test_rl_zoo_yaml_is_read_without_pyyaml_or_code():
    args, config = read_zoo_yaml(DATA / "args.yml"), read_zoo_yaml(DATA / "config.yml")
    assert args["env"] == "certify/Parking-v0" and args["algo"] == "ppo" and args["seed"] == 0
    assert args["hyperparams"] == {"normalize": "dict(norm_obs=True, norm_reward=False)"}
    assert config["normalize"] == "dict(norm_obs=True, norm_reward=False)" and config["n_timesteps"] == 500.0
    assert read_zoo_yaml(DATA / "missing.yml") == {}


# --- 2. inferring the family ---------------------------------------------------------------------------
def test_infer_env_from_rl_zoo_record_and_from_spaces(logs, tmp_path, stock_fetch_zip, monkeypatch):
    inf = infer_env(logs / "ppo" / f"{ENV}_1" / "best_model.zip")
    assert (inf.env, inf.source, inf.detail) == ("parking", "rl-zoo", "certify/Parking-v0")
    fetch = infer_env(stock_fetch_zip)  # a stock SB3 HER zip, no rl-zoo folder
    assert (fetch.env, fetch.source) == ("fetch", "spaces")
    from stable_baselines3 import PPO

    pendulum = tmp_path / "pendulum.zip"
    PPO("MlpPolicy", gym.make("Pendulum-v1"), n_steps=16, batch_size=16, n_epochs=1, seed=0).save(pendulum)
    with pytest.raises(EnvInferenceError, match="fits none of the environments fetch, parking, reacher"):
        infer_env(pendulum)
    # two registered envs with the same spaces: refused, naming both
    import certify.envs as envs

    real = envs.make_model
    monkeypatch.setattr(envs, "env_names", lambda: ["parking", "parking-copy"])
    monkeypatch.setattr(envs, "make_model", lambda name, **kw: real("parking", **kw))
    with pytest.raises(EnvInferenceError, match=r"fits several environments \(parking, parking-copy\)"):
        infer_env(_plain_parking(tmp_path))


def _plain_parking(tmp_path: Path) -> Path:
    path = tmp_path / "parking.zip"
    _ppo(gym.make("certify/Parking-v0")).save(path)
    return path


# --- 3. -f logs --algo ppo --env ENV [--exp-id N] [--load-best] -----------------------------------------
def test_resolve_run_zip_follows_rl_zoo_enjoy(logs):
    ppo = logs / "ppo"
    assert resolve_run_zip(logs, "ppo", "certify/Parking-v0") == ppo / f"{ENV}_2" / f"{ENV}.zip"  # latest
    assert resolve_run_zip(logs, "ppo", "parking", exp_id=1) == ppo / f"{ENV}_1" / f"{ENV}.zip"  # short name
    assert resolve_run_zip(logs, "ppo", "certify/Parking-v0", exp_id=1, load_best=True) == \
        ppo / f"{ENV}_1" / "best_model.zip"
    assert resolve_run_zip(logs, "ppo", "certify/Parking-v0", exp_id=1, load_checkpoint=64).name == \
        "rl_model_64_steps.zip"
    assert resolve_run_zip(logs, "ppo", "certify/Parking-v0", exp_id=1, load_last_checkpoint=True).name == \
        "rl_model_128_steps.zip"  # by step count, not by name
    cases = [
        (dict(folder=logs / "nope", algo="ppo", env="parking"), "no such log folder"),
        (dict(folder=logs, algo="sac", env="parking"), "algorithms in .*: ppo"),
        (dict(folder=logs, algo="ppo", env="reacher"), "no run folder certify-Reacher-v0_N"),
        (dict(folder=logs, algo="ppo", env="parking", exp_id=7), f"runs of parking there: {ENV}_1, {ENV}_2"),
        (dict(folder=logs, algo="ppo", env="parking", load_best=True), "best_model.zip: no such agent zip"),
        (dict(folder=logs, algo="ppo", env="parking", load_last_checkpoint=True), "no checkpoint"),
        (dict(folder=logs, algo="ppo", env="parking", load_best=True, load_checkpoint=5), "give one of them"),
    ]
    for kwargs, needle in cases:
        with pytest.raises(RunFolderError, match=needle) as e:
            resolve_run_zip(**kwargs)
        assert "\n" not in str(e.value)


# --- 4. HER under --trust-agent ----------------------------------------------------------------------------
def test_trusted_her_zip_loads_with_an_env_built_from_the_model(stock_fetch_zip):
    fetch = certify.make_model("fetch")
    trusted = load_agent(str(stock_fetch_zip), fetch, trust=True)
    safe = load_agent(str(stock_fetch_zip), fetch)
    import numpy as np

    rng = np.random.default_rng(0)
    obs = {"observation": rng.normal(size=(5, 10)), "achieved_goal": rng.normal(size=(5, 3)),
           "desired_goal": rng.normal(size=(5, 3))}
    assert trusted.describe()["trusted"] is True
    np.testing.assert_array_equal(trusted.policy(obs), safe.policy(obs))


# --- 5. refusal messages --------------------------------------------------------------------------------------
def _with_pickled_weights(src: Path, dst: Path) -> Path:
    import io

    buf = io.BytesIO()
    torch.save({"layer": torch.nn.Linear(2, 2)}, buf)  # a module, not a state dict: weights-only refuses it
    with zipfile.ZipFile(src) as z, zipfile.ZipFile(dst, "w") as out:
        for name in z.namelist():
            out.writestr(name, buf.getvalue() if name == "policy.pth" else z.read(name))
    return dst


def test_policy_pth_refusal_is_clean_and_no_trust_advice_under_trust(tmp_path, parking, capsys):
    bad = _with_pickled_weights(_plain_parking(tmp_path), tmp_path / "pickled.zip")
    with pytest.raises(AgentLoadError) as e:
        load_agent(str(bad), parking)
    msg = str(e.value)
    assert "\x1b" not in msg and "Unsupported global" in msg and "--trust-agent" in msg and len(msg) < 400
    assert main(["rollout", "--agent", str(bad), "--tasks", "0", "--trust-agent", "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "\x1b" not in err and "--trust-agent" not in err and "Traceback" not in err


def test_cnn_and_dqn_are_refused_for_what_they_are(tmp_path, parking):
    def to_cnn(data):
        entry = data["policy_class"]
        for k, v in entry.items():
            if isinstance(v, str) and "ActorCriticPolicy." in v:
                entry[k] = v.replace("ActorCriticPolicy.", "ActorCriticCnnPolicy.")
        entry[":serialized:"] = "not-a-pickle"  # what identifies it is the JSON summary alone

    cnn = _rewrite_data(_plain_parking(tmp_path), tmp_path / "cnn.zip", to_cnn)
    with pytest.raises(AgentLoadError, match="CNN policies are not supported") as e:
        load_agent(str(cnn), parking)
    assert "--trust-agent" not in str(e.value)
    from stable_baselines3 import DQN

    dqn = tmp_path / "dqn.zip"
    DQN("MlpPolicy", gym.make("CartPole-v1"), learning_starts=8, buffer_size=64, seed=0, device="cpu",
        policy_kwargs={"net_arch": [8]}).save(dqn)
    for trust in (False, True):
        with pytest.raises(AgentLoadError, match="DQN is a discrete-action algorithm, not supported") as e:
            load_agent(str(dqn), parking, trust=trust)
        assert "not a known SB3 algorithm" not in str(e.value)
    with pytest.raises(AgentLoadError, match="discrete-action"):
        load_agent(str(dqn), parking, trust=True, algo="dqn")


# --- 6. a vecnormalize.pkl that is no VecNormalize, under trust ------------------------------------------------
def test_trusted_vecnormalize_that_is_not_one_is_one_line(tmp_path, parking, capsys):
    folder = tmp_path / "agent"
    folder.mkdir()
    shutil.copy(_plain_parking(tmp_path), folder / "ppo.zip")
    (folder / "vecnormalize.pkl").write_bytes(pickle.dumps({"obs_rms": [1, 2]}))
    with pytest.raises(AgentLoadError, match="holds a dict, not a VecNormalize object"):
        load_agent(str(folder / "ppo.zip"), parking, trust=True)
    (folder / "vecnormalize.pkl").write_bytes(b"\x80\x04garbage")
    assert main(["rollout", "--agent", str(folder / "ppo.zip"), "--trust-agent", "--tasks", "0", "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert "not a readable vecnormalize.pkl" in err and len(err.splitlines()) == 1 and "Traceback" not in err


# --- 7. gymnasium's NormalizeObservation ---------------------------------------------------------------------------
def test_agent_trained_under_normalize_observation_warns(tmp_path, parking):
    path = tmp_path / "normobs.zip"
    m = _ppo(gym.wrappers.NormalizeObservation(gym.make("certify/Parking-v0")))
    m.learn(32)
    m.save(path)
    (w,) = load_agent(str(path), parking).warnings
    assert "unbounded observation space" in w and "NormalizeObservation" in w
    assert load_agent(str(_plain_parking(tmp_path)), parking).warnings == ()


# --- 8. input files for provenance -----------------------------------------------------------------------------------
def test_input_files_name_the_zip_and_its_vecnormalize(logs, parking):
    run = logs / "ppo" / f"{ENV}_1"
    agent = load_agent(str(run / f"{ENV}.zip"), parking)
    assert agent.input_files() == {"agent": run / f"{ENV}.zip", "vecnormalize": run / ENV / "vecnormalize.pkl"}
    assert load_agent("scripted:path-follower", parking).input_files() == {}
    assert run_params(run / f"{ENV}.zip").algo == "ppo"


def test_an_off_policy_zip_without_vecnormalize_gets_no_normalization_warning(tmp_path, parking):
    """SB3's off-policy loop stores _last_original_obs whether or not VecNormalize ran: no evidence there."""
    import gymnasium as gym
    from stable_baselines3 import SAC

    from certify.agents import load_agent

    sac = SAC("MlpPolicy", gym.make("certify/Parking-v0"), learning_starts=10, buffer_size=200,
              policy_kwargs=dict(net_arch=[8]), seed=0, device="cpu")
    sac.learn(40)
    sac.save(tmp_path / "sac.zip")
    assert not any("normaliz" in w for w in load_agent(str(tmp_path / "sac.zip"), parking).warnings)
