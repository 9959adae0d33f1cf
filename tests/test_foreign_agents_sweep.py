"""A sweep of agents written by other tools and hand-made bad agent files, through ``certify check`` / ``compare``.

The rules (README, ``certify.cli.main``): bad input is one line on stderr and exit status 2,
never a traceback and never an "internal error"; nothing is half-written; a stranger's
file never runs code without ``--trust-agent``. What ``tests/test_agents.py``,
``tests/test_agents_rlzoo.py`` and ``tests/test_bad_inputs.py`` already cover is not
repeated here: these are the cases a sweep found mishandled.
"""

from __future__ import annotations

import io
import json
import os
import pickle
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import certify
from certify.agents import AgentLoadError, load_agent
from certify.cli import main

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]


# --- assets ----------------------------------------------------------------------------------------------------
def _ppo(path: Path, env=None, **kwargs) -> Path:
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", env or gym.make("certify/Parking-v0"), n_steps=16, batch_size=16, n_epochs=1, seed=0,
                device="cpu", **kwargs)
    model.learn(16)
    model.save(path)
    return path


@pytest.fixture(scope="module")
def assets(tmp_path_factory) -> dict[str, Path]:
    from certify.certificates import train_certificate
    from certify.policies import ParkingPathFollower
    from certify.rollout import rollout

    d = tmp_path_factory.mktemp("foreign")
    parking = certify.make_model("parking")
    follower = rollout(parking, ParkingPathFollower(parking), range(5), episodes=1, seed=0)
    cert, _ = train_certificate(follower, parking.family(), model="mlp", seed=0, max_steps=20, min_steps=0)
    cert.save(d / "cert.pt")
    return {"dir": d, "cert": d / "cert.pt", "ppo": _ppo(d / "ppo.zip")}


def _members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as z:
        return {name: z.read(name) for name in z.namelist()}


def _write_zip(path: Path, members: dict[str, bytes], **kwargs) -> Path:
    with zipfile.ZipFile(path, "w", **kwargs) as z:
        for name, raw in members.items():
            z.writestr(name, raw)
    return path


def _with_weights(src: Path, dst: Path, edit) -> Path:
    members = _members(src)
    state = torch.load(io.BytesIO(members["policy.pth"]), weights_only=True)
    buf = io.BytesIO()
    torch.save(edit(state), buf)
    return _write_zip(dst, {**members, "policy.pth": buf.getvalue()})


def _with_data(src: Path, dst: Path, edit) -> Path:
    members = _members(src)
    data = json.loads(members["data"])
    edit(data)
    return _write_zip(dst, {**members, "data": json.dumps(data).encode()})


def _check(assets, agent, out: Path, *extra: str) -> list[str]:
    return ["check", "--agent", str(agent), "--env", "parking", "--certificate", str(assets["cert"]), "--tasks", "5-6",
            "--episodes", "1", "-q", "-o", str(out), *extra]


def _one_line_exit_2(capsys, argv: list[str], needle: str) -> str:
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, (code, err)
    assert len(err.splitlines()) == 1 and err.startswith("certify: error:") and "internal error" not in err, err
    assert needle in err, err
    return err


def _nan(state: dict) -> dict:
    return {k: torch.full_like(v, float("nan")) if v.is_floating_point() else v for k, v in state.items()}


# --- 1. NaN weights: the rollout reports non-finite actions, not torch's distribution check -------------------
@pytest.mark.parametrize("algo", ["PPO", "SAC"])
def test_nan_weights_are_reported_as_non_finite_actions(assets, tmp_path, capsys, algo):
    if algo == "PPO":
        src = assets["ppo"]
    else:
        from stable_baselines3 import SAC

        src = tmp_path / "sac.zip"
        SAC("MlpPolicy", gym.make("certify/Parking-v0"), learning_starts=8, batch_size=8, buffer_size=64, seed=0,
            device="cpu", policy_kwargs={"net_arch": [8]}).learn(16).save(src)
    bad = _with_weights(src, tmp_path / "nan.zip", _nan)
    out = tmp_path / "out"
    err = _one_line_exit_2(capsys, _check(assets, bad, out), "non-finite actions")
    assert "nan.zip" in err  # names the agent
    assert not out.exists()
    # the same under --trust-agent (SB3's own predict)
    _one_line_exit_2(capsys, _check(assets, bad, out, "--trust-agent"), "non-finite actions")
    assert not out.exists()


def test_distribution_checks_are_restored_after_prediction(assets, tmp_path):
    parking = certify.make_model("parking")
    before = torch.distributions.Distribution._validate_args
    agent = load_agent(str(assets["ppo"]), parking)
    agent.policy(np.zeros((3, 4), dtype=np.float32))
    assert torch.distributions.Distribution._validate_args == before


# --- 2. absurd sizes declared in data: refused before anything is allocated ------------------------------------
def _discrete(n: int):
    return lambda d: d.update(action_space={":type:": "<class 'gymnasium.spaces.discrete.Discrete'>", "n": n})


SIZE_CASES = {
    "net-arch-negative": (lambda d: d.update(policy_kwargs={"net_arch": [-5]}), "net_arch"),
    "net-arch-huge": (lambda d: d.update(policy_kwargs={"net_arch": [10**9, 10**9]}), "net_arch"),
    "net-arch-dict-huge": (lambda d: d.update(policy_kwargs={"net_arch": {"pi": [10**9], "vf": [8]}}), "net_arch"),
    "discrete-huge": (_discrete(10**15), "action_space"),
    "dict-entry-huge": (lambda d: d.update(observation_space={
        ":type:": "<class 'gymnasium.spaces.dict.Dict'>",
        "spaces": "{'a': Box(-1.0, 1.0, (99999999999,), float32)}"}), "observation_space"),
    "box-huge-scalar-bounds": (lambda d: d["observation_space"].update(_shape=[10**11], low=-1.0, high=1.0),
                               "observation_space"),
}


@pytest.mark.parametrize("case", sorted(SIZE_CASES))
def test_absurd_declared_sizes_are_refused_as_bad_input(assets, tmp_path, capsys, case):
    edit, needle = SIZE_CASES[case]
    bad = _with_data(assets["ppo"], tmp_path / f"{case}.zip", edit)
    out = tmp_path / "out"
    err = _one_line_exit_2(capsys, _check(assets, bad, out), needle)
    assert err.count(str(bad)) == 1  # the path once: no refusal wrapped in another
    assert not out.exists()
    # env inference (no --env) reads the spaces too
    argv = [a for a in _check(assets, bad, out) if a not in ("--env", "parking")]
    _one_line_exit_2(capsys, argv, "")
    assert not out.exists()


# --- 3. a policy.pth that is a dict, but not of named tensors -------------------------------------------------
def test_policy_pth_dict_of_other_things_is_refused(assets, tmp_path, capsys):
    bad = _with_weights(assets["ppo"], tmp_path / "odd.zip", lambda s: {**s, 2: "x"})
    _one_line_exit_2(capsys, _check(assets, bad, tmp_path / "out"), "policy.pth")
    bad = _with_weights(assets["ppo"], tmp_path / "odd2.zip", lambda s: {**s, "action_net.bias": [0.0, 0.0]})
    _one_line_exit_2(capsys, _check(assets, bad, tmp_path / "out"), "policy.pth")


# --- 4. torch's own warnings never add lines to a refusal -------------------------------------------------------
class _Payload:
    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def test_raw_pickle_policy_pth_is_one_line_on_real_stderr(assets, tmp_path):
    marker = tmp_path / "pwned"
    members = _members(assets["ppo"])
    bad = _write_zip(tmp_path / "raw.zip", {**members, "policy.pth": pickle.dumps({"x": _Payload(marker)}, 4)})
    env = {**os.environ, "PYTHONPATH": str(ROOT), "CERTIFY_CACHE": str(tmp_path / "cache")}
    for extra, needle in (((), "policy.pth is not a plain state dict"), (("--trust-agent",), "plain SB3 loading")):
        proc = subprocess.run([sys.executable, "-m", "certify.cli", *_check(assets, bad, tmp_path / "out", *extra)],
                              capture_output=True, text=True, env=env, timeout=120)
        err = proc.stderr.strip()
        assert proc.returncode == 2 and len(err.splitlines()) == 1, err
        assert needle in err, err
        assert not (tmp_path / "out").exists()
    assert not marker.exists()  # SB3 itself reads policy.pth weights-only, even under trust


# --- 5. a zip cut at its end is reported as damaged, not as "no member 'data'" ---------------------------------
def test_zip_cut_at_its_end_is_reported_truncated(assets, tmp_path, capsys):
    raw = assets["ppo"].read_bytes()
    cut = tmp_path / "cut.zip"
    cut.write_bytes(raw[:-200])  # zipfile then finds the archive embedded in an inner .pth member
    _one_line_exit_2(capsys, _check(assets, cut, tmp_path / "out"), "truncated")


# --- 6. members whose declared size is huge are not read into memory -------------------------------------------
def test_zip_bomb_member_is_refused_by_its_declared_size(assets, tmp_path, capsys, monkeypatch):
    from certify.agents import sb3

    members = _members(assets["ppo"])
    data = json.loads(members["data"])
    data["padding"] = " " * (2 * 2**20)
    bomb = _write_zip(tmp_path / "bomb.zip", {**members, "data": json.dumps(data).encode()},
                      compression=zipfile.ZIP_DEFLATED)
    assert bomb.stat().st_size < 2**20
    monkeypatch.setitem(sb3.MEMBER_LIMITS, "data", 2**20)  # the real limit is larger; the rule is the same
    _one_line_exit_2(capsys, _check(assets, bomb, tmp_path / "out"), "member 'data' declares")


# --- 7. compare: an agent that fails its rollout leaves no output folder --------------------------------------
def test_compare_writes_nothing_when_a_later_agent_fails(assets, tmp_path, capsys):
    bad = _with_weights(assets["ppo"], tmp_path / "nan.zip", _nan)
    out = tmp_path / "out"
    argv = ["compare", "--agent", str(assets["ppo"]), "--agent", str(bad), "--env", "parking", "--certificate",
            str(assets["cert"]), "--tasks", "5-6", "--episodes", "1", "-q", "-o", str(out)]
    _one_line_exit_2(capsys, argv, "non-finite actions")
    assert not out.exists(), sorted(p.name for p in out.rglob("*"))


# --- 8. a VecNormalize of Dict observations is refused for what it is, without asking for trust ---------------
def test_dict_vecnormalize_is_refused_as_unsupported_without_trust_advice(tmp_path):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from certify.agents.vecnormalize import VecNormalizeError, read_vecnormalize

    pytest.importorskip("gymnasium_robotics")
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("certify/FetchReach-v0")]), norm_obs=True, norm_reward=False,
                        norm_obs_keys=["observation", "desired_goal"])
    venv.save(str(tmp_path / "vecnormalize.pkl"))
    with pytest.raises(VecNormalizeError) as e:
        read_vecnormalize(tmp_path / "vecnormalize.pkl")
    assert "dict observations is not supported" in str(e.value) and "--trust-agent" not in str(e.value)


# --- 9. a folder named like an agent zip ------------------------------------------------------------------------
def test_folder_named_zip_is_called_a_folder(assets, tmp_path, capsys):
    folder = tmp_path / "agent.zip"
    folder.mkdir()
    _one_line_exit_2(capsys, _check(assets, folder, tmp_path / "out"), "a folder, not an agent zip")
    with pytest.raises(AgentLoadError, match="a folder"):
        load_agent(str(folder), certify.make_model("parking"))
    # the same for --certificate
    cert_folder = tmp_path / "cert.pt"
    cert_folder.mkdir()
    argv = _check(assets, assets["ppo"], tmp_path / "out")
    argv[argv.index("--certificate") + 1] = str(cert_folder)
    _one_line_exit_2(capsys, argv, "a folder, not a certificate file")
    assert not (tmp_path / "out").exists()


# --- stock agents not covered elsewhere still load and predict exactly like SB3 ---------------------------------
def test_more_stock_policies_predict_like_sb3(tmp_path):
    import sb3_contrib
    from stable_baselines3 import PPO, SAC

    parking = certify.make_model("parking")
    env = gym.make("certify/Parking-v0")
    off = {"learning_starts": 8, "batch_size": 8, "buffer_size": 64}
    made = {
        "sac-dict-net-arch": SAC("MlpPolicy", env, policy_kwargs={"net_arch": {"pi": [16, 8], "qf": [12]}}, **off),
        "ppo-squash-sde": PPO("MlpPolicy", env, n_steps=16, batch_size=16, n_epochs=1, use_sde=True,
                              policy_kwargs={"squash_output": True, "normalize_images": False}),
        "ars-mlp": sb3_contrib.ARS("MlpPolicy", env, n_delta=1, policy_kwargs={"net_arch": [8]}),
    }
    obs = np.random.default_rng(0).uniform(-3, 3, size=(32, 4)).astype(np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, model in made.items():
            model.learn(16)
            model.save(tmp_path / f"{name}.zip")
            agent = load_agent(str(tmp_path / f"{name}.zip"), parking)
            ref = type(model).load(tmp_path / f"{name}.zip", device="cpu")
            np.testing.assert_array_equal(agent.policy(obs), ref.predict(obs, deterministic=True)[0], err_msg=name)
