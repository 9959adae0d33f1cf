"""certify rollout: trajectory sets of agents and scripted policies; rl-zoo folders, env inference, warnings."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from certify.cli import main
from certify.trajectories import TrajectorySet


def test_rollout_writes_a_trajectory_set(tmp_path, capsys):
    out = tmp_path / "runs.npz"
    assert main(["rollout", "--env", "parking", "--tasks", "0-1,6", "--episodes", "2", "-o", str(out)]) == 0
    ts = TrajectorySet.load(out)
    assert ts.task_index.tolist() == [0, 0, 1, 1, 6, 6] and ts.solved.all()
    assert "solved 6/6" in capsys.readouterr().out


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    for argv, needle in [
        (["rollout", "--env", "nowhere"], "unknown environment 'nowhere'"),
        (["rollout", "--tasks", "9-2"], "--tasks"),
        (["rollout", "--policy", "magic"], "unknown scripted policy"),
        (["rollout", "--episodes", "zero"], "--episodes"),
        (["rollout", "--no-such-flag"], "No such option"),
    ]:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err, (argv, err)
    assert not list(tmp_path.iterdir())


# --- issue 13: agents (rl-zoo folders, env inference, warnings), policies, tasks -------------------------------
ZOO_DATA = Path(__file__).parent / "data" / "rlzoo"
ZOO_ENV = "certify-Parking-v0"


@pytest.fixture(scope="module")
def zoo_logs(tmp_path_factory) -> Path:
    """logs/ppo/certify-Parking-v0_1 with vecnormalize.pkl, and _2 whose config says normalize but has none."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("zoo") / "logs"
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("certify/Parking-v0")]), norm_obs=True, norm_reward=False)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=16, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"net_arch": [16]})
    model.learn(32)
    for exp in (1, 2):
        run = root / "ppo" / f"{ZOO_ENV}_{exp}"
        (run / ZOO_ENV).mkdir(parents=True)
        model.save(run / f"{ZOO_ENV}.zip")
        for name in ("args.yml", "config.yml"):
            shutil.copy(ZOO_DATA / name, run / ZOO_ENV / name)
    venv.save(str(root / "ppo" / f"{ZOO_ENV}_1" / ZOO_ENV / "vecnormalize.pkl"))
    shutil.copy(root / "ppo" / f"{ZOO_ENV}_1" / f"{ZOO_ENV}.zip", root / "ppo" / f"{ZOO_ENV}_1" / "best_model.zip")
    return root


def test_rollout_from_an_rl_zoo_folder(zoo_logs, tmp_path, capsys):
    """rl-zoo's spelling: -f logs/ --algo ppo [--env] [--exp-id N] [--load-best]; the env told from the run."""
    out = tmp_path / "r.npz"
    assert main(["rollout", "-f", str(zoo_logs), "--algo", "ppo", "--exp-id", "1", "--load-best", "--tasks", "5",
                 "-q", "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "certify: --env parking (inferred: best_model.zip: its rl-zoo run records certify/Parking-v0)" in err
    agent = TrajectorySet.load(out).meta["agent"]
    assert agent["path"] == str(zoo_logs / "ppo" / f"{ZOO_ENV}_1" / "best_model.zip")
    assert agent["vecnormalize"] is not None


def test_check_and_compare_from_an_rl_zoo_folder_record_vecnormalize(zoo_logs, tmp_path, cert_path):
    """The statistics' sha256 is in the report's provenance.inputs, beside the zip's."""
    import json

    from certify.files import sha256_file

    vec = zoo_logs / "ppo" / f"{ZOO_ENV}_1" / ZOO_ENV / "vecnormalize.pkl"
    out = tmp_path / "res"
    assert main(["check", "-f", str(zoo_logs), "--algo", "ppo", "--env", "certify/Parking-v0", "--exp-id", "1",
                 "--certificate", str(cert_path), "--tasks", "5", "--episodes", "1", "-q", "-o", str(out)]) == 0
    inputs = json.loads((out / "report.json").read_text())["provenance"]["inputs"]
    assert inputs["vecnormalize"] == {"path": str(vec), "sha256": sha256_file(vec)}
    assert inputs["agent"]["path"].endswith(f"{ZOO_ENV}_1/{ZOO_ENV}.zip")
    assert main(["compare", "-f", str(zoo_logs), "--algo", "ppo", "--exp-id", "1", "--agent", "scripted:random",
                 "--certificate", str(cert_path), "--tasks", "5", "--episodes", "1", "-q",
                 "-o", str(tmp_path / "cmp")]) == 0
    names = {a["name"] for a in json.loads((tmp_path / "cmp" / "report.json").read_text())["agents"]}
    assert names == {ZOO_ENV, "random"}


def test_agent_warnings_are_printed(zoo_logs, tmp_path, capsys):
    """Run 2's config says normalize but it has no vecnormalize.pkl: the agent's warning goes to stderr."""
    zip_path = zoo_logs / "ppo" / f"{ZOO_ENV}_2" / f"{ZOO_ENV}.zip"
    assert main(["rollout", "--agent", str(zip_path), "--tasks", "5", "-q", "-o", str(tmp_path / "r.npz")]) == 0
    err = capsys.readouterr().err
    assert "certify: warning: agent certify-Parking-v0.zip looks trained on normalized observations" in err
    assert "certify: --env parking (inferred" in err  # no --env: told from the zip's run


def test_rl_zoo_options_without_a_folder_are_refused(capsys):
    assert main(["rollout", "--load-best", "--tasks", "0"]) == 2
    assert "--load-best: only with an rl-zoo log folder" in capsys.readouterr().err


def test_policy_choices_agree_with_the_help(capsys):
    """--help named path-follower and random; the error listed every env's baselines."""
    from certify.policies import scripted_names

    main(["rollout", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    for name in scripted_names():
        assert name in help_text, name


def test_rollout_without_a_policy_uses_the_envs_own_baseline(tmp_path):
    """The default was path-follower whatever the env: rollout --env reacher refused its own default."""
    out = tmp_path / "r.npz"
    assert main(["rollout", "--env", "reacher", "--tasks", "0", "-q", "-o", str(out)]) == 0
    assert TrajectorySet.load(out).meta["policy"] == "joint-swing"


def test_rollout_policy_on_fetch_goes_through_the_simulator(tmp_path):
    """--policy on a simulator-backed env (Fetch) used the batched numpy rollout: a traceback for the
    goal-conditioned greedy policy (array, not dict, observations) and model-only dynamics for others."""
    pytest.importorskip("gymnasium_robotics")
    from certify.trajectories import TrajectorySet

    assert main(["rollout", "--env", "fetch", "--policy", "greedy", "--tasks", "0", "-q",
                 "-o", str(tmp_path / "p.npz")]) == 0
    assert main(["rollout", "--env", "fetch", "--agent", "scripted:greedy", "--tasks", "0", "-q",
                 "-o", str(tmp_path / "a.npz")]) == 0
    p, a = TrajectorySet.load(tmp_path / "p.npz"), TrajectorySet.load(tmp_path / "a.npz")
    assert p.meta["producer"] == "certify.simulator_rollout"
    assert np.array_equal(p.states, a.states) and np.array_equal(p.solved, a.solved)
