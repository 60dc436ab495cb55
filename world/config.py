"""Validated configuration of an experiment: one episode's parameters plus the trials to run.

Loaded from TOML (``--config FILE.toml``) and overridden by command-line flags; a misspelt key, a
wrong type or an out-of-range value is an error, never a silent default. The policy is a name here:
``agents.registry.load_config`` (the loader every command uses) checks it against the registered
policies and adds each policy's parameter table (``[scoba]``), typed by the policy's own model.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_serializer, model_validator

from world import files, graphs
from world.comm_schedule import CommSchedule, ScheduleEntry, build as build_schedule
from world.reference import ReferenceCompat
from world.scenario import SENSING_RADIUS_KM, Conflict
from world.travel import Spread

Welfare = Literal["max", "at-least-one"]
Ties = Literal["index", "deadline", "random"]


class ConfigError(ValueError):
    """A configuration that cannot run; its message is one line for the user."""


class SimulationConfig(BaseModel):
    """Everything that determines a batch of episodes (given the seed, the results are fixed).

    Defaults are the paper's default configuration and the reference's experiment protocol.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    policy: str = Field("ibr", description="allocation policy")
    graph: str = Field("complete", description="communication graph: complete, star, ring, empty, gammaK "
                       "(edge-removal series, K = 1..H), or a file of edges 'h1 h2' (h1 observes h2)")
    undirected: bool = Field(False, description="add every edge's reverse")
    depots: Literal[5, 6, 10] = Field(5, description="number of hubs")
    drones: int = Field(15, ge=1, le=100_000, description="number of drones, split evenly over the hubs")
    p_new: float = Field(0.5, ge=0.0, le=1.0, allow_inf_nan=False, description="probability of a new package per step")
    window: float = Field(30.0, gt=0.0, le=1e6, allow_inf_nan=False, description="nominal service window w in minutes")
    horizon: int = Field(200, ge=1, le=1_000_000, description="steps T of one minute")
    arrivals_until: int = Field(100, ge=0, le=1_000_000, description="new packages arrive only while t < this")
    conflict: Conflict = Field(Conflict.NOMINAL, description="package box: the depot count's nominal box, or a "
                               "spatial-conflict level")
    init: int | None = Field(None, ge=0, le=1_000_000, description="initial packages (default ceil(1.5 x drones))")
    sensing_radius_km: float = Field(SENSING_RADIUS_KM, gt=0.0, le=20_000.0, allow_inf_nan=False,
                                     description="a hub senses the packages within this distance, km")
    spread: Spread = Field(Spread.STD, description="how mu/3 is read for travel times: standard deviation "
                           "(the paper) or half-width")
    planner_spread: Spread | None = Field(None, description="the policies' reading of mu/3 (default: the "
                                          "world's; 'half-width' is the reference planner)")
    welfare: Welfare = Field("max", description="IBR local welfare: the paper's max over drones or the "
                             "reference's at-least-one")
    max_rounds: int = Field(500, ge=1, le=4095, description="IBR's limit of rounds of turns per tick")
    ties: Ties = Field("index", description="tie rule among equally valued packages, for every policy: lowest "
                       "package number, earliest deadline, or a seeded random order (agents/ties.py)")
    schedule: tuple[ScheduleEntry, ...] = Field(
        (), description="changes of the communication graph during an episode ([[schedule]]: at, graph, add, "
        "remove, every; world/comm_schedule.py)")
    poa: bool = Field(False, description="record each step's dispatched welfare W and its optimum W* "
                      "(world/optimum.py)")
    reference: ReferenceCompat = Field(ReferenceCompat(), description="the reference code's behaviours, each a "
                                       "switch, all off (a [reference] table; world/reference.py)")
    seed: int = Field(0, ge=0, lt=2**63, description="base seed")
    trials: int = Field(1, ge=1, le=1_000_000, description="number of trials, seeds derived from the seed")

    @model_validator(mode="before")
    @classmethod
    def _coerce_file_values(cls, data: Any) -> Any:
        # Strict mode keeps "3" from becoming 3; still let an integer stand for a float and a string
        # for an enum, as TOML and the command line write them.
        if isinstance(data, dict):
            data = dict(data)
            if isinstance(data.get("schedule"), list):
                data["schedule"] = tuple(data["schedule"])
            for key in ("p_new", "window", "sensing_radius_km"):
                if isinstance(data.get(key), int) and not isinstance(data.get(key), bool):
                    data[key] = float(data[key])
            for key, enum in (("conflict", Conflict), ("spread", Spread), ("planner_spread", Spread)):
                if isinstance(data.get(key), str):
                    try:
                        data[key] = enum(data[key])
                    except ValueError:
                        pass
        return data

    @model_validator(mode="after")
    def _graph_exists(self) -> SimulationConfig:
        self.comm_schedule()
        return self

    @model_validator(mode="after")
    def _switches_agree(self) -> SimulationConfig:
        if self.reference.planner_half_width and self.planner_spread not in (None, Spread.HALF_WIDTH):
            raise ValueError("planner_spread std contradicts the reference switch planner_half_width")
        return self
    @model_serializer(mode="wrap")
    def _without_empty_schedule(self, handler):
        # a fixed graph's configuration dumps (and hashes, in sweep caches) as before schedules existed
        out = handler(self)
        if not self.schedule:
            out.pop("schedule", None)
        return out

    @property
    def initial_packages(self) -> int:
        if self.init is not None:
            return self.init
        # Python's round, as the reference code: half to even (round(22.5) = 22)
        return round(1.5 * self.drones) if self.reference.round_initial else math.ceil(1.5 * self.drones)

    @property
    def planner(self) -> Spread:
        if self.reference.planner_half_width:
            return Spread.HALF_WIDTH
        return self.spread if self.planner_spread is None else self.planner_spread

    @property
    def ibr_welfare(self) -> Welfare:
        """IBR's welfare: the switch wins over ``welfare`` (whose default a dumped configuration always
        carries, so it cannot tell a choice from the default)."""
        return "at-least-one" if self.reference.at_least_one_welfare else self.welfare

    def comm_graph(self):
        """The graph at tick 0 (the whole episode's, without a schedule)."""
        return graphs.build(self.graph, self.depots, make_undirected=self.undirected)

    def comm_schedule(self) -> CommSchedule:
        """The graph in force at every tick."""
        return _comm_schedule(self.graph, self.depots, self.undirected, self.horizon, self.schedule)


@functools.lru_cache(maxsize=64)
def _comm_schedule(graph: str, depots: int, undirected: bool, horizon: int,
                   entries: tuple[ScheduleEntry, ...]) -> CommSchedule:
    return build_schedule(graphs.build(graph, depots, make_undirected=undirected), entries, horizon=horizon,
                               undirected=undirected)


def _one_line(err: ValidationError | graphs.GraphError) -> str:
    if isinstance(err, graphs.GraphError):
        return str(err)
    first = min(err.errors(), key=lambda e: e["type"] != "extra_forbidden")  # a misspelt key, not the missing one
    where = ".".join(str(p) for p in first["loc"]) [:80] or "config"
    if first["type"] == "extra_forbidden":
        return f"unknown setting {where!r}"
    if first["type"] == "value_error" and isinstance(first.get("ctx", {}).get("error"), graphs.GraphError):
        return str(first["ctx"]["error"])
    if first["type"] == "value_error" and not first["loc"]:
        return str(first["ctx"]["error"])
    got = repr(first.get("input"))
    return f"{where}: {first['msg']} (got {got if len(got) <= 80 else got[:77] + '...'})"


def load(path: str | None = None, *, config_class: type[SimulationConfig] = SimulationConfig,
         **overrides: Any) -> SimulationConfig:
    """A configuration from an optional TOML (or, by its suffix, JSON) file, with non-None overrides
    applied on top, validated as ``config_class`` (a subclass adds the policies' parameter tables)."""
    data: dict[str, Any] = {}
    if path is not None:
        text = files.read_text(path, "config file", ConfigError)
        data = files.parse(text, path, "config file", ConfigError, as_json=str(path).endswith(".json"))
    for key, value in overrides.items():
        if value is None:
            continue
        # a table given on top of the file's table adds to it (--reference on top of [reference])
        data[key] = data[key] | value if isinstance(value, dict) and isinstance(data.get(key), dict) else value
    try:
        return config_class.model_validate(data)
    except (ValidationError, graphs.GraphError) as e:
        raise ConfigError(_one_line(e)) from None


def load_schedule(path: str) -> tuple[dict[str, Any], ...]:
    """The ``[[schedule]]`` entries of a TOML file (``--graph-schedule``), not yet validated."""
    text = files.read_text(path, "graph schedule", ConfigError)
    data = files.parse(text, path, "graph schedule", ConfigError, as_json=False)
    extra = sorted(set(data) - {"schedule"})
    if extra or not isinstance(data.get("schedule"), list):
        raise ConfigError(f"graph schedule {path}: expected only [[schedule]] entries"
                          + (f", got {extra[0]!r}" if extra else ""))
    return tuple(data["schedule"])
