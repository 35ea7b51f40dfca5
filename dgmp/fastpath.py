"""Shortest paths kept up to date as the roadmap grows and edges are found blocked.

The anytime planners ask for the shortest path from the start at every scheduled Dijkstra run,
and lazy validation asks again after each edge of a candidate path is found in collision
(about five searches per run). Between two searches the graph changes little, so instead of
a Dijkstra over the whole roadmap each time (scipy's, ~13 ms at 30,000 nodes and a million
edges) the distances of the last search are repaired:

* **new edges** (:func:`insert`): an edge u -> v with dist[u] + w < dist[v] lowers v, and the
  decrease is spread by Dijkstra steps from the lowered nodes (decreases only);
* **blocked edges** (:func:`block`): when a blocked edge is the tree edge of its target, every
  node whose shortest-path-tree path uses it loses its distance; each takes the best offer of
  its in-edges from unaffected nodes and Dijkstra steps spread from them.

Both end as a Dijkstra would: every distance is the least sum, in the same float additions
``dist[u] + w``, over the paths of usable edges; ties keep the earlier tree edge. Edges are
stored by the roadmap (sources, targets, costs, state bytes); here only the adjacency lists
(``head``/``nxt``, one out-list and one in-list per node), the distances and the tree edge of
each node. Costs must be non-negative.
"""

from __future__ import annotations

import numpy as np
from numba import njit

STATUS_MASK = 3
"""The bits of an edge's state byte that hold its status (:mod:`dgmp.mcrrm`'s codes)."""
BLOCKED = 2
"""The status (``state & STATUS_MASK``) of an edge that is not usable."""


@njit(cache=True, nogil=True)
def link(head, nxt, key, e0, e1):  # pragma: no cover (compiled)
    """Put edges e0 .. e1 - 1 at the front of the list of their node ``key[e]``."""
    for e in range(e0, e1):
        u = key[e]
        nxt[e] = head[u]
        head[u] = e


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
def _spread(hk, hv, size, out_head, out_nxt, dst, w, state, dist, pred):  # pragma: no cover (compiled)
    """Dijkstra steps from the heap's nodes until it is empty."""
    while size > 0:
        d, u, size = _heap_pop(hk, hv, size)
        if d > dist[u]:
            continue                          # a stale entry
        e = out_head[u]
        while e >= 0:
            if (state[e] & STATUS_MASK) != BLOCKED:
                v = dst[e]
                nd = d + w[e]
                if nd < dist[v]:
                    dist[v] = nd
                    pred[v] = e
                    size = _heap_push(hk, hv, size, nd, v)
            e = out_nxt[e]


@njit(cache=True, nogil=True)
def insert(e0, e1, src, dst, w, state, out_head, out_nxt, dist, pred):  # pragma: no cover (compiled)
    """Repair the distances after edges e0 .. e1 - 1 were added (already linked).

    Parameters
    ----------
    e0, e1 : int
    src, dst : ndarray of int32, shape (m,)
    w : ndarray, shape (m,)
        Edge costs, >= 0.
    state : ndarray of uint8, shape (m,)
        ``state & STATUS_MASK == BLOCKED``: the edge is not usable.
    out_head : ndarray of int64, shape (n,); out_nxt : ndarray of int64, shape (m,)
        The out-lists (:func:`link` by source).
    dist : ndarray, shape (n,)
        Distances from the start (``inf``: unreached), updated.
    pred : ndarray of int64, shape (n,)
        The tree edge into each node (-1 for the start and unreached nodes), updated.
    """
    hk = np.empty(dist.shape[0] + e1 - e0 + w.shape[0])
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
    _spread(hk, hv, size, out_head, out_nxt, dst, w, state, dist, pred)


@njit(cache=True, nogil=True)
def block(edges, src, dst, w, state, out_head, out_nxt, in_head, in_nxt, dist, pred):  # pragma: no cover (compiled)
    """Repair the distances after ``edges`` (k,) were marked blocked in ``state``.

    Arguments as for :func:`insert`, with the in-lists ``in_head``, ``in_nxt`` (:func:`link`
    by target). Returns the number of nodes whose distance was recomputed.
    """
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
            f = out_head[u]
            while f >= 0:
                x = dst[f]
                if pred[x] == f and not lost[x]:
                    lost[x] = True
                    queue[nq] = x
                    nq += 1
                f = out_nxt[f]
    for i in range(nq):
        x = queue[i]
        dist[x] = np.inf
        pred[x] = -1
    hk = np.empty(nq + w.shape[0])
    hv = np.empty(hk.shape[0], dtype=np.int64)
    size = 0
    for i in range(nq):                       # the best offer from unaffected nodes
        x = queue[i]
        f = in_head[x]
        while f >= 0:
            u = src[f]
            if not lost[u] and (state[f] & STATUS_MASK) != BLOCKED:
                nd = dist[u] + w[f]
                if nd < dist[x]:
                    dist[x] = nd
                    pred[x] = f
            f = in_nxt[f]
        if dist[x] < np.inf:
            size = _heap_push(hk, hv, size, dist[x], x)
    _spread(hk, hv, size, out_head, out_nxt, dst, w, state, dist, pred)
    return nq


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
