"""The messages of one planning tick, as the world and the hubs exchange them.

Both transports carry exactly these: the in-process bus passes the objects, the Zenoh deployment
serialises them. A tick t runs:

1. world -> each hub h: :class:`TickReport` (new packages in h's sensing region, what h's drones found
   on arrival, which of h's drones are idle at their hub);
2. hub h -> its observers: :class:`HubStatus` (its drones idle at t, i.e. a_j(t-1) = idle: part of
   the observers' information set, eq. (5)), sent only when the policy reads it (Hungarian);
3. rounds r = 1, 2, ... of turns: hub h -> its observers and the world: :class:`Proposal` (tentative
   choices of its idle drones, and whether they changed in this round); the world ends the rounds
   when no proposal of a round changed, or at the policy's round limit;
4. world -> every hub: :class:`Commit` (the last proposals are the tick's dispatches); the next
   report tells each hub which packages it and the hubs it observes were dispatched to: what a hub
   marks as attempted comes from the world, never from a peer's proposal.

Hubs never forward packages: a hub knows only what it senses, and the decisions of those it observes.
Messages are named tuples: immutable, and cheap to make on the planning hot path. Their annotations
are the one definition of each message: the Zenoh deployment's wire models (:mod:`comms.bus.wire`)
are made from them, bounds included (the bounds say what content is possible; nothing checks them
in-process, a receiver checks them on what comes off the wire).
"""

from __future__ import annotations

import enum
from typing import Annotated, NamedTuple

from pydantic import Field

from world.tasks import NonNegative, Task

HubId = Annotated[int, Field(ge=1)]  # hubs are numbered from 1
Round = Annotated[int, Field(ge=1)]  # rounds of a tick are numbered from 1
Positive = Annotated[int, Field(ge=1)]
Seconds = Annotated[float, Field(ge=0.0)]


class ArrivalOutcome(str, enum.Enum):
    DELIVERED = "delivered"
    FOUND_DONE = "found-done"  # another drone completed it first: a wasted trip
    TOO_LATE = "too-late"  # arrived after the window closed


class Arrival(NamedTuple):
    drone: NonNegative
    task: NonNegative
    time: float
    outcome: ArrivalOutcome


class TickReport(NamedTuple):
    t: NonNegative
    hub: HubId
    new_tasks: tuple[Task, ...]
    arrivals: tuple[Arrival, ...]
    idle: tuple[NonNegative, ...]
    absent: tuple[HubId, ...] = ()  # hubs not taking part in this tick (dead or silent)
    # packages the world dispatched drones to at t-1 from this hub or a hub it observes (on a resync:
    # every one so far)
    attempted: tuple[NonNegative, ...] = ()


class HubStatus(NamedTuple):
    t: NonNegative
    hub: HubId
    idle: tuple[NonNegative, ...]


class Proposal(NamedTuple):
    t: NonNegative
    round: Round
    hub: HubId
    choices: tuple[tuple[NonNegative, NonNegative], ...]  # (drone, task) for the hub's idle drones that go
    changed: bool  # the hub's own statement; the world judges convergence from the choices themselves
    planning_s: Seconds = 0.0  # wall time of the hub's turn (the world bounds it by what it measured)


class Commit(NamedTuple):
    t: NonNegative
    rounds: Round
    absent: tuple[HubId, ...] = ()  # hubs whose proposals were not applied
