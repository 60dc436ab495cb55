"""The ``mrta`` command line: argument parsing and printing only; the work is done elsewhere.

Each command group has its module (:mod:`.episodes`, :mod:`.recordings`, :mod:`.experiments`, ...,
and the roles of ``mrta run``, :mod:`comms.deploy.roles`) with its own parser block; this module
assembles them and holds the progress bar and the cluster flag they share (the configuration flags
and the one-line errors, which a role needs too, are :mod:`comms.flags`).

A command builds only its own parser and imports only what it uses (:data:`COMMANDS` says which
module holds it): a role of ``mrta run`` starts without the modules of the other commands.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING

from comms.flags import commands_parser, run_command

if TYPE_CHECKING:
    from comms.cluster import Executor

COMMANDS = {
    "simulate": "comms.cli.episodes", "run": "comms.cli.episodes", "compare": "comms.cli.episodes",
    "analyze": "comms.cli.recordings", "audit": "comms.cli.recordings", "replay": "comms.cli.recordings",
    "plot": "comms.cli.recordings",
    **dict.fromkeys(["router", "world", "hub", "planner", "record", "acl"], "comms.deploy.roles"),
    "graph": "comms.cli.experiments", "bench": "comms.cli.experiments", "sweep": "comms.cli.experiments",
    "report": "comms.cli.experiments", "optimum": "comms.cli.optimum", "check-policy": "comms.cli.policies",
}
"""Each command and the module of its group (whose ``COMMANDS`` builds its parser)."""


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
    return commands_parser((importlib.import_module(group).COMMANDS[name] for name, group in COMMANDS.items()
                            if command not in COMMANDS or name == command),
                           "Decentralized dynamic multi-robot task allocation: drones at hubs deliver packages "
                           "with time windows under stochastic travel times and communication limits.")


def main(argv: list[str] | None = None) -> int:
    """The command of ``argv`` (none: this process's own command line)."""
    own = argv is None
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["run"] and not {"-h", "--help"} & set(argv):
        from comms.deploy.spawn import serve

        serve(argv)  # its roles' server imports what they use while this process imports what it uses
    args = parser(argv[0] if argv else None).parse_args(argv)
    code = run_command(args)
    if own and args.command == "run":
        # every process of the run is stopped and its record finished: the interpreter's teardown (zenoh's
        # runtime, the model's modules: 0.4-1.2 s measured under load) would only delay the prompt
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


