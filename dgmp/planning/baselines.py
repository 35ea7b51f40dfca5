"""Baselines for MC-RRM over the same :class:`~dgmp.problem.PlanningProblem` (Sec. 4, Fig. 5).

* :func:`plan_mean` executes the guiding path as it is (pure learning from demonstration);
  it never checks collisions (the evaluation does).
* :func:`plan_rrt` is the goal-biased RRT (LaValle 1998), the paper's pure feasibility
  planner: each sample is the leg's goal with probability ``goal_bias`` (:data:`GOAL_BIAS` =
  5%, the default of OMPL's RRT) and uniform over the joint limits otherwise; the nearest
  tree node steps toward it by at most d_max (onto the sample when it is nearer), and the
  step is kept when its segment is collision-free. The leg is solved when a goal sample's
  step arrives at the goal (OMPL's rule for a goal state). Its path is the tree branch from
  the start to the goal as the tree returns it: no shortcutting, no smoothing.
* :func:`plan_rrt_connect` is RRT-Connect (Kuffner and LaValle 2000), ours beside the paper's
  RRT: two trees, from the start and the goal, take turns to extend one step toward a
  uniform sample, and the other tree then connects toward the new node step by step until
  it is blocked or reaches it. Its path runs up the one tree and down the other.

  Both know *where* the task goes but not *how*: no cost, no constraint. They pass through
  the task's key poses, the guide points at the ``via`` slots (e.g. the spoon in the bowl,
  over the cup; :func:`dgmp.judging.evaluate.key_slots`), a via guide point in collision replaced
  by the nearest free guide point in time. Each leg between consecutive slots is one tree
  planner run with the whole ``max_samples`` budget. A leg's path is time-parameterised
  over its slots a..b as every method's: after removing the interior nodes of straight runs
  (lossless: the geometric path is unchanged), node i gets the slot
  a + round((b - a) s_i / S) with s_i its arc length along the path and S the total
  (:func:`arc_length_times`), and every edge is interpolated at its slots as for MC-RRM
  (``dgmp.problem.expand_path``).
* :func:`plan_prm` is a PRM with uniform samples over the joint limits, the start and goal as nodes,
  the same time alignment k(x), directed edge cost, lazy edge validation and anytime Dijkstra as
  MC-RRM (``dgmp.fast.mcrrm.Roadmap`` and ``dgmp.fast.mcrrm.run_anytime``), for Figure 5. Its
  connection rule is PRM*'s (Karaman and Frazzoli 2011): the at most k_n nearest nodes within
  r_n = γ (log n / n)^(1/D), with *no* cap at d_max by default. (RRG, and so MC-RRM, caps the
  radius at its steering step; a PRM has none, and capped at MC-RRM's d_max the robot's PRM
  averaged under four neighbours per node at 100,000 samples and never connected start and
  goal.) Samples in collision are discarded but count toward the budget.

Every plan's ``cost`` is Σ_{k>=1} H(q_k, t_k) over its executed configurations
(``dgmp.problem.trajectory_cost``), so the methods are compared on one scale.

References
----------
LaValle, S. M. (1998). Rapidly-exploring random trees: A new tool for path planning.
Technical Report TR 98-11, Computer Science Department, Iowa State University.
Kuffner, J. J. and LaValle, S. M. (2000). RRT-Connect: An efficient approach to single-query
path planning. ICRA.
Karaman, S. and Frazzoli, E. (2011). Sampling-based algorithms for optimal motion planning.
Şucan, I. A., Moll, M. and Kavraki, L. E. (2012). The Open Motion Planning Library. IEEE
Robotics & Automation Magazine (OMPL; its RRT's default goal bias is 0.05).
"""

from __future__ import annotations

from dataclasses import dataclass
from time import perf_counter

import numpy as np

from dgmp.fast.mcrrm import GrowingArray, NeighbourIndex, Roadmap, run_anytime
from dgmp.problem import (Plan, PlanningProblem, SampleStream, check_roadmap_options,
                          checked_edge_free, checked_in_collision, expand_path, start_planning,
                          time_index, trajectory_cost)


def plan_mean(problem: PlanningProblem) -> Plan:
    """The mean baseline: the guiding path itself, one configuration per slot.

    Parameters
    ----------
    problem : PlanningProblem

    Returns
    -------
    Plan
        ``q = guide``, ``t = 0..T-1``, ``cost = Σ_{t>=1} H(guide[t], t)``, status "solved"
        whether or not it collides.
    """
    clock = perf_counter()
    T = problem.T
    q = problem.guide.copy()
    t = np.arange(T)
    cost = trajectory_cost(problem, q, t)
    return Plan(q=q, t=t, cost=cost, status="solved",
                history=[(0, cost, perf_counter() - clock)], samples=0,
                seconds=perf_counter() - clock, method="mean", nodes=q.copy(),
                edges=np.stack([t[:-1], t[1:]], axis=1), component=np.full(T, -1),
                sample_points=np.zeros((0, problem.dim)), path_nodes=t.copy(),
                node_times=t.copy())


# --------------------------------------------------------------------------------------------
# RRT and RRT-Connect
# --------------------------------------------------------------------------------------------

GOAL_BIAS = 0.05
"""Default probability that an RRT sample is the goal: the default of OMPL's RRT
(``ompl.geometric.RRT(si).getGoalBias()`` is 0.05 in OMPL 2.0.1)."""


@dataclass(frozen=True)
class _TreeOptions:
    """The fields :class:`RRTOptions` and :class:`RRTConnectOptions` share, and their checks."""

    d_max: float | None = None
    max_samples: int = 100_000
    max_seconds: float | None = None
    via: tuple = ()

    def __post_init__(self):
        if self.d_max is not None and not self.d_max > 0:
            raise ValueError(f"d_max: must be > 0, got {self.d_max}")
        via = tuple(self.via)
        if any(int(v) != v for v in via) or list(via) != sorted(set(via)):
            raise ValueError(f"via: expected increasing integer slots, got {self.via!r}")
        object.__setattr__(self, "via", tuple(int(v) for v in via))
        if int(self.max_samples) != self.max_samples or self.max_samples < 0:
            raise ValueError(f"max_samples: must be an integer >= 0, got {self.max_samples}")
        if self.max_seconds is not None and not self.max_seconds > 0:
            raise ValueError(f"max_seconds: must be > 0, got {self.max_seconds}")


@dataclass(frozen=True)
class RRTOptions(_TreeOptions):
    """Options of :func:`plan_rrt`, the goal-biased RRT.

    Parameters
    ----------
    d_max : float, optional
        Extension step, joint units; default 5% of the joint-box diagonal (as MC-RRM).
    max_samples : int
        Budget of samples of each leg, goal samples included.
    max_seconds : float, optional
        Wall-clock cap of the whole plan.
    via : tuple of int
        Slots of the guiding path to pass through, in increasing order, strictly between 0
        and T - 1: the task's key poses (module docstring). Empty: one leg from start to goal.
    goal_bias : float
        Probability in [0, 1] that a sample is the leg's goal rather than uniform over the
        joint limits; default :data:`GOAL_BIAS`.
    """

    goal_bias: float = GOAL_BIAS

    def __post_init__(self):
        super().__post_init__()
        if not 0.0 <= self.goal_bias <= 1.0:
            raise ValueError(f"goal_bias: must lie in [0, 1], got {self.goal_bias}")


@dataclass(frozen=True)
class RRTConnectOptions(_TreeOptions):
    """Options of :func:`plan_rrt_connect`.

    Parameters
    ----------
    d_max : float, optional
        Extension step, joint units; default 5% of the joint-box diagonal (as MC-RRM).
    max_samples : int
        Budget of uniform samples of each leg.
    max_seconds : float, optional
        Wall-clock cap of the whole plan.
    via : tuple of int
        Slots of the guiding path to pass through, in increasing order, strictly between 0
        and T - 1: the task's key poses (module docstring). Empty: one leg from start to goal.
    """


class _Tree:
    """An RRT tree: nodes, parent links and a nearest-neighbour index."""

    def __init__(self, root: np.ndarray):
        self.X = GrowingArray((root.size,), float)
        self.parent = GrowingArray((), np.int64)
        self.index = NeighbourIndex(root.size)
        self.add(root[None, :], -1)

    def add(self, X: np.ndarray, first_parent: int) -> np.ndarray:
        """Append a chain of nodes X (k, D), X[0] hanging from ``first_parent``."""
        ids = self.X.append(X)
        self.parent.append(np.concatenate([[first_parent], ids[:-1]]))
        self.index.add(X, ids)
        return ids

    def branch(self, i: int) -> np.ndarray:
        """Node ids from the root to node i."""
        par = self.parent.view()
        out = [i]
        while par[out[-1]] >= 0:
            out.append(par[out[-1]])
        return np.array(out[::-1], dtype=np.int64)

    def edges(self) -> np.ndarray:
        """(parent, child) id pairs, shape (n - 1, 2)."""
        par = self.parent.view()
        child = np.flatnonzero(par >= 0)
        return np.stack([par[child], child], axis=1)


def _extend(problem, tree: _Tree, target: np.ndarray, d_max: float) -> tuple[int, bool]:
    """One RRT step: the nearest node of ``tree`` moves toward ``target`` by at most ``d_max``.

    The new node is ``target`` itself when it lies within ``d_max``, else the point at
    ``d_max`` on the segment; it is added when that segment is collision-free. Returns (new
    node id or -1, new node is ``target``).
    """
    _, j = tree.index.nearest(target[None, :])
    j = int(j[0])
    x = tree.X.view()[j]
    dist = float(np.linalg.norm(target - x))
    reached = dist <= d_max
    p = target if reached else x + (d_max / dist) * (target - x)
    if not checked_edge_free(problem, x[None, :], p[None, :])[0]:
        return -1, False
    return int(tree.add(p[None, :], j)[0]), reached


def _steer(problem, tree: _Tree, target: np.ndarray, d_max: float, connect: bool):
    """Extend (one step) or connect (steps until blocked) ``tree`` toward ``target``.

    All steps of a connect are checked in one ``edge_free`` call. Returns (new node id or -1,
    reached target).
    """
    _, j = tree.index.nearest(target[None, :])
    j = int(j[0])
    x = tree.X.view()[j]
    dist = float(np.linalg.norm(target - x))
    if dist <= 1e-12 * d_max:
        return j, True
    m = int(np.ceil(dist / d_max)) if connect else 1
    frac = np.minimum(np.arange(1, m + 1) * d_max / dist, 1.0)
    P = x + frac[:, None] * (target - x)
    ok = checked_edge_free(problem, np.vstack([x[None, :], P[:-1]]), P)
    n_ok = m if ok.all() else int(np.argmin(ok))
    if n_ok == 0:
        return -1, False
    ids = tree.add(P[:n_ok], j)
    return int(ids[-1]), bool(frac[n_ok - 1] >= 1.0)


def _drop_collinear(X: np.ndarray) -> np.ndarray:
    """Indices of the path nodes to keep once interior nodes of straight runs are removed."""
    if len(X) <= 2:
        return np.arange(len(X))
    d = np.diff(X, axis=0)
    u = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    straight = np.linalg.norm(u[1:] - u[:-1], axis=1) < 1e-9
    return np.flatnonzero(np.concatenate([[True], ~straight, [True]]))


def arc_length_times(X: np.ndarray, T: int) -> np.ndarray:
    """Slots proportional to C-space arc length: round((T - 1) s_i / S), shape (m,), int.

    Parameters
    ----------
    X : ndarray, shape (m, D)
        Path nodes.
    T : int
        Number of slots.
    """
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(X, axis=0), axis=1))])
    frac = s / s[-1] if s[-1] > 0 else np.linspace(0.0, 1.0, len(X))
    return np.rint((T - 1) * frac).astype(np.int64)


def _out_of_budget(o, drawn: list, clock: float) -> bool:
    """True when a leg has drawn ``o.max_samples`` samples or the plan's seconds are up."""
    return len(drawn) >= o.max_samples or (o.max_seconds is not None
                                          and perf_counter() - clock >= o.max_seconds)


def _rrt_leg(problem: PlanningProblem, x0: np.ndarray, x1: np.ndarray, o: RRTOptions,
             d_max: float, rng, clock: float):
    """Goal-biased RRT from x0 to x1 (LaValle 1998; module docstring).

    Returns (branch: node ids from x0 to x1, or None; nodes (n, D); edges (n - 1, 2) as
    (parent, child); samples drawn (s, D)).
    """
    tree = _Tree(x0)
    drawn, end = [], -1
    if np.linalg.norm(x1 - x0) <= 1e-12 * d_max:  # the leg's goal is its start
        end = int(tree.add(x1[None, :], 0)[0])
    while end < 0 and not _out_of_budget(o, drawn, clock):
        to_goal = rng.random() < o.goal_bias
        q = x1 if to_goal else rng.uniform(problem.lower, problem.upper)
        drawn.append(q)
        new, reached = _extend(problem, tree, q, d_max)
        if to_goal and reached:
            end = new
    branch = tree.branch(end) if end >= 0 else None
    return branch, tree.X.view().copy(), tree.edges(), np.reshape(drawn, (-1, problem.dim))


def _connect_leg(problem: PlanningProblem, x0: np.ndarray, x1: np.ndarray,
                 o: RRTConnectOptions, d_max: float, rng, clock: float):
    """RRT-Connect from x0 to x1 (Kuffner and LaValle 2000), returns as :func:`_rrt_leg`.

    The nodes are those of the start tree, then those of the goal tree; the branch runs up
    the start tree and down the goal tree, whose node where the trees met (a copy of the
    start tree's, up to rounding) is left out.
    """
    trees = [_Tree(x0), _Tree(x1)]
    a = 0  # the tree that extends this round
    drawn, ends = [], None
    while not _out_of_budget(o, drawn, clock):
        q = rng.uniform(problem.lower, problem.upper)
        drawn.append(q)
        new, _ = _steer(problem, trees[a], q, d_max, connect=False)
        if new >= 0:
            other, reached = _steer(problem, trees[1 - a], trees[a].X.view()[new], d_max,
                                    connect=True)
            if reached:
                ends = (new, other) if a == 0 else (other, new)
                break
        a = 1 - a
    n0 = trees[0].X.n
    nodes = np.vstack([trees[0].X.view(), trees[1].X.view()])
    edges = np.vstack([trees[0].edges(), trees[1].edges() + n0])
    branch = None
    if ends is not None:
        branch = np.concatenate([trees[0].branch(ends[0]),
                                 (trees[1].branch(ends[1]) + n0)[::-1][1:]])
    return branch, nodes, edges, np.reshape(drawn, (-1, problem.dim))


def _free_slot(problem: PlanningProblem, slot: int) -> int:
    """The guide slot nearest in time to ``slot`` whose guide point is collision-free."""
    free = ~np.asarray(checked_in_collision(problem, problem.guide), dtype=bool)
    if not free.any():
        raise ValueError("via: every guide point is in collision")
    ok = np.flatnonzero(free)
    return int(ok[np.argmin(np.abs(ok - slot))])


def plan_rrt(problem: PlanningProblem, options: RRTOptions = RRTOptions(),
             rng: np.random.Generator | int | None = None) -> Plan:
    """Goal-biased RRT from ``guide[0]`` to ``guide[-1]`` through ``options.via``, no task cost.

    Parameters
    ----------
    problem : PlanningProblem
    options : RRTOptions
    rng : numpy.random.Generator or int or None

    Returns
    -------
    Plan
        method "rrt"; the executed path is the tree branch of each leg, timed by arc length
        (module docstring); ``path_nodes`` are those branches, ``sample_points`` every sample
        drawn (goal samples included). The cost is the learned cost of the executed
        trajectory (for comparison only, RRT ignores it); "no_solution" when a leg's budget
        runs out.

    Raises
    ------
    ValueError
        When the start or the goal is in collision, or a via slot is not inside the time axis.
    """
    return _plan_legs(problem, options, rng, _rrt_leg, "rrt")


def plan_rrt_connect(problem: PlanningProblem, options: RRTConnectOptions = RRTConnectOptions(),
                     rng: np.random.Generator | int | None = None) -> Plan:
    """RRT-Connect from ``guide[0]`` to ``guide[-1]`` through ``options.via``, no task cost.

    Parameters
    ----------
    problem : PlanningProblem
    options : RRTConnectOptions
    rng : numpy.random.Generator or int or None

    Returns
    -------
    Plan
        method "rrt-connect", otherwise as :func:`plan_rrt` (``sample_points`` are uniform).

    Raises
    ------
    ValueError
        When the start or the goal is in collision, or a via slot is not inside the time axis.
    """
    return _plan_legs(problem, options, rng, _connect_leg, "rrt-connect")


def _plan_legs(problem: PlanningProblem, o, rng, leg, method: str) -> Plan:
    """One tree planner (``leg``) leg by leg through the via slots, each leg timed by arc
    length over its slots (module docstring)."""
    clock, rng, d_max = start_planning(problem, rng, o.d_max)
    T = problem.T
    if o.via and (o.via[0] <= 0 or o.via[-1] >= T - 1):
        raise ValueError(f"via: slots must lie strictly between 0 and {T - 1}, got {o.via}")
    slots = [0] + sorted({_free_slot(problem, v) for v in o.via} - {0, T - 1}) + [T - 1]
    qs, ts, nodes, edges, branches, drawn = [], [], [], [], [], []
    n = 0  # nodes of the legs so far
    for a, b in zip(slots[:-1], slots[1:]):
        branch, leg_nodes, leg_edges, leg_drawn = leg(problem, problem.guide[a],
                                                      problem.guide[b], o, d_max, rng, clock)
        nodes.append(leg_nodes)
        edges.append(leg_edges + n)
        drawn.append(leg_drawn)
        if branch is None:
            qs = None
            break
        branches.append(branch + n)
        n += len(leg_nodes)
        path = leg_nodes[branch]
        path = path[_drop_collinear(path)]  # lossless: the geometric path is unchanged
        q, t = expand_path(path, a + arc_length_times(path, b - a + 1))
        qs.append(q if not ts else q[1:])
        ts.append(t if not ts else t[1:])
    drawn = np.vstack(drawn)
    common = dict(samples=len(drawn), method=method, nodes=np.vstack(nodes),
                  edges=np.vstack(edges).astype(np.int64), sample_points=drawn)
    common["component"] = np.full(len(common["nodes"]), -1)
    if qs is None:
        return Plan(q=np.zeros((0, problem.dim)), t=np.zeros(0, dtype=np.int64), cost=np.inf,
                    status="no_solution", history=[], seconds=perf_counter() - clock, **common)
    q, t = np.vstack(qs), np.concatenate(ts)
    cost = trajectory_cost(problem, q, t)
    seconds = perf_counter() - clock
    return Plan(q=q, t=t, cost=cost, status="solved", history=[(len(drawn), cost, seconds)],
                seconds=seconds, path_nodes=np.concatenate(branches), **common)


# --------------------------------------------------------------------------------------------
# PRM
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PRMOptions:
    """Options of :func:`plan_prm` (the roadmap rules are MC-RRM's, see ``dgmp.fast.mcrrm``).

    Parameters
    ----------
    d_max : float, optional
        Cap on the connection radius, joint units; default none (PRM*).
    radius, gamma_factor, k_factor
        Connection rule: r_n = min(γ (log n / n)^(1/D), d_max) or a fixed ``radius``, at most
        k_n = ceil(k_factor e (1 + 1/D) log n) neighbours (None: no cap).
    max_samples : int
        Budget of uniform samples (colliding ones included).
    max_seconds : float, optional
    dijkstra_every : int
        Dijkstra schedule, as for MC-RRM (``dgmp.problem.dijkstra_schedule``).
    converge_window, converge_rtol, converge_below : int or None, float, float or None
        Early stop, as for MC-RRM.
    batch_max : int
        Samples per iteration (the PRM's samples are independent, so batches change nothing
        but speed).
    snapshots : tuple of int
        Sample counts at which to store a roadmap snapshot.
    lazy : bool
        Lazy validation of the connection edges (``dgmp.fast.mcrrm.Roadmap``); the samples
        themselves are always checked at once (a colliding sample is no node).
    """

    d_max: float | None = None
    radius: float | None = None
    gamma_factor: float = 1.0
    k_factor: float | None = 1.0
    max_samples: int = 100_000
    max_seconds: float | None = None
    dijkstra_every: int = 100
    converge_window: int | None = None
    converge_rtol: float = 1e-3
    converge_below: float | None = None
    batch_max: int = 64
    snapshots: tuple = ()
    lazy: bool = True

    def __post_init__(self):
        check_roadmap_options(self)


def plan_prm(problem: PlanningProblem, options: PRMOptions = PRMOptions(),
             rng: np.random.Generator | int | None = None) -> Plan:
    """PRM with uniform samples, MC-RRM's time alignment and edge cost, anytime Dijkstra.

    Parameters
    ----------
    problem : PlanningProblem
    options : PRMOptions
    rng : numpy.random.Generator or int or None

    Returns
    -------
    Plan
        method "prm"; "no_solution" when the budget runs out without a path.

    Raises
    ------
    ValueError
        When the start or the goal is in collision.
    """
    o = options
    clock, rng, d_max = start_planning(problem, rng, o.d_max, unbounded=True)  # PRM*: no cap
    rm = Roadmap(problem, d_max, o.radius, o.gamma_factor, o.k_factor, o.lazy)
    ids = rm.add_nodes(problem.guide[[0, -1]], np.array([0, problem.T - 1]), -1)
    rm.connect(ids)

    stream = SampleStream(lambda n: rng.uniform(problem.lower, problem.upper,
                                                size=(n, problem.dim)))

    def grow(B: int) -> np.ndarray:
        S = stream.take(B)  # uniform over the joint limits
        X = S[~checked_in_collision(problem, S)]  # colliding samples are dropped
        new = rm.add_nodes(X, time_index(problem, X), -1)
        rm.connect(new)
        return S

    return run_anytime(problem, rm, grow, int(ids[0]), int(ids[1]), o,
                       lambda samples: o.batch_max, "prm", clock)
