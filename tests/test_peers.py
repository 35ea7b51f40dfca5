"""Tests of dgmp.planning.peers: OMPL's planners on the same PlanningProblem and learned cost."""

import numpy as np
import pytest

from dgmp import planning
from dgmp.planning import peers
from dgmp.problem import edge_cost, expand_path, time_index, trajectory_cost
from dgmp.world import planar

ompl = pytest.importorskip("ompl")

BUDGET = peers.OMPLOptions(seconds=60.0, iterations=250)  # iterations bind: load-independent
PRM_BUDGET = peers.OMPLOptions(seconds=2.0)  # PRM* runs in time slices (no iteration cap)


@pytest.fixture(scope="module")
def problem():
    return planar.planar_problem()


@pytest.fixture(scope="module")
def plans(problem):
    return {name: peers.plan_ompl(problem, name, PRM_BUDGET if name == "prmstar" else BUDGET,
                                  seed=1) for name in peers.PLANNERS}


@pytest.mark.parametrize("name", list(peers.PLANNERS))
def test_plan_is_free_path_from_start_to_goal(problem, plans, name):
    """Every OMPL wrapper returns a collision-free path from guide[0] to guide[-1]."""
    plan = plans[name]
    assert plan.solved, (name, plan.status)
    assert plan.method == f"ompl-{name}"
    X = plan.nodes
    np.testing.assert_array_equal(X[0], problem.guide[0])
    np.testing.assert_array_equal(X[-1], problem.guide[-1])
    assert np.all(problem.edge_free(X[:-1], X[1:]))
    assert not np.any(problem.in_collision(plan.q))
    assert np.all((X >= problem.lower) & (X <= problem.upper))


@pytest.mark.parametrize("name", list(peers.PLANNERS))
def test_cost_is_trajectory_cost_on_aligned_axis(problem, plans, name):
    """The plan's cost is trajectory_cost of its executed trajectory, and equals OMPL's
    cost of the returned path under the wrapper's objective; the history ends at it."""
    plan = plans[name]
    tn = plan.node_times
    assert tn[0] == 0 and tn[-1] == problem.T - 1 and np.all(np.diff(tn) >= 0)
    q, t = expand_path(plan.nodes, tn)
    np.testing.assert_array_equal(plan.q, q)
    np.testing.assert_array_equal(plan.t, t)
    assert plan.cost == pytest.approx(trajectory_cost(problem, q, t), rel=1e-12)
    # the OMPL objective is MC-RRM's edge cost: its path cost is the same number
    from ompl import base as ob, util as ou

    space, si, keep = peers._space(ob, ou, problem)
    obj = peers.AlignedCost(si, problem)
    states = [peers._state(space, x) for x in plan.nodes]
    ompl_cost = sum(obj.motionCost(a, b).value() for a, b in zip(states[:-1], states[1:]))
    k = peers._slots(problem, plan.nodes)          # k(x), start 0, goal T - 1
    if np.isfinite(ompl_cost):  # a path forward in time: stamps are k(x), costs agree
        assert ompl_cost == pytest.approx(plan.cost, rel=1e-9)
        np.testing.assert_array_equal(tn, k)
    else:  # a tree branch attached backward in time (RRT*): held slots, reported as executed
        assert np.any(np.diff(k) < 0)
        np.testing.assert_array_equal(tn, np.maximum.accumulate(k))
    costs = [c for _, c, _ in plan.history]
    assert costs[-1] == plan.cost and np.all(np.diff(costs[:-1]) < 0)
    assert all(c >= plan.cost * (1 - 1e-9) for c in costs)


def test_objective_is_directed_edge_cost(problem):
    """motionCost is edge_cost forward in time and infinite backward."""
    from ompl import base as ob, util as ou

    space, si, keep = peers._space(ob, ou, problem)
    obj = peers.AlignedCost(si, problem)
    a, b = problem.guide[20] + [0.0, 0.03], problem.guide[35] - [0.01, 0.02]
    ta, tb = time_index(problem, np.array([a, b]))
    assert ta < tb
    want = edge_cost(problem, a[None], b[None], ta[None], tb[None])[0]
    sa, sb = peers._state(space, a), peers._state(space, b)
    assert obj.motionCost(sa, sb).value() == pytest.approx(want, rel=1e-12)
    assert not np.isfinite(obj.motionCost(sb, sa).value())
    assert obj.isSymmetric() is False
    # the heuristic is a lower bound of the edge cost (the guide minimises H per slot)
    assert obj.motionCostHeuristic(sa, sb).value() <= want


def test_same_seed_same_path(problem):
    """With an iteration budget, the same seed gives the same path and another seed another."""
    opts = peers.OMPLOptions(seconds=60.0, iterations=100)
    a = peers.plan_ompl(problem, "rrtstar", opts, seed=7)
    b = peers.plan_ompl(problem, "rrtstar", opts, seed=7)
    c = peers.plan_ompl(problem, "rrtstar", opts, seed=8)
    assert a.samples == b.samples == 100
    np.testing.assert_array_equal(a.nodes, b.nodes)
    assert a.cost == b.cost
    assert not (a.nodes.shape == c.nodes.shape and np.array_equal(a.nodes, c.nodes))


def test_plan_problem_dispatches_ompl_methods(problem):
    """planning.plan_problem runs every peers method, with a wall-clock budget."""
    assert set(peers.METHODS) <= set(planning.METHODS)
    plan = planning.plan_problem(problem, "ompl-bitstar", samples=100_000, seed=0, seconds=0.5)
    assert plan.method == "ompl-bitstar" and plan.solved
    assert plan.seconds < 0.5 + 0.5


def test_unknown_names_raise(problem):
    """An unknown planner, method or option is a ValueError naming it."""
    with pytest.raises(ValueError, match="planner: expected one of"):
        peers.plan_ompl(problem, "rrtconnect")
    with pytest.raises(ValueError, match="method: expected one of"):
        planning.plan_problem(problem, "ompl-nosuch")
    with pytest.raises(ValueError, match=r"options: \['k_factor'\]"):
        planning.plan_problem(problem, "ompl-rrtstar", k_factor=1.0)
    with pytest.raises(ValueError, match="seconds: must be > 0"):
        peers.OMPLOptions(seconds=0)


def test_start_in_collision_raises():
    """A start in collision is a ValueError, as for MC-RRM."""
    box = np.array([[0.0, 0.4], [0.2, 0.4], [0.2, 0.6], [0.0, 0.6]])
    bad = planar.planar_problem(obstacles=[box])
    with pytest.raises(ValueError, match="start"):
        peers.plan_ompl(bad, "rrtstar", BUDGET)


def test_results_table_counts_and_paired_ratio():
    """results_table counts successes over feasible cases and takes the cost ratio pairwise."""
    import pandas as pd

    rows = []
    for c in range(4):
        rows += [{"case": f"c{c}", "method": "mcrrm", "feasible": c < 3, "success": c < 2,
                  "cost": 100.0 * (c + 1), "plan_seconds": 3.0, "samples": 10,
                  "status": "success" if c < 2 else "spilled"},
                 {"case": f"c{c}", "method": "mean", "feasible": c < 3, "success": False,
                  "cost": 50.0 * (c + 1), "plan_seconds": 0.0, "samples": 0,
                  "status": "collision: jar"},
                 {"case": f"c{c}", "method": "rrt", "feasible": c < 3, "success": False,
                  "cost": np.nan, "plan_seconds": 3.0, "samples": 5, "status": "no_solution"}]
    df = pd.DataFrame(rows)
    table = peers.results_table(df)
    assert table.loc["mcrrm", "feasible"] == 3 and table.loc["mcrrm", "successes"] == 2
    assert table.loc["mcrrm", "rate"] == pytest.approx(2 / 3)
    assert table.loc["mean", "cost_ratio"] == pytest.approx(0.5)
    assert table.loc["mean", "collided"] == 4 and table.loc["rrt", "planned"] == 0
    assert np.isnan(table.loc["rrt", "median_cost"])
    text = peers.describe_table(table)
    assert "in success rate: none" in text
    assert "below 1): mean (4 of its plans collided)" in text
    df["feasible"] = pd.NA  # feasibility not searched: rates over all cases
    assert peers.results_table(df).loc["mcrrm", "rate"] == pytest.approx(0.5)
