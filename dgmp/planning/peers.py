"""OMPL's asymptotically optimal planners on the same problem and the same learned cost (ch. 8).

:func:`plan_ompl` runs one planner of the Open Motion Planning Library (the ``ompl`` Python
bindings, ``from ompl import base as ob, geometric as og``) on a
:class:`~dgmp.problem.PlanningProblem` and returns the same :class:`~dgmp.problem.Plan` as MC-RRM,
so that ``dgmp.planning.plan_problem(problem, "ompl-rrtstar")`` and ``dgmp.study.experiment.run``
treat it like any other method. The planners (:data:`PLANNERS`): RRT*, Informed RRT*, SORRT*
(Gammell et al.), BIT* and PRM*, the asymptotically optimal geometric planners the bindings
expose that run with Python callbacks (see "Left out" below).

How OMPL sees the problem
-------------------------
* **State space**: the D joint angles, ``RealVectorStateSpace(D)`` bounded by the problem's
  joint limits (6-D for the robot). No time dimension (option (a) of the chapter's brief).
* **Collision**: a ``StateValidityChecker`` that calls ``problem.in_collision`` on one
  configuration and a ``MotionValidator`` that calls ``problem.edge_free`` on one segment: the
  very callables MC-RRM uses (for the robot the batched checker of ``dgmp.world.collision`` at
  ``planning.EDGE_STEP``), never PyBullet.
* **Cost** (:class:`AlignedCost`, an ``OptimizationObjective`` written in Python): a motion from x1
  to x2 costs MC-RRM's edge cost H_e(x1, x2) (``dgmp.problem.edge_cost``, Sec. 3.2.2) with the
  paper's time alignment t_i = k(x_i), the slot of the nearest guide point
  (``dgmp.problem.time_index``), except that the start is slot 0 and the goal slot T - 1 (as
  MC-RRM's guide nodes). A motion *backward* in time (k(x2) < k(x1)) costs infinity, which is
  MC-RRM's directed graph; the objective says it is not symmetric (``isSymmetric`` False) so
  that RRT* computes the cost of a rewiring edge in its own direction. A path of finite cost
  therefore has non-decreasing slots and its OMPL cost is the sum of H over the executed
  configurations, exactly ``dgmp.problem.trajectory_cost`` (tested). One exception: the RRT* family
  attaches every new state to its nearest tree node first and keeps it even when all its
  edges run backward in time, so a branch (and the returned path) can have infinite OMPL cost;
  such a path is still collision-free and is reported as executed with held slots (next item
  but one). This is the state-cost integral
  of the issue *over the aligned time axis* (one term per slot), not OMPL's
  ``StateCostIntegralObjective``, which integrates over C-space arc length and would rank
  paths by a different measure than the one every method is reported on.
* **Heuristic** (for BIT* and the informed planners): the cost-to-go of a state at slot k is
  Σ_{t=k+1}^{T-1} H(guide[t], t), and a motion's heuristic Σ_{t=k1+1}^{k2} H(guide[t], t).
  The guide point is the minimiser of H(·, t) (Sec. 3.2.2; for the robot the numerical argmin of
  ``dgmp.planning.guide``), and a path forward in time executes at least one configuration per slot,
  so the bound is admissible (up to that optimiser's accuracy). They are Python overrides of
  ``costToGo`` and ``motionCostHeuristic``; the bindings cannot set OMPL's cost-to-go
  *function* (a ``std::function``), so ``hasCostToGoHeuristic()`` stays False and OMPL's
  rejection-based informed sampler warns that it has little effect (silenced). Which planners
  call the overrides (BIT* orders its queues by heuristics) was not verified one by one.
* **Time stamps of the returned path**: its waypoints get t = k(x) (start 0, goal T - 1),
  made non-decreasing by a running maximum (a no-op for a finite-cost path; on a backward
  edge the robot stays in its slot, a level edge of one term, as in MC-RRM), and are expanded
  by ``dgmp.problem.expand_path``, the executed trajectory of an MC-RRM node path. ``Plan.cost`` is
  ``dgmp.problem.trajectory_cost`` of that trajectory, so all methods are on one scale.
* **Range**: the RRT* family extends by at most ``range`` (default MC-RRM's d_max,
  ``dgmp.problem.default_d_max``: 5% of the joint-box diagonal, where OMPL's default is 20%).
* **PRM***: OMPL's PRM runs a second thread that searches the roadmap while the first grows it;
  a Python cost called from that thread deadlocks against the Python interpreter lock. So PRM*
  grows its roadmap with OMPL's C++ path-length objective (which only weighs its edges;
  roadmap construction does not depend on them), and the query is ours: every roadmap edge,
  directed forward in time, costs H_e, and Dijkstra (``scipy``) finds the least-cost path,
  after each time slice. Its cost is thus the least H_e path *on OMPL's PRM* roadmap*.

Budget, seeds, determinism
--------------------------
A plan has a wall-clock budget ``seconds`` (the issue's "fixed wall-clock budget per case")
and optionally ``iterations``, the number of times the planner evaluates its termination
condition (about once per iteration). OMPL's random numbers come from a process-wide seed,
``ompl.util.RNG.setSeed``, which seeds every RNG created *afterwards*; :func:`plan_ompl` calls
it (with a seed derived from ``seed``) before it creates the space, the planner and its
samplers, so two runs with the same seed and an ``iterations`` budget (and no time limit
reached) return the same path in the same process (tested). OMPL logs an error when the seed is
reset after the first RNG exists; it is silenced here, since every RNG that matters is new. A
wall-clock budget makes the result depend on the machine, as for any planner with a time cap.

Anytime history: the termination condition, evaluated about once per iteration, reads the
planner's best cost (``bestCost()`` of RRT*, its informed variants and BIT*; the bindings do not
convert Python callables to the ``std::function`` of OMPL's intermediate-solution callback);
``Plan.history`` holds (iterations, cost, seconds) of each improvement, the cost being OMPL's
path cost (equal to the trajectory cost, see above), and a final entry with the trajectory
cost. PRM* gets an entry per time slice in which the best path improved, with its number of
milestones as the count.

Left out: FMT* (``og.FMT``) crashes the interpreter (segmentation fault) with this Python
objective in ompl 2.0.1's bindings (it ran with a symmetric cost and OMPL's own time limit;
not investigated further); BFMT* timed out on the 2-D problem; AORRTC returned "Invalid goal"
without a path on the 2-D problem. LazyPRM*, ABIT*, AIT*, EIT* are not in these bindings.

Cost of the comparison: every collision check and every cost is a Python callback on one
configuration or one edge, while MC-RRM checks and costs batches of edges in one numpy call.
OMPL's C++ speed is therefore not what this measures; it measures these planners' search
strategies on the learned cost at Python-callback speed.

References
----------
Şucan, I. A., Moll, M. and Kavraki, L. E. (2012). The Open Motion Planning Library.
Karaman, S. and Frazzoli, E. (2011). Sampling-based algorithms for optimal motion planning.
Gammell, J. D., Srinivasa, S. S. and Barfoot, T. D. (2015). Batch Informed Trees (BIT*).
Janson, L., Schmerling, E., Clark, A. and Pavone, M. (2015). Fast marching tree (FMT*).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from time import perf_counter

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from dgmp.planning import methods as registry
from dgmp.problem import (Plan, PlanningProblem, check_endpoints, checked_cost, default_d_max,
                          edge_cost, expand_path, time_index, trajectory_cost)

__all__ = ["PLANNERS", "METHODS", "OMPLOptions", "AlignedCost", "plan_ompl", "plan_method",
           "method_planner", "path_slots", "results_table", "describe_table"]

PLANNERS = {"rrtstar": "RRTstar", "informedrrtstar": "InformedRRTstar",
            "sorrtstar": "SORRTstar", "bitstar": "BITstar", "prmstar": "PRMstar"}
"""Our planner names and the OMPL class (``ompl.geometric``) of each."""
METHODS = registry.names("ompl")
"""Method names of :func:`dgmp.planning.plan_problem`: ``"ompl-rrtstar"``, ... (declared in
:data:`dgmp.planning.methods.REGISTRY`; ``"ompl-<key>"`` for each key of :data:`PLANNERS`)."""


@dataclass(frozen=True)
class OMPLOptions:
    """Options of :func:`plan_ompl`.

    Parameters
    ----------
    seconds : float
        Wall-clock budget, seconds (> 0).
    iterations : int, optional
        Cap on the evaluations of the termination condition (about one per planner
        iteration); with it (and a generous ``seconds``) a run is deterministic.
    range : float, optional
        Largest extension of the RRT* family, joint units; default MC-RRM's d_max.
    slice_seconds : float
        PRM*: seconds between two queries of the roadmap (its anytime history).
    """

    seconds: float = 5.0
    iterations: int | None = None
    range: float | None = None
    slice_seconds: float = 0.5

    def __post_init__(self):
        if not (isinstance(self.seconds, (int, float)) and self.seconds > 0):
            raise ValueError(f"seconds: must be > 0, got {self.seconds!r}")
        if self.iterations is not None and (int(self.iterations) != self.iterations
                                            or self.iterations < 1):
            raise ValueError(f"iterations: must be an integer >= 1 or None, got "
                             f"{self.iterations!r}")
        if self.range is not None and not self.range > 0:
            raise ValueError(f"range: must be > 0, got {self.range!r}")
        if not self.slice_seconds > 0:
            raise ValueError(f"slice_seconds: must be > 0, got {self.slice_seconds!r}")


def method_planner(method: str) -> str:
    """Our planner name of a method name: ``"ompl-rrtstar"`` -> ``"rrtstar"``.

    Raises
    ------
    ValueError
        If ``method`` is not one of :data:`METHODS`.
    """
    if method not in METHODS:
        raise ValueError(f"method: expected one of {list(METHODS)}, got {method!r}")
    return method[len("ompl-"):]


def path_slots(problem: PlanningProblem, X: np.ndarray) -> np.ndarray:
    """Time stamps of a path's waypoints: k(x), the start 0, the goal T - 1, non-decreasing.

    Parameters
    ----------
    problem : PlanningProblem
    X : ndarray, shape (m, D)
        Waypoints from ``guide[0]`` to ``guide[-1]``.

    Returns
    -------
    ndarray, shape (m,), int
        ``maximum.accumulate`` of the slots (Sec. 3.2.2's k(x), kept from running backward).
    """
    t = _slots(problem, X)
    return np.maximum.accumulate(t)


def _slots(problem: PlanningProblem, X: np.ndarray) -> np.ndarray:
    """k(x) with the start at slot 0 and the goal at slot T - 1 (as MC-RRM's guide nodes)."""
    t = time_index(problem, X)  # k(x), Sec. 3.2.2
    t[np.all(X == problem.guide[0], axis=1)] = 0
    t[np.all(X == problem.guide[-1], axis=1)] = problem.T - 1
    return t


def _edge_cost(problem: PlanningProblem, x1: np.ndarray, x2: np.ndarray, t1: int,
               t2: int) -> float:
    """H_e of one edge, t2 >= t1 (``dgmp.problem.edge_cost`` for a single edge, without its checks)."""
    if t2 > t1:
        j = np.arange(1, t2 - t1 + 1)
        frac = j / (t2 - t1)                      # (t - t1) / (t2 - t1)
        tt = t1 + j
    else:                                         # a level edge: one term at x2 (mcrrm's rule)
        frac, tt = np.ones(1), np.array([t1])
    P = x1 + frac[:, None] * (x2 - x1)
    # Eq. H_e, Sec. 3.2.2: Σ_{t=t1+1..t2} H(x1 + (x2 - x1)(t - t1)/(t2 - t1), t)
    return float(np.sum(problem.cost(P, tt)))


def _import_ompl():
    try:
        from ompl import base as ob, geometric as og, util as ou
    except ImportError as exc:  # pragma: no cover - ompl is in the lock
        raise ValueError(f"method: the OMPL planners need the 'ompl' package ({exc})") from None
    return ob, og, ou


def _objective_class(ob):
    """Build :class:`AlignedCost` lazily (it subclasses an OMPL class)."""

    class _AlignedCost(ob.OptimizationObjective):
        """MC-RRM's directed edge cost H_e on the aligned time axis as an OMPL objective."""

        def __init__(self, si, problem: PlanningProblem):
            super().__init__(si)
            self.problem = problem
            self.D = problem.dim
            g = problem.guide
            h = checked_cost(problem, g, np.arange(problem.T))  # min over θ of H(θ, t)
            self.togo = np.concatenate([np.cumsum(h[::-1])[::-1][1:], [0.0]])  # Σ_{t>k} h_t
            self.h = h
            self.motion_calls = 0
            self.cache: dict = {}

        def _xt(self, s):
            """(x (1, D), slot) of a state; cached, as tree nodes are costed again and again."""
            key = tuple(s[i] for i in range(self.D))
            hit = self.cache.get(key)
            if hit is None:
                x = np.array([key])
                hit = self.cache[key] = (x, int(_slots(self.problem, x)[0]))
            return hit

        def isSymmetric(self):  # noqa: N802 (OMPL's name)
            return False

        def stateCost(self, s):  # noqa: N802
            return ob.Cost(0.0)

        def motionCost(self, s1, s2):  # noqa: N802
            self.motion_calls += 1
            (x1, t1), (x2, t2) = self._xt(s1), self._xt(s2)
            if t2 < t1:  # backward in time: no such edge (MC-RRM's directed graph)
                return self.infiniteCost()
            return ob.Cost(_edge_cost(self.problem, x1, x2, t1, t2))

        def motionCostHeuristic(self, s1, s2):  # noqa: N802
            t1, t2 = self._xt(s1)[1], self._xt(s2)[1]
            if t2 < t1:
                return self.infiniteCost()
            if t2 == t1:
                return ob.Cost(float(self.h[t1]))
            return ob.Cost(float(self.togo[t1] - self.togo[t2]))

        def costToGo(self, s, goal):  # noqa: N802
            return ob.Cost(float(self.togo[self._xt(s)[1]]))

    return _AlignedCost


def AlignedCost(si, problem: PlanningProblem):  # noqa: N802 (a class factory-like name)
    """The OMPL objective of a problem: MC-RRM's edge cost H_e, directed forward in time.

    Parameters
    ----------
    si : ompl.base.SpaceInformation
        Of a ``RealVectorStateSpace(problem.dim)``.
    problem : PlanningProblem

    Returns
    -------
    ompl.base.OptimizationObjective
        ``motionCost(s1, s2)`` = H_e(x1, x2) with t_i = k(x_i) (infinite when t2 < t1),
        ``motionCostHeuristic`` and the cost-to-go heuristic from H along the guide (module
        docstring), ``isSymmetric()`` False.
    """
    ob, _, _ = _import_ompl()
    return _objective_class(ob)(si, problem)


def _space(ob, ou, problem: PlanningProblem):
    """The bounded joint space and its space information with our collision callables."""
    D = problem.dim
    space = ob.RealVectorStateSpace(D)
    bounds = ob.RealVectorBounds(D)
    for i in range(D):
        bounds.setLow(i, float(problem.lower[i]))
        bounds.setHigh(i, float(problem.upper[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)

    class Validity(ob.StateValidityChecker):
        def isValid(self, s):  # noqa: N802
            x = np.array([[s[i] for i in range(D)]])
            return not bool(problem.in_collision(x)[0])

    class Motion(ob.MotionValidator):
        def checkMotion(self, a, b):  # noqa: N802
            xa = np.array([[a[i] for i in range(D)]])
            xb = np.array([[b[i] for i in range(D)]])
            return bool(problem.edge_free(xa, xb)[0])

    validity, motion = Validity(si), Motion(si)
    si.setStateValidityChecker(validity)
    si.setMotionValidator(motion)
    si.setup()
    return space, si, (validity, motion)


def _state(space, x):
    s = space.allocState()
    for i, v in enumerate(x):
        s[i] = float(v)
    return s


def _seed(ou, seed) -> None:
    """Seed OMPL's process-wide generator (every RNG created afterwards), silently."""
    if isinstance(seed, np.random.Generator):
        value = int(seed.integers(1, 2 ** 31 - 1))
    elif seed is None:
        value = int(np.random.default_rng().integers(1, 2 ** 31 - 1))
    else:
        value = int(np.random.SeedSequence(int(seed)).generate_state(1)[0] % (2 ** 31 - 2)) + 1
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)  # "changing seed now will not lead to deterministic sampling"
    try:
        ou.RNG.setSeed(value)
    finally:
        ou.setLogLevel(level)


def _states(path, D: int) -> np.ndarray:
    n = path.getStateCount()
    return np.array([[path.getState(i)[j] for j in range(D)] for i in range(n)]).reshape(n, D)


def _roadmap_query(problem: PlanningProblem, ob, planner, si, cache: dict):
    """PRM*: the least-H_e path on OMPL's roadmap, edges directed forward in time.

    ``cache`` maps a directed edge (its two configurations as tuples) to its cost, so that each
    edge is costed once over the queries of a run. Returns (cost, waypoints (m, D)) or
    (inf, None).
    """
    data = ob.PlannerData(si)
    planner.getPlannerData(data)
    n = data.numVertices()
    if n < 2 or data.numStartVertices() == 0 or data.numGoalVertices() == 0:
        return math.inf, None
    D = problem.dim
    X = np.array([[data.getVertex(i).getState()[j] for j in range(D)] for i in range(n)])
    pairs = [(i, j) for i in range(n) for j in data.getEdges(i) if i < j]
    if not pairs:
        return math.inf, None
    P = np.array(pairs, dtype=np.int64)
    P = np.vstack([P, P[:, ::-1]])  # both directions; keep those forward (or level) in time
    t = _slots(problem, X)
    P = P[t[P[:, 0]] <= t[P[:, 1]]]
    P = np.unique(P, axis=0)
    keys = [(tuple(X[i]), tuple(X[j])) for i, j in P]
    w = np.array([cache.get(k, np.nan) for k in keys])
    new = np.flatnonzero(np.isnan(w))
    if new.size:
        a, b = P[new, 0], P[new, 1]
        w[new] = edge_cost(problem, X[a], X[b], t[a], t[b])  # H_e, Sec. 3.2.2
        cache.update(zip((keys[i] for i in new), w[new]))
    graph = csr_matrix((w, (P[:, 0], P[:, 1])), shape=(n, n))
    start, goal = data.getStartIndex(0), data.getGoalIndex(0)
    dist, pred = dijkstra(graph, indices=start, return_predecessors=True)
    if not np.isfinite(dist[goal]):
        return math.inf, None
    node, order = goal, [goal]
    while node != start:
        node = int(pred[node])
        order.append(node)
    return float(dist[goal]), X[order[::-1]]


def plan_ompl(problem: PlanningProblem, planner: str = "rrtstar",
              options: OMPLOptions = OMPLOptions(),
              seed: int | np.random.Generator | None = 0) -> Plan:
    """Plan from ``guide[0]`` to ``guide[-1]`` with an OMPL planner on the learned cost.

    Parameters
    ----------
    problem : PlanningProblem
    planner : str
        A key of :data:`PLANNERS` (``"rrtstar"``, ``"informedrrtstar"``, ``"sorrtstar"``,
        ``"bitstar"``, ``"prmstar"``).
    options : OMPLOptions
        Wall-clock budget and planner settings.
    seed : int or numpy.random.Generator or None
        Seeds OMPL's process-wide generator before the planner is built (module docstring).

    Returns
    -------
    Plan
        ``method`` ``"ompl-<planner>"``; ``q``/``t`` the executed trajectory on the aligned time
        axis (:func:`path_slots`, ``dgmp.problem.expand_path``); ``cost`` its
        ``dgmp.problem.trajectory_cost``; ``samples`` the iterations used; ``history`` (iterations,
        cost, seconds) of each improvement; ``nodes`` the waypoints. Status "no_solution" when
        the budget ends without an exact path.

    Raises
    ------
    ValueError
        An unknown planner name, invalid options, or a start or goal in collision.
    """
    if planner not in PLANNERS:
        raise ValueError(f"planner: expected one of {list(PLANNERS)}, got {planner!r}")
    if not isinstance(options, OMPLOptions):
        raise ValueError(f"options: expected OMPLOptions, got {type(options).__name__}")
    clock = perf_counter()
    check_endpoints(problem)
    ob, og, ou = _import_ompl()
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_ERROR)  # OMPL's progress messages and its informed-sampling warning
    try:
        return _plan_ompl(problem, planner, options, seed, clock, ob, og, ou)
    finally:
        ou.setLogLevel(level)


def _plan_ompl(problem, planner, options, seed, clock, ob, og, ou) -> Plan:
    """The body of :func:`plan_ompl` (OMPL imported, logging quiet)."""
    _seed(ou, seed)  # before any OMPL RNG of this plan exists
    o = options
    D = problem.dim
    space, si, keep = _space(ob, ou, problem)
    pdef = ob.ProblemDefinition(si)
    start, goal = _state(space, problem.guide[0]), _state(space, problem.guide[-1])
    pdef.setStartAndGoalStates(start, goal)
    roadmap = planner == "prmstar"
    objective = (ob.PathLengthOptimizationObjective(si) if roadmap
                 else AlignedCost(si, problem))
    pdef.setOptimizationObjective(objective)
    history: list[tuple[int, float, float]] = []
    count = [0]
    p = getattr(og, PLANNERS[planner])(si)
    best_cost = getattr(p, "bestCost", None)  # the RRT* family and BIT*
    if hasattr(p, "setRange"):
        p.setRange(float(default_d_max(problem) if o.range is None else o.range))
    p.setProblemDefinition(pdef)
    p.setup()
    deadline = clock + float(o.seconds)
    cap = math.inf if o.iterations is None else int(o.iterations)

    def record(now: float) -> None:
        if best_cost is not None:  # anytime history: each improvement of the best cost
            c = best_cost().value()
            if math.isfinite(c) and (not history or c < history[-1][1]):
                history.append((min(count[0], cap), float(c), now - clock))

    def stop() -> bool:
        count[0] += 1
        now = perf_counter()
        record(now)
        return count[0] > cap or now >= deadline

    X = None
    if roadmap:
        best, cache = math.inf, {}
        while perf_counter() < deadline:
            # a C++ timed condition: PRM evaluates it in its second thread too (no Python there)
            p.solve(ob.timedPlannerTerminationCondition(
                max(min(o.slice_seconds, deadline - perf_counter()), 1e-3)))
            count[0] = int(p.milestoneCount())
            cost, path = _roadmap_query(problem, ob, p, si, cache)
            if cost < best:
                best, X = cost, path
                history.append((count[0], best, perf_counter() - clock))
    else:
        status = p.solve(ob.PlannerTerminationCondition(stop))
        record(perf_counter())  # a solution found in the last iteration
        exact = (pdef.hasExactSolution() if hasattr(pdef, "hasExactSolution")
                 else str(status) == "Exact solution")
        if pdef.hasSolution() and exact:
            X = _states(pdef.getSolutionPath(), D)
    del keep
    seconds = perf_counter() - clock
    common = dict(samples=int(min(count[0], cap)), method=f"ompl-{planner}",
                  component=np.zeros(0, dtype=np.int64), sample_points=np.zeros((0, D)),
                  edges=np.zeros((0, 2), dtype=np.int64))
    if X is not None:
        if not (np.array_equal(X[0], problem.guide[0]) and np.array_equal(X[-1], problem.guide[-1])):
            X = None  # an OMPL path that does not end exactly at the start and goal
    if X is None:
        return Plan(q=np.zeros((0, D)), t=np.zeros(0, dtype=np.int64), cost=math.inf,
                    status="no_solution", history=history, seconds=seconds,
                    nodes=np.zeros((0, D)), **common)
    tn = path_slots(problem, X)
    q, t = expand_path(X, tn)
    cost = trajectory_cost(problem, q, t)
    history.append((common["samples"], cost, seconds))
    return Plan(q=q, t=t, cost=cost, status="solved", history=history, seconds=seconds,
                nodes=X, path_nodes=np.arange(len(X)), node_times=tn, **common)


def plan_method(problem: PlanningProblem, method: str, samples: int = 100_000,
                seed: int | np.random.Generator | None = 0, seconds: float | None = None,
                **options) -> Plan:
    """:func:`plan_ompl` under a method name, as :func:`dgmp.planning.plan_problem` calls it.

    Parameters
    ----------
    problem : PlanningProblem
    method : str
        One of :data:`METHODS` (``"ompl-rrtstar"``, ...).
    samples : int
        Cap on the iterations (``OMPLOptions.iterations``).
    seed : int or numpy.random.Generator or None
    seconds : float, optional
        Wall-clock budget; default ``OMPLOptions.seconds``.
    **options
        Further fields of :class:`OMPLOptions` (``range``, ``slice_seconds``).

    Returns
    -------
    Plan

    Raises
    ------
    ValueError
        An unknown method or option.
    """
    planner = method_planner(method)
    known = set(OMPLOptions.__dataclass_fields__) - {"seconds", "iterations"}
    unknown = sorted(set(options) - known)
    if unknown:
        raise ValueError(f"options: {unknown} are not options of method {method!r} "
                         f"(known: {sorted(known)})")
    if int(samples) != samples or samples < 1:
        raise ValueError(f"samples: must be an integer >= 1, got {samples!r}")
    budget = OMPLOptions.seconds if seconds is None else seconds
    return plan_ompl(problem, planner, OMPLOptions(seconds=budget, iterations=int(samples),
                                                   **options), seed=seed)


# --------------------------------------------------------------------------------------------
# Chapter 8's table
# --------------------------------------------------------------------------------------------

def results_table(df, reference: str = "mcrrm"):
    """Per method: success rate, median cost and planning time of one experiment run.

    Parameters
    ----------
    df : pandas.DataFrame
        Rows of ``dgmp.study.experiment.run`` (columns of ``RESULTS.csv``).
    reference : str
        The method the cost ratio is taken against.

    Returns
    -------
    pandas.DataFrame
        Indexed by method, in order of appearance: ``cases``, ``feasible`` (NaN when the run
        skipped the feasibility check), ``successes`` (among the feasible cases, or all cases
        when feasibility is unknown), ``rate`` (successes over those cases), ``planned``
        (cases with a plan), ``collided`` (plans that hit something when executed),
        ``median_cost`` (over the cases with a plan), ``cost_ratio`` (median over the cases
        both planned of cost / the reference's cost), ``median_plan_seconds`` (all cases),
        ``median_samples`` (samples, iterations or milestones used, all cases).
    """
    import pandas as pd

    rows = []
    ref = df[df["method"] == reference].set_index("case")["cost"]
    for method, g in df.groupby("method", sort=False):
        known = not g["feasible"].isna().all()  # feasibility_samples=0: unknown, all cases
        f = g[g["feasible"].fillna(False).astype(bool)] if known else g
        cost = g["cost"].astype(float)
        planned = np.isfinite(cost.to_numpy())
        both = g.set_index("case")["cost"].astype(float)
        r = (both / ref.reindex(both.index)).to_numpy()
        r = r[np.isfinite(r)]
        rows.append({"method": method, "cases": len(g),
                     "feasible": int(len(f)) if known else math.nan,
                     "successes": int(f["success"].sum()),
                     "rate": float(f["success"].sum() / len(f)) if len(f) else math.nan,
                     "planned": int(planned.sum()),
                     "collided": int(g["status"].astype(str).str.startswith("collision").sum()),
                     "median_cost": float(np.median(cost[planned])) if planned.any()
                     else math.nan,
                     "cost_ratio": float(np.median(r)) if r.size else math.nan,
                     "median_plan_seconds": float(g["plan_seconds"].median()),
                     "median_samples": float(g["samples"].median())})
    return pd.DataFrame(rows).set_index("method")


def describe_table(table, reference: str = "mcrrm", labels: dict | None = None) -> str:
    """The findings of :func:`results_table` in plain words (Markdown), for the chapter.

    Parameters
    ----------
    table : pandas.DataFrame
        :func:`results_table`.
    reference : str
        The method the others are compared with.
    labels : dict of str to str, optional
        Display names of the methods.

    Returns
    -------
    str
        One bullet per method, then which methods beat the reference in success rate, in
        cost (paired: the median ratio over the cases both planned is below 1; a plan that
        collides can be cheap) and in median planning time (or that none does).
    """
    name = lambda m: (labels or {}).get(m, m)
    ref = table.loc[reference]
    lines = []
    for m, r in table.iterrows():
        over = (f"{r['feasible']:.0f} feasible cases" if np.isfinite(r["feasible"])
                else f"{r['cases']:.0f} cases")
        text = (f"- **{name(m)}**: {r['successes']:.0f} of {over} succeed"
                f" ({100 * r['rate']:.0f}%); a plan in {r['planned']:.0f} of {r['cases']:.0f}"
                " cases" + (f", {r['collided']:.0f} of them collided" if r["planned"] else ""))
        if r["planned"]:
            text += f"; median cost {r['median_cost']:.3g}"
            if m != reference and np.isfinite(r["cost_ratio"]):
                text += (f" ({r['cost_ratio']:.3g} times {name(reference)}'s, median over the "
                         "cases both planned)")
        text += f"; median planning time {r['median_plan_seconds']:.3g} s."
        lines.append(text)
    others = table.drop(index=reference)
    for what, col, better in (("success rate", "rate", lambda a, b: a > b),
                              ("cost (median ratio on the cases both planned below 1)",
                               "cost_ratio", lambda a, b: a < 1.0),
                              ("median planning time", "median_plan_seconds",
                               lambda a, b: a < b)):
        win = [name(m) + (f" ({others.loc[m, 'collided']:.0f} of its plans collided)"
                          if col == "cost_ratio" and others.loc[m, "collided"] else "")
               for m, r in others.iterrows()
               if np.isfinite(r[col]) and np.isfinite(ref[col]) and better(r[col], ref[col])]
        lines.append(f"- Better than {name(reference)} in {what}: "
                     f"{', '.join(win) if win else 'none'}.")
    return "\n".join(lines)
