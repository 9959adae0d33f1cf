"""Agents: SB3 zips written by stock SB3 load safely and predict like SB3; callables; oracles; the CLI."""

from __future__ import annotations

import base64
import json
import pickle
import types
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import certify
from certify.agents import AgentLoadError, AgentSpaceError, load_agent
from certify.agents.vecnormalize import VecNormalizeError, find_vecnormalize, read_vecnormalize
from certify.cli import main

torch.set_num_threads(1)


def _obs_batch(n: int = 64, seed: int = 0) -> np.ndarray:
    """Parking observations around the training region (float32, like ``ParkingModel.observe``)."""
    rng = np.random.default_rng(seed)
    low, high = np.array([-25.0, -1.0, -np.pi, -5.0]), np.array([2.0, 5.0, np.pi, 5.0])
    return rng.uniform(low, high, size=(n, 4)).astype(np.float32)


def _train(algo_name: str, path: Path, **kwargs) -> Path:
    """A stock SB3 agent on certify/Parking-v0, trained for a handful of steps, saved by SB3 itself."""
    import sb3_contrib
    import stable_baselines3

    algo = getattr(stable_baselines3, algo_name, None) or getattr(sb3_contrib, algo_name)
    env = gym.make("certify/Parking-v0")
    off_policy = {"learning_starts": 16, "batch_size": 16, "buffer_size": 200}
    settings = {
        "PPO": {"n_steps": 32, "batch_size": 16, "n_epochs": 1},
        "A2C": {"n_steps": 8},
        "TRPO": {"n_steps": 32, "batch_size": 16},
        "ARS": {"n_delta": 2},
        "SAC": off_policy, "TD3": off_policy, "DDPG": off_policy, "TQC": off_policy, "CrossQ": off_policy,
    }[algo_name]
    policy = kwargs.pop("policy", "MlpPolicy")
    model = algo(policy, env, seed=0, device="cpu", **settings, **kwargs)
    model.learn(400 if algo_name == "ARS" else 40)
    model.save(path)
    return path


@pytest.fixture(scope="module")
def zips(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("zips")
    return {
        "PPO": _train("PPO", d / "ppo.zip", policy_kwargs={"net_arch": {"pi": [16, 16], "vf": [8]},
                                                           "activation_fn": torch.nn.ReLU}),
        "SAC": _train("SAC", d / "sac.zip", policy_kwargs={"net_arch": [16]}),
        "TD3": _train("TD3", d / "td3.zip", policy_kwargs={"net_arch": [16, 16]}),
        "A2C": _train("A2C", d / "a2c.zip"),  # RMSprop optimizer_class in policy_kwargs (a serialized dict)
        "DDPG": _train("DDPG", d / "ddpg.zip"),
        "TQC": _train("TQC", d / "tqc.zip", policy_kwargs={"n_quantiles": 5, "net_arch": [8]}),
        "CrossQ": _train("CrossQ", d / "crossq.zip"),
        "TRPO": _train("TRPO", d / "trpo.zip", use_sde=True),
        "ARS": _train("ARS", d / "ars.zip", policy="LinearPolicy"),
    }


def _sb3_load(algo: str, path: Path):
    import sb3_contrib
    import stable_baselines3

    return (getattr(stable_baselines3, algo, None) or getattr(sb3_contrib, algo)).load(path, device="cpu")


@pytest.mark.parametrize("algo", ["PPO", "SAC", "TD3", "A2C", "DDPG", "TQC", "CrossQ", "TRPO", "ARS"])
def test_safe_load_predicts_exactly_like_sb3(zips, parking, algo):
    agent = load_agent(str(zips[algo]), parking)
    info = agent.describe()
    assert info["algorithm"] == algo and info["deterministic"] is True and info["trusted"] is False
    assert info["vecnormalize"] is None and len(info["sha256"]) == 64
    reference = _sb3_load(algo, zips[algo])
    obs = _obs_batch()
    np.testing.assert_array_equal(agent.policy(obs), reference.predict(obs, deterministic=True)[0])
    # and along a rollout: the trajectories are those SB3's own predict produces
    from certify.rollout import rollout

    ts = agent.rollout(parking, [0, 6], episodes=2, seed=3)
    ref = rollout(parking, lambda o: reference.predict(o, deterministic=True)[0], [0, 6], episodes=2, seed=3)
    np.testing.assert_array_equal(ts.states, ref.states)
    assert ts.meta["agent"]["algorithm"] == algo


def test_stochastic_predictions_are_seeded_and_leave_torch_rng_alone(zips, parking):
    agent = load_agent(str(zips["PPO"]), parking, deterministic=False)
    assert agent.describe()["deterministic"] is False
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    a = agent.rollout(parking, [1], episodes=3, seed=5)
    assert torch.equal(torch.random.get_rng_state(), before)
    b = agent.rollout(parking, [1], episodes=3, seed=5)
    np.testing.assert_array_equal(a.actions, b.actions)
    c = agent.rollout(parking, [1], episodes=3, seed=6)
    assert a.actions.shape != c.actions.shape or not np.array_equal(a.actions, c.actions)
    det = load_agent(str(zips["PPO"]), parking).rollout(parking, [1], episodes=3, seed=5)
    assert det.actions.shape != a.actions.shape or not np.array_equal(det.actions, a.actions)


class _Payload:
    """Unpickling this creates ``marker`` (a stand-in for arbitrary code in a stranger's zip)."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def _poison(src: Path, dst: Path, marker: Path) -> Path:
    """Copy ``src`` with every ":serialized:" value of ``data`` replaced by the payload."""
    payload = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
    with zipfile.ZipFile(src) as z:
        members = {name: z.read(name) for name in z.namelist()}
    data = json.loads(members["data"])
    n = 0
    for value in data.values():
        if isinstance(value, dict) and ":serialized:" in value:
            value[":serialized:"] = payload
            n += 1
    assert n >= 5  # policy_class, spaces, schedules, ...
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(dst, "w") as z:
        for name, raw in members.items():
            z.writestr(name, raw)
    return dst


def test_pickle_payload_in_serialized_fields_is_never_run(zips, parking, tmp_path):
    marker = tmp_path / "pwned"
    bad = _poison(zips["PPO"], tmp_path / "ppo.zip", marker)
    agent = load_agent(str(bad), parking)
    obs = _obs_batch()
    np.testing.assert_array_equal(agent.policy(obs), load_agent(str(zips["PPO"]), parking).policy(obs))
    assert main(["rollout", "--agent", str(bad), "--tasks", "0", "-q"]) == 0
    assert not marker.exists()
    # the payload is real: plain SB3 loading runs it (which is why it is not the default)
    from stable_baselines3 import PPO

    with pytest.raises(Exception):  # noqa: B017 - whatever SB3 makes of the payload's result
        PPO.load(bad, device="cpu")
    assert marker.exists()


def _rewrite_data(src: Path, dst: Path, edit) -> Path:
    with zipfile.ZipFile(src) as z:
        members = {name: z.read(name) for name in z.namelist()}
    data = json.loads(members["data"])
    edit(data)
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(dst, "w") as z:
        for name, raw in members.items():
            z.writestr(name, raw)
    return dst


class Swish(torch.nn.Module):
    """A custom activation: only its pickle can rebuild it."""

    def forward(self, x):
        return x * torch.sigmoid(x)


def test_what_cannot_be_rebuilt_is_refused_naming_trust_agent(tmp_path, parking, capsys):
    path = _train("PPO", tmp_path / "ppo.zip", policy_kwargs={"activation_fn": Swish, "net_arch": [8]})
    with pytest.raises(AgentLoadError, match="--trust-agent"):
        load_agent(str(path), parking)
    assert main(["rollout", "--agent", str(path), "--tasks", "0", "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert "activation_fn" in err and "--trust-agent" in err and len(err.splitlines()) == 1
    trusted = load_agent(str(path), parking, trust=True)
    assert trusted.describe()["trusted"] is True and trusted.describe()["algorithm"] == "PPO"
    from stable_baselines3 import PPO

    obs = _obs_batch()
    np.testing.assert_array_equal(trusted.policy(obs), PPO.load(path, device="cpu").predict(obs, deterministic=True)[0])
    # an unknown policy class is refused too
    odd = _rewrite_data(path, tmp_path / "odd.zip", lambda d: d["policy_class"].update(__module__="mypackage.policies"))
    with pytest.raises(AgentLoadError, match="--trust-agent"):
        load_agent(str(odd), parking)


def test_corrupt_zips_and_space_mismatch_exit_2_with_one_line(zips, tmp_path, capsys):
    garbage = tmp_path / "garbage.zip"
    garbage.write_bytes(b"PK\x03\x04 this is not a zip")
    truncated = tmp_path / "truncated.zip"
    truncated.write_bytes(zips["PPO"].read_bytes()[:1000])
    no_data = tmp_path / "nodata.zip"
    with zipfile.ZipFile(no_data, "w") as z:
        z.writestr("policy.pth", b"")
    bad_weights = tmp_path / "weights.zip"
    with zipfile.ZipFile(zips["PPO"]) as src, zipfile.ZipFile(bad_weights, "w") as z:
        for name in src.namelist():
            z.writestr(name, b"\x80\x02garbage" if name == "policy.pth" else src.read(name))
    pendulum = tmp_path / "pendulum.zip"
    from stable_baselines3 import PPO

    PPO("MlpPolicy", gym.make("Pendulum-v1"), n_steps=16, batch_size=16, n_epochs=1, seed=0).save(pendulum)
    cases = [
        (garbage, "not a readable SB3 agent zip"),
        (truncated, "not a readable SB3 agent zip"),
        (no_data, "no member 'data'"),
        (bad_weights, "policy.pth is not a plain state dict"),
        (tmp_path / "missing.zip", "no such agent file"),
        (pendulum, "does not fit environment parking"),
    ]
    for path, needle in cases:
        assert main(["rollout", "--agent", str(path), "--tasks", "0", "-o", str(tmp_path / "out" / "r.npz")]) == 2
        err = capsys.readouterr().err.strip()
        assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err, (path, err)
    assert not (tmp_path / "out").exists()
    # the mismatch message shows both spaces
    with pytest.raises(AgentSpaceError) as e:
        load_agent(str(pendulum), certify.make_model("parking"))
    msg = str(e.value)
    assert "agent observation space Box" in msg and "(3,)" in msg and "(4,)" in msg
    assert "environment observation space" in msg and "(1,)" in msg and "(2,)" in msg


def _vecnormalize_agent(folder: Path, zip_name: str, pkl: Path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(DummyVecEnv([lambda: gym.make("certify/Parking-v0")]), norm_obs=True, norm_reward=True)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(128)
    folder.mkdir(parents=True, exist_ok=True)
    model.save(folder / zip_name)
    pkl.parent.mkdir(parents=True, exist_ok=True)
    venv.save(str(pkl))
    return model, folder / zip_name


def test_vecnormalize_found_and_applied_in_evaluation_mode(tmp_path, parking):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    # rl-zoo layout: logs/ppo/Env_1/Env.zip with logs/ppo/Env_1/Env/vecnormalize.pkl
    run = tmp_path / "logs" / "ppo" / "Parking-v0_1"
    model, path = _vecnormalize_agent(run, "Parking-v0.zip", run / "Parking-v0" / "vecnormalize.pkl")
    assert find_vecnormalize(path) == run / "Parking-v0" / "vecnormalize.pkl"
    agent = load_agent(str(path), parking)
    vn = agent.describe()["vecnormalize"]
    assert vn is not None and vn["path"].endswith("vecnormalize.pkl") and len(vn["sha256"]) == 64
    ref = VecNormalize.load(str(run / "Parking-v0" / "vecnormalize.pkl"),
                            DummyVecEnv([lambda: gym.make("certify/Parking-v0")]))
    ref.training, ref.norm_reward = False, False
    obs = _obs_batch()
    expected = model.predict(ref.normalize_obs(obs), deterministic=True)[0]
    np.testing.assert_array_equal(agent.policy(obs), expected)
    assert not np.array_equal(agent.policy(obs), model.predict(obs, deterministic=True)[0])  # it matters
    # statistics stay fixed: the same observation gives the same action after a rollout
    agent.rollout(parking, [0], episodes=2, seed=0)
    np.testing.assert_array_equal(agent.policy(obs), expected)


def test_vecnormalize_with_a_payload_is_refused_without_running_it(tmp_path, parking, zips):
    marker = tmp_path / "pwned"
    folder = tmp_path / "agent"
    folder.mkdir()
    (folder / "ppo.zip").write_bytes(zips["PPO"].read_bytes())
    (folder / "vecnormalize.pkl").write_bytes(pickle.dumps({"obs_rms": _Payload(marker)}))
    with pytest.raises(VecNormalizeError, match="refusing to load io.open"):
        read_vecnormalize(folder / "vecnormalize.pkl")
    with pytest.raises(AgentLoadError, match="--trust-agent"):
        load_agent(str(folder / "ppo.zip"), parking)
    assert not marker.exists()


def test_callables_module_function_and_path_py(tmp_path, parking):
    from certify.policies import ParkingPathFollower
    from certify.rollout import rollout

    reference = rollout(parking, ParkingPathFollower(parking), [0, 7], episodes=2, seed=1)
    factory = load_agent("certify.policies:ParkingPathFollower", parking)  # first parameter "model": a factory
    ts = factory.rollout(parking, [0, 7], episodes=2, seed=1)
    np.testing.assert_array_equal(ts.states, reference.states)
    assert factory.describe()["kind"] == "callable" and ts.solved.all()

    src = tmp_path / "my_agent.py"
    src.write_text(
        "import numpy as np\n"
        "def brake(obs):\n"
        "    return np.tile([-1.0, 0.0], (len(obs), 1))\n"
        "def make(model):\n"
        "    def policy(obs, steps):\n"
        "        return np.stack([np.where(steps < 5, 1.0, -1.0), np.zeros(len(obs))], axis=1)\n"
        "    policy.observes_time = True\n"
        "    return policy\n")
    brake = load_agent(f"{src}:brake", parking)
    ts = brake.rollout(parking, [2], episodes=1, seed=0)
    assert (ts.actions[:, 0] == -1.0).all() and brake.describe()["sha256"] is not None
    timed = load_agent(f"{src}:make", parking).rollout(parking, [2], episodes=1, seed=0)
    np.testing.assert_array_equal(timed.actions[:, 0], np.where(np.arange(len(timed.actions)) < 5, 1.0, -1.0))
    for spec, needle in [(f"{tmp_path}/nope.py:f", "no such Python file"), (f"{src}:missing", "no attribute"),
                         ("no_such_module_xyz:f", "cannot import module"), ("nonsense", "expected an SB3 .zip")]:
        with pytest.raises(AgentLoadError, match=needle):
            load_agent(spec, parking)


def test_oracle_agent_replays_the_planners_trajectories(parking, monkeypatch):
    """``oracle:NAME`` goes through ``planners.registry.get_planner`` (a stand-in planner here)."""
    from certify.policies import ParkingPathFollower
    from certify.rollout import rollout
    from certify.tasks import start_states

    class FollowerPlanner:
        def __init__(self, model):
            self.model = model

        def plan(self, start, task, seed=0):
            ts = rollout(self.model, ParkingPathFollower(self.model), [task.index], 1, starts=start[None])
            ok = task.index != 3  # pretend task 3 is unsolvable
            return types.SimpleNamespace(success=ok, trajectory=ts[0] if ok else None, reason="" if ok else "nope")

    import planners.registry

    real = planners.registry.get_planner
    monkeypatch.setattr(planners.registry, "get_planner",
                        lambda name, model, **kw: FollowerPlanner(model) if name == "fake" else real(name, model, **kw))
    agent = load_agent("oracle:fake", parking)
    seen = []
    ts = agent.rollout(parking, [2, 3], episodes=2, seed=4, progress=seen.append)
    assert seen == [1, 2, 3, 4] and ts.task_index.tolist() == [2, 2, 3, 3]
    assert ts.solved.tolist() == [True, True, False, False] and ts.lengths[2:].tolist() == [1, 1]
    np.testing.assert_array_equal(ts.states[ts.state_offsets[:-1]], start_states(parking.family(), [2, 3], 2, 4))
    assert agent.describe()["kind"] == "oracle" and ts.meta["plan_failures"][2] == "nope"
    with pytest.raises(certify.errors.UnknownNameError):
        load_agent("oracle:magic", parking)


def test_train_agent_cli_writes_a_zip_that_rollout_uses_with_no_extra_flags(tmp_path, parking, capsys):
    out = tmp_path / "agents" / "tiny.zip"
    argv = ["train-agent", "--env", "parking", "--algo", "ppo", "--variant", "time", "--seed", "3",
            "--timesteps", "256", "-o", str(out), "--eval-episodes", "1", "-q"]
    assert main(argv) == 0
    assert "training-task success" in capsys.readouterr().out
    assert sorted(p.name for p in out.parent.iterdir()) == ["tiny.zip"]  # nothing half-written left
    with zipfile.ZipFile(out) as z:
        doc = json.loads(z.read("certify.json"))
    assert doc["observation"]["time_scale"] == 0.01 and doc["training"]["seed"] == 3
    agent = load_agent(str(out), parking)
    assert agent.policy.observes_time and agent.describe()["observation_transform"]["time_scale"] == 0.01
    from stable_baselines3 import PPO

    ref = PPO.load(out, device="cpu")
    obs = _obs_batch(8)
    steps = np.arange(8)
    seen = np.concatenate([obs / np.array([5, 2, 1, 2], np.float32), (steps * 0.01)[:, None]], 1).astype(np.float32)
    np.testing.assert_allclose(agent.policy(obs, steps), ref.predict(seen, deterministic=True)[0], rtol=1e-6)
    assert main(["rollout", "--agent", str(out), "--env", "parking", "--tasks", "0,9", "-o",
                 str(tmp_path / "r.npz")]) == 0
    # same seed, same agent
    again = tmp_path / "again.zip"
    assert main([*argv[:-4], str(again), "--eval-episodes", "0", "-q"]) == 0
    with zipfile.ZipFile(out) as a, zipfile.ZipFile(again) as b:
        assert a.read("policy.pth") == b.read("policy.pth")
    assert main(["train-agent", "--variant", "nope", "-o", str(tmp_path / "x.zip")]) == 2
    assert "unknown agent variant" in capsys.readouterr().err


def test_batched_training_env_matches_the_gymnasium_env(parking):
    """TaskFamilyVecEnv steps, rewards and ends episodes exactly as certify/Parking-v0 does."""
    from certify.agents.vec_env import TaskFamilyVecEnv

    venv = TaskFamilyVecEnv(parking, [0, 1, 4], n_envs=3, seed=7)
    venv.seed(11)
    obs = venv.reset()
    envs = [gym.make("certify/Parking-v0").unwrapped for _ in range(3)]
    for k, e in enumerate(envs):
        o, _ = e.reset(options={"state": venv.states[k], "task_index": int(venv.task_of[k])})
        np.testing.assert_array_equal(o, obs[k])
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(300):
        act = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        act[:, 0] = np.abs(act[:, 0])  # drive forward: episodes end by collision or at the horizon
        obs, rew, done, infos = venv.step(act)
        for k, e in enumerate(envs):
            o, r, term, trunc, info = e.step(act[k])
            assert r == pytest.approx(float(rew[k]), abs=1e-5) and bool(term or trunc) == bool(done[k])
            if done[k]:
                ended += 1
                np.testing.assert_array_equal(infos[k]["terminal_observation"], o)
                assert infos[k]["TimeLimit.truncated"] == (trunc and not term)
                assert infos[k]["is_success"] == info["is_success"]
                e.reset(options={"state": venv.states[k], "task_index": int(venv.task_of[k])})
            else:
                np.testing.assert_array_equal(o, obs[k])
    assert ended >= 3


def test_oracle_casadi_agent_equals_certify_plan(parking):
    pytest.importorskip("casadi")
    from planners.registry import get_planner, plan_tasks

    ts = load_agent("oracle:casadi", parking).rollout(parking, [0], episodes=1, seed=2)
    ref, _ = plan_tasks(get_planner("casadi", parking), parking, [0], episodes=1, seed=2)
    assert ts.solved.all()
    np.testing.assert_array_equal(ts.states, ref.states)


def test_rollout_cli_agent_options(zips, tmp_path, capsys):
    out = tmp_path / "runs.npz"
    assert main(["rollout", "--agent", str(zips["PPO"]), "--stochastic", "--tasks", "0-1", "--episodes", "2",
                 "--seed", "4", "--quiet", "-o", str(out)]) == 0
    from certify.trajectories import TrajectorySet

    ts = TrajectorySet.load(out)
    assert ts.meta["agent"]["deterministic"] is False and ts.meta["agent"]["algorithm"] == "PPO"
    assert ts.task_index.tolist() == [0, 0, 1, 1]
    capsys.readouterr()
    for argv, needle in [
        (["rollout", "--agent", str(zips["PPO"]), "--policy", "random"], "either --agent or --policy"),
        (["rollout", "--stochastic"], "apply to --agent"),
        (["rollout", "--agent", "oracle:"], "name what follows oracle:"),
        (["rollout", "--agent", str(zips["PPO"]), "--algo", "SAC"], "holds a PPO policy"),
    ]:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert needle in err and len(err.splitlines()) == 1, (argv, err)


EXAMPLES = Path(__file__).resolve().parents[1] / "certify" / "agents" / "shipped"


@pytest.mark.parametrize("name, observes_time", [("ppo_clip_x", False), ("ppo_time", True)])
def test_shipped_demo_agents_load_safely_and_solve_the_training_tasks(parking, name, observes_time):
    path = EXAMPLES / f"{name}.zip"
    if not path.is_file():
        pytest.skip(f"{path} not shipped")
    agent = load_agent(str(path), parking)
    info = agent.describe()
    assert info["algorithm"] == "PPO" and info["training"]["timesteps"] == 600_000
    assert agent.policy.observes_time is observes_time
    ts = agent.rollout(parking, parking.family().train_indices, episodes=2, seed=1)
    assert ts.solved.all()


def test_recurrent_policies_are_refused_with_or_without_trust(tmp_path, parking):
    from sb3_contrib import RecurrentPPO

    path = tmp_path / "lstm.zip"
    RecurrentPPO("MlpLstmPolicy", gym.make("certify/Parking-v0"), n_steps=16, batch_size=16, n_epochs=1, seed=0,
                 policy_kwargs={"lstm_hidden_size": 8}).save(path)
    for trust in (False, True):
        with pytest.raises(AgentLoadError, match="recurrent policies are not supported"):
            load_agent(str(path), parking, trust=trust)


def test_goal_conditioned_her_agent_loads_safely_and_runs_in_the_simulator(tmp_path):
    """A stock SAC + HER MultiInputPolicy zip (Dict observations) rebuilt safely; Fetch rolls out in MuJoCo."""
    robotics = pytest.importorskip("gymnasium_robotics")
    import stable_baselines3 as sb3

    gym.register_envs(robotics)
    fetch = certify.make_model("fetch")
    model = sb3.SAC("MultiInputPolicy", gym.make("FetchReach-v4"), replay_buffer_class=sb3.HerReplayBuffer,
                    learning_starts=1000, buffer_size=1000, policy_kwargs={"net_arch": [16, 16]}, seed=0, device="cpu")
    model.learn(60)
    path = tmp_path / "her.zip"
    model.save(path)
    agent = load_agent(str(path), fetch)
    assert agent.describe()["algorithm"] == "SAC" and agent.describe()["trusted"] is False
    ref = sb3.SAC.load(path, env=gym.make("certify/FetchReach-v0"), device="cpu")
    rng = np.random.default_rng(0)
    obs = {"observation": rng.normal(size=(20, 10)), "achieved_goal": rng.normal(size=(20, 3)),
           "desired_goal": rng.normal(size=(20, 3))}
    np.testing.assert_array_equal(agent.policy(obs), ref.predict(obs, deterministic=True)[0])
    ts = agent.rollout(fetch, [0, 4], episodes=1, seed=0)
    assert ts.meta["producer"] == "certify.simulator_rollout" and len(ts) == 2
    # a Dict agent does not fit Car-Parking: one message with both spaces
    with pytest.raises(AgentSpaceError, match="agent observation space Dict"):
        load_agent(str(path), certify.make_model("parking"))


ROOT = Path(__file__).resolve().parents[1]


def test_stochastic_agent_rollout_does_not_depend_on_progress_display(parking):
    """The CLI passes a progress callback only on a terminal: the trajectories must not change with it."""
    from certify.agents import load_agent

    spec = str(ROOT / "certify" / "agents" / "shipped" / "ppo_time.zip")
    plain = load_agent(spec, parking, deterministic=False).rollout(parking, [5, 6, 7], episodes=2, seed=0)
    calls = []
    shown = load_agent(spec, parking, deterministic=False).rollout(parking, [5, 6, 7], episodes=2, seed=0,
                                                                    progress=calls.append)
    assert calls and calls[-1] == 6 and calls == sorted(calls)
    assert np.array_equal(plain.lengths, shown.lengths)
    assert np.array_equal(plain.states, shown.states) and np.array_equal(plain.actions, shown.actions)


def test_scripted_random_agent_follows_the_rollout_seed(parking):
    """--agent scripted:random --seed S: the actions depend on S, and the same seed gives the same rollout."""
    from certify.agents import load_agent
    from certify.policies import RandomPolicy
    from certify.rollout import rollout

    agent = load_agent("scripted:random", parking)
    a = agent.rollout(parking, [0, 1], episodes=2, seed=0)
    b = agent.rollout(parking, [0, 1], episodes=2, seed=1)
    again = agent.rollout(parking, [0, 1], episodes=2, seed=0)
    assert not np.array_equal(a.actions[:5], b.actions[:5])
    assert np.array_equal(a.lengths, again.lengths) and np.array_equal(a.actions, again.actions)
    # and it is what `certify rollout --policy random --seed 1` rolls out
    ref = rollout(parking, RandomPolicy(parking.action_dim, 1), [0, 1], episodes=2, seed=1)
    assert np.array_equal(b.states, ref.states)


def test_agent_zip_with_a_non_string_space_type_is_refused_cleanly(tmp_path, parking):
    """A stranger's zip whose observation_space ':type:' is not a string: AgentLoadError, not AttributeError."""
    import zipfile

    from certify.agents import load_agent
    from certify.agents.errors import AgentLoadError

    src = ROOT / "certify" / "agents" / "shipped" / "ppo_clip_x.zip"
    with zipfile.ZipFile(src) as z:
        members = {n: z.read(n) for n in z.namelist()}
    data = json.loads(members["data"])
    data["observation_space"][":type:"] = {"not": "a string"}
    with zipfile.ZipFile(tmp_path / "odd.zip", "w") as z:
        for n, b in members.items():
            z.writestr(n, json.dumps(data) if n == "data" else b)
    with pytest.raises(AgentLoadError, match="observation_space"):
        load_agent(str(tmp_path / "odd.zip"), parking)
