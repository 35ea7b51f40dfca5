"""The guiding path: argmin over θ of H(θ, t) under the joint limits, for each t (Sec. 3.2.2).

"For the guiding path, we ignore obstacles and compute the robot configuration (i.e. the joint
angles) that minimizes the cost metric at each t" (Sec. 3.2.2). The paper does this with
Lagrange optimisation under the robot's kinematic constraints, after Calinon et al.; here the
constraints are the joint limits, a box, and the T problems are independent, so they are solved
all at once.

Method
------
H is a weighted sum of squared residuals, ``H = Σ_k r_kᵀ W_k r_k`` (joint angles, and the tool
points in each landmark frame), so each slot is a small bounded nonlinear least-squares problem.
Every slot takes *projected Levenberg-Marquardt* steps (:func:`lm_iterations_numpy`, all slots
in one NumPy batch; with ``H.engine == "fast"`` and no user terms the same rules run compiled,
one loop per slot, :func:`dgmp.fast.guide.lm_iterations`):

1. linearise, ``A = Σ_k J_kᵀ W_k J_k`` (Gauss-Newton Hessian / 2) and ``g = Σ_k J_kᵀ W_k r_k``
   (gradient / 2), with J the analytic FK Jacobian: the blocks of :meth:`CostMetric.linearize`
   (the reference engine), or :func:`dgmp.fast.cost.gauss_newton`, equal to them to rounding,
   plus the blocks of the metric's user terms (the fast engine);
2. the *active set*: joints on a limit whose gradient pushes them further out are held fixed
   (their rows and columns of A are replaced by the identity, their g entries zeroed), the
   projected-Newton rule of Bertsekas (1982);
3. solve ``(A_f + μ diag A_f) δ = -g_f`` per slot, project ``θ + δ`` onto the limits, keep it
   only if it lowers H; μ falls by 3 after a success and rises by 4 after a failure;
4. a slot is finished when the decrease a full Gauss-Newton step predicts, ``g_fᵀ A_f⁻¹ g_f``,
   falls below ``tol`` times its cost, or its damping saturates.

Steps are only ever accepted when they lower H, and the iteration starts from the mean
demonstrated joint angles θ̂_t (clipped to the limits, already in the valley of H), so every
slot ends with H(guide_t, t) <= H(θ̂_t, t). Slots where the damping saturates before the
predicted decrease is small, or that reach ``max_iter`` (rare: a limit entered along a curved
valley), are finished by L-BFGS-B on the bounded problem, keeping the result only where it is
better. Obstacles are ignored: MC-RRM repairs the
parts of this path that collide.

References
----------
Ye, G. and Alterovitz, R., "Demonstration-Guided Motion Planning", Sec. 3.2.2.
Bertsekas, D. P. (1982), "Projected Newton methods for optimization problems with simple
constraints", SIAM J. Control Optim. 20(2).
Calinon, S., Guenter, F. and Billard, A. (2007), "On learning, representing, and generalizing a
task in a humanoid robot", IEEE Trans. SMC-B 37(2).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from dgmp.fast import cost as fastcost, guide as fastguide
from dgmp.world import robot

__all__ = ["guiding_path", "projected_gradient"]

_MU0, _MU_MIN, _MU_MAX = 1e-3, 1e-12, 1e10
_EPS = 1e-10                    # a joint this close to a limit is on it (the active set)


def _gauss_newton(H, x: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A = Σ JᵀWJ`` (N, 6, 6) and ``g = Σ JᵀWr`` (N, 6) at configurations x (N, 6), t (N,):
    :func:`_gauss_newton_numpy` for the reference engine; else compiled
    (:func:`dgmp.fast.cost.gauss_newton`, one quadratic for all landmarks) plus the blocks of the
    metric's user terms."""
    if H.engine == "reference":
        return _gauss_newton_numpy(H, x, t)
    t = np.asarray(t).astype(np.int64)
    A, g, _ = fastcost.gauss_newton(np.ascontiguousarray(x, dtype=float), t, *H._kernel_args())
    for r, J in H._user_blocks(np.asarray(x, dtype=float), t):            # weight 1
        A = A + np.einsum("nij,nik->njk", J, J)
        g = g + np.einsum("nij,ni->nj", J, r)
    return A, g


def _gauss_newton_numpy(H, x: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_gauss_newton` from the blocks of :meth:`CostMetric.linearize` (the reference
    engine's)."""
    n, d = x.shape
    A = np.zeros((n, d, d))
    g = np.zeros((n, d))
    for (r, J), W in zip(H.linearize(x, t), H.block_weights):
        WJ = np.einsum("nij,njk->nik", W[t], J)
        A += np.einsum("nij,nik->njk", J, WJ)
        g += np.einsum("nij,ni->nj", WJ, r)
    return A, g


def lm_step(H, x: np.ndarray, t: np.ndarray, mu: np.ndarray):
    """One projected Levenberg-Marquardt trial per configuration (steps 1-3 of the module docstring).

    Parameters
    ----------
    H : CostMetric
    x : ndarray, shape (N, 6)
        Configurations within the joint limits, radians.
    t : ndarray of int, shape (N,)
    mu : ndarray, shape (N,)
        Damping of each.

    Returns
    -------
    trial : ndarray, shape (N, 6)
        x + δ projected onto the limits (not yet compared with x).
    Af : ndarray, shape (N, 6, 6)
        Gauss-Newton matrix with the active joints replaced by the identity.
    gf : ndarray, shape (N, 6)
        Gradient / 2 with the active joints zeroed.
    """
    d = x.shape[1]
    eye = np.eye(d)
    A, g = _gauss_newton(H, x, t)
    free = ~_fixed(x, g)                                          # active set (projected Newton)
    Af = A * (free[:, :, None] & free[:, None, :]) + (~free)[:, :, None] * eye
    gf = np.where(free, g, 0.0)
    damp = mu[:, None, None] * (np.einsum("nii->ni", Af)[:, :, None] * eye + 1e-12 * eye)
    step = -np.linalg.solve(Af + damp, gf[..., None])[..., 0]      # (A + μ diag A) δ = -g
    return np.clip(x + step, robot.LOWER, robot.UPPER), Af, gf


def _fixed(x: np.ndarray, g: np.ndarray, eps: float = _EPS) -> np.ndarray:
    """Joints held at a limit: on the bound with the descent direction pointing outside."""
    return ((x <= robot.LOWER + eps) & (g > 0)) | ((x >= robot.UPPER - eps) & (g < 0))


def projected_gradient(H, Q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Gradient of H with the components that push a joint beyond its limit removed.

    Zero exactly at a first-order (KKT) point of ``min H(θ, t)`` subject to the joint limits.

    Parameters
    ----------
    H : CostMetric
    Q : ndarray, shape (N, 6)
        Configurations within the limits, radians.
    t : ndarray of int, shape (N,)

    Returns
    -------
    ndarray, shape (N, 6)
        Per radian.
    """
    Q = np.asarray(Q, float)
    t = np.broadcast_to(np.asarray(t, int), (len(Q),))
    _, grad = H.value_and_gradient(Q, t)
    return np.where(_fixed(Q, grad), 0.0, grad)


def guiding_path(H, start: np.ndarray | None = None, max_iter: int = 100,
                 tol: float = 1e-9) -> np.ndarray:
    """Configurations minimising the cost metric at every aligned time slot (Sec. 3.2.2).

    Parameters
    ----------
    H : CostMetric
        The learned cost metric for the execution scene (``model.TaskModel.cost(scene)``).
        Its engine decides how the iterations run: compiled
        (:func:`dgmp.fast.guide.lm_iterations`) for ``"fast"`` without user terms, else the
        NumPy batch :func:`lm_iterations_numpy` (for the fast engine with user terms, its H
        and Gauss-Newton matrices are still the compiled ones plus the user terms'). The two
        end within 1e-7 rad of each other (``tests/test_guide.py``; 1e-8 rad on the committed
        sugar model, ``tests/test_engines.py``).
    start : ndarray, shape (T, 6), optional
        Initial guess, radians; default the mean demonstrated joint angles θ̂_t. Clipped to the
        joint limits.
    max_iter : int
        Levenberg-Marquardt iterations at most.
    tol : float
        A slot is finished when the decrease the Gauss-Newton model predicts for its next step
        is below ``tol`` times its current cost (or 1e-12 in absolute terms).

    Returns
    -------
    ndarray, shape (T, 6)
        The guiding path, radians, within the joint limits; ``H(path[t], t) <= H(start[t], t)``
        for every t.
    """
    T = H.T
    d = len(robot.JOINT_NAMES)
    x = H.model.joint_mean if start is None else np.asarray(start, float)
    if x.shape != (T, d):
        raise ValueError(f"start: expected shape ({T}, {d}), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("start: contains NaN or infinite values")
    if int(max_iter) != max_iter or max_iter < 0:
        raise ValueError(f"max_iter: expected a non-negative integer, got {max_iter!r}")
    if not (np.isfinite(tol) and tol >= 0):
        raise ValueError(f"tol: expected a finite number >= 0, got {tol!r}")
    x = np.clip(x, robot.LOWER, robot.UPPER)
    if H.engine == "fast" and not H.user_terms:
        x, _, stalled = fastguide.lm_iterations(
            np.ascontiguousarray(x), np.arange(T, dtype=np.int64), robot.LOWER, robot.UPPER,
            int(max_iter), float(tol), _MU0, _MU_MIN, _MU_MAX, _EPS, *H._kernel_args())
    else:
        x, _, stalled = lm_iterations_numpy(H, x, max_iter, tol)
    return _polish(H, x, np.flatnonzero(stalled)) if stalled.any() else x


def lm_iterations_numpy(H, x: np.ndarray, max_iter: int = 100,
                        tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The iterations of :func:`guiding_path` in NumPy, all slots in one batch (the reference
    of the compiled :func:`dgmp.fast.guide.lm_iterations`, which returns the same). H and the
    Gauss-Newton blocks (:func:`_gauss_newton`) follow ``H.engine``.

    Parameters
    ----------
    H : CostMetric
    x : ndarray, shape (T, 6)
        Start, within the joint limits, radians.
    max_iter, tol
        As for :func:`guiding_path`.

    Returns
    -------
    x : ndarray, shape (T, 6)
    cost : ndarray, shape (T,)
    stalled : ndarray of bool, shape (T,)
        Slots left for :func:`_polish`.
    """
    T = len(x)
    t_all = np.arange(T)
    x = np.array(x, float)
    cost = H(x, t_all)
    mu = np.full(T, _MU0)
    running = np.ones(T, bool)
    stalled = np.zeros(T, bool)
    for _ in range(int(max_iter)):
        idx = np.flatnonzero(running)
        if idx.size == 0:
            break
        xi, ti = x[idx], t_all[idx]
        trial, Af, gf = lm_step(H, xi, ti, mu[idx])
        new = H(trial, ti)
        better = new < cost[idx]
        x[idx[better]] = trial[better]
        cost[idx[better]] = new[better]
        mu[idx] = np.where(better, np.maximum(mu[idx] / 3.0, _MU_MIN),
                           np.minimum(mu[idx] * 4.0, _MU_MAX))
        # decrease a full Gauss-Newton step would bring, H(x) - min_δ model = gᵀ A⁻¹ g
        # (independent of the damping, so a heavily damped slot is not mistaken for converged)
        predicted = np.einsum("ni,ni->n", gf, np.linalg.solve(Af, gf[..., None])[..., 0])
        converged = predicted <= np.maximum(tol * cost[idx], 1e-12)
        running[idx[converged | (mu[idx] >= _MU_MAX)]] = False
        stalled[idx[~converged & (mu[idx] >= _MU_MAX)]] = True
    return x, cost, stalled | running                             # max_iter reached: stalled


def _polish(H, x: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Finish slots ``idx`` (where Levenberg-Marquardt stalled) with bounded L-BFGS-B.

    The slots' problems are independent; they are solved as one problem whose objective is
    their sum. A slot takes the result only where it lowers H.
    """
    lo, hi = robot.LOWER, robot.UPPER
    sub_t = idx
    value = H(x[idx], sub_t)
    scale = max(float(value.sum()), 1e-12)

    def fun(v):
        val, gr = H.value_and_gradient(v.reshape(len(idx), -1), sub_t)
        return val.sum() / scale, gr.ravel() / scale

    bounds = np.column_stack([np.tile(lo, len(idx)), np.tile(hi, len(idx))])
    res = minimize(fun, x[idx].ravel(), jac=True, method="L-BFGS-B", bounds=bounds,
                   options={"maxiter": 1000, "ftol": 1e-15, "gtol": 1e-12})
    out = x.copy()
    cand = np.clip(res.x.reshape(len(idx), -1), lo, hi)
    keep = H(cand, sub_t) < value
    out[idx[keep]] = cand[keep]
    return out
