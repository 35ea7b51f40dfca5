"""The planning problem and what is measured on a path: the interface both engines implement.

A :class:`PlanningProblem` holds joint limits, a guiding path with joint-space covariances, a
time-dependent cost H(θ, t) and two collision callables, so that the same planners plan for the
6-DOF robot and for the 2-D problem of Figure 4 (:mod:`dgmp.world.planar`). This module defines
the quantities of Sec. 3.2 that every planner and every judge shares; the planners are
:func:`dgmp.planning.mcrrm.plan_mcrrm` (the reference engine, the paper's loop one sample at a
time) and :func:`dgmp.fast.mcrrm.plan_mcrrm` (the fast engine), both returning a :class:`Plan`.

* k(x), the time index of the nearest guide point (:func:`time_index`);
* the edge cost of Sec. 3.2.2, H_e(x1, x2) = Σ_{t=t1+1..t2} H(x1 + (x2 - x1)(t - t1)/(t2 - t1), t)
  with t1 = k(x1), t2 = k(x2) (:func:`edge_terms`, :func:`edge_cost`);
* a path's executed configurations and its cost (:func:`expand_path`, :func:`trajectory_cost`);
* the mixture of Gaussians the samples are drawn from and the guide's components C_i
  (:func:`sample_guide_mixture`, :func:`guide_components`);
* MC-RRM's options (:class:`MCRRMOptions`), its Dijkstra schedule and its stopping rule.

Choices the paper leaves open (and what this module does)
----------------------------------------------------------
* **Interpolation formula.** The paper prints ``(x2 - x1) t / (t2 - t1) + x1``; with t running
  from t1 + 1 to t2 that leaves the segment unless t1 = 0, so we use ``(t - t1)``, which is what
  "constant speed along the edge" means.
* **Edges backward or level in time** (t2 <= t1) are undefined in the paper. The global graph
  is *directed forward in time*: a free pair (a, b) gives the edge a -> b when k(a) < k(b),
  b -> a when k(b) < k(a), and both when k(a) == k(b). An edge with t1 == t2 costs one term,
  H(x2, t1) (the degenerate case of the sum, whose last term is always at x2), so every edge
  costs at least one strictly positive term and no motion is free.
* **What a plan's cost means.** Executing a node path interpolates every edge at its time slots
  (:func:`expand_path`); with the rule above the path cost equals exactly
  Σ_{k>=1} H(q_k, t_k) over the executed configurations (the start term H(q_0, 0) is the same
  for every method and is left out). :func:`trajectory_cost` computes that sum for any
  trajectory, so MC-RRM, PRM, RRT and the mean baseline are compared on one scale.
* **Time of a guide node** is its own slot t (not k(guide[t])), which only differs when guide
  points repeat (a robot at rest); k(x) for new nodes is the nearest guide point (the paper's
  choice; loops in the guiding path are the known weakness the paper mentions).
* **Loops: the time rule ``"parent"``** (``MCRRMOptions(time_rule="parent")``; the default
  ``"nearest"`` is the paper's k(x)). Where the guiding path comes back near itself, the nearest
  guide point of a node near the crossing may lie on the other pass, so the node takes a slot
  hundreds of slots away from its neighbours; the forward-in-time graph then only offers paths
  that jump over (or never reach) part of the task. The variant aligns a new node with the
  nearest guide point *among the slots near its parent's*, the node it was extended from:
  slots t whose arc length along the guiding path is within ``time_window`` of the parent's,
  |s(t) - s(t_parent)| <= time_window, s(t) = Σ_{u<t} |guide[u+1] - guide[u]| (joint units;
  default 2 d_max, twice the extension step; :func:`time_index_window`). So every extension
  edge advances or goes back by at most a window of path length and a node's slot is
  inherited, window by window, from the component it grew out of. The window is symmetric
  because a component after a gap must grow *backward* in time into the gap (the goal
  component is the only one holding the goal). Measured in arc length, not slots, it spans
  many slots where the robot is at rest and few where it moves fast. Edges stay directed
  forward in time by these slots (so a plan's slots never decrease), and RRG connection edges
  are kept within the same window: a connection between two passes would be the very jump the
  rule removes.
* **Sampling** (Sec. 3.2.1, "mixture of Gaussians"): a slot t uniform in 0..T-1, then
  N(guide[t], cov_scale * guide_cov[t]). Samples outside the joint limits are *rejected*
  (the mixture truncated to the limits); after 20 rounds of rejection the rest are clipped.
  Samples are not collision-checked: as in RRT only the extension edge must be free.
* **Extension step** d_max: the paper gives none; the default is 5% of the diagonal of the
  joint-limit box (:func:`default_d_max`; 0.071 on the unit square), set it in joint units for
  the robot.
* **Connection radius** (RRG, Karaman & Frazzoli 2011): each new node is joined to the nodes
  within r_n = min(γ (log n / n)^(1/D), d_max), γ = gamma_factor · 2 (1 + 1/D)^(1/D)
  (vol(joint box) / ζ_D)^(1/D), keeping at most the k_n = ceil(k_factor · e (1 + 1/D) log n)
  nearest of them (the k-nearest RRG bound, as OMPL's RRG/PRM* do). The cap matters because
  the mixture samples far more densely than the uniform measure the γ bound assumes: without
  it the number of edges per node would grow with n. ``radius=`` fixes the radius instead;
  ``k_factor=None`` removes the cap. The edge to the node it was extended from is always kept.
* **Dijkstra schedule** (:func:`dijkstra_schedule`): every ``dijkstra_every`` samples up to
  10 · dijkstra_every, then ten times per decade at the R10 preferred numbers (1, 1.25, 1.6, 2,
  2.5, 3.15, 4, 5, 6.3, 8 × 10^k), so the cost is known exactly at 1k, 10k and 100k samples
  (Figure 5's log axis), and at the end.
* **Stopping**: the sample budget (default 100,000, the paper's), optionally seconds, and
  optionally convergence: stop when the best cost fell by at most ``converge_rtol`` (relative)
  over the last ``converge_window`` samples (:func:`convergence_stop`). When the guiding path is
  free (one component holds start and goal) the search at sample 0 returns it.
* **Collision contract**: ``in_collision(Q)[i]`` is True when configuration Q[i] collides;
  ``edge_free(A, B)[i]`` is True when the closed segment from A[i] to B[i] (endpoints
  included) is free; if ``edge_free`` has a method ``interior(A, B)``, it is called for
  segments between nodes (free end points) and need not check the end points again. The
  planners call nothing but the problem's callables.

References
----------
Ye, G. and Alterovitz, R. Demonstration-Guided Motion Planning, Sec. 3.2.
Karaman, S. and Frazzoli, E. (2011). Sampling-based algorithms for optimal motion planning.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from time import perf_counter
from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from dgmp import check_engine

CostFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
CollisionFn = Callable[[np.ndarray], np.ndarray]
EdgeFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


# --------------------------------------------------------------------------------------------
# The problem
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class PlanningProblem:
    """A time-dependent cost-map planning problem with a guiding path (the input of Sec. 3.2.1).

    Parameters
    ----------
    lower, upper : ndarray, shape (D,)
        Joint limits (radians for the robot; any unit for a toy problem), lower < upper.
    guide : ndarray, shape (T, D)
        The guiding path, one guide point per aligned time slot, T >= 2, within the limits.
        The start is ``guide[0]`` and the goal ``guide[-1]``.
    guide_cov : ndarray, shape (T, D, D)
        Symmetric positive semi-definite joint-space covariance at each slot (GMM sampling).
    cost : callable
        ``cost(Q, t) -> h``: Q (N, D), t (N,) int slot indices, h (N,) float, strictly positive.
        The cost metric H(θ, t) of Sec. 3.1.2. If it has a method ``edge_sums(X1, X2, t1, t2,
        src=None, dst=None, last=None, last_slots=None)`` returning the edge costs (E,) or None,
        :func:`edge_cost` uses it (a compiled sum over each edge's terms,
        :meth:`dgmp.learning.model.CostMetric.edge_sums`).
    in_collision : callable
        ``in_collision(Q) -> (N,) bool``, True where a configuration collides.
    edge_free : callable
        ``edge_free(A, B) -> (M,) bool`` for A, B (M, D): True where the closed straight segment
        from A[i] to B[i] (endpoints included) is collision-free.
    cost_bound : callable, optional
        ``cost_bound(Q, t) -> (N,)``, a lower bound of ``cost`` that is cheaper to evaluate
        (e.g. the joint-angle term of H alone). When given, an edge whose bounded cost already
        reaches the best path cost found so far is not added (it cannot be on a better path);
        see "Pruning" in the module docstring.
    arclength : ndarray, shape (T,), optional
        Progress along the task at each slot, the arc length that the time rule ``"parent"``
        measures its window in (:func:`guide_arclength`): non-decreasing, joint units. Default
        the guide's own arc length. A guide repaired around an obstacle jumps where the
        obstacle forces a detour (:func:`dgmp.planning.repaired_problem`); it keeps the arc
        length of the unrepaired guiding path, so a jump is not progress.
    engine : str
        ``"fast"`` or ``"reference"`` (:data:`dgmp.ENGINES`): the engine its cost and collision
        callables were built with; ``dgmp.planning.plan_problem`` plans a reference problem
        with the reference MC-RRM (:mod:`dgmp.planning.mcrrm`).

    Raises
    ------
    ValueError
        Naming the field whose shape or value is wrong (empty guide, mismatched shapes, limits
        not increasing, a covariance that is not symmetric PSD, a guide point outside the limits).
    """

    lower: np.ndarray
    upper: np.ndarray
    guide: np.ndarray
    guide_cov: np.ndarray
    cost: CostFn
    in_collision: CollisionFn
    edge_free: EdgeFn
    cost_bound: CostFn | None = None
    arclength: np.ndarray | None = None
    engine: str = "fast"
    guide_tree: cKDTree = field(init=False, repr=False)

    def __post_init__(self):
        check_engine(self.engine)
        lower = np.array(self.lower, dtype=float)
        upper = np.array(self.upper, dtype=float)
        guide = np.array(self.guide, dtype=float)
        cov = np.array(self.guide_cov, dtype=float)
        if lower.ndim != 1 or lower.size == 0:
            raise ValueError(f"lower: expected shape (D,), got {lower.shape}")
        D = lower.size
        if upper.shape != (D,):
            raise ValueError(f"upper: expected shape ({D},) like lower, got {upper.shape}")
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise ValueError("lower/upper: joint limits must be finite")
        if np.any(upper <= lower):
            raise ValueError(f"upper: must exceed lower in every joint, got lower={lower}, "
                             f"upper={upper}")
        if guide.size == 0:
            raise ValueError("guide: the guiding path is empty")
        if guide.ndim != 2 or guide.shape[1] != D:
            raise ValueError(f"guide: expected shape (T, {D}), got {guide.shape}")
        T = guide.shape[0]
        if T < 2:
            raise ValueError(f"guide: needs at least 2 points (start and goal), got {T}")
        if not np.all(np.isfinite(guide)):
            raise ValueError("guide: contains non-finite values")
        tol = 1e-9 * (upper - lower)
        bad = np.flatnonzero(np.any((guide < lower - tol) | (guide > upper + tol), axis=1))
        if bad.size:
            raise ValueError(f"guide: point {bad[0]} {guide[bad[0]]} is outside the joint limits")
        if cov.shape != (T, D, D):
            raise ValueError(f"guide_cov: expected shape ({T}, {D}, {D}), got {cov.shape}")
        if not np.all(np.isfinite(cov)):
            raise ValueError("guide_cov: contains non-finite values")
        scale = np.maximum(np.abs(cov).max(axis=(1, 2)), 1e-300)
        asym = np.abs(cov - cov.transpose(0, 2, 1)).max(axis=(1, 2)) / scale
        if np.any(asym > 1e-8):
            raise ValueError(f"guide_cov: slot {int(np.argmax(asym))} is not symmetric")
        sym = 0.5 * (cov + cov.transpose(0, 2, 1))
        try:                          # PSD to 1e-9 of its scale: a Cholesky factor of Σ + 1e-9 s I
            np.linalg.cholesky(sym + (1e-9 * scale)[:, None, None] * np.eye(D))
        except np.linalg.LinAlgError:  # (the eigenvalues decide, and name the slot)
            neg = np.linalg.eigvalsh(sym).min(axis=1) < -1e-9 * scale
            if np.any(neg):
                raise ValueError(f"guide_cov: slot {int(np.flatnonzero(neg)[0])} is not "
                                 "positive semi-definite") from None
        for name in ("cost", "in_collision", "edge_free"):
            if not callable(getattr(self, name)):
                raise ValueError(f"{name}: must be callable")
        if self.cost_bound is not None and not callable(self.cost_bound):
            raise ValueError("cost_bound: must be callable or None")
        if self.arclength is not None:
            s = np.array(self.arclength, dtype=float)
            if s.shape != (T,) or not np.all(np.isfinite(s)) or np.any(np.diff(s) < 0):
                raise ValueError(f"arclength: expected {T} finite non-decreasing values, got "
                                 f"shape {s.shape}")
            s.flags.writeable = False
            object.__setattr__(self, "arclength", s)
        for name, value in (("lower", lower), ("upper", upper), ("guide", guide),
                            ("guide_cov", cov)):
            value.flags.writeable = False
            object.__setattr__(self, name, value)
        object.__setattr__(self, "guide_tree", cKDTree(guide))

    @functools.cached_property
    def cov_sqrt(self) -> np.ndarray:
        """S_t with Σ_t = S_t S_tᵀ, shape (T, D, D), from the eigendecomposition of each
        (symmetrised) guide covariance; computed on first use (a plan that draws no sample,
        such as one whose guiding path is free, never needs it). Read-only."""
        cov = self.guide_cov
        w, V = np.linalg.eigh(0.5 * (cov + cov.transpose(0, 2, 1)))
        sqrt = V * np.sqrt(np.clip(w, 0.0, None))[:, None, :]
        sqrt.flags.writeable = False
        return sqrt

    @property
    def dim(self) -> int:
        """Number of joints D."""
        return self.lower.size

    @property
    def T(self) -> int:
        """Number of aligned time slots (guide points)."""
        return self.guide.shape[0]


def checked_cost(problem: PlanningProblem, Q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``problem.cost(Q, t)``, checked to be (N,) finite and strictly positive.

    Parameters
    ----------
    Q : ndarray, shape (N, D)
    t : ndarray, shape (N,), int

    Returns
    -------
    ndarray, shape (N,)

    Raises
    ------
    ValueError
        If the output has the wrong shape or a value that is not finite and > 0.
    """
    if len(Q) == 0:
        return np.zeros(0)
    return _positive_costs(problem.cost(Q, t), len(Q), "H(θ, t)")


def _positive_costs(h, n: int, what: str) -> np.ndarray:
    """``h`` as a float array, checked to be (n,) finite and strictly positive (ValueError naming
    ``what`` otherwise)."""
    h = np.asarray(h, dtype=float)
    if h.shape != (n,):
        raise ValueError(f"cost: expected output shape ({n},), got {h.shape}")
    if not np.all(h > 0) or not np.all(np.isfinite(h)):
        raise ValueError(f"cost: {what} must be finite and strictly positive "
                         f"(min {np.nanmin(h)!r})")
    return h


def checked_in_collision(problem: PlanningProblem, Q: np.ndarray) -> np.ndarray:
    """``problem.in_collision(Q)`` for Q (N, D), checked to be shaped (N,); bool."""
    if len(Q) == 0:
        return np.zeros(0, dtype=bool)
    c = np.asarray(problem.in_collision(Q), dtype=bool)
    if c.shape != (len(Q),):
        raise ValueError(f"in_collision: expected output shape ({len(Q)},), got {c.shape}")
    return c


def checked_edge_free(problem: PlanningProblem, A: np.ndarray, B: np.ndarray,
                      ends_free: bool = False) -> np.ndarray:
    """``problem.edge_free(A, B)`` for A, B (M, D), checked to be shaped (M,); bool.

    With ``ends_free`` (every A[i] and B[i] known to be collision-free) and an ``edge_free``
    that has a method ``interior(A, B)`` (:class:`dgmp.planning.CheckerEdges`), that is called
    instead: the same answer without checking the end points again."""
    if len(A) == 0:
        return np.zeros(0, dtype=bool)
    check = getattr(problem.edge_free, "interior", None) if ends_free else None
    f = np.asarray((check or problem.edge_free)(A, B), dtype=bool)
    if f.shape != (len(A),):
        raise ValueError(f"edge_free: expected output shape ({len(A)},), got {f.shape}")
    return f


class EndpointCollision(ValueError):
    """The start or the goal of a problem is in collision: no method can solve it."""


def check_endpoints(problem: PlanningProblem) -> None:
    """Raise :class:`EndpointCollision` (a ``ValueError``) if the start ``guide[0]`` or the goal
    ``guide[-1]`` collides.

    The message names the end and its slot, and what it touches when ``problem.in_collision``
    has a method ``explain(q) -> str`` (:class:`dgmp.planning.CheckerCollision`)."""
    hit = checked_in_collision(problem, problem.guide[[0, -1]])
    explain = getattr(problem.in_collision, "explain", None)
    for k, (end, slot) in enumerate((("start", 0), ("goal", len(problem.guide) - 1))):
        if hit[k]:
            what = f": {explain(problem.guide[slot])}" if explain is not None else ""
            raise EndpointCollision(f"{end}: the guiding path's {end} (slot {slot}) is in "
                                    f"collision{what}")


# --------------------------------------------------------------------------------------------
# Time alignment, edge cost, trajectories
# --------------------------------------------------------------------------------------------

def time_index(problem: PlanningProblem, X: np.ndarray) -> np.ndarray:
    """Time alignment k(x): the slot of the nearest guide point (Sec. 3.2.2).

    Parameters
    ----------
    problem : PlanningProblem
    X : ndarray, shape (N, D)
        Configurations.

    Returns
    -------
    ndarray, shape (N,), int
        Slot indices in 0..T-1.
    """
    X = np.asarray(X, dtype=float).reshape(-1, problem.dim)
    if len(X) == 0:
        return np.zeros(0, dtype=np.int64)
    _, idx = problem.guide_tree.query(X)  # k(x): nearest guide point
    return np.asarray(idx, dtype=np.int64)


def guide_arclength(problem: PlanningProblem) -> np.ndarray:
    """Arc length along the guiding path at each slot, s(t) = Σ_{u<t} |guide[u+1] - guide[u]|.

    ``problem.arclength`` when the problem carries one (a repaired guide keeps the arc length
    of the guiding path it was repaired from).

    Returns
    -------
    ndarray, shape (T,)
        Non-decreasing from 0, in joint units (radians for the robot).
    """
    if problem.arclength is not None:
        return problem.arclength
    step = np.linalg.norm(np.diff(problem.guide, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(step)])


def time_index_window(problem: PlanningProblem, X: np.ndarray, t_parent: np.ndarray,
                      window: float, arclength: np.ndarray | None = None) -> np.ndarray:
    """Time alignment constrained by the parent: the nearest guide point near the parent's slot.

    The slot of the guide point nearest to X[i] among the slots t with
    |s(t) - s(t_parent[i])| <= window, s the arc length along the guiding path
    (:func:`guide_arclength`); the time rule ``"parent"`` of :func:`plan_mcrrm` for guiding
    paths that loop back near themselves (see the module docstring). Ties go to the earliest
    slot. With a window longer than the path this is :func:`time_index`.

    Parameters
    ----------
    problem : PlanningProblem
    X : ndarray, shape (N, D)
        Configurations.
    t_parent : ndarray, shape (N,), int
        Slot of the node each configuration was extended from.
    window : float
        Half-width of the window in arc length (joint units), >= 0.
    arclength : ndarray, shape (T,), optional
        ``guide_arclength(problem)``, when already computed.

    Returns
    -------
    ndarray, shape (N,), int
        Slots in 0..T-1, each within the window of its parent's slot.
    """
    X = np.asarray(X, dtype=float).reshape(-1, problem.dim)
    t_parent = np.asarray(t_parent, dtype=np.int64).reshape(-1)
    if len(t_parent) != len(X):
        raise ValueError(f"t_parent: expected shape ({len(X)},), got {t_parent.shape}")
    if not window >= 0:
        raise ValueError(f"window: must be >= 0, got {window}")
    if len(X) == 0:
        return np.zeros(0, dtype=np.int64)
    s = guide_arclength(problem) if arclength is None else arclength
    sp = s[t_parent]
    lo = np.searchsorted(s, sp - window, side="left")
    hi = np.searchsorted(s, sp + window, side="right")  # slots lo .. hi-1 (t_parent among them)
    width = hi - lo
    offsets = np.zeros(len(X), dtype=np.int64)
    np.cumsum(width[:-1], out=offsets[1:])
    e = np.repeat(np.arange(len(X)), width)
    tt = lo[e] + np.arange(e.size) - offsets[e]  # every slot of every window, flattened
    diff = X[e] - problem.guide[tt]
    d2 = np.einsum("ld,ld->l", diff, diff)
    best = np.minimum.reduceat(d2, offsets)
    hit = np.flatnonzero(d2 == best[e])  # sorted, so the first hit of each window is its argmin
    first = hit[np.r_[True, e[hit[1:]] != e[hit[:-1]]]]
    return tt[first]


def edge_terms(X1, X2, t1, t2, max_terms: int | None = None):
    """Flattened interpolation points of many edges, for edge costs and for execution.

    Returns the points P (L, D), their slots tt (L,), and the offset of each edge's first term
    (M,). An edge with t2 > t1 has t2 - t1 terms at t = t1+1..t2, an edge with t2 == t1 one term
    at x2 (slot t1). With ``max_terms`` an edge of n > max_terms terms keeps only max_terms of
    them, evenly spaced and ending at x2 (term j = ceil(k n / max_terms), k = 1..max_terms):
    a subset, for lower bounds.
    """
    dt = t2 - t1
    n_all = np.maximum(dt, 1)
    n_terms = n_all if max_terms is None else np.minimum(n_all, max_terms)
    offsets = np.zeros(len(dt), dtype=np.int64)
    np.cumsum(n_terms[:-1], out=offsets[1:])
    e = np.repeat(np.arange(len(dt)), n_terms)
    j = np.arange(e.size) - offsets[e] + 1  # 1 .. n_terms within each edge
    if max_terms is not None:
        j = (j * n_all[e] + n_terms[e] - 1) // n_terms[e]  # evenly spaced among 1 .. n_all
    forward = dt[e] > 0
    tt = t1[e] + np.where(forward, j, 0)
    frac = np.where(forward, j / np.maximum(dt[e], 1), 1.0)  # (t - t1) / (t2 - t1)
    P = X1[e] + frac[:, None] * (X2[e] - X1[e])
    return P, tt, offsets


def edge_term_sums(X1: np.ndarray, X2: np.ndarray, src: np.ndarray, dst: np.ndarray,
                   t1: np.ndarray, t2: np.ndarray, skip_last: np.ndarray, value,
                   chunk: int = 1 << 16) -> np.ndarray:
    """Σ_j value(x_j, t_j) over the terms of each edge (:func:`edge_terms`), ``chunk`` terms at
    a time.

    Edge e runs from X1[src[e]] (slot t1[e]) to X2[dst[e]] (slot t2[e]); where ``skip_last[e]``
    its last term, at X2[dst[e]], is left out (its value is known to the caller).
    ``value(P (K, D), slots (K,)) -> (K,)``. Returns (E,).
    """
    n = np.maximum(t2 - t1, 1)
    ends = np.cumsum(n)
    out = np.zeros(len(t1))
    lo = 0
    while lo < len(t1):
        base = ends[lo - 1] if lo else 0
        hi = max(int(np.searchsorted(ends, base + chunk, side="right")), lo + 1)
        P, tt, first = edge_terms(X1[src[lo:hi]], X2[dst[lo:hi]], t1[lo:hi], t2[lo:hi])
        keep = np.ones(len(tt), dtype=bool)
        keep[(first + n[lo:hi] - 1)[skip_last[lo:hi]]] = False
        e = np.repeat(np.arange(hi - lo), n[lo:hi])[keep]
        if e.size:
            out[lo:hi] = np.bincount(e, weights=value(P[keep], tt[keep]), minlength=hi - lo)
        lo = hi
    return out


def edge_cost(problem: PlanningProblem, X1: np.ndarray, X2: np.ndarray,
              t1: np.ndarray, t2: np.ndarray, src: np.ndarray | None = None,
              dst: np.ndarray | None = None, last: np.ndarray | None = None,
              last_slots: np.ndarray | None = None) -> np.ndarray:
    """Edge cost H_e of many directed edges at once (Sec. 3.2.2).

    H_e(x1, x2) = Σ_{t=t1+1}^{t2} H(x1 + (x2 - x1)(t - t1)/(t2 - t1), t), and H(x2, t1) when
    t2 == t1 (the module's rule for level edges).

    Parameters
    ----------
    problem : PlanningProblem
    X1, X2 : ndarray, shape (M, D)
        Edge sources and targets.
    t1, t2 : ndarray, shape (M,), int
        Their time slots, t2 >= t1 (usually ``time_index`` of X1 and X2).
    src, dst : ndarray of int, shape (M,), optional
        Edge i runs from X1[src[i]] to X2[dst[i]] (X1, X2 then any number of rows, e.g. a
        roadmap's nodes): a cost with ``edge_sums`` reads the rows in place.
    last, last_slots : ndarray, shape (len(X2),), optional
        With ``src`` and ``dst``: ``last[k]`` = cost(X2[k], last_slots[k]), given; a cost with
        ``edge_sums`` takes the last term of an edge into row k at that slot from it.

    Returns
    -------
    ndarray, shape (M,)
        Strictly positive edge costs.
    """
    X1 = np.asarray(X1, dtype=float).reshape(-1, problem.dim)
    X2 = np.asarray(X2, dtype=float).reshape(-1, problem.dim)
    t1 = np.asarray(t1, dtype=np.int64).reshape(-1)
    t2 = np.asarray(t2, dtype=np.int64).reshape(-1)
    indexed = src is not None or dst is not None
    if indexed:
        src = np.asarray(src, dtype=np.int64).reshape(-1)
        dst = np.asarray(dst, dtype=np.int64).reshape(-1)
        if not (len(src) == len(dst) == len(t1) == len(t2)):
            raise ValueError(f"edge_cost: src, dst, t1, t2 have different lengths "
                             f"{len(src)}, {len(dst)}, {len(t1)}, {len(t2)}")
    elif not (len(X1) == len(X2) == len(t1) == len(t2)):
        raise ValueError(f"edge_cost: X1, X2, t1, t2 have different lengths "
                         f"{len(X1)}, {len(X2)}, {len(t1)}, {len(t2)}")
    if np.any(t2 < t1):
        raise ValueError("edge_cost: t2 < t1 for some edge (edges run forward in time)")
    if len(t1) == 0:
        return np.zeros(0)
    sums = getattr(problem.cost, "edge_sums", None)
    if sums is None:
        w = None
    elif indexed:  # compiled, the rows read in place
        w = sums(X1, X2, t1, t2, src=src, dst=dst, last=last, last_slots=last_slots)
    else:
        w = sums(X1, X2, t1, t2)  # compiled, without the terms stored
    if w is not None:
        return _positive_costs(w, len(t1), "edge sums of H(θ, t)")
    if indexed:
        X1, X2 = X1[src], X2[dst]
    P, tt, offsets = edge_terms(X1, X2, t1, t2)
    return np.add.reduceat(checked_cost(problem, P, tt), offsets)  # Σ over the edge's slots


def expand_path(Xn: np.ndarray, tn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Executed trajectory of a node path: every edge interpolated at its time slots.

    Parameters
    ----------
    Xn : ndarray, shape (m, D)
        Path nodes from start to goal.
    tn : ndarray, shape (m,), int
        Their slots, non-decreasing.

    Returns
    -------
    q : ndarray, shape (K, D)
        ``Xn[0]`` followed by the configurations at t = t1+1..t2 of every edge (one, at x2, for
        a level edge). A path that follows the guide gives K = T.
    t : ndarray, shape (K,), int
        The slot of each configuration, non-decreasing.
    """
    Xn = np.asarray(Xn, dtype=float)
    tn = np.asarray(tn, dtype=np.int64)
    if len(Xn) == 1:
        return Xn.copy(), tn.copy()
    P, tt, _ = edge_terms(Xn[:-1], Xn[1:], tn[:-1], tn[1:])
    return np.vstack([Xn[:1], P]), np.concatenate([tn[:1], tt])


def trajectory_cost(problem: PlanningProblem, q: np.ndarray, t: np.ndarray) -> float:
    """Cost of an executed trajectory: Σ_{k>=1} H(q_k, t_k) (the start term is left out).

    For a plan built by :func:`expand_path` this equals the sum of its edge costs.

    Parameters
    ----------
    q : ndarray, shape (K, D)
    t : ndarray, shape (K,), int

    Returns
    -------
    float
    """
    q = np.asarray(q, dtype=float)
    t = np.asarray(t, dtype=np.int64)
    return float(checked_cost(problem, q[1:], t[1:]).sum())


# --------------------------------------------------------------------------------------------
# Sampling and components
# --------------------------------------------------------------------------------------------

def sample_guide_mixture(problem: PlanningProblem, n: int, rng: np.random.Generator,
                         cov_scale: float = 1.0) -> np.ndarray:
    """Draw from the Gaussian mixture of the guide points, truncated to the joint limits.

    Each draw picks a slot t uniformly and samples N(guide[t], cov_scale · guide_cov[t])
    (Sec. 3.2.1). Draws outside the limits are rejected and redrawn; after 20 rounds any still
    missing are clipped to the limits.

    Parameters
    ----------
    problem : PlanningProblem
    n : int
        Number of samples.
    rng : numpy.random.Generator
    cov_scale : float
        Factor on every covariance.

    Returns
    -------
    ndarray, shape (n, D)
    """
    D, T = problem.dim, problem.T
    out = np.empty((n, D))
    have = 0
    std = math.sqrt(cov_scale)
    for _ in range(20):
        need = n - have
        if need == 0:
            break
        m = need + need // 2 + 4
        slot = rng.integers(0, T, size=m)
        z = rng.standard_normal((m, D))
        X = problem.guide[slot] + std * np.einsum("nij,nj->ni", problem.cov_sqrt[slot], z)
        ok = np.all((X >= problem.lower) & (X <= problem.upper), axis=1)
        X = X[ok][:need]
        out[have:have + len(X)] = X
        have += len(X)
    if have < n:
        slot = rng.integers(0, T, size=n - have)
        z = rng.standard_normal((n - have, D))
        X = problem.guide[slot] + std * np.einsum("nij,nj->ni", problem.cov_sqrt[slot], z)
        out[have:] = np.clip(X, problem.lower, problem.upper)
    return out


class SampleStream:
    """Samples served from fixed-size chunks, so the sequence does not depend on batch sizes.

    Parameters
    ----------
    draw : callable
        ``draw(n) -> (n, D)`` draws n samples from the planner's distribution.
    chunk : int
        Samples drawn per call of ``draw``.
    """

    def __init__(self, draw: Callable[[int], np.ndarray], chunk: int = 1024):
        self.draw = draw
        self.chunk = chunk
        self.buf = np.zeros((0, 0))
        self.pos = 0

    def take(self, n: int) -> np.ndarray:
        """The next n samples, shape (n, D)."""
        parts = []
        while n > 0:
            if self.pos == len(self.buf):
                self.buf, self.pos = self.draw(self.chunk), 0
            k = min(n, len(self.buf) - self.pos)
            parts.append(self.buf[self.pos:self.pos + k])
            self.pos += k
            n -= k
        return np.vstack(parts)


def guide_components(problem: PlanningProblem) -> np.ndarray:
    """Label the components C_i of the guiding path (Sec. 3.2.1, initialisation).

    Collision-free guide points are nodes; adjacent free points whose straight edge is free
    belong to the same component.

    Returns
    -------
    ndarray, shape (T,), int
        Component label 0, 1, ... along the path, -1 for guide points in collision.
    """
    free = ~checked_in_collision(problem, problem.guide)
    pair = np.flatnonzero(free[:-1] & free[1:])
    joined = np.zeros(problem.T - 1, dtype=bool)
    joined[pair] = checked_edge_free(problem, problem.guide[pair], problem.guide[pair + 1],
                                     ends_free=True)
    starts = free.copy()
    starts[1:] &= ~joined  # a free point starts a component unless joined to its predecessor
    labels = np.cumsum(starts) - 1
    return np.where(free, labels, -1)


# --------------------------------------------------------------------------------------------
# Plans, options, the schedule and the stopping rule
# --------------------------------------------------------------------------------------------

TIME_RULES = ("nearest", "parent")
"""The time alignments of a new node (:class:`MCRRMOptions`, module docstring): the paper's
k(x) and the loop-aware variant."""


@dataclass
class LazyStats:
    """Work counters of a planner's roadmap (how much the lazy evaluation saved).

    Attributes
    ----------
    edges_added : int
        Directed edges stored (a level pair counts twice).
    segments_checked : int
        Straight segments passed to ``edge_free``: extension edges, eager connection edges and,
        in a lazy roadmap, the connection edges validated on candidate shortest paths (a level
        pair's segment is checked once for both directions).
    segments_blocked : int
        Checked connection segments found in collision.
    dijkstra_runs : int
        Shortest-path searches (a Dijkstra, or the repair of the last one's distances), the
        repeated searches of lazy validation included.
    edges_pruned : int
        Directed edges not added because their cost bound reached the best cost so far.
    """

    edges_added: int = 0
    edges_pruned: int = 0
    segments_checked: int = 0
    segments_blocked: int = 0
    dijkstra_runs: int = 0


@dataclass
class Plan:
    """A planner's result on the aligned time axis.

    Attributes
    ----------
    q : ndarray, shape (K, D)
        Executed configurations, one per executed time step (each edge interpolated at its
        slots); empty (0, D) when there is no solution.
    t : ndarray, shape (K,), int
        Aligned slot of each configuration, non-decreasing from 0 to T-1 (a level edge repeats
        a slot; a path that follows the guide has K = T and t = 0..T-1).
    cost : float
        Σ_{k>=1} H(q_k, t_k), equal to the sum of the path's edge costs; ``inf`` if unsolved.
    status : str
        "solved" or "no_solution".
    history : list of (int, float, float)
        (samples, best cost, seconds) at every Dijkstra run since the first solution; the cost
        never increases.
    samples : int
        Samples drawn.
    seconds : float
        Wall-clock planning time.
    method : str
        "mcrrm", "prm", "rrt", "rrt-connect", "mean" or "grid".
    nodes : ndarray, shape (n, D)
        Roadmap (or tree) nodes.
    edges : ndarray, shape (m, 2), int
        Roadmap edges as node-index pairs (directed for MC-RRM and PRM; edges found in
        collision are left out).
    component : ndarray, shape (n,), int
        Component C_i of each node (the first that reached it, when several share it), -1 for
        nodes not from a component.
    sample_points : ndarray, shape (s, D)
        The raw samples drawn.
    path_nodes : ndarray, shape (p,), int
        Node ids of the returned path.
    node_times : ndarray, shape (n,), int
        Slot of each node in the roadmap's time alignment (empty for RRT, which has none).
    snapshots : list of RoadmapSnapshot
        Roadmaps stored at the requested sample counts.
    pending : ndarray, shape (m,), bool
        Edges never collision-checked (lazy roadmaps; no shortest path needed them).
    stats : LazyStats or None
        Work counters of the roadmap (MC-RRM and PRM).
    """

    q: np.ndarray
    t: np.ndarray
    cost: float
    status: str
    history: list
    samples: int
    seconds: float
    method: str
    nodes: np.ndarray
    edges: np.ndarray
    component: np.ndarray
    sample_points: np.ndarray
    path_nodes: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    node_times: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    snapshots: list = field(default_factory=list)
    pending: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    stats: LazyStats | None = None

    @property
    def solved(self) -> bool:
        """True when a path was found."""
        return self.status == "solved"


@dataclass(frozen=True)
class MCRRMOptions:
    """Options of :func:`plan_mcrrm` (see the module docstring for each rule).

    Parameters
    ----------
    d_max : float, optional
        Extension step and cap on the connection radius, in joint units; default 5% of the
        diagonal of the joint-limit box.
    radius : float, optional
        Fixed connection radius instead of the shrinking RRG radius.
    gamma_factor : float
        Factor on the RRG constant γ* (1.0: the bound itself).
    k_factor : float or None
        Factor on the k-nearest cap e (1 + 1/D) log n; None: no cap (pure radius).
    cov_scale : float
        Factor on the guide covariances when sampling the mixture.
    max_samples : int
        Sample budget (the paper's 100,000).
    max_seconds : float, optional
        Wall-clock cap (makes the result machine-dependent).
    dijkstra_every : int
        Dijkstra every this many samples up to 10 times as many, then ten times per decade
        (see :func:`dijkstra_schedule`).
    converge_window : int, optional
        Stop when the best cost fell by at most ``converge_rtol`` over this many samples;
        None: never stop early (the paper's protocol).
    converge_rtol : float
        Relative tolerance of the convergence test.
    converge_below : float, optional
        The convergence test may only stop a plan whose cost is at most this (None: any);
        a plan above it runs on to the budget (``dgmp.planning.stop_threshold``).
    batch_max : int
        Largest number of samples processed per iteration (1: strictly sequential).
    snapshots : tuple of int
        Sample counts at which to store a :class:`RoadmapSnapshot` (0: after initialisation).
    lazy : bool
        Lazy validation of the RRG connection edges (see :class:`Roadmap`); the extension
        edges, which decide whether a node exists, are always checked at once. Same result as
        ``lazy=False`` (tested), far fewer collision checks.
    time_rule : {"nearest", "parent"}
        Time alignment of new nodes: ``"nearest"``, the paper's k(x) (:func:`time_index`), or
        ``"parent"``, the nearest guide point within ``time_window`` of arc length around the
        parent's slot (:func:`time_index_window`), for guiding paths with loops.
    time_window : float, optional
        Half-width of the ``"parent"`` window, arc length in joint units; default 2 d_max.
    share_nodes : bool
        A sample reached by several components becomes one node in all their node sets,
        joined to each of their nearest nodes (default); False: one node per component, exact
        copies of each other (see the module docstring).
    progress : callable, optional
        ``progress(samples, best_cost, seconds)``, called after every shortest-path search
        (best_cost is inf before the first solution); for progress output, e.g. ``dgmp plan``.
    """

    d_max: float | None = None
    radius: float | None = None
    gamma_factor: float = 1.0
    k_factor: float | None = 1.0
    cov_scale: float = 1.0
    max_samples: int = 100_000
    max_seconds: float | None = None
    dijkstra_every: int = 100
    converge_window: int | None = None
    converge_rtol: float = 1e-3
    converge_below: float | None = None
    batch_max: int = 256
    snapshots: tuple = ()
    lazy: bool = True
    time_rule: str = "nearest"
    time_window: float | None = None
    share_nodes: bool = True
    progress: Callable | None = None

    def __post_init__(self):
        check_roadmap_options(self)
        if not self.cov_scale > 0:
            raise ValueError(f"cov_scale: must be > 0, got {self.cov_scale}")
        if self.time_rule not in TIME_RULES:
            raise ValueError(f"time_rule: expected one of {list(TIME_RULES)}, got {self.time_rule!r}")
        if self.time_window is not None and not self.time_window > 0:
            raise ValueError(f"time_window: must be > 0, got {self.time_window}")


def check_roadmap_options(o) -> None:
    """Validate the option fields shared by MC-RRM and PRM."""
    if o.d_max is not None and not o.d_max > 0:
        raise ValueError(f"d_max: must be > 0, got {o.d_max}")
    if o.radius is not None and not o.radius > 0:
        raise ValueError(f"radius: must be > 0, got {o.radius}")
    if not o.gamma_factor > 0:
        raise ValueError(f"gamma_factor: must be > 0, got {o.gamma_factor}")
    if o.k_factor is not None and not o.k_factor > 0:
        raise ValueError(f"k_factor: must be > 0 or None, got {o.k_factor}")
    if int(o.max_samples) != o.max_samples or o.max_samples < 0:
        raise ValueError(f"max_samples: must be an integer >= 0, got {o.max_samples}")
    if o.max_seconds is not None and not o.max_seconds > 0:
        raise ValueError(f"max_seconds: must be > 0, got {o.max_seconds}")
    if int(o.dijkstra_every) != o.dijkstra_every or o.dijkstra_every < 1:
        raise ValueError(f"dijkstra_every: must be an integer >= 1, got {o.dijkstra_every}")
    if o.converge_window is not None and not o.converge_window >= 1:
        raise ValueError(f"converge_window: must be >= 1 or None, got {o.converge_window}")
    if not o.converge_rtol >= 0:
        raise ValueError(f"converge_rtol: must be >= 0, got {o.converge_rtol}")
    if o.converge_below is not None and not o.converge_below > 0:
        raise ValueError(f"converge_below: must be > 0 or None, got {o.converge_below}")
    if int(o.batch_max) != o.batch_max or o.batch_max < 1:
        raise ValueError(f"batch_max: must be an integer >= 1, got {o.batch_max}")
    if not isinstance(o.lazy, (bool, np.bool_)):
        raise ValueError(f"lazy: must be True or False, got {o.lazy!r}")
    if any(int(s) != s or s < 0 for s in o.snapshots):
        raise ValueError(f"snapshots: sample counts must be integers >= 0, got {o.snapshots}")


def default_d_max(problem: PlanningProblem) -> float:
    """Default extension step: 5% of the diagonal of the joint-limit box."""
    return 0.05 * float(np.linalg.norm(problem.upper - problem.lower))


def start_planning(problem: PlanningProblem, rng=None, d_max: float | None = None,
                   unbounded: bool = False) -> tuple[float, np.random.Generator, float]:
    """What every sampling planner does first.

    Starts its clock, makes its random generator, refuses a start or goal in collision
    (:func:`check_endpoints`) and settles the extension step.

    Parameters
    ----------
    problem : PlanningProblem
    rng : int or numpy.random.Generator or None
        Seed or generator (``numpy.random.default_rng``).
    d_max : float, optional
        The planner's option; None: :func:`default_d_max`, or infinite with ``unbounded``
        (PRM*, which has no extension step).

    Returns
    -------
    clock : float
        ``time.perf_counter()`` at the start, seconds.
    rng : numpy.random.Generator
    d_max : float
        Joint units.
    """
    clock = perf_counter()
    rng = np.random.default_rng(rng)
    check_endpoints(problem)
    if d_max is not None:
        return clock, rng, float(d_max)
    return clock, rng, np.inf if unbounded else default_d_max(problem)


def dijkstra_schedule(every: int, max_samples: int) -> np.ndarray:
    """Sample counts at which Dijkstra runs: 0, every, 2 every, ..., 10 every, then the R10
    preferred numbers (1, 1.25, 1.6, 2, 2.5, 3.15, 4, 5, 6.3, 8) times 10 every 10^k, and
    ``max_samples``.

    Returns
    -------
    ndarray, shape (c,), int
        Increasing, from 0 to ``max_samples``.
    """
    pts = set(range(0, 10 * every + 1, every))
    base = 10 * every
    while base <= max_samples:
        pts.update(int(round(m * base)) for m in (1, 1.25, 1.6, 2, 2.5, 3.15, 4, 5, 6.3, 8))
        base *= 10
    return np.array(sorted(p for p in pts | {int(max_samples)} if p <= max_samples))


def has_converged(history, window: int, rtol: float) -> bool:
    """The convergence test of the anytime planners, on the history so far.

    True when the best cost fell by at most ``rtol`` (relative to the current best) over the
    last ``window`` samples: ``c(s - window) - c(s) <= rtol · c(s)``, with c(s - window) the
    best cost at the last Dijkstra run at or before s - window. False while no run that old
    has found a solution (so a plan is never cut short within ``window`` samples of its first
    solution).

    Parameters
    ----------
    history : list of (int, float, float)
        (samples, best cost, seconds) of every Dijkstra run since the first solution
        (``Plan.history``), the last entry being the current state.
    window : int
        Samples.
    rtol : float

    Returns
    -------
    bool
    """
    if not history:
        return False
    samples, best = history[-1][0], history[-1][1]
    old = [c for s, c, _ in history if s <= samples - window]
    return bool(old) and old[-1] - best <= rtol * best


def convergence_stop(history, window: int, rtol: float, below: float | None = None):
    """Where a run with the convergence test would have stopped, from a longer run's history.

    A run that differs only by the convergence test repeats the longer run's roadmap and
    history up to the first Dijkstra run at which :func:`has_converged` holds (batch boundaries
    and samples depend only on the sample count, see the module docstring), so its stop can be
    read off the history of one full-budget run.

    Parameters
    ----------
    history : list of (int, float, float)
        ``Plan.history`` of a run without early stop.
    window : int
    rtol : float
    below : float, optional
        Only a cost at most this can stop (``converge_below``).

    Returns
    -------
    tuple of (int, float, float) or None
        (samples, cost, seconds) at the stop; None when the test never held (the run would
        have used its whole budget).
    """
    for i in range(len(history)):
        if below is not None and history[i][1] > below:
            continue
        if has_converged(history[:i + 1], window, rtol):
            return tuple(history[i])
    return None


# --------------------------------------------------------------------------------------------
# Time alignment of a plan (the loop limitation, Sec. 3.2.2)
# --------------------------------------------------------------------------------------------

def alignment_measures(problem: PlanningProblem, plan: Plan, tol: float | None = None) -> dict:
    """How well a plan keeps to the task's timing: time jumps and skipped guide points.

    Parameters
    ----------
    problem : PlanningProblem
    plan : Plan
        A solved roadmap plan (``path_nodes`` and ``node_times`` set), or any plan with ``q``
        and ``t`` (the jump is then taken between consecutive executed configurations).
    tol : float, optional
        Distance (joint units) within which the plan counts as visiting a guide point; default
        :func:`default_d_max` (5% of the joint-box diagonal).

    Returns
    -------
    dict
        ``max_jump`` (int): the most slots one edge of the plan spans; ``jump_from``,
        ``jump_to`` (int): its slots; ``jump_arclength`` (float): the guide's arc length over
        that edge, joint units (a robot at rest adds slots but no length); ``skipped_fraction``
        (float): the fraction of the collision-free guide points that no executed
        configuration comes within ``tol`` of (parts of the task the plan leaves out);
        ``max_lag`` (float): the largest distance between an executed configuration and the
        guide point of its own slot, joint units; ``tol`` (float).

    Raises
    ------
    ValueError
        If the plan is not solved.
    """
    if not plan.solved:
        raise ValueError(f"plan: status {plan.status!r}, alignment needs a solved plan")
    tol = default_d_max(problem) if tol is None else float(tol)
    if len(plan.path_nodes) >= 2 and len(plan.node_times):
        tn = plan.node_times[plan.path_nodes]
    else:
        tn = np.asarray(plan.t, dtype=np.int64)
    dt = np.diff(tn)
    k = int(np.argmax(dt)) if dt.size else 0
    t1, t2 = (int(tn[k]), int(tn[k + 1])) if dt.size else (int(tn[0]), int(tn[0]))
    s = guide_arclength(problem)
    free = ~checked_in_collision(problem, problem.guide)
    near, _ = cKDTree(plan.q).query(problem.guide[free])
    lag = np.linalg.norm(plan.q - problem.guide[plan.t], axis=1)
    return {"max_jump": t2 - t1, "jump_from": t1, "jump_to": t2,
            "jump_arclength": float(s[t2] - s[t1]),
            "skipped_fraction": float(np.mean(near > tol)) if near.size else 0.0,
            "max_lag": float(lag.max()), "tol": tol}
