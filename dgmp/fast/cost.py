"""Compiled evaluation of the cost metric H(θ, t) for the planners.

The planners spend most of their time in H: every edge cost sums H over each slot the edge
spans (Sec. 3.2.2), millions of evaluations per plan. In NumPy, one evaluation walks the
kinematic chain, gathers the slot's means and 6 x 6 weights for the joint block and every
landmark block, and forms the quadratic forms, each step a pass over memory; here one compiled
loop does it per configuration (numba, compiled once and cached on disk).

Three things make one evaluation cheap:

* **One quadratic for all landmarks.** The landmark terms of slot t are a quadratic in the
  world tool points K (3P,): Σ_j (B_jᵀ K - m_tj)ᵀ W_tj (B_jᵀ K - m_tj), B_j the landmark's
  rotation for every point. :func:`landmark_quadratic` writes it once per slot around a point
  K̂_t as c_t + 2 g_tᵀ Δ + Δᵀ A_t Δ, Δ = K - K̂_t, A_t = Σ_j B_j W_tj B_jᵀ; the identity is
  exact for any K̂_t, and with K̂_t the minimiser (g_t ≈ 0) the three parts are non-negative,
  so nothing cancels. M landmark forms of 3P x 3P become one.
* **Angles in arithmetic progression.** Along an edge the joint angles of the terms are
  x1 + j δ; their sines and cosines follow by rotation (two products and a sum each) from the
  first term's, instead of 12 calls per term.
* **Edges in parallel.** :func:`edge_sums` splits the edges in blocks over numba's threads
  (``NUMBA_NUM_THREADS``, default every core; the experiment's worker processes use one).

:func:`h_sum` is the value of :meth:`dgmp.learning.model.CostMetric.terms` summed over its blocks,
to rounding (``tests/test_fastcost.py``); the walk of the chain is
:func:`dgmp.world.robot.point_chain`, as in :func:`dgmp.world.robot.tool_points`.
:func:`gauss_newton` adds the Gauss-Newton matrix and the gradient, for the guiding path
(:mod:`dgmp.planning.guide`, :mod:`dgmp.planning.repair`).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


def landmark_quadratic(Rcat: np.ndarray, Ro: np.ndarray, mean_l: np.ndarray,
                       W_l: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The landmark terms of every slot as one quadratic in the world tool points.

    For slot t, Σ_j (B_jᵀ K - m_tj)ᵀ W_tj (B_jᵀ K - m_tj) = c_t + 2 g_tᵀ Δ + Δᵀ A_t Δ with
    Δ = K - K̂_t, where K (3P,) stacks the P tool points in the world frame, B_j (3P, 3P) is
    block-diagonal with the landmark rotation R_j, and m_tj = R_jᵀ o_j + x̂_t^(j).

    Parameters
    ----------
    Rcat : ndarray, shape (3, 3M)
        ``[R_1 ... R_M]``, landmark-to-world rotations side by side.
    Ro : ndarray, shape (3M,)
        ``R_jᵀ o_j`` side by side, metres.
    mean_l : ndarray, shape (T, M, 3P)
        Tool-point means in each landmark frame, metres.
    W_l : ndarray, shape (T, M, 3P, 3P)
        Landmark-block weights, symmetric, 1/m².

    Returns
    -------
    A : ndarray, shape (T, 3P, 3P)
        Σ_j B_j W_tj B_jᵀ, symmetric.
    K_hat : ndarray, shape (T, 3P)
        The minimiser of the slot's landmark terms (metres), where A_t is singular a
        least-squares point.
    g : ndarray, shape (T, 3P)
        Half the gradient at K_hat, Σ_j B_j W_tj (B_jᵀ K̂_t - m_tj) (≈ 0, kept for exactness).
    c : ndarray, shape (T,)
        The landmark terms at K_hat, >= 0.

    Without landmarks (M = 0) the arrays are empty, (T, 0, 0), (T, 0), (T, 0), and zeros (T,),
    and the kernels skip the term.
    """
    T, M, n = mean_l.shape
    if M == 0:
        return np.zeros((T, 0, 0)), np.zeros((T, 0)), np.zeros((T, 0)), np.zeros(T)
    args = (np.ascontiguousarray(Rcat, dtype=float), np.ascontiguousarray(Ro, dtype=float),
            np.ascontiguousarray(mean_l, dtype=float), np.ascontiguousarray(W_l, dtype=float))
    A, b = _landmark_forms(*args)
    try:
        K_hat = np.linalg.solve(A, b[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:                             # a singular slot: least squares
        K_hat = np.stack([np.linalg.lstsq(a, v, rcond=None)[0] for a, v in zip(A, b)])
    g, c = _landmark_residual(*args, np.ascontiguousarray(K_hat))
    return A, K_hat, g, np.maximum(c, 0.0)


@njit(cache=True, nogil=True, parallel=True)
def _landmark_forms(Rcat, Ro, mean_l, W_l):  # pragma: no cover (compiled)
    """A_t = Σ_j B_j W_tj B_jᵀ (symmetrised) and b_t = Σ_j B_j W_tj m_tj, (T, n, n) and (T, n),
    for :func:`landmark_quadratic`; B_j is block-diagonal with R_j, so B_j W is R_j applied to
    each row triple of W. Slots on numba's threads."""
    T, M, n = mean_l.shape
    P = n // 3
    A = np.zeros((T, n, n))
    b = np.zeros((T, n))
    for t in prange(T):
        BW = np.empty((n, n))
        m = np.empty(n)
        for j in range(M):
            for i in range(n):                # m_tj = R_jᵀ o_j + x̂_t^(j)
                m[i] = Ro[3 * j + i % 3] + mean_l[t, j, i]
            for p in range(P):                # (B_j W)[p a, :] = Σ_c R_j[a, c] W[p c, :]
                for a in range(3):
                    for k in range(n):
                        acc = 0.0
                        for c in range(3):
                            acc += Rcat[a, 3 * j + c] * W_l[t, j, 3 * p + c, k]
                        BW[3 * p + a, k] = acc
            for i in range(n):
                acc = 0.0
                for k in range(n):
                    acc += BW[i, k] * m[k]
                b[t, i] += acc
                for q in range(P):            # (B_j W B_jᵀ)[i, q e] = Σ_d BW[i, q d] R_j[e, d]
                    for e in range(3):
                        acc = 0.0
                        for d in range(3):
                            acc += BW[i, 3 * q + d] * Rcat[e, 3 * j + d]
                        A[t, i, 3 * q + e] += acc
        for i in range(n):
            for k in range(i + 1, n):
                v = 0.5 * (A[t, i, k] + A[t, k, i])
                A[t, i, k] = v
                A[t, k, i] = v
    return A, b


@njit(cache=True, nogil=True, parallel=True)
def _landmark_residual(Rcat, Ro, mean_l, W_l, K_hat):  # pragma: no cover (compiled)
    """g_t = Σ_j B_j W_tj r_tj and c_t = Σ_j r_tjᵀ W_tj r_tj with r_tj = B_jᵀ K̂_t - m_tj, (T, n)
    and (T,), for :func:`landmark_quadratic`. Slots on numba's threads."""
    T, M, n = mean_l.shape
    P = n // 3
    g = np.zeros((T, n))
    c = np.zeros(T)
    for t in prange(T):
        res = np.empty(n)
        for j in range(M):
            for p in range(P):
                for e in range(3):
                    acc = 0.0
                    for a in range(3):
                        acc += Rcat[a, 3 * j + e] * K_hat[t, 3 * p + a]
                    res[3 * p + e] = acc - (Ro[3 * j + e] + mean_l[t, j, 3 * p + e])
            for i in range(n):
                wr = 0.0
                for k in range(n):
                    wr += W_l[t, j, i, k] * res[k]
                c[t] += res[i] * wr
                p, e = i // 3, i % 3          # g[p a] += R_j[a, e] (W r)[p e]
                for a in range(3):
                    g[t, 3 * p + a] += Rcat[a, 3 * j + e] * wr
    return g, c


@njit(cache=True, nogil=True, inline="always")
def _h(q, tm, c, s, hand_points, joint, plane, origin, torso_step, mean_j, W_j, A, K_hat, g,
       c_l, r, dk):  # pragma: no cover (compiled)
    """H(q, tm) of one configuration q (D,) whose cosines and sines are c, s (D,); r (D,) and
    dk (n,) are scratch. The tool points are walked in scalars (an array would be stored at
    every step); Δ holds the world points (when there are scene landmarks), then the points as
    they were after walk step ``torso_step`` (the torso frame; none when it is -1)."""
    D = q.shape[0]
    P = hand_points.shape[0]
    n = A.shape[1]
    nw = n - 3 * P if torso_step >= 0 else n  # world block: 0 or 3P entries
    for i in range(D):
        r[i] = q[i] - mean_j[tm, i]
    h = 0.0                                   # rᵀ W r from the upper triangle: W is symmetric
    for i in range(D):
        acc = 0.5 * W_j[tm, i, i] * r[i]
        for k in range(i + 1, D):
            acc += W_j[tm, i, k] * r[k]
        h += acc * r[i]
    h *= 2.0
    if A.shape[1] > 0:
        S = joint.shape[0]
        for p in range(P):                    # K(θ): the chain walked back from the hand
            x, y, z = hand_points[p, 0], hand_points[p, 1], hand_points[p, 2]
            for st in range(S):
                j = joint[st]
                if j >= 0:                    # v_a, v_b <- c v_a - s v_b, s v_a + c v_b
                    cj, sj = c[j], s[j]
                    a = plane[st, 0]
                    if a == 1:
                        y, z = cj * y - sj * z, sj * y + cj * z
                    elif a == 2:
                        z, x = cj * z - sj * x, sj * z + cj * x
                    else:
                        x, y = cj * x - sj * y, sj * x + cj * y
                x += origin[st, 0]
                y += origin[st, 1]
                z += origin[st, 2]
                if st == torso_step:          # the point in the torso frame
                    i = nw + 3 * p
                    dk[i] = x - K_hat[tm, i]
                    dk[i + 1] = y - K_hat[tm, i + 1]
                    dk[i + 2] = z - K_hat[tm, i + 2]
            if nw > 0:
                dk[3 * p] = x - K_hat[tm, 3 * p]
                dk[3 * p + 1] = y - K_hat[tm, 3 * p + 1]
                dk[3 * p + 2] = z - K_hat[tm, 3 * p + 2]
        hl = 0.0                              # c + 2 gᵀΔ + ΔᵀAΔ (landmark_quadratic)
        for i in range(n):
            acc = 0.5 * A[tm, i, i] * dk[i] + 2.0 * g[tm, i]
            for k in range(i + 1, n):
                acc += A[tm, i, k] * dk[k]
            hl += acc * dk[i]
        h += c_l[tm] + 2.0 * hl
    return h if h > 0.0 else 0.0


@njit(cache=True, nogil=True)
def h_sum(Q, t, hand_points, joint, plane, origin, torso_step, mean_j, W_j, A, K_hat, g, c_l):  # pragma: no cover (compiled)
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
        The chain walk of :func:`dgmp.world.robot.point_chain`.
    torso_step : int
        The walk step after which a walked point is in the torso frame
        (``dgmp.world.robot.walk_steps("torso") - 1``), or -1 without a torso landmark.
    mean_j : ndarray, shape (T, 6)
        Joint means θ̂_t, radians.
    W_j : ndarray, shape (T, 6, 6)
        Joint-block weights, symmetric.
    A, K_hat, g, c_l
        The landmark terms as one quadratic per slot in Δ = [K(θ) - K̂_t, K_torso(θ) - x̂_t^torso]
        (n = 3P per part present): the scene landmarks' (:func:`landmark_quadratic`), then the
        torso's (A its weight, g 0); (T, 0, 0), (T, 0), (T, 0), (T,) without landmarks.

    Returns
    -------
    ndarray, shape (N,)
        H, clipped at 0 from below (rounding of a positive semi-definite form).
    """
    n, D = Q.shape
    out = np.empty(n)
    r, c, s = np.empty(D), np.empty(D), np.empty(D)
    dk = np.empty(A.shape[1])
    for m in range(n):
        for i in range(D):
            c[i] = np.cos(Q[m, i])
            s[i] = np.sin(Q[m, i])
        out[m] = _h(Q[m], t[m], c, s, hand_points, joint, plane, origin, torso_step, mean_j, W_j,
                    A, K_hat, g, c_l, r, dk)
    return out


@njit(cache=True, nogil=True, inline="always")
def _edge_block(lo, hi, X1, X2, i1, i2, t1, t2, add, last, last_t, hand_points, joint, plane,
                origin, torso_step, mean_j, W_j, A, K_hat, g, c_l, out):  # pragma: no cover (compiled)
    """out[e] for the edges lo <= e < hi, from X1[i1[e]] to X2[i2[e]] (see :func:`edge_sums`)."""
    D = X1.shape[1]
    q = np.empty(D)
    r, c, s = np.empty(D), np.empty(D), np.empty(D)
    cd, sd = np.empty(D), np.empty(D)
    dk = np.empty(A.shape[1])
    known = last.shape[0] > 0
    for e in range(lo, hi):
        a, b = i1[e], i2[e]
        dt = t2[e] - t1[e]
        n = dt if dt > 0 else 1
        at_end = known and last_t[b] == t2[e]  # the last term, H(x2, t2) + add, is given
        acc = 0.0
        for j in range(1, n if at_end else n + 1):
            frac = j / dt if dt > 0 else 1.0
            for i in range(D):
                q[i] = X1[a, i] + frac * (X2[b, i] - X1[a, i])
            if j == 1 or n < 3:
                for i in range(D):
                    c[i] = np.cos(q[i])
                    s[i] = np.sin(q[i])
                if n >= 3:                    # the rotation by δ = (x2 - x1) / dt
                    for i in range(D):
                        step = (X2[b, i] - X1[a, i]) / dt
                        cd[i] = np.cos(step)
                        sd[i] = np.sin(step)
            else:
                for i in range(D):
                    ci = c[i] * cd[i] - s[i] * sd[i]
                    s[i] = s[i] * cd[i] + c[i] * sd[i]
                    c[i] = ci
            acc += _h(q, t1[e] + (j if dt > 0 else 0), c, s, hand_points, joint, plane, origin,
                      torso_step, mean_j, W_j, A, K_hat, g, c_l, r, dk) + add
        if at_end:
            acc += last[b]
        out[e] = acc


@njit(cache=True, nogil=True, parallel=True)
def edge_sums(X1, X2, i1, i2, t1, t2, add, last, last_t, hand_points, joint, plane, origin,
              torso_step, mean_j, W_j, A, K_hat, g, c_l):  # pragma: no cover (compiled)
    """Σ (H + add) over the interpolated terms of many edges (the edge cost of Sec. 3.2.2).

    Edge e with t2 > t1 has the terms ``x1 + (j / (t2 - t1)) (x2 - x1)`` at slot t1 + j,
    j = 1 .. t2 - t1; with t2 == t1 the one term ``x1 + 1.0 (x2 - x1)`` at slot t1: the points
    of :func:`dgmp.problem.edge_terms`, computed the same way, without storing them. The
    sines and cosines of an edge's third and later terms come by rotation from the first's
    (the terms' angles are in arithmetic progression; rounding grows by about 1e-16 a term).
    Blocks of edges run on numba's threads; each edge's sum is the same for any thread count.

    Parameters
    ----------
    X1, X2 : ndarray, shape (N1, 6), (N2, 6)
        Configurations, radians.
    i1, i2 : ndarray of int64, shape (E,)
        Edge e runs from X1[i1[e]] to X2[i2[e]].
    t1, t2 : ndarray of int64, shape (E,)
        Its slots, t2 >= t1.
    add : float
        Added to every term (the cost floor).
    last, last_t : ndarray, shape (N2,) or (0,)
        ``last[k]`` = H(X2[k], last_t[k]) + add: the last term of every edge into row k whose
        t2 is ``last_t[k]`` (the term at x2 itself), taken as given; empty arrays: none.
    hand_points, joint, ..., c_l
        As for :func:`h_sum`.

    Returns
    -------
    ndarray, shape (E,)
    """
    E = i1.shape[0]
    out = np.empty(E)
    blocks = max(1, min(64, E // 256))
    for b in prange(blocks):
        _edge_block(b * E // blocks, (b + 1) * E // blocks, X1, X2, i1, i2, t1, t2, add, last,
                    last_t, hand_points, joint, plane, origin, torso_step, mean_j, W_j, A, K_hat,
                    g, c_l, out)
    return out


@njit(cache=True, nogil=True)
def joint_bound_sums(X1, X2, t1, t2, tau, S0, S1, S2, B0, B1, C0, floor):  # pragma: no cover (compiled)
    """:meth:`dgmp.planning.JointTermBound.edge_sum` per edge, from its prefix sums.

    Parameters
    ----------
    X1, X2 : ndarray, shape (E, 6)
    t1, t2 : ndarray of int64, shape (E,)
        Slots, t2 > t1.
    tau : ndarray, shape (T,)
        The centred slots.
    S0, S1, S2 : ndarray, shape (T + 1, 6, 6)
        Prefix sums of W_t, τ W_t, τ² W_t.
    B0, B1 : ndarray, shape (T + 1, 6)
        Prefix sums of W_t θ̂_t, τ W_t θ̂_t.
    C0 : ndarray, shape (T + 1,)
        Prefix sums of θ̂_tᵀ W_t θ̂_t.
    floor : float

    Returns
    -------
    ndarray, shape (E,)
    """
    E, D = X1.shape
    out = np.empty(E)
    for e in range(E):
        lo, hi = t1[e] + 1, t2[e] + 1
        dt = float(t2[e] - t1[e])
        c = tau[t1[e]]
        val = C0[hi] - C0[lo]
        for i in range(D):
            x, d = X1[e, i], X2[e, i] - X1[e, i]
            b0 = B0[hi, i] - B0[lo, i]
            g1 = (B1[hi, i] - B1[lo, i] - c * b0) / dt
            val += -2.0 * x * b0 - 2.0 * d * g1
            for j in range(D):
                s0 = S0[hi, i, j] - S0[lo, i, j]
                s1 = S1[hi, i, j] - S1[lo, i, j]
                s2 = S2[hi, i, j] - S2[lo, i, j]
                f1 = (s1 - c * s0) / dt
                f2 = (s2 - 2.0 * c * s1 + c * c * s0) / (dt * dt)
                xj, dj = X1[e, j], X2[e, j] - X1[e, j]
                val += x * s0 * xj + 2.0 * d * f1 * xj + d * f2 * dj
        out[e] = (val if val > 0.0 else 0.0) + floor * dt
    return out


@njit(cache=True, nogil=True, inline="always")
def _linearize(q, tm, c, s, hand_points, joint, plane, origin, torso_step, mean_j, W_j, A, K_hat,
               g, c_l, GN, grad, r, v, dv, dk, Jk, AJ):  # pragma: no cover (compiled)
    """H(q, tm), returned, with its Gauss-Newton matrix written to GN (D, D) and half its
    gradient to grad (D,) (see :func:`gauss_newton`); c, s (D,) are the cosines and sines of
    q; r (D,), v (3,), dv (D, 3), dk (n,), Jk and AJ (n, D) are scratch (Δ as in :func:`_h`)."""
    D = q.shape[0]
    P = hand_points.shape[0]
    n = A.shape[1]
    nw = n - 3 * P if torso_step >= 0 else n
    S = joint.shape[0]
    for i in range(D):
        r[i] = q[i] - mean_j[tm, i]
    hm = 0.0
    for i in range(D):
        acc = 0.0
        for k in range(D):
            GN[i, k] = W_j[tm, i, k]
            acc += W_j[tm, i, k] * r[k]
        grad[i] = acc
        hm += acc * r[i]
    if n > 0:
        for p in range(P):                    # K(θ) and ∂K/∂θ, walked back from the hand
            for a in range(3):
                v[a] = hand_points[p, a]
            dv[:, :] = 0.0
            for st in range(S):
                j = joint[st]
                if j >= 0:
                    ia, ib = plane[st, 0], plane[st, 1]
                    cj, sj = c[j], s[j]
                    va, vb = v[ia], v[ib]
                    v[ia], v[ib] = cj * va - sj * vb, sj * va + cj * vb
                    for k in range(D):        # derivatives of the joints nearer the hand
                        da, db = dv[k, ia], dv[k, ib]
                        dv[k, ia], dv[k, ib] = cj * da - sj * db, sj * da + cj * db
                    dv[j, ia], dv[j, ib] = -v[ib], v[ia]
                for a in range(3):
                    v[a] += origin[st, a]
                if st == torso_step:          # torso frame: the hip's derivative not yet taken
                    for a in range(3):
                        i = nw + 3 * p + a
                        dk[i] = v[a] - K_hat[tm, i]
                        for k in range(D):
                            Jk[i, k] = dv[k, a]
            if nw > 0:
                for a in range(3):
                    dk[3 * p + a] = v[a] - K_hat[tm, 3 * p + a]
                    for k in range(D):
                        Jk[3 * p + a, k] = dv[k, a]
        hl = 0.0
        for i in range(n):                    # A Δ + g: half the gradient in K
            acc = g[tm, i]
            for k in range(n):
                acc += A[tm, i, k] * dk[k]
            hl += (acc + g[tm, i]) * dk[i]
            for k in range(D):
                AJ[i, k] = 0.0
            for l in range(n):
                a_il = A[tm, i, l]
                for k in range(D):
                    AJ[i, k] += a_il * Jk[l, k]
            for k in range(D):
                grad[k] += Jk[i, k] * acc
        for i in range(D):
            for k in range(D):
                acc = 0.0
                for l in range(n):
                    acc += Jk[l, i] * AJ[l, k]
                GN[i, k] += acc
        hm += c_l[tm] + hl
    return hm


@njit(cache=True, nogil=True)
def gauss_newton(Q, t, hand_points, joint, plane, origin, torso_step, mean_j, W_j, A, K_hat, g,
                 c_l):  # pragma: no cover (compiled)
    """H with its Gauss-Newton matrix and gradient, for each configuration (the guiding path's
    Levenberg-Marquardt steps, :mod:`dgmp.planning.guide`).

    H = rᵀ W_j r + c + 2 gᵀΔ + Δᵀ A Δ (:func:`landmark_quadratic`), with r = θ - θ̂_t and Δ = K(θ) -
    K̂_t; with J = ∂K/∂θ (3P, 6), the Gauss-Newton matrix is W_j + Jᵀ A J and half the gradient W_j
    r + Jᵀ (g + A Δ): the values of Σ_k J_kᵀ W_k J_k and Σ_k J_kᵀ W_k r_k over the blocks of
    :meth:`dgmp.learning.model.CostMetric.linearize`, to rounding. J is carried along the chain
    walk: a joint's rotation turns the derivatives already taken, and its own derivative is the
    rotated point turned by 90 degrees in the joint's plane.

    Parameters
    ----------
    Q, t, hand_points, ..., c_l
        As for :func:`h_sum`.

    Returns
    -------
    GN : ndarray, shape (N, 6, 6)
        Gauss-Newton matrix (half the Gauss-Newton Hessian), symmetric.
    grad : ndarray, shape (N, 6)
        Half the gradient of H, per radian.
    h : ndarray, shape (N,)
        H, not clipped.
    """
    N, D = Q.shape
    n = A.shape[1]
    GN = np.empty((N, D, D))
    grad = np.empty((N, D))
    h = np.empty(N)
    r, v, dv = np.empty(D), np.empty(3), np.empty((D, 3))
    dk, Jk, AJ = np.empty(n), np.empty((n, D)), np.empty((n, D))
    c, s = np.empty(D), np.empty(D)
    for m in range(N):
        for i in range(D):
            c[i] = np.cos(Q[m, i])
            s[i] = np.sin(Q[m, i])
        h[m] = _linearize(Q[m], t[m], c, s, hand_points, joint, plane, origin, torso_step, mean_j,
                          W_j, A, K_hat, g, c_l, GN[m], grad[m], r, v, dv, dk, Jk, AJ)
    return GN, grad, h
