import pytest

from agents.hub import Hub
from comms.local import HubsInProcess
from world.quiet import Quiet


def deliver_every_message(monkeypatch):
    """The in-process transport as hub processes run it: every hub takes every report, is told which
    hubs cannot plan as the world's reports on Zenoh tell it (:class:`Quiet`), takes its turn in every
    round unless it is one of them, and hears every proposal and status of the hubs it observes,
    empty ones too."""

    def deliver(transport, proposal):
        for hub in transport._observers[proposal.hub]:
            hub.on_proposal(proposal)
        return proposal

    def deliver_statuses(transport, reports):
        for report in reports:
            status = transport._hubs[report.hub].status(report)
            if status is not None:
                for hub in transport._observers[status.hub]:
                    hub.on_status(status)

    def send_reports(transport, reports, original=HubsInProcess.send_reports):
        original(transport, reports)
        deliver_statuses(transport, reports)  # whoever plans
        if "quiet" not in transport.__dict__:
            transport.quiet = Quiet(transport._comm, sorted(transport._hubs))
        _, quiet = transport.quiet.tick(reports)
        for hub in transport._hubs.values():  # every hub took its report
            hub.told_quiet(hub.t, quiet.get(hub.hub, ()))
        transport._planning = {h: hub for h, hub in transport._hubs.items() if hub.speaks}

    monkeypatch.setattr(Hub, "at_rest", lambda hub, report: False)
    monkeypatch.setattr(HubsInProcess, "at_rest", lambda transport: False)  # no tick passes without them
    monkeypatch.setattr(HubsInProcess, "send_reports", send_reports)
    monkeypatch.setattr(HubsInProcess, "_deliver", deliver)
    monkeypatch.setattr(HubsInProcess, "_deliver_statuses", lambda transport, reports: None)  # all of them above


@pytest.fixture
def every_message(monkeypatch):
    deliver_every_message(monkeypatch)


@pytest.fixture
def as_hub_processes():
    """:func:`deliver_every_message`, to apply within a ``monkeypatch.context()``."""
    return deliver_every_message
