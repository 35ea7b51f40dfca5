"""Compiled Levenberg-Marquardt iterations of the guiding path (:mod:`dgmp.planning.guide`).

The T slots of the guiding path are independent bounded least-squares problems of six variables. In
NumPy each iteration is a few dozen array operations over the running slots (linearisation, active
set, two batched 6 x 6 solves, the trial's H), so a path of 750 slots costs tens of milliseconds in
overhead; here each slot runs its own loop, compiled, the slots spread over numba's threads. The
rules are those of the :mod:`dgmp.planning.guide` docstring, slot by slot: the same iterates up to
rounding (``tests/test_guide.py`` compares them with the NumPy iteration,
:func:`dgmp.planning.guide.lm_iterations_numpy`).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from dgmp.fast.cost import _h, _linearize


@njit(cache=True, nogil=True, inline="always")
def _solve(M, b, x):  # pragma: no cover (compiled)
    """x = M⁻¹ b for a small square M (D, D) by Gaussian elimination with partial pivoting
    (M and b are overwritten); False when M is singular."""
    D = b.shape[0]
    for c in range(D):
        p = c
        for i in range(c + 1, D):
            if abs(M[i, c]) > abs(M[p, c]):
                p = i
        if M[p, c] == 0.0:
            return False
        if p != c:
            for k in range(D):
                M[c, k], M[p, k] = M[p, k], M[c, k]
            b[c], b[p] = b[p], b[c]
        for i in range(c + 1, D):
            f = M[i, c] / M[c, c]
            for k in range(c, D):
                M[i, k] -= f * M[c, k]
            b[i] -= f * b[c]
    for c in range(D - 1, -1, -1):
        acc = b[c]
        for k in range(c + 1, D):
            acc -= M[c, k] * x[k]
        x[c] = acc / M[c, c]
    return True


@njit(cache=True, nogil=True, parallel=True)
def lm_iterations(X, t, lower, upper, max_iter, tol, mu0, mu_min, mu_max, eps, hand_points,
                  joint, plane, origin, torso_step, mean_j, W_j, A, K_hat, g,
                  c_l):  # pragma: no cover (compiled)
    """Projected Levenberg-Marquardt on each slot (steps 1-4 of the :mod:`dgmp.planning.guide` docstring).

    Parameters
    ----------
    X : ndarray, shape (N, 6)
        Start of each slot, within the limits, radians.
    t : ndarray of int64, shape (N,)
    lower, upper : ndarray, shape (6,)
        Joint limits, radians.
    max_iter : int
    tol : float
        Convergence: the decrease a full Gauss-Newton step predicts is at most
        ``max(tol * H, 1e-12)``.
    mu0, mu_min, mu_max : float
        Initial, smallest and largest damping.
    eps : float
        A joint within eps of a limit is on it (for the active set).
    hand_points, ..., c_l
        As for :func:`dgmp.fast.cost.h_sum`.

    Returns
    -------
    X : ndarray, shape (N, 6)
        The last accepted iterate of each slot.
    cost : ndarray, shape (N,)
        H there.
    stalled : ndarray of bool, shape (N,)
        Slots that ended unconverged: damping saturated, or ``max_iter`` reached.
    """
    N, D = X.shape
    n = A.shape[1]
    Xo = X.copy()
    cost = np.empty(N)
    stalled = np.ones(N, np.bool_)           # until a slot converges
    for m in prange(N):
        x = Xo[m]
        tm = t[m]
        GN, grad, M = np.empty((D, D)), np.empty(D), np.empty((D, D))
        b, step, trial = np.empty(D), np.empty(D), np.empty(D)
        r, v, dv = np.empty(D), np.empty(3), np.empty((D, 3))
        dk, Jk, AJ = np.empty(n), np.empty((n, D)), np.empty((n, D))
        c, s = np.empty(D), np.empty(D)
        free = np.empty(D, np.bool_)
        for i in range(D):
            c[i] = np.cos(x[i])
            s[i] = np.sin(x[i])
        h = _h(x, tm, c, s, hand_points, joint, plane, origin, torso_step, mean_j, W_j, A, K_hat,
               g, c_l, r, dk)
        mu = mu0
        fresh = True                          # c, s are of x (else of a refused trial)
        for it in range(max_iter):
            if not fresh:
                for i in range(D):
                    c[i] = np.cos(x[i])
                    s[i] = np.sin(x[i])
            _linearize(x, tm, c, s, hand_points, joint, plane, origin, torso_step, mean_j, W_j, A,
                       K_hat, g, c_l, GN, grad, r, v, dv, dk, Jk, AJ)
            for i in range(D):                # the active set (projected Newton)
                free[i] = not ((x[i] <= lower[i] + eps and grad[i] > 0.0)
                               or (x[i] >= upper[i] - eps and grad[i] < 0.0))
            for i in range(D):                # A_f: fixed rows and columns -> identity
                for k in range(D):
                    GN[i, k] = GN[i, k] if (free[i] and free[k]) else (1.0 if i == k else 0.0)
                if not free[i]:
                    grad[i] = 0.0
            for i in range(D):                # (A_f + μ diag A_f) δ = -g_f
                for k in range(D):
                    M[i, k] = GN[i, k]
                M[i, i] += mu * (GN[i, i] + 1e-12)
                b[i] = -grad[i]
            ok = _solve(M, b, step)
            for i in range(D):
                trial[i] = min(max(x[i] + step[i], lower[i]), upper[i]) if ok else x[i]
                c[i] = np.cos(trial[i])
                s[i] = np.sin(trial[i])
            new = _h(trial, tm, c, s, hand_points, joint, plane, origin, torso_step, mean_j, W_j,
                     A, K_hat, g, c_l, r, dk)
            fresh = new < h
            if fresh:
                for i in range(D):
                    x[i] = trial[i]
                h = new
                mu = max(mu / 3.0, mu_min)
            else:
                mu = min(mu * 4.0, mu_max)
            for i in range(D):                # predicted decrease g_fᵀ A_f⁻¹ g_f
                for k in range(D):
                    M[i, k] = GN[i, k]
                b[i] = grad[i]
            if _solve(M, b, step):
                predicted = 0.0
                for i in range(D):
                    predicted += grad[i] * step[i]
            else:
                predicted = np.inf
            converged = predicted <= max(tol * h, 1e-12)
            if converged or mu >= mu_max:
                stalled[m] = not converged
                break
        cost[m] = h
    return Xo, cost, stalled
