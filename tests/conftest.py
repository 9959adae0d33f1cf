"""Shared fixtures."""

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


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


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
