import pytest

from agents.hub import Hub
from comms.local import HubsInProcess


def deliver_every_message(monkeypatch):
    """The in-process transport as hub processes run it: every hub takes every report and takes its
    turn in every round, and hears every proposal of the hubs it observes, empty ones too."""

    def deliver(transport, proposal):
        for hub in transport._observers[proposal.hub]:
            hub.on_proposal(proposal)
        return proposal

    def deliver_status(transport, status):
        for hub in transport._observers[status.hub]:
            hub.on_status(status)

    def send_reports(transport, reports, original=HubsInProcess.send_reports):
        original(transport, reports)
        transport._planning = {hub.hub: hub for hub in transport._took}

    monkeypatch.setattr(Hub, "at_rest", lambda hub, report: False)
    monkeypatch.setattr(HubsInProcess, "send_reports", send_reports)
    monkeypatch.setattr(HubsInProcess, "_deliver", deliver)
    monkeypatch.setattr(HubsInProcess, "_deliver_status", deliver_status)


@pytest.fixture
def every_message(monkeypatch):
    deliver_every_message(monkeypatch)


@pytest.fixture
def as_hub_processes():
    """:func:`deliver_every_message`, to apply within a ``monkeypatch.context()``."""
    return deliver_every_message
