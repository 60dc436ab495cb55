"""Communication graphs over hubs, and the information group number gamma(G).

Hubs are numbered 1..H as in the paper. An edge (h1, h2) means hub h1 observes the decisions of hub
h2; every hub observes itself (its closed neighbourhood includes it). gamma(G) is the number of
distinct closed observed-sets {h} | {j : (h, j) in E} (Grimsman, Brown and Marden's information
groups): 1 for the complete graph, H for the empty graph.

The edge-removal series ``gammaK`` starts from the complete graph and removes, in order, 1->2, 3->1,
4->3, then (h, h-1) for h = 5, 6, ...; each removal gives one more hub a closed set of its own, so
``gammaK`` has gamma exactly K (``gammaH`` is the empty graph). The paper's text writes the third
removal as 3->4; under the paper's own edge semantics that removal leaves gamma at 3, while 4->3 (what
the paper's public code removes) gives 4.
"""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import networkx as nx

from world import files

NAMED = ("complete", "star", "ring", "empty")
_GAMMA = re.compile(r"gamma([0-9]{1,9})")


class GraphError(ValueError):
    """A graph specification that names no graph, or a hub that does not exist."""


def complete(n_hubs: int) -> nx.DiGraph:
    g = empty(n_hubs)
    g.add_edges_from(itertools.permutations(range(1, n_hubs + 1), 2))
    return g


def empty(n_hubs: int) -> nx.DiGraph:
    g: nx.DiGraph = nx.DiGraph()
    g.add_nodes_from(range(1, n_hubs + 1))
    return g


def star(n_hubs: int, centre: int = 1) -> nx.DiGraph:
    g = empty(n_hubs)
    for h in g.nodes:
        if h != centre:
            g.add_edges_from([(centre, h), (h, centre)])
    return g


def ring(n_hubs: int) -> nx.DiGraph:
    g = empty(n_hubs)
    if n_hubs > 1:
        for h in range(1, n_hubs + 1):
            nxt = h % n_hubs + 1
            g.add_edges_from([(h, nxt), (nxt, h)])
    return g


def removal_sequence(n_hubs: int) -> list[tuple[int, int]]:
    """The directed edges removed, in order, by the edge-removal series."""
    seq = [(1, 2), (3, 1), (4, 3)] + [(h, h - 1) for h in range(5, n_hubs + 1)]
    return seq[: max(n_hubs - 2, 0)]


def gamma_series(n_hubs: int, k: int) -> nx.DiGraph:
    """The series' graph with gamma = k (1 = complete, n_hubs = empty)."""
    if not 1 <= k <= n_hubs:
        raise GraphError(f"gamma{k} needs 1 <= {k} <= {n_hubs} (the number of hubs)")
    if k == n_hubs:
        return empty(n_hubs)
    g = complete(n_hubs)
    g.remove_edges_from(removal_sequence(n_hubs)[: k - 1])
    return g


def undirected(g: nx.DiGraph) -> nx.DiGraph:
    """Every edge in both directions."""
    out = g.copy()
    out.add_edges_from((b, a) for a, b in g.edges)
    return out


_HUB = re.compile(r"[0-9]{1,9}")


def from_edge_list(text: str, n_hubs: int, source: str = "edge list") -> nx.DiGraph:
    """Edges ``h1 h2`` (or ``h1,h2`` or ``h1 -> h2``), one per line; ``#`` starts a comment. A line that
    is not an edge is named by its number only (the file may not be an edge list at all, and its
    content is not repeated)."""
    g = empty(n_hubs)
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = [p for p in re.split(r"[\s,]+|->", line) if p]
        if len(parts) != 2 or not all(_HUB.fullmatch(p) for p in parts):
            raise GraphError(f"{source}:{lineno}: expected two hub numbers (ASCII digits) 'h1 h2'")
        a, b = int(parts[0]), int(parts[1])
        for h in (a, b):
            if not 1 <= h <= n_hubs:
                raise GraphError(f"{source}:{lineno}: hub {h} does not exist (hubs are 1..{n_hubs})")
        if a == b:
            raise GraphError(f"{source}:{lineno}: hub {a} observing itself is not an edge (every hub observes itself)")
        g.add_edge(a, b)
    return g


MAX_HUBS = 10_000


def build(spec: str, n_hubs: int, *, make_undirected: bool = False) -> nx.DiGraph:
    """A graph from its name (complete, star, ring, empty, gammaK) or an edge-list file's path."""
    if not 1 <= n_hubs <= MAX_HUBS:
        raise GraphError(f"a graph needs 1..{MAX_HUBS} hubs, not {n_hubs}")
    if spec == "complete":
        g = complete(n_hubs)
    elif spec == "star":
        g = star(n_hubs)
    elif spec == "ring":
        g = ring(n_hubs)
    elif spec == "empty":
        g = empty(n_hubs)
    elif m := _GAMMA.fullmatch(spec):
        g = gamma_series(n_hubs, int(m.group(1)))
    else:
        path = Path(spec)
        try:
            exists = path.is_file()
        except (OSError, ValueError):  # a name no file can have (a NUL byte, too long)
            exists = False
        if not exists:
            raise GraphError(
                f"unknown graph {spec[:80]!r}: expected one of {', '.join(NAMED)}, gammaK, or an edge-list file"
            )
        g = from_edge_list(files.read_text(path, "edge-list file", GraphError), n_hubs, source=str(path))
    return undirected(g) if make_undirected else g


def observed(g: nx.DiGraph, hub: int) -> frozenset[int]:
    """The hubs whose decisions ``hub`` observes (itself excluded)."""
    return frozenset(g.successors(hub))


def observers(g: nx.DiGraph, hub: int) -> frozenset[int]:
    """The hubs that observe ``hub`` (itself excluded): who hears its decisions."""
    return frozenset(g.predecessors(hub))


def is_complete(g: nx.DiGraph) -> bool:
    n = g.number_of_nodes()
    return g.number_of_edges() == n * (n - 1)


def gamma(g: nx.DiGraph) -> int:
    """The information group number: distinct closed observed-sets."""
    return len({frozenset(g.successors(h)) | {h} for h in g.nodes})
