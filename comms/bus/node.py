"""A process's Zenoh session: publish validated models, receive and validate, count what is rejected.

Every role process (world, hub, planner, recorder, watcher) is a :class:`Node`: a client session
attached to the run's router with the role's credentials, scouting off, a liveliness token under
``P/alive/<role>``, and a clean close (an open session with a callback subscriber would hang the
process at exit). Its configuration from the command line is :mod:`comms.bus.session`'s.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable

import zenoh

from comms.bus.acl import spare_token
from comms.bus.session import open_session
from comms.bus.wire import Keys, Rejected, Wire, decode, schema_name

LOG_REJECTIONS = 20  # rejections logged in full per process; the rest only counted
LINGER = 0.3  # seconds a session stays open after its last put (none if that was longer ago)


class Node:
    """``spare``: this process is that spare of the role (see ``--wait-release``): the constructor
    returns once it is released, and ends the process if ``stop`` is set first."""

    def __init__(self, conf: dict | zenoh.Config, keys: Keys, role: str, *, spare: int | None = None,
                 stop: threading.Event | None = None) -> None:
        self.keys = keys
        self.role = role
        if isinstance(conf, dict):
            conf = zenoh.Config.from_json5(json.dumps(conf))
        self.session = open_session(conf)
        self._subscribers: list[zenoh.Subscriber] = []
        self._token: zenoh.LivelinessToken | None = None
        self.rejected: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._last_put = -LINGER  # monotonic time of the last put
        self._stop = stop
        if spare is not None:
            self._wait_release(spare, stop or threading.Event())

    def _wait_release(self, spare: int, stop: threading.Event) -> None:
        released = threading.Event()
        # the handler before the token: whoever sees the token may signal at once
        signal.signal(signal.SIGUSR1, lambda signum, frame: released.set())
        token = self.session.liveliness().declare_token(self.keys.alive(spare_token(self.role, spare)))
        while not released.wait(0.1):
            if stop.is_set():
                token.undeclare()
                self.session.close()
                raise SystemExit(0)
        token.undeclare()

    def publish(self, key: str, msg: Wire) -> None:
        self.put(key, msg.model_dump_json(), schema_name(msg))

    def put(self, key: str, payload: str | bytes, schema: str) -> None:
        """A message already made (``payload``, the JSON of a model whose schema is ``schema``)."""
        self.session.put(key, payload, encoding=zenoh.Encoding.APPLICATION_JSON.with_schema(schema),
                         congestion_control=zenoh.CongestionControl.BLOCK)
        self._last_put = time.monotonic()

    def subscribe(self, key: str, handler: Callable[[str, Wire], None]) -> None:
        """Validated messages on ``key`` to ``handler(key, msg)`` (on the subscriber's thread): each of
        the kind its key carries, and a hub's only on that hub's keys (:meth:`Keys.misplaced`)."""

        def receive(sample: zenoh.Sample) -> None:
            where = str(sample.key_expr)
            try:
                msg = decode(where, str(sample.encoding), sample.payload.to_bytes())
            except Rejected as e:
                self.reject(where, e.reason)
                return
            why = self.keys.misplaced(where, msg)
            if why is not None:
                self.reject(where, why)
                return
            try:
                handler(where, msg)
            except Exception as e:  # a message that breaks the handler must not stop the process
                self.reject(where, f"handling failed: {type(e).__name__}: {e}")

        self._subscribers.append(
            self.session.declare_subscriber(key, receive, allowed_origin=zenoh.Locality.REMOTE))

    def announce(self) -> None:
        """Declare this role alive: call after subscribing, so that whoever waits for it can talk to it."""
        self._token = self.session.liveliness().declare_token(self.keys.alive(self.role))

    def reject(self, key: str, reason: str) -> None:
        with self._lock:
            self.rejected[reason.split(":")[0]] += 1
            n = sum(self.rejected.values())
        if n <= LOG_REJECTIONS:
            print(f"{self.role}: rejected message on {key}: {reason}", file=sys.stderr, flush=True)

    def alive_roles(self, timeout: float = 1.0) -> set[str]:
        replies = self.session.liveliness().get(self.keys.alive_all, timeout=timeout)
        return {role for r in replies if r.ok and (role := self.keys.role_of(str(r.ok.key_expr))) is not None}

    def close(self) -> None:
        # Closing a session drops what still sits in its transmission queue (seen with a burst of
        # large messages just before close): give the last puts time to leave, unless told to stop
        linger = max(0.0, self._last_put + LINGER - time.monotonic())
        if self._stop is not None:
            self._stop.wait(linger)
        else:
            time.sleep(linger)
        if self.rejected:
            print(f"{self.role}: rejected {sum(self.rejected.values())} message(s): {dict(self.rejected)}",
                  file=sys.stderr, flush=True)
        for sub in self._subscribers:
            sub.undeclare()
        self._subscribers.clear()
        if self._token is not None:
            self._token.undeclare()
        self.session.close()
