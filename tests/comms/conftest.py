import contextlib
import json
import time

import pytest
import zenoh

from comms.bus.acl import client_config, hub_role, read_credentials


@contextlib.contextmanager
def _spy(deployment, hub: int, settle: float):
    """A session logged in with hub ``hub``'s credentials that hears everything the router lets it
    (only what comes from elsewhere); yields (session, heard), heard a list of (key, payload)."""
    creds = read_credentials(deployment.credentials[hub_role(hub)])
    session = zenoh.open(zenoh.Config.from_json5(json.dumps(client_config([deployment.locator], creds))))
    heard: list[tuple[str, bytes]] = []
    try:
        sub = session.declare_subscriber("**", lambda s: heard.append((str(s.key_expr), s.payload.to_bytes())),
                                         allowed_origin=zenoh.Locality.REMOTE)
        time.sleep(settle)  # the subscription reaches the router
        yield session, heard
        sub.undeclare()
    finally:
        session.close()


@pytest.fixture(scope="session")
def spy():
    return _spy
