import networkx as nx
import pytest

from agents.hub import Hub
from agents.registry import load_config as load
from comms.local import Episode, HubsInProcess
from world.comm_schedule import CommSchedule
from world.messages import TickReport
from world.quiet import Quiet, speaks
from world.tasks import Task


def _task(k, deadline):
    return Task(id=k, reveal=0, start=0.0, deadline=deadline, lat=0.0, lon=0.0, cell=0)


def _ring():
    """Hub h observes h + 1 alone (4 observes 1): an edge h -> g is h observing g."""
    return CommSchedule.of(nx.DiGraph([(1, 2), (2, 3), (3, 4), (4, 1)]))


def _report(t, hub, new=(), idle=(0,), attempted=()):
    return TickReport(t, hub, tuple(new), (), tuple(idle), attempted=tuple(attempted))


def test_a_hub_is_quiet_without_an_idle_drone_or_without_an_open_package():
    quiet = Quiet(_ring(), [1, 2, 3, 4])
    got, told = quiet.tick([_report(0, 1, new=[_task(0, 5.0)]), _report(0, 2, new=[_task(1, 5.0)], idle=()),
                            _report(0, 3), _report(0, 4, new=[_task(2, 5.0)])])
    assert got == {2, 3}
    assert told == {1: (2,), 2: (2, 3), 3: (3,), 4: ()}  # each hub: itself and the hubs it observes


def test_packages_leave_a_hubs_book_when_attempted_or_past_their_deadline():
    quiet = Quiet(_ring(), [1, 2, 3, 4])
    others = [_report(0, h, idle=()) for h in (2, 3, 4)]
    assert 1 not in quiet.tick([_report(0, 1, new=[_task(0, 2.0), _task(1, 3.0)]), *others])[0]
    others = [r._replace(t=2) for r in others]
    assert 1 not in quiet.tick([_report(2, 1, attempted=[1]), *others])[0]  # package 0: deadline 2, still open at t=2
    assert 1 in quiet.tick([_report(3, 1), *[r._replace(t=3) for r in others]])[0]  # 0 past, 1 attempted
    assert 1 not in quiet.tick([_report(4, 1, new=[_task(2, 9.0)]), *[r._replace(t=4) for r in others]])[0]


def test_nobody_quiet_tells_nothing():
    got, told = Quiet(_ring(), [1, 2]).tick([_report(0, 1, new=[_task(0, 1.0)]), _report(0, 2, new=[_task(1, 1.0)])])
    assert got == set() and told == {}


def test_a_hub_speaks_unless_named_quiet_but_counted_out_it_speaks():
    assert speaks(1, (), ())
    assert not speaks(1, (1, 2), ())
    assert speaks(1, (1, 2), (1,))
    assert speaks(3, (1, 2), ())


@pytest.mark.parametrize("policy,graph", [("ibr", "complete"), ("edd", "ring"), ("hungarian", "star"),
                                          ("ibr", "empty")])
def test_a_hub_that_can_plan_is_never_named_quiet(monkeypatch, policy, graph):
    """The world's rule is a superset of what the hubs hold: over whole trials where every hub takes
    every report, no hub with an idle drone and an available package is named quiet, and the rule
    does name the hubs that cannot plan at most ticks (it is not vacuous)."""
    monkeypatch.setattr(Hub, "at_rest", lambda hub, report: False)
    seen = {"quiet": 0, "planning": 0}
    original = HubsInProcess.send_reports

    def send_reports(transport, reports):
        original(transport, reports)
        if "rule" not in transport.__dict__:
            transport.rule = Quiet(transport._comm, sorted(transport._hubs))
        quiet, _ = transport.rule.tick(reports)
        for report in reports:
            hub = transport._hubs[report.hub]
            if hub.can_plan(report.t):
                assert report.hub not in quiet, (report.t, report.hub)
                seen["planning"] += 1
            elif report.hub in quiet:
                seen["quiet"] += 1

    monkeypatch.setattr(HubsInProcess, "send_reports", send_reports)
    config = load(policy=policy, graph=graph, trials=1)
    for trial in range(2):
        episode = Episode.build(config, trial)
        episode.run(episode.transport())
    assert seen["planning"] > 0 and seen["quiet"] > seen["planning"]


def _arrival():
    from world.messages import Arrival

    return Arrival(drone=0, task=9, time=1.5, outcome="delivered")


def test_a_report_is_withheld_only_from_a_resting_hub_that_it_tells_nothing():
    """Hub 1 has an open package and no idle drone (quiet, resting); hub 2 can plan; then, at tick 1,
    each way a report can tell hub 1 something keeps it sent."""
    def rule():
        quiet = Quiet(_ring(), [1, 2, 3, 4], withhold=True)
        got, _ = quiet.tick([_report(0, 1, new=[_task(0, 9.0)], idle=()), _report(0, 2, new=[_task(1, 9.0)]),
                             _report(0, 3, idle=()), _report(0, 4, new=[_task(2, 9.0)], idle=())])
        assert got == {1, 3, 4}
        return quiet

    rest = [_report(1, 2), _report(1, 3, idle=()), _report(1, 4, idle=())]
    assert rule().withheld([_report(1, 1, idle=()), *rest], absent=()) == {1, 3, 4}
    assert rule().withheld([_report(1, 1, idle=(), attempted=[7]), *rest], absent=()) == {1, 3, 4}  # not its package
    for telling in (_report(1, 1, idle=(0,)), _report(1, 1, idle=(), new=[_task(5, 9.0)]),
                    _report(1, 1, idle=(), attempted=[0]), _report(1, 1, idle=())._replace(arrivals=(_arrival(),))):
        assert rule().withheld([telling, *rest], absent=()) == {3, 4}
    assert rule().withheld([_report(1, 1, idle=()), *rest], absent=(3,)) == set()  # somebody out: all sent
    forgetting = rule()
    forgetting.forget(1)  # to be resynced
    assert forgetting.withheld([_report(1, 1, idle=()), *rest], absent=()) == {3, 4}
    waking = Quiet(_ring(), [1, 2], withhold=True)  # hub 1 quiet at tick 0, can plan at 1: rests no more
    assert waking.tick([_report(0, 1), _report(0, 2, idle=())])[0] == {1, 2}
    assert waking.tick([_report(1, 1, new=[_task(0, 9.0)]), _report(1, 2, idle=())])[0] == {2}
    assert waking.withheld([_report(2, 1), _report(2, 2, idle=())], absent=()) == {2}
    never = Quiet(_ring(), [1, 2, 3, 4])
    never.tick([_report(0, h, idle=()) for h in (1, 2, 3, 4)])
    assert never.withheld([_report(1, h, idle=()) for h in (1, 2, 3, 4)], absent=()) == set()


@pytest.mark.parametrize("policy,graph", [("ibr", "complete"), ("edd", "ring"), ("ibr", "star")])
def test_a_withheld_report_is_one_the_hub_is_at_rest_for(monkeypatch, policy, graph):
    """Over whole trials where every hub takes every report: each report the world withholds is one the
    hub itself would take as telling it nothing (:meth:`Hub.at_rest`: it could not plan at its last
    report, and this one changes nothing it holds), and most reports are withheld."""
    at_rest = Hub.at_rest
    monkeypatch.setattr(Hub, "at_rest", lambda hub, report: False)
    seen = {"withheld": 0, "sent": 0}
    original = HubsInProcess.send_reports

    def send_reports(transport, reports):
        if "rule" not in transport.__dict__:
            transport.rule = Quiet(transport._comm, sorted(transport._hubs), withhold=True)
        withheld = transport.rule.withheld(reports, absent=())
        for report in reports:
            if report.hub in withheld:
                assert at_rest(transport._hubs[report.hub], report), (report.t, report.hub)
        seen["withheld"] += len(withheld)
        seen["sent"] += len(reports) - len(withheld)
        transport.rule.tick(reports)
        original(transport, reports)

    monkeypatch.setattr(HubsInProcess, "send_reports", send_reports)
    config = load(policy=policy, graph=graph, trials=1)
    for trial in range(2):
        episode = Episode.build(config, trial)
        episode.run(episode.transport())
    assert seen["withheld"] > seen["sent"] > 0
