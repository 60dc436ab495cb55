"""The in-process transport's quiet ticks: the ticks at which no hub could plan and the reports bring
nothing new pass without the hubs (world/clock.py), with the whole result of the tick-by-tick loop."""

import dataclasses

import pytest

from agents.registry import load_config as load
from comms.local import HubsInProcess, run_episode
from world.world import World

SCHEDULE = [{"at": 7, "graph": "ring"}, {"at": 40, "graph": "gamma3"}, {"at": 90, "graph": "empty"},
            {"at": 130, "graph": "complete", "remove": [[2, 1]]}]
CASES = [dict(policy="ibr"), dict(policy="edd"), dict(policy="hungarian"), dict(policy="scoba"),
         dict(policy="ibr", depots=10, drones=100), dict(policy="ibr", schedule=SCHEDULE),
         dict(policy="hungarian", schedule=SCHEDULE, poa=True), dict(policy="ibr", poa=True, ties="random"),
         dict(policy="edd", graph="ring", poa=True), dict(policy="ibr", graph="empty", seed=5)]


def _as_compared(result):
    """Everything but the measured times: which steps planned (a nonzero time) stays."""
    fields = dataclasses.asdict(result)
    del fields["wall_time"]
    fields["step_times"] = [s > 0.0 for s in result.step_times]
    return fields


def _name(case):
    return "-".join("schedule" if k == "schedule" else f"{k}={v}" for k, v in case.items())


@pytest.mark.parametrize("case", CASES, ids=_name)
def test_quiet_ticks_passed_give_the_tick_by_tick_result(case, monkeypatch):
    config = load(**case)
    passed = []
    pass_tick = World.pass_tick
    monkeypatch.setattr(World, "pass_tick", lambda world, t: (passed.append(t), pass_tick(world, t))[1])
    quick = [run_episode(config, trial) for trial in range(3)]
    with monkeypatch.context() as m:
        m.setattr(HubsInProcess, "at_rest", lambda transport: False)
        slow = [run_episode(config, trial) for trial in range(3)]
    assert [_as_compared(r) for r in quick] == [_as_compared(r) for r in slow]
    # the fleet planner plans at every tick; the hubs are at rest at many
    assert bool(passed) == (config.policy != "scoba")




@pytest.mark.parametrize("case", [dict(policy="ibr"), dict(policy="hungarian", reference={"planner_half_width": True})],
                         ids=_name)
def test_a_trial_forgets_its_travel_rows_with_the_result_of_rows_kept(case):
    """An episode's rows leave the scenario's table once it is over (no later trial reads them), those
    of the world's spread and of the policies'; the trial gives the same result when it finds them made."""
    from agents import setup

    config = load(**case)
    where = setup.scenario(config)
    locations = [(k.lat, k.lon, k.cell) for k in setup.world(config, 4).tasks]  # the world's rows made
    assert all(loc in where.travel_table(config.spread) for loc in locations)
    kept = run_episode(config, 4)
    for spread in (config.spread, config.planner):
        assert not any(loc in where.travel_table(spread) for loc in locations)
    assert _as_compared(run_episode(config, 4)) == _as_compared(kept)


WARM_PROBE = """
import json, sys
from agents import setup
from agents.hub import Hub
from agents.registry import load_config
from comms import local

fresh = "scipy.optimize" not in sys.modules
warms, loaded = [], []  # loaded: at each turn of a trial, whether SciPy's solver was loaded before it
real_warm, real_turn = setup.warm, Hub.take_turn


def warm(config, h):
    warms.append(h)
    real_warm(config, h)
    warms.append(None)  # done


def turn(self, t, r):
    if not warms or warms[-1] is None:
        loaded.append("scipy.optimize" in sys.modules)
    return real_turn(self, t, r)


setup.warm, Hub.take_turn = warm, turn
config = load_config(policy="hungarian", horizon=60)
local.run_timed(config, 0)
local.run_timed(config, 1)
local.run_timed(load_config(policy="hungarian", horizon=60, drones=20), 0)
print(json.dumps({"fresh": fresh, "warms": len([h for h in warms if h is not None]), "loaded": loaded}))
"""


def test_a_process_warms_a_policy_before_its_first_timed_trial():
    """What a first large turn loads (here SciPy's solver, most of a second) is loaded before the
    first trial of a configuration in a process, so that no step's planning time holds it: once per
    configuration (a fresh interpreter, as a worker of a sweep is)."""
    import json
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", WARM_PROBE], capture_output=True, text=True, timeout=120, check=True)
    probe = json.loads(out.stdout.strip().splitlines()[-1])
    assert probe["fresh"] and len(probe["loaded"]) > 10 and all(probe["loaded"])
    assert probe["warms"] == 2  # two configurations, three trials


def test_a_policy_that_fails_only_in_the_warming_turn_is_judged_by_the_trial(monkeypatch):
    """The warming turn is as large as any can be; a policy failing there (and nowhere in the trial)
    runs its trials as if unwarmed, as a hub process does."""
    from agents import setup
    from agents.policy import PolicyError
    from comms import local

    def fails(config, h):
        raise PolicyError("too large a turn")

    monkeypatch.setattr(setup, "warm", fails)
    monkeypatch.setattr(local, "_WARMED", set())
    config = load(policy="edd", horizon=60)
    assert _as_compared(local.run_timed(config, 0)) == _as_compared(run_episode(config, 0))
