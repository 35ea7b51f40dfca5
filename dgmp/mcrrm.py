"""MC-RRM: the multi-component rapidly-exploring roadmap (Sec. 3.2.1 and 3.2.2).

The planner works on an abstract :class:`PlanningProblem` (joint limits, a guiding path with
joint-space covariances, a time-dependent cost H(θ, t) and two collision callables), so that
the same code plans for the 6-DOF robot and for the 2-D problem of Figure 4 (``dgmp.planar``).

Algorithm (Sec. 3.2.1)
----------------------
1. The collision-free guide points become nodes of the global graph; adjacent ones are joined
   when the straight edge between them is free. The connected pieces are the components C_i;
   each keeps only a node set, edges live in the global graph (:func:`guide_components`).
2. Each iteration draws a sample from the Gaussian mixture formed by the guide points and their
   covariances; every component extends its nearest node toward the sample by at most d_max;
   the new node joins that component and the global graph and is connected (RRG-style) to the
   nearby nodes of any component when those edges are free.
3. Dijkstra's algorithm from the start guide point to the goal guide point runs periodically;
   the planner is anytime and keeps the best path and a history of (samples, cost, seconds).

The edge cost (Sec. 3.2.2) is H_e(x1, x2) = Σ_{t=t1+1..t2} H(x1 + (x2 - x1)(t - t1)/(t2 - t1), t)
with t1 = k(x1), t2 = k(x2) and k(x) the time index of the nearest guide point
(:func:`edge_cost`, :func:`time_index`).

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
  default 2 d_max, twice the extension step). So every extension edge advances or goes back by
  at most a window of path length and a node's slot is inherited, window by window, from the
  component it grew out of. The window is symmetric because a component after a gap must grow
  *backward* in time into the gap (the goal component is the only one holding the goal); a
  one-sided window would pin its gap nodes to its first slot. Measured in arc length, not
  slots, it spans many slots where the robot is at rest and few where it moves fast. Edges
  stay directed forward in time by these slots (so a plan's slots never decrease). RRG
  connection edges are kept within the same window (``Roadmap.span_limit``): a connection
  between two passes would be the very jump the rule removes. Such an edge always pays H at
  every slot it spans, so it rarely survives in a converged plan, but without the cap it gives
  an early jumping plan (the sugar case "sugar-01": a first solution at 100 samples costing
  about 300 times the final one) and costs most of the planning time (its terms and its
  pruning; the same case ran 1.8 times longer to the same final cost). Cost of the rule: one
  windowed nearest search per new node (:func:`time_index_window`, vectorised; the window
  holds tens to hundreds of slots), about as fast as the k-d tree query it replaces.
* **Sampling** (Sec. 3.2.1, "mixture of Gaussians"): a slot t uniform in 0..T-1, then
  N(guide[t], cov_scale * guide_cov[t]). Samples outside the joint limits are *rejected*
  (the mixture truncated to the limits); after 20 rounds of rejection the rest are clipped.
  Samples are not collision-checked: as in RRT only the extension edge must be free.
* **Extension**: one RRT "extend" step of at most d_max from the component's nearest node;
  a new node whose edge is not free is dropped; a zero-length step is skipped. The paper gives
  no d_max; the default is 5% of the diagonal of the joint-limit box (0.071 on the unit
  square), set it in joint units for the robot.
* **Components that reach the same sample** (``share_nodes=True``, the default). A sample
  within d_max of the nearest nodes of several components is where each of them would add its
  new node; the paper does not say whether that is one node or several. We add one node, in
  the node sets of all those components, with an extension edge to each of their nearest nodes
  (likewise, two components extending from one shared node toward a farther sample share the
  new node; with the time rule ``"parent"`` only nodes of the same slot are shared). One node
  per component (``share_nodes=False``) makes exact copies that cost edges, neighbour queries
  and searches: at 100,000 samples on the canister 238,057 nodes for 82,438 configurations
  and 12.5 M edges, against 81,842 nodes and 3.6 M edges shared, which also found the cheaper
  path (cost 15,665 against 20,235; the jar 517.7 against 523.9). With shared nodes one
  k-nearest query of the global graph per sample gives every component's nearest node (the
  first of its members among the k_n nearest, :func:`component_nearest`; exact) and the RRG
  candidates of a node at the sample itself.
* **Connection radius** (RRG, Karaman & Frazzoli 2011): each new node is joined to the nodes
  within r_n = min(γ (log n / n)^(1/D), d_max), γ = gamma_factor · 2 (1 + 1/D)^(1/D)
  (vol(joint box) / ζ_D)^(1/D), keeping at most the k_n = ceil(k_factor · e (1 + 1/D) log n)
  nearest of them (the k-nearest RRG bound, as OMPL's RRG/PRM* do). The cap matters because
  the mixture samples far more densely than the uniform measure the γ bound assumes: without
  it the number of edges per node would grow with n. ``radius=`` fixes the radius instead;
  ``k_factor=None`` removes the cap. The edge to the node it was extended from is always kept.
* **Batches.** For speed an iteration processes B samples at once with B = clip(samples // 32,
  1, batch_max): nearest-node queries see the roadmap as it was at the start of the batch,
  radius connections also see the earlier new nodes of the same batch (so the components
  still meet within a batch). The first 32 samples are strictly sequential, and
  ``batch_max=1`` gives the sequential algorithm throughout. The extension edges of one batch
  go to ``in_collision`` / ``edge_free`` in one call each (eager: all candidate edges too),
  and the costs of all its new edges to ``cost`` in one call. So a batch adds at most about
  1/32 of the nodes a roadmap already has. ``batch_max`` is 256; nearest nodes are those at
  the start of a batch, so the batch size changes results slightly (see the benchmark
  ``python -m dgmp.bench plan``).
* **Dijkstra schedule** (:func:`dijkstra_schedule`): every ``dijkstra_every`` samples up to
  10 · dijkstra_every, then ten times per decade at the R10 preferred numbers (1, 1.25, 1.6, 2,
  2.5, 3.15, 4, 5, 6.3, 8 × 10^k), so the cost is known exactly at 1k, 10k and 100k samples
  (Figure 5's log axis), and at the end. Batches never straddle a checkpoint. Each run is
  pruned at the best cost so far (``limit=``), which cannot discard an improving path.
  Snapshots are taken at the first batch boundary at or after the requested count.
* **Reproducibility across budgets**: samples come from fixed chunks of 1024 draws, batch
  boundaries depend only on the sample count and the checkpoints, and a new node's r_n and
  k_n use the node count when it is added, so a run that differs only by a larger budget
  rebuilds the smaller run's roadmap and adds to it: its cost is never worse (tested).
* **Stopping**: the sample budget (default 100,000, the paper's), optionally seconds, and
  optionally convergence: stop when the best cost fell by at most ``converge_rtol`` (relative)
  over the last ``converge_window`` samples. When the guiding path is free (one component
  holds start and goal) the Dijkstra at sample 0 returns it and the planner returns at once.
* **Lazy edge validation** (``lazy=True``, the default; LazyPRM, Bohlin and Kavraki 2000):
  the extension edge of a new node is checked at once (it decides whether the node exists;
  the new end first, then the segment), but the RRG connection edges are stored *pending*
  with their costs and checked only when a Dijkstra run returns a path through them; an edge
  found in collision is deleted and Dijkstra repeated until the path is fully checked. When
  a deleted edge was the tree edge of its target, the other pending edges into the target and
  out of its parent are checked for the same repair, and so on from the tree edges among
  those found in collision: near an obstacle they mostly collide too (with
  ``share_nodes=False`` often between copies of one node), and deleting them one search at a
  time repaired the same subtree of tens of thousands of nodes 17-23 times per scheduled run
  (the canister at 100,000 samples with copies; 1-3 times now, with 1% more segments
  checked). Every search still returns a shortest free path (same costs; among equal-cost
  paths another may be kept, so far always through the same configurations). Each segment is
  checked at most once. Nodes never depend on connection edges, so the roadmap
  and every anytime cost equal the eager version's (``lazy=False``; tested on the planar
  problem and the robot), with 10-20 times fewer segments checked. Edge *costs* are still
  computed when an edge is added (Dijkstra needs them), except for pruned edges (next item).
* **Pruning** (when the problem has a ``cost_bound``, a cheap lower bound of H; for the robot
  the joint-angle term of H): once a solution of cost c* exists, a new edge spanning more than
  16 slots whose bounded cost already reaches c* is not added; no path through it can cost
  less than c*, so every anytime cost is unchanged (same history, tested); only the stored
  roadmap lacks those edges. The bound is summed over 16 evenly spaced terms of
  the edge first (a partial sum of positive terms is a bound), then over all of them; the
  robot's bound (``dgmp.planning.JointTermBound``) sums all of an edge's terms in closed form,
  O(1) per edge (a quadratic in the edge's end points, from prefix sums over the slots). This
  matters where the guiding path passes near the same configurations at distant times (a
  learned sugar model dips into the bowl and comes back): k(x) then joins configurations that
  are close in C-space but hundreds of slots apart, and those few edges, hopelessly expensive,
  held about 90% of all cost terms.
* **Collision contract**: ``in_collision(Q)[i]`` is True when configuration Q[i] collides;
  ``edge_free(A, B)[i]`` is True when the closed segment from A[i] to B[i] (endpoints
  included) is free; if ``edge_free`` has a method ``interior(A, B)``, it is called for
  segments between nodes (free end points) and need not check the end points again. The
  planner calls nothing but the problem's callables.
* **Storage**: nodes and edges live in flat growing numpy arrays (edge endpoints ``int32``,
  costs ``float64``, one state byte; no Python object per edge). Costs stay ``float64``: a
  plan's cost must equal its trajectory cost to 1e-12.
* **Shortest paths**: the distances from the start are kept between searches and repaired
  (:mod:`dgmp.fastpath`): the edges added since the last search lower them, an edge found in
  collision resets the subtree that hung from it. The result is a Dijkstra's over the current
  roadmap (:meth:`Roadmap.shortest_path_dijkstra`, scipy's, is the tests' reference) at a
  fraction of the cost: lazy validation searches several times per scheduled run.
* **Nearest-neighbour structure**: a k-d tree that grows by insertion (full leaves split,
  nothing is rebuilt), one for the global graph and one per component, queried by compiled
  code (:mod:`dgmp.fastknn`).

References
----------
Ye, G. and Alterovitz, R. Demonstration-Guided Motion Planning, Sec. 3.2.
Karaman, S. and Frazzoli, E. (2011). Sampling-based algorithms for optimal motion planning.
Bohlin, R. and Kavraki, L. E. (2000). Path planning using lazy PRM. ICRA.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from time import perf_counter
from typing import Callable

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from dgmp import check_engine, fastknn, fastpath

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
        :meth:`dgmp.model.CostMetric.edge_sums`).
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
        with the reference MC-RRM (:mod:`dgmp.mcrrm_reference`).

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


def _edge_terms(X1, X2, t1, t2, max_terms: int | None = None):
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
    P, tt, offsets = _edge_terms(X1, X2, t1, t2)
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
    P, tt, _ = _edge_terms(Xn[:-1], Xn[1:], tn[:-1], tn[1:])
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
# Growing storage and nearest neighbours
# --------------------------------------------------------------------------------------------

class GrowingArray:
    """A numpy array that grows geometrically (amortised O(1) appends).

    Parameters
    ----------
    shape_tail : tuple of int
        Shape of one row (``()`` for a 1-D array).
    dtype : numpy dtype
    capacity : int
        Initial number of rows.
    growth : float
        Capacity factor when full (1.5: during a reallocation at most 2.5 times the data
        are held, against 3 times for doubling).
    """

    def __init__(self, shape_tail=(), dtype=float, capacity=1024, growth: float = 1.5):
        self.data = np.empty((capacity, *shape_tail), dtype=dtype)
        self.n = 0
        self.growth = growth

    def append(self, values) -> np.ndarray:
        """Append rows; return their indices (k,) int64."""
        values = np.asarray(values, dtype=self.data.dtype)
        k = len(values)
        self.data = _fit(self.data, self.n + k, self.n, self.growth)
        self.data[self.n:self.n + k] = values
        self.n += k
        return np.arange(self.n - k, self.n)

    def view(self) -> np.ndarray:
        """The stored rows (a view, shape (n, *shape_tail))."""
        return self.data[:self.n]

    @property
    def nbytes(self) -> int:
        """Bytes allocated (capacity, not just the stored rows)."""
        return self.data.nbytes


class NeighbourIndex:
    """Nearest and k-nearest-within-radius queries over a growing point set.

    A k-d tree that grows by insertion (:class:`dgmp.fastknn.KDTree`: new points go down to a
    leaf, a full leaf splits, nothing is rebuilt), queried by compiled code with one heap of
    the k best. Insertion costs O(depth) per point.

    Parameters
    ----------
    dim : int
        Dimension D of the points.
    leaf : int
        Most points of a leaf of the tree.
    """

    def __init__(self, dim: int, leaf: int = fastknn.LEAF):
        self.dim = dim
        self.tree = fastknn.KDTree(dim, leaf)

    @property
    def n(self) -> int:
        """Number of points."""
        return self.tree.n

    def add(self, X: np.ndarray, ids: np.ndarray) -> None:
        """Insert points X (k, D) with integer labels ids (k,)."""
        self.tree.add(X, ids)

    def query(self, Q: np.ndarray, k: int, radius: float = np.inf):
        """The at most k nearest points within ``radius`` of each query point.

        Parameters
        ----------
        Q : ndarray, shape (M, D)
        k : int
            At least 1.
        radius : float

        Returns
        -------
        dist : ndarray, shape (M, k'), k' = min(k, number of points)
            Distances, ascending, ``inf`` where fewer than k' points qualify.
        ids : ndarray, shape (M, k'), int
            Their labels, -1 where missing; equal distances in increasing label order.
        """
        if k < 1:
            raise ValueError(f"k: must be >= 1, got {k}")
        Q = np.ascontiguousarray(Q, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != self.dim:
            raise ValueError(f"Q: expected shape (M, {self.dim}), got {Q.shape}")
        kk = min(int(k), self.n)
        if kk == 0:
            return np.full((len(Q), 0), np.inf), np.full((len(Q), 0), -1, dtype=np.int64)
        return self.tree.query(Q, kk, radius)

    def nearest(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (M,) and label (M,) of the nearest point to each of Q (M, D)."""
        d, j = self.query(Q, 1)
        if d.shape[1] == 0:
            return np.full(len(Q), np.inf), np.full(len(Q), -1, dtype=np.int64)
        return d[:, 0], j[:, 0]


def component_nearest(index: NeighbourIndex, member: np.ndarray, comps: list, Q: np.ndarray,
                      k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest node of each component to each query point, through one query of the union.

    The k nearest points of ``index`` (the union of the components' node sets) are fetched
    once; a component's nearest point is the first of its members among them (the same point,
    ties included, as its own index returns: both order by distance, then label). Only the
    components with no member among the k are queried in their own index.

    Parameters
    ----------
    index : NeighbourIndex
        All the nodes, labelled 0..n-1.
    member : ndarray of bool, shape (n, C)
        ``member[i, c]``: node i is in component c.
    comps : list of NeighbourIndex
        The C components' indices (same labels).
    Q : ndarray, shape (M, D)
    k : int
        Points fetched per query (at least 1).

    Returns
    -------
    near : ndarray of int64, shape (M, C)
        Label of each component's nearest node.
    dist, labels : ndarray, shape (M, k')
        The k' = min(k, n) nearest nodes of the union (:meth:`NeighbourIndex.query`).
    """
    dist, lab = index.query(Q, k)
    near = fastknn.first_members(lab, member)                     # -1: none among the k'
    for c in np.flatnonzero((near < 0).any(axis=0)):
        miss = near[:, c] < 0
        near[miss, c] = comps[c].nearest(Q[miss])[1]
    return near, dist, lab


def _fit(a: np.ndarray, n: int, used: int | None = None, growth: float = 1.5) -> np.ndarray:
    """``a`` if it holds n rows, else a larger copy of its first ``used`` rows (default all):
    ``max(n, growth len(a) + 1)`` rows, the rest uninitialised."""
    if len(a) >= n:
        return a
    used = len(a) if used is None else used
    out = np.empty((max(n, int(growth * len(a)) + 1), *a.shape[1:]), dtype=a.dtype)
    out[:used] = a[:used]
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


# --------------------------------------------------------------------------------------------
# The roadmap (global graph) shared by MC-RRM and PRM
# --------------------------------------------------------------------------------------------

@dataclass
class RoadmapSnapshot:
    """The roadmap at one sample count, for plotting (Figure 4).

    Attributes
    ----------
    samples : int
        Samples drawn so far.
    nodes : ndarray, shape (n, D)
    edges : ndarray, shape (m, 2), int32
        Directed edges (source, target) not known to collide; a level edge appears in both
        directions.
    component : ndarray, shape (n,), int
        Component C_i of each node (the first that reached it, when several share it), -1 for
        nodes not from a component.
    sample_points : ndarray, shape (s, D)
        The raw samples drawn.
    pending : ndarray, shape (m,), bool
        Edges not collision-checked yet (lazy roadmaps; all False for an eager one).
    """

    samples: int
    nodes: np.ndarray
    edges: np.ndarray
    component: np.ndarray
    sample_points: np.ndarray
    pending: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))


PRUNE_RTOL = 1e-6
"""Relative margin by which a closed-form edge bound must exceed the best cost to prune the edge."""

PENDING, FREE, BLOCKED = 0, 1, fastpath.BLOCKED
"""Edge status codes of :class:`Roadmap` (the low two bits of its state byte)."""
_STATUS = fastpath.STATUS_MASK
_TWIN_NEXT, _TWIN_PREV = 4, 8  # a level pair's two directions are stored at e, e + 1


@dataclass
class LazyStats:
    """Work counters of a :class:`Roadmap` (how much the lazy evaluation saved).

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


class Roadmap:
    """The global graph: nodes with slots and component labels, directed weighted edges.

    Edges are stored in flat growing arrays (``int32`` endpoints, ``float64`` costs, one
    ``uint8`` state byte each); there is no Python object per node or edge.

    Lazy edge validation (``lazy=True``, LazyPRM after Bohlin and Kavraki 2000): the RRG
    connection edges are stored *pending*, with their cost but unchecked. Edges known to be
    free (the extension edge a node was grown along, the guide's own edges) are stored free.
    :meth:`shortest_path` runs Dijkstra over every edge not known to collide, checks the
    pending edges of the path it returns in one ``edge_free`` call, marks them free or
    blocked (a level pair's two directions share one check), and repeats until the returned
    path has only free edges. Each segment is checked at most once. The result is a shortest
    path of the roadmap the eager version builds (same nodes, since node creation never
    depends on connection edges; same free edges): any cheaper path would use an edge that
    is free, hence still in the graph, and Dijkstra would have returned it.

    Parameters
    ----------
    problem : PlanningProblem
    d_max : float
        Cap on the connection radius (same units as the joints).
    radius : float, optional
        Fixed connection radius; None for the shrinking RRG radius (see module docstring).
    gamma_factor : float
        Factor on the RRG constant γ*.
    k_factor : float or None
        Factor on the k-nearest RRG bound e (1 + 1/D) log n; None for no cap.
    lazy : bool
        Lazy validation of the connection edges (default) or eager checks when they are added.
    """

    def __init__(self, problem: PlanningProblem, d_max: float, radius: float | None = None,
                 gamma_factor: float = 1.0, k_factor: float | None = 1.0, lazy: bool = True):
        self.problem = problem
        D = problem.dim
        self.d_max = d_max
        self.radius = radius
        self.k_factor = k_factor
        self.lazy = bool(lazy)
        zeta = math.pi ** (D / 2) / math.gamma(D / 2 + 1)  # volume of the unit D-ball
        vol = float(np.prod(problem.upper - problem.lower))
        self.gamma = gamma_factor * 2.0 * (1 + 1 / D) ** (1 / D) * (vol / zeta) ** (1 / D)
        self._X = GrowingArray((D,), float)
        self._t = GrowingArray((), np.int64)
        self._label = GrowingArray((), np.int32)
        # cost(x, k) of each node at its slot k, the last term of every edge into it, when the
        # cost sums edges itself (``edge_sums``)
        self._h = (GrowingArray((), float) if hasattr(problem.cost, "edge_sums") else None)
        self._src = GrowingArray((), np.int32, 4096)
        self._dst = GrowingArray((), np.int32, 4096)
        self._w = GrowingArray((), float, 4096)
        self._state = GrowingArray((), np.uint8, 4096)
        self.index = NeighbourIndex(D)
        self.stats = LazyStats()
        self.prune_limit = np.inf  # the best path cost so far (set by run_anytime)
        # shortest paths kept between searches (dgmp.fastpath): out-edge rows of the first
        # _out.m edges (in-edge rows brought up to date when a search finds an edge blocked),
        # distances and tree edges from _sp_start over the first _sp_m edges
        self._out = fastpath.Adjacency()
        self._in = fastpath.Adjacency()
        self._dist = np.zeros(0)
        self._pred = np.zeros(0, dtype=np.int64)
        self._sp_start = -1
        self._sp_m = 0
        # time rule "parent" (module docstring): connection edges whose slots lie more than
        # span_limit apart in arc length along the guide (span_arclength, (T,)) are not added
        self.span_limit = None
        self.span_arclength = None

    @property
    def n(self) -> int:
        """Number of nodes."""
        return self._X.n

    @property
    def m(self) -> int:
        """Number of directed edges stored (blocked ones included)."""
        return self._w.n

    @property
    def nodes(self) -> np.ndarray:
        """Node configurations, shape (n, D) (a view)."""
        return self._X.view()

    @property
    def times(self) -> np.ndarray:
        """Node slots, shape (n,) (a view)."""
        return self._t.view()

    @property
    def labels(self) -> np.ndarray:
        """Node component labels, shape (n,) (a view)."""
        return self._label.view()

    @property
    def status(self) -> np.ndarray:
        """Edge status (m,) uint8: PENDING, FREE or BLOCKED (a copy)."""
        return self._state.view() & _STATUS

    @property
    def nbytes(self) -> int:
        """Bytes allocated by the node and edge arrays and the kept shortest paths (not the
        neighbour index)."""
        return sum(a.nbytes for a in (self._X, self._t, self._label, self._src, self._dst,
                                      self._w, self._state, self._out, self._in, self._dist,
                                      self._pred))

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Directed edges not known to collide, and which of them are pending.

        Returns
        -------
        edges : ndarray, shape (m', 2), int32
            (source, target) pairs (a copy).
        pending : ndarray, shape (m',), bool
        """
        status = self.status
        keep = status != BLOCKED
        return (np.stack([self._src.view()[keep], self._dst.view()[keep]], axis=1),
                status[keep] == PENDING)

    def connection_rule(self, n) -> tuple[np.ndarray, np.ndarray]:
        """Connection radius r_n and neighbour cap k_n for a roadmap of n nodes (RRG, Sec. 3.2.1).

        Parameters
        ----------
        n : int or ndarray of int
            Node counts (a new node uses the count including itself).

        Returns
        -------
        r, k : ndarray (float), ndarray (int), shaped like n
        """
        n = np.maximum(np.asarray(n, dtype=float), 2.0)
        D = self.problem.dim
        if self.radius is not None:
            r = np.full(n.shape, float(self.radius))
        else:
            r = np.minimum(self.gamma * (np.log(n) / n) ** (1 / D), self.d_max)
        if self.k_factor is None:
            k = n.astype(np.int64)
        else:
            k = np.maximum(1, np.ceil(self.k_factor * math.e * (1 + 1 / D) * np.log(n)))
        return r, k.astype(np.int64)

    def add_nodes(self, X: np.ndarray, t: np.ndarray, label) -> np.ndarray:
        """Append nodes (not yet in the neighbour index); return their ids."""
        ids = self._X.append(X)
        self._t.append(t)
        self._label.append(np.broadcast_to(np.asarray(label, dtype=np.int32), (len(X),)))
        if self._h is not None:               # H at each node's own slot: edges' last terms
            self._h.append(checked_cost(self.problem, self.nodes[ids], self.times[ids]))
        return ids

    def add_pairs(self, a: np.ndarray, b: np.ndarray, free: bool = True) -> None:
        """Add the directed edges of node pairs (a[i], b[i]), forward in time, with costs.

        A pair gives a -> b when k(a) < k(b), b -> a when k(b) < k(a), and both when level
        (stored next to each other). ``free``: the segments are known to be collision-free;
        otherwise they are stored pending (lazy validation).
        """
        a = np.asarray(a, dtype=np.int64)
        b = np.asarray(b, dtype=np.int64)
        if len(a) == 0:
            return
        t = self.times
        src, dst, state = fastpath.directed_edges(a, b, t, FREE if free else PENDING,
                                                  _TWIN_NEXT, _TWIN_PREV)
        M = len(src)
        X = self.nodes
        h = None if self._h is None else self._h.view()
        w = edge_cost(self.problem, X, X, t[src], t[dst], src, dst, h, None if h is None else t)
        self._src.append(src)
        self._dst.append(dst)
        self._w.append(w)
        self._state.append(state)
        self.stats.edges_added += M

    def prune(self, a: np.ndarray, b: np.ndarray, min_terms: int = 16) -> np.ndarray:
        """Which node pairs (a[i], b[i]) may still be on a path cheaper than ``prune_limit``.

        A pair whose edge spans more than ``min_terms`` slots is dropped when its bounded cost
        (``problem.cost_bound`` summed over the edge's terms like :func:`edge_cost`) reaches
        the limit: every edge cost is positive, so a path through it cannot cost less than the
        best path found so far. Shorter edges (most of them) are always kept: bounding them
        would cost about as much as it saves. The bound is first summed over at most
        ``min_terms`` evenly spaced terms (a partial sum of positive terms is a bound too),
        then over all terms of the edges that pass. A bound with an ``edge_sum`` method
        (:class:`dgmp.planning.JointTermBound`) gives the whole sum of each edge in closed form
        instead, and an edge is dropped when it reaches the limit by a relative margin of
        ``PRUNE_RTOL`` (the closed form's rounding is far below it). Without a bound or before
        the first solution every pair is kept.

        Returns
        -------
        ndarray, shape (len(a),), bool
        """
        a = np.asarray(a, dtype=np.int64)
        b = np.asarray(b, dtype=np.int64)
        keep = np.ones(len(a), dtype=bool)
        bound = self.problem.cost_bound
        if bound is None or not np.isfinite(self.prune_limit) or len(a) == 0:
            return keep
        X, t = self.nodes, self.times
        ta, tb = t[a], t[b]
        s, d = np.where(ta <= tb, a, b), np.where(ta <= tb, b, a)
        long = np.flatnonzero(np.abs(tb - ta) > min_terms)  # never level
        edge_sum = getattr(bound, "edge_sum", None)
        if edge_sum is not None and long.size:  # the whole sum in closed form, O(1) per edge
            lb = edge_sum(X[s[long]], X[d[long]], t[s[long]], t[d[long]])
            keep[long[lb >= self.prune_limit * (1.0 + PRUNE_RTOL)]] = False
        for max_terms in (min_terms, None) if edge_sum is None else ():  # term by term
            if long.size == 0:
                break
            P, tt, offsets = _edge_terms(X[s[long]], X[d[long]], t[s[long]], t[d[long]],
                                         max_terms=max_terms)
            lb = np.add.reduceat(np.asarray(bound(P, tt), dtype=float), offsets)
            out = lb >= self.prune_limit
            keep[long[out]] = False
            long = long[~out]
        self.stats.edges_pruned += int(np.count_nonzero(~keep))
        return keep

    def connect(self, ids: np.ndarray, parents: np.ndarray | None = None,
                known: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> None:
        """Connect new nodes to the roadmap (RRG step) and insert them in the neighbour index.

        Each new node is joined to the at most k_n nearest nodes within r_n among the indexed
        nodes and the earlier nodes of ``ids``: eagerly when ``edge_free`` accepts the edge (one
        call for all), or lazily (stored pending). ``parents`` (M,) or (M, P), -1 padded: the
        nodes already known to be joined to ``ids[i]`` by a free edge (the extension edges);
        those edges are added as free and left out of the RRG candidates. ``known`` = (has (M,)
        bool, dist (M, K'), labels (M, K')): for the nodes with ``has``, the nearest indexed
        nodes as :meth:`NeighbourIndex.query` returns them with no radius and K' at least the
        largest k_n of the batch (the index as it is now); the others are queried.
        """
        M = len(ids)
        if M == 0:
            return
        X = self.nodes
        Xn = X[ids]
        par = (np.full((M, 1), -1, dtype=np.int64) if parents is None
               else np.asarray(parents, dtype=np.int64).reshape(M, -1))
        r, k = self.connection_rule(ids + 1)  # the rule for the node count when each is added
        kmax, rmax = int(k.max()), float(r.max())
        K = min(kmax, self.index.n)  # the columns of a query for kmax
        if known is None:
            d_old, j_old = self.index.query(Xn, kmax, rmax)
        else:  # the same rows: the first K columns (those beyond r.max() are dropped below)
            has, d_kn, j_kn = known
            if d_kn.shape[1] < K:
                raise ValueError(f"known: {d_kn.shape[1]} columns, the batch needs {K}")
            d_old, j_old = np.empty((M, K)), np.empty((M, K), dtype=np.int64)
            d_old[has], j_old[has] = d_kn[has, :K], j_kn[has, :K]
            miss = ~has
            if miss.any():
                d_old[miss], j_old[miss] = self.index.query(Xn[miss], kmax, rmax)
        a, b = fastknn.connection_pairs(  # at most k_n within r_n, earlier new nodes included
            d_old, j_old, np.ascontiguousarray(Xn), ids.astype(np.int64),
            np.ascontiguousarray(par), r.astype(float), k.astype(np.int64))
        if self.span_limit is not None:  # no connection jumps between passes of a loop
            s, t = self.span_arclength, self.times
            near = np.abs(s[t[a]] - s[t[b]]) <= self.span_limit
            a, b = a[near], b[near]
        keep = self.prune(a, b)  # edges that cannot improve the best path are not added
        a, b = a[keep], b[keep]
        if self.lazy:
            self.add_pairs(a, b, free=False)  # checked only if a shortest path uses them
        else:
            free = checked_edge_free(self.problem, X[a], X[b], ends_free=True)  # one batch
            self.stats.segments_checked += len(a)
            self.stats.segments_blocked += int(np.count_nonzero(~free))
            self.add_pairs(a[free], b[free])
        if parents is not None:
            row, col = np.nonzero(par >= 0)   # node by node, its parents in order
            pa, pb = ids[row], par[row, col]
            keep = self.prune(pa, pb)
            self.add_pairs(pa[keep], pb[keep])
        self.index.add(Xn, ids)

    def _graph(self) -> tuple[csr_matrix, np.ndarray]:
        """CSR matrix of the edges (blocked ones at cost ``inf``) and the edge id of each entry:
        the kept out-edge rows (:class:`dgmp.fastpath.Adjacency`), brought up to date."""
        n, m = self.n, self.m
        w, state = self._w.view(), self._state.view()
        self._out.extend(self._src.view(), self._dst.view(), w, state, n)
        order = self._out.eid[:m]
        G = csr_matrix((w[order], self._out.end[:m], self._out.ptr), shape=(n, n))
        G.data[(state[order] & _STATUS) == BLOCKED] = np.inf  # deleted
        return G, order

    def _path_entries(self, G: csr_matrix, path: np.ndarray) -> np.ndarray:
        """CSR entry index of each edge path[i] -> path[i+1], shape (p - 1,)."""
        u, v = path[:-1], path[1:]
        lo, n = G.indptr[u].astype(np.int64), np.diff(G.indptr)[u].astype(np.int64)
        edge = np.repeat(np.arange(len(u)), n)                  # the row entries of every edge
        entry = lo[edge] + np.arange(edge.size) - np.repeat(np.cumsum(n) - n, n)
        hit = np.flatnonzero(G.indices[entry] == v[edge])
        first = np.unique(edge[hit], return_index=True)[1]      # the first match in each row
        return entry[hit[first]]

    def _validate(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Collision-check pending edges e (one call), record the result; return free (k,)
        and the edges now blocked, the other directions of level pairs included."""
        X = self.nodes
        src, dst = self._src.view(), self._dst.view()
        free = checked_edge_free(self.problem, X[src[e]], X[dst[e]], ends_free=True)
        state = self._state.data
        new = np.where(free, FREE, BLOCKED).astype(np.uint8)
        state[e] = (state[e] & ~np.uint8(_STATUS)) | new
        blocked = [e[~free]]
        for flag, step in ((_TWIN_NEXT, 1), (_TWIN_PREV, -1)):  # the other direction too
            has = (state[e] & flag) != 0
            twin = e[has] + step
            state[twin] = (state[twin] & ~np.uint8(_STATUS)) | new[has]
            blocked.append(twin[~free[has]])
        self.stats.segments_checked += len(e)
        self.stats.segments_blocked += int(np.count_nonzero(~free))
        return free, np.concatenate(blocked)

    def _sync_paths(self, start: int) -> None:
        """Bring the kept distances from ``start`` up to the current nodes and edges."""
        n, m = self.n, self.m
        k = len(self._dist)
        if k < n:                             # new nodes: unreached
            self._dist, self._pred = _fit(self._dist, n), _fit(self._pred, n)
            self._dist[k:] = np.inf
            self._pred[k:] = -1
        src, dst = self._src.view(), self._dst.view()
        w, state = self._w.view(), self._state.view()
        self._out.extend(src, dst, w, state, n)  # the in-edge rows only when a repair needs them
        if start != self._sp_start:          # another start: from scratch
            self._dist[:] = np.inf
            self._pred[:] = -1
            self._dist[start] = 0.0
            self._sp_start, self._sp_m = start, 0
        fastpath.insert(self._sp_m, m, src, dst, w, state, self._out, self._dist[:n],
                        self._pred[:n])
        self._sp_m = m

    def shortest_path(self, start: int, goal: int, limit: float = np.inf):
        """Shortest path from ``start`` to ``goal`` over the directed graph, with lazy validation.

        The distances of the last call are repaired for the edges added since and for those
        found blocked (:mod:`dgmp.fastpath`), the result of a Dijkstra over the roadmap
        (:meth:`shortest_path_dijkstra`, the reference).

        Parameters
        ----------
        start, goal : int
            Node ids.
        limit : float
            Paths costing more than this are not returned (the best cost so far).

        Returns
        -------
        cost : float
            ``inf`` when the goal is unreachable within ``limit``.
        path : ndarray, shape (p,), int
            Node ids from start to goal, every edge collision-free (empty when unreachable).
        """
        self._sync_paths(start)
        src, dst = self._src.view(), self._dst.view()
        while True:
            self.stats.dijkstra_runs += 1
            cost = float(self._dist[goal])
            if not (np.isfinite(cost) and cost <= limit):
                return np.inf, np.zeros(0, dtype=np.int64)
            e = fastpath.tree_edges(self._pred, src, start, goal)
            path = np.concatenate([[start], dst[e]]).astype(np.int64)
            status = self._state.data[e] & _STATUS
            pending = status == PENDING
            if not pending.any():
                return cost, path
            free, blocked = self._validate(e[pending])
            if free.all():
                return cost, path
            self._in.extend(dst, src, self._w.view(), self._state.view(), self.n)
            new = blocked
            while new.size:  # tree edges blocked: the other pending edges into the cut nodes
                # and out of their parents, likely blocked too (the same obstacle), are checked
                # for the same repair, and so on from the tree edges among them
                cut = new[self._pred[dst[new]] == new]
                near = np.concatenate([self._in.row_edges(dst[cut]),
                                       self._out.row_edges(src[cut])])
                near = np.unique(near[(self._state.data[near] & _STATUS) == PENDING])
                new = self._validate(near)[1] if near.size else near
                blocked = np.concatenate([blocked, new])
            fastpath.block(blocked, src, dst, self._out, self._in, self._dist[:self.n],
                           self._pred[:self.n])

    def shortest_path_dijkstra(self, start: int, goal: int, limit: float = np.inf):
        """:meth:`shortest_path` (same arguments and result) by a Dijkstra over the whole
        roadmap at every search (scipy's; the reference of the tests)."""
        G, order = self._graph()
        while True:
            dist, pred = dijkstra(G, directed=True, indices=start, return_predecessors=True,
                                  limit=limit)
            self.stats.dijkstra_runs += 1
            if not np.isfinite(dist[goal]):
                return np.inf, np.zeros(0, dtype=np.int64)
            path = [goal]
            while path[-1] != start:
                path.append(pred[path[-1]])
            path = np.array(path[::-1], dtype=np.int64)
            entries = self._path_entries(G, path)
            e = order[entries]
            status = self._state.data[e] & _STATUS
            pending = status == PENDING
            if pending.any():
                status[pending] = np.where(self._validate(e[pending])[0], FREE, BLOCKED)
            blocked = status == BLOCKED  # just found, or the twin of an edge found earlier
            if not blocked.any():
                return float(dist[goal]), path
            G.data[entries[blocked]] = np.inf  # delete, and search again

    def snapshot(self, samples: int, sample_points: np.ndarray) -> RoadmapSnapshot:
        """Copy of the roadmap for plotting."""
        edges, pending = self.edges()
        return RoadmapSnapshot(samples, self.nodes.copy(), edges, self.labels.copy(),
                               np.array(sample_points, copy=True), pending)


# --------------------------------------------------------------------------------------------
# Plans and the anytime driver
# --------------------------------------------------------------------------------------------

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
        if self.time_rule not in ("nearest", "parent"):
            raise ValueError(f"time_rule: expected 'nearest' or 'parent', got {self.time_rule!r}")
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


def run_anytime(problem: PlanningProblem, roadmap: Roadmap, grow: Callable[[int], np.ndarray],
                start: int, goal: int, options, batch_size: Callable[[int], int],
                method: str, clock_start: float, return_if_solved_at_zero: bool = False) -> Plan:
    """Grow a roadmap by batches of samples and run Dijkstra on a schedule (anytime planning).

    Parameters
    ----------
    problem : PlanningProblem
    roadmap : Roadmap
        Already initialised (start and goal nodes present).
    grow : callable
        ``grow(B) -> (B, D)`` draws B samples, adds their nodes and edges, returns the samples.
    start, goal : int
        Node ids of the start and goal.
    options : MCRRMOptions or baselines.PRMOptions
        Budget, schedule and snapshot fields.
    batch_size : callable
        ``batch_size(samples) -> B``, the batch rule.
    method : str
        Name stored in the plan.
    clock_start : float
        ``time.perf_counter()`` when planning started.
    return_if_solved_at_zero : bool
        Return as soon as the first Dijkstra (before any sample) finds a path (MC-RRM's free
        guiding path) costing at most ``options.converge_below`` (when set; the paper's free
        guide always does, a guide repaired around an obstacle need not).

    Returns
    -------
    Plan
    """
    o = options
    samples = 0
    drawn = GrowingArray((problem.dim,), float)
    snaps = sorted(set(int(s) for s in o.snapshots))
    snapshots = []
    best, best_path = np.inf, np.zeros(0, dtype=np.int64)
    history: list[tuple[int, float, float]] = []
    checkpoints = dijkstra_schedule(o.dijkstra_every, o.max_samples).tolist()
    last_dijkstra = -1
    while True:
        # Batch boundaries depend only on the sample count and the checkpoints, so a run with
        # a larger budget repeats a smaller run's roadmap and history.
        elapsed = perf_counter() - clock_start
        out_of_time = o.max_seconds is not None and elapsed >= o.max_seconds
        done = samples >= o.max_samples or out_of_time
        if snaps and snaps[0] <= samples:
            while snaps and snaps[0] <= samples:
                snaps.pop(0)
            snapshots.append(roadmap.snapshot(samples, drawn.view()))
        converged = False
        due = bool(checkpoints) and checkpoints[0] <= samples
        while checkpoints and checkpoints[0] <= samples:
            checkpoints.pop(0)
        if due or (done and last_dijkstra != samples):
            cost, path = roadmap.shortest_path(start, goal, limit=best)
            last_dijkstra = samples
            if cost < best:
                best, best_path = cost, path
                roadmap.prune_limit = best  # edges that cannot beat it are no longer added
            if getattr(o, "progress", None) is not None:
                o.progress(samples, best, perf_counter() - clock_start)
            if np.isfinite(best):
                history.append((samples, best, perf_counter() - clock_start))
                if o.converge_window is not None:
                    converged = ((o.converge_below is None or best <= o.converge_below)
                                 and has_converged(history, o.converge_window, o.converge_rtol))
            if (samples == 0 and return_if_solved_at_zero and np.isfinite(best)
                    and (o.converge_below is None or best <= o.converge_below)):
                done = True  # a free guide that is plausible (a repaired one may not be)
        if done or converged:
            break
        B = min(batch_size(samples), checkpoints[0] - samples)
        drawn.append(grow(B))
        samples += B
    if np.isfinite(best):
        q, t = expand_path(roadmap.nodes[best_path], roadmap.times[best_path])
        status = "solved"
    else:
        q, t = np.zeros((0, problem.dim)), np.zeros(0, dtype=np.int64)
        status = "no_solution"
    edges, pending = roadmap.edges()
    return Plan(q=q, t=t, cost=float(best), status=status, history=history, samples=samples,
                seconds=perf_counter() - clock_start, method=method,
                nodes=roadmap.nodes.copy(), edges=edges,
                component=roadmap.labels.astype(np.int64), sample_points=drawn.view().copy(),
                path_nodes=best_path, node_times=roadmap.times.copy(), snapshots=snapshots,
                pending=pending, stats=roadmap.stats)


# --------------------------------------------------------------------------------------------
# MC-RRM
# --------------------------------------------------------------------------------------------

def plan_mcrrm(problem: PlanningProblem, options: MCRRMOptions = MCRRMOptions(),
               rng: np.random.Generator | int | None = None) -> Plan:
    """Plan with MC-RRM from ``guide[0]`` to ``guide[-1]`` (Sec. 3.2.1).

    Parameters
    ----------
    problem : PlanningProblem
    options : MCRRMOptions
    rng : numpy.random.Generator or int or None
        Random source (an int is a seed).

    Returns
    -------
    Plan
        ``status`` "no_solution" (not an exception) when no path is found within the budget.

    Raises
    ------
    ValueError
        When the start or the goal is in collision.
    """
    clock = perf_counter()
    rng = np.random.default_rng(rng)
    check_endpoints(problem)
    o = options
    d_max = default_d_max(problem) if o.d_max is None else float(o.d_max)
    rm = Roadmap(problem, d_max, o.radius, o.gamma_factor, o.k_factor, o.lazy)

    # Initialisation: free guide points as nodes, components C_i (Sec. 3.2.1)
    labels = guide_components(problem)
    slots = np.flatnonzero(labels >= 0)
    ids = rm.add_nodes(problem.guide[slots], slots, labels[slots])
    same = labels[slots[:-1]] == labels[slots[1:]]  # consecutive free points, joined edge
    rm.add_pairs(ids[:-1][same], ids[1:][same])
    rm.index.add(problem.guide[slots], ids)
    n_comp = int(labels.max()) + 1
    comps = []
    for c in range(n_comp):
        index = NeighbourIndex(problem.dim)
        mine = labels[slots] == c
        index.add(problem.guide[slots][mine], ids[mine])
        comps.append(index)
    start, goal = int(ids[0]), int(ids[-1])

    stream = SampleStream(lambda n: sample_guide_mixture(problem, n, rng, o.cov_scale))
    arclength = guide_arclength(problem)
    window = 2.0 * d_max if o.time_window is None else float(o.time_window)
    if o.time_rule == "parent":
        rm.span_limit, rm.span_arclength = window, arclength

    # with shared nodes, one k-nearest query of the global graph per sample serves both the
    # components' nearest nodes (component_nearest) and the RRG candidates of a new node at the
    # sample itself (Roadmap.connect, ``known``)
    fused = o.share_nodes and o.k_factor is not None
    member = GrowingArray((n_comp,), bool)  # node i in the node set of C_c (read when fused)
    if fused:
        member.append(labels[slots][:, None] == np.arange(n_comp))

    def grow(B: int) -> np.ndarray:
        S = stream.take(B)  # samples of the Gaussian mixture of the guide points (Sec. 3.2.1)
        if fused:  # k_n for the most nodes this batch can reach: Roadmap.connect's columns
            kq = int(rm.connection_rule(rm.n + B * n_comp)[1])
            near, dS, jS = component_nearest(rm.index, member.view(), comps, S, kq)
        else:
            near = np.stack([c.nearest(S)[1] for c in comps], axis=1)  # (B, n_comp) per C_i
        parent = near.reshape(-1)
        comp = np.tile(np.arange(n_comp), B)
        sample = np.repeat(np.arange(B), n_comp)
        Xp = rm.nodes[parent]
        v = S[sample] - Xp
        dist = np.linalg.norm(v, axis=1)
        step = np.minimum(1.0, d_max / np.maximum(dist, 1e-300))  # extend by at most d_max
        Xnew = Xp + step[:, None] * v
        move = dist > 1e-12 * d_max
        Xp, Xnew, parent, comp = Xp[move], Xnew[move], parent[move], comp[move]
        sample, reach = sample[move], step[move] >= 1.0
        if o.share_nodes:  # one node per reached sample, one per (sample, parent) otherwise
            Xnew[reach] = S[sample[reach]]
            key = sample * (rm.n + 1) + np.where(reach, 0, parent + 1)
            _, first, inv = np.unique(key, return_index=True, return_inverse=True)
        else:
            first = inv = np.arange(len(Xnew))
        # extension edges decide whether a node exists: always checked at once, the new end
        # first (a colliding end spares the check of the segment)
        ok = ~checked_in_collision(problem, Xnew[first])[inv]
        rm.stats.segments_checked += int(np.count_nonzero(ok))
        ok[ok] = checked_edge_free(problem, Xp[ok], Xnew[ok], ends_free=True)
        Xnew, parent, comp, sample, reach = Xnew[ok], parent[ok], comp[ok], sample[ok], reach[ok]
        if o.time_rule == "parent":  # k(x) near the parent's slot (module docstring, loops)
            tnew = time_index_window(problem, Xnew, rm.times[parent], window, arclength)
        if o.share_nodes:
            key = key[ok]
            if o.time_rule == "parent":  # a node per slot too: copies may differ in time
                key = key * (problem.T + 1) + tnew
            own, node_of = _groups(key)
        else:
            own = node_of = np.arange(len(Xnew))
        if o.time_rule != "parent":
            tnew = np.zeros(len(Xnew), dtype=np.int64)
            tnew[own] = time_index(problem, Xnew[own])  # k(x): nearest guide point (Sec. 3.2.2)
        new = rm.add_nodes(Xnew[own], tnew[own], comp[own])
        parents = _parent_rows(node_of, parent, len(own)) if o.share_nodes else parent
        known = None
        if fused:
            rows = np.zeros((len(own), n_comp), dtype=bool)
            rows[node_of, comp] = True
            member.append(rows)
            at = sample[own]
            known = (reach[own], dS[at], jS[at])
        rm.connect(new, parents, known)  # joins C_i and the global graph, RRG edges to any C_j
        node = new[node_of]
        for c in range(n_comp):
            mine = comp == c
            if np.any(mine):
                comps[c].add(Xnew[mine], node[mine])
        return S

    def batch_size(samples: int) -> int:
        return int(min(max(samples // 32, 1), o.batch_max))

    return run_anytime(problem, rm, grow, start, goal, o, batch_size, "mcrrm", clock,
                       return_if_solved_at_zero=True)


def _groups(key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Entries with equal keys (E,) as one node each: ``own`` (M,), the first entry of each
    node, nodes in the order of their first entries, and ``node_of`` (E,), each entry's node."""
    _, first, inv = np.unique(key, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return first[order], rank[inv]


def _parent_rows(node_of: np.ndarray, parent: np.ndarray, M: int) -> np.ndarray:
    """The distinct parents of each of M nodes, (M, P) in increasing order, padded with -1."""
    span = int(parent.max(initial=0)) + 1
    key = np.unique(node_of.astype(np.int64) * span + parent)   # by node, then parent
    node, par = key // span, key % span
    cnt = np.bincount(node, minlength=M)
    pos = np.arange(len(key)) - (np.cumsum(cnt) - cnt)[node]
    rows = np.full((M, int(cnt.max(initial=1))), -1, dtype=np.int64)
    rows[node, pos] = par
    return rows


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
