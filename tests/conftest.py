"""Shared fixtures."""

import os
import tempfile

import numpy as np
import pytest

import certify


@pytest.fixture(scope="session")
def parking():
    return certify.make_model("parking")


@pytest.fixture(scope="session")
def parking_family(parking):
    return parking.family()


@pytest.fixture(scope="session")
def follower_set(parking):
    """Path-follower rollouts: 2 episodes on each of tasks 0..7 (all solve)."""
    from certify.policies import ParkingPathFollower
    from certify.rollout import rollout

    return rollout(parking, ParkingPathFollower(parking), range(8), episodes=2, seed=0)


@pytest.fixture(scope="session")
def cert_path(tmp_path_factory, parking, follower_set):
    """A structured MLP certificate trained on the path follower's training-task trajectories, saved."""
    from certify.certificates import train_certificate

    train = follower_set.select(follower_set.task_index < 5)
    cert, _ = train_certificate(train, parking.family(), model="mlp", seed=0)
    path = tmp_path_factory.mktemp("cert") / "cert.pt"
    cert.save(path)
    return path


@pytest.fixture(scope="session")
def stock_fetch_zip(tmp_path_factory):
    """An SB3 SAC + HER ``MultiInputPolicy`` zip written by stock SB3 on stock ``FetchReach-v4``.

    A handful of steps below ``learning_starts``: no gradient step, so it checks interfaces, not skill.
    Skipped where gymnasium-robotics or stable-baselines3 is missing.
    """
    pytest.importorskip("gymnasium_robotics")
    sb3 = pytest.importorskip("stable_baselines3")
    import gymnasium as gym

    stock = gym.make("FetchReach-v4")
    agent = sb3.SAC("MultiInputPolicy", stock, replay_buffer_class=sb3.HerReplayBuffer, learning_starts=1000,
                    buffer_size=1000, policy_kwargs=dict(net_arch=[16, 16]), seed=0, device="cpu")
    agent.learn(60)
    path = tmp_path_factory.mktemp("stock-fetch") / "fetch.zip"
    agent.save(path)
    stock.close()
    return path


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def pytest_configure(config):
    # the suite never writes into the user's real cache (~/.cache/certify): default certificates it trains
    # go to a folder of this run (subprocesses inherit it); xdist workers share the controller's folder
    if not os.environ.get("CERTIFY_TEST_CACHE"):
        os.environ["CERTIFY_TEST_CACHE"] = tempfile.mkdtemp(prefix="certify-test-cache-")
    os.environ["CERTIFY_CACHE"] = os.environ["CERTIFY_TEST_CACHE"]


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", default=False,
                     help="also run tests marked slow (full sweeps; CI runs the reduced settings)")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--runslow"):
        return
    skip = pytest.mark.skip(reason="slow: run with --runslow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
