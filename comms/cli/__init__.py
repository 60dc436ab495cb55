"""The ``mrta`` command line: argument parsing and printing only; the work is done elsewhere.

Each command group has its module (:mod:`.episodes`, :mod:`.roles`, :mod:`.recordings`,
:mod:`.experiments`) with its own parser block; this module assembles them and holds what they
share: the one-line errors, the progress bar, and the configuration flags, which are generated from
the configuration's fields (name, type, choices, default, description) so that a new setting is a
flag of every command that runs episodes.

A command builds only its own parser and imports only what it uses (:data:`COMMANDS` says which
module holds it): a role of ``mrta run`` starts without the modules of the other commands.
"""

from __future__ import annotations

import argparse
import contextlib
import enum
import importlib
import os
import sys
import time
import types
import typing
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any, NoReturn

if TYPE_CHECKING:
    from comms.cluster import Executor
    from world.config import SimulationConfig

EXIT_USAGE = 2
COMMANDS = {
    "simulate": "episodes", "run": "episodes", "compare": "episodes",
    "analyze": "recordings", "audit": "recordings", "replay": "recordings", "plot": "recordings",
    "router": "roles", "world": "roles", "hub": "roles", "planner": "roles", "record": "roles", "acl": "roles",
    "graph": "experiments", "bench": "experiments", "sweep": "experiments", "report": "experiments",
    "optimum": "optimum", "check-policy": "policies",
}
"""Each command and the module of its group (whose ``COMMANDS`` builds its parser)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2 (argparse would print the usage too)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def progress_bar(label: str):
    if not sys.stderr.isatty():
        return None
    started = time.monotonic()

    def show(done: int, total: int) -> None:
        width = 30
        filled = width * done // total
        elapsed = time.monotonic() - started
        eta = elapsed / done * (total - done) if done else 0.0
        sys.stderr.write(f"\r{label} [{'#' * filled}{'.' * (width - filled)}] {done}/{total}"
                         f"  {elapsed:5.1f}s elapsed, {eta:5.1f}s left")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return show


def policy_ref(value: str) -> str:
    """A policy's name or path, resolved (imported and checked) as the flag is read."""
    from agents import registry
    from world.config import ConfigError

    try:
        registry.spec(value)
    except ConfigError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return value


def _flag_kind(name: str, annotation: Any) -> dict[str, Any]:
    """argparse's type and choices for one setting, from its annotation."""
    from agents import registry

    if name == "policy":
        return {"type": policy_ref, "metavar": "{" + ",".join(registry.names()) + "}|MODULE:NAME"}
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    if isinstance(annotation, types.UnionType) or typing.get_origin(annotation) is typing.Union:
        if len(args) != 1:
            raise TypeError(f"setting {name!r}: no flag for the type {annotation}")
        return _flag_kind(name, args[0])
    if typing.get_origin(annotation) is typing.Literal:
        return {"type": type(args[0]), "choices": args}
    if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
        return {"choices": [e.value for e in annotation]}
    if annotation is bool:
        return {"action": "store_true", "default": None}
    if annotation in (int, float, str):
        return {"type": annotation}
    raise TypeError(f"setting {name!r}: no flag for the type {annotation}")


def _shown(default: Any) -> str:
    if default is None or default is False:
        return ""
    value = default.value if isinstance(default, enum.Enum) else default
    return f" (default {value:g})" if isinstance(value, float) else f" (default {value})"


POLICY_HELP = (": a name, or package.module:Name for a policy from outside the package (the protocol: "
               "agents/policy.py; check one with mrta check-policy)")


def add_episode_flags(p: argparse.ArgumentParser, config_flag: str = "--config") -> None:
    """The flags of one configuration (every command that runs episodes): one per setting, as
    ``--kebab-name``; a policy's parameter table is set in the file only."""
    from pydantic import BaseModel

    from agents import registry
    from world.reference import SWITCHES

    g = p.add_argument_group("configuration (defaults: the paper's default configuration)")
    g.add_argument(config_flag, dest="config", metavar="FILE.toml",
                   help="TOML (or .json) file with any of the settings below; flags override it")
    g.add_argument("--graph-schedule", dest="graph_schedule", metavar="FILE.toml",
                   help="changes of the communication graph during an episode: [[schedule]] entries "
                   "{at = TICK, graph = SPEC, add = [[h1, h2], ...], remove = [...], every = N} (instead of the "
                   "configuration file's [[schedule]]; world/comm_schedule.py)")
    for name, field in registry.Config.model_fields.items():
        if name == "schedule" or isinstance(field.annotation, type) and issubclass(field.annotation, BaseModel):
            continue
        kind = _flag_kind(name, field.annotation)
        described = (field.description or name) + (POLICY_HELP if name == "policy" else "")
        g.add_argument("--" + name.replace("_", "-"), dest=name, **kind,
                       help=described + ("" if "action" in kind else _shown(field.default)))
    g.add_argument("--reference-compat", action="store_true", dest="reference_compat",
                   help="turn on every reference behaviour (the paper's code's defects and differences; "
                   "see --reference)")
    g.add_argument("--reference", metavar="KEY[,KEY]", dest="reference_switches",
                   help="turn on the named reference behaviours (a [reference] table in TOML): " + ", ".join(SWITCHES))


def config_from(args: argparse.Namespace, **changes: Any) -> SimulationConfig:
    """The configuration of the flags (and the file they name), through the one loader."""
    from agents import registry
    from world.config import ConfigError, load_schedule
    from world.reference import SWITCHES, parse_switches

    names = registry.Config.model_fields
    if getattr(args, "graph_schedule", None):
        changes = {"schedule": load_schedule(args.graph_schedule)} | changes
    overrides = {k: v for k, v in vars(args).items() if k in names} | changes
    switches = dict.fromkeys(SWITCHES, True) if getattr(args, "reference_compat", False) else {}
    if getattr(args, "reference_switches", None) is not None:
        try:
            switches |= parse_switches(args.reference_switches)
        except ValueError as e:
            raise ConfigError(str(e)) from None
    if switches:
        overrides["reference"] = switches
    return registry.load_config(args.config, **overrides)


def add_cluster_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cluster", type=_cluster_address, metavar="local|tcp://HOST:PORT",
                   help="run the trials on Dask's distributed scheduler: 'local' starts a LocalCluster of --workers "
                   "processes here, tcp://HOST:PORT uses an existing scheduler and its workers (needs the 'cluster' "
                   "extra); results are the same, times are measured on the worker that ran each trial")


def _cluster_address(text: str) -> str:
    from comms import cluster

    try:
        return cluster.address(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


@contextlib.contextmanager
def executor_from(args: argparse.Namespace) -> Iterator[Executor]:
    """Where the command's trials run; an unreachable scheduler fails here, before any work."""
    from comms import cluster

    executor = cluster.connect(args.cluster, args.workers)
    try:
        yield executor
    finally:
        executor.close()


def parser(command: str | None = None) -> argparse.ArgumentParser:
    """The command line's parser: of ``command`` alone if it is one, else of every command."""
    p = _Parser(prog="mrta", description="Decentralized dynamic multi-robot task allocation: drones at hubs "
                "deliver packages with time windows under stochastic travel times and communication limits.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, group in COMMANDS.items():
        if command not in COMMANDS or name == command:
            importlib.import_module(f"comms.cli.{group}").COMMANDS[name](sub)
    return p


USAGE_ERRORS = (("world.config", "ConfigError"), ("world.graphs", "GraphError"), ("agents.policy", "PolicyError"))
"""The errors that end a command with one line and exit status 2."""


def _usage_errors() -> tuple[type[Exception], ...]:
    # one of them can only have been raised if its module is loaded: none is imported just to be caught
    return tuple(getattr(sys.modules[module], name) for module, name in USAGE_ERRORS if module in sys.modules)


def main(argv: list[str] | None = None) -> int:
    """The command of ``argv`` (none: this process's own command line)."""
    own = argv is None
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["run"] and not {"-h", "--help"} & set(argv):
        from comms.bus.spawn import serve

        serve(argv)  # its roles' server imports what they use while this process imports what it uses
    args = parser(argv[0] if argv else None).parse_args(argv)
    code = _command(args)
    if own and args.command == "run":
        # every process of the run is stopped and its record finished: the interpreter's teardown (zenoh's
        # runtime, the model's modules: 0.4-1.2 s measured under load) would only delay the prompt
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


def _command(args: argparse.Namespace) -> int:
    try:
        return args.func(args)
    except OSError as e:  # a file or folder given that cannot be written or read
        print(f"mrta {args.command}: error: {e.filename or ''}: {e.strerror or e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("mrta: interrupted", file=sys.stderr)
        return 130
    except ValueError as e:  # the usage errors are ValueErrors: only those become one line
        if not isinstance(e, _usage_errors()):
            raise
        print(f"mrta {args.command}: error: {' '.join(str(e).split())}", file=sys.stderr)
        return EXIT_USAGE
