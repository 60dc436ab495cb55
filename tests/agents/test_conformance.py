"""Every policy passes the conformance suite of ``mrta check-policy`` (:mod:`comms.conformance`): the
built-in ones and the shipped example from outside the package, through the same check functions.
The suite's deployed check runs here for the example only (through the command, in
tests/comms/cli/test_check_policy.py); the built-in policies' deployed runs are compared with
in-process ones at greater length in tests/comms/deploy/test_deployment.py."""

import numpy as np
import pytest

from agents import registry
from agents.policy import IDLE
from agents.registry import load_config as load
from agents.registry import make_policy
from comms import conformance

EXAMPLE = "agents.examples.nearest:Nearest"
POLICIES = list(registry.POLICIES) + [EXAMPLE]
IN_PROCESS = [c for c in conformance.CHECKS if not c.deploys]


@pytest.mark.parametrize("check", IN_PROCESS, ids=lambda c: c.key)
@pytest.mark.parametrize("policy", POLICIES)
def test_every_policy_passes(policy, check):
    result = conformance.run_check(check, load(policy=policy, seed=3))
    assert result.passed is not False, result.detail
    # the central planner's equality is declared by every policy that plans per hub; IBR (welfare max)
    # alone declares that it settles
    assert result.passed is True or (check.key == "centralised" and registry.spec(policy).global_view
                                     or check.key == "settles" and policy != "ibr")


@pytest.mark.parametrize("policy", [p for p in registry.POLICIES if p != "ibr"])
def test_one_shot_policies_never_double_up_nor_take_a_claimed_package(policy):
    rng = np.random.default_rng(0)
    p = make_policy(load(policy=policy))
    for _ in range(50):
        view = conformance._random_view(rng, int(rng.integers(0, 6)), int(rng.integers(0, 8)))
        chosen = [c for c in p.respond(view).tolist() if c != IDLE]
        assert len(chosen) == len(set(chosen))
        assert not any(view.claimed[c] for c in chosen)


class _Lies:
    """Answers with a drone sent where it cannot go, from t = 3 on: the legality check must see it."""

    name, max_rounds, plans_for_peers, global_view = "lies", 1, False, False

    def respond(self, view):
        x = np.full(len(view.drones), IDLE)
        if view.t >= 3 and len(x):
            x[0] = len(view.tasks)  # one past the last column
        return x


class _Moody:
    """Answers differently to the same view (a hidden counter): neither pure nor deterministic."""

    name, max_rounds, plans_for_peers, global_view = "moody", 1, False, False

    def __init__(self):
        self.calls = 0

    def respond(self, view):
        self.calls += 1
        x = np.full(len(view.drones), IDLE)
        if self.calls % 2 and len(x) and len(view.tasks):
            x[0] = int(np.argmax(view.p[0]))
        return x


class _Unreachable:
    """Sends every drone to the first column whatever it costs: unreachable packages included."""

    name, max_rounds, plans_for_peers, global_view = "unreachable", 1, False, False

    def respond(self, view):
        return np.full(len(view.drones), 0 if len(view.tasks) else IDLE)


class _Restless:
    """Claims to settle, but moves each drone one column on from its current choice."""

    name, max_rounds, plans_for_peers, global_view, settles = "restless", 3, False, False, True

    def respond(self, view):
        k = len(view.tasks)
        return np.array([(c + 1) % k if k else IDLE for c in view.current.tolist()], dtype=int)


@pytest.mark.parametrize("policy,check,says", [
    ("tests.agents.test_conformance:_Restless", "settles", "handed back"),
    ("tests.agents.test_conformance:_Lies", "protocol", "chose column"),
    ("tests.agents.test_conformance:_Lies", "legal", "policy tests.agents.test_conformance:_Lies: at t=3 chose column"),
    ("tests.agents.test_conformance:_Moody", "protocol", "two answers to the same view differ"),
    ("tests.agents.test_conformance:_Unreachable", "protocol", "unreachable from its hub"),
])
def test_the_checks_can_fail(policy, check, says):
    result = conformance.run_check(next(c for c in conformance.CHECKS if c.key == check), load(policy=policy))
    assert result.passed is False and says in result.detail


def test_a_policy_that_does_not_declare_it_is_not_checked_for_centralisation():
    result = conformance.run_check(conformance.CHECKS[-1], load(policy="tests.agents.test_conformance:_Unreachable"))
    assert result.passed is None and "centralisable" in result.detail
