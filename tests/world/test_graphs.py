import pytest

from world import graphs


@pytest.mark.parametrize("h", [2, 5, 6, 10])
def test_gamma_of_complete_and_empty(h):
    assert graphs.gamma(graphs.complete(h)) == 1
    assert graphs.gamma(graphs.empty(h)) == h


@pytest.mark.parametrize("h", [5, 6, 10])
def test_edge_removal_series_has_gamma_k_at_every_step(h):
    for k in range(1, h + 1):
        assert graphs.gamma(graphs.build(f"gamma{k}", h)) == k


def test_paper_removal_steps_for_five_hubs():
    g2, g3, g4 = (graphs.gamma_series(5, k) for k in (2, 3, 4))
    full = set(graphs.complete(5).edges)
    assert full - set(g2.edges) == {(1, 2)}
    assert full - set(g3.edges) == {(1, 2), (3, 1)}
    assert full - set(g4.edges) == {(1, 2), (3, 1), (4, 3)}
    # the text's 3->4 would leave gamma at 3
    alt = graphs.gamma_series(5, 3)
    alt.remove_edge(3, 4)
    assert graphs.gamma(alt) == 3


def test_star_ring_and_undirected():
    star = graphs.star(5)
    assert set(star.successors(1)) == {2, 3, 4, 5}
    assert set(star.successors(3)) == {1}
    ring = graphs.ring(5)
    assert set(ring.successors(1)) == {2, 5}
    assert set(ring.successors(3)) == {2, 4}
    g = graphs.undirected(graphs.gamma_series(5, 2))
    assert graphs.gamma(g) == 1


def test_edge_list_file(tmp_path):
    f = tmp_path / "g.txt"
    f.write_text("# hub 1 hears 2\n1 2\n2,3\n3 -> 1\n")
    g = graphs.build(str(f), 3)
    assert set(g.edges) == {(1, 2), (2, 3), (3, 1)}
    f.write_text("1 7\n")
    with pytest.raises(graphs.GraphError, match="hub 7 does not exist"):
        graphs.build(str(f), 5)


def test_unknown_graph_and_out_of_range_gamma():
    with pytest.raises(graphs.GraphError, match="unknown graph"):
        graphs.build("tree", 5)
    with pytest.raises(graphs.GraphError):
        graphs.build("gamma6", 5)
