import pytest

from comms.local import HubsInProcess


@pytest.fixture
def every_proposal_delivered(monkeypatch):
    """The in-process transport delivering empty proposals too, as the Zenoh deployment does."""

    def deliver(transport, proposal):
        for hub in transport._observers[proposal.hub]:
            hub.on_proposal(proposal)
        return proposal

    monkeypatch.setattr(HubsInProcess, "_deliver", deliver)
