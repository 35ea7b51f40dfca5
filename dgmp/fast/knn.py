"""A compiled k-d tree for the planners' neighbour queries (:class:`dgmp.fast.mcrrm.NeighbourIndex`).

A roadmap's nodes arrive in batches, so the tree grows by insertion: a new point walks down
from the root, widening the bounding box of every node it passes, into the leaf its split
values lead to; a full leaf splits at the median of its longest side. No node is ever
rebuilt. A query walks the one tree with a bounded max-heap of the k best (squared distance,
label) pairs, nearer child first, pruning every node whose box lies beyond the k-th distance
(or the radius). The boxes are the exact bounding boxes of the points below a node, so the
result does not depend on where the split values route a point, only the speed does.

Storage is flat: per node its first child (-1 for a leaf; the second child follows it), the
split dimension and value, the box, and for a leaf its bucket and point count; points live in
buckets of ``cap`` rows. :class:`KDTree` holds the arrays and grows them.

Ties are broken by label: a query returns the k smallest (distance, label) pairs, sorted.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

LEAF = 64
"""Most points of a leaf (a bucket's rows)."""

_BLOCK = 16
"""Queries per block of :func:`query` on one thread."""


@njit(cache=True, nogil=True, inline="always")
def _widen(box, nd, p):  # pragma: no cover (compiled)
    """Widen node nd's box (lower, upper corner) to hold the point p (D,)."""
    for d in range(p.shape[0]):
        if p[d] < box[nd, 0, d]:
            box[nd, 0, d] = p[d]
        if p[d] > box[nd, 1, d]:
            box[nd, 1, d] = p[d]


@njit(cache=True, nogil=True)
def _insert(X, ids, child, sdim, sval, box, bucket, count, bpts, bids, meta):  # pragma: no cover (compiled)
    """Insert the points X (M, D) with labels ids (M,); ``meta`` = [nodes, buckets] in use,
    updated. The arrays must hold room for 2 M more nodes and M more buckets."""
    D = X.shape[1]
    cap = bpts.shape[1]
    P = np.empty((cap + 1, D))
    L = np.empty(cap + 1, dtype=np.int64)
    for i in range(X.shape[0]):
        x = X[i]
        if meta[0] == 0:                      # the first point: a root leaf
            child[0], bucket[0], count[0] = -1, 0, 0
            for d in range(D):
                box[0, 0, d] = x[d]
                box[0, 1, d] = x[d]
            meta[0], meta[1] = 1, 1
        nd = 0
        while True:                           # down to a leaf, widening the boxes
            _widen(box, nd, x)
            c = child[nd]
            if c < 0:
                break
            nd = c if x[sdim[nd]] < sval[nd] else c + 1
        b, k = bucket[nd], count[nd]
        if k < cap:
            for d in range(D):
                bpts[b, k, d] = x[d]
            bids[b, k] = ids[i]
            count[nd] = k + 1
            continue
        for j in range(cap):                  # a full leaf: split its points and x in two
            for d in range(D):
                P[j, d] = bpts[b, j, d]
            L[j] = bids[b, j]
        for d in range(D):
            P[cap, d] = x[d]
        L[cap] = ids[i]
        dim, spread = 0, -1.0
        for d in range(D):
            w = box[nd, 1, d] - box[nd, 0, d]
            if w > spread:
                dim, spread = d, w
        v = np.sort(P[:, dim])
        val = v[(cap + 1) // 2]               # points below go left, the rest right
        if v[0] == val:                       # the lower half all equal: split just above
            val = np.nextafter(val, np.inf)
        nl = 0
        for j in range(cap + 1):
            nl += P[j, dim] < val
        if nl == 0 or nl == cap + 1:          # all equal along dim (duplicates): by position
            nl = (cap + 1) // 2
            left = np.arange(cap + 1) < nl
        else:
            left = P[:, dim] < val
        c = meta[0]
        meta[0] += 2
        child[nd], sdim[nd], sval[nd] = c, dim, val
        nb = meta[1]
        meta[1] += 1
        for h in range(2):
            leaf = c + h
            bb = b if h == 0 else nb
            child[leaf], bucket[leaf] = -1, bb
            box[leaf, 0, :] = np.inf
            box[leaf, 1, :] = -np.inf
            n = 0
            for j in range(cap + 1):
                if left[j] == (h == 0):
                    for d in range(D):
                        bpts[bb, n, d] = P[j, d]
                    bids[bb, n] = L[j]
                    _widen(box, leaf, P[j])
                    n += 1
            count[leaf] = n


class KDTree:
    """A k-d tree that grows by insertion (module docstring).

    Parameters
    ----------
    dim : int
        Dimension D of the points.
    leaf : int
        Most points of a leaf (at least 2).
    """

    def __init__(self, dim: int, leaf: int = LEAF):
        if leaf < 2:
            raise ValueError(f"leaf: expected at least 2 points, got {leaf}")
        self.dim = dim
        self.n = 0
        self.meta = np.zeros(2, dtype=np.int64)   # nodes, buckets in use
        self._alloc(16, 8, leaf)

    def _alloc(self, nodes: int, buckets: int, leaf: int) -> None:
        """Arrays for ``nodes`` nodes and ``buckets`` buckets, the used part copied."""
        nn, nb = self.meta
        old = getattr(self, "child", None)
        new = {"child": np.empty(nodes, dtype=np.int64), "sdim": np.empty(nodes, dtype=np.int64),
               "sval": np.empty(nodes), "box": np.empty((nodes, 2, self.dim)),
               "bucket": np.empty(nodes, dtype=np.int64), "count": np.empty(nodes, dtype=np.int64),
               "bpts": np.empty((buckets, leaf, self.dim)),
               "bids": np.empty((buckets, leaf), dtype=np.int64)}
        for name, a in new.items():
            if old is not None:
                used = nb if name in ("bpts", "bids") else nn
                a[:used] = getattr(self, name)[:used]
            setattr(self, name, a)

    @property
    def leaves(self) -> int:
        """Number of leaves."""
        return int(self.meta[1])

    def add(self, X: np.ndarray, ids: np.ndarray) -> None:
        """Insert points X (M, D) with integer labels ids (M,)."""
        X = np.ascontiguousarray(X, dtype=float)
        ids = np.ascontiguousarray(ids, dtype=np.int64)
        if X.ndim != 2 or X.shape[1] != self.dim or len(ids) != len(X):
            raise ValueError(f"add: expected X (M, {self.dim}) and ids (M,), got {X.shape} "
                             f"and {ids.shape}")
        M = len(X)
        if M == 0:
            return
        nn, nb = (int(v) for v in self.meta)
        if nn + 2 * M + 1 > len(self.child) or nb + M + 1 > len(self.bpts):
            self._alloc(max(nn + 2 * M + 1, 2 * len(self.child)),
                        max(nb + M + 1, 2 * len(self.bpts)), self.bpts.shape[1])
        _insert(X, ids, self.child, self.sdim, self.sval, self.box, self.bucket, self.count,
                self.bpts, self.bids, self.meta)
        self.n += M

    def query(self, Q: np.ndarray, k: int, radius: float = np.inf):
        """:func:`query` over this tree (Q (M, D), 1 <= k <= n)."""
        return query(Q, k, float(radius), self.child, self.box, self.bucket, self.count,
                     self.bpts, self.bids)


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


@njit(cache=True, nogil=True, parallel=True)
def query(Q, k, radius, child, box, bucket, count, bpts, bids):  # pragma: no cover (compiled)
    """The k nearest points within ``radius`` of each query point (a :class:`KDTree`).

    Parameters
    ----------
    Q : ndarray, shape (M, D)
    k : int
        At least 1, at most the number of points.
    radius : float
        Points farther than it are left out (``inf``: none).
    child, box, bucket, count, bpts, bids
        The tree's arrays (:class:`KDTree`), not empty.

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
        _query_block(b * _BLOCK, min(M, (b + 1) * _BLOCK), Q, k, radius, child, box, bucket,
                     count, bpts, bids, dist, lab)
    return dist, lab


@njit(cache=True, nogil=True)
def _query_block(m0, m1, Q, k, radius, child, box, bucket, count, bpts, bids, dist, lab):  # pragma: no cover (compiled)
    """:func:`query` for queries m0 .. m1 - 1, into dist and lab."""
    hd = np.empty(k)
    hi = np.empty(k, dtype=np.int64)
    stack = np.empty(512, dtype=np.int64)     # nodes to visit, with their box distances
    sd2 = np.empty(512)
    r2 = radius * radius
    D = Q.shape[1]
    for m in range(m0, m1):
        q = Q[m]
        cnt = 0
        stack[0], sd2[0] = 0, _box_d2(q, box, 0)
        sp = 1
        while sp > 0:
            sp -= 1
            nd = stack[sp]
            if sd2[sp] > (r2 if cnt < k else hd[0]):
                continue
            c = child[nd]
            if c < 0:                         # a leaf: offer its points
                b = bucket[nd]
                for j in range(count[nd]):
                    d2 = 0.0
                    for d in range(D):
                        w = q[d] - bpts[b, j, d]
                        d2 += w * w
                    if d2 <= (r2 if cnt < k else hd[0]):
                        cnt = _push(hd, hi, cnt, k, d2, bids[b, j])
                continue
            if sp + 2 > stack.shape[0]:       # a deep tree: more room
                stack = np.concatenate((stack, np.empty_like(stack)))
                sd2 = np.concatenate((sd2, np.empty_like(sd2)))
            da, db = _box_d2(q, box, c), _box_d2(q, box, c + 1)
            if da <= db:                      # the nearer child first
                stack[sp], sd2[sp], stack[sp + 1], sd2[sp + 1] = c + 1, db, c, da
            else:
                stack[sp], sd2[sp], stack[sp + 1], sd2[sp + 1] = c, da, c + 1, db
            sp += 2
        for j in range(cnt - 1, -1, -1):      # pop the heap: largest last
            dist[m, j], lab[m, j] = np.sqrt(hd[0]), hi[0]
            _sift_down(hd, hi, j, hd[j], hi[j])  # the last entry replaces the root


@njit(cache=True, nogil=True, inline="always")
def _among(j, row):  # pragma: no cover (compiled)
    """Whether label j is in row (P,) (a node's parents, -1 padded)."""
    for p in range(row.shape[0]):
        if row[p] == j:
            return True
    return False


@njit(cache=True, nogil=True)
def connection_pairs(d_old, j_old, Xn, ids, parents, r, k):  # pragma: no cover (compiled)
    """The RRG connections of a batch of new nodes (:meth:`dgmp.fast.mcrrm.Roadmap.connect`).

    New node i is joined to its at most k[i] nearest candidates within r[i]: the indexed
    nodes of row i of a :func:`query` result and the earlier new nodes ids[:i], except its
    parents; candidates at equal distance in that order (indexed first, then new ones).

    Parameters
    ----------
    d_old, j_old : ndarray, shape (M, K)
        :func:`query`'s distances and labels for the new nodes.
    Xn : ndarray, shape (M, D)
        The new nodes.
    ids : ndarray of int64, shape (M,)
        Their labels.
    parents : ndarray of int64, shape (M, P)
        Each node's parents (joined separately), -1 where it has fewer than P.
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
            if jj >= 0 and d_old[i, c] <= r[i] and not _among(jj, parents[i]):
                cd[nc], cj[nc] = d_old[i, c], jj
                nc += 1
        for c in range(i):
            if _among(ids[c], parents[i]):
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


@njit(cache=True, nogil=True)
def first_members(lab, member):  # pragma: no cover (compiled)
    """The first label of each row of ``lab`` (M, k) that is a member of each of C sets.

    Parameters
    ----------
    lab : ndarray of int64, shape (M, k)
        Labels 0..n-1, -1 for none (:func:`query`'s rows).
    member : ndarray of bool, shape (n, C)

    Returns
    -------
    ndarray of int64, shape (M, C)
        -1 where a row holds no member of a set.
    """
    M, K = lab.shape
    C = member.shape[1]
    out = np.full((M, C), -1, dtype=np.int64)
    for m in range(M):
        left = C
        for j in range(K):
            x = lab[m, j]
            if x < 0:
                break
            for c in range(C):
                if out[m, c] < 0 and member[x, c]:
                    out[m, c] = x
                    left -= 1
            if left == 0:
                break
    return out
