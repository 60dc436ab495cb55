"""The wire: strict pydantic models of every message, their key expressions and their encoding.

Everything read off the bus is validated against its model: no coercion ("3" is not 3), no NaN or
infinity, no unknown field. A message travels as JSON with the model's name as the Zenoh encoding's
schema (``application/json;Proposal``), under one prefix per run so that runs never mix.

The messages of a tick are defined once, as the named tuples of :mod:`world.messages` (and
:class:`world.tasks.Task`) whose annotations carry their bounds, and so are a trial's results
(:class:`world.results.EpisodeResult`); :func:`derived` makes each one's model from them
(``TickReportMsg`` = the trial, the fields of ``TickReport``, the previous commit), and
``Model.of(trial, core)`` / ``msg.core()`` convert, so adding a field is one line in the core type.

Key expressions (``P`` = ``mrta/<run>``):

==============================  =================  ===========================================
key                             publisher          who may hear it (router ACL)
==============================  =================  ===========================================
``P/world/start``               world              everyone
``P/world/tick/<h>``            world              hub h (its packages, its drones' outcomes)
``P/world/round``               world              every hub
``P/world/commit``              world              the planner, ``mrta run`` (hubs: see below)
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

The recorder hears everything and publishes nothing. A hub reads a tick's commit in its next report.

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

import dataclasses
import enum
import functools
from collections.abc import Callable
from operator import attrgetter, itemgetter
from types import UnionType
from typing import (
    TYPE_CHECKING,
    Annotated,
    Any,
    ClassVar,
    Generic,
    Literal,
    NamedTuple,
    Self,
    TypeVar,
    Union,
    cast,
    get_args,
    get_origin,
    get_type_hints,
)

from pydantic import BaseModel, ConfigDict, ValidationError, create_model, model_validator

from world import messages as m
from world.messages import HubId, Positive, Round, Seconds
from world.results import EpisodeResult, PackageOutcome
from world.tasks import NonNegative, Task

PREFIX = "mrta"
RAW = "application/octet-stream"
"""How a recording labels a message that failed validation (kept raw, never hidden)."""
MAX_PAYLOAD = 1 << 20
"""Largest payload a process accepts (bytes); anything larger is rejected unread."""


class Wire(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid", frozen=True, allow_inf_nan=False)
    SCHEMA: ClassVar[str | None] = None  # the schema name on the wire, if not the class name


C = TypeVar("C")
Convert = Callable[[Any], Any]


class Derived(Wire, Generic[C]):
    """A wire model made from a core type (a message of :mod:`world.messages`, a package, a trial's
    results) by :func:`derived`: the core type is the one definition of its fields, and the two
    convert into each other field by field."""

    CORE: ClassVar[type]
    NAMES: ClassVar[tuple[str, ...]] = ()  # the core type's fields, in its order
    VALUES: ClassVar[Callable[[dict[str, Any]], tuple[Any, ...]]]  # their values, of a model's fields
    ATTRIBUTES: ClassVar[Callable[[Any], tuple[Any, ...]]]  # their values, of a core message
    TO_CORE: ClassVar[tuple[tuple[int, Convert], ...]] = ()  # (position, conversion) of those that convert
    TO_WIRE: ClassVar[tuple[tuple[str, Convert], ...]] = ()

    if TYPE_CHECKING:
        def __getattr__(self, name: str) -> Any: ...  # the core type's fields, made at import

    def core(self) -> C:
        cls = type(self)
        values = list(cls.VALUES(self.__dict__))
        for i, to in cls.TO_CORE:
            values[i] = to(values[i])
        return cls.CORE(*values)

    @classmethod
    def from_core(cls, core: C, **envelope: Any) -> Self:
        return cls(**cls.fields_of(core, envelope))

    @classmethod
    def fields_of(cls, core: C, fields: dict[str, Any]) -> dict[str, Any]:
        """``fields`` with the core message's, nested ones as dicts (validated once, with the whole)."""
        fields.update(zip(cls.NAMES, cls.ATTRIBUTES(core)))
        for name, to in cls.TO_WIRE:
            fields[name] = to(fields[name])
        return fields


class InTrial(Derived[C]):
    """A message of one trial: the core message with the trial it belongs to."""

    trial: NonNegative

    @classmethod
    def of(cls, trial: int, core: C, **envelope: Any) -> Self:
        return cls.from_core(core, trial=trial, **envelope)


WIRE_OF: dict[type, type[Derived]] = {}
"""The wire model of each core type made so far (a nested core type travels as its wire model)."""


def _wire_type(hint: Any) -> Any:
    """The wire's annotation for a core annotation: nested core types by their models, an enumeration
    by its values (the wire carries the strings), a list as a tuple (wire models are immutable)."""
    if hint in WIRE_OF:
        return WIRE_OF[hint]
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return Literal.__getitem__(tuple(e.value for e in hint))
    origin, args = get_origin(hint), get_args(hint)
    if origin is Annotated:
        return Annotated[(_wire_type(args[0]), *hint.__metadata__)]
    if origin is tuple:
        return tuple.__class_getitem__(tuple(a if a is ... else _wire_type(a) for a in args))
    if origin is list:
        return tuple.__class_getitem__((_wire_type(args[0]), ...))
    if origin in (Union, UnionType):
        return Union.__getitem__(tuple(map(_wire_type, args)))
    return hint


def _converters(hint: Any) -> tuple[Convert | None, Convert | None]:
    """(wire value -> core value, core value -> wire value) for a core annotation; None: the same value."""
    if hint in WIRE_OF:
        model = WIRE_OF[hint]
        return (lambda v: v.core()), (lambda v: model.fields_of(v, {}))
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return hint, (lambda v: v.value)
    origin, args = get_origin(hint), get_args(hint)
    if origin is Annotated:
        return _converters(args[0])
    if origin is list or origin is tuple and len(args) == 2 and args[1] is ...:  # a sequence
        to_core, to_wire = _converters(args[0])
        if to_core is not None and to_wire is not None:
            return (lambda v: origin(map(to_core, v))), (lambda v: tuple(map(to_wire, v)))
        return (list, tuple) if origin is list else (None, None)
    if origin in (Union, UnionType) and len(args) == 2 and args[1] is type(None):  # X | None
        to_core, to_wire = _converters(args[0])
        if to_core is not None and to_wire is not None:
            return (lambda v: None if v is None else to_core(v)), (lambda v: None if v is None else to_wire(v))
        return None, None
    if origin in (tuple, Union, UnionType) and any(_converters(a) != (None, None) for a in args):
        raise TypeError(f"no wire conversion for {hint}")
    return None, None


def _wire_default(default: Any) -> Any:
    """A core field's default on the wire: a field defaulting to nothing (an empty sequence, None) may
    be left out (recordings made before it existed); every other field must be stated, whatever its
    default in-process."""
    if default is None:
        return None
    return () if isinstance(default, (tuple, list)) and not default else ...


D = TypeVar("D", bound=Derived)


def derived(core: type) -> Callable[[type[D]], type[D]]:
    """Make the decorated class's wire model from the core message type ``core`` (a named tuple or a
    dataclass): the fields of its base (the envelope: a trial), then the core type's fields in their
    order with their annotations and bounds (:func:`_wire_default` says which may be left out), then
    the fields the class declares. Of the class's body only its fields and model validators are kept."""

    def make(cls: type[D]) -> type[D]:
        hints = get_type_hints(core, include_extras=True)
        if dataclasses.is_dataclass(core):
            names = [f.name for f in dataclasses.fields(core)]
            defaults = {f.name: f.default if f.default_factory is dataclasses.MISSING else f.default_factory()
                        for f in dataclasses.fields(core)}
        else:
            names, defaults = list(core._fields), core._field_defaults  # type: ignore[attr-defined]
        if len(names) < 2:
            raise TypeError(f"{core.__name__}: fewer than two fields (the getters would return no tuple)")
        base: type[Derived] = cls.__bases__[0]
        own: dict[str, Any] = {name: (info.annotation, info) for name, info in cls.model_fields.items()
                               if name not in base.model_fields}
        fields: dict[str, Any] = {name: (_wire_type(hints[name]), _wire_default(defaults.get(name, ...)))
                                  for name in names}
        conversions = [(i, name, *_converters(hints[name])) for i, name in enumerate(names)]
        validators = {name: model_validator(mode=d.info.mode)(d.func)
                      for name, d in cls.__pydantic_decorators__.model_validators.items()}
        model = create_model(
            cls.__name__, __base__=base, __module__=cls.__module__, __qualname__=cls.__qualname__,
            __doc__=cls.__doc__, __namespace__={
                "CORE": core, "NAMES": tuple(names), "VALUES": itemgetter(*names),
                "ATTRIBUTES": attrgetter(*names),
                "TO_CORE": tuple((i, to) for i, _, to, _ in conversions if to is not None),
                "TO_WIRE": tuple((name, to) for _, name, _, to in conversions if to is not None), **validators},
            **fields, **own)
        WIRE_OF[core] = model
        return cast(type[D], model)

    return make


@derived(Task)
class TaskMsg(Derived[Task]):
    pass


@derived(m.Arrival)
class ArrivalMsg(Derived[m.Arrival]):
    pass


class EpisodeStart(Wire):
    """The world begins a trial: every process resets its state for it."""

    trial: NonNegative
    horizon: Positive


@derived(m.Commit)
class CommitMsg(InTrial[m.Commit]):
    pass


@derived(m.TickReport)
class TickReportMsg(InTrial[m.TickReport]):
    """The world's report to one hub; it also carries the previous tick's commit, so that a hub that
    missed that message (a router restart) still applies it, and the hubs out of this tick; and of
    this hub and the hubs it observes, those that cannot plan at the tick (``quiet``, see
    :class:`world.quiet.Quiet`): they take no turn in it (:func:`world.quiet.speaks`)."""

    previous: CommitMsg | None = None
    quiet: tuple[HubId, ...] = ()


class Sensed(TickReportMsg):
    """A hub forwards what it senses to the fleet planner (global-view policies only)."""


@derived(m.HubStatus)
class HubStatusMsg(InTrial[m.HubStatus]):
    pass


@derived(m.Proposal)
class ProposalMsg(InTrial[m.Proposal]):
    pass


class RoundMsg(Wire):
    """Round r of tick t begins (or, repeated, the hubs out of the tick changed)."""

    trial: NonNegative
    t: NonNegative
    round: Round
    absent: tuple[HubId, ...] = ()


class PlanMsg(Wire):
    """The fleet planner's dispatches for one hub's drones."""

    trial: NonNegative
    t: NonNegative
    hub: HubId
    choices: tuple[tuple[NonNegative, NonNegative], ...]
    planning_s: Seconds


@derived(PackageOutcome)
class OutcomeMsg(Derived[PackageOutcome]):
    pass


@derived(EpisodeResult)
class ResultsMsg(InTrial[EpisodeResult]):
    """One trial's results, as the world accounts for them."""

    @model_validator(mode="after")
    def _welfare_possible(self) -> ResultsMsg:
        # W is an assignment's value, W* the best one's (up to the order floating-point sums run in)
        for t, w, optimum in self.welfare or ():
            if w > optimum * (1 + 1e-9):
                raise ValueError(f"step {t}: dispatched welfare {w} above its optimum {optimum}")
        return self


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
    gamma: Positive


class GeoJSON(Wire):
    """Foxglove's ``foxglove.GeoJSON`` (a GeoJSON document as a string), for its Map panel."""

    SCHEMA: ClassVar[str] = "foxglove.GeoJSON"
    geojson: str

    @staticmethod
    def payload_quoted(quoted: str) -> bytes:
        """The message's JSON, from its document already quoted as a JSON string's content (a large
        map's quoting is most of the cost of ``model_dump_json``)."""
        return ('{"geojson":"' + quoted + '"}').encode()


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


class Key(NamedTuple):
    """A key of some run, parsed: ``path`` is the key below ``mrta/<run>/`` with a hub's number
    replaced by :data:`HUB` (so ``KINDS.get(path)`` is the kind it carries), ``hub`` that number as
    written, ``period`` the graph schedule's period a hub's key names (None: a fixed graph's key)."""

    run: str
    path: tuple[str, ...]
    hub: str | None = None
    period: int | None = None


class Keys:
    """The key expressions of one run; the one place that builds and parses keys."""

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
        self.world_all = f"{p}/world/**"
        self.hubs_all = f"{p}/hub/**"
        self.status_any_period = f"{p}/hub/*/*/status"  # every hub's status key of every period
        self.proposal_any_period = f"{p}/hub/*/*/proposal"
        self.planner_all = f"{p}/planner/**"
        self.alive_all = f"{p}/alive/*"  # the roles' tokens
        self.alive_any = f"{p}/alive/**"  # and the spares' (alive/<role>/spare/<n>)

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

    @staticmethod
    @functools.lru_cache(maxsize=1024)  # a run's keys are few, and every message received asks
    def parse(key: str) -> Key | None:
        """The parts of a key under ``mrta/<run>/`` (None: not such a key)."""
        parts = key.split("/")
        if len(parts) < 3 or parts[0] != PREFIX or not parts[1]:
            return None
        run, path = parts[1], tuple(parts[2:])
        if len(path) == 4 and path[0] == "hub" and path[1][:1] == "p" and path[1][1:].isdecimal():
            return Key(run, (path[0], HUB, path[3]), path[2], int(path[1][1:]))  # a period's key
        if len(path) == 3 and path[0] == "hub":
            return Key(run, (path[0], HUB, path[2]), path[1])
        if len(path) == 3 and path[:2] in (("world", "tick"), ("planner", "to")):
            return Key(run, (*path[:2], HUB), path[2])
        return Key(run, path)

    @staticmethod
    def period_of(key: str) -> int | None:
        """The period a hub's key names (None: a fixed graph's key, or no hub's key)."""
        parsed = Keys.parse(key)
        return parsed.period if parsed is not None else None

    def role_of(self, token: str) -> str | None:
        """The role whose liveliness token of this run ``token`` is (None: no such token)."""
        parsed = self.parse(token)
        if parsed is None or parsed.run != self.run or len(parsed.path) != 2 or parsed.path[0] != "alive":
            return None
        return parsed.path[1]

    def alive_name(self, token: str) -> str | None:
        """The name under ``P/alive/`` of a liveliness token of this run: a role, or a role's spare."""
        parsed = self.parse(token)
        if parsed is None or parsed.run != self.run or len(parsed.path) < 2 or parsed.path[0] != "alive":
            return None
        return "/".join(parsed.path[1:])

    def misplaced(self, key: str, msg: Wire) -> str | None:
        """Why ``msg`` may not travel on ``key`` (None: it may): a key of another run, a kind the key does
        not carry, a hub's message on another hub's key, a run description of another run."""
        parsed = self.parse(key)
        if parsed is None or parsed.run != self.run:
            return f"misplaced: {schema_name(msg)} outside run {self.run}'s keys"
        owner = KINDS.get(parsed.path)
        if owner is None or type(msg) is not owner:
            return (f"misplaced: {schema_name(msg)} on a key that carries "
                    f"{schema_name_of(owner) if owner else 'nothing'}")
        hub = getattr(msg, "hub", None)
        if parsed.hub is not None and str(hub) != parsed.hub:
            return f"misplaced: {schema_name(msg)} of hub {hub} on hub {parsed.hub[:12]}'s key"
        if isinstance(msg, RunInfo) and msg.run != self.run:
            return f"misplaced: RunInfo of run {msg.run[:40]!r} under run {self.run}"
        return None
