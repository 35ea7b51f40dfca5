"""Tests of the guide repair (dgmp.planning.repair) on the hand-built carry model with the jar across it."""

import numpy as np
import pytest

import planning_fixtures as pf
from dgmp import planning
from dgmp.planning import repair
from dgmp.problem import guide_arclength, trajectory_cost
from dgmp.world import tasks
from dgmp.world.collision import Checker
from dgmp.world.sim import World

T = 200


@pytest.fixture(scope="module")
def model():
    return pf.hand_model(pf.carry_path(T))


@pytest.fixture(scope="module")
def jar():
    scene = pf.jar_scene()
    return scene, Checker(scene, "spoon")


@pytest.fixture(scope="module")
def jar_problem(model, jar):
    return planning.build_problem(model, jar[0], jar[1])


@pytest.fixture(scope="module")
def repaired(model, jar, jar_problem):
    H = model.cost(jar[0])
    return repair.repair_guide(H, jar[1], jar_problem.guide, jar_problem.cov_sqrt, rng=0)


def test_free_guide_is_returned_unchanged(model):
    scene = tasks.nominal_scene("sugar")
    p = planning.build_problem(model, scene)
    out, info = repair.repair_guide(model.cost(scene), Checker(scene, "spoon"), p.guide,
                                    p.cov_sqrt, rng=0)
    assert np.array_equal(out, p.guide) and info["colliding"].size == 0


def test_repaired_guide_is_free_and_keeps_the_free_points(jar, jar_problem, repaired):
    out, info = repaired
    hit = jar[1].in_collision(jar_problem.guide)
    assert hit.sum() > 20 and np.array_equal(info["colliding"], np.flatnonzero(hit))
    assert info["still_colliding"].size == 0
    assert not jar[1].in_collision(out).any()
    assert np.array_equal(out[~hit], jar_problem.guide[~hit])


def test_repaired_points_cost_no_less_than_the_unconstrained_minimum(model, jar, jar_problem,
                                                                      repaired):
    """The guide is argmin H per slot ignoring obstacles, so a free point can only cost more."""
    out, info = repaired
    H = model.cost(jar[0])
    t = np.arange(T)
    assert np.all(H(out, t) >= H(jar_problem.guide, t) - 1e-9)
    assert info["cost"] == pytest.approx(float(H(out[1:], t[1:]).sum()))


def test_feasible_descent_lowers_cost_and_never_enters_collision(model, jar, jar_problem):
    H = model.cost(jar[0])
    rng = np.random.default_rng(1)
    t = np.full(64, T // 2)
    X = jar_problem.guide[t] + 0.15 * rng.standard_normal((64, 6))
    X = X[~jar[1].in_collision(X)]
    t = t[:len(X)]
    Y, h = repair.feasible_descent(H, jar[1], X, t, iters=20)
    assert len(X) > 10
    assert np.all(h <= H(X, t) + 1e-12) and np.mean(h < 0.5 * H(X, t)) > 0.5
    assert not jar[1].in_collision(Y).any()
    assert np.allclose(h, H(Y, t))


def test_same_seed_gives_the_same_repair(model, jar, jar_problem, repaired):
    again, _ = repair.repair_guide(model.cost(jar[0]), jar[1], jar_problem.guide,
                                   jar_problem.cov_sqrt, rng=0)
    assert np.array_equal(again, repaired[0])


def test_bad_options_and_shapes_are_refused(model, jar, jar_problem):
    with pytest.raises(ValueError, match="every"):
        repair.RepairOptions(every=0)
    with pytest.raises(ValueError, match="scales"):
        repair.RepairOptions(scales=(1.0, -2.0))
    with pytest.raises(ValueError, match="clearance"):
        repair.RepairOptions(clearance=-0.01)
    with pytest.raises(ValueError, match="cov_sqrt"):
        repair.repair_guide(model.cost(jar[0]), jar[1], jar_problem.guide,
                            jar_problem.cov_sqrt[:-1])


def test_mcrrm_repair_plans_a_free_path(jar_problem):
    plan = planning.plan_problem(jar_problem, "mcrrm-repair", samples=2000, seed=0)
    assert plan.solved and plan.method == "mcrrm-repair"
    with World(pf.jar_scene(), "spoon") as world:
        assert not world.in_collision(plan.q).any()
    assert plan.cost >= trajectory_cost(jar_problem, jar_problem.guide, np.arange(T))


def test_mcrrm_repair_with_a_budget_the_repair_uses_up_returns_a_plan(jar_problem):
    """A wall-clock budget shorter than the repair ends the planner at once instead of raising."""
    plan = planning.plan_problem(jar_problem, "mcrrm-repair", samples=2000, seed=0, seconds=1e-6)
    assert plan.method == "mcrrm-repair" and plan.samples == 0


def test_no_repaired_point_costs_more_than_the_plausibility_bound(model, jar, jar_problem):
    """With a tight max_excess every moved point stays within it of the guide's H, and the
    slots left without a plausible candidate keep their colliding guide point."""
    H = model.cost(jar[0])
    t = np.arange(T)
    excess = 0.05
    out, info = repair.repair_guide(H, jar[1], jar_problem.guide, jar_problem.cov_sqrt, rng=0,
                                    options=repair.RepairOptions(max_excess=excess))
    moved = np.any(out != jar_problem.guide, axis=1)
    assert moved.any() and info["still_colliding"].size > 0
    assert np.all(H(out[moved], t[moved]) <= H(jar_problem.guide[moved], t[moved]) + excess + 1e-9)
    still = info["still_colliding"]
    assert np.array_equal(out[still], jar_problem.guide[still]) and not moved[still].any()


def test_repaired_problem_measures_progress_on_the_unrepaired_guide(jar_problem):
    """The parent rule's window is arc length along the task: a repaired guide keeps the
    guiding path's, so a detour's jump is not progress; a bad arclength is refused."""
    import dataclasses

    rep = planning.repaired_problem(jar_problem, 0)
    assert not np.array_equal(rep.guide, jar_problem.guide)
    s = guide_arclength(jar_problem)
    np.testing.assert_array_equal(guide_arclength(rep), s)
    own = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(rep.guide, axis=0), axis=1))]
    assert own[-1] > s[-1]
    for bad in (s[::-1], s[:-1]):
        with pytest.raises(ValueError, match="arclength"):
            dataclasses.replace(jar_problem, arclength=bad)
