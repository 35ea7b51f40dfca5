"""Shortest paths kept up to date as the roadmap grows and edges are found blocked.

The anytime planners ask for the shortest path from the start at every scheduled Dijkstra run,
and lazy validation asks again after each edge of a candidate path is found in collision
(a few searches per run). Between two searches the graph changes little, so instead of
a Dijkstra over the whole roadmap each time the distances of the last search are repaired:

* **new edges** (:func:`insert`): an edge u -> v with dist[u] + w < dist[v] lowers v, and the
  decrease is spread by Dijkstra steps from the lowered nodes (decreases only);
* **blocked edges** (:func:`block`): when a blocked edge is the tree edge of its target, every
  node whose shortest-path-tree path uses it loses its distance; each takes the best offer of
  its in-edges from unaffected nodes and Dijkstra steps spread from them.

Both end as a Dijkstra would: every distance is the least sum, in the same float additions
``dist[u] + w``, over the paths of usable edges; ties keep the earlier tree edge. Edges are
stored by the roadmap (sources, targets, costs, state bytes); here the adjacency, the
distances and the tree edge of each node. Costs must be non-negative.

The adjacency is two :class:`Adjacency` tables, out-edges by source and in-edges by target,
in compressed rows: the edges of a node lie side by side with their other end and cost
(``inf`` once blocked), so a Dijkstra step reads memory in order rather than chasing one
edge's cache lines per neighbour. New edges are merged in at each :meth:`Adjacency.extend`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

STATUS_MASK = 3
"""The bits of an edge's state byte that hold its status (:mod:`dgmp.fast.mcrrm`'s codes)."""
BLOCKED = 2
"""The status (``state & STATUS_MASK``) of an edge that is not usable."""


@njit(cache=True, nogil=True)
def _extend(ptr, n_old, end0, cost0, eid0, end, cost, eid, same, key, other, w, state, m0, m, n):  # pragma: no cover (compiled)
    """Merge the rows (``ptr``, ``end0``, ``cost0``, ``eid0``) and edges m0 .. m - 1 into
    ``end``, ``cost``, ``eid`` (room for m entries; ``same``: they are the first three); return the
    new row pointers (n + 1,). A row lists its edges by decreasing id."""
    cnt = np.zeros(n, dtype=np.int64)
    for e in range(m0, m):
        cnt[key[e]] += 1
    nptr = np.empty(n + 1, dtype=np.int64)
    nptr[0] = 0
    for u in range(n):
        old = ptr[u + 1] - ptr[u] if u < n_old else 0
        nptr[u + 1] = nptr[u] + cnt[u] + old
    for u in range(min(n, n_old) - 1, -1, -1):  # old rows move right, the last first
        shift = nptr[u] + cnt[u] - ptr[u]
        if shift == 0 and same:
            continue
        for j in range(ptr[u + 1] - 1, ptr[u] - 1, -1):
            end[j + shift], cost[j + shift], eid[j + shift] = end0[j], cost0[j], eid0[j]
    fill = nptr[:n] + cnt
    for e in range(m0, m):                    # new edges at the front of their rows
        u = key[e]
        fill[u] -= 1
        j = fill[u]
        end[j] = other[e]
        cost[j] = np.inf if (state[e] & STATUS_MASK) == BLOCKED else w[e]
        eid[j] = e
    return nptr


@njit(cache=True, nogil=True)
def _mark(edges, ptr, cost, eid, key, m):  # pragma: no cover (compiled)
    """Give the entries of ``edges`` (those below m, in the rows) the cost ``inf``."""
    for i in range(edges.shape[0]):
        e = edges[i]
        if e >= m:
            continue
        u = key[e]
        for j in range(ptr[u], ptr[u + 1]):
            if eid[j] == e:
                cost[j] = np.inf
                break


class Adjacency:
    """The edges of a roadmap by one of their ends, in compressed rows.

    Row ``u`` is ``ptr[u]:ptr[u + 1]`` of ``end`` (the other end, int32), ``cost`` (the edge's
    cost, ``inf`` when blocked) and ``eid`` (the edge id, int32), by decreasing edge id. Built
    from the roadmap's edge arrays ``key`` (the end that picks the row: sources for the
    out-edges, targets for the in-edges) and ``other`` by :meth:`extend` as edges are added.
    """

    def __init__(self):
        self.ptr = np.zeros(1, dtype=np.int64)
        self.end = np.zeros(0, dtype=np.int32)
        self.cost = np.zeros(0)
        self.eid = np.zeros(0, dtype=np.int32)
        self.m = 0

    @property
    def n(self) -> int:
        """Number of rows (nodes)."""
        return len(self.ptr) - 1

    @property
    def nbytes(self) -> int:
        """Bytes allocated."""
        return self.ptr.nbytes + self.end.nbytes + self.cost.nbytes + self.eid.nbytes

    def extend(self, key: np.ndarray, other: np.ndarray, w: np.ndarray, state: np.ndarray,
               n: int) -> None:
        """Add the edges from ``self.m`` to ``len(w)`` (blocked ones at cost ``inf``) and
        rows up to n nodes.

        Parameters
        ----------
        key, other : ndarray of int32, shape (m,)
            The row end and the other end of every edge.
        w : ndarray, shape (m,)
            Edge costs.
        state : ndarray of uint8, shape (m,)
            Edge states (``state & STATUS_MASK == BLOCKED``: not usable).
        n : int
            Number of nodes, at least :attr:`n`.
        """
        m = len(w)
        if m >= 2**31:
            raise ValueError(f"Adjacency: {m} edges do not fit int32 edge ids")
        if n < self.n:
            raise ValueError(f"Adjacency: {n} nodes, fewer than the {self.n} rows")
        if m == self.m and n == self.n:
            return
        old = self.end, self.cost, self.eid
        same = len(self.cost) >= m            # in place, or into new arrays grown by half
        if not same:
            size = max(m, int(1.5 * len(self.cost)) + 1)
            self.end, self.cost, self.eid = (np.empty(size, dtype=a.dtype) for a in old)
        self.ptr = _extend(self.ptr, self.n, *old, self.end, self.cost, self.eid, same, key,
                           other, w, state, self.m, m, n)
        self.m = m

    def row_edges(self, nodes: np.ndarray) -> np.ndarray:
        """The ids of the edges in the rows of ``nodes`` (k,), concatenated (int64)."""
        nodes = np.unique(np.asarray(nodes, dtype=np.int64))
        lo, hi = self.ptr[nodes], self.ptr[nodes + 1]
        size = hi - lo
        at = np.repeat(lo - np.cumsum(size) + size, size) + np.arange(int(size.sum()))
        return self.eid[at].astype(np.int64)

    def mark_blocked(self, edges: np.ndarray, key: np.ndarray) -> None:
        """Set the cost of ``edges`` (ids, shape (k,)) to ``inf`` in their rows (edges not yet
        added are skipped: :meth:`extend` reads their state)."""
        _mark(np.asarray(edges, dtype=np.int64), self.ptr, self.cost, self.eid, key, self.m)


@njit(cache=True, nogil=True, inline="always")
def _heap_push(hk, hv, size, key, v):  # pragma: no cover (compiled)
    i = size
    while i > 0:
        p = (i - 1) // 2
        if hk[p] <= key:
            break
        hk[i], hv[i] = hk[p], hv[p]
        i = p
    hk[i], hv[i] = key, v
    return size + 1


@njit(cache=True, nogil=True, inline="always")
def _heap_pop(hk, hv, size):  # pragma: no cover (compiled)
    """Remove the root of a heap of ``size`` entries; return (key, value, new size)."""
    key, v = hk[0], hv[0]
    size -= 1
    lk, lv = hk[size], hv[size]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and hk[c + 1] < hk[c]:
            c += 1
        if hk[c] >= lk:
            break
        hk[i], hv[i] = hk[c], hv[c]
        i = c
    hk[i], hv[i] = lk, lv
    return key, v, size


@njit(cache=True, nogil=True, inline="always")
def _spread(hk, hv, size, ptr, end, cost, eid, dist, pred):  # pragma: no cover (compiled)
    """Dijkstra steps from the heap's nodes until it is empty (out-edge rows)."""
    while size > 0:
        d, u, size = _heap_pop(hk, hv, size)
        if d > dist[u]:
            continue                          # a stale entry
        for j in range(ptr[u], ptr[u + 1]):
            v = end[j]
            nd = d + cost[j]                  # inf when blocked: never lower
            if nd < dist[v]:
                dist[v] = nd
                pred[v] = eid[j]
                size = _heap_push(hk, hv, size, nd, v)


@njit(cache=True, nogil=True)
def _insert(e0, e1, src, dst, w, state, ptr, end, cost, eid, dist, pred):  # pragma: no cover (compiled)
    hk = np.empty(dist.shape[0] + e1 - e0 + end.shape[0])
    hv = np.empty(hk.shape[0], dtype=np.int64)
    size = 0
    for e in range(e0, e1):
        if (state[e] & STATUS_MASK) == BLOCKED:
            continue
        u, v = src[e], dst[e]
        nd = dist[u] + w[e]
        if nd < dist[v]:
            dist[v] = nd
            pred[v] = e
            size = _heap_push(hk, hv, size, nd, v)
    _spread(hk, hv, size, ptr, end, cost, eid, dist, pred)


def insert(e0: int, e1: int, src, dst, w, state, out: Adjacency, dist, pred) -> None:
    """Repair the distances after edges e0 .. e1 - 1 were added (already in ``out``).

    Parameters
    ----------
    e0, e1 : int
    src, dst : ndarray of int32, shape (m,)
    w : ndarray, shape (m,)
        Edge costs, >= 0.
    state : ndarray of uint8, shape (m,)
        ``state & STATUS_MASK == BLOCKED``: the edge is not usable.
    out : Adjacency
        The out-edges (rows by source), holding every edge below e1.
    dist : ndarray, shape (n,)
        Distances from the start (``inf``: unreached), updated.
    pred : ndarray of int64, shape (n,)
        The tree edge into each node (-1 for the start and unreached nodes), updated.
    """
    if out.m < e1:
        raise ValueError(f"insert: the out-edge rows hold {out.m} edges, not {e1}")
    _insert(e0, e1, src, dst, w, state, out.ptr, out.end, out.cost, out.eid, dist, pred)


@njit(cache=True, nogil=True)
def _block(edges, dst, optr, oend, ocost, oeid, iptr, iend, icost, ieid, dist, pred):  # pragma: no cover (compiled)
    n = dist.shape[0]
    lost = np.zeros(n, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    nq = 0
    for i in range(edges.shape[0]):           # the subtrees hanging from blocked tree edges
        e = edges[i]
        v = dst[e]
        if pred[v] != e or lost[v]:
            continue
        lost[v] = True
        queue[nq] = v
        nq += 1
        head = nq - 1
        while head < nq:
            u = queue[head]
            head += 1
            for j in range(optr[u], optr[u + 1]):
                x = oend[j]
                if pred[x] == oeid[j] and not lost[x]:
                    lost[x] = True
                    queue[nq] = x
                    nq += 1
    for i in range(nq):
        x = queue[i]
        dist[x] = np.inf
        pred[x] = -1
    hk = np.empty(nq + oend.shape[0])
    hv = np.empty(hk.shape[0], dtype=np.int64)
    size = 0
    for i in range(nq):                       # the best offer from unaffected nodes
        x = queue[i]
        for j in range(iptr[x], iptr[x + 1]):
            u = iend[j]
            if not lost[u]:
                nd = dist[u] + icost[j]       # inf when blocked
                if nd < dist[x]:
                    dist[x] = nd
                    pred[x] = ieid[j]
        if dist[x] < np.inf:
            size = _heap_push(hk, hv, size, dist[x], x)
    _spread(hk, hv, size, optr, oend, ocost, oeid, dist, pred)
    return nq


def block(edges, src, dst, out: Adjacency, into: Adjacency, dist, pred) -> int:
    """Repair the distances after ``edges`` (k,) were marked blocked in the roadmap's states.

    Their entries in ``out`` and ``into`` (the in-edges, rows by target) are set to cost
    ``inf`` first. Other arguments as for :func:`insert`. Returns the number of nodes whose
    distance was recomputed.
    """
    edges = np.asarray(edges, dtype=np.int64)
    out.mark_blocked(edges, src)
    into.mark_blocked(edges, dst)
    if out.m != into.m or out.n != into.n or out.n != len(dist):
        raise ValueError("block: the out- and in-edge rows and the distances disagree")
    return int(_block(edges, dst, out.ptr, out.end, out.cost, out.eid, into.ptr, into.end,
                      into.cost, into.eid, dist, pred))


@njit(cache=True, nogil=True)
def directed_edges(a, b, t, status, twin_next, twin_prev):  # pragma: no cover (compiled)
    """The directed edges of node pairs, forward in time (:meth:`dgmp.fast.mcrrm.Roadmap.add_pairs`).

    Pair (a[i], b[i]) gives a -> b when t[a] < t[b], b -> a when t[b] < t[a], and both, side by
    side, when level (the first, from the earlier-listed end, flagged ``twin_next``, the second
    ``twin_prev``).

    Parameters
    ----------
    a, b : ndarray of int64, shape (P,)
    t : ndarray of int64, shape (n,)
        The nodes' slots.
    status : int
        The state of every edge (pending or free).
    twin_next, twin_prev : int
        State flags of a level pair's first and second direction.

    Returns
    -------
    src, dst : ndarray of int32, shape (M,); state : ndarray of uint8, shape (M,)
    """
    P = a.shape[0]
    M = 0
    for i in range(P):
        M += 2 if t[a[i]] == t[b[i]] else 1
    src = np.empty(M, dtype=np.int32)
    dst = np.empty(M, dtype=np.int32)
    state = np.empty(M, dtype=np.uint8)
    e = 0
    for i in range(P):
        u, v = a[i], b[i]
        if t[u] > t[v]:
            u, v = v, u
        src[e], dst[e] = u, v
        if t[u] == t[v]:
            state[e] = status | twin_next
            src[e + 1], dst[e + 1], state[e + 1] = v, u, status | twin_prev
            e += 2
        else:
            state[e] = status
            e += 1
    return src, dst, state


@njit(cache=True, nogil=True)
def tree_edges(pred, src, start, goal):  # pragma: no cover (compiled)
    """The tree edges from ``start`` to ``goal`` (p,), in path order (goal reached)."""
    k = 0
    v = goal
    while v != start:
        v = src[pred[v]]
        k += 1
    out = np.empty(k, dtype=np.int64)
    v = goal
    while v != start:
        k -= 1
        out[k] = pred[v]
        v = src[out[k]]
    return out
