"""The wire: strict pydantic models of every message, their key expressions and their encoding.

Everything read off the bus is validated against its model: no coercion ("3" is not 3), no NaN or
infinity, no unknown field. A message travels as JSON with the model's name as the Zenoh encoding's
schema (``application/json;Proposal``), under one prefix per run so that runs never mix.

Key expressions (``P`` = ``mrta/<run>``):

==============================  =================  ===========================================
key                             publisher          who may hear it (router ACL)
==============================  =================  ===========================================
``P/world/start``               world              everyone
``P/world/tick/<h>``            world              hub h (its packages, its drones' outcomes)
``P/world/round``               world              every hub
``P/world/commit``              world              every hub, the planner
``P/world/results``             world              the recorder (and ``mrta run``)
``P/world/info``                world              the recorder (configuration, hubs, graph)
``P/world/viz/{hubs,map}``      world              the recorder, ``mrta run --live`` (GeoJSON)
``P/world/graph``               world              the recorder (a graph schedule's period begins)
``P/hub/<h>/status``            hub h              hubs observing h, the world
``P/hub/<h>/proposal``          hub h              hubs observing h, the world
``P/hub/<h>/sensed``            hub h              the planner (global-view policies only)
``P/planner/to/<h>``            planner            hub h
``P/alive/<role>``              liveliness tokens  the world, ``mrta run``
==============================  =================  ===========================================

The recorder hears everything and publishes nothing.

Under a graph schedule (:mod:`world.comm_schedule`) a hub's status and proposals of a tick travel on
its period's keys, ``P/hub/p<k>/<h>/status`` and ``P/hub/p<k>/<h>/proposal``: the router's rules for
every period are made up front, so the graph changes at a tick without touching the router, and a
receiver rejects a message whose tick lies outside the key's period.

Each key carries exactly one kind of message (:data:`KINDS`), and a key with a hub number in it only
messages whose ``hub`` is that number: :meth:`Keys.misplaced` says why a message may not travel on
its key. Every receiver applies it (the roles in :class:`comms.bus.node.Node`, the recording tools in
:mod:`comms.recording.read`), so that what a publisher may put on its own key is still only its own
kind of statement.
"""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from world import messages as m
from world.tasks import Task

PREFIX = "mrta"
RAW = "application/octet-stream"
"""How a recording labels a message that failed validation (kept raw, never hidden)."""
MAX_PAYLOAD = 1 << 20
"""Largest payload a process accepts (bytes); anything larger is rejected unread."""

NonNegative = Annotated[int, Field(ge=0)]
HubId = Annotated[int, Field(ge=1)]


class Wire(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid", frozen=True, allow_inf_nan=False)
    SCHEMA: ClassVar[str | None] = None  # the schema name on the wire, if not the class name


class TaskMsg(Wire):
    id: NonNegative
    reveal: NonNegative
    start: float
    deadline: float
    lat: float
    lon: float
    cell: NonNegative

    def core(self) -> Task:
        return Task(self.id, self.reveal, self.start, self.deadline, self.lat, self.lon, self.cell)


class ArrivalMsg(Wire):
    drone: NonNegative
    task: NonNegative
    time: float
    outcome: Literal["delivered", "found-done", "too-late"]


class EpisodeStart(Wire):
    """The world begins a trial: every process resets its state for it."""

    trial: NonNegative
    horizon: Annotated[int, Field(ge=1)]


class CommitMsg(Wire):
    trial: NonNegative
    t: NonNegative
    rounds: Annotated[int, Field(ge=1)]
    absent: tuple[HubId, ...] = ()

    def core(self) -> m.Commit:
        return m.Commit(self.t, self.rounds, self.absent)


class TickReportMsg(Wire):
    """The world's report to one hub; it also carries the previous tick's commit, so that a hub that
    missed that message (a router restart) still applies it, and the hubs out of this tick."""

    trial: NonNegative
    t: NonNegative
    hub: HubId
    new_tasks: tuple[TaskMsg, ...]
    arrivals: tuple[ArrivalMsg, ...]
    idle: tuple[NonNegative, ...]
    absent: tuple[HubId, ...] = ()
    attempted: tuple[NonNegative, ...] = ()
    previous: CommitMsg | None = None

    def core(self) -> m.TickReport:
        return m.TickReport(
            self.t, self.hub, tuple(k.core() for k in self.new_tasks),
            tuple(m.Arrival(a.drone, a.task, a.time, m.ArrivalOutcome(a.outcome)) for a in self.arrivals),
            self.idle, self.absent, self.attempted,
        )

    @classmethod
    def of(cls, trial: int, r: m.TickReport, previous: CommitMsg | None = None) -> TickReportMsg:
        return cls(
            trial=trial, t=r.t, hub=r.hub,
            new_tasks=tuple(TaskMsg(id=k.id, reveal=k.reveal, start=k.start, deadline=k.deadline, lat=k.lat,
                                    lon=k.lon, cell=k.cell) for k in r.new_tasks),
            arrivals=tuple(ArrivalMsg(drone=a.drone, task=a.task, time=a.time, outcome=a.outcome.value)
                           for a in r.arrivals),
            idle=tuple(r.idle), absent=tuple(r.absent), attempted=tuple(r.attempted), previous=previous,
        )


class Sensed(TickReportMsg):
    """A hub forwards what it senses to the fleet planner (global-view policies only)."""


class HubStatusMsg(Wire):
    trial: NonNegative
    t: NonNegative
    hub: HubId
    idle: tuple[NonNegative, ...]

    def core(self) -> m.HubStatus:
        return m.HubStatus(self.t, self.hub, self.idle)


class ProposalMsg(Wire):
    trial: NonNegative
    t: NonNegative
    round: Annotated[int, Field(ge=1)]
    hub: HubId
    choices: tuple[tuple[NonNegative, NonNegative], ...]
    changed: bool
    planning_s: Annotated[float, Field(ge=0.0)]

    def core(self) -> m.Proposal:
        return m.Proposal(self.t, self.round, self.hub, self.choices, self.changed, self.planning_s)

    @classmethod
    def of(cls, trial: int, p: m.Proposal) -> ProposalMsg:
        return cls(trial=trial, t=p.t, round=p.round, hub=p.hub, choices=p.choices, changed=p.changed,
                   planning_s=p.planning_s)


class RoundMsg(Wire):
    """Round r of tick t begins (or, repeated, the hubs out of the tick changed)."""

    trial: NonNegative
    t: NonNegative
    round: Annotated[int, Field(ge=1)]
    absent: tuple[HubId, ...] = ()


class PlanMsg(Wire):
    """The fleet planner's dispatches for one hub's drones."""

    trial: NonNegative
    t: NonNegative
    hub: HubId
    choices: tuple[tuple[NonNegative, NonNegative], ...]
    planning_s: Annotated[float, Field(ge=0.0)]


class OutcomeMsg(Wire):
    task: NonNegative
    delivered: bool
    drone: int
    time: float | None


class ResultsMsg(Wire):
    """One trial's results, as the world accounts for them."""

    trial: NonNegative
    packages: NonNegative
    delivered: NonNegative
    wasted_trips: NonNegative
    too_late_arrivals: NonNegative
    dispatches: NonNegative
    rejected: NonNegative
    outcomes: tuple[OutcomeMsg, ...]
    step_times: tuple[Annotated[float, Field(ge=0.0)], ...]
    rounds: tuple[Annotated[int, Field(ge=0)], ...]
    wall_time: Annotated[float, Field(ge=0.0)]
    gammas: tuple[Annotated[int, Field(ge=1)], ...] = ()  # gamma of the graph in force, per tick


class RunInfo(Wire):
    """What a recording needs to be understood without the code that made it: the configuration
    (JSON of SimulationConfig), the hubs' positions and the communication graph."""

    run: str
    config: str
    hubs: tuple[tuple[float, float], ...]
    edges: tuple[tuple[HubId, HubId], ...]


class GraphChangeMsg(Wire):
    """A period of the graph schedule begins at tick t: the edges in force from now on, and gamma."""

    trial: NonNegative
    t: NonNegative
    period: NonNegative
    edges: tuple[tuple[HubId, HubId], ...]
    gamma: Annotated[int, Field(ge=1)]


class GeoJSON(Wire):
    """Foxglove's ``foxglove.GeoJSON`` (a GeoJSON document as a string), for its Map panel."""

    SCHEMA: ClassVar[str] = "foxglove.GeoJSON"
    geojson: str


MODELS: dict[str, type[Wire]] = {
    cls.SCHEMA or cls.__name__: cls
    for cls in (EpisodeStart, TickReportMsg, Sensed, HubStatusMsg, ProposalMsg, RoundMsg, CommitMsg, PlanMsg,
                ResultsMsg, RunInfo, GraphChangeMsg, GeoJSON)
}


class Rejected(ValueError):
    """A message that failed validation; ``reason`` is one line."""

    def __init__(self, key: str, reason: str) -> None:
        super().__init__(f"{key}: {reason}")
        self.key = key
        self.reason = reason


def decode(key: str, encoding: str, payload: bytes) -> Wire:
    """Validate a received message against the model its encoding names."""
    if len(payload) > MAX_PAYLOAD:
        raise Rejected(key, f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    schema = encoding.partition(";")[2]
    model = MODELS.get(schema)
    if not encoding.startswith("application/json") or model is None:
        raise Rejected(key, f"unknown encoding {encoding[:80]!r}")
    try:
        return model.model_validate_json(payload)
    except ValidationError as e:
        first = e.errors()[0]
        raise Rejected(key, f"invalid {schema}: {'.'.join(map(str, first['loc']))}: {first['msg']}") from None


def schema_name(msg: Wire) -> str:
    return schema_name_of(type(msg))


def schema_name_of(model: type[Wire]) -> str:
    return model.SCHEMA or model.__name__


HUB = "<h>"  # a hub's number in a key
KINDS: dict[tuple[str, ...], type[Wire]] = {
    ("world", "start"): EpisodeStart,
    ("world", "tick", HUB): TickReportMsg,
    ("world", "round"): RoundMsg,
    ("world", "commit"): CommitMsg,
    ("world", "results"): ResultsMsg,
    ("world", "info"): RunInfo,
    ("world", "viz", "hubs"): GeoJSON,
    ("world", "viz", "map"): GeoJSON,
    ("world", "graph"): GraphChangeMsg,
    ("hub", HUB, "status"): HubStatusMsg,
    ("hub", HUB, "proposal"): ProposalMsg,
    ("hub", HUB, "sensed"): Sensed,
    ("planner", "to", HUB): PlanMsg,
}
"""The one kind each key of a run carries (under ``mrta/<run>/``)."""


class Keys:
    """The key expressions of one run."""

    def __init__(self, run: str) -> None:
        if not run or any(c in run for c in "/*$#?"):
            raise ValueError(f"run id {run!r} must be a single key chunk")
        self.run = run
        self.prefix = f"{PREFIX}/{run}"
        p = self.prefix
        self.all = f"{p}/**"
        self.start = f"{p}/world/start"
        self.round = f"{p}/world/round"
        self.commit = f"{p}/world/commit"
        self.results = f"{p}/world/results"
        self.info = f"{p}/world/info"
        self.graph = f"{p}/world/graph"
        self.viz_hubs = f"{p}/world/viz/hubs"
        self.viz_map = f"{p}/world/viz/map"
        self.viz_all = f"{p}/world/viz/**"
        self.hubs_all = f"{p}/hub/**"
        self.alive_all = f"{p}/alive/*"

    def tick(self, hub: int) -> str:
        return f"{self.prefix}/world/tick/{hub}"

    def status(self, hub: int | str) -> str:
        return f"{self.prefix}/hub/{hub}/status"

    def proposal(self, hub: int | str) -> str:
        return f"{self.prefix}/hub/{hub}/proposal"

    def sensed(self, hub: int | str) -> str:
        return f"{self.prefix}/hub/{hub}/sensed"

    def plan(self, hub: int | str) -> str:
        return f"{self.prefix}/planner/to/{hub}"

    def alive(self, role: str) -> str:
        return f"{self.prefix}/alive/{role}"

    def status_in(self, hub: int | str, period: int | str | None) -> str:
        """A hub's status key in a period of a graph schedule (None: the key of a fixed graph)."""
        return self.status(hub) if period is None else f"{self.prefix}/hub/p{period}/{hub}/status"

    def proposal_in(self, hub: int | str, period: int | str | None) -> str:
        return self.proposal(hub) if period is None else f"{self.prefix}/hub/p{period}/{hub}/proposal"

    def misplaced(self, key: str, msg: Wire) -> str | None:
        """Why ``msg`` may not travel on ``key`` (None: it may): a key of another run, a kind the key does
        not carry, a hub's message on another hub's key, a run description of another run."""
        kind = schema_name(msg)
        if not key.startswith(self.prefix + "/"):
            return f"misplaced: {kind} outside run {self.run}'s keys"
        parts = tuple(key[len(self.prefix) + 1:].split("/"))
        hub = None
        if len(parts) == 4 and parts[0] == "hub" and parts[1][:1] == "p" and parts[1][1:].isdigit():
            hub, parts = parts[2], (parts[0], HUB, parts[3])  # a period's key under a graph schedule
        elif len(parts) == 3 and parts[0] == "hub":
            hub, parts = parts[1], (parts[0], HUB, parts[2])
        elif len(parts) == 3 and parts[:2] in (("world", "tick"), ("planner", "to")):
            hub, parts = parts[2], parts[:2] + (HUB,)
        owner = KINDS.get(parts)
        if owner is None or type(msg) is not owner:
            return f"misplaced: {kind} on a key that carries {schema_name_of(owner) if owner else 'nothing'}"
        if hub is not None and str(getattr(msg, "hub", None)) != hub:  # every kind on a hub's key has a hub
            return f"misplaced: {kind} of hub {getattr(msg, 'hub', None)} on hub {hub[:12]}'s key"
        if isinstance(msg, RunInfo) and msg.run != self.run:
            return f"misplaced: RunInfo of run {msg.run[:40]!r} under run {self.run}"
        return None


def key_period(key: str) -> int | None:
    """The period a hub's status or proposal key names (None: a fixed graph's key)."""
    parts = key.rsplit("/", 3)
    if len(parts) == 4 and parts[0].endswith("/hub") and parts[1][:1] == "p" and parts[1][1:].isdigit():
        return int(parts[1][1:])
    return None
