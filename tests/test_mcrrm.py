"""Tests of the MC-RRM planner (Sec. 3.2.1-3.2.2) on the 2-D problem of Figure 4."""

import numpy as np
import pytest
from matplotlib.path import Path

from dgmp.fast import mcrrm
from dgmp.fast.mcrrm import NeighbourIndex, component_nearest, plan_mcrrm
from dgmp.planning.baselines import plan_mean
from dgmp.problem import (MCRRMOptions, PlanningProblem, edge_cost, expand_path, guide_components,
                          sample_guide_mixture, time_index, trajectory_cost)
from dgmp.world.planar import (DEFAULT_OBSTACLE, WALL, grid_optimum, planar_problem,
                               points_in_polygons, segments_free)


@pytest.fixture(scope="module")
def problem():
    return planar_problem()


@pytest.fixture(scope="module")
def plan_2k(problem):
    return plan_mcrrm(problem, MCRRMOptions(max_samples=2000), rng=0)


@pytest.fixture(scope="module")
def plan_5k(problem):
    return plan_mcrrm(problem, MCRRMOptions(max_samples=5000, snapshots=(0, 40, 400)), rng=0)


def densely_free(problem, q, step=1e-3):
    """True when every straight move between consecutive configurations is free at ``step``."""
    a, b = q[:-1], q[1:]
    n = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / step).astype(int), 1)
    e = np.repeat(np.arange(len(a)), n + 1)
    f = np.concatenate([np.linspace(0, 1, k + 1) for k in n])
    pts = a[e] + f[:, None] * (b[e] - a[e])
    return not problem.in_collision(pts).any() and problem.edge_free(a, b).all()


def with_fields(problem, **changes):
    """A copy of a PlanningProblem's constructor arguments with some replaced."""
    fields = dict(lower=problem.lower, upper=problem.upper, guide=problem.guide,
                  guide_cov=problem.guide_cov, cost=problem.cost,
                  in_collision=problem.in_collision, edge_free=problem.edge_free)
    fields.update(changes)
    return fields


# --- the planar problem's geometry ---------------------------------------------------------

def test_point_in_polygon_matches_matplotlib():
    """The vectorised even-odd test agrees with matplotlib's Path.contains_points."""
    rng = np.random.default_rng(1)
    Q = rng.uniform(0, 1, (20000, 2))
    ours = points_in_polygons(Q, [DEFAULT_OBSTACLE])
    ref = Path(DEFAULT_OBSTACLE).contains_points(Q)
    assert ours.any() and (~ours).any()
    assert np.array_equal(ours, ref)


def test_segment_check_matches_dense_sampling():
    """The exact segment test agrees with point checks at 1e-4 along random segments."""
    rng = np.random.default_rng(2)
    A = rng.uniform(0.3, 0.75, (400, 2))
    B = A + rng.normal(0, 0.08, (400, 2))
    exact = segments_free(A, B, [DEFAULT_OBSTACLE])
    f = np.linspace(0, 1, 4001)
    pts = A[:, None, :] + f[None, :, None] * (B - A)[:, None, :]
    sampled = ~points_in_polygons(pts.reshape(-1, 2), [DEFAULT_OBSTACLE]).reshape(400, -1).any(1)
    assert exact.any() and (~exact).any()
    assert np.array_equal(exact, sampled)


# --- building blocks -----------------------------------------------------------------------

def test_time_index_is_nearest_guide_point(problem):
    """k(x) is the slot of the nearest guide point (brute-force cross-check)."""
    X = np.random.default_rng(3).uniform(0, 1, (500, 2))
    d = np.linalg.norm(X[:, None, :] - problem.guide[None], axis=2)
    assert np.array_equal(time_index(problem, X), np.argmin(d, axis=1))


def test_edge_cost_matches_the_paper_sum(problem):
    """H_e equals Σ_{t=t1+1..t2} H(x1 + (x2-x1)(t-t1)/(t2-t1), t), and H(x2, t1) when level."""
    rng = np.random.default_rng(4)
    X1, X2 = rng.uniform(0, 1, (50, 2)), rng.uniform(0, 1, (50, 2))
    t1 = rng.integers(0, 60, 50)
    t2 = t1 + rng.integers(0, 30, 50)
    t2[:5] = t1[:5]  # level edges
    ours = edge_cost(problem, X1, X2, t1, t2)
    for i in range(50):
        if t2[i] == t1[i]:
            ref = problem.cost(X2[i:i + 1], t1[i:i + 1])[0]
        else:
            ts = np.arange(t1[i] + 1, t2[i] + 1)
            P = X1[i] + (X2[i] - X1[i]) * ((ts - t1[i]) / (t2[i] - t1[i]))[:, None]
            ref = problem.cost(P, ts).sum()
        assert ours[i] == pytest.approx(ref, rel=1e-12)
    assert np.all(ours > 0)


def test_edge_cost_rejects_backward_edges(problem):
    """An edge backward in time is refused (the graph is directed forward in time)."""
    with pytest.raises(ValueError, match="t2 < t1"):
        edge_cost(problem, problem.guide[:1], problem.guide[1:2], [5], [4])


def test_expand_path_interpolates_each_edge_at_its_slots():
    """Executing a node path visits every slot once per edge step; a level edge repeats a slot."""
    Xn = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 1.0], [3.0, 4.0]])
    q, t = expand_path(Xn, np.array([0, 3, 3, 5]))
    assert np.array_equal(t, [0, 1, 2, 3, 3, 4, 5])
    assert np.allclose(q, [[0, 0], [1, 0], [2, 0], [3, 0], [3, 1], [3, 2.5], [3, 4]])


def test_guide_components_split_at_the_obstacle(problem):
    """The obstacle cuts the guiding path into two components; colliding points are -1."""
    labels = guide_components(problem)
    hit = problem.in_collision(problem.guide)
    assert hit.any()
    assert np.array_equal(labels < 0, hit)
    assert sorted(set(labels[labels >= 0])) == [0, 1]
    assert np.all(np.diff(labels[labels >= 0]) >= 0)


def test_mixture_samples_have_the_mixture_moments():
    """GMM samples have the mixture's mean and covariance (law of total covariance)."""
    p = planar_problem(obstacles=())
    wide = PlanningProblem(**with_fields(p, lower=np.full(2, -10.0), upper=np.full(2, 10.0)))
    S = sample_guide_mixture(wide, 100_000, np.random.default_rng(5), cov_scale=2.0)
    mean = p.guide.mean(axis=0)
    cov = 2.0 * p.guide_cov.mean(axis=0) + np.cov(p.guide.T, bias=True)
    assert np.allclose(S.mean(axis=0), mean, atol=3e-3)
    assert np.allclose(np.cov(S.T), cov, atol=2e-3)
    inside = sample_guide_mixture(p, 5000, np.random.default_rng(5), cov_scale=4.0)
    assert np.all((inside >= 0) & (inside <= 1))


def test_neighbour_index_matches_brute_force():
    """The growing k-d tree returns the k nearest within r, like a brute-force search."""
    rng = np.random.default_rng(6)
    X = rng.uniform(0, 1, (3000, 3))
    index = NeighbourIndex(3, leaf=64)
    for lo in range(0, 3000, 257):
        index.add(X[lo:lo + 257], np.arange(lo, min(lo + 257, 3000)))
    Q = rng.uniform(0, 1, (40, 3))
    d, j = index.query(Q, k=7, radius=0.15)
    D = np.linalg.norm(Q[:, None] - X[None], axis=2)
    for i in range(40):
        ref = np.argsort(D[i])[:7]
        ref = set(ref[D[i, ref] <= 0.15])
        assert set(j[i][j[i] >= 0]) == ref
    dn, jn = index.nearest(Q)
    assert np.array_equal(jn, np.argmin(D, axis=1))


def test_neighbour_index_rows_are_the_k_smallest_distance_label_pairs_sorted():
    """With duplicate points (exact ties) in 6-D, over many leaf splits, each row is
    the k smallest (squared distance, label) pairs within r, ascending; fewer points than k give
    k' = n columns; an empty index gives none; k < 1 is refused."""
    rng = np.random.default_rng(7)
    X = np.round(rng.normal(size=(2500, 6)), 1)
    X[1500:] = X[rng.integers(0, 1500, 1000)]                  # duplicates
    ids = rng.permutation(10_000)[:2500]
    index = NeighbourIndex(6, leaf=64)
    assert index.query(X[:3], 5)[1].shape == (3, 0)
    for lo in range(0, 2500, 333):
        index.add(X[lo:lo + 333], ids[lo:lo + 333])
    assert index.tree.leaves > 40              # leaves split, duplicates among them
    Q = np.vstack([X[:20], rng.normal(size=(20, 6))])
    for k, r in ((1, np.inf), (12, 1.2), (40, np.inf)):
        d, j = index.query(Q, k, r)
        for i, q in enumerate(Q):
            d2 = sum((q[c] - X[:, c]) ** 2 for c in range(6))    # the kernel's order of sums
            order = np.lexsort((ids, d2))
            order = order[np.sqrt(d2[order]) <= r][:k]
            assert np.array_equal(j[i, :len(order)], ids[order])
            assert np.all(j[i, len(order):] == -1) and np.all(np.isinf(d[i, len(order):]))
            np.testing.assert_allclose(d[i, :len(order)], np.sqrt(d2[order]), rtol=0, atol=1e-12)
    small = NeighbourIndex(6)
    small.add(X[:3], ids[:3])
    assert small.query(Q, 10)[1].shape == (len(Q), 3)
    with pytest.raises(ValueError, match="k"):
        index.query(Q, 0)


def test_kd_tree_boxes_bound_their_points_through_splits_of_duplicates():
    """fastknn.KDTree grown one batch at a time: every point sits in one leaf of at most
    ``leaf`` points, every node's box is the bounding box of the points below it, also when
    hundreds of copies of one point and points equal along one axis force splits by position;
    queries then equal brute force."""
    from dgmp.fast.knn import KDTree
    rng = np.random.default_rng(11)
    X = np.vstack([rng.normal(size=(700, 4)), np.tile([0.5, -1.0, 2.0, 0.0], (300, 1)),
                   np.column_stack([np.zeros(200), rng.normal(size=(200, 3))])])
    X = X[rng.permutation(len(X))]
    tree = KDTree(4, leaf=8)
    for lo in range(0, len(X), 97):
        tree.add(X[lo:lo + 97], np.arange(lo, min(lo + 97, len(X))))
    assert tree.n == len(X)

    def below(nd):
        c = tree.child[nd]
        if c < 0:
            k = tree.count[nd]
            assert 1 <= k <= 8
            return list(tree.bids[tree.bucket[nd], :k])
        return below(c) + below(c + 1)

    def check(nd):
        ids = below(nd)
        np.testing.assert_array_equal(tree.box[nd, 0], X[ids].min(axis=0))
        np.testing.assert_array_equal(tree.box[nd, 1], X[ids].max(axis=0))
        if tree.child[nd] >= 0:
            check(tree.child[nd])
            check(tree.child[nd] + 1)
        return ids

    assert sorted(check(0)) == list(range(len(X)))
    Q = np.vstack([X[:5], [[0.5, -1.0, 2.0, 0.0]], rng.normal(size=(10, 4))])
    d, j = tree.query(Q, 20, 1.5)
    for i, q in enumerate(Q):
        d2 = sum((q[c] - X[:, c]) ** 2 for c in range(4))
        order = np.lexsort((np.arange(len(X)), d2))
        order = order[np.sqrt(d2[order]) <= 1.5][:20]
        assert np.array_equal(j[i, :len(order)], order)
    with pytest.raises(ValueError, match="leaf"):
        KDTree(4, leaf=1)


# --- planning ------------------------------------------------------------------------------

def test_no_obstacle_returns_the_guiding_path_at_once():
    """Without an obstacle the first Dijkstra (0 samples) returns the guiding path itself."""
    p = planar_problem(obstacles=())
    plan = plan_mcrrm(p, rng=0)
    assert plan.status == "solved" and plan.samples == 0
    assert np.array_equal(plan.q, p.guide) and np.array_equal(plan.t, np.arange(p.T))
    assert plan.cost == pytest.approx(plan_mean(p).cost)
    assert plan.cost == pytest.approx((p.T - 1) * 0.01)  # the floor: H = 0 on the guide


def test_obstacle_plan_is_collision_free_and_well_formed(problem, plan_5k):
    """Around the obstacle the plan is densely free, runs from start to goal, times monotone."""
    assert plan_mean(problem).q.shape == (problem.T, 2)
    assert not densely_free(problem, plan_mean(problem).q)  # negative control: the guide collides
    plan = plan_5k
    assert plan.status == "solved"
    assert np.array_equal(plan.q[0], problem.guide[0])
    assert np.array_equal(plan.q[-1], problem.guide[-1])
    assert plan.t[0] == 0 and plan.t[-1] == problem.T - 1
    assert np.all(np.diff(plan.t) >= 0)
    assert set(plan.t) == set(range(problem.T))
    assert densely_free(problem, plan.q)


def test_plan_cost_is_its_edge_costs_and_its_trajectory_cost(problem, plan_5k):
    """The plan's cost equals the sum of its edge costs and Σ_{k>=1} H(q_k, t_k)."""
    path = plan_5k.path_nodes
    X, t = plan_5k.nodes[path], plan_5k.node_times[path]
    assert np.array_equal(plan_5k.node_times, np.concatenate(
        [np.flatnonzero(guide_components(problem) >= 0),
         time_index(problem, plan_5k.nodes[(guide_components(problem) >= 0).sum():])]))
    edges = edge_cost(problem, X[:-1], X[1:], t[:-1], t[1:])
    assert plan_5k.cost == pytest.approx(edges.sum(), rel=1e-12)
    assert plan_5k.cost == pytest.approx(trajectory_cost(problem, plan_5k.q, plan_5k.t), rel=1e-12)
    assert plan_5k.cost > (problem.T - 1) * 0.01  # each of the T-1 slots costs >= the floor


def test_anytime_cost_never_increases(problem, plan_2k, plan_5k):
    """History costs never increase, and the same seed with a larger budget ends no worse."""
    for plan in (plan_2k, plan_5k):
        s, c, sec = map(np.array, zip(*plan.history))
        assert np.all(np.diff(s) > 0) and np.all(np.diff(c) <= 0) and np.all(np.diff(sec) >= 0)
        assert c[-1] == plan.cost and s[-1] == plan.samples
    assert plan_5k.cost <= plan_2k.cost
    # the larger run repeats the smaller one's history, then its roadmap only grows
    assert [h[:2] for h in plan_2k.history[:-1]] == [h[:2] for h in plan_5k.history
                                                     if h[0] < 2000]
    assert min(c for s, c, _ in plan_5k.history if s >= 2000) <= plan_2k.cost


def test_mcrrm_converges_toward_the_grid_optimum(problem):
    """After 5000 samples MC-RRM's cost is within 10% of the lattice optimum (seeds 0-2)."""
    ref = grid_optimum(problem).cost
    assert ref > (problem.T - 1) * 0.01  # the detour costs more than the guide's floor
    for seed in range(3):
        plan = plan_mcrrm(problem, MCRRMOptions(max_samples=5000), rng=seed)
        assert abs(plan.cost / ref - 1) <= 0.10, (seed, plan.cost, ref)
    first = plan_mcrrm(problem, MCRRMOptions(max_samples=300), rng=0)
    assert first.cost / ref - 1 > 0.10  # negative control: 300 samples are not enough


def test_same_seed_same_plan_different_seed_different_roadmap(problem, plan_2k):
    """The planner is deterministic given the seed, and the seed matters."""
    again = plan_mcrrm(problem, MCRRMOptions(max_samples=2000), rng=np.random.default_rng(0))
    other = plan_mcrrm(problem, MCRRMOptions(max_samples=2000), rng=1)
    assert np.array_equal(again.q, plan_2k.q) and again.cost == plan_2k.cost
    assert np.array_equal(again.nodes, plan_2k.nodes)
    assert np.array_equal(again.edges, plan_2k.edges)
    assert not np.array_equal(other.sample_points, plan_2k.sample_points)
    assert not np.array_equal(other.nodes, plan_2k.nodes)


def test_component_nearest_equals_each_components_own_query():
    """The nearest member of each component, found among the k nearest of the union (or in
    the component's own index when none is), equals the component's own nearest-node query:
    nodes in several components, exact duplicates, and components too sparse to appear."""
    rng = np.random.default_rng(11)
    X = np.round(rng.uniform(0, 1, (1500, 4)), 2)
    X[1000:] = X[rng.integers(0, 1000, 500)]                  # duplicates: ties by label
    member = rng.uniform(size=(1500, 4)) < [0.9, 0.5, 0.3, 0.004]
    member[np.arange(1500), rng.integers(0, 4, 1500)] = True   # every node in some component
    union = NeighbourIndex(4)
    union.add(X, np.arange(1500))
    comps = []
    for c in range(4):
        index = NeighbourIndex(4)
        mine = np.flatnonzero(member[:, c])
        index.add(X[mine], mine)
        comps.append(index)
    Q = np.vstack([X[:30], rng.uniform(0, 1, (30, 4))])
    near, d, j = component_nearest(union, member, comps, Q, k=6)
    for c in range(4):
        assert np.array_equal(near[:, c], comps[c].nearest(Q)[1])
    d_ref, j_ref = union.query(Q, 6)
    assert np.array_equal(j, j_ref) and np.array_equal(d, d_ref)


def test_first_members_takes_the_first_label_of_each_set_in_row_order():
    """fastknn.first_members: per row and set the first member in the row's order, -1 where
    the row (cut short by -1) holds none."""
    from dgmp.fast import knn as fastknn
    member = np.array([[1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 0, 0]], dtype=bool)
    lab = np.array([[3, 2, 0, 1], [1, 0, -1, -1], [-1, -1, -1, -1]])
    assert np.array_equal(fastknn.first_members(lab, member),
                          [[2, 2, -1], [0, 1, -1], [-1, -1, -1]])


@pytest.mark.parametrize("which", ["planar", "ball"])
def test_components_reaching_one_sample_share_one_node(which):
    """With share_nodes (the default) the roadmap holds exactly the configurations of the
    roadmap with one node per component, each once: the copies, and only they, are gone."""
    p = planar_problem() if which == "planar" else ball_problem()
    shared = plan_mcrrm(p, MCRRMOptions(max_samples=3000), rng=0)
    copies = plan_mcrrm(p, MCRRMOptions(max_samples=3000, share_nodes=False), rng=0)
    distinct = np.unique(copies.nodes, axis=0)
    assert len(distinct) < 0.7 * len(copies.nodes)             # copies there are
    assert np.array_equal(np.unique(shared.nodes, axis=0), distinct)
    assert len(shared.nodes) == len(distinct)
    assert shared.status == "solved" and densely_free(p, shared.q)


def test_one_query_for_nearest_nodes_and_candidates_gives_the_roadmap_of_separate_queries(
        problem, monkeypatch):
    """The fused k-nearest query (components' nearest nodes and the RRG candidates of a node
    at the sample) builds bitwise the roadmap that separate queries build."""
    fused = plan_mcrrm(problem, MCRRMOptions(max_samples=2000), rng=0)

    def separate(index, member, comps, Q, k):
        return (np.stack([c.nearest(Q)[1] for c in comps], axis=1), *index.query(Q, k))

    connect = mcrrm.Roadmap.connect
    monkeypatch.setattr(mcrrm, "component_nearest", separate)
    monkeypatch.setattr(mcrrm.Roadmap, "connect",
                        lambda self, ids, parents=None, known=None: connect(self, ids, parents))
    apart = plan_mcrrm(problem, MCRRMOptions(max_samples=2000), rng=0)
    assert np.array_equal(apart.nodes, fused.nodes) and np.array_equal(apart.edges, fused.edges)
    assert [h[:2] for h in apart.history] == [h[:2] for h in fused.history]
    assert apart.cost == fused.cost


def test_sequential_variant_also_solves(problem):
    """With batch_max=1 (strictly sequential RRT steps) the plan is also valid."""
    plan = plan_mcrrm(problem, MCRRMOptions(max_samples=1500, batch_max=1), rng=0)
    assert plan.status == "solved" and densely_free(problem, plan.q)


def test_snapshots_and_roadmap_fields(problem, plan_5k):
    """Snapshots are stored at the first batch boundary at or after each requested count."""
    got = [s.samples for s in plan_5k.snapshots]
    assert len(got) == 3 and all(0 <= g - want < 64 for g, want in zip(got, (0, 40, 400)))
    for s in plan_5k.snapshots:
        assert len(s.sample_points) == s.samples
        assert s.edges.max() < len(s.nodes) and len(s.component) == len(s.nodes)
    assert plan_5k.sample_points.shape == (5000, 2)
    assert np.all(plan_5k.component >= 0)  # every MC-RRM node belongs to a component
    assert len(plan_5k.snapshots[1].nodes) < len(plan_5k.snapshots[2].nodes) < len(plan_5k.nodes)


def test_convergence_window_stops_early(problem):
    """With a convergence window the planner stops before the budget once the cost settles."""
    o = MCRRMOptions(max_samples=200_000, converge_window=3000, converge_rtol=0.01)
    plan = plan_mcrrm(problem, o, rng=0)
    assert plan.samples < 200_000
    s, c, _ = map(np.array, zip(*plan.history))
    old = c[s <= s[-1] - 3000][-1]
    assert old - c[-1] <= 0.01 * c[-1]


def test_seconds_cap_stops_the_planner(problem, plan_2k):
    """max_seconds ends a run whose sample budget is out of reach, with the best plan so far.

    The cap is 0.5 s or four times the first solution's time in the 2,000-sample run, whichever
    is longer: on a loaded machine a fixed 0.5 s may end before any solution."""
    cap = max(0.5, 4.0 * plan_2k.history[0][2])
    plan = plan_mcrrm(problem, MCRRMOptions(max_samples=10**7, max_seconds=cap), rng=0)
    assert plan.samples < 10**7 and plan.seconds >= cap
    assert plan.status == "solved" and plan.history[-1][0] == plan.samples


def test_wall_gives_no_solution_not_an_exception():
    """When a wall blocks everything the planner returns status 'no_solution'."""
    p = planar_problem(obstacles=[WALL])
    plan = plan_mcrrm(p, MCRRMOptions(max_samples=1000), rng=0)
    assert plan.status == "no_solution" and plan.cost == np.inf
    assert plan.q.shape == (0, 2) and plan.history == [] and plan.samples == 1000


# --- bad inputs ----------------------------------------------------------------------------

def test_start_or_goal_in_collision_is_refused(problem):
    """A start or a goal in collision raises ValueError naming which."""
    box = lambda c: np.array([[c[0] - .05, c[1] - .05], [c[0] + .05, c[1] - .05],
                              [c[0] + .05, c[1] + .05], [c[0] - .05, c[1] + .05]])
    with pytest.raises(ValueError, match="start"):
        plan_mcrrm(planar_problem(obstacles=[box(problem.guide[0])]), rng=0)
    with pytest.raises(ValueError, match="goal"):
        plan_mcrrm(planar_problem(obstacles=[box(problem.guide[-1])]), rng=0)


@pytest.mark.parametrize("change, message", [
    (dict(guide=np.zeros((0, 2))), "guide: the guiding path is empty"),
    (dict(guide=np.zeros((1, 2))), "guide: needs at least 2"),
    (dict(guide=np.zeros((100, 3))), "guide: expected shape"),
    (dict(guide_cov=np.zeros((99, 2, 2))), "guide_cov: expected shape"),
    (dict(upper=np.ones(3)), "upper: expected shape"),
    (dict(upper=np.zeros(2)), "upper: must exceed lower"),
    (dict(guide_cov=np.tile(np.diag([1.0, -1.0]), (100, 1, 1))), "guide_cov: slot 0 is not pos"),
    (dict(guide_cov=np.tile([[1.0, 0.5], [0.0, 1.0]], (100, 1, 1))), "not symmetric"),
    (dict(cost="H"), "cost: must be callable"),
])
def test_bad_problem_fields_are_refused(problem, change, message):
    """Empty or mis-shaped fields raise ValueError naming the field."""
    fields = with_fields(problem, **change)
    with pytest.raises(ValueError, match=message):
        PlanningProblem(**fields)


def test_guide_covariance_may_be_singular_and_its_square_root_comes_on_first_use(problem):
    """A positive semi-definite covariance (rank 1, and zero) is accepted, one negative beyond
    1e-9 of its scale is refused naming its slot; the square roots, computed when first read,
    give S Sᵀ = Σ."""
    cov = np.tile([[1.0, 1.0], [1.0, 1.0]], (100, 1, 1))
    cov[7] = 0.0
    p = PlanningProblem(**with_fields(problem, guide_cov=cov))
    assert "cov_sqrt" not in p.__dict__
    S = p.cov_sqrt
    np.testing.assert_allclose(S @ S.transpose(0, 2, 1), cov, rtol=0, atol=1e-12)
    assert not S.flags.writeable and p.cov_sqrt is S
    bad = cov.copy()
    bad[42] = np.diag([1.0, -1e-6])
    with pytest.raises(ValueError, match="guide_cov: slot 42 is not positive"):
        PlanningProblem(**with_fields(problem, guide_cov=bad))
    bad[42] = np.diag([1.0, -1e-12])                   # rounding: within 1e-9 of the scale
    PlanningProblem(**with_fields(problem, guide_cov=bad))


def test_planar_problem_refuses_bad_arguments():
    """planar_problem rejects a non-positive floor and a degenerate polygon."""
    with pytest.raises(ValueError, match="floor"):
        planar_problem(floor=0.0)
    with pytest.raises(ValueError, match=r"obstacles\[0\]"):
        planar_problem(obstacles=[np.zeros((2, 2))])


def test_guide_outside_limits_and_bad_cost_are_refused(problem):
    """A guide point beyond the limits, or a cost that is not positive, raises ValueError."""
    g = problem.guide.copy()
    g[7, 0] = 1.5
    with pytest.raises(ValueError, match="guide: point 7"):
        PlanningProblem(**with_fields(problem, guide=g))
    zero = PlanningProblem(**with_fields(problem, cost=lambda Q, t: np.zeros(len(Q))))
    with pytest.raises(ValueError, match="cost: H"):
        plan_mcrrm(zero, MCRRMOptions(max_samples=10), rng=0)


@pytest.mark.parametrize("field, value", [("d_max", 0.0), ("max_samples", -1),
                                          ("dijkstra_every", 0), ("batch_max", 0),
                                          ("cov_scale", -1.0), ("k_factor", 0.0)])
def test_bad_options_are_refused(field, value):
    """Out-of-range options raise ValueError naming the option."""
    with pytest.raises(ValueError, match=field):
        MCRRMOptions(**{field: value})


def test_figure4_has_four_panels(problem, plan_5k):
    """figure4 draws panels (a)-(d) from a plan's snapshots and refuses a plan without them."""
    from matplotlib.figure import Figure

    from dgmp.study.plots import figure4
    fig = figure4(problem, plan_5k, [DEFAULT_OBSTACLE])
    assert isinstance(fig, Figure) and len(fig.axes) == 4
    assert [ax.get_title()[:3] for ax in fig.axes] == ["(a)", "(b)", "(c)", "(d)"]
    with pytest.raises(ValueError, match="snapshots"):
        figure4(problem, plan_mcrrm(problem, MCRRMOptions(max_samples=50), rng=0),
                [DEFAULT_OBSTACLE])


def ball_problem(D=6, T=80, radius=0.08):
    """A D-dimensional problem: straight guide through the unit cube, a ball on its middle."""
    s = np.linspace(0, 1, T)[:, None]
    guide = 0.2 + 0.6 * s * np.ones(D)
    cov = np.tile(np.eye(D) * 0.04 ** 2, (T, 1, 1))
    prec = np.linalg.inv(cov)
    centre = np.full(D, 0.5)

    def cost(Q, t):
        d = Q - guide[t]
        return np.einsum("ni,nij,nj->n", d, prec[t], d) + 0.01

    def edge_free(A, B):  # exact: distance from the centre to the segment
        v, w = B - A, centre - A
        f = np.clip((w * v).sum(1) / np.maximum((v * v).sum(1), 1e-300), 0, 1)
        return np.linalg.norm(A + f[:, None] * v - centre, axis=1) >= radius

    return PlanningProblem(np.zeros(D), np.ones(D), guide, cov, cost,
                           lambda Q: np.linalg.norm(Q - centre, axis=1) < radius, edge_free)


def test_six_dimensional_problem_is_solved_where_prm_fails():
    """In 6-D MC-RRM avoids a ball on the guide within 2000 samples; uniform PRM finds nothing."""
    from dgmp.planning.baselines import PRMOptions, plan_prm
    p = ball_problem()
    assert len(set(guide_components(p)) - {-1}) == 2
    plan = plan_mcrrm(p, MCRRMOptions(max_samples=2000), rng=0)
    assert plan.status == "solved" and plan.q.shape[1] == 6
    assert np.array_equal(plan.q[0], p.guide[0]) and np.array_equal(plan.q[-1], p.guide[-1])
    assert densely_free(p, plan.q) and np.all(np.diff(plan.t) >= 0)
    assert plan.cost == pytest.approx(trajectory_cost(p, plan.q, plan.t))
    prm = plan_prm(p, PRMOptions(max_samples=2000), rng=0)
    assert prm.cost > plan.cost


def test_dijkstra_schedule_hits_the_decades():
    """Dijkstra runs every 100 samples to 1000, then ten times per decade through 1k, 10k, 100k."""
    from dgmp.problem import dijkstra_schedule
    s = dijkstra_schedule(100, 100_000)
    assert list(s[:11]) == list(range(0, 1001, 100))
    assert {1000, 10_000, 100_000} <= set(s.tolist()) and len(s) == 31
    assert list(dijkstra_schedule(100, 250)) == [0, 100, 200, 250]


@pytest.mark.parametrize("seed", [0, 1])
def test_lazy_and_eager_validation_give_the_same_costs(problem, seed):
    """Lazy edge validation returns the eager roadmap's shortest path cost at every checkpoint."""
    lazy = plan_mcrrm(problem, MCRRMOptions(max_samples=3000), rng=seed)
    eager = plan_mcrrm(problem, MCRRMOptions(max_samples=3000, lazy=False), rng=seed)
    assert [h[:2] for h in lazy.history] == [h[:2] for h in eager.history]
    assert np.array_equal(lazy.nodes, eager.nodes)  # node creation never depends on them
    assert densely_free(problem, lazy.q)
    # far fewer segments checked, some pending edges never needed, none of them used
    assert lazy.stats.segments_checked < eager.stats.segments_checked / 5
    assert lazy.pending.any() and not eager.pending.any()
    used = set(zip(lazy.path_nodes[:-1], lazy.path_nodes[1:]))
    assert not used & set(map(tuple, lazy.edges[lazy.pending]))
    # the eager roadmap's free edges are exactly the lazy one's non-blocked, checked ones plus
    # its pending ones that are free
    pend = lazy.edges[lazy.pending]
    free = problem.edge_free(lazy.nodes[pend[:, 0]], lazy.nodes[pend[:, 1]])
    lazy_free = set(map(tuple, lazy.edges[~lazy.pending])) | set(map(tuple, pend[free]))
    assert lazy_free == set(map(tuple, eager.edges))


def test_lazy_validation_deletes_an_edge_through_the_obstacle():
    """A pending edge across the obstacle on the first shortest path is checked and deleted."""
    from dgmp.fast.mcrrm import BLOCKED, FREE, Roadmap
    p = planar_problem(obstacles=[np.array([[0.45, 0.3], [0.55, 0.3], [0.55, 0.7],
                                            [0.45, 0.7]])], T=20, height=0.0)
    rm = Roadmap(p, d_max=1.0, radius=1.0, k_factor=None, lazy=True)
    ids = rm.add_nodes(p.guide[[0, -1]], np.array([0, p.T - 1]), -1)
    detour = np.array([[0.5, 0.9]])
    rm.connect(ids)                                   # start -> goal straight, pending
    mid = rm.add_nodes(detour, [p.T // 2], -1)
    rm.connect(mid)                                   # start -> detour -> goal, pending
    cost, path = rm.shortest_path(int(ids[0]), int(ids[1]))
    assert list(path) == [0, 2, 1] and np.isfinite(cost)
    status = rm.status
    src, dst = rm._src.view(), rm._dst.view()
    straight = np.flatnonzero((src == 0) & (dst == 1))
    assert len(straight) == 1 and status[straight[0]] == BLOCKED
    assert rm.stats.dijkstra_runs == 2 and rm.stats.segments_checked == 3
    assert np.all(status[(src == 0) & (dst == 2)] == FREE)


def test_kept_shortest_paths_equal_dijkstra_as_edges_are_added_and_blocked():
    """dgmp.fast.path's repaired distances equal a fresh Dijkstra (scipy) over the usable edges
    after every batch of new edges and every batch of blocked ones (subtrees near the start
    included), and each node's tree edge is usable and gives its distance exactly."""
    from scipy.sparse.csgraph import dijkstra
    from dgmp.fast import path as fastpath
    rng = np.random.default_rng(8)
    n = 400
    src, dst = np.zeros(0, np.int32), np.zeros(0, np.int32)
    w, state = np.zeros(0), np.zeros(0, np.uint8)
    out, into = fastpath.Adjacency(), fastpath.Adjacency()
    dist, pred = np.full(n, np.inf), np.full(n, -1, np.int64)
    dist[0] = 0.0
    recomputed = []
    for step in range(30):
        m0 = len(w)
        k = int(rng.integers(50, 400))
        a, b = rng.integers(0, n, k).astype(np.int32), rng.integers(0, n, k).astype(np.int32)
        src, dst = np.concatenate([src, a]), np.concatenate([dst, b])
        w = np.concatenate([w, np.round(rng.uniform(0.1, 2.0, k), 1)])   # ties on purpose
        state = np.concatenate([state, np.zeros(k, np.uint8)])
        out.extend(src, dst, w, state, n)
        into.extend(dst, src, w, state, n)
        fastpath.insert(m0, len(w), src, dst, w, state, out, dist, pred)
        for batch in range(2):
            tree = pred[pred >= 0]
            pick = tree[rng.permutation(len(tree))[:int(rng.integers(1, 6))]]
            state[pick] = fastpath.BLOCKED
            recomputed.append(fastpath.block(pick, src, dst, out, into, dist, pred))
            use = state != fastpath.BLOCKED
            ref = dijkstra(_min_graph(src[use], dst[use], w[use], n), directed=True, indices=0)
            np.testing.assert_allclose(dist, ref, rtol=1e-12, atol=0)
            has = np.flatnonzero(pred >= 0)
            assert np.all(state[pred[has]] != fastpath.BLOCKED) and np.all(dst[pred[has]] == has)
            assert np.array_equal(dist[has], dist[src[pred[has]]] + w[pred[has]])
            reached = np.flatnonzero(np.isfinite(dist) & (np.arange(n) != 0))
            assert np.array_equal(reached, has)
            for goal in reached[-3:]:
                e = fastpath.tree_edges(pred, src, 0, int(goal))
                assert src[e[0]] == 0 and dst[e[-1]] == goal and np.all(dst[e[:-1]] == src[e[1:]])
                total = 0.0
                for c in w[e]:
                    total += c
                assert total == dist[goal]
    assert max(recomputed) > n // 4           # some blocked edge cut off a large subtree


def test_adjacency_rows_hold_each_nodes_edges_by_decreasing_id_as_edges_and_nodes_are_added():
    """fastpath.Adjacency after extensions in place and into grown arrays, with new nodes:
    row u lists exactly the edges keyed u, newest first, with their other end and cost (inf
    for the blocked ones, at extension or marked later)."""
    from dgmp.fast import path as fastpath
    rng = np.random.default_rng(3)
    adj = fastpath.Adjacency()
    key, other = np.zeros(0, np.int32), np.zeros(0, np.int32)
    w, state = np.zeros(0), np.zeros(0, np.uint8)
    n = 5
    grown = 0
    for step in range(25):
        n += int(rng.integers(0, 20))
        k = int(rng.integers(0, 300))
        key = np.concatenate([key, rng.integers(0, n, k).astype(np.int32)])
        other = np.concatenate([other, rng.integers(0, n, k).astype(np.int32)])
        w = np.concatenate([w, rng.uniform(0.1, 2.0, k)])
        state = np.concatenate([state, rng.choice(np.uint8([0, 1, 2]), k)])
        cap = len(adj.cost)
        adj.extend(key, other, w, state, n)
        grown += len(adj.cost) != cap
        late = rng.permutation(len(w))[:3]
        state[late] = fastpath.BLOCKED
        adj.mark_blocked(late, key)
        assert adj.n == n and adj.m == len(w) and adj.ptr[-1] == len(w)
        for u in range(n):
            row = slice(adj.ptr[u], adj.ptr[u + 1])
            ids = np.flatnonzero(key == u)[::-1]
            assert np.array_equal(adj.eid[row], ids)
            assert np.array_equal(adj.end[row], other[ids])
            blocked = (state[ids] & fastpath.STATUS_MASK) == fastpath.BLOCKED
            assert np.array_equal(adj.cost[row], np.where(blocked, np.inf, w[ids]))
    assert 1 < grown < 25                     # both kinds of merge ran
    with pytest.raises(ValueError, match="fewer than"):
        adj.extend(key, other, w, state, n - 1)


def _min_graph(src, dst, w, n):
    """CSR graph keeping the cheapest of parallel edges (csr_matrix would sum them)."""
    from scipy.sparse import csr_matrix
    order = np.lexsort((w, dst, src))
    src, dst, w = src[order], dst[order], w[order]
    first = np.ones(len(src), dtype=bool)
    first[1:] = (src[1:] != src[:-1]) | (dst[1:] != dst[:-1])
    return csr_matrix((w[first], (src[first], dst[first])), shape=(n, n))


@pytest.mark.parametrize("lazy", [True, False])
def test_kept_shortest_paths_give_the_dijkstra_history(problem, lazy, monkeypatch):
    """The planner's anytime history is the same with the repaired distances as with a
    Dijkstra over the whole roadmap at every search (lazy and eager validation)."""
    from dgmp.fast.mcrrm import Roadmap
    o = MCRRMOptions(max_samples=3000, lazy=lazy, converge_window=None)
    kept = plan_mcrrm(problem, o, rng=3)
    monkeypatch.setattr(Roadmap, "shortest_path", Roadmap.shortest_path_dijkstra)
    ref = plan_mcrrm(problem, o, rng=3)
    assert len(kept.history) == len(ref.history) > 3
    for (s1, c1, _), (s2, c2, _) in zip(kept.history, ref.history):
        assert s1 == s2 and c1 == pytest.approx(c2, rel=1e-12)
    assert kept.cost == pytest.approx(ref.cost, rel=1e-12)


def test_planar_problem_pickles(problem):
    """The planar problem pickles (no lambdas) and plans identically after a round trip."""
    import pickle
    again = pickle.loads(pickle.dumps(problem))
    a = plan_mcrrm(problem, MCRRMOptions(max_samples=300), rng=0)
    b = plan_mcrrm(again, MCRRMOptions(max_samples=300), rng=0)
    assert a.cost == b.cost and np.array_equal(a.q, b.q)


# --- pruning by a cost bound ---------------------------------------------------------------

class HalfCost:
    """A valid lower bound of a cost: half of it (picklable)."""

    def __init__(self, cost):
        self.cost = cost

    def __call__(self, Q, t):
        return 0.5 * self.cost(Q, t)


def loop_problem(T=120):
    """A guiding path that comes back near its start (most of a circle), a box on its way."""
    from dgmp.world.planar import MahalanobisCost, PolygonCollision, PolygonEdges, guide_covariances

    a = np.linspace(0.0, 1.95 * np.pi, T)
    guide = np.column_stack([0.5 + 0.3 * np.cos(a), 0.5 + 0.3 * np.sin(a)])
    cov = guide_covariances(guide)
    box = [np.array([[0.1, 0.42], [0.3, 0.42], [0.3, 0.58], [0.1, 0.58]])]
    return PlanningProblem(np.zeros(2), np.ones(2), guide, cov, MahalanobisCost(guide, cov, 0.01),
                           PolygonCollision(box), PolygonEdges(box))


@pytest.mark.parametrize("lazy", [True, False])
def test_pruning_by_a_cost_bound_keeps_every_anytime_cost(lazy):
    """With a lower bound of H, edges that cannot beat the best path are skipped: same history."""
    from dataclasses import replace

    p = loop_problem()
    bounded = replace(p, cost_bound=HalfCost(p.cost))
    o = MCRRMOptions(max_samples=1500, lazy=lazy)
    a, b = plan_mcrrm(p, o, rng=3), plan_mcrrm(bounded, o, rng=3)
    assert a.solved and [h[:2] for h in a.history] == [h[:2] for h in b.history]
    assert b.stats.edges_pruned > 0 and a.stats.edges_pruned == 0  # it did prune here
    assert b.stats.edges_added < a.stats.edges_added
    assert np.array_equal(a.q, b.q)


def test_partial_edge_terms_are_a_subset_ending_at_x2():
    """_edge_terms(max_terms=m) keeps m evenly spaced terms of each long edge, the last at x2."""
    from dgmp.problem import edge_terms as _edge_terms

    X1, X2 = np.zeros((2, 2)), np.ones((2, 2))
    t1, t2 = np.array([0, 5]), np.array([40, 8])
    P, tt, off = _edge_terms(X1, X2, t1, t2)
    Ps, tts, offs = _edge_terms(X1, X2, t1, t2, max_terms=16)
    assert list(offs) == [0, 16] and len(tts) == 16 + 3
    assert set(tts[:16]) <= set(tt[:40]) and tts[15] == 40 and list(tts[16:]) == [6, 7, 8]
    for k, slot in enumerate(tts):  # each kept term is the full set's term of that slot
        e = 0 if k < 16 else 1
        full = np.flatnonzero((tt == slot) & (np.arange(len(tt)) >= off[e]))[0]
        assert np.array_equal(Ps[k], P[full])


def test_lazy_validation_checks_the_other_pending_in_edges_of_a_node_cut_off_in_one_round():
    """When a blocked edge cuts a node off the shortest-path tree, the node's other pending
    in-edges are checked in the same round: the detours through the wall are deleted at once,
    in fewer searches than one blocked edge per round, with the reference's path and cost."""
    from dgmp.fast.mcrrm import BLOCKED, FREE, Roadmap
    wall = np.array([[0.45, 0.2], [0.55, 0.2], [0.55, 0.8], [0.45, 0.8]])
    p = planar_problem(obstacles=[wall], T=20, height=0.0)
    runs = {}
    for name in ("kept", "reference"):
        rm = Roadmap(p, d_max=1.0, radius=1.0, k_factor=None, lazy=True)
        ends = rm.add_nodes(p.guide[[0, -1]], np.array([0, p.T - 1]), -1)
        rm.connect(ends)                              # start -> goal straight, through the wall
        near = rm.add_nodes(np.array([[0.40, 0.5], [0.40, 0.45], [0.42, 0.55]]), [5, 6, 7], -1)
        rm.connect(near)                              # just before the wall: through it to the goal
        around = rm.add_nodes(np.array([[0.5, 0.95]]), [10], -1)
        rm.connect(around)                            # over the wall
        search = rm.shortest_path if name == "kept" else rm.shortest_path_dijkstra
        runs[name] = (*search(int(ends[0]), int(ends[1])), rm)
    (cost, path, rm), (ref_cost, ref_path, ref) = runs["kept"], runs["reference"]
    assert np.isfinite(cost) and cost == pytest.approx(ref_cost, rel=1e-12)
    assert np.array_equal(path, ref_path) and 5 in path
    src, dst, status = rm._src.view(), rm._dst.view(), rm.status
    assert np.all(status[np.isin(src, [0, 2, 3, 4]) & (dst == 1)] == BLOCKED)
    assert np.all(status[(src == 5) & (dst == 1)] == FREE)
    assert rm.stats.dijkstra_runs < ref.stats.dijkstra_runs


def test_lazy_validation_follows_blocked_tree_edges_across_duplicate_nodes_in_one_round():
    """Three copies of a node before a wall and three behind it (MC-RRM's components extend to
    the same sample): the nine edges between them cross the wall. The first search checks them
    all, following each newly blocked tree edge to its target's in-edges and its parent's
    out-edges, so the second search returns the free detour."""
    from dgmp.fast.mcrrm import BLOCKED, Roadmap
    wall = np.array([[0.45, 0.0], [0.55, 0.0], [0.55, 0.75], [0.45, 0.75]])
    p = planar_problem(obstacles=[wall], T=20, height=0.0)
    rm = Roadmap(p, d_max=1.0, radius=0.31, k_factor=None, lazy=True)
    ends = rm.add_nodes(p.guide[[0, -1]], np.array([0, p.T - 1]), -1)
    before = rm.add_nodes(np.tile([0.35, 0.5], (3, 1)), [6, 6, 6], -1)
    behind = rm.add_nodes(np.tile([0.65, 0.5], (3, 1)), [13, 13, 13], -1)
    over = rm.add_nodes(np.array([[0.5, 0.97]]), [10], -1)
    for ids in (ends, before, behind, over):
        rm.connect(ids)
    rm.add_pairs(ends[[0]].repeat(3), before)          # start -> copies, goal <- copies
    rm.add_pairs(behind, ends[[1]].repeat(3))
    rm.add_pairs(before[[0]], over, free=False)
    rm.add_pairs(over, behind[[0]], free=False)
    cost, path = rm.shortest_path(int(ends[0]), int(ends[1]))
    assert np.isfinite(cost) and int(over[0]) in path
    src, dst, status = rm._src.view(), rm._dst.view(), rm.status
    across = np.isin(src, before) & np.isin(dst, behind)
    assert across.sum() == 9 and np.all(status[across] == BLOCKED)
    assert rm.stats.dijkstra_runs == 2
