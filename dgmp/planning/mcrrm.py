"""Reference MC-RRM: the planner of Sec. 3.2.1, one sample at a time, to read beside the paper.

:func:`plan_mcrrm` takes the problem and options of :func:`dgmp.fast.mcrrm.plan_mcrrm` and
returns the same :class:`dgmp.problem.Plan`. The comments "Step 1" to "Step 5" in it mark the
steps of Sec. 3.2.1:

1. **Components C_i**: the collision-free guide points are nodes of the global graph, adjacent
   ones joined when the straight edge is free; the connected pieces are the components, node
   sets of the graph (:func:`dgmp.problem.guide_components`).
2. **A sample** of the Gaussian mixture of the guide points: a slot t uniform in 0..T-1, then
   N(guide[t], cov_scale · guide_cov[t]), redrawn outside the joint limits
   (:func:`dgmp.problem.sample_guide_mixture`; served one at a time from chunks of 1024 draws,
   as ``dgmp.fast.mcrrm`` draws them, so a seed gives both planners the same samples).
3. **RRT extension** of every component: its nearest node moves toward the sample by at most
   d_max (:func:`extend`); the new node exists if it and the segment are collision-free, and
   joins that component and the global graph.
4. **RRG connection**: the new node is joined to those of its k_n nearest nodes within r_n, of
   any component, whose edges are free (:func:`connection_rule`, :meth:`Graph.connect`; the
   parent counts among the k_n). Edges run forward in time by the slot k(x) of the nearest
   guide point, both ways when level (:meth:`Graph.join`); they cost H_e of Sec. 3.2.2
   (:func:`edge_costs`).
5. **Dijkstra** from the start guide point to the goal guide point at the sample counts of
   :func:`dgmp.problem.dijkstra_schedule` (:meth:`Graph.shortest_path`), keeping the best path
   and a history of (samples, cost, seconds). A free guiding path is returned at sample 0.

The choices the paper leaves open are those of :mod:`dgmp.fast.mcrrm` (see its docstring), with one
node per component where several reach the same sample (``share_nodes=False`` there). Left out
relative to :mod:`dgmp.fast.mcrrm`: batches, nodes shared between components, lazy edge validation,
pruning by ``problem.cost_bound`` and the compiled kernels (k-d trees, edge sums, repaired
shortest paths); nearest neighbours are found by brute force over all nodes, every edge is
checked when it is added. Options ``batch_max`` (1 or its default), ``lazy`` and
``share_nodes`` are ignored; ``time_rule="parent"``, ``time_window`` and ``snapshots`` are
refused (:func:`check_options`). ``tests/test_mcrrm_reference.py`` tests the two planners to be
statistically equivalent (same problems solved, median costs within a stated tolerance), and
the fast one, run with ``batch_max=1, share_nodes=False``, to grow the reference's very nodes.

References
----------
Ye, G. and Alterovitz, R. Demonstration-Guided Motion Planning, Sec. 3.2.1 and 3.2.2.
Karaman, S. and Frazzoli, E. (2011). Sampling-based algorithms for optimal motion planning.
"""

from __future__ import annotations

import math
from time import perf_counter

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from dgmp.problem import (LazyStats, MCRRMOptions, Plan, PlanningProblem, SampleStream,
                          dijkstra_schedule, edge_terms, expand_path, guide_components,
                          has_converged, sample_guide_mixture, start_planning, time_index)

TIME_RULES = ("nearest",)
"""The time alignments this planner has: the paper's k(x) only."""
_DEFAULTS = MCRRMOptions()


def edge_costs(problem: PlanningProblem, X1: np.ndarray, X2: np.ndarray, t1: np.ndarray,
               t2: np.ndarray) -> np.ndarray:
    """Edge costs H_e of directed edges X1[i] -> X2[i] (Sec. 3.2.2), H evaluated here.

    H_e(x1, x2) = Σ_{t=t1+1..t2} H(x1 + (x2 - x1)(t - t1)/(t2 - t1), t) for t2 > t1 (constant
    speed along the edge), and the single term H(x2, t1) for a level edge (t2 == t1).

    Parameters
    ----------
    X1, X2 : ndarray, shape (M, D)
    t1, t2 : ndarray of int, shape (M,)
        Slots of the ends, t1 <= t2.

    Returns
    -------
    ndarray, shape (M,)
    """
    if len(X1) == 0:
        return np.zeros(0)
    x, t, first = edge_terms(X1, X2, t1, t2)       # the edges' terms, at their slots
    return np.add.reduceat(problem.cost(x, t), first)     # Σ_t H(x, t) per edge


def connection_rule(problem: PlanningProblem, n: int, d_max: float, options: MCRRMOptions):
    """RRG radius r_n and neighbour cap k_n for a graph of n nodes (Karaman & Frazzoli 2011).

    r_n = min(γ (log n / n)^(1/D), d_max) with γ = gamma_factor · 2 (1 + 1/D)^(1/D)
    (vol(joint box) / ζ_D)^(1/D), ζ_D the volume of the unit D-ball (``options.radius`` fixes
    r_n instead); k_n = ceil(k_factor · e (1 + 1/D) log n) (``k_factor=None``: no cap).

    Returns
    -------
    r : float
    k : int
    """
    D, n = problem.dim, max(n, 2)
    if options.radius is not None:
        r = float(options.radius)
    else:
        zeta = math.pi ** (D / 2) / math.gamma(D / 2 + 1)
        vol = float(np.prod(problem.upper - problem.lower))
        gamma = options.gamma_factor * 2 * (1 + 1 / D) ** (1 / D) * (vol / zeta) ** (1 / D)
        r = min(gamma * (math.log(n) / n) ** (1 / D), d_max)
    if options.k_factor is None:
        return r, n
    return r, max(1, math.ceil(options.k_factor * math.e * (1 + 1 / D) * math.log(n)))


def extend(x_near: np.ndarray, x_rand: np.ndarray, d_max: float) -> np.ndarray | None:
    """RRT extend: the point at most d_max from x_near toward x_rand (x_rand itself when it is
    that close), shape (D,); None for a zero-length step."""
    d = float(np.linalg.norm(x_rand - x_near))
    if d <= 1e-12 * d_max:
        return None
    return x_near + min(1.0, d_max / d) * (x_rand - x_near)


class Graph:
    """The global graph: nodes (configuration, slot, component C_i) and directed edges (H_e).

    Each C_i is the set of nodes with ``comp == i`` (the paper's node sets; edges live in
    the global graph only).
    """

    def __init__(self, problem: PlanningProblem):
        self.problem = problem
        self.X = np.empty((1024, problem.dim))        # node configurations
        self.t = np.empty(1024, dtype=np.int64)       # node slots k(x)
        self.comp = np.empty(1024, dtype=np.int64)    # the component C_i of each node
        self.n = 0
        self.src, self.dst, self.w = [], [], []        # directed edges and their costs H_e
        self.checked = self.blocked = self.searches = 0

    def add_node(self, x: np.ndarray, t: int, comp: int) -> int:
        """Append a node; return its id."""
        if self.n == len(self.X):                      # full: double the arrays
            self.X = np.concatenate([self.X, np.empty_like(self.X)])
            self.t = np.concatenate([self.t, np.empty_like(self.t)])
            self.comp = np.concatenate([self.comp, np.empty_like(self.comp)])
        self.X[self.n], self.t[self.n], self.comp[self.n] = x, t, comp
        self.n += 1
        return self.n - 1

    def join(self, a: int, b: np.ndarray) -> None:
        """Add the edges of the free pairs (a, b[j]), forward in time: a -> b[j] when
        k(a) < k(b[j]), b[j] -> a when k(b[j]) < k(a), both when level."""
        b = np.asarray(b, dtype=np.int64)
        ta, tb = self.t[a], self.t[b]
        src = np.concatenate([np.full(np.count_nonzero(ta <= tb), a), b[tb <= ta]])
        dst = np.concatenate([b[ta <= tb], np.full(np.count_nonzero(tb <= ta), a)])
        w = edge_costs(self.problem, self.X[src], self.X[dst], self.t[src], self.t[dst])
        self.src += src.tolist()
        self.dst += dst.tolist()
        self.w += w.tolist()

    def connect(self, new: int, parent: int, r: float, k: int) -> None:
        """Join ``new`` to its parent (the extension edge, known free) and, the RRG step, to
        those of its k nearest nodes within r, of any component, whose edges are free."""
        d = np.linalg.norm(self.X[:new] - self.X[new], axis=1)
        near = np.flatnonzero(d <= r)
        near = near[np.argsort(d[near], kind="stable")[:k]]   # the k nearest, ties by id
        near = near[near != parent]                           # (the parent is joined already)
        free = self.problem.edge_free(np.repeat(self.X[new][None], len(near), axis=0),
                                      self.X[near]) if len(near) else np.zeros(0, dtype=bool)
        self.checked += len(near)
        self.blocked += int(np.count_nonzero(~free))
        self.join(new, np.concatenate([[parent], near[free]]))

    def shortest_path(self, start: int, goal: int) -> tuple[float, np.ndarray]:
        """Dijkstra over the directed graph: (cost, node path), (inf, empty) if unreachable."""
        self.searches += 1
        G = csr_matrix((self.w, (self.src, self.dst)), shape=(self.n, self.n))  # no duplicates
        dist, pred = dijkstra(G, directed=True, indices=start, return_predecessors=True)
        if not np.isfinite(dist[goal]):
            return np.inf, np.zeros(0, dtype=np.int64)
        path = [goal]
        while path[-1] != start:
            path.append(int(pred[path[-1]]))
        return float(dist[goal]), np.array(path[::-1], dtype=np.int64)


def check_options(o: MCRRMOptions) -> None:
    """Refuse the options of :func:`dgmp.fast.mcrrm.plan_mcrrm` that the reference does not have.

    Raises
    ------
    ValueError
        Naming ``batch_max`` (other than 1 or its default), ``time_rule`` (other than
        ``"nearest"``), ``time_window`` (set) or ``snapshots`` (non-empty).
    """
    if o.batch_max not in (1, _DEFAULTS.batch_max):
        raise ValueError(f"batch_max: the reference is sequential (1 or the default "
                         f"{_DEFAULTS.batch_max}), got {o.batch_max}")
    if o.time_rule not in TIME_RULES:
        raise ValueError(f"time_rule: the reference has only {list(TIME_RULES)}, got "
                         f"{o.time_rule!r}")
    if o.time_window is not None:
        raise ValueError(f"time_window: only for time_rule='parent', got {o.time_window}")
    if tuple(o.snapshots):
        raise ValueError(f"snapshots: the reference stores none, got {o.snapshots}")


def plan_mcrrm(problem: PlanningProblem, options: MCRRMOptions = MCRRMOptions(),
                         rng: np.random.Generator | int | None = 0) -> Plan:
    """Plan with MC-RRM from ``guide[0]`` to ``guide[-1]``, sequentially (Sec. 3.2.1).

    Parameters
    ----------
    problem : PlanningProblem
    options : MCRRMOptions
        As for :func:`dgmp.fast.mcrrm.plan_mcrrm`, within :func:`check_options`.
    rng : numpy.random.Generator or int or None
        Random source (an int is a seed); the only one the planner uses.

    Returns
    -------
    Plan
        ``method="mcrrm"``; status "no_solution" when no path is found within the budget.

    Raises
    ------
    ValueError
        An option that :func:`check_options` refuses, or a start or goal in collision.
    """
    o = options
    check_options(o)
    clock, rng, d_max = start_planning(problem, rng, o.d_max)
    graph = Graph(problem)

    # Step 1: the free guide points as nodes, adjacent ones joined: the components C_i
    labels = guide_components(problem)          # C_i of each slot, -1 in collision
    node_of = {}
    for slot in np.flatnonzero(labels >= 0).tolist():
        node_of[slot] = graph.add_node(problem.guide[slot], slot, labels[slot])  # own slot
        if slot > 0 and labels[slot - 1] == labels[slot]:
            graph.join(node_of[slot], [node_of[slot - 1]])
    start, goal = node_of[0], node_of[problem.T - 1]
    n_comp = int(labels.max()) + 1

    # samples from chunks of sample_guide_mixture, as the fast engine draws them
    stream = SampleStream(lambda n: sample_guide_mixture(problem, n, rng,
                                                                     o.cov_scale))
    schedule = set(dijkstra_schedule(o.dijkstra_every, o.max_samples).tolist())
    best, best_path, history, drawn = np.inf, np.zeros(0, dtype=np.int64), [], []
    while True:
        samples = len(drawn)
        out_of_time = o.max_seconds is not None and perf_counter() - clock >= o.max_seconds
        done = samples >= o.max_samples or out_of_time
        if samples in schedule or done:
            # Step 5: Dijkstra from the start guide point to the goal guide point
            cost, path = graph.shortest_path(start, goal)
            if cost < best:
                best, best_path = cost, path
            if o.progress is not None:
                o.progress(samples, best, perf_counter() - clock)
            if np.isfinite(best):
                history.append((samples, best, perf_counter() - clock))
            may_stop = np.isfinite(best) and (o.converge_below is None or best <= o.converge_below)
            converged = (may_stop and o.converge_window is not None
                         and has_converged(history, o.converge_window, o.converge_rtol))
            if done or converged or (samples == 0 and may_stop):  # (free guide at sample 0)
                break
        # Step 2: one sample of the Gaussian mixture of the guide points
        x_rand = stream.take(1)[0]
        drawn.append(x_rand)
        dist = np.linalg.norm(graph.X[:graph.n] - x_rand, axis=1)
        comp = graph.comp[:graph.n].copy()           # the node sets before this sample
        for c in range(n_comp):
            # Step 3: extend the nearest node of C_c toward the sample by at most d_max
            parent = int(np.argmin(np.where(comp == c, dist, np.inf)))
            x_new = extend(graph.X[parent], x_rand, d_max)
            if x_new is None or problem.in_collision(x_new[None])[0]:
                continue
            graph.checked += 1
            if not problem.edge_free(graph.X[parent][None], x_new[None])[0]:
                continue
            t_new = int(time_index(problem, x_new[None])[0])  # k(x): nearest guide point
            new = graph.add_node(x_new, t_new, c)
            # the new node joins C_c and the global graph; Step 4: RRG edges to any component
            graph.connect(new, parent, *connection_rule(problem, new + 1, d_max, o))

    q, t = np.zeros((0, problem.dim)), np.zeros(0, dtype=np.int64)
    if np.isfinite(best):
        q, t = expand_path(graph.X[best_path], graph.t[best_path])  # edges at their slots
    edges = np.array([graph.src, graph.dst], dtype=np.int64).T
    stats = LazyStats(edges_added=len(graph.w), segments_checked=graph.checked,
                            segments_blocked=graph.blocked, dijkstra_runs=graph.searches)
    status, n = ("solved" if np.isfinite(best) else "no_solution"), graph.n
    return Plan(q=q, t=t, cost=float(best), status=status, history=history,
                samples=len(drawn), seconds=perf_counter() - clock, method="mcrrm",
                nodes=graph.X[:n].copy(), edges=edges, component=graph.comp[:n].copy(),
                sample_points=np.array(drawn).reshape(-1, problem.dim),
                path_nodes=best_path, node_times=graph.t[:n].copy(),
                pending=np.zeros(len(edges), dtype=bool), stats=stats)
