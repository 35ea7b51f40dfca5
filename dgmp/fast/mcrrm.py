"""MC-RRM on the fast engine: batched, with shared nodes, lazy checks, pruning and repaired
shortest paths.

The same algorithm as :func:`dgmp.planning.mcrrm.plan_mcrrm` (Sec. 3.2.1, read it first) on the same
:class:`dgmp.problem.PlanningProblem`, with the same options (:class:`dgmp.problem.MCRRMOptions`),
the same edge costs, sampling, time rules and Dijkstra schedule (:mod:`dgmp.problem`), built for
speed. ``MCRRMOptions(batch_max=1, share_nodes=False)`` grows the reference's nodes (tested); the
defaults change results only as the items below say. :class:`Roadmap`, the global graph, is shared
with PRM (:mod:`dgmp.planning.baselines`).

What it does beyond the reference
---------------------------------
* **Components that reach the same sample** (``share_nodes=True``, the default). A sample
  within d_max of the nearest nodes of several components is where each of them would add its
  new node; the paper does not say whether that is one node or several. We add one node, in
  the node sets of all those components, with an extension edge to each of their nearest nodes
  (likewise, two components extending from one shared node toward a farther sample share the
  new node; with the time rule ``"parent"`` only nodes of the same slot are shared). One node
  per component (``share_nodes=False``, the reference's) makes exact copies that cost edges,
  neighbour queries and searches. With shared nodes one k-nearest query of the global graph
  per sample gives every component's nearest node (the first of its members among the k_n
  nearest, :func:`component_nearest`; exact) and the RRG candidates of a node at the sample.
* **Batches.** An iteration processes B samples at once with B = clip(samples // 32, 1,
  batch_max): nearest-node queries see the roadmap as it was at the start of the batch,
  radius connections also see the earlier new nodes of the same batch (so the components
  still meet within a batch). The first 32 samples are strictly sequential, and
  ``batch_max=1`` gives the sequential algorithm throughout. The extension edges of one batch
  go to ``in_collision`` / ``edge_free`` in one call each, and the costs of all its new edges
  to ``cost`` in one call. So a batch adds at most about 1/32 of the nodes a roadmap already
  has. Batches never straddle a Dijkstra checkpoint; snapshots are taken at the first batch
  boundary at or after the requested count. ``python -m dgmp.study.bench plan`` shows what the
  batch size costs and changes.
* **Reproducibility across budgets**: samples come from fixed chunks of 1024 draws, batch
  boundaries depend only on the sample count and the checkpoints, and a new node's r_n and
  k_n use the node count when it is added, so a run that differs only by a larger budget
  rebuilds the smaller run's roadmap and adds to it: its cost is never worse (tested).
* **Lazy edge validation** (``lazy=True``, the default; LazyPRM, Bohlin and Kavraki 2000):
  the extension edge of a new node is checked at once (it decides whether the node exists;
  the new end first, then the segment), but the RRG connection edges are stored *pending*
  with their costs and checked only when a search returns a path through them; an edge found
  in collision is deleted and the search repeated until the path is fully checked. When a
  deleted edge was the tree edge of its target, the other pending edges into the target and
  out of its parent are checked for the same repair, and so on from the tree edges among
  those found in collision: near an obstacle they mostly collide too. Every search still
  returns a shortest free path (same costs; among equal-cost paths another may be kept).
  Each segment is checked at most once. Nodes never depend on connection edges, so the
  roadmap and every anytime cost equal the eager version's (``lazy=False``; tested). Edge
  *costs* are still computed when an edge is added (the search needs them), except for pruned
  edges (next item).
* **Pruning** (when the problem has a ``cost_bound``, a cheap lower bound of H; for the robot
  the joint-angle term of H): once a solution of cost c* exists, a new edge spanning more than
  16 slots whose bounded cost already reaches c* is not added; no path through it can cost
  less than c*, so every anytime cost is unchanged (same history, tested); only the stored
  roadmap lacks those edges. The bound is summed over 16 evenly spaced terms of the edge first
  (a partial sum of positive terms is a bound), then over all of them; the robot's bound
  (``dgmp.planning.pipeline.JointTermBound``) sums all of an edge's terms in closed form, O(1)
  per edge. This matters where the guiding path passes near the same configurations at distant
  times (a sugar model dips into the bowl and comes back): k(x) then joins configurations that
  are close in C-space but hundreds of slots apart, and those edges are hopelessly expensive.
  Each scheduled search is also pruned at the best cost so far (``limit=``), which cannot
  discard an improving path.
* **Storage**: nodes and edges live in flat growing numpy arrays (edge endpoints ``int32``,
  costs ``float64``, one state byte; no Python object per edge). Costs stay ``float64``: a
  plan's cost must equal its trajectory cost to 1e-12.
* **Shortest paths**: the distances from the start are kept between searches and repaired
  (:mod:`dgmp.fast.path`): the edges added since the last search lower them, an edge found in
  collision resets the subtree that hung from it. The result is a Dijkstra's over the current
  roadmap (:meth:`Roadmap.shortest_path_dijkstra`, scipy's, is the tests' reference).
* **Nearest neighbours**: a k-d tree that grows by insertion (full leaves split, nothing is
  rebuilt), one for the global graph and one per component, queried by compiled code
  (:mod:`dgmp.fast.knn`).

References
----------
Bohlin, R. and Kavraki, L. E. (2000). Path planning using lazy PRM. ICRA.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from time import perf_counter
from typing import Callable

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from dgmp.fast import knn as fastknn, path as fastpath
from dgmp.problem import (LazyStats, MCRRMOptions, Plan, PlanningProblem, SampleStream,
                          checked_cost, checked_edge_free, checked_in_collision, dijkstra_schedule,
                          edge_cost, edge_terms, expand_path, guide_arclength, guide_components,
                          has_converged, sample_guide_mixture, start_planning, time_index,
                          time_index_window)



# --------------------------------------------------------------------------------------------
# Growing storage and nearest neighbours
# --------------------------------------------------------------------------------------------

class GrowingArray:
    """A numpy array that grows geometrically (amortised O(1) appends).

    Parameters
    ----------
    shape_tail : tuple of int
        Shape of one row (``()`` for a 1-D array).
    dtype : numpy dtype
    capacity : int
        Initial number of rows.
    growth : float
        Capacity factor when full (1.5: during a reallocation at most 2.5 times the data
        are held, against 3 times for doubling).
    """

    def __init__(self, shape_tail=(), dtype=float, capacity=1024, growth: float = 1.5):
        self.data = np.empty((capacity, *shape_tail), dtype=dtype)
        self.n = 0
        self.growth = growth

    def append(self, values) -> np.ndarray:
        """Append rows; return their indices (k,) int64."""
        values = np.asarray(values, dtype=self.data.dtype)
        k = len(values)
        self.data = _fit(self.data, self.n + k, self.n, self.growth)
        self.data[self.n:self.n + k] = values
        self.n += k
        return np.arange(self.n - k, self.n)

    def view(self) -> np.ndarray:
        """The stored rows (a view, shape (n, *shape_tail))."""
        return self.data[:self.n]

    @property
    def nbytes(self) -> int:
        """Bytes allocated (capacity, not just the stored rows)."""
        return self.data.nbytes


class NeighbourIndex:
    """Nearest and k-nearest-within-radius queries over a growing point set.

    A k-d tree that grows by insertion (:class:`dgmp.fast.knn.KDTree`: new points go down to a
    leaf, a full leaf splits, nothing is rebuilt), queried by compiled code with one heap of
    the k best. Insertion costs O(depth) per point.

    Parameters
    ----------
    dim : int
        Dimension D of the points.
    leaf : int
        Most points of a leaf of the tree.
    """

    def __init__(self, dim: int, leaf: int = fastknn.LEAF):
        self.dim = dim
        self.tree = fastknn.KDTree(dim, leaf)

    @property
    def n(self) -> int:
        """Number of points."""
        return self.tree.n

    def add(self, X: np.ndarray, ids: np.ndarray) -> None:
        """Insert points X (k, D) with integer labels ids (k,)."""
        self.tree.add(X, ids)

    def query(self, Q: np.ndarray, k: int, radius: float = np.inf):
        """The at most k nearest points within ``radius`` of each query point.

        Parameters
        ----------
        Q : ndarray, shape (M, D)
        k : int
            At least 1.
        radius : float

        Returns
        -------
        dist : ndarray, shape (M, k'), k' = min(k, number of points)
            Distances, ascending, ``inf`` where fewer than k' points qualify.
        ids : ndarray, shape (M, k'), int
            Their labels, -1 where missing; equal distances in increasing label order.
        """
        if k < 1:
            raise ValueError(f"k: must be >= 1, got {k}")
        Q = np.ascontiguousarray(Q, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != self.dim:
            raise ValueError(f"Q: expected shape (M, {self.dim}), got {Q.shape}")
        kk = min(int(k), self.n)
        if kk == 0:
            return np.full((len(Q), 0), np.inf), np.full((len(Q), 0), -1, dtype=np.int64)
        return self.tree.query(Q, kk, radius)

    def nearest(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (M,) and label (M,) of the nearest point to each of Q (M, D)."""
        d, j = self.query(Q, 1)
        if d.shape[1] == 0:
            return np.full(len(Q), np.inf), np.full(len(Q), -1, dtype=np.int64)
        return d[:, 0], j[:, 0]


def component_nearest(index: NeighbourIndex, member: np.ndarray, comps: list, Q: np.ndarray,
                      k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest node of each component to each query point, through one query of the union.

    The k nearest points of ``index`` (the union of the components' node sets) are fetched
    once; a component's nearest point is the first of its members among them (the same point,
    ties included, as its own index returns: both order by distance, then label). Only the
    components with no member among the k are queried in their own index.

    Parameters
    ----------
    index : NeighbourIndex
        All the nodes, labelled 0..n-1.
    member : ndarray of bool, shape (n, C)
        ``member[i, c]``: node i is in component c.
    comps : list of NeighbourIndex
        The C components' indices (same labels).
    Q : ndarray, shape (M, D)
    k : int
        Points fetched per query (at least 1).

    Returns
    -------
    near : ndarray of int64, shape (M, C)
        Label of each component's nearest node.
    dist, labels : ndarray, shape (M, k')
        The k' = min(k, n) nearest nodes of the union (:meth:`NeighbourIndex.query`).
    """
    dist, lab = index.query(Q, k)
    near = fastknn.first_members(lab, member)                     # -1: none among the k'
    for c in np.flatnonzero((near < 0).any(axis=0)):
        miss = near[:, c] < 0
        near[miss, c] = comps[c].nearest(Q[miss])[1]
    return near, dist, lab


def _fit(a: np.ndarray, n: int, used: int | None = None, growth: float = 1.5) -> np.ndarray:
    """``a`` if it holds n rows, else a larger copy of its first ``used`` rows (default all):
    ``max(n, growth len(a) + 1)`` rows, the rest uninitialised."""
    if len(a) >= n:
        return a
    used = len(a) if used is None else used
    out = np.empty((max(n, int(growth * len(a)) + 1), *a.shape[1:]), dtype=a.dtype)
    out[:used] = a[:used]
    return out


# --------------------------------------------------------------------------------------------
# The roadmap (global graph) shared by MC-RRM and PRM
# --------------------------------------------------------------------------------------------

@dataclass
class RoadmapSnapshot:
    """The roadmap at one sample count, for plotting (Figure 4).

    Attributes
    ----------
    samples : int
        Samples drawn so far.
    nodes : ndarray, shape (n, D)
    edges : ndarray, shape (m, 2), int32
        Directed edges (source, target) not known to collide; a level edge appears in both
        directions.
    component : ndarray, shape (n,), int
        Component C_i of each node (the first that reached it, when several share it), -1 for
        nodes not from a component.
    sample_points : ndarray, shape (s, D)
        The raw samples drawn.
    pending : ndarray, shape (m,), bool
        Edges not collision-checked yet (lazy roadmaps; all False for an eager one).
    """

    samples: int
    nodes: np.ndarray
    edges: np.ndarray
    component: np.ndarray
    sample_points: np.ndarray
    pending: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))


PRUNE_RTOL = 1e-6
"""Relative margin by which a closed-form edge bound must exceed the best cost to prune the edge."""

PENDING, FREE, BLOCKED = 0, 1, fastpath.BLOCKED
"""Edge status codes of :class:`Roadmap` (the low two bits of its state byte)."""
_STATUS = fastpath.STATUS_MASK
_TWIN_NEXT, _TWIN_PREV = 4, 8  # a level pair's two directions are stored at e, e + 1


class Roadmap:
    """The global graph: nodes with slots and component labels, directed weighted edges.

    Edges are stored in flat growing arrays (``int32`` endpoints, ``float64`` costs, one
    ``uint8`` state byte each); there is no Python object per node or edge.

    Lazy edge validation (``lazy=True``, LazyPRM after Bohlin and Kavraki 2000): the RRG
    connection edges are stored *pending*, with their cost but unchecked. Edges known to be
    free (the extension edge a node was grown along, the guide's own edges) are stored free.
    :meth:`shortest_path` runs Dijkstra over every edge not known to collide, checks the
    pending edges of the path it returns in one ``edge_free`` call, marks them free or
    blocked (a level pair's two directions share one check), and repeats until the returned
    path has only free edges. Each segment is checked at most once. The result is a shortest
    path of the roadmap the eager version builds (same nodes, since node creation never
    depends on connection edges; same free edges): any cheaper path would use an edge that
    is free, hence still in the graph, and Dijkstra would have returned it.

    Parameters
    ----------
    problem : PlanningProblem
    d_max : float
        Cap on the connection radius (same units as the joints).
    radius : float, optional
        Fixed connection radius; None for the shrinking RRG radius (see module docstring).
    gamma_factor : float
        Factor on the RRG constant γ*.
    k_factor : float or None
        Factor on the k-nearest RRG bound e (1 + 1/D) log n; None for no cap.
    lazy : bool
        Lazy validation of the connection edges (default) or eager checks when they are added.
    """

    def __init__(self, problem: PlanningProblem, d_max: float, radius: float | None = None,
                 gamma_factor: float = 1.0, k_factor: float | None = 1.0, lazy: bool = True):
        self.problem = problem
        D = problem.dim
        self.d_max = d_max
        self.radius = radius
        self.k_factor = k_factor
        self.lazy = bool(lazy)
        zeta = math.pi ** (D / 2) / math.gamma(D / 2 + 1)  # volume of the unit D-ball
        vol = float(np.prod(problem.upper - problem.lower))
        self.gamma = gamma_factor * 2.0 * (1 + 1 / D) ** (1 / D) * (vol / zeta) ** (1 / D)
        self._X = GrowingArray((D,), float)
        self._t = GrowingArray((), np.int64)
        self._label = GrowingArray((), np.int32)
        # cost(x, k) of each node at its slot k, the last term of every edge into it, when the
        # cost sums edges itself (``edge_sums``)
        self._h = (GrowingArray((), float) if hasattr(problem.cost, "edge_sums") else None)
        self._src = GrowingArray((), np.int32, 4096)
        self._dst = GrowingArray((), np.int32, 4096)
        self._w = GrowingArray((), float, 4096)
        self._state = GrowingArray((), np.uint8, 4096)
        self.index = NeighbourIndex(D)
        self.stats = LazyStats()
        self.prune_limit = np.inf  # the best path cost so far (set by run_anytime)
        # shortest paths kept between searches (dgmp.fast.path): out-edge rows of the first
        # _out.m edges (in-edge rows brought up to date when a search finds an edge blocked),
        # distances and tree edges from _sp_start over the first _sp_m edges
        self._out = fastpath.Adjacency()
        self._in = fastpath.Adjacency()
        self._dist = np.zeros(0)
        self._pred = np.zeros(0, dtype=np.int64)
        self._sp_start = -1
        self._sp_m = 0
        # time rule "parent" (module docstring): connection edges whose slots lie more than
        # span_limit apart in arc length along the guide (span_arclength, (T,)) are not added
        self.span_limit = None
        self.span_arclength = None

    @property
    def n(self) -> int:
        """Number of nodes."""
        return self._X.n

    @property
    def m(self) -> int:
        """Number of directed edges stored (blocked ones included)."""
        return self._w.n

    @property
    def nodes(self) -> np.ndarray:
        """Node configurations, shape (n, D) (a view)."""
        return self._X.view()

    @property
    def times(self) -> np.ndarray:
        """Node slots, shape (n,) (a view)."""
        return self._t.view()

    @property
    def labels(self) -> np.ndarray:
        """Node component labels, shape (n,) (a view)."""
        return self._label.view()

    @property
    def status(self) -> np.ndarray:
        """Edge status (m,) uint8: PENDING, FREE or BLOCKED (a copy)."""
        return self._state.view() & _STATUS

    @property
    def nbytes(self) -> int:
        """Bytes allocated by the node and edge arrays and the kept shortest paths (not the
        neighbour index)."""
        return sum(a.nbytes for a in (self._X, self._t, self._label, self._src, self._dst,
                                      self._w, self._state, self._out, self._in, self._dist,
                                      self._pred))

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Directed edges not known to collide, and which of them are pending.

        Returns
        -------
        edges : ndarray, shape (m', 2), int32
            (source, target) pairs (a copy).
        pending : ndarray, shape (m',), bool
        """
        status = self.status
        keep = status != BLOCKED
        return (np.stack([self._src.view()[keep], self._dst.view()[keep]], axis=1),
                status[keep] == PENDING)

    def connection_rule(self, n) -> tuple[np.ndarray, np.ndarray]:
        """Connection radius r_n and neighbour cap k_n for a roadmap of n nodes (RRG, Sec. 3.2.1).

        Parameters
        ----------
        n : int or ndarray of int
            Node counts (a new node uses the count including itself).

        Returns
        -------
        r, k : ndarray (float), ndarray (int), shaped like n
        """
        n = np.maximum(np.asarray(n, dtype=float), 2.0)
        D = self.problem.dim
        if self.radius is not None:
            r = np.full(n.shape, float(self.radius))
        else:
            r = np.minimum(self.gamma * (np.log(n) / n) ** (1 / D), self.d_max)
        if self.k_factor is None:
            k = n.astype(np.int64)
        else:
            k = np.maximum(1, np.ceil(self.k_factor * math.e * (1 + 1 / D) * np.log(n)))
        return r, k.astype(np.int64)

    def add_nodes(self, X: np.ndarray, t: np.ndarray, label) -> np.ndarray:
        """Append nodes (not yet in the neighbour index); return their ids."""
        ids = self._X.append(X)
        self._t.append(t)
        self._label.append(np.broadcast_to(np.asarray(label, dtype=np.int32), (len(X),)))
        if self._h is not None:               # H at each node's own slot: edges' last terms
            self._h.append(checked_cost(self.problem, self.nodes[ids], self.times[ids]))
        return ids

    def add_pairs(self, a: np.ndarray, b: np.ndarray, free: bool = True) -> None:
        """Add the directed edges of node pairs (a[i], b[i]), forward in time, with costs.

        A pair gives a -> b when k(a) < k(b), b -> a when k(b) < k(a), and both when level
        (stored next to each other). ``free``: the segments are known to be collision-free;
        otherwise they are stored pending (lazy validation).
        """
        a = np.asarray(a, dtype=np.int64)
        b = np.asarray(b, dtype=np.int64)
        if len(a) == 0:
            return
        t = self.times
        src, dst, state = fastpath.directed_edges(a, b, t, FREE if free else PENDING,
                                                  _TWIN_NEXT, _TWIN_PREV)
        M = len(src)
        X = self.nodes
        h = None if self._h is None else self._h.view()
        w = edge_cost(self.problem, X, X, t[src], t[dst], src, dst, h, None if h is None else t)
        self._src.append(src)
        self._dst.append(dst)
        self._w.append(w)
        self._state.append(state)
        self.stats.edges_added += M

    def prune(self, a: np.ndarray, b: np.ndarray, min_terms: int = 16) -> np.ndarray:
        """Which node pairs (a[i], b[i]) may still be on a path cheaper than ``prune_limit``.

        A pair whose edge spans more than ``min_terms`` slots is dropped when its bounded cost
        (``problem.cost_bound`` summed over the edge's terms like :func:`edge_cost`) reaches
        the limit: every edge cost is positive, so a path through it cannot cost less than the
        best path found so far. Shorter edges (most of them) are always kept: bounding them
        would cost about as much as it saves. The bound is first summed over at most
        ``min_terms`` evenly spaced terms (a partial sum of positive terms is a bound too),
        then over all terms of the edges that pass. A bound with an ``edge_sum`` method
        (:class:`dgmp.planning.JointTermBound`) gives the whole sum of each edge in closed form
        instead, and an edge is dropped when it reaches the limit by a relative margin of
        ``PRUNE_RTOL`` (the closed form's rounding is far below it). Without a bound or before
        the first solution every pair is kept.

        Returns
        -------
        ndarray, shape (len(a),), bool
        """
        a = np.asarray(a, dtype=np.int64)
        b = np.asarray(b, dtype=np.int64)
        keep = np.ones(len(a), dtype=bool)
        bound = self.problem.cost_bound
        if bound is None or not np.isfinite(self.prune_limit) or len(a) == 0:
            return keep
        X, t = self.nodes, self.times
        ta, tb = t[a], t[b]
        s, d = np.where(ta <= tb, a, b), np.where(ta <= tb, b, a)
        long = np.flatnonzero(np.abs(tb - ta) > min_terms)  # never level
        edge_sum = getattr(bound, "edge_sum", None)
        if edge_sum is not None and long.size:  # the whole sum in closed form, O(1) per edge
            lb = edge_sum(X[s[long]], X[d[long]], t[s[long]], t[d[long]])
            keep[long[lb >= self.prune_limit * (1.0 + PRUNE_RTOL)]] = False
        for max_terms in (min_terms, None) if edge_sum is None else ():  # term by term
            if long.size == 0:
                break
            P, tt, offsets = edge_terms(X[s[long]], X[d[long]], t[s[long]], t[d[long]],
                                         max_terms=max_terms)
            lb = np.add.reduceat(np.asarray(bound(P, tt), dtype=float), offsets)
            out = lb >= self.prune_limit
            keep[long[out]] = False
            long = long[~out]
        self.stats.edges_pruned += int(np.count_nonzero(~keep))
        return keep

    def connect(self, ids: np.ndarray, parents: np.ndarray | None = None,
                known: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> None:
        """Connect new nodes to the roadmap (RRG step) and insert them in the neighbour index.

        Each new node is joined to the at most k_n nearest nodes within r_n among the indexed
        nodes and the earlier nodes of ``ids``: eagerly when ``edge_free`` accepts the edge (one
        call for all), or lazily (stored pending). ``parents`` (M,) or (M, P), -1 padded: the
        nodes already known to be joined to ``ids[i]`` by a free edge (the extension edges);
        those edges are added as free and left out of the RRG candidates. ``known`` = (has (M,)
        bool, dist (M, K'), labels (M, K')): for the nodes with ``has``, the nearest indexed
        nodes as :meth:`NeighbourIndex.query` returns them with no radius and K' at least the
        largest k_n of the batch (the index as it is now); the others are queried.
        """
        M = len(ids)
        if M == 0:
            return
        X = self.nodes
        Xn = X[ids]
        par = (np.full((M, 1), -1, dtype=np.int64) if parents is None
               else np.asarray(parents, dtype=np.int64).reshape(M, -1))
        r, k = self.connection_rule(ids + 1)  # the rule for the node count when each is added
        kmax, rmax = int(k.max()), float(r.max())
        K = min(kmax, self.index.n)  # the columns of a query for kmax
        if known is None:
            d_old, j_old = self.index.query(Xn, kmax, rmax)
        else:  # the same rows: the first K columns (those beyond r.max() are dropped below)
            has, d_kn, j_kn = known
            if d_kn.shape[1] < K:
                raise ValueError(f"known: {d_kn.shape[1]} columns, the batch needs {K}")
            d_old, j_old = np.empty((M, K)), np.empty((M, K), dtype=np.int64)
            d_old[has], j_old[has] = d_kn[has, :K], j_kn[has, :K]
            miss = ~has
            if miss.any():
                d_old[miss], j_old[miss] = self.index.query(Xn[miss], kmax, rmax)
        a, b = fastknn.connection_pairs(  # at most k_n within r_n, earlier new nodes included
            d_old, j_old, np.ascontiguousarray(Xn), ids.astype(np.int64),
            np.ascontiguousarray(par), r.astype(float), k.astype(np.int64))
        if self.span_limit is not None:  # no connection jumps between passes of a loop
            s, t = self.span_arclength, self.times
            near = np.abs(s[t[a]] - s[t[b]]) <= self.span_limit
            a, b = a[near], b[near]
        keep = self.prune(a, b)  # edges that cannot improve the best path are not added
        a, b = a[keep], b[keep]
        if self.lazy:
            self.add_pairs(a, b, free=False)  # checked only if a shortest path uses them
        else:
            free = checked_edge_free(self.problem, X[a], X[b], ends_free=True)  # one batch
            self.stats.segments_checked += len(a)
            self.stats.segments_blocked += int(np.count_nonzero(~free))
            self.add_pairs(a[free], b[free])
        if parents is not None:
            row, col = np.nonzero(par >= 0)   # node by node, its parents in order
            pa, pb = ids[row], par[row, col]
            keep = self.prune(pa, pb)
            self.add_pairs(pa[keep], pb[keep])
        self.index.add(Xn, ids)

    def _graph(self) -> tuple[csr_matrix, np.ndarray]:
        """CSR matrix of the edges (blocked ones at cost ``inf``) and the edge id of each entry:
        the kept out-edge rows (:class:`dgmp.fast.path.Adjacency`), brought up to date."""
        n, m = self.n, self.m
        w, state = self._w.view(), self._state.view()
        self._out.extend(self._src.view(), self._dst.view(), w, state, n)
        order = self._out.eid[:m]
        G = csr_matrix((w[order], self._out.end[:m], self._out.ptr), shape=(n, n))
        G.data[(state[order] & _STATUS) == BLOCKED] = np.inf  # deleted
        return G, order

    def _path_entries(self, G: csr_matrix, path: np.ndarray) -> np.ndarray:
        """CSR entry index of each edge path[i] -> path[i+1], shape (p - 1,)."""
        u, v = path[:-1], path[1:]
        lo, n = G.indptr[u].astype(np.int64), np.diff(G.indptr)[u].astype(np.int64)
        edge = np.repeat(np.arange(len(u)), n)                  # the row entries of every edge
        entry = lo[edge] + np.arange(edge.size) - np.repeat(np.cumsum(n) - n, n)
        hit = np.flatnonzero(G.indices[entry] == v[edge])
        first = np.unique(edge[hit], return_index=True)[1]      # the first match in each row
        return entry[hit[first]]

    def _validate(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Collision-check pending edges e (one call), record the result; return free (k,)
        and the edges now blocked, the other directions of level pairs included."""
        X = self.nodes
        src, dst = self._src.view(), self._dst.view()
        free = checked_edge_free(self.problem, X[src[e]], X[dst[e]], ends_free=True)
        state = self._state.data
        new = np.where(free, FREE, BLOCKED).astype(np.uint8)
        state[e] = (state[e] & ~np.uint8(_STATUS)) | new
        blocked = [e[~free]]
        for flag, step in ((_TWIN_NEXT, 1), (_TWIN_PREV, -1)):  # the other direction too
            has = (state[e] & flag) != 0
            twin = e[has] + step
            state[twin] = (state[twin] & ~np.uint8(_STATUS)) | new[has]
            blocked.append(twin[~free[has]])
        self.stats.segments_checked += len(e)
        self.stats.segments_blocked += int(np.count_nonzero(~free))
        return free, np.concatenate(blocked)

    def _sync_paths(self, start: int) -> None:
        """Bring the kept distances from ``start`` up to the current nodes and edges."""
        n, m = self.n, self.m
        k = len(self._dist)
        if k < n:                             # new nodes: unreached
            self._dist, self._pred = _fit(self._dist, n), _fit(self._pred, n)
            self._dist[k:] = np.inf
            self._pred[k:] = -1
        src, dst = self._src.view(), self._dst.view()
        w, state = self._w.view(), self._state.view()
        self._out.extend(src, dst, w, state, n)  # the in-edge rows only when a repair needs them
        if start != self._sp_start:          # another start: from scratch
            self._dist[:] = np.inf
            self._pred[:] = -1
            self._dist[start] = 0.0
            self._sp_start, self._sp_m = start, 0
        fastpath.insert(self._sp_m, m, src, dst, w, state, self._out, self._dist[:n],
                        self._pred[:n])
        self._sp_m = m

    def shortest_path(self, start: int, goal: int, limit: float = np.inf):
        """Shortest path from ``start`` to ``goal`` over the directed graph, with lazy validation.

        The distances of the last call are repaired for the edges added since and for those
        found blocked (:mod:`dgmp.fast.path`), the result of a Dijkstra over the roadmap
        (:meth:`shortest_path_dijkstra`, the reference).

        Parameters
        ----------
        start, goal : int
            Node ids.
        limit : float
            Paths costing more than this are not returned (the best cost so far).

        Returns
        -------
        cost : float
            ``inf`` when the goal is unreachable within ``limit``.
        path : ndarray, shape (p,), int
            Node ids from start to goal, every edge collision-free (empty when unreachable).
        """
        self._sync_paths(start)
        src, dst = self._src.view(), self._dst.view()
        while True:
            self.stats.dijkstra_runs += 1
            cost = float(self._dist[goal])
            if not (np.isfinite(cost) and cost <= limit):
                return np.inf, np.zeros(0, dtype=np.int64)
            e = fastpath.tree_edges(self._pred, src, start, goal)
            path = np.concatenate([[start], dst[e]]).astype(np.int64)
            status = self._state.data[e] & _STATUS
            pending = status == PENDING
            if not pending.any():
                return cost, path
            free, blocked = self._validate(e[pending])
            if free.all():
                return cost, path
            self._in.extend(dst, src, self._w.view(), self._state.view(), self.n)
            new = blocked
            while new.size:  # tree edges blocked: the other pending edges into the cut nodes
                # and out of their parents, likely blocked too (the same obstacle), are checked
                # for the same repair, and so on from the tree edges among them
                cut = new[self._pred[dst[new]] == new]
                near = np.concatenate([self._in.row_edges(dst[cut]),
                                       self._out.row_edges(src[cut])])
                near = np.unique(near[(self._state.data[near] & _STATUS) == PENDING])
                new = self._validate(near)[1] if near.size else near
                blocked = np.concatenate([blocked, new])
            fastpath.block(blocked, src, dst, self._out, self._in, self._dist[:self.n],
                           self._pred[:self.n])

    def shortest_path_dijkstra(self, start: int, goal: int, limit: float = np.inf):
        """:meth:`shortest_path` (same arguments and result) by a Dijkstra over the whole
        roadmap at every search (scipy's; the reference of the tests)."""
        G, order = self._graph()
        while True:
            dist, pred = dijkstra(G, directed=True, indices=start, return_predecessors=True,
                                  limit=limit)
            self.stats.dijkstra_runs += 1
            if not np.isfinite(dist[goal]):
                return np.inf, np.zeros(0, dtype=np.int64)
            path = [goal]
            while path[-1] != start:
                path.append(pred[path[-1]])
            path = np.array(path[::-1], dtype=np.int64)
            entries = self._path_entries(G, path)
            e = order[entries]
            status = self._state.data[e] & _STATUS
            pending = status == PENDING
            if pending.any():
                status[pending] = np.where(self._validate(e[pending])[0], FREE, BLOCKED)
            blocked = status == BLOCKED  # just found, or the twin of an edge found earlier
            if not blocked.any():
                return float(dist[goal]), path
            G.data[entries[blocked]] = np.inf  # delete, and search again

    def snapshot(self, samples: int, sample_points: np.ndarray) -> RoadmapSnapshot:
        """Copy of the roadmap for plotting."""
        edges, pending = self.edges()
        return RoadmapSnapshot(samples, self.nodes.copy(), edges, self.labels.copy(),
                               np.array(sample_points, copy=True), pending)



# --------------------------------------------------------------------------------------------
# The anytime driver
# --------------------------------------------------------------------------------------------

def run_anytime(problem: PlanningProblem, roadmap: Roadmap, grow: Callable[[int], np.ndarray],
                start: int, goal: int, options, batch_size: Callable[[int], int],
                method: str, clock_start: float, return_if_solved_at_zero: bool = False) -> Plan:
    """Grow a roadmap by batches of samples and run Dijkstra on a schedule (anytime planning).

    Parameters
    ----------
    problem : PlanningProblem
    roadmap : Roadmap
        Already initialised (start and goal nodes present).
    grow : callable
        ``grow(B) -> (B, D)`` draws B samples, adds their nodes and edges, returns the samples.
    start, goal : int
        Node ids of the start and goal.
    options : MCRRMOptions or baselines.PRMOptions
        Budget, schedule and snapshot fields.
    batch_size : callable
        ``batch_size(samples) -> B``, the batch rule.
    method : str
        Name stored in the plan.
    clock_start : float
        ``time.perf_counter()`` when planning started.
    return_if_solved_at_zero : bool
        Return as soon as the first Dijkstra (before any sample) finds a path (MC-RRM's free
        guiding path) costing at most ``options.converge_below`` (when set; the paper's free
        guide always does, a guide repaired around an obstacle need not).

    Returns
    -------
    Plan
    """
    o = options
    samples = 0
    drawn = GrowingArray((problem.dim,), float)
    snaps = sorted(set(int(s) for s in o.snapshots))
    snapshots = []
    best, best_path = np.inf, np.zeros(0, dtype=np.int64)
    history: list[tuple[int, float, float]] = []
    checkpoints = dijkstra_schedule(o.dijkstra_every, o.max_samples).tolist()
    last_dijkstra = -1
    while True:
        # Batch boundaries depend only on the sample count and the checkpoints, so a run with
        # a larger budget repeats a smaller run's roadmap and history.
        elapsed = perf_counter() - clock_start
        out_of_time = o.max_seconds is not None and elapsed >= o.max_seconds
        done = samples >= o.max_samples or out_of_time
        if snaps and snaps[0] <= samples:
            while snaps and snaps[0] <= samples:
                snaps.pop(0)
            snapshots.append(roadmap.snapshot(samples, drawn.view()))
        converged = False
        due = bool(checkpoints) and checkpoints[0] <= samples
        while checkpoints and checkpoints[0] <= samples:
            checkpoints.pop(0)
        if due or (done and last_dijkstra != samples):
            cost, path = roadmap.shortest_path(start, goal, limit=best)
            last_dijkstra = samples
            if cost < best:
                best, best_path = cost, path
                roadmap.prune_limit = best  # edges that cannot beat it are no longer added
            if getattr(o, "progress", None) is not None:
                o.progress(samples, best, perf_counter() - clock_start)
            if np.isfinite(best):
                history.append((samples, best, perf_counter() - clock_start))
                if o.converge_window is not None:
                    converged = ((o.converge_below is None or best <= o.converge_below)
                                 and has_converged(history, o.converge_window, o.converge_rtol))
            if (samples == 0 and return_if_solved_at_zero and np.isfinite(best)
                    and (o.converge_below is None or best <= o.converge_below)):
                done = True  # a free guide that is plausible (a repaired one may not be)
        if done or converged:
            break
        B = min(batch_size(samples), checkpoints[0] - samples)
        drawn.append(grow(B))
        samples += B
    if np.isfinite(best):
        q, t = expand_path(roadmap.nodes[best_path], roadmap.times[best_path])
        status = "solved"
    else:
        q, t = np.zeros((0, problem.dim)), np.zeros(0, dtype=np.int64)
        status = "no_solution"
    edges, pending = roadmap.edges()
    return Plan(q=q, t=t, cost=float(best), status=status, history=history, samples=samples,
                seconds=perf_counter() - clock_start, method=method,
                nodes=roadmap.nodes.copy(), edges=edges,
                component=roadmap.labels.astype(np.int64), sample_points=drawn.view().copy(),
                path_nodes=best_path, node_times=roadmap.times.copy(), snapshots=snapshots,
                pending=pending, stats=roadmap.stats)


# --------------------------------------------------------------------------------------------
# MC-RRM
# --------------------------------------------------------------------------------------------

def plan_mcrrm(problem: PlanningProblem, options: MCRRMOptions = MCRRMOptions(),
               rng: np.random.Generator | int | None = None) -> Plan:
    """Plan with MC-RRM from ``guide[0]`` to ``guide[-1]`` (Sec. 3.2.1).

    Parameters
    ----------
    problem : PlanningProblem
    options : MCRRMOptions
    rng : numpy.random.Generator or int or None
        Random source (an int is a seed).

    Returns
    -------
    Plan
        ``status`` "no_solution" (not an exception) when no path is found within the budget.

    Raises
    ------
    ValueError
        When the start or the goal is in collision.
    """
    o = options
    clock, rng, d_max = start_planning(problem, rng, o.d_max)
    rm = Roadmap(problem, d_max, o.radius, o.gamma_factor, o.k_factor, o.lazy)

    # Initialisation: free guide points as nodes, components C_i (Sec. 3.2.1)
    labels = guide_components(problem)
    slots = np.flatnonzero(labels >= 0)
    ids = rm.add_nodes(problem.guide[slots], slots, labels[slots])
    same = labels[slots[:-1]] == labels[slots[1:]]  # consecutive free points, joined edge
    rm.add_pairs(ids[:-1][same], ids[1:][same])
    rm.index.add(problem.guide[slots], ids)
    n_comp = int(labels.max()) + 1
    comps = []
    for c in range(n_comp):
        index = NeighbourIndex(problem.dim)
        mine = labels[slots] == c
        index.add(problem.guide[slots][mine], ids[mine])
        comps.append(index)
    start, goal = int(ids[0]), int(ids[-1])

    stream = SampleStream(lambda n: sample_guide_mixture(problem, n, rng, o.cov_scale))
    arclength = guide_arclength(problem)
    window = 2.0 * d_max if o.time_window is None else float(o.time_window)
    if o.time_rule == "parent":
        rm.span_limit, rm.span_arclength = window, arclength

    # with shared nodes, one k-nearest query of the global graph per sample serves both the
    # components' nearest nodes (component_nearest) and the RRG candidates of a new node at the
    # sample itself (Roadmap.connect, ``known``)
    fused = o.share_nodes and o.k_factor is not None
    member = GrowingArray((n_comp,), bool)  # node i in the node set of C_c (read when fused)
    if fused:
        member.append(labels[slots][:, None] == np.arange(n_comp))

    def grow(B: int) -> np.ndarray:
        S = stream.take(B)  # samples of the Gaussian mixture of the guide points (Sec. 3.2.1)
        if fused:  # k_n for the most nodes this batch can reach: Roadmap.connect's columns
            kq = int(rm.connection_rule(rm.n + B * n_comp)[1])
            near, dS, jS = component_nearest(rm.index, member.view(), comps, S, kq)
        else:
            near = np.stack([c.nearest(S)[1] for c in comps], axis=1)  # (B, n_comp) per C_i
        parent = near.reshape(-1)
        comp = np.tile(np.arange(n_comp), B)
        sample = np.repeat(np.arange(B), n_comp)
        Xp = rm.nodes[parent]
        v = S[sample] - Xp
        dist = np.linalg.norm(v, axis=1)
        step = np.minimum(1.0, d_max / np.maximum(dist, 1e-300))  # extend by at most d_max
        Xnew = Xp + step[:, None] * v
        move = dist > 1e-12 * d_max
        Xp, Xnew, parent, comp = Xp[move], Xnew[move], parent[move], comp[move]
        sample, reach = sample[move], step[move] >= 1.0
        if o.share_nodes:  # one node per reached sample, one per (sample, parent) otherwise
            Xnew[reach] = S[sample[reach]]
            key = sample * (rm.n + 1) + np.where(reach, 0, parent + 1)
            _, first, inv = np.unique(key, return_index=True, return_inverse=True)
        else:
            first = inv = np.arange(len(Xnew))
        # extension edges decide whether a node exists: always checked at once, the new end
        # first (a colliding end spares the check of the segment)
        ok = ~checked_in_collision(problem, Xnew[first])[inv]
        rm.stats.segments_checked += int(np.count_nonzero(ok))
        ok[ok] = checked_edge_free(problem, Xp[ok], Xnew[ok], ends_free=True)
        Xnew, parent, comp, sample, reach = Xnew[ok], parent[ok], comp[ok], sample[ok], reach[ok]
        if o.time_rule == "parent":  # k(x) near the parent's slot (module docstring, loops)
            tnew = time_index_window(problem, Xnew, rm.times[parent], window, arclength)
        if o.share_nodes:
            key = key[ok]
            if o.time_rule == "parent":  # a node per slot too: copies may differ in time
                key = key * (problem.T + 1) + tnew
            own, node_of = _groups(key)
        else:
            own = node_of = np.arange(len(Xnew))
        if o.time_rule != "parent":
            tnew = np.zeros(len(Xnew), dtype=np.int64)
            tnew[own] = time_index(problem, Xnew[own])  # k(x): nearest guide point (Sec. 3.2.2)
        new = rm.add_nodes(Xnew[own], tnew[own], comp[own])
        parents = _parent_rows(node_of, parent, len(own)) if o.share_nodes else parent
        known = None
        if fused:
            rows = np.zeros((len(own), n_comp), dtype=bool)
            rows[node_of, comp] = True
            member.append(rows)
            at = sample[own]
            known = (reach[own], dS[at], jS[at])
        rm.connect(new, parents, known)  # joins C_i and the global graph, RRG edges to any C_j
        node = new[node_of]
        for c in range(n_comp):
            mine = comp == c
            if np.any(mine):
                comps[c].add(Xnew[mine], node[mine])
        return S

    def batch_size(samples: int) -> int:
        return int(min(max(samples // 32, 1), o.batch_max))

    return run_anytime(problem, rm, grow, start, goal, o, batch_size, "mcrrm", clock,
                       return_if_solved_at_zero=True)


def _groups(key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Entries with equal keys (E,) as one node each: ``own`` (M,), the first entry of each
    node, nodes in the order of their first entries, and ``node_of`` (E,), each entry's node."""
    _, first, inv = np.unique(key, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return first[order], rank[inv]


def _parent_rows(node_of: np.ndarray, parent: np.ndarray, M: int) -> np.ndarray:
    """The distinct parents of each of M nodes, (M, P) in increasing order, padded with -1."""
    span = int(parent.max(initial=0)) + 1
    key = np.unique(node_of.astype(np.int64) * span + parent)   # by node, then parent
    node, par = key // span, key % span
    cnt = np.bincount(node, minlength=M)
    pos = np.arange(len(key)) - (np.cumsum(cnt) - cnt)[node]
    rows = np.full((M, int(cnt.max(initial=1))), -1, dtype=np.int64)
    rows[node, pos] = par
    return rows
