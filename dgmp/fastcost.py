"""Compiled evaluation of the cost metric H(θ, t) for the planners.

The planners spend most of their time in H: every edge cost sums H over each slot the edge
spans (Sec. 3.2.2), millions of evaluations per plan. In NumPy, one evaluation walks the
kinematic chain, gathers the slot's means and 6 x 6 weights for the joint block and every
landmark block, and forms the quadratic forms, each step a pass over memory; here one compiled
loop does it per configuration (numba, compiled once and cached on disk).

:func:`h_sum` is the value of :meth:`dgmp.model.CostMetric.terms` summed over its blocks, to
rounding (``tests/test_model.py``); the walk of the chain is :func:`dgmp.robot.point_chain`, as
in :func:`dgmp.robot.tool_points`.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _h(q, tm, hand_points, joint, plane, origin, Rcat, Ro, mean_j, W_j, mean_l, W_l,
       r, c, s, v, world, rl):  # pragma: no cover (compiled)
    """H(q, tm) of one configuration q (D,); r, c, s (D,), v (3,), world (P, 3), rl (3P,)
    are scratch."""
    D = q.shape[0]
    P = hand_points.shape[0]
    M = mean_l.shape[1]
    S = joint.shape[0]
    for i in range(D):
        r[i] = q[i] - mean_j[tm, i]
        c[i] = np.cos(q[i])
        s[i] = np.sin(q[i])
    h = 0.0                                   # half of Σ rᵀ W r: W is symmetric
    for i in range(D):
        acc = 0.5 * W_j[tm, i, i] * r[i]
        for k in range(i + 1, D):
            acc += W_j[tm, i, k] * r[k]
        h += acc * r[i]
    if M > 0:
        for p in range(P):                    # K(θ): the chain walked back from the hand
            v[0], v[1], v[2] = hand_points[p, 0], hand_points[p, 1], hand_points[p, 2]
            for st in range(S):
                j = joint[st]
                if j >= 0:
                    a, b = plane[st, 0], plane[st, 1]
                    va, vb = v[a], v[b]
                    v[a] = c[j] * va - s[j] * vb
                    v[b] = s[j] * va + c[j] * vb
                v[0] += origin[st, 0]
                v[1] += origin[st, 1]
                v[2] += origin[st, 2]
            world[p, 0], world[p, 1], world[p, 2] = v[0], v[1], v[2]
    for lm in range(M):
        for p in range(P):                    # R_jᵀ (K - o_j) - x̂_t^(j)
            for a in range(3):
                col = 3 * lm + a
                rl[3 * p + a] = (world[p, 0] * Rcat[0, col] + world[p, 1] * Rcat[1, col]
                                 + world[p, 2] * Rcat[2, col] - Ro[col]
                                 - mean_l[tm, lm, 3 * p + a])
        for i in range(3 * P):
            acc = 0.5 * W_l[tm, lm, i, i] * rl[i]
            for k in range(i + 1, 3 * P):
                acc += W_l[tm, lm, i, k] * rl[k]
            h += acc * rl[i]
    h *= 2.0
    return h if h > 0.0 else 0.0


@njit(cache=True, nogil=True)
def h_sum(Q, t, hand_points, joint, plane, origin, Rcat, Ro, mean_j, W_j, mean_l, W_l):  # pragma: no cover (compiled)
    """H(θ, t) for each configuration: the joint term plus every landmark term (Eq. (H)).

    Parameters
    ----------
    Q : ndarray, shape (N, 6)
        Configurations, radians.
    t : ndarray of int64, shape (N,)
        Their slots, in [0, T).
    hand_points : ndarray, shape (P, 3)
        Tracked tool points in the hand (``r_gripper``) frame, metres.
    joint, plane, origin
        The chain walk of :func:`dgmp.robot.point_chain`.
    Rcat : ndarray, shape (3, 3M)
        ``[R_1 ... R_M]``, landmark-to-world rotations side by side (``p @ Rcat`` gives
        ``R_jᵀ p`` for every landmark j).
    Ro : ndarray, shape (3M,)
        ``R_jᵀ o_j`` side by side.
    mean_j : ndarray, shape (T, 6)
        Joint means θ̂_t, radians.
    W_j : ndarray, shape (T, 6, 6)
        Joint-block weights, symmetric.
    mean_l : ndarray, shape (T, M, 3P)
        Tool-point means in each landmark frame, metres.
    W_l : ndarray, shape (T, M, 3P, 3P)
        Landmark-block weights, symmetric.

    Returns
    -------
    ndarray, shape (N,)
        H, clipped at 0 from below (rounding of a positive semi-definite form).
    """
    n, D = Q.shape
    P = hand_points.shape[0]
    out = np.empty(n)
    r, c, s, v = np.empty(D), np.empty(D), np.empty(D), np.empty(3)
    world, rl = np.empty((P, 3)), np.empty(3 * P)
    for m in range(n):
        out[m] = _h(Q[m], t[m], hand_points, joint, plane, origin, Rcat, Ro, mean_j, W_j,
                    mean_l, W_l, r, c, s, v, world, rl)
    return out


@njit(cache=True, nogil=True)
def edge_sums(X1, X2, t1, t2, add, hand_points, joint, plane, origin, Rcat, Ro, mean_j, W_j,
              mean_l, W_l):  # pragma: no cover (compiled)
    """Σ (H + add) over the interpolated terms of many edges (the edge cost of Sec. 3.2.2).

    Edge e with t2 > t1 has the terms ``x1 + (j / (t2 - t1)) (x2 - x1)`` at slot t1 + j,
    j = 1 .. t2 - t1; with t2 == t1 the one term ``x1 + 1.0 (x2 - x1)`` at slot t1: the points
    of :func:`dgmp.mcrrm._edge_terms`, computed the same way, without storing them.

    Parameters
    ----------
    X1, X2 : ndarray, shape (E, 6)
        Edge sources and targets, radians.
    t1, t2 : ndarray of int64, shape (E,)
        Their slots, t2 >= t1.
    add : float
        Added to every term (the cost floor).
    hand_points, joint, ..., W_l
        As for :func:`h_sum`.

    Returns
    -------
    ndarray, shape (E,)
    """
    E, D = X1.shape
    P = hand_points.shape[0]
    out = np.empty(E)
    q = np.empty(D)
    r, c, s, v = np.empty(D), np.empty(D), np.empty(D), np.empty(3)
    world, rl = np.empty((P, 3)), np.empty(3 * P)
    for e in range(E):
        dt = t2[e] - t1[e]
        n = dt if dt > 0 else 1
        acc = 0.0
        for j in range(1, n + 1):
            frac = j / dt if dt > 0 else 1.0
            for i in range(D):
                q[i] = X1[e, i] + frac * (X2[e, i] - X1[e, i])
            acc += _h(q, t1[e] + (j if dt > 0 else 0), hand_points, joint, plane, origin, Rcat,
                      Ro, mean_j, W_j, mean_l, W_l, r, c, s, v, world, rl) + add
        out[e] = acc
    return out
