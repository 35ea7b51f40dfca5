"""Tests of the reference MC-RRM (dgmp.planning.mcrrm): a well-formed plan on the 2-D problem of
Figure 4, and equivalence with the fast planner (dgmp.fast.mcrrm) there and on the robot."""

import numba
import numpy as np
import pytest

import planning_fixtures as pf
from dgmp import planning
from dgmp.fast import mcrrm
from dgmp.fast.mcrrm import plan_mcrrm
from dgmp.planning.mcrrm import connection_rule, edge_costs, plan_mcrrm as plan_mcrrm_reference
from dgmp.problem import convergence_stop, default_d_max, edge_cost, guide_components
from dgmp.problem import MCRRMOptions, trajectory_cost
from dgmp.world import tasks
from dgmp.world.planar import WALL, planar_problem

SAMPLES = 2000
PLANAR_SEEDS = range(5)
ROBOT_SEEDS = range(3)
RTOL = 0.25
"""Tolerance on the ratio of median costs, reference over fast (see the equivalence tests)."""
ROBOT_CASES = {"jar": ("jar", pf.JAR_XY), "canister": ("canister", (0.27, 0.0))}
"""Robot problems: the hand-built sugar model with an obstacle across the carry."""


@pytest.fixture(scope="module", autouse=True)
def one_numba_thread():
    """The robot's collision checks run on numba's threads; the reference checks one node at a
    time, where waking the threads costs more than the check (on a busy machine far more)."""
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)


@pytest.fixture(scope="module")
def problem():
    return planar_problem()


@pytest.fixture(scope="module")
def planar_plans(problem):
    """(reference, fast) plans on the planar problem for seeds 0-4, 2000 samples each."""
    o = MCRRMOptions(max_samples=SAMPLES)
    return ([plan_mcrrm_reference(problem, o, rng=s) for s in PLANAR_SEEDS],
            [plan_mcrrm(problem, o, rng=s) for s in PLANAR_SEEDS])


@pytest.fixture(scope="module", params=sorted(ROBOT_CASES))
def robot(request):
    """(problem, reference plans, fast plans) for a robot case, seeds 0-2, 2000 samples each."""
    obstacle, xy = ROBOT_CASES[request.param]
    scene = tasks.nominal_scene("sugar").with_obstacles(tasks.obstacle(obstacle, xy))
    p = planning.build_problem(pf.hand_model(pf.carry_path(200)), scene)
    o = MCRRMOptions(max_samples=SAMPLES)
    return (p, [plan_mcrrm_reference(p, o, rng=s) for s in ROBOT_SEEDS],
            [plan_mcrrm(p, o, rng=s) for s in ROBOT_SEEDS])


def median_ratio(ref, fast):
    """Median cost of the reference plans over the median cost of the fast ones."""
    return float(np.median([p.cost for p in ref]) / np.median([p.cost for p in fast]))


# --- the plan ------------------------------------------------------------------------------

def test_planar_plan_is_solved_and_costs_its_trajectory_cost(problem, planar_plans):
    """Around the obstacle the plan runs from start to goal and costs Σ_{k>=1} H(q_k, t_k)."""
    plan = planar_plans[0][0]
    assert plan.status == "solved" and plan.method == "mcrrm" and plan.samples == SAMPLES
    assert np.array_equal(plan.q[0], problem.guide[0])
    assert np.array_equal(plan.q[-1], problem.guide[-1])
    assert plan.t[0] == 0 and plan.t[-1] == problem.T - 1
    assert plan.cost == pytest.approx(trajectory_cost(problem, plan.q, plan.t), rel=1e-9)
    assert plan.cost > (problem.T - 1) * 0.01  # the detour costs more than the guide's floor
    s, c, sec = map(np.array, zip(*plan.history))
    assert np.all(np.diff(s) > 0) and np.all(np.diff(c) <= 0) and np.all(np.diff(sec) >= 0)
    assert c[-1] == plan.cost and s[-1] == plan.samples
    assert plan.stats.edges_added == len(plan.edges) and not plan.pending.any()


def test_every_edge_is_free_and_slots_never_decrease(problem, planar_plans):
    """Every roadmap edge is free (edge_free) and runs forward in time, level ones both ways;
    the plan's executed moves are free and its slots never decrease."""
    plan = planar_plans[0][0]
    src, dst = plan.edges.T
    assert problem.edge_free(plan.nodes[src], plan.nodes[dst]).all()
    assert np.all(plan.node_times[src] <= plan.node_times[dst])
    level = {(a, b) for a, b in plan.edges[plan.node_times[src] == plan.node_times[dst]].tolist()}
    assert level and all((b, a) in level for a, b in level)
    assert len(set(map(tuple, plan.edges.tolist()))) == len(plan.edges)  # no edge twice
    assert problem.edge_free(plan.q[:-1], plan.q[1:]).all()
    assert np.all(np.diff(plan.t) >= 0)
    assert np.array_equal(plan.nodes[plan.path_nodes[[0, -1]]], problem.guide[[0, -1]])
    assert set(plan.component.tolist()) == set(guide_components(problem).tolist()) - {-1}


def test_same_seed_same_plan_different_seed_different_samples(problem, planar_plans):
    """The reference is deterministic given the seed, the seed matters, and a seed gives the
    reference the samples it gives the fast planner."""
    o = MCRRMOptions(max_samples=300)
    a = plan_mcrrm_reference(problem, o, rng=7)
    b = plan_mcrrm_reference(problem, o, rng=np.random.default_rng(7))
    c = plan_mcrrm_reference(problem, o, rng=8)
    assert np.array_equal(a.q, b.q) and a.cost == b.cost and np.array_equal(a.nodes, b.nodes)
    assert np.array_equal(a.sample_points, b.sample_points) and len(a.sample_points) == 300
    assert not np.array_equal(a.sample_points, c.sample_points)
    ref, fast = planar_plans
    assert np.array_equal(ref[0].sample_points, fast[0].sample_points)


def test_free_guide_is_returned_at_once():
    """Without an obstacle the first Dijkstra (0 samples) returns the guiding path itself."""
    p = planar_problem(obstacles=())
    plan = plan_mcrrm_reference(p, rng=0)
    assert plan.status == "solved" and plan.samples == 0 and len(plan.sample_points) == 0
    assert np.array_equal(plan.q, p.guide) and np.array_equal(plan.t, np.arange(p.T))
    assert plan.cost == pytest.approx((p.T - 1) * 0.01)  # the floor: H = 0 on the guide


def test_wall_gives_no_solution():
    """A wall between start and goal gives status no_solution and an empty trajectory."""
    plan = plan_mcrrm_reference(planar_problem(obstacles=(WALL,)),
                                MCRRMOptions(max_samples=200), rng=0)
    assert plan.status == "no_solution" and plan.cost == np.inf and len(plan.q) == 0
    assert plan.history == [] and plan.samples == 200


def test_convergence_window_stops_where_the_full_run_says(problem, planar_plans):
    """converge_window stops the reference where convergence_stop reads it off the full run."""
    full = planar_plans[0][0]
    stop = convergence_stop(full.history, 200, 0.05)
    assert stop is not None and stop[0] < SAMPLES
    stopped = plan_mcrrm_reference(problem, MCRRMOptions(max_samples=SAMPLES, converge_window=200,
                                                         converge_rtol=0.05), rng=0)
    assert stopped.samples == stop[0] and stopped.cost == stop[1]


# --- the steps against dgmp.fast.mcrrm -------------------------------------------------------------

def test_edge_costs_equal_the_fast_planners(problem):
    """H_e summed here equals dgmp.problem.edge_cost on random edges, forward and level."""
    rng = np.random.default_rng(4)
    X1, X2 = rng.uniform(0, 1, (300, 2)), rng.uniform(0, 1, (300, 2))
    t1 = rng.integers(0, problem.T, 300)
    t2 = np.minimum(t1 + rng.integers(0, 30, 300), problem.T - 1)
    assert np.any(t1 == t2) and np.any(t2 - t1 > 10)
    np.testing.assert_allclose(edge_costs(problem, X1, X2, t1, t2),
                               edge_cost(problem, X1, X2, t1, t2), rtol=1e-12)


def test_connection_rule_equals_the_fast_planners(problem):
    """r_n and k_n equal those of dgmp.fast.mcrrm.Roadmap, with and without the cap and radius."""
    d_max = default_d_max(problem)
    for kw in ({}, {"k_factor": None}, {"radius": 0.05}, {"gamma_factor": 0.5, "k_factor": 2.0}):
        o = MCRRMOptions(**kw)
        rm = mcrrm.Roadmap(problem, d_max, o.radius, o.gamma_factor, o.k_factor)
        for n in (1, 2, 10, 1000, 100_000):
            r, k = rm.connection_rule(n)
            assert connection_rule(problem, n, d_max, o) == (pytest.approx(float(r)), int(k))


def test_sequential_unshared_fast_planner_grows_the_reference_nodes(problem, planar_plans):
    """The fast planner with batch_max=1 and share_nodes=False grows the reference's very nodes
    and anytime costs (same seed, same samples).

    Its edges hold the reference's, but for a pair at distance r_n that rounding puts either
    side, and about 1.5% more: a node of a later component, when an earlier component's node of
    the same sample is near, gets one more RRG edge (its parent no longer counts toward k_n).
    """
    for seed in (0, 1):
        ref = planar_plans[0][seed]
        fast = plan_mcrrm(problem, MCRRMOptions(max_samples=SAMPLES, batch_max=1,
                                                share_nodes=False), rng=seed)
        assert np.array_equal(fast.nodes, ref.nodes)
        assert np.array_equal(fast.node_times, ref.node_times)
        assert np.array_equal(fast.component, ref.component)
        assert [h[0] for h in fast.history] == [h[0] for h in ref.history]
        np.testing.assert_allclose([h[1] for h in fast.history], [h[1] for h in ref.history],
                                   rtol=1e-9)
        ref_edges = set(map(tuple, ref.edges.tolist()))
        edges = set(map(tuple, fast.edges.tolist()))
        assert len(ref_edges - edges) <= 2  # seed 1: one level pair at distance r_n = d_max
        assert len(ref_edges) < len(edges) < 1.05 * len(ref_edges)


# --- statistical equivalence with dgmp.fast.mcrrm ------------------------------------------------

def test_reference_and_fast_planner_agree_on_the_planar_problem(planar_plans):
    """Both planners solve the planar problem for seeds 0-4 at 2000 samples and their median
    costs agree within 25%.

    Measured: median reference / median fast 1.008 (seeds 0-4), 1.004 (seeds 0-9). Negative
    control: the reference's cost at 200 samples (its history) is 3.1 times the fast planner's
    median at 2000.
    """
    ref, fast = planar_plans
    assert all(p.solved for p in ref) and all(p.solved for p in fast)
    assert abs(median_ratio(ref, fast) - 1) <= RTOL, median_ratio(ref, fast)
    early = [min([c for s, c, _ in p.history if s <= 200], default=np.inf) for p in ref]
    assert np.median(early) / np.median([p.cost for p in fast]) > 1 + RTOL


def test_reference_and_fast_planner_agree_on_the_robot(robot):
    """Around a jar or a canister across the carry both planners solve the robot problem for
    seeds 0-2 at 2000 samples, the reference's costs are their trajectory costs, and the median
    costs agree within 25%.

    Measured (median reference / median fast): jar 1.153 (seeds 0-2), 1.088 (seeds 0-9);
    canister 1.030 (seeds 0-2), 1.103 (seeds 0-9). The reference is dearer on the robot because
    it keeps one node per component: the fast planner with ``share_nodes=False`` gives ratios
    1.017 and 1.016 (seeds 0-9). Negative control: the reference at 200 samples is 2.2 (jar)
    and 2.5 (canister) times the fast planner's median at 2000.
    """
    p, ref, fast = robot
    assert guide_components(p).max() == 1  # two components: the obstacle cuts the guide
    assert all(r.solved for r in ref) and all(f.solved for f in fast)
    for r in ref:
        assert r.cost == pytest.approx(trajectory_cost(p, r.q, r.t), rel=1e-9)
        assert np.all(np.diff(r.t) >= 0) and p.edge_free(r.q[:-1], r.q[1:]).all()
    assert abs(median_ratio(ref, fast) - 1) <= RTOL, median_ratio(ref, fast)
    early = [min([c for s, c, _ in r.history if s <= 200], default=np.inf) for r in ref]
    assert np.median(early) / np.median([f.cost for f in fast]) > 1 + RTOL


# --- options -------------------------------------------------------------------------------

@pytest.mark.parametrize("field, value", [("batch_max", 8), ("time_rule", "parent"),
                                          ("time_window", 0.2), ("snapshots", (0, 100))])
def test_options_the_reference_lacks_are_refused(problem, field, value):
    """Options the reference does not implement raise ValueError naming the option."""
    with pytest.raises(ValueError, match=field):
        plan_mcrrm_reference(problem, MCRRMOptions(**{field: value}), rng=0)


def test_options_without_effect_are_accepted(problem):
    """batch_max=1, lazy=False and share_nodes=False give the plan of the defaults."""
    base = plan_mcrrm_reference(problem, MCRRMOptions(max_samples=200), rng=3)
    other = plan_mcrrm_reference(problem, MCRRMOptions(max_samples=200, batch_max=1, lazy=False,
                                                       share_nodes=False), rng=3)
    assert other.cost == base.cost and np.array_equal(other.nodes, base.nodes)
