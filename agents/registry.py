"""The policies, each declared once, and the one loader of configurations.

A policy's entry names its class (whose ``name``, ``max_rounds`` and ``global_view`` are the policy's
own), its label as the paper writes it, its colour in every figure, its parameter model (the
configuration's table of the policy's name, e.g. ``[scoba]``) and how it is built from a validated
configuration. The command line's choices, configuration checks, sweeps, summaries, figures and the
bench all read this table: adding a policy is one module and one :func:`register` call.

:func:`load_config` is the loader every path uses (flags, files, sweep cells, recordings, roles):
``world.config.load`` plus what only the registry knows: the policy exists, its parameters are
valid, and a global-view policy runs only under the complete graph.

A policy from outside the package is named by ``package.module:Name`` or by an entry point of the
group ``mrta.policies`` (see :mod:`agents.policy` for the protocol): :func:`spec` imports it the
first time it is named, checks that it implements the protocol (a :class:`ConfigError` naming it
otherwise) and wraps every instance in :class:`agents.policy.Checked`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from importlib import metadata
from typing import Any

from pydantic import BaseModel, Field, create_model

from agents.edd import EDD
from agents.hungarian import Hungarian
from agents.ibr import IBR
from agents.policy import Checked, Policy, protocol_problem
from agents.scoba import SCoBA, ScobaParams
from world import graphs
from world.config import ConfigError, SimulationConfig, load

ENTRY_POINTS = "mrta.policies"


@dataclass(frozen=True)
class PolicySpec:
    policy: Any  # what carries its flags: its class, or for a policy from outside an instance of it
    label: str  # as the paper writes it
    colour: str  # in every figure
    build: Callable[[SimulationConfig, Any], Policy]  # (configuration, its parameters or None)
    params: type[BaseModel] | None = None
    at_scale: Mapping[str, Any] | None = None  # its parameters beyond the default fleet (the bench)
    ref: str | None = None  # how configurations name a policy from outside: its path or entry point

    @property
    def name(self) -> str:
        return self.ref or self.policy.name

    @property
    def global_view(self) -> bool:
        """It must see every hub's packages and idle drones: one fleet planner, complete graph only."""
        return self.policy.global_view

    @property
    def iterative(self) -> bool:
        """It takes rounds of turns until no proposal changes (its rounds per tick are reported)."""
        return self.policy.max_rounds > 1


POLICIES: dict[str, PolicySpec] = {}


def register(spec: PolicySpec) -> PolicySpec:
    if spec.name in POLICIES:
        raise ValueError(f"policy {spec.name!r} is registered twice")
    POLICIES[spec.name] = spec
    if spec.params is not None:
        _compose()
    return spec


Config: type[SimulationConfig]


def _compose() -> None:
    """``Config``: the world's settings plus every policy's parameter table, each typed by its model."""
    global Config
    tables: dict[str, Any] = {
        s.name: (s.params, Field(s.params(), description=f"{s.label}'s parameters (a [{s.name}] table)"))
        for s in POLICIES.values() if s.params is not None
    }
    Config = create_model("Config", __base__=SimulationConfig, __module__=__name__, **tables)


_compose()
register(PolicySpec(IBR, "IBR", "#d62728", lambda c, _: IBR(welfare=c.ibr_welfare, max_rounds=c.max_rounds)))
register(PolicySpec(EDD, "EDD", "#1f77b4", lambda c, _: EDD(latest=c.reference.edd_latest_deadline,
                                                             ignores_p=c.reference.edd_ignores_p)))
register(PolicySpec(Hungarian, "Hungarian", "#2ca02c", lambda c, _: Hungarian()))
# SCoBA's tree grows exponentially with its candidates (a 10-depot hub senses over 100 packages at the
# start): beyond the default fleet the bench runs it with the reference's scaling-run parameters.
register(PolicySpec(SCoBA, "SCoBA", "#ff7f0e",
                    lambda c, p: SCoBA(params=p, spread=c.planner, absolute_deadline=c.reference.absolute_deadline_p,
                                       unit_backup=c.reference.scoba_unit_backup), ScobaParams,
                    at_scale={"max_tasks": 20, "conflict_threshold": 20}))


_LOADED: dict[str, PolicySpec] = {}  # policies from outside the package, by how they were named


def entry_points() -> dict[str, metadata.EntryPoint]:
    """The installed distributions' policies (group ``mrta.policies``), by name, not yet imported."""
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINTS) if ep.name not in POLICIES}


def names() -> list[str]:
    """Every policy that can be named without a path: the package's, then the installed ones."""
    return list(POLICIES) + sorted(entry_points())


def _import(ref: str) -> Any:
    module, _, attr = ref.partition(":")
    if not module or not attr:
        raise ConfigError(f"policy: unknown policy {ref!r} (expected one of {', '.join(names())}, "
                          "or package.module:Name)")
    try:
        obj = importlib.import_module(module)
    except Exception as e:
        raise ConfigError(f"policy {ref}: cannot import {module}: {type(e).__name__}: {e}") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ConfigError(f"policy {ref}: {module} has no attribute {attr!r}")
        obj = getattr(obj, part)
    return obj


def _outside(ref: str, obj: Any) -> PolicySpec:
    """The spec of a policy from outside: ``obj`` is a PolicySpec, or a class (a factory) built with
    no arguments."""
    if isinstance(obj, PolicySpec):
        found = replace(obj, ref=ref)
        make = lambda: found.build(Config(), found.params() if found.params is not None else None)  # noqa: E731
    elif callable(obj):
        found, make = None, obj
    else:
        raise ConfigError(f"policy {ref}: is a {type(obj).__name__}, not a policy class")
    try:
        policy = make()
    except Exception as e:
        raise ConfigError(f"policy {ref}: building it raised {type(e).__name__}: {e}") from None
    why = protocol_problem(policy)
    if why is not None:
        raise ConfigError(f"policy {ref}: does not implement the policy protocol: {why}")
    if found is None:
        found = PolicySpec(policy, str(getattr(policy, "label", policy.name)),
                           str(getattr(policy, "colour", "#7f7f7f")),
                           lambda c, _: obj(), ref=ref)
    return found


def spec(name: str) -> PolicySpec:
    if name in POLICIES:
        return POLICIES[name]
    if name not in _LOADED:
        installed = entry_points().get(name)
        if installed is not None:
            try:
                obj = installed.load()
            except Exception as e:
                raise ConfigError(f"policy {name}: cannot load entry point {installed.value}: "
                                  f"{type(e).__name__}: {e}") from None
        else:
            obj = _import(name)
        _LOADED[name] = _outside(name, obj)
    return _LOADED[name]


def label(name: str) -> str:
    try:
        return spec(name).label
    except ConfigError:
        return name


def decentralised() -> list[str]:
    """The policies that plan per hub (the default of ``mrta compare`` and ``mrta bench``)."""
    return [name for name, s in POLICIES.items() if not s.global_view]


def params_of(config: SimulationConfig) -> BaseModel | None:
    """The configured parameters of the configuration's policy (None for a policy without any)."""
    s = spec(config.policy)
    if s.params is None:
        return None
    # a policy from outside has no table in the configuration's model: its defaults
    return getattr(config, config.policy, None) or s.params()


def make_policy(config: SimulationConfig) -> Policy:
    s = spec(config.policy)
    policy = s.build(config, params_of(config))
    return policy if config.policy in POLICIES else Checked(policy, s.name)


def check(config: SimulationConfig) -> SimulationConfig:
    """What only the registry knows about a configuration: ConfigError (one line) if it cannot run."""
    s = spec(config.policy)
    if s.global_view and not all(graphs.is_complete(p.graph) for p in config.comm_schedule().periods):
        raise ConfigError(
            f"{config.policy} runs only under the complete graph: its conflict resolution needs every hub's "
            f"packages and decisions (the paper excludes it from sparser graphs); got --graph {config.graph}"
            + (" with a graph schedule" if config.schedule else ""))
    return config


def load_config(path: str | None = None, /, **overrides: Any) -> SimulationConfig:
    """The one loader: a configuration file and non-None overrides, validated with every policy's
    parameter table, then checked against the registry."""
    return check(load(path, config_class=Config, **overrides))
