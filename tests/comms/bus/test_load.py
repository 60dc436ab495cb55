"""Lockstep under deliberate CPU oversubscription: four busy loops beside the deployment on a
two-core machine, and still the same outcomes as in-process, package by package."""

import subprocess
import sys

import pytest

from agents.registry import load_config as load
from comms.deploy.deployment import Deployment
from comms.local import run_episode

pytestmark = pytest.mark.timeout(400)
BUSY = 4


@pytest.fixture
def oversubscribed():
    loops = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(BUSY)]
    try:
        yield loops
    finally:
        for p in loops:
            p.kill()
            p.wait()


@pytest.mark.parametrize("policy", ["edd", "ibr"])
def test_run_equals_simulate_beside_busy_loops(oversubscribed, tmp_path, policy):
    config = load(policy=policy, graph="ring", horizon=50, arrivals_until=35, trials=2)
    with Deployment(config, logs=tmp_path) as d:
        results = [m.core() for m in d.results()]
    assert all(p.poll() is None for p in oversubscribed)  # the load lasted the whole run
    for trial, result in enumerate(results):
        expected = run_episode(config, trial)
        assert result.outcomes == expected.outcomes
        assert (result.dispatches, result.rejected, result.rounds) == (expected.dispatches, 0, expected.rounds)
