"""Communication graphs between arms (``docs/maths.md``; the weights of the patent's claim 3), built on networkx.

Arms are the nodes ``0 … N−1``; an undirected edge is one communication link. The weight
matrix ``A`` has ``A_ii = 1`` and ``A_ij = 1`` for neighbours.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from functools import cached_property

import networkx as nx
import numpy as np

from ..errors import TopologyError, nearest

__all__ = ["TOPOLOGY_KINDS", "Topology", "build_graph", "check_informed", "largest_observer_mode", "observer_modes"]

TOPOLOGY_KINDS = ("ring", "line", "star", "complete", "grid", "random", "edges")


class Topology:
    """A connected, undirected communication graph over ``num_arms`` arms.

    Args:
        graph: a networkx graph whose nodes are exactly ``0 … N−1``.
        name: a label for messages (``"ring"``, ``"edges"`` …).

    Raises:
        TopologyError: when the graph is empty, has self-loops, or is disconnected.
    """

    def __init__(self, graph: nx.Graph, name: str = "custom"):
        n = graph.number_of_nodes()
        if n == 0:
            raise TopologyError("a topology needs at least one arm; got a graph with no nodes")
        if set(graph.nodes) != set(range(n)):
            raise TopologyError(f"graph nodes must be 0..{n - 1}; got {sorted(graph.nodes)}")
        loops = list(nx.selfloop_edges(graph))
        if loops:
            raise TopologyError(
                f"topology {name!r} has self-loops {loops}; an arm always hears itself "
                "(A_ii = 1), remove these edges"
            )
        if not nx.is_connected(graph):
            reachable = nx.node_connected_component(graph, 0)
            unreachable = sorted(set(range(n)) - reachable)
            raise TopologyError(
                f"topology {name!r} with edges {sorted(tuple(sorted(e)) for e in graph.edges)} "
                f"is not connected: arms {unreachable} are unreachable from arm 0; "
                "add edges that join them"
            )
        self.graph = nx.freeze(graph.copy())
        self.name = name

    @property
    def num_arms(self) -> int:
        return self.graph.number_of_nodes()

    @cached_property
    def edges(self) -> tuple[tuple[int, int], ...]:
        """Communication links as sorted ``(i, j)`` pairs with ``i < j``."""
        return tuple(sorted(tuple(sorted(e)) for e in self.graph.edges))

    @property
    def num_links(self) -> int:
        """Number of communication links (undirected edges)."""
        return self.graph.number_of_edges()

    @cached_property
    def adjacency(self) -> np.ndarray:
        """Weight matrix A (N×N, int): 1 on the diagonal and between neighbours, else 0."""
        A = nx.to_numpy_array(self.graph, nodelist=range(self.num_arms), dtype=int)
        np.fill_diagonal(A, 1)
        A.setflags(write=False)
        return A

    def neighbors(self, i: int) -> tuple[int, ...]:
        """Arm ``i``'s graph neighbours (excluding ``i``), sorted."""
        return tuple(sorted(self.graph.neighbors(i)))

    @cached_property
    def max_degree(self) -> int:
        return max((d for _, d in self.graph.degree), default=0)

    @cached_property
    def algebraic_connectivity(self) -> float:
        """Second-smallest Laplacian eigenvalue λ₂ (0 for a single arm)."""
        if self.num_arms < 2:
            return 0.0
        return float(np.sort(nx.laplacian_spectrum(self.graph))[1])

    def consensus_rate(self, rho, c0: float, dt: float | None = None) -> float:
        """Predicted exponential decay rate [1/s] of the formation error under eq. (1) (``docs/maths.md``).

        With the equality met exactly, e = δ − r_d obeys ė = −c0 (I − W⁻¹A) e, where
        W = diag(Σ_j A_ij + ρ_i); the slowest mode decays at c0·λ_min(I − W⁻¹A). With a control
        period ``dt`` [s] the step map is (I − c0·dt·(I − W⁻¹A)), i.e. −ln(1 − c0·dt·λ_min)/dt.
        """
        rho = np.asarray(rho, dtype=float)
        A = self.adjacency.astype(float)
        w = A.sum(axis=1) + rho
        lam = float(np.min(np.linalg.eigvals(np.eye(self.num_arms) - A / w[:, None]).real))
        if dt is None:
            return c0 * lam
        return float(-np.log(1.0 - c0 * dt * lam) / dt)

    def __repr__(self) -> str:
        return f"Topology({self.name!r}, arms={self.num_arms}, links={self.num_links})"


def observer_modes(A: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Eigenvalues λ of (I + D)⁻¹ L_u, the reference observer's error modes (ascending).

    ``A`` (N×N, A_ii = 1) and ``rho`` (N,) as in force; L_u is the Laplacian of A restricted to
    the uninformed arms that are linked to anything, D their degrees. The observer of
    :mod:`coop_marl.comm.observer` with gain g contracts each mode by |1 − g λ| per step:
    stable iff g λ_max < 2, and the slowest mode decays as (1 − g λ_min)^k.
    """
    A = np.asarray(A, dtype=float)
    adj = A - np.diag(np.diag(A))
    degree = adj.sum(axis=1)
    keep = np.flatnonzero((np.asarray(rho) == 0) & (degree > 0))
    if len(keep) == 0:
        return np.zeros(0)
    L = (np.diag(degree) - adj)[np.ix_(keep, keep)]
    scaled = L / np.sqrt(1.0 + degree[keep])[:, None] / np.sqrt(1.0 + degree[keep])[None, :]  # symmetric similar
    return np.sort(np.linalg.eigvalsh(scaled))


#: from this many observer modes on, :func:`largest_observer_mode` finds the largest by Lanczos
#: iterations over a sparse matrix instead of every eigenvalue of a dense one
SPARSE_MODES_FROM = 400


def largest_observer_mode(neighbors, rho) -> float:
    """The largest of :func:`observer_modes` (0 when there is none), from neighbour lists
    (``neighbors[i]``: arm i's neighbours in force) without an N×N table: the same matrix, dense
    below :data:`SPARSE_MODES_FROM` modes, sparse (``scipy.sparse.linalg.eigsh``) from there."""
    degree = np.array([len(nb) for nb in neighbors], dtype=float)
    keep = np.flatnonzero((np.asarray(rho) == 0) & (degree > 0))
    if len(keep) == 0:
        return 0.0
    at = np.full(len(neighbors), -1, dtype=np.int64)
    at[keep] = np.arange(len(keep))
    scale = 1.0 / np.sqrt(1.0 + degree)
    rows, cols, vals = [], [], []
    for i in keep.tolist():
        rows.append(at[i])
        cols.append(at[i])
        vals.append(degree[i] * scale[i] * scale[i])
        for j in neighbors[i]:
            if at[j] >= 0:
                rows.append(at[i])
                cols.append(at[j])
                vals.append(-scale[i] * scale[j])
    if len(keep) < SPARSE_MODES_FROM:
        dense = np.zeros((len(keep), len(keep)))
        dense[rows, cols] = vals
        return float(np.linalg.eigvalsh(dense)[-1])
    from scipy.sparse import csr_matrix
    from scipy.sparse.linalg import eigsh

    matrix = csr_matrix((vals, (rows, cols)), shape=(len(keep), len(keep)))
    return float(eigsh(matrix, k=1, which="LA", tol=1e-10, return_eigenvectors=False)[0])


def _grid_shape(n: int, rows: int | None) -> tuple[int, int]:
    if rows is None:
        rows = max(r for r in range(1, int(math.isqrt(n)) + 1) if n % r == 0)
    if rows <= 0 or n % rows:
        raise TopologyError(
            f"grid topology: {n} arms cannot fill {rows} rows evenly; "
            f"choose rows among {[r for r in range(1, n + 1) if n % r == 0]}"
        )
    return rows, n // rows


def build_graph(
    kind: str,
    num_arms: int,
    *,
    edges: Iterable[Sequence[int]] | None = None,
    rows: int | None = None,
    p: float = 0.3,
    seed: int = 0,
    hub: int = 0,
) -> Topology:
    """Build a named topology.

    Args:
        kind: one of :data:`TOPOLOGY_KINDS`.
        num_arms: number of arms N ≥ 1.
        edges: the explicit edge list for ``kind="edges"``.
        rows: grid rows (default: the most square factorisation of N).
        p: edge probability of the ``"random"`` graph (Erdős–Rényi, redrawn from ``seed``,
            ``seed+1`` … until connected).
        seed: seed of the random graph.
        hub: the centre arm of a ``"star"``.
    """
    if not isinstance(num_arms, int) or num_arms < 1:
        raise TopologyError(f"num_arms must be a positive integer; got {num_arms!r}")
    n = num_arms
    if kind == "ring":
        g = nx.cycle_graph(n) if n > 2 else nx.path_graph(n)
    elif kind == "line":
        g = nx.path_graph(n)
    elif kind == "star":
        if not 0 <= hub < n:
            raise TopologyError(f"star hub {hub} is not an arm; expected 0..{n - 1}")
        g = nx.Graph()
        g.add_nodes_from(range(n))
        g.add_edges_from((hub, j) for j in range(n) if j != hub)
    elif kind == "complete":
        g = nx.complete_graph(n)
    elif kind == "grid":
        r, c = _grid_shape(n, rows)
        g = nx.convert_node_labels_to_integers(nx.grid_2d_graph(r, c), ordering="sorted")
    elif kind == "random":
        if not 0.0 < p <= 1.0:
            raise TopologyError(f"random topology: edge probability p={p!r} must be in (0, 1]")
        for attempt in range(1000):
            g = nx.gnp_random_graph(n, p, seed=seed + attempt)
            if nx.is_connected(g):
                break
        else:
            raise TopologyError(
                f"random topology: no connected G({n}, p={p}) in 1000 draws from seed {seed}; "
                "raise p"
            )
    elif kind == "edges":
        if edges is None:
            raise TopologyError("topology 'edges' needs an 'edges' list such as [[0, 1], [1, 2]]")
        g = nx.Graph()
        g.add_nodes_from(range(n))
        for e in edges:
            e = tuple(e)
            if len(e) != 2 or not all(isinstance(v, (int, np.integer)) for v in e):
                raise TopologyError(f"edge {list(e)!r} must be a pair of arm indices [i, j]")
            i, j = int(e[0]), int(e[1])
            bad = [v for v in (i, j) if not 0 <= v < n]
            if bad:
                raise TopologyError(
                    f"edge {[i, j]} names arm {bad[0]}, which does not exist; "
                    f"arms are 0..{n - 1}"
                )
            if i == j:
                raise TopologyError(
                    f"edge {[i, j]} is a self-loop; an arm always hears itself, remove it"
                )
            g.add_edge(i, j)
    else:
        raise TopologyError(f"unknown topology {kind!r}{nearest(kind, TOPOLOGY_KINDS)}; expected one of {list(TOPOLOGY_KINDS)}")
    return Topology(g, kind)


def check_informed(informed: Iterable[int], num_arms: int) -> tuple[int, ...]:
    """Validate the informed set (arms with ρ_i = 1) and return it sorted."""
    informed = list(informed)
    if not informed:
        raise TopologyError(
            "the informed set is empty: at least one arm must receive the reference "
            "(ρ_i = 1); give e.g. informed = [0]"
        )
    for i in informed:
        if not isinstance(i, (int, np.integer)) or isinstance(i, bool) or not 0 <= i < num_arms:
            raise TopologyError(
                f"informed arm {i!r} does not exist; expected indices in 0..{num_arms - 1}"
            )
    if len(set(informed)) != len(informed):
        raise TopologyError(f"informed set {informed} lists an arm twice")
    return tuple(sorted(int(i) for i in informed))
