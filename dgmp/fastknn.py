"""Compiled k-d trees for the planners' neighbour queries (:class:`dgmp.mcrrm.NeighbourIndex`).

A roadmap's nodes arrive in batches, so they are held in a Bentley–Saxe forest: trees of
doubling sizes, each built once, merged with its successors when they are no larger. With one
``scipy.spatial.cKDTree`` per tree, a k-nearest query walks every tree from scratch and gathers
k candidates from each, so the small trees cost nearly as much as the large one. Here a query
walks the trees largest first with one bounded max-heap of the k best (squared distance, label)
pairs: after the largest tree the k-th distance is nearly final and prunes most of the others.

Storage is flat: the trees occupy consecutive ranges of one point array and one node array in
the order they were built, so a merge, which always takes the newest trees, rebuilds a suffix
(:func:`build`). A node is a range of points, its children (consecutive, -1 for a leaf) and the
bounding box of its points; an inner node splits its points at the median of the box's longest
side.

Ties are broken by label: a query returns the k smallest (distance, label) pairs, sorted.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

LEAF = 32
"""Most points of a leaf."""

_BLOCK = 16
"""Queries per block of :func:`query` on one thread."""


def node_capacity(n: int, leaf: int = LEAF) -> int:
    """Most nodes :func:`build` writes for n points (leaves hold at least ceil(leaf / 2))."""
    return 4 * n // leaf + 3


@njit(cache=True, nogil=True)
def build(pts, ids, start, end, nodes, box, node0, leaf):  # pragma: no cover (compiled)
    """Build a k-d tree over ``pts[start:end]`` in place, its nodes from ``node0`` on.

    Parameters
    ----------
    pts : ndarray, shape (cap, D)
        Points; rows ``start:end`` are reordered (with ``ids``).
    ids : ndarray of int64, shape (cap,)
        Labels.
    start, end : int
    nodes : ndarray of int64, shape (capN, 3)
        Written: per node the first and end point and the first child (-1 for a leaf; the
        second child follows it).
    box : ndarray, shape (capN, 2, D)
        Written: per node the lower and upper corner of its points' bounding box.
    node0 : int
        The root's index.
    leaf : int
        Most points of a leaf.

    Returns
    -------
    int
        One past the last node written (at most ``node0 + node_capacity(end - start)``).
    """
    D = pts.shape[1]
    stack = np.empty(128, dtype=np.int64)
    nodes[node0, 0], nodes[node0, 1], nodes[node0, 2] = start, end, -1
    stack[0] = node0
    sp, nxt = 1, node0 + 1
    while sp > 0:
        sp -= 1
        nd = stack[sp]
        s, e = nodes[nd, 0], nodes[nd, 1]
        for d in range(D):
            lo, hi = pts[s, d], pts[s, d]
            for i in range(s + 1, e):
                v = pts[i, d]
                if v < lo:
                    lo = v
                if v > hi:
                    hi = v
            box[nd, 0, d], box[nd, 1, d] = lo, hi
        if e - s <= leaf:
            continue
        dim, spread = 0, -1.0
        for d in range(D):
            w = box[nd, 1, d] - box[nd, 0, d]
            if w > spread:
                dim, spread = d, w
        if spread <= 0.0:                     # all points equal: one leaf
            continue
        order = np.argsort(pts[s:e, dim], kind="mergesort")
        block = pts[s:e].copy()
        labels = ids[s:e].copy()
        for i in range(e - s):
            pts[s + i] = block[order[i]]
            ids[s + i] = labels[order[i]]
        mid = s + (e - s) // 2
        nodes[nd, 2] = nxt
        nodes[nxt, 0], nodes[nxt, 1], nodes[nxt, 2] = s, mid, -1
        nodes[nxt + 1, 0], nodes[nxt + 1, 1], nodes[nxt + 1, 2] = mid, e, -1
        stack[sp], stack[sp + 1] = nxt + 1, nxt
        sp += 2
        nxt += 2
    return nxt


@njit(cache=True, nogil=True, inline="always")
def _box_d2(q, box, nd):  # pragma: no cover (compiled)
    """Squared distance from q (D,) to node nd's bounding box."""
    acc = 0.0
    for d in range(q.shape[0]):
        v = q[d]
        lo, hi = box[nd, 0, d], box[nd, 1, d]
        if v < lo:
            acc += (lo - v) * (lo - v)
        elif v > hi:
            acc += (v - hi) * (v - hi)
    return acc


@njit(cache=True, nogil=True, inline="always")
def _sift_down(hd, hi, size, d2, lab):  # pragma: no cover (compiled)
    """Put (d2, lab) at the root of the max-heap hd, hi of ``size`` entries and sift it down
    (pairs ordered by distance, then label)."""
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and (hd[c + 1] > hd[c] or (hd[c + 1] == hd[c] and hi[c + 1] > hi[c])):
            c += 1
        if hd[c] > d2 or (hd[c] == d2 and hi[c] > lab):
            hd[i], hi[i] = hd[c], hi[c]
            i = c
        else:
            break
    hd[i], hi[i] = d2, lab


@njit(cache=True, nogil=True, inline="always")
def _push(hd, hi, cnt, k, d2, lab):  # pragma: no cover (compiled)
    """Offer (d2, lab) to the max-heap hd, hi of cnt <= k entries; return the new count."""
    if cnt == k:
        if d2 < hd[0] or (d2 == hd[0] and lab < hi[0]):
            _sift_down(hd, hi, cnt, d2, lab)  # it replaces the largest
        return cnt
    i = cnt
    while i > 0:                              # sift the new entry up
        p = (i - 1) // 2
        if hd[p] < d2 or (hd[p] == d2 and hi[p] < lab):
            hd[i], hi[i] = hd[p], hi[p]
            i = p
        else:
            break
    hd[i], hi[i] = d2, lab
    return cnt + 1


@njit(cache=True, nogil=True, inline="always")
def _scan(q, X, labels, i0, i1, hd, hi, cnt, k, r2):  # pragma: no cover (compiled)
    """Offer the points X[i0:i1] within squared radius r2 to the heap; return its count."""
    for i in range(i0, i1):
        d2 = 0.0
        for d in range(q.shape[0]):
            w = q[d] - X[i, d]
            d2 += w * w
        if d2 <= (r2 if cnt < k else hd[0]):
            cnt = _push(hd, hi, cnt, k, d2, labels[i])
    return cnt


@njit(cache=True, nogil=True, parallel=True)
def query(Q, k, radius, pts, ids, nodes, box, roots, buf_x, buf_id, nbuf):  # pragma: no cover (compiled)
    """The k nearest points within ``radius`` of each query point, over a forest and a buffer.

    Parameters
    ----------
    Q : ndarray, shape (M, D)
    k : int
        At least 1.
    radius : float
        Points farther than it are left out (``inf``: none).
    pts, ids, nodes, box
        The forest (:func:`build`).
    roots : ndarray of int64, shape (n_trees,)
        The trees' root nodes, largest tree first.
    buf_x : ndarray, shape (>= nbuf, D); buf_id : ndarray of int64; nbuf : int
        Points not in a tree, checked one by one.

    Returns
    -------
    dist : ndarray, shape (M, k)
        Ascending, ``inf`` where fewer than k points qualify.
    labels : ndarray of int64, shape (M, k)
        -1 where missing; equal distances in increasing label order.
    """
    M = Q.shape[0]
    dist = np.full((M, k), np.inf)
    lab = np.full((M, k), -1, dtype=np.int64)
    nblk = (M + _BLOCK - 1) // _BLOCK
    for b in prange(nblk):                    # blocks of queries on numba's threads
        _query_block(b * _BLOCK, min(M, (b + 1) * _BLOCK), Q, k, radius, pts, ids, nodes, box,
                     roots, buf_x, buf_id, nbuf, dist, lab)
    return dist, lab


@njit(cache=True, nogil=True)
def _query_block(m0, m1, Q, k, radius, pts, ids, nodes, box, roots, buf_x, buf_id, nbuf,
                 dist, lab):  # pragma: no cover (compiled)
    """:func:`query` for queries m0 .. m1 - 1, into dist and lab."""
    hd = np.empty(k)
    hi = np.empty(k, dtype=np.int64)
    stack = np.empty(256, dtype=np.int64)     # nodes to visit, with their box distances
    sd2 = np.empty(256)
    r2 = radius * radius
    for m in range(m0, m1):
        q = Q[m]
        cnt = 0
        for t in range(roots.shape[0]):
            stack[0], sd2[0] = roots[t], _box_d2(q, box, roots[t])
            sp = 1
            while sp > 0:
                sp -= 1
                nd = stack[sp]
                if sd2[sp] > (r2 if cnt < k else hd[0]):
                    continue
                c = nodes[nd, 2]
                if c < 0:
                    cnt = _scan(q, pts, ids, nodes[nd, 0], nodes[nd, 1], hd, hi, cnt, k, r2)
                    continue
                da, db = _box_d2(q, box, c), _box_d2(q, box, c + 1)
                if da <= db:                  # the nearer child first
                    stack[sp], sd2[sp], stack[sp + 1], sd2[sp + 1] = c + 1, db, c, da
                else:
                    stack[sp], sd2[sp], stack[sp + 1], sd2[sp + 1] = c, da, c + 1, db
                sp += 2
        cnt = _scan(q, buf_x, buf_id, 0, nbuf, hd, hi, cnt, k, r2)
        for j in range(cnt - 1, -1, -1):      # pop the heap: largest last
            dist[m, j], lab[m, j] = np.sqrt(hd[0]), hi[0]
            _sift_down(hd, hi, j, hd[j], hi[j])  # the last entry replaces the root


@njit(cache=True, nogil=True)
def connection_pairs(d_old, j_old, Xn, ids, parents, r, k):  # pragma: no cover (compiled)
    """The RRG connections of a batch of new nodes (:meth:`dgmp.mcrrm.Roadmap.connect`).

    New node i is joined to its at most k[i] nearest candidates within r[i]: the indexed
    nodes of row i of a :func:`query` result and the earlier new nodes ids[:i], except its
    parent; candidates at equal distance in that order (indexed first, then new ones).

    Parameters
    ----------
    d_old, j_old : ndarray, shape (M, K)
        :func:`query`'s distances and labels for the new nodes.
    Xn : ndarray, shape (M, D)
        The new nodes.
    ids : ndarray of int64, shape (M,)
        Their labels.
    parents : ndarray of int64, shape (M,)
        Each node's parent (joined separately), -1 for none.
    r : ndarray, shape (M,); k : ndarray of int64, shape (M,)
        Radius and most neighbours per node.

    Returns
    -------
    a, b : ndarray of int64, shape (P,)
        The pairs (new node, neighbour), by node, nearest first.
    """
    M, K = d_old.shape
    D = Xn.shape[1]
    kmax = 0
    for i in range(M):
        kmax = max(kmax, k[i])
    a = np.empty(M * kmax, dtype=np.int64)
    b = np.empty(M * kmax, dtype=np.int64)
    cd = np.empty(K + M)
    cj = np.empty(K + M, dtype=np.int64)
    n = 0
    for i in range(M):
        nc = 0
        for c in range(K):
            jj = j_old[i, c]
            if jj >= 0 and jj != parents[i] and d_old[i, c] <= r[i]:
                cd[nc], cj[nc] = d_old[i, c], jj
                nc += 1
        for c in range(i):
            if ids[c] == parents[i]:
                continue
            acc = 0.0
            for dd in range(D):
                w = Xn[i, dd] - Xn[c, dd]
                acc += w * w
            dist = np.sqrt(acc)
            if dist <= r[i]:
                cd[nc], cj[nc] = dist, ids[c]
                nc += 1
        order = np.argsort(cd[:nc], kind="mergesort")
        for c in range(min(nc, k[i])):
            a[n], b[n] = ids[i], cj[order[c]]
            n += 1
    return a[:n], b[:n]
