"""``mrta router``: a Zenoh router in a Python process (no external binary), with the run's ACL.

It listens where told (by default on loopback, on a free port the system picks), prints the
locators it actually listens on as its first line of output (for whoever starts it by hand: ``mrta
run`` asks the router's admin space instead), and runs until SIGINT/SIGTERM.
"""

from __future__ import annotations

import gc
import json

import zenoh


def locators(session: zenoh.Session, router: zenoh.ZenohId | None = None) -> list[str]:
    """Where a router listens, from its admin space: the router's own session's, or (``router``) that
    of the router a client session is attached to."""
    for reply in session.get(f"@/{router or session.zid()}/router", timeout=5.0):
        if reply.ok:
            return json.loads(reply.ok.payload.to_string())["locators"]
    raise RuntimeError("router: its admin space did not answer with its locators")


def main(conf: zenoh.Config, stop) -> int:
    from comms.bus.session import open_session

    session = open_session(conf)
    gc.freeze()  # as every role does once it is set up (comms.bus.hub_node.main says why)
    try:
        print("router: listening on " + " ".join(locators(session)), flush=True)
        while not stop.wait(0.2):
            pass
        return 0
    finally:
        session.close()
