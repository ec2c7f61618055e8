"""Communication graphs: links, weight matrix, connectivity errors."""

from __future__ import annotations

import numpy as np
import pytest

from coop_marl.errors import TopologyError
from coop_marl.task.topology import build_graph, check_informed


@pytest.mark.parametrize(
    "kind, n, links",
    [("ring", 6, 6), ("line", 100, 99), ("ring", 100, 100), ("complete", 100, 4950), ("star", 6, 5), ("grid", 9, 12)],
)
def test_number_of_links(kind, n, links):
    assert build_graph(kind, n).num_links == links


def test_weight_matrix_has_unit_diagonal_and_neighbour_ones():
    topo = build_graph("ring", 5)
    A = topo.adjacency
    assert np.all(np.diag(A) == 1)
    assert np.array_equal(A, A.T)
    assert topo.neighbors(0) == (1, 4)
    assert [j for j in range(5) if A[0, j] and j != 0] == [1, 4]


def test_algebraic_connectivity_of_a_ring_matches_its_formula():
    for n in (4, 7, 12):
        assert build_graph("ring", n).algebraic_connectivity == pytest.approx(2 - 2 * np.cos(2 * np.pi / n))


def test_random_graph_is_connected_and_seeded():
    a = build_graph("random", 12, p=0.2, seed=5)
    b = build_graph("random", 12, p=0.2, seed=5)
    assert a.edges == b.edges
    assert a.algebraic_connectivity > 0


def test_disconnected_edges_name_the_unreachable_arms():
    with pytest.raises(TopologyError, match=r"arms \[4, 5\] are unreachable from arm 0"):
        build_graph("edges", 6, edges=[[0, 1], [1, 2], [2, 3], [4, 5]])


@pytest.mark.parametrize(
    "edges, message",
    [([[0, 7]], "arm 7, which does not exist"), ([[1, 1]], "self-loop"), ([[0, 1, 2]], "pair of arm indices")],
)
def test_bad_edges(edges, message):
    with pytest.raises(TopologyError, match=message):
        build_graph("edges", 3, edges=edges)


def test_informed_set_errors():
    with pytest.raises(TopologyError, match="informed set is empty"):
        check_informed([], 4)
    with pytest.raises(TopologyError, match="informed arm 9 does not exist"):
        check_informed([9], 4)
    assert check_informed([3, 1], 4) == (1, 3)


def test_unknown_kind_lists_the_valid_ones():
    with pytest.raises(TopologyError, match="expected one of"):
        build_graph("hypercube", 4)
