"""Tests of the mean, RRT, RRT-Connect and PRM baselines, and of MC-RRM against PRM (Figure 5)."""

import numpy as np
import pytest

from dgmp.fast.mcrrm import plan_mcrrm
from dgmp.planning.baselines import (GOAL_BIAS, PRMOptions, RRTConnectOptions, RRTOptions,
                                     _drop_collinear, arc_length_times, plan_mean, plan_prm,
                                     plan_rrt, plan_rrt_connect)
from dgmp.problem import MCRRMOptions, PlanningProblem, edge_cost, expand_path, trajectory_cost
from dgmp.world.planar import WALL, planar_problem

# a wall across the guiding path with a gap near the top of the square
GAP_WALL = np.array([[0.45, -0.1], [0.55, -0.1], [0.55, 0.85], [0.45, 0.85]])
BALL_CENTRE, BALL_RADIUS = np.full(6, 0.5), 0.3  # a ball on the 6-D problem's guiding path


class BallCollision:
    """In collision: inside the ball (closed)."""

    def __call__(self, Q):
        return np.linalg.norm(np.asarray(Q) - BALL_CENTRE, axis=1) <= BALL_RADIUS


class BallEdges:
    """Free: the closed segment A-B keeps out of the ball (exact point-segment distance)."""

    def __call__(self, A, B):
        d = B - A
        s = np.clip(np.einsum("ij,ij->i", BALL_CENTRE - A, d)
                    / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0.0, 1.0)
        return np.linalg.norm(A + s[:, None] * d - BALL_CENTRE, axis=1) > BALL_RADIUS


@pytest.fixture(scope="module")
def ball_problem():
    """A 6-D problem on the unit box: the straight guide from 0.1 to 0.9 through a ball."""
    T = 60
    guide = np.linspace(0.1, 0.9, T)[:, None] * np.ones(6)
    return PlanningProblem(lower=np.zeros(6), upper=np.ones(6), guide=guide,
                           guide_cov=np.tile(0.01 * np.eye(6), (T, 1, 1)),
                           cost=lambda Q, t: 1.0 + np.sum((Q - guide[t]) ** 2, axis=1),
                           in_collision=BallCollision(), edge_free=BallEdges())


@pytest.fixture(scope="module")
def problem():
    return planar_problem()


@pytest.fixture(scope="module")
def gap_problem():
    return planar_problem(obstacles=[GAP_WALL])


def densely_free(problem, q, step=1e-3):
    """True when every straight move between consecutive configurations is free at ``step``."""
    a, b = q[:-1], q[1:]
    n = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / step).astype(int), 1)
    e = np.repeat(np.arange(len(a)), n + 1)
    f = np.concatenate([np.linspace(0, 1, k + 1) for k in n])
    pts = a[e] + f[:, None] * (b[e] - a[e])
    return not problem.in_collision(pts).any() and problem.edge_free(a, b).all()


def well_formed(problem, plan):
    """Start and goal at the ends, slots non-decreasing from 0 to T-1."""
    return (np.array_equal(plan.q[0], problem.guide[0])
            and np.array_equal(plan.q[-1], problem.guide[-1])
            and plan.t[0] == 0 and plan.t[-1] == problem.T - 1
            and np.all(np.diff(plan.t) >= 0) and len(plan.q) == len(plan.t))


def cost_at(plan, n):
    """Best cost found with at most n samples (inf before the first solution)."""
    return min((c for s, c, _ in plan.history if s <= n), default=np.inf)


# --- mean ----------------------------------------------------------------------------------

def test_mean_is_the_guiding_path_and_collides_here(problem):
    """The mean baseline returns the guide unchecked; around the obstacle it is in collision."""
    plan = plan_mean(problem)
    assert plan.status == "solved" and plan.samples == 0
    assert np.array_equal(plan.q, problem.guide) and np.array_equal(plan.t, np.arange(problem.T))
    t = np.arange(1, problem.T)
    assert plan.cost == pytest.approx(problem.cost(problem.guide[1:], t).sum())
    assert problem.in_collision(plan.q).any()


# --- goal-biased RRT ----------------------------------------------------------------------

def test_rrt_is_goal_biased_and_solves_the_gap_and_a_6d_ball(gap_problem, ball_problem):
    """Goal bias 5% by default; RRT solves the planar gap and a 6-D ball, free edge by edge."""
    assert RRTOptions().goal_bias == GOAL_BIAS == 0.05
    for prob in (gap_problem, ball_problem):
        assert prob.in_collision(plan_mean(prob).q).any()  # negative control: the guide collides
        for seed in range(3):
            plan = plan_rrt(prob, RRTOptions(max_samples=20_000), rng=seed)
            assert plan.status == "solved" and plan.method == "rrt" and well_formed(prob, plan)
            X = plan.nodes[plan.path_nodes]
            assert prob.edge_free(X[:-1], X[1:]).all() and not prob.in_collision(X).any()
            assert prob.edge_free(plan.q[:-1], plan.q[1:]).all()
            assert plan.cost == pytest.approx(trajectory_cost(prob, plan.q, plan.t))


def test_rrt_returns_the_tree_branch_unshortened(gap_problem):
    """The path is the tree's branch from root to goal, executed as it is (no shortcut)."""
    plan = plan_rrt(gap_problem, RRTOptions(max_samples=20_000), rng=1)
    ids = plan.path_nodes
    assert ids[0] == 0 and np.array_equal(plan.nodes[ids[-1]], gap_problem.guide[-1])
    tree_edges = set(map(tuple, plan.edges))
    assert len(tree_edges) == len(plan.nodes) - 1  # a tree: one parent edge per non-root node
    assert all((a, b) in tree_edges for a, b in zip(ids[:-1], ids[1:]))
    X = plan.nodes[ids]
    keep = _drop_collinear(X)
    q, t = expand_path(X[keep], arc_length_times(X[keep], gap_problem.T))
    assert np.array_equal(plan.q, q) and np.array_equal(plan.t, t)
    length = np.linalg.norm(np.diff(X, axis=0), axis=1).sum()
    executed = np.linalg.norm(np.diff(plan.q, axis=0), axis=1).sum()
    assert executed == pytest.approx(length, rel=1e-12)  # no shortcut
    # negative control: the straight chord from start to goal is far shorter than the branch
    assert np.linalg.norm(X[-1] - X[0]) < 0.8 * length


def test_rrt_same_seed_same_plan_other_seed_other_plan(gap_problem):
    """Under one seed RRT returns the same plan twice; another seed gives another plan."""
    a, b, c = (plan_rrt(gap_problem, RRTOptions(max_samples=20_000), rng=s) for s in (4, 4, 5))
    assert np.array_equal(a.q, b.q) and np.array_equal(a.t, b.t) and a.samples == b.samples
    assert np.array_equal(a.sample_points, b.sample_points)
    assert a.q.shape != c.q.shape or not np.array_equal(a.q, c.q)


@pytest.mark.parametrize("bias", [0.0, GOAL_BIAS, 0.2])
def test_rrt_goal_samples_are_the_stated_fraction(bias):
    """Behind a wall the whole budget is drawn; the goal is that fraction of it (binomial, 4 sd)."""
    prob = planar_problem(obstacles=[WALL])
    n = 4000
    plan = plan_rrt(prob, RRTOptions(max_samples=n, goal_bias=bias), rng=0)
    assert plan.status == "no_solution" and plan.samples == n and len(plan.sample_points) == n
    goal = np.all(plan.sample_points == prob.guide[-1], axis=1).sum()
    assert abs(goal - n * bias) <= 4.0 * np.sqrt(n * bias * (1 - bias))
    assert (goal == 0) == (bias == 0.0)
    with pytest.raises(ValueError, match="goal_bias"):
        RRTOptions(goal_bias=1.5)


def test_rrt_no_solution_behind_a_wall():
    """Behind a wall RRT spends its budget and returns no_solution with an empty path."""
    blocked = plan_rrt(planar_problem(obstacles=[WALL]), RRTOptions(max_samples=300), rng=0)
    assert blocked.status == "no_solution" and blocked.samples == 300 and blocked.q.shape == (0, 2)
    assert blocked.cost == np.inf and len(blocked.path_nodes) == 0


# --- RRT-Connect ---------------------------------------------------------------------------

def test_arc_length_times_known_answer():
    """Slots are proportional to arc length: lengths 1 and 3 over 5 slots give 0, 1, 4."""
    X = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 3.0]])
    assert np.array_equal(arc_length_times(X, 5), [0, 1, 4])


def test_drop_collinear_keeps_the_geometry():
    """Interior nodes of straight runs are dropped, corners kept."""
    X = np.array([[0, 0], [1, 0], [2, 0], [2, 1], [2, 2], [3, 3]], dtype=float)
    assert np.array_equal(_drop_collinear(X), [0, 2, 4, 5])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rrt_connect_finds_a_collision_free_path_through_a_gap(gap_problem, seed):
    """RRT-Connect finds a densely collision-free, time-parameterised path through the gap."""
    assert not densely_free(gap_problem, plan_mean(gap_problem).q)  # negative control
    plan = plan_rrt_connect(gap_problem, RRTConnectOptions(max_samples=20000), rng=seed)
    assert plan.method == "rrt-connect"
    assert plan.status == "solved" and well_formed(gap_problem, plan)
    assert densely_free(gap_problem, plan.q)
    assert plan.q[:, 1].max() > 0.85  # it went through the gap above the wall
    assert plan.cost == pytest.approx(trajectory_cost(gap_problem, plan.q, plan.t))
    # the executed slots follow the arc length along the path
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(plan.q, axis=0), axis=1))])
    assert np.all(np.abs(s / s[-1] * (gap_problem.T - 1) - plan.t) <= 1.0 + 1e-9)


def test_rrt_connect_on_the_default_problem_and_no_solution(problem):
    """RRT-Connect solves the default problem collision-free; behind a wall, no_solution."""
    plan = plan_rrt_connect(problem, rng=0)
    assert plan.status == "solved" and densely_free(problem, plan.q)
    blocked = plan_rrt_connect(planar_problem(obstacles=[WALL]), RRTConnectOptions(max_samples=300),
                               rng=0)
    assert blocked.status == "no_solution" and blocked.samples == 300 and blocked.q.shape == (0, 2)


# --- PRM -----------------------------------------------------------------------------------

def test_prm_plan_is_collision_free_and_anytime(problem):
    """PRM's path is densely free, its history never increases, its cost is its edge costs."""
    plan = plan_prm(problem, PRMOptions(max_samples=3000), rng=0)
    assert plan.status == "solved" and well_formed(problem, plan)
    assert densely_free(problem, plan.q)
    s, c, _ = map(np.array, zip(*plan.history))
    assert np.all(np.diff(s) > 0) and np.all(np.diff(c) <= 0)
    X, t = plan.nodes[plan.path_nodes], plan.node_times[plan.path_nodes]
    assert plan.cost == pytest.approx(edge_cost(problem, X[:-1], X[1:], t[:-1], t[1:]).sum())
    assert plan.cost == pytest.approx(trajectory_cost(problem, plan.q, plan.t))
    assert np.all(plan.component == -1)


def test_prm_wall_and_bad_endpoints(problem):
    """PRM returns no_solution behind a wall and refuses a start in collision."""
    blocked = plan_prm(planar_problem(obstacles=[WALL]), PRMOptions(max_samples=500), rng=0)
    assert blocked.status == "no_solution" and blocked.cost == np.inf
    box = np.array([[0.05, 0.45], [0.15, 0.45], [0.15, 0.55], [0.05, 0.55]])
    with pytest.raises(ValueError, match="start"):
        plan_prm(planar_problem(obstacles=[box]), rng=0)
    for plan_tree in (plan_rrt, plan_rrt_connect):
        with pytest.raises(ValueError, match="start"):
            plan_tree(planar_problem(obstacles=[box]), rng=0)


def test_figure5_mcrrm_below_prm(problem):
    """MC-RRM's cost is below PRM's at 3000 samples for seeds 0-4, and in median at 1000."""
    at_1k = []
    for seed in range(5):
        mc = plan_mcrrm(problem, MCRRMOptions(max_samples=3000), rng=seed)
        prm = plan_prm(problem, PRMOptions(max_samples=3000), rng=seed)
        assert cost_at(mc, 3000) < cost_at(prm, 3000), (seed, mc.cost, prm.cost)
        at_1k.append((cost_at(mc, 1000), cost_at(prm, 1000)))
    mc_1k, prm_1k = np.median(at_1k, axis=0)
    assert mc_1k < prm_1k, at_1k


def test_prm_lazy_and_eager_agree(problem):
    """PRM with lazy edge validation has the eager PRM's anytime costs, with far fewer checks."""
    lazy = plan_prm(problem, PRMOptions(max_samples=2000), rng=3)
    eager = plan_prm(problem, PRMOptions(max_samples=2000, lazy=False), rng=3)
    assert [h[:2] for h in lazy.history] == [h[:2] for h in eager.history]
    assert densely_free(problem, lazy.q)
    assert lazy.stats.segments_checked < eager.stats.segments_checked / 10


@pytest.mark.parametrize("plan_tree, Options", [(plan_rrt, RRTOptions),
                                                (plan_rrt_connect, RRTConnectOptions)])
def test_rrt_through_via_slots_passes_each_free_guide_point_at_its_slot(gap_problem, plan_tree,
                                                                        Options):
    """With via slots both tree planners visit each guide point (or the nearest free one)."""
    T = gap_problem.T
    via = (T // 5, T // 2, 4 * T // 5)
    plan = plan_tree(gap_problem, Options(max_samples=20_000, via=via), rng=3)
    assert plan.solved and well_formed(gap_problem, plan) and densely_free(gap_problem, plan.q)
    free = ~gap_problem.in_collision(gap_problem.guide)
    for v in via:
        ok = np.flatnonzero(free)
        slot = v if free[v] else int(ok[np.argmin(np.abs(ok - v))])
        hits = np.flatnonzero(plan.t == slot)
        assert hits.size and np.allclose(plan.q[hits], gap_problem.guide[slot])
    assert plan.cost == pytest.approx(trajectory_cost(gap_problem, plan.q, plan.t))
    # consecutive path nodes are edges of a leg's tree(s), or a leg's end and the next one's root
    ids, X = plan.path_nodes, plan.nodes[plan.path_nodes]
    edges = set(map(tuple, plan.edges))
    junction = [(a, b) not in edges and (b, a) not in edges for a, b in zip(ids[:-1], ids[1:])]
    gaps = np.linalg.norm(np.diff(X, axis=0), axis=1)[junction]
    assert np.all(gaps <= (1e-12 if plan_tree is plan_rrt else 0.05 * np.sqrt(2)) + 1e-12)


@pytest.mark.parametrize("plan_tree, Options", [(plan_rrt, RRTOptions),
                                                (plan_rrt_connect, RRTConnectOptions)])
def test_rrt_via_refuses_bad_slots(problem, plan_tree, Options):
    """Via slots must be increasing integers strictly inside the time axis."""
    with pytest.raises(ValueError, match="via"):
        Options(via=(10, 5))
    with pytest.raises(ValueError, match="via"):
        Options(via=(2.5,))
    with pytest.raises(ValueError, match="via"):
        plan_tree(problem, Options(via=(0, 10)), rng=0)
