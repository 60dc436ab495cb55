"""A sweep: a base configuration and panels of varied parameters, expanded into cells.

A cell is the configuration of one panel value under one policy and one graph, with the sweep's trials
and seed; since trial i of every cell uses the same seed, cells that differ only in the policy or the
graph face the same packages and the same would-be flight times (common random numbers). Every cell's
configuration is validated by the one loader (:func:`agents.registry.load_config`) when the sweep is
loaded, so a misspelt key or an unknown parameter fails before any work starts.

Settings are layered: ``[base]``, then (for ``--quick``) ``[quick]``, then the panel's ``settings``,
then the value's, then the sweep's axes: policy, graph, tie rule, trials and seed. The figure shows the
first tie rule listed; the report judges the paper's claims under each.

With ``clairvoyant = true`` every trial's world is also solved for its clairvoyant optimum
(world/clairvoyant.py, ``clairvoyant_time_limit_s`` per trial), once per distinct world: the cells that
differ only in what the hubs do (policy, graph, tie rule, the planners' settings) share it
(:func:`world_settings`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from agents import registry
from agents.registry import load_config
from world import files
from world.config import ConfigError, SimulationConfig, Ties

FigureKind = Literal["late-and-time", "late-boxes", "efficiency-ratio", "poa-vs-gamma", "ablation", "ratio-to-first",
                     "of-optimum"]
Scalar = bool | int | float | str
# settings given by the sweep's own keys, never in a table of settings
AXES = {"policy": "policies", "graph": "graphs", "ties": "ties", "trials": "trials", "seed": "seed"}
SETTINGS = tuple(name for name in registry.Config.model_fields if name not in AXES)
_NAME = r"^[A-Za-z0-9_.-]+$"


class SweepError(ConfigError):
    """A sweep file that cannot run; its message is one line for the user."""


class Quick(BaseModel):
    """What ``--quick`` changes: few trials and a shorter episode, for a fast look."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    trials: int = Field(3, ge=1)
    horizon: int = Field(60, ge=1)
    arrivals_until: int = Field(30, ge=0)


class Panel(BaseModel):
    """One panel of a figure: one parameter varied over its values.

    A value is either a scalar for ``parameter`` (a setting's name) or a table of settings with a
    ``label`` (``parameter`` then names the axis, e.g. ``fleet`` for depots and drones together).
    """

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    name: str = Field(pattern=_NAME)
    title: str
    parameter: str
    values: list[Scalar | dict[str, Any]] = Field(min_length=1)
    settings: dict[str, Any] = Field(default_factory=dict, description="applied to every value of the panel")
    graphs: list[str] | None = Field(None, min_length=1, description="instead of the sweep's graphs")

    @model_validator(mode="after")
    def _values_name_settings(self) -> Panel:
        for value in self.values:
            if isinstance(value, dict):
                if not isinstance(value.get("label"), str):
                    raise ValueError(f"panel {self.name!r}: a table value needs a string 'label' (got {value!r})")
            elif self.parameter not in SETTINGS + ("graph",):
                raise ValueError(f"panel {self.name!r}: unknown parameter {self.parameter!r} "
                                 f"(expected one of {', '.join(SETTINGS + ('graph',))})")
        labels = [label for label, _ in self.points()]
        if len(set(labels)) != len(labels):
            raise ValueError(f"panel {self.name!r}: two values have the same label")
        if self.parameter == "graph" and self.graphs is not None:
            raise ValueError(f"panel {self.name!r} varies the graph: it cannot also list graphs")
        return self

    def points(self) -> list[tuple[str, dict[str, Any]]]:
        """Each value's label and the settings it stands for, in the file's order."""
        out = []
        for value in self.values:
            if isinstance(value, dict):
                out.append((value["label"], {k: v for k, v in value.items() if k != "label"}))
            else:
                out.append((str(value), {self.parameter: value}))
        return out


@dataclass(frozen=True)
class Cell:
    panel: str
    parameter: str
    value: str
    policy: str
    graph: str
    config: SimulationConfig

    @property
    def ties(self) -> str:
        return self.config.ties

    @property
    def key(self) -> str:
        return config_key(self.config)


def config_key(config: SimulationConfig) -> str:
    """A hash of everything that determines a batch of trials: equal keys, equal results."""
    return description_key(config.model_dump(mode="json"))


def description_key(description: dict[str, Any]) -> str:
    text = json.dumps(description, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# what only the hubs read: the world's packages, hubs, sensing regions and flight times do not depend on it
_HUBS_ONLY = {"policy", "graph", "undirected", "schedule", "planner_spread", "welfare", "max_rounds", "ties", "poa"}
_PLANNER_SWITCHES = {"planner_half_width", "at_least_one_welfare", "absolute_deadline_p", "edd_ignores_p",
                     "edd_latest_deadline", "scoba_unit_backup"}


def world_settings(config: SimulationConfig) -> dict[str, Any]:
    """The settings that determine an episode's world (everything but what only the hubs read: equal
    settings, equal packages and flight times for every trial). A setting not known to be the hubs'
    alone stays in, so that a new one can only make two cells' worlds differ, never wrongly equal."""
    out = {k: v for k, v in config.model_dump(mode="json").items()
           if k not in _HUBS_ONLY and k not in registry.POLICIES}
    out["reference"] = {k: on for k, on in out["reference"].items() if k not in _PLANNER_SWITCHES}
    return out


class Sweep(BaseModel):
    """A sweep file: the figure it draws, its axes and its panels."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    name: str = Field(pattern=_NAME)
    title: str
    figure: FigureKind
    trials: int = Field(ge=1)
    seed: int = Field(ge=0)
    policies: list[str] = Field(min_length=1)
    graphs: list[str] = Field(["complete"], min_length=1)
    ties: list[Ties] = Field(["index"], min_length=1, description="tie rules, each a full set of cells; the "
                             "figure shows the first")
    reference_graph: str | None = Field(None, description="the efficiency ratio's full-communication graph")
    paper_code_late: dict[str, list[float]] = Field(default_factory=dict, description="an ablation's target: "
                                                           "the fraction late the paper's code measured, per policy "
                                                           "(the first figure is the one the gap is measured to)")
    clairvoyant: bool = Field(False, description="also solve every trial's world for the most packages a "
                              "clairvoyant fleet could deliver (needs the optimum extra)")
    clairvoyant_time_limit_s: float = Field(10.0, gt=0.0, le=3600.0, description="CP-SAT's time per trial; past "
                                            "it, the best plan and its bound")
    base: dict[str, Any] = Field(default_factory=dict, description="settings of every cell (as --config)")
    quick: Quick = Quick()
    panels: list[Panel] = Field(min_length=1)

    @property
    def full_communication(self) -> str:
        """The reference graph of an efficiency-ratio sweep (validated present in those)."""
        if self.reference_graph is None:
            raise ValueError(f"sweep {self.name!r} has no reference_graph")
        return self.reference_graph

    @model_validator(mode="after")
    def _cells_are_valid(self) -> Sweep:
        for where, table in [("[base]", self.base)] + [(f"panel {p.name!r} settings", p.settings) for p in self.panels]:
            for key in table:
                if key in AXES:
                    raise ValueError(f"{where}: {key!r} is given by the sweep's {AXES[key]!r} key, not here")
        for panel in self.panels:
            for label, setting in panel.points():
                for key in setting.keys() & AXES.keys() - {"graph"}:  # a value may name its graph
                    raise ValueError(f"panel {panel.name!r}, value {label!r}: {key!r} is given by the sweep's "
                                     f"{AXES[key]!r} key, not here")
        if len({p.name for p in self.panels}) != len(self.panels):
            raise ValueError("two panels have the same name")
        for policy in self.policies:
            registry.spec(policy)
        if len(set(self.policies)) != len(self.policies):
            raise ValueError("a policy is listed twice")
        if len(set(self.ties)) != len(self.ties):
            raise ValueError("a tie rule is listed twice")
        if self.figure == "of-optimum" and not self.clairvoyant:
            raise ValueError("an of-optimum sweep needs clairvoyant = true")
        if self.figure == "efficiency-ratio" and self.reference_graph is None:
            raise ValueError("an efficiency-ratio sweep needs a reference_graph (full communication)")
        if self.figure == "ablation":
            if [p.name for p in self.panels] != ["alone", "cumulative"] or self.panels[0].points()[0][1]:
                raise ValueError("an ablation sweep has two panels, 'alone' (first value: the baseline, with no "
                                 "settings) and 'cumulative'")
            if any(not f for f in self.paper_code_late.values()):
                raise ValueError("paper_code_late: every policy listed needs at least one figure")
        cells(self)
        cells(self, quick=True)
        return self

    def graphs_of(self, panel: Panel, setting: dict[str, Any]) -> list[str]:
        """The graphs a panel value runs under, the reference graph left out."""
        return [setting["graph"]] if "graph" in setting else list(panel.graphs or self.graphs)

    def points(self, panel: Panel) -> list[tuple[str, str]]:
        """(value, graph) of every point of a panel, in the file's order."""
        return [(label, g) for label, setting in panel.points() for g in self.graphs_of(panel, setting)]


def cells(sweep: Sweep, quick: bool = False) -> list[Cell]:
    """Every cell, tie rule by tie rule, panel by panel, value by value, policy by policy, graph by graph."""
    out = []
    base = dict(sweep.base) | (sweep.quick.model_dump(exclude={"trials"}) if quick else {})
    trials = sweep.quick.trials if quick else sweep.trials
    for ties, panel in ((t, p) for t in sweep.ties for p in sweep.panels):
        for label, setting in panel.points():
            graphs = sweep.graphs_of(panel, setting)
            if sweep.reference_graph is not None and sweep.reference_graph not in graphs:
                graphs.append(sweep.reference_graph)
            for policy in sweep.policies:
                for graph in graphs:
                    data = base | panel.settings | setting | {"policy": policy, "graph": graph, "ties": ties,
                                                               "trials": trials, "seed": sweep.seed}
                    for other in registry.POLICIES.values():
                        if other.params is not None and other.name != policy:
                            # only a policy reads its own parameters: without the others' the cells of a
                            # scaling panel equal their cells elsewhere and share one cache entry
                            data.pop(other.name, None)
                    try:
                        config = load_config(None, **data)
                    except ConfigError as e:
                        raise SweepError(f"panel {panel.name!r}, value {label!r}, {policy} on {graph}, ties {ties}: "
                                         f"{e}") from None
                    # likewise for the reference switches a policy never reads
                    config = config.model_copy(update={"reference": config.reference.for_policy(policy)})
                    out.append(Cell(panel.name, panel.parameter, label, policy, graph, config))
    return out


def shipped() -> dict[str, Path]:
    """The sweep files shipped with the package, by name (fig3, fig4, fig5, poa)."""
    folder = resources.files(__package__).joinpath("sweeps")
    return {p.name.removesuffix(".toml"): Path(str(p)) for p in folder.iterdir() if p.name.endswith(".toml")}


def _one_line(err: ValidationError) -> str:
    # a misspelt key also makes the right one missing: name the misspelling
    first = min(err.errors(), key=lambda e: e["type"] != "extra_forbidden")
    where = ".".join(str(p) for p in first["loc"])
    if first["type"] == "extra_forbidden":
        return f"unknown key {where!r}"
    if first["type"] == "missing":
        return f"missing key {where!r}"
    if first["type"] == "value_error":
        return str(first["ctx"]["error"])
    got = repr(first.get("input"))
    return f"{where or 'sweep'}: {first['msg']} (got {got if len(got) <= 60 else got[:57] + '...'})"


def load_sweep(spec: str) -> Sweep:
    """A sweep from a TOML file's path or a shipped sweep's name."""
    shipped_files = shipped()
    path = Path(spec)
    try:
        exists = path.is_file()
    except (OSError, ValueError):  # a name no file can have
        exists = False
    if not exists:
        if spec not in shipped_files:
            raise SweepError(f"sweep file {spec[:200]} does not exist "
                             f"(shipped sweeps: {', '.join(sorted(shipped_files))})")
        path = shipped_files[spec]
    data = files.parse(files.read_text(path, "sweep file", SweepError), path, "sweep file", SweepError)
    try:
        return Sweep.model_validate(data)
    except ValidationError as e:
        raise SweepError(f"{path}: {_one_line(e)}") from None
