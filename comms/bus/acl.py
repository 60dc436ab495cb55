"""Router configuration with access control derived from the communication graph.

Default deny. Every role logs in with its own username and password (generated per run). What each
role may publish (ingress ``put``) and hear (egress ``put``) is exactly what the graph and the
sensing model allow:

- hub h publishes only under ``P/hub/h/``; it hears its own tick reports (its packages and its own
  drones' outcomes, and the previous tick's commit: the commit itself would be one more message per
  hub and tick, read by no turn), the world's round messages, the fleet planner's answers to it, and
  the status and proposals of the hubs it observes (edges (h, j)), nobody else's;
- the world publishes under ``P/world/`` and hears every hub's status and proposals;
- the planner (only for a global-view policy) publishes under ``P/planner/`` and hears what hubs sense;
- the recorder hears everything and publishes nothing;
- the watcher (``mrta run`` itself, and its live view) publishes nothing and hears the trials'
  starts, commits (its progress) and results and the map topics; it may ask a router's admin space
  where that router listens.

Under a graph schedule every period k has its own status and proposal keys (``comms.bus.wire``), and
hub h hears those of period k only from the hubs it observes in period k: the rules of all periods
are made when the router opens, so the graph changes between two ticks without a router restart.

Subscriber declarations are allowed on every key (what a subscriber receives is still cut by the
egress ``put`` rules; a declared publisher also needs them to see its subscribers). Liveliness tokens:
each role may declare only its own, and a spare of it (started ahead of a planned restart) only the
spare's token under ``P/alive/<role>/spare/``; the world watches the roles' tokens, ``mrta run`` the
roles' and the spares'.

With TLS (mutual), a role's subject is its username AND its certificate's common name: a stolen
password without the role's key, or a key without the password, matches no subject and gets nothing.
One exception: a Unix socket carries no certificate, so the watcher is also matched by its username
alone on a router's local socket (``mrta run`` puts it in a directory only the run's owner can enter).

Sites: with several routers (one per site, linked to each other), every router carries the same
rules, so the rules of a role are enforced by the router it is attached to, whichever site that is.
The link between two routers is a transport like any other under default deny: without rules
nothing crosses it. Each router grants the other routers (subjects matched on their certificate's
common name, which mutual TLS authenticates in both directions; a username would only identify the
connecting side) every message on the run's keys, both ways, and subscriber declarations on any key
(the declarations of its clients, forwarded). That is sound because whatever reaches a router link
was admitted by the ingress rules at its sender's own router, and whatever leaves a router towards a
client is cut by that client's egress rules there; it also means a router is trusted with all of the
run's traffic, as any router is with what passes through it.
"""

from __future__ import annotations

import json
import secrets
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from comms.bus.private import private_dir, private_write
from comms.bus.tls import UNIX_SOCKET, TlsFiles, client_tls, router_tls

if TYPE_CHECKING:  # the model's types: a router's process imports none of the model
    import networkx as nx

    from comms.bus.wire import Keys
    from world.comm_schedule import CommSchedule

SCOUTING_OFF = {"multicast": {"enabled": False}, "gossip": {"enabled": False}}
WORLD, RECORDER, PLANNER, WATCHER = "world", "recorder", "planner", "watcher"
LOCAL_WATCHER = "watcher-local"  # the watcher's subject over a router's Unix socket (TLS runs)
ADMIN_ROUTER = "@/*/router"  # a router's admin space entry: its locators


def hub_role(h: int) -> str:
    return f"hub{h}"


def spare_token(role: str, spare: int | str) -> str:
    """The name under ``P/alive/`` of a role's spare while it waits to be released."""
    return f"{role}/spare/{spare}"


def router_name(site: int) -> str:
    """The router of site 1 is ``router`` (a single-site run has just that one), the others ``router<k>``."""
    return "router" if site == 1 else f"router{site}"


def roles(hubs: list[int], *, planner: bool) -> list[str]:
    return [WORLD, RECORDER, WATCHER] + ([PLANNER] if planner else []) + [hub_role(h) for h in hubs]


@dataclass(frozen=True)
class Credentials:
    """One username and password per role, generated per run."""

    passwords: dict[str, str]

    @classmethod
    def generate(cls, role_names: list[str]) -> Credentials:
        return cls({role: secrets.token_urlsafe(18) for role in role_names})

    def dictionary(self) -> str:
        return "".join(f"{role}:{pw}\n" for role, pw in self.passwords.items())

    def write(self, directory: Path) -> dict[str, Path]:
        """The router's dictionary file and one file per role, readable by the owner only."""
        private_dir(directory)
        paths = {"users": private_write(directory / "users.txt", self.dictionary())}
        for role, pw in self.passwords.items():
            paths[role] = private_write(directory / f"{role}.credentials", f"{role}:{pw}\n")
        return paths


def read_credentials(path: str | Path) -> tuple[str, str]:
    user, _, password = Path(path).read_text().strip().partition(":")
    if not user or not password:
        raise ValueError(f"{path}: expected one line 'user:password'")
    return user, password


MESSAGES = ["put", "delete", "declare_subscriber", "query", "declare_queryable", "reply", "liveliness_token",
            "declare_liveliness_subscriber", "liveliness_query"]
DECLARATIONS = ["declare_subscriber", "declare_liveliness_subscriber", "declare_queryable"]


def access_control(graph: nx.DiGraph | CommSchedule, keys: Keys, *, planner: bool, tls: bool = False,
                   peers: Sequence[str] = ()) -> dict:
    """The ACL of one router, for a graph or a graph schedule; ``tls``: subjects also matched on
    certificate common names; ``peers``: the other routers of a run with sites (see the module's docstring)."""
    from world.comm_schedule import CommSchedule

    rules: list[dict] = []
    subjects: list[dict] = []
    policies: list[dict] = []
    # over TLS a subject needs a certificate, which a Unix socket has not: the watcher is also let in
    # by its password alone over the router's local socket (in a directory only the run's owner can enter)
    also = {WATCHER: [LOCAL_WATCHER]} if tls else {}

    def grant(role: str, rule_id: str, messages: list[str], flow: str | None, key_exprs: list[str]) -> None:
        rule = {"id": rule_id, "messages": messages, "key_exprs": key_exprs, "permission": "allow"}
        if flow:
            rule["flows"] = [flow]
        rules.append(rule)
        policies.append({"rules": [rule_id], "subjects": [role, *also.get(role, [])]})

    def publishes(role: str, key_exprs: list[str]) -> None:
        grant(role, f"{role}-publishes", ["put"], "ingress", key_exprs)

    def hears(role: str, key_exprs: list[str]) -> None:
        grant(role, f"{role}-hears", ["put"], "egress", key_exprs)

    comm = CommSchedule.of(graph)
    hubs = list(comm.hubs)
    everyone = roles(hubs, planner=planner)
    for role in everyone:
        subjects.append({"id": role, "usernames": [role]} | ({"cert_common_names": [role]} if tls else {}))
        grant(role, f"{role}-subscribes", ["declare_subscriber", "declare_liveliness_subscriber"], None, ["**"])
        grant(role, f"{role}-alive", ["liveliness_token"], "ingress",
              [keys.alive(role), keys.alive(spare_token(role, "*"))])

    publishes(WORLD, [keys.world_all])
    hears(WORLD, [keys.status("*"), keys.proposal("*")]
          + ([keys.status_any_period, keys.proposal_any_period] if comm.scheduled else []))
    for watcher, alive in ((WORLD, keys.alive_all), (WATCHER, keys.alive_any)):
        grant(watcher, f"{watcher}-asks-alive", ["liveliness_query"], "ingress", [alive])
        grant(watcher, f"{watcher}-watches", ["liveliness_token"], "egress", [alive])
    hears(WATCHER, [keys.results, keys.start, keys.commit, keys.viz_all])
    # mrta run learns where each router listens from the router's admin space
    grant(WATCHER, f"{WATCHER}-asks-router", ["query"], "ingress", [ADMIN_ROUTER])
    grant(WATCHER, f"{WATCHER}-hears-router", ["reply"], "egress", [ADMIN_ROUTER])
    if tls:
        subjects.append({"id": LOCAL_WATCHER, "usernames": [WATCHER], "link_protocols": [UNIX_SOCKET]})
    hears(RECORDER, [keys.all])
    if planner:
        publishes(PLANNER, [keys.planner_all])
        hears(PLANNER, [keys.sensed("*"), keys.start, keys.commit])
    for h in hubs:
        role = hub_role(h)
        publishes(role, [key(h, k) for k in _periods(comm) for key in (keys.status_in, keys.proposal_in)]
                  + ([keys.sensed(h)] if planner else []))
        hears(role, [keys.start, keys.tick(h), keys.round]
              + ([keys.plan(h)] if planner else [])
              + [key(g, k) for k in _periods(comm) for key in (keys.status_in, keys.proposal_in)
                 for g in sorted(comm.observed(h, k or 0))])
    for peer in peers:
        subjects.append({"id": peer, "cert_common_names": [peer]})
        grant(peer, f"{peer}-declares", DECLARATIONS, None, ["**"])
        grant(peer, f"{peer}-relays", [m for m in MESSAGES if m not in DECLARATIONS], None, [keys.all])
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def _periods(comm: CommSchedule) -> list[int | None]:
    """The periods whose keys the ACL names (None: a fixed graph's keys)."""
    return list(range(len(comm.periods))) if comm.scheduled else [None]


def router_config(graph: nx.DiGraph | CommSchedule, keys: Keys, dictionary_file: Path | str, *, planner: bool,
                  listen: str | None = None, tls: TlsFiles | None = None, peers: Sequence[str] = (),
                  connect: Sequence[str] = (), login: tuple[str, str] | None = None) -> dict:
    """A complete Zenoh router configuration for one run. With ``tls`` it listens on ``tls/`` and
    requires clients' certificates; ``connect`` and ``login``: the other site's router it links to,
    and this router's username and password there."""
    usrpwd: dict = {"dictionary_file": str(dictionary_file)}
    if login is not None:
        usrpwd |= {"user": login[0], "password": login[1]}
    transport: dict = {"auth": {"usrpwd": usrpwd}}
    if tls is not None:
        transport["link"] = {"tls": router_tls(tls)}
    conf = {
        "mode": "router",
        "listen": {"endpoints": [listen or f"{'tls' if tls else 'tcp'}/127.0.0.1:0"]},
        "scouting": SCOUTING_OFF,
        "adminspace": {"enabled": True},
        "transport": transport,
        "access_control": access_control(graph, keys, planner=planner, tls=tls is not None, peers=peers),
    }
    if connect:
        conf["connect"] = {"endpoints": list(connect)}
    return conf


def client_config(connect: list[str], credentials: tuple[str, str] | None = None,
                  tls: TlsFiles | None = None) -> dict:
    conf: dict = {"mode": "client", "connect": {"endpoints": list(connect)}, "scouting": SCOUTING_OFF}
    transport: dict = {}
    if credentials is not None:
        user, password = credentials
        transport["auth"] = {"usrpwd": {"user": user, "password": password}}
    if tls is not None:
        transport["link"] = {"tls": client_tls(tls)}
    if transport:
        conf["transport"] = transport
    return conf


def dumps(config: dict) -> str:
    return json.dumps(config, indent=2)
