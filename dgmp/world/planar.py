"""A 2-D planning problem for Figure 4 and the planner tests.

The C-space is the unit square. The guiding path is a bump from (0.1, 0.5) to (0.9, 0.5) with
T slots; each slot has an anisotropic covariance (along-path std ``std_along``, across-path std
that is wide early in the motion and narrow late, like a task whose precision matters near the
end). The cost is the squared Mahalanobis distance to the slot's guide point plus a floor,

    H(x, t) = (x - guide[t])ᵀ Σ_t⁻¹ (x - guide[t]) + floor,

so the guiding path is the valley of H, as in Sec. 3.2. The floor (default 0.01) keeps H and
therefore every edge cost strictly positive, as Sec. 3.2.1 requires (H_e > 0); it also makes
the guiding path's cost exactly (T - 1) · floor, a lower bound for any path (every executed slot
after the start costs at least the floor).

Obstacles are polygons (default: one pentagon across the middle of the guiding path).
Collision is an even-odd point-in-polygon test and the edge check is exact (segment against
every polygon edge, plus the endpoints), both vectorised.

``grid_optimum`` is the reference the tests compare MC-RRM with: Dijkstra on a fine lattice
(all pairs within a radius) with the same time alignment and the same directed edge cost
(``dgmp.problem.edge_cost``).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from dgmp.problem import Plan, PlanningProblem, check_endpoints, edge_cost, expand_path, time_index

DEFAULT_OBSTACLE = np.array([[0.44, 0.60], [0.60, 0.58], [0.64, 0.72], [0.52, 0.80],
                             [0.41, 0.73]])
"""The default obstacle: a pentagon across the middle of the guiding path, shape (5, 2)."""

WALL = np.array([[0.45, -0.1], [0.55, -0.1], [0.55, 1.1], [0.45, 1.1]])
"""A wall across the whole square that separates start from goal, shape (4, 2)."""


def guide_curve(T: int = 100, height: float = 0.2) -> np.ndarray:
    """The guiding path: x from 0.1 to 0.9, y = 0.5 + height · sin(π s), shape (T, 2)."""
    s = np.linspace(0.0, 1.0, T)
    return np.stack([0.1 + 0.8 * s, 0.5 + height * np.sin(np.pi * s)], axis=1)


def guide_covariances(guide: np.ndarray, std_along: float = 0.04,
                      std_across: tuple[float, float] = (0.08, 0.025)) -> np.ndarray:
    """Per-slot covariances aligned with the path, shape (T, 2, 2).

    The across-path standard deviation falls linearly from ``std_across[0]`` at the start to
    ``std_across[1]`` at the goal; along the path it is ``std_along``.
    """
    T = len(guide)
    tangent = np.gradient(guide, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    across = np.linspace(std_across[0], std_across[1], T)
    R = np.stack([tangent, normal], axis=2)  # columns: tangent, normal
    S = np.zeros((T, 2, 2))
    S[:, 0, 0] = std_along ** 2
    S[:, 1, 1] = across ** 2
    return R @ S @ R.transpose(0, 2, 1)


def points_in_polygons(Q: np.ndarray, polygons: Sequence[np.ndarray]) -> np.ndarray:
    """Even-odd point-in-polygon test against several polygons, vectorised.

    Parameters
    ----------
    Q : ndarray, shape (N, 2)
    polygons : sequence of ndarray, shape (V_i, 2)

    Returns
    -------
    ndarray, shape (N,), bool
        True where a point is inside any polygon.
    """
    Q = np.asarray(Q, dtype=float).reshape(-1, 2)
    inside = np.zeros(len(Q), dtype=bool)
    x, y = Q[:, 0:1], Q[:, 1:2]
    for P in polygons:
        a = np.asarray(P, dtype=float)
        b = np.roll(a, -1, axis=0)
        crosses = (a[:, 1] > y) != (b[:, 1] > y)  # (N, V) edge straddles the horizontal ray
        with np.errstate(divide="ignore", invalid="ignore"):
            xi = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        inside |= (np.count_nonzero(crosses & (x < xi), axis=1) % 2) == 1
    return inside


def segments_free(A: np.ndarray, B: np.ndarray, polygons: Sequence[np.ndarray]) -> np.ndarray:
    """Exact check that closed segments A[i]-B[i] miss every polygon, vectorised.

    A segment is free when neither endpoint is inside a polygon and it touches no polygon edge
    (orientation tests with a bounding-box test for collinear overlaps).

    Parameters
    ----------
    A, B : ndarray, shape (M, 2)
    polygons : sequence of ndarray, shape (V_i, 2)

    Returns
    -------
    ndarray, shape (M,), bool
    """
    A = np.asarray(A, dtype=float).reshape(-1, 2)
    B = np.asarray(B, dtype=float).reshape(-1, 2)
    free = ~(points_in_polygons(A, polygons) | points_in_polygons(B, polygons))

    def orient(p, q, r):
        return ((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
                - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))

    a, b = A[:, None, :], B[:, None, :]
    for P in polygons:
        p = np.asarray(P, dtype=float)[None, :, :]
        q = np.roll(np.asarray(P, dtype=float), -1, axis=0)[None, :, :]
        o1, o2 = orient(a, b, p), orient(a, b, q)
        o3, o4 = orient(p, q, a), orient(p, q, b)
        boxes = ((np.minimum(a[..., 0], b[..., 0]) <= np.maximum(p[..., 0], q[..., 0]))
                 & (np.minimum(p[..., 0], q[..., 0]) <= np.maximum(a[..., 0], b[..., 0]))
                 & (np.minimum(a[..., 1], b[..., 1]) <= np.maximum(p[..., 1], q[..., 1]))
                 & (np.minimum(p[..., 1], q[..., 1]) <= np.maximum(a[..., 1], b[..., 1])))
        hit = (o1 * o2 <= 0) & (o3 * o4 <= 0) & boxes
        free &= ~np.any(hit, axis=1)
    return free


def planar_problem(T: int = 100, obstacles: Sequence[np.ndarray] | None = None,
                   floor: float = 0.01, height: float = 0.2, std_along: float = 0.04,
                   std_across: tuple[float, float] = (0.08, 0.025)) -> PlanningProblem:
    """Build the 2-D planning problem of Figure 4.

    Parameters
    ----------
    T : int
        Number of guide points (aligned slots).
    obstacles : sequence of ndarray, shape (V_i, 2), optional
        Polygons; default ``(DEFAULT_OBSTACLE,)``; ``()`` for a free square.
    floor : float
        Positive constant added to H (keeps edge costs strictly positive).
    height : float
        Height of the guiding path's bump.
    std_along, std_across : float, (float, float)
        Standard deviations of the slot covariances (see :func:`guide_covariances`).

    Returns
    -------
    PlanningProblem
        With ``lower = (0, 0)``, ``upper = (1, 1)``.
    """
    guide = guide_curve(T, height)
    return _unit_square_problem(guide, guide_covariances(guide, std_along, std_across),
                                (DEFAULT_OBSTACLE,) if obstacles is None else obstacles, floor)


def _unit_square_problem(guide, cov, obstacles, floor: float) -> PlanningProblem:
    """The 2-D problem on the unit square: Mahalanobis cost to the guide, polygon obstacles."""
    if not floor > 0:
        raise ValueError(f"floor: must be > 0, got {floor}")
    polygons = [np.asarray(P, dtype=float) for P in obstacles]
    for i, P in enumerate(polygons):
        if P.ndim != 2 or P.shape[1] != 2 or len(P) < 3:
            raise ValueError(f"obstacles[{i}]: expected shape (V>=3, 2), got {P.shape}")
    return PlanningProblem(
        lower=np.zeros(2), upper=np.ones(2), guide=guide, guide_cov=cov,
        cost=MahalanobisCost(guide, cov, floor), in_collision=PolygonCollision(polygons),
        edge_free=PolygonEdges(polygons))


class MahalanobisCost:
    """H(x, t) = (x - guide[t])ᵀ Σ_t⁻¹ (x - guide[t]) + floor (a picklable callable).

    Parameters
    ----------
    guide : ndarray, shape (T, D)
    cov : ndarray, shape (T, D, D)
        Positive-definite covariances Σ_t.
    floor : float
        Added constant, > 0.
    """

    def __init__(self, guide: np.ndarray, cov: np.ndarray, floor: float):
        self.guide = np.asarray(guide, dtype=float)
        self.prec = np.linalg.inv(np.asarray(cov, dtype=float))
        self.floor = float(floor)

    def __call__(self, Q: np.ndarray, t: np.ndarray) -> np.ndarray:
        """H for Q (N, D) at slots t (N,), shape (N,)."""
        d = Q - self.guide[t]
        return np.einsum("ni,nij,nj->n", d, self.prec[t], d) + self.floor  # Mahalanobis² + floor


class PolygonCollision:
    """``in_collision(Q)``: points inside any of the polygons (a picklable callable)."""

    def __init__(self, polygons: Sequence[np.ndarray]):
        self.polygons = [np.asarray(P, dtype=float) for P in polygons]

    def __call__(self, Q: np.ndarray) -> np.ndarray:
        """(N,) bool for Q (N, 2)."""
        return points_in_polygons(Q, self.polygons)


class PolygonEdges:
    """``edge_free(A, B)``: segments that miss every polygon, exactly (a picklable callable)."""

    def __init__(self, polygons: Sequence[np.ndarray]):
        self.polygons = [np.asarray(P, dtype=float) for P in polygons]

    def __call__(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """(M,) bool for A, B (M, 2)."""
        return segments_free(A, B, self.polygons)


def grid_optimum(problem: PlanningProblem, n: int = 151, radius: float = 0.04) -> Plan:
    """Reference optimum: Dijkstra on an n x n lattice with MC-RRM's time alignment and edge cost.

    Every free lattice node (and the start and goal) is joined to every free lattice node within
    ``radius`` when the segment is free. Node slots are k(x) (start 0, goal T-1) and edges run
    forward in time with ``dgmp.problem.edge_cost``, exactly as in the roadmap.

    An 8- or 16-connected lattice is *not* a consistent reference for this cost: H_e sums one
    term per time slot and a level edge (k(x1) = k(x2)) costs a term too, so once lattice steps
    are shorter than the spacing of the guide points, refining the lattice adds level edges and
    raises the cost (16-connected on the default problem: 58.1 at n = 101, 61.0 at n = 201).
    Connecting all pairs within a fixed C-space radius makes the optimum fall as n grows
    (n = 51, 101, 151 with radius 0.06: 66.3, 54.9, 51.7), so the lattice optimum is an upper
    bound on the best path of the discretised cost that tightens with n.

    Parameters
    ----------
    problem : PlanningProblem
        A 2-D problem.
    n : int
        Lattice points per axis.
    radius : float
        Connection radius, C-space units.

    Returns
    -------
    Plan
        method "grid"; ``cost`` is the lattice optimum (``inf`` and "no_solution" if none).
    """
    if problem.dim != 2:
        raise ValueError(f"problem: grid_optimum needs a 2-D problem, got D={problem.dim}")
    if n < 2:
        raise ValueError(f"n: needs at least 2 lattice points per axis, got {n}")
    check_endpoints(problem)
    axes = [np.linspace(problem.lower[i], problem.upper[i], n) for i in range(2)]
    gx, gy = np.meshgrid(axes[0], axes[1], indexing="ij")
    X = np.vstack([np.stack([gx.ravel(), gy.ravel()], axis=1), problem.guide[[0, -1]]])
    N = n * n
    start, goal = N, N + 1
    t = time_index(problem, X)
    t[start], t[goal] = 0, problem.T - 1
    free = ~problem.in_collision(X)
    step = (problem.upper - problem.lower) / (n - 1)
    Ri, Rj = (int(math.floor(radius / s)) for s in step)
    offsets = [(i, j) for i in range(0, Ri + 1) for j in range(-Rj, Rj + 1)
               if (i > 0 or j > 0) and (i * step[0]) ** 2 + (j * step[1]) ** 2 <= radius ** 2]
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a_list, b_list = [], []
    for di, dj in offsets:
        ok = (ii + di < n) & (jj + dj >= 0) & (jj + dj < n)
        a = (ii * n + jj)[ok]
        b = ((ii + di) * n + jj + dj)[ok]
        a_list.append(a)
        b_list.append(b)
    for node in (start, goal):
        d = np.linalg.norm(X[:N] - X[node], axis=1)
        near = np.flatnonzero(d <= radius)
        a_list.append(np.full(near.size, node))
        b_list.append(near)
    a = np.concatenate(a_list)
    b = np.concatenate(b_list)
    keep = free[a] & free[b]
    a, b = a[keep], b[keep]
    ok = problem.edge_free(X[a], X[b])
    a, b = a[ok], b[ok]
    src = np.concatenate([a[t[a] <= t[b]], b[t[b] <= t[a]]])
    dst = np.concatenate([b[t[a] <= t[b]], a[t[b] <= t[a]]])
    w = edge_cost(problem, X[src], X[dst], t[src], t[dst])
    G = csr_matrix((w, (src, dst)), shape=(N + 2, N + 2))
    dist, pred = dijkstra(G, directed=True, indices=start, return_predecessors=True)
    edges = np.stack([src, dst], axis=1)
    if not np.isfinite(dist[goal]):
        return Plan(q=np.zeros((0, 2)), t=np.zeros(0, dtype=np.int64), cost=np.inf,
                    status="no_solution", history=[], samples=0, seconds=0.0, method="grid",
                    nodes=X, edges=edges, component=np.full(N + 2, -1),
                    sample_points=np.zeros((0, 2)))
    path = [goal]
    while path[-1] != start:
        path.append(pred[path[-1]])
    path = np.array(path[::-1])
    q, tq = expand_path(X[path], t[path])
    return Plan(q=q, t=tq, cost=float(dist[goal]), status="solved",
                history=[(0, float(dist[goal]), 0.0)], samples=0, seconds=0.0, method="grid",
                nodes=X, edges=edges, component=np.full(N + 2, -1),
                sample_points=np.zeros((0, 2)), path_nodes=path, node_times=t)


# --------------------------------------------------------------------------------------------
# A guiding path that comes back along itself (the loop limitation of k(x), Sec. 3.2.2)
# --------------------------------------------------------------------------------------------

HAIRPIN_OBSTACLE = np.array([[0.40, -0.10], [0.56, -0.10], [0.56, 0.56], [0.40, 0.56]])
"""The hairpin problem's obstacle: a box over the outbound pass and everything below it,
reaching past the middle line between the two passes (y = 0.5), shape (4, 2)."""


def hairpin_curve(T: int = 200, x0: float = 0.15, x1: float = 0.8, y_out: float = 0.3,
                  y_back: float = 0.7) -> np.ndarray:
    """A guiding path out and back: right along y = y_out, a half circle, left along y = y_back.

    The path runs at constant speed from (x0, y_out) to (x0, y_back), like a task that passes
    over the same region before and after its middle part (the spoon over the table before and
    after the pour) and returns near where it started.

    Parameters
    ----------
    T : int
        Number of slots (guide points), >= 2.
    x0, x1 : float
        Start/end and turning abscissa, x0 < x1.
    y_out, y_back : float
        Heights of the outbound and the return pass, y_out < y_back.

    Returns
    -------
    ndarray, shape (T, 2)
    """
    if T < 2:
        raise ValueError(f"T: needs at least 2 slots, got {T}")
    if not (x0 < x1 and y_out < y_back):
        raise ValueError(f"x0, x1, y_out, y_back: need x0 < x1 and y_out < y_back, got "
                         f"{x0}, {x1}, {y_out}, {y_back}")
    r = 0.5 * (y_back - y_out)
    straight = x1 - x0
    total = 2 * straight + math.pi * r
    s = np.linspace(0.0, total, T)
    out = s <= straight
    back = s >= straight + math.pi * r
    phi = np.clip((s - straight) / r, 0.0, math.pi)  # angle along the half circle
    x = np.where(out, x0 + s, np.where(back, x1 - (s - straight - math.pi * r),
                                       x1 + r * np.sin(phi)))
    y = np.where(out, y_out, np.where(back, y_back, y_out + r - r * np.cos(phi)))
    return np.stack([x, y], axis=1)


def hairpin_problem(T: int = 200, obstacles: Sequence[np.ndarray] | None = None,
                    floor: float = 0.01, std_along: float = 0.04,
                    std_across: float = 0.08) -> PlanningProblem:
    """The looping 2-D problem: the hairpin guiding path with an obstacle on its outbound pass.

    The obstacle (default :data:`HAIRPIN_OBSTACLE`) covers the outbound pass and the space below
    it, so every way around it passes closer to the return pass than to the outbound one: the
    paper's k(x) (nearest guide point) gives those detour nodes slots of the return pass.
    Cost as in :func:`planar_problem`, H = Mahalanobis² to the slot's guide point + floor,
    with a constant across-path standard deviation.

    Parameters
    ----------
    T : int
        Number of slots.
    obstacles : sequence of ndarray, shape (V_i, 2), optional
        Polygons; default ``(HAIRPIN_OBSTACLE,)``.
    floor : float
        Constant added to H, > 0.
    std_along, std_across : float
        Standard deviations of the slot covariances along and across the path.

    Returns
    -------
    PlanningProblem
        On the unit square; start (0.15, 0.3), goal (0.15, 0.7).
    """
    guide = hairpin_curve(T)
    cov = guide_covariances(guide, std_along, (std_across, std_across))
    return _unit_square_problem(guide, cov,
                                (HAIRPIN_OBSTACLE,) if obstacles is None else obstacles, floor)


def time_grid_optimum(problem: PlanningProblem, n: int = 101, radius: float = 0.03) -> Plan:
    """Reference optimum in configuration x time, independent of any time alignment k(x).

    Dynamic programming over states (lattice node, slot): at every slot t = 1..T-1 the path
    moves from its node to a free lattice node within ``radius`` (or stays) along a free
    segment and pays H(x, t) there, so the cost is Σ_{t>=1} H(q_t, t) over exactly T - 1
    moves, the scale of :func:`dgmp.problem.trajectory_cost`. Start and goal are the lattice
    nodes nearest guide[0] and guide[-1] (exact when they lie on the lattice). Unlike
    :func:`grid_optimum`, which inherits k(x) and so its misalignment on a looping guide,
    this is the optimum of the time-indexed cost itself, at one move of at most ``radius`` per
    slot and no pauses; MC-RRM may pause (repeat a slot, paying a term) or move faster, so it
    is a reference, not a strict bound.

    Parameters
    ----------
    problem : PlanningProblem
        A 2-D problem.
    n : int
        Lattice points per axis.
    radius : float
        Largest move per slot, C-space units (several lattice steps).

    Returns
    -------
    Plan
        method "grid"; ``q`` (T, 2) and ``t`` = 0..T-1 the optimal lattice trajectory.
    """
    if problem.dim != 2:
        raise ValueError(f"problem: time_grid_optimum needs a 2-D problem, got D={problem.dim}")
    if n < 2:
        raise ValueError(f"n: needs at least 2 lattice points per axis, got {n}")
    check_endpoints(problem)
    axes = [np.linspace(problem.lower[i], problem.upper[i], n) for i in range(2)]
    gx, gy = np.meshgrid(axes[0], axes[1], indexing="ij")
    X = np.stack([gx.ravel(), gy.ravel()], axis=1)
    step = (problem.upper - problem.lower) / (n - 1)
    Ri, Rj = (int(math.floor(radius / s)) for s in step)
    offsets = [(i, j) for i in range(-Ri, Ri + 1) for j in range(-Rj, Rj + 1)
               if (i * step[0]) ** 2 + (j * step[1]) ** 2 <= radius ** 2]
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    free_node = ~problem.in_collision(X)
    src = np.full((len(offsets), n * n), -1, dtype=np.int64)  # predecessor of node j per move
    for m, (di, dj) in enumerate(offsets):
        pi, pj = ii - di, jj - dj
        ok = (pi >= 0) & (pi < n) & (pj >= 0) & (pj < n)
        a = (pi * n + pj)[ok]
        b = (ii * n + jj)[ok]
        good = free_node[a] & free_node[b]
        a, b = a[good], b[good]
        moving = a != b
        good = np.ones(len(a), dtype=bool)
        good[moving] = problem.edge_free(X[a[moving]], X[b[moving]])
        src[m, b[good]] = a[good]
    start = int(np.argmin(np.linalg.norm(X - problem.guide[0], axis=1)))
    goal = int(np.argmin(np.linalg.norm(X - problem.guide[-1], axis=1)))
    V = np.full(n * n, np.inf)
    V[start] = 0.0
    arg = np.zeros((problem.T, n * n), dtype=np.int16)
    safe = np.where(src >= 0, src, 0)
    nodes_t = np.zeros(n * n, dtype=np.int64)
    for t in range(1, problem.T):
        cand = np.where(src >= 0, V[safe], np.inf)  # (moves, n²) cost of arriving by each move
        arg[t] = np.argmin(cand, axis=0)
        best = cand[arg[t], np.arange(n * n)]
        nodes_t[:] = t
        V = best + problem.cost(X, nodes_t)  # Σ H(q_t, t): one term per slot
    if not np.isfinite(V[goal]):
        return Plan(q=np.zeros((0, 2)), t=np.zeros(0, dtype=np.int64), cost=np.inf,
                    status="no_solution", history=[], samples=0, seconds=0.0, method="grid",
                    nodes=X, edges=np.zeros((0, 2), dtype=np.int64),
                    component=np.full(n * n, -1), sample_points=np.zeros((0, 2)))
    path = np.empty(problem.T, dtype=np.int64)
    path[-1] = goal
    for t in range(problem.T - 1, 0, -1):
        path[t - 1] = src[arg[t, path[t]], path[t]]
    return Plan(q=X[path], t=np.arange(problem.T), cost=float(V[goal]), status="solved",
                history=[(0, float(V[goal]), 0.0)], samples=0, seconds=0.0, method="grid",
                nodes=X, edges=np.zeros((0, 2), dtype=np.int64), component=np.full(n * n, -1),
                sample_points=np.zeros((0, 2)))
