"""The typed API every allocation policy implements: the one description of the protocol.

A policy is a pure function from one hub's view of a planning turn (its information set I_i(t)
reduced to arrays, :class:`HubView`) to the tentative choices of that hub's idle drones. The same
object runs in ``mrta simulate`` (hubs in one process), in every hub process of ``mrta run`` (Zenoh),
in ``mrta compare`` and in sweeps; the built-in ones (IBR, EDD, Hungarian, SCoBA) implement exactly
this and nothing more.

**What a policy is.** An object with these attributes and one method (a frozen dataclass does it):

- ``name: str``: its name in tables and logs;
- ``max_rounds: int`` (>= 1): the rounds of turns it takes per tick. IBR iterates until no
  proposal changes (up to the configuration's ``max_rounds``); a one-shot policy (EDD, Hungarian)
  takes 1. A hub's turn in round r reads the observed hubs' round-r proposals of those that came
  before it in round r's random hub order, and their round-(r-1) proposals of the others
  (:mod:`agents.schedule`);
- ``plans_for_peers: bool``: it weighs the idle drones of observed hubs that have not proposed yet
  (``pending``); the hub then publishes its idle drones to its observers each tick. For the others
  that part of the view is empty;
- ``global_view: bool``: it must see every hub's packages and idle drones at once (SCoBA): it runs
  as one fleet planner, only under the complete graph, and its views hold the drones of every hub;
- ``respond(view: HubView) -> np.ndarray``: the (n,) integer choices of the view's drones, in the
  view's row order: a column index into ``view.tasks`` or :data:`IDLE`.

Optional: ``centralisable: bool`` (it claims that under the complete graph, with every hub sensing
every package, the hubs' turns give what one planner deciding for all drones gives:
``mrta check-policy`` then tests it), ``label`` and ``colour`` (its name and colour in figures), and
``respond_lists(view: ViewLists) -> list[int] | None``: the same answer from the same numbers as
Python lists, or None to be given the :class:`HubView` instead. A hub offers it turns of fewer than
``list_pairs`` (drone, package) pairs (the policy's, :data:`LIST_PAIRS` if it has none), where making
numpy arrays costs more than the turn's arithmetic (the built-in policies have it; a policy from outside
the package always gets a HubView).

Optional too: ``settles: bool``. It claims that the policy's answer x to a view, handed back to it as
the drones' current choices with the same claims and the drones in any order, is x again. A hub whose
claims have not changed since its last turn of the tick then proposes its last proposal again without
asking the policy: the same outcome, at the cost of comparing the claims (IBR under welfare max
declares it; ``mrta check-policy`` tests it).

**The rules.** ``respond`` holds no state between calls and draws no random numbers: the order in
which drones respond is the turn protocol's, so the outcome is a pure function of the seed. It must
not write into the view (its arrays may be shared read-only). A choice must be IDLE or a column whose
``travel`` is finite (a reachable package); several drones may choose the same column. Only idle
drones are in the view, and only packages the hub sensed that nobody it observes has attempted and
whose window is not over (K'_it, eq. (6)), so a valid choice is always a legal dispatch. The world
still checks every dispatch (:meth:`world.world.World.check_dispatch`).

**Policies from outside the package.** ``--policy package.module:Name`` (or ``policy = "..."`` in a
configuration or sweep file) imports ``Name`` from ``package.module``: a class built with no
arguments, or an :class:`agents.registry.PolicySpec` (which can add a parameter table). An installed
distribution can name its policies in the entry-point group ``mrta.policies``
(``name = "package.module:Name"``); they are then choices by name. Such a policy runs wrapped in
:class:`Checked`: an exception or an invalid answer is a :class:`PolicyError` naming the policy
(``mrta simulate``: one line, exit status 2; a hub process of ``mrta run``: the hub leaves the run as
a dead hub would, and the run completes). ``mrta check-policy`` runs the conformance suite on it;
``agents/examples/nearest.py`` is a complete example.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

IDLE = -1
"""A choice index meaning: stay idle at the hub."""

LIST_PAIRS = 400
"""Turns of fewer (drone, package) pairs than this, own and pending drones counted, are offered as
lists to a policy that has ``respond_lists`` (and no ``list_pairs`` of its own)."""


class HubView(NamedTuple):
    """What a hub knows when its turn comes, over the available packages K'_it (eq. (6)).

    Rows of ``p``, ``travel`` and ``current`` are the hub's idle drones *in the order in which they
    respond*; columns are the available packages in the tie rule's order of preference
    (:mod:`agents.ties`; by package number under ``index``): among equally valued candidates a policy
    takes the first. Drones of one hub have the same rows of ``p`` and ``travel``; ``travel`` is inf
    exactly where a package is out of the hub's reach (and ``p`` is 0 there).
    """

    t: int
    drones: np.ndarray  # (n,) own idle drones, in response order
    hubs: np.ndarray  # (n,) the hub of each of them (all the viewing hub's, but for the fleet planner)
    tasks: np.ndarray  # (K,) package numbers
    starts: np.ndarray  # (K,) window starts
    deadlines: np.ndarray  # (K,) window ends
    travel: np.ndarray  # (n, K) mean travel time of each own idle drone to each package (inf: unreachable, or
    #                     outside its hub's sensing region)
    p: np.ndarray  # (n, K) success probability p_ik(t) = F(deadline - t) of each own idle drone
    current: np.ndarray  # (n,) current tentative choice (column index or IDLE): this tick's earlier rounds
    claim_best: np.ndarray  # (K,) max p over the observed hubs' drones currently choosing each package
    claim_fail: np.ndarray  # (K,) product of (1 - p) over those drones
    pending_drones: np.ndarray  # (m,) observed hubs' idle drones that have not proposed yet this tick
    pending: np.ndarray  # (m, K) their p (0 outside their hub's sensing region)

    @property
    def claimed(self) -> np.ndarray:
        """Packages that some observed hub's drone currently chooses."""
        return self.claim_fail < 1.0


class ViewLists(NamedTuple):
    """A :class:`HubView`'s numbers as Python lists, matrices flat by rows (``p[i * K + k]``, as the
    scalar kernels of :mod:`agents.kernels` read them); what a view does not say is not here."""

    t: int
    drones: list[int]
    tasks: list[int]
    deadlines: list[float]
    p: list[float]  # n * K
    current: list[int]
    claim_best: list[float]
    claim_fail: list[float]
    pending_drones: list[int]
    pending: list[float]  # m * K

    @classmethod
    def of(cls, view: HubView) -> ViewLists:
        return cls(view.t, view.drones.tolist(), view.tasks.tolist(), view.deadlines.tolist(), view.p.ravel().tolist(),
                   view.current.tolist(), view.claim_best.tolist(), view.claim_fail.tolist(),
                   view.pending_drones.tolist(), view.pending.ravel().tolist())


@runtime_checkable
class Policy(Protocol):
    # read-only, so that a frozen dataclass implements them
    @property
    def name(self) -> str: ...
    @property
    def max_rounds(self) -> int: ...
    @property
    def plans_for_peers(self) -> bool: ...
    @property
    def global_view(self) -> bool: ...

    def respond(self, view: HubView) -> np.ndarray:
        """The (n,) choices of the hub's idle drones: column indices into ``view.tasks`` or IDLE."""
        ...


def withholds(policy: Policy) -> bool:
    """Whether the world may withhold a report that tells a resting hub nothing
    (:meth:`world.quiet.Quiet.withheld`): not when a hub reads its peers' statuses, which a hub sends
    on its report, nor when a fleet planner reads every hub's report."""
    return not (policy.plans_for_peers or policy.global_view)


class PolicyError(ValueError):
    """A policy that cannot run or misbehaved while running; its message is one line naming it."""


_FLAGS = {"name": str, "max_rounds": int, "plans_for_peers": bool, "global_view": bool}


def protocol_problem(policy: Any) -> str | None:
    """Why an object is not a policy (missing or mistyped attributes), or None."""
    for attr, kind in _FLAGS.items():
        if not hasattr(policy, attr):
            return f"has no attribute {attr!r} (a policy has {', '.join(_FLAGS)} and respond(view))"
        value = getattr(policy, attr)
        ok = isinstance(value, int) and not isinstance(value, bool) if kind is int else type(value) is kind
        if not ok:
            return f"{attr} must be {kind.__name__}, not {type(value).__name__} ({value!r})"
    if not policy.name:
        return "name is empty"
    if policy.max_rounds < 1:
        return f"max_rounds must be at least 1 (got {policy.max_rounds})"
    if not callable(getattr(policy, "respond", None)):
        return "has no method respond(view)"
    for claim in ("centralisable", "settles"):
        if not isinstance(getattr(policy, claim, False), bool):
            return f"{claim} must be bool, not {type(getattr(policy, claim)).__name__}"
    return None


def response_problem(view: HubView, x: Any) -> str | None:
    """Why ``x`` is not a valid answer to ``view``, or None."""
    n = len(view.drones)
    if not isinstance(x, np.ndarray):
        return f"returned {type(x).__name__}, not a numpy array"
    if x.shape != (n,):
        return f"returned shape {x.shape} for {n} idle drone(s)"
    if x.dtype.kind not in "iu":
        return f"returned dtype {x.dtype}, not integers"
    k = len(view.tasks)
    for i, c in enumerate(x.tolist()):
        if c == IDLE:
            continue
        if not 0 <= c < k:
            return f"chose column {c} for drone {int(view.drones[i])} ({k} package(s) available)"
        if not math.isfinite(view.travel[i, c]):
            return f"sent drone {int(view.drones[i])} to package {int(view.tasks[c])}, unreachable from its hub"
    return None


class Checked:
    """A policy from outside the package, with each answer checked: a :class:`PolicyError` naming the
    policy and what is wrong instead of an exception from inside it or an impossible dispatch."""

    def __init__(self, policy: Any, ref: str) -> None:
        self.policy = policy
        self.ref = ref
        self.name = policy.name
        self.max_rounds = policy.max_rounds
        self.plans_for_peers = policy.plans_for_peers
        self.global_view = policy.global_view
        self.centralisable = getattr(policy, "centralisable", False)
        self.settles = getattr(policy, "settles", False)

    def respond(self, view: HubView) -> np.ndarray:
        try:
            x = self.policy.respond(view)
        except Exception as e:
            raise PolicyError(f"policy {self.ref}: respond raised {type(e).__name__} at t={view.t}: {e}") from e
        why = response_problem(view, x)
        if why is not None:
            raise PolicyError(f"policy {self.ref}: at t={view.t} {why}")
        return x
