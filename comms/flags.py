"""What every ``mrta`` command shares on its command line, and a role of ``mrta run`` too (it is such a
command, forked or started alone: :mod:`comms.deploy.roles`): the configuration flags, generated from the
configuration's fields (name, type, choices, default, description) so that a new setting is a flag
of every command that runs episodes; ``mrta run``'s own flags, which its role server reads too; and
the one-line errors (exit status 2) for bad input."""

from __future__ import annotations

import argparse
import enum
import sys
import types
import typing
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any, NoReturn

if TYPE_CHECKING:
    from world.config import SimulationConfig

EXIT_USAGE = 2


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2 (argparse would print the usage too)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def commands_parser(commands: Iterable[Callable[[argparse._SubParsersAction], None]],
                    description: str | None = None) -> Parser:
    """The ``mrta`` parser of these commands (each adds its own subparser)."""
    p = Parser(prog="mrta", description=description)
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    for add in commands:
        add(sub)
    return p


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


def add_run_flags(r: argparse.ArgumentParser) -> None:
    """``mrta run``'s own flags, beside the configuration's (here, not with the command: its role server
    reads the run's arguments as the run does, :mod:`comms.deploy.warm`)."""
    r.add_argument("--logs", default="logs", help="folder for the run's folder and recording (default logs)")
    r.add_argument("--round-timeout", type=float, default=10.0, dest="round_timeout",
                   help="seconds the world waits for a hub's proposal in a round (default 10)")
    r.add_argument("--realtime", type=float, metavar="SECONDS",
                   help="pace ticks by the wall clock, one tick every SECONDS (default: lockstep, as fast as possible)")
    r.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    r.add_argument("--per-package", action="store_true", dest="per_package", help="as for simulate")
    r.add_argument("--faults", metavar="FILE.toml",
                   help="a fault plan: kill, stall or restart roles, delay, drop or cut a hub's link, at given ticks "
                   "(see comms/faults/plan.py and the README's 'Faults and what happens')")
    r.add_argument("--live", action="store_true",
                   help="serve the map (hubs, drones, packages) on a Foxglove WebSocket server during the run")
    r.add_argument("--live-port", type=int, default=8765, dest="live_port", help="its port (default 8765; 0: any free)")
    r.add_argument("--tls", action="store_true",
                   help="mutual TLS on every link, with a CA, certificates and keys made for this run "
                   "(logs/<run>/credentials)")
    r.add_argument("--sites", type=int, default=1,
                   help="routers, one per site, linked to site 1's; hubs split over them in blocks "
                   "(needs --tls; default 1)")


def run_config(argv: list[str]) -> SimulationConfig:
    """The configuration of ``mrta run ARGV``, read as that command reads it (its role server warms it
    ahead, :mod:`comms.deploy.warm`); bad arguments end it as they end the command."""
    p = Parser(prog="mrta run")
    add_episode_flags(p)
    add_run_flags(p)
    return config_from(p.parse_args(argv))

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


USAGE_ERRORS = (("world.config", "ConfigError"), ("world.graphs", "GraphError"), ("agents.policy", "PolicyError"))
"""The errors that end a command with one line and exit status 2."""


def _usage_errors() -> tuple[type[Exception], ...]:
    # one of them can only have been raised if its module is loaded: none is imported just to be caught
    return tuple(getattr(sys.modules[module], name) for module, name in USAGE_ERRORS if module in sys.modules)


def run_command(args: argparse.Namespace) -> int:
    """``args.func(args)``: a usage error, or a file that cannot be read or written, ends it with one
    line and exit status 2."""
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
