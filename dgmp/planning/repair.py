"""Repairing the guiding path around the obstacles: a collision-free guide for MC-RRM (ours).

The paper's guiding path ignores obstacles (Sec. 3.2.2); MC-RRM keeps its free guide points as
components and must *find* a way through every colliding stretch by sampling the Gaussian
mixture around the guide and aligning each new node with its nearest guide point, k(x). Where
the obstacle blocks a long stretch that passes near other parts of the task (the tall canister
standing beside the cup blocks the forearm for the whole carry, pour and unroll of some sugar
cases), the sampled nodes near the obstacle take slots of other phases and the roadmap's
cheapest path skips part of the task: after 100,000 samples such plans cost 1.8-3.7 million
and pour next to the cup. Yet the learned cost is low just beside the obstacle: a descent on
H that never enters collision finds configurations costing about 10 at the pour slots of such
a case, against 12,000 on the plan.

:func:`repair_guide` replaces each colliding guide point by a collision-free configuration of
low H at the same slot, so that MC-RRM starts from a guide that is free (or nearly so) and
keeps the paper's machinery for what remains:

1. **Anchors.** Every ``every``-th colliding slot draws ``seeds`` configurations from N(guide_t, s ·
   Σ_t) for s in ``scales`` (Σ_t the joint covariance the planner samples from), keeps the free
   ones, and runs a *feasible-descent* Levenberg-Marquardt on H(·, t): the projected steps of
   :func:`dgmp.planning.guide.guiding_path`, accepted only when they lower H and both
   the new configuration and the straight segment to it are free, here with the obstacles
   grown by ``clearance`` (1 cm): a descent toward the colliding guide ends on the obstacle,
   and minima touching it at neighbouring slots are seldom joined by a free segment. Up to
   ``keep`` distinct local minima (more than ``distinct`` rad apart) are kept per anchor.
2. **Fill.** Every colliding slot starts from the minima of its two neighbouring anchors and
   descends the same way, giving a few candidates per slot; and *tracks* run through each
   stretch from the free guide point on either side, slot by slot, each slot descending from
   the previous slot's result (connected by construction, though possibly costly).
3. **Plausibility.** A candidate whose H exceeds the colliding guide point's by more than
   ``max_excess`` (default 4 D, D the feature dimension) is dropped: a chain through such
   points would become a free component of implausible cost that the roadmap starts from
   and seldom leaves (on sugar-23 the continuation tracks climb to H = 8,000-10,000 per
   slot, a chain of cost 1.6 million). A slot left without candidates keeps its colliding guide point.
4. **Chain.** A Viterbi pass over the colliding stretch, from the free guide point before it to
   the one after it, picks one candidate per slot minimising Σ H + ``smooth`` · |Δθ|² plus
   ``break_cost`` for each step whose straight segment is not free. The chosen chain replaces
   the stretch. Steps that are not free (*breaks*), and the slots without candidates, split
   the repaired guide into components, and MC-RRM bridges them.

The result is a path (T, 6) on the same time axis; it jumps at its breaks, so the time rule
``"parent"`` keeps measuring progress by the arc length of the unrepaired guide
(:func:`dgmp.planning.repaired_problem`; with the repaired guide's own arc length a jump wider
than the window walls the start off from the goal). MC-RRM then joins adjacent free points into
components as usual; when the chain is unbroken and plausible the planner returns it at once
(Sec. 3.2.1's free-guide case, here only below the stopping threshold of ``dgmp.planning``).
The cost metric is unchanged. Every random step takes a seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dgmp.planning import guide as _guide
from dgmp.world import robot

__all__ = ["RepairOptions", "repair_guide", "feasible_descent"]


@dataclass(frozen=True)
class RepairOptions:
    """Settings of :func:`repair_guide` (module docstring).

    Attributes
    ----------
    every : int
        Spacing of the anchor slots among the colliding ones, >= 1.
    seeds : int
        Seeds drawn per anchor, split evenly over ``scales``.
    scales : tuple of float
        Covariance scales of the seeds, > 0.
    iters : int
        Feasible-descent iterations at the anchors (half of them when filling).
    keep : int
        Local minima kept per anchor.
    distinct : float
        Two minima closer than this (max-norm, radians) count as one.
    smooth : float
        Weight of |Δθ|² (rad²) between consecutive chain points, in units of H.
    break_cost : float
        Cost of a chain step whose segment is not free.
    edge_step : float
        Resolution of the segment checks, radians.
    clearance : float
        The anchor and fill descents keep this far from the obstacles, metres (module
        docstring, step 1; :meth:`dgmp.world.collision.Checker.with_obstacle_pad`); 0 turns it off.
        The chain's segments are checked against the real obstacles.
    max_excess : float, optional
        Candidates whose H exceeds the colliding guide point's by more than this never enter
        the chain (module docstring, step 3). Default 4 D, four times the expected H of a
        demonstrated configuration (D the feature dimension of the model, 24 for the sugar task).
    """

    every: int = 10
    seeds: int = 96
    scales: tuple = (1.0, 4.0, 16.0, 64.0)
    iters: int = 60
    keep: int = 6
    distinct: float = 0.05
    smooth: float = 100.0
    break_cost: float = 1e6
    edge_step: float = 0.02
    clearance: float = 0.01
    max_excess: float | None = None

    def __post_init__(self):
        for name in ("every", "seeds", "iters", "keep"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"{name}: expected an integer >= 1, got {v!r}")
        if not self.scales or any(not s > 0 for s in self.scales):
            raise ValueError(f"scales: expected positive numbers, got {self.scales!r}")
        for name in ("distinct", "smooth", "break_cost", "edge_step", "clearance"):
            if not getattr(self, name) >= 0 or (name == "edge_step" and not self.edge_step > 0):
                raise ValueError(f"{name}: must be >= 0 (edge_step > 0), got {getattr(self, name)!r}")
        if self.max_excess is not None and not self.max_excess > 0:
            raise ValueError(f"max_excess: must be > 0 or None, got {self.max_excess!r}")


def feasible_descent(H, checker, X: np.ndarray, t: np.ndarray, iters: int = 60,
                     edge_step: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Lower H(·, t) from free configurations without entering collision.

    Projected Levenberg-Marquardt steps as in :func:`dgmp.planning.guide.guiding_path`, each
    accepted only when it lowers H and both the trial configuration and the straight segment to it
    are free under ``checker``; a rejected step raises the damping.

    Parameters
    ----------
    H : dgmp.learning.model.CostMetric
    checker : dgmp.world.collision.Checker
    X : ndarray, shape (N, 6)
        Collision-free starting configurations, radians, within the joint limits.
    t : ndarray of int, shape (N,)
        Slot of each.
    iters : int
        Iterations.
    edge_step : float
        Segment-check resolution, radians.

    Returns
    -------
    X : ndarray, shape (N, 6)
        Free configurations with H no higher than at the start.
    h : ndarray, shape (N,)
        Their H.
    """
    X = np.array(X, float)
    t = np.asarray(t, int)
    cost = H(X, t)
    mu = np.full(len(X), 1e-3)
    for _ in range(int(iters)):
        if len(X) == 0:
            break
        trial, _, _ = _guide.lm_step(H, X, t, mu)
        new = H(trial, t)
        better = new < cost
        idx = np.flatnonzero(better)
        if idx.size:
            ok = ~checker.in_collision(trial[idx])
            ok[ok] = checker.edge_free(X[idx[ok]], trial[idx[ok]], edge_step)
            better[idx[~ok]] = False
            idx = idx[ok]
            X[idx] = trial[idx]
            cost[idx] = new[idx]
        mu = np.where(better, np.maximum(mu / 3.0, 1e-12), np.minimum(mu * 4.0, 1e10))
    return X, cost


def _distinct(X: np.ndarray, h: np.ndarray, keep: int, tol: float) -> np.ndarray:
    """Indices of up to ``keep`` lowest-h rows of X, pairwise more than ``tol`` apart."""
    chosen = []
    for i in np.argsort(h):
        if all(np.abs(X[i] - X[j]).max() > tol for j in chosen):
            chosen.append(i)
            if len(chosen) == keep:
                break
    return np.array(chosen, int)


def _stretches(bad: np.ndarray) -> list[np.ndarray]:
    """Runs of consecutive slots in the sorted index array ``bad``."""
    if bad.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(bad) > 1) + 1
    return np.split(bad, cuts)


def _tracks(H, checker, guide, stretches, o):
    """Forward and backward continuation through every colliding stretch.

    The forward track of a stretch a..b starts at guide[a-1] and, for t = a..b, descends
    H(·, t) from the previous slot's result (feasible descent, ``o.iters // 4`` steps); the
    backward track does the same from guide[b+1] for t = b..a. All tracks advance together,
    one slot per round. Returns the configurations (N, 6), slots (N,) and H (N,) of every
    track point.
    """
    T = len(guide)
    starts, orders = [], []
    for s in stretches:
        if s[0] > 0:
            starts.append(guide[s[0] - 1]); orders.append(s)
        if s[-1] < T - 1:
            starts.append(guide[s[-1] + 1]); orders.append(s[::-1])
    if not starts:
        return np.zeros((0, guide.shape[1])), np.zeros(0, int), np.zeros(0)
    X = np.array(starts)
    outX, outt, outh = [], [], []
    for k in range(max(len(s) for s in orders)):
        live = np.array([k < len(s) for s in orders])
        idx = np.flatnonzero(live)
        t = np.array([orders[i][k] for i in idx])
        Xk, hk = feasible_descent(H, checker, X[idx], t, max(o.iters // 4, 1), o.edge_step)
        X[idx] = Xk
        outX.append(Xk); outt.append(t); outh.append(hk)
    return np.concatenate(outX), np.concatenate(outt), np.concatenate(outh)


def repair_guide(H, checker, guide: np.ndarray, cov_sqrt: np.ndarray,
                 rng: np.random.Generator | int | None = 0,
                 options: RepairOptions = RepairOptions()) -> tuple[np.ndarray, dict]:
    """Replace the colliding points of a guiding path by free configurations of low H.

    Parameters
    ----------
    H : dgmp.learning.model.CostMetric
        The cost metric of the execution scene.
    checker : dgmp.world.collision.Checker
        The scene's collision checker.
    guide : ndarray, shape (T, 6)
        The guiding path (:func:`dgmp.planning.guide.guiding_path`), radians.
    cov_sqrt : ndarray, shape (T, 6, 6)
        Square roots S_t of the joint covariances (Σ_t = S_t S_tᵀ) that seed the search.
    rng : numpy.random.Generator or int or None
        Random source of the seeds.
    options : RepairOptions

    Returns
    -------
    repaired : ndarray, shape (T, 6)
        The guide with its colliding stretches replaced (free points unchanged).
    info : dict
        ``colliding`` (slots that collided), ``still_colliding`` (slots left colliding: no free
        candidate, or an implausible one), ``breaks`` (chain steps whose segment is not free),
        ``cost`` (Σ_t H of the repaired path over t >= 1).
    """
    o = options
    guide = np.asarray(guide, float)
    T = len(guide)
    if guide.ndim != 2 or guide.shape[1] != len(robot.JOINT_NAMES):
        raise ValueError(f"guide: expected shape (T, 6), got {guide.shape}")
    if np.shape(cov_sqrt) != (T, guide.shape[1], guide.shape[1]):
        raise ValueError(f"cov_sqrt: expected shape ({T}, 6, 6), got {np.shape(cov_sqrt)}")
    rng = np.random.default_rng(rng)
    out = guide.copy()
    bad = np.flatnonzero(checker.in_collision(guide))
    info = {"colliding": bad, "still_colliding": np.zeros(0, int), "breaks": np.zeros(0, int)}
    if bad.size == 0:
        info["cost"] = float(H(out[1:], np.arange(1, T)).sum())
        return out, info
    stretches = _stretches(bad)
    padded = checker.with_obstacle_pad(o.clearance) if o.clearance else checker
    # 1. anchors: multi-scale seeds, feasible descent, distinct local minima
    anchors = np.unique(np.concatenate([s[::o.every] for s in stretches] +
                                       [s[-1:] for s in stretches]))
    per = max(o.seeds // len(o.scales), 1)
    scale = np.repeat(np.sqrt(np.asarray(o.scales, float)), per)
    z = rng.standard_normal((len(anchors), len(scale), guide.shape[1]))
    X = guide[anchors, None] + scale[None, :, None] * np.einsum("tij,tnj->tni", cov_sqrt[anchors], z)
    X = np.clip(X.reshape(-1, guide.shape[1]), robot.LOWER, robot.UPPER)
    tX = np.repeat(anchors, len(scale))
    free = ~padded.in_collision(X)
    X, h = feasible_descent(H, padded, X[free], tX[free], o.iters, o.edge_step)
    tX = tX[free]
    minima = {}
    for a in anchors:
        k = np.flatnonzero(tX == a)
        if k.size:
            minima[int(a)] = X[k[_distinct(X[k], h[k], o.keep, o.distinct)]]
    # 2. fill: each colliding slot starts from its neighbouring anchors' minima
    have = np.array(sorted(minima))
    cand_X, cand_t = [], []
    if have.size:
        for t in bad:
            j = np.searchsorted(have, t)
            for a in {int(have[max(j - 1, 0)]), int(have[min(j, have.size - 1)])}:
                cand_X.append(minima[a])
                cand_t.append(np.full(len(minima[a]), t))
    if cand_X:
        CX, Ct = np.concatenate(cand_X), np.concatenate(cand_t)
        ok = ~padded.in_collision(CX)
        CX, Ch = feasible_descent(H, padded, CX[ok], Ct[ok], max(o.iters // 2, 1), o.edge_step)
        Ct = Ct[ok]
    else:
        CX, Ch, Ct = np.zeros((0, guide.shape[1])), np.zeros(0), np.zeros(0, int)
    # 2b. tracks: from the free guide point beside each stretch, slot by slot into it, each
    # slot starting where the previous one ended (connected by construction, mostly)
    tracks_X, tracks_t, tracks_h = _tracks(H, checker, guide, stretches, o)
    n_minima = len(CX)
    CX, Ch, Ct = (np.concatenate([CX, tracks_X]), np.concatenate([Ch, tracks_h]),
                  np.concatenate([Ct, tracks_t]))
    is_track = np.arange(len(CX)) >= n_minima
    # 3. only plausible candidates enter the chain: one costing more than the guide point by
    # max_excess is dropped (a chain through an implausible region would become a free
    # component that the roadmap starts from and seldom leaves); a slot left without
    # candidates keeps its colliding guide point, a gap for MC-RRM to bridge
    excess = 4.0 * H.model.mean.shape[1] if o.max_excess is None else o.max_excess
    ceiling = np.full(T, np.inf)
    ceiling[bad] = H(guide[bad], bad) + excess
    plausible = Ch <= ceiling[Ct]
    # 4. chain each stretch by Viterbi between its free neighbours
    def step_cost(A, B):  # smoothness plus the price of a segment that is not free
        return (o.smooth * ((B - A) ** 2).sum(axis=1)
                + np.where(checker.edge_free(A, B, o.edge_step), 0.0, o.break_cost))

    still, breaks = [], []
    for stretch in stretches:
        layers = []
        for t in stretch:
            k = np.flatnonzero((Ct == t) & ~is_track & plausible)
            k = np.concatenate([k[_distinct(CX[k], Ch[k], o.keep, o.distinct)],
                                np.flatnonzero((Ct == t) & is_track & plausible)])  # tracks stay
            if k.size:
                layers.append((t, CX[k], Ch[k]))
            else:
                still.append(int(t))
        if not layers:
            continue
        prev_X = guide[stretch[0] - 1][None] if stretch[0] > 0 else None
        V = np.zeros(1) if prev_X is not None else None
        back = []
        for t, Xs, hs in layers:
            if prev_X is None:
                V, prev_X = hs.copy(), Xs
                back.append(np.zeros(len(Xs), int))
                continue
            ia, ib = np.meshgrid(np.arange(len(prev_X)), np.arange(len(Xs)), indexing="ij")
            step = step_cost(prev_X[ia.ravel()], Xs[ib.ravel()])
            total = V[:, None] + step.reshape(len(prev_X), len(Xs))
            back.append(np.argmin(total, axis=0))
            V = total.min(axis=0) + hs
            prev_X = Xs
        if stretch[-1] < T - 1:  # join the free guide point after the stretch
            V = V + step_cost(prev_X, np.repeat(guide[stretch[-1] + 1][None], len(prev_X), 0))
        j = int(np.argmin(V))
        for (t, Xs, _), b in zip(reversed(layers), reversed(back)):
            out[t] = Xs[j]
            j = int(b[j])
    for stretch in stretches:
        seg = np.arange(max(stretch[0] - 1, 0), min(stretch[-1] + 1, T - 1))
        ok = checker.edge_free(out[seg], out[seg + 1], o.edge_step)
        breaks.extend(int(s) for s in seg[~ok])
    info["still_colliding"] = np.array(sorted(still), int)
    info["breaks"] = np.array(sorted(breaks), int)
    info["cost"] = float(H(out[1:], np.arange(1, T)).sum())
    return out, info
