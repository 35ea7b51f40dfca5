"""Table cleaning with a novel obstacle (chapter 7): the towel-table rule, the test scene, the wipe's measures."""

from pathlib import Path

import numpy as np
import pytest

from dgmp import planning
from dgmp.judging import wiping
from dgmp.learning import demos, model
from dgmp.problem import guide_components
from dgmp.world import robot, sim, tasks
from dgmp.world.collision import Checker

DEMOS = Path(__file__).resolve().parents[1] / "data" / "demos" / "cleaning"


@pytest.fixture(scope="module")
def learned():
    """The cleaning model learned from the committed demonstrations, its wipe slots and guide."""
    ds = demos.load_demonstrations(DEMOS)
    m = model.learn(ds)
    wipe = model.phase_slots(m, ds, "wipe")
    scene = tasks.nominal_scene("cleaning")
    guide = planning.build_problem(m, scene, wiping.cleaning_checker(scene)).guide
    return m, wipe, guide


def _towel_at(height, q0):
    """A configuration with the towel point ``height`` above the middle of the wipe (IK)."""
    scene = tasks.nominal_scene("cleaning")
    target = tasks.wipe_curve(scene, 101)[50] + [0.0, 0.0, height]
    Q, err = robot.solve_ik(target[None, None], "towel", np.asarray(q0)[None])
    assert err[0] < 1e-4
    return Q[0]


def test_towel_pushed_below_surface_is_a_collision(learned):
    """Under the rule a towel pressed 8 mm into the table collides; resting on it or pressed 3 mm does not."""
    _, wipe, guide = learned
    scene = tasks.nominal_scene("cleaning")
    rule = wiping.cleaning_checker(scene)
    q0 = guide[(wipe.start + wipe.stop) // 2]
    Q = np.array([_towel_at(h, q0) for h in (0.0, -0.003, -0.008, -0.02)])
    assert rule.in_collision(Q).tolist() == [False, False, True, True]
    # Without the rule (the default, like PyBullet) the towel is never checked against the table.
    assert not Checker(scene, "towel").in_collision(Q).any()
    with sim.World(scene, "towel") as world:
        assert not world.in_collision(Q).any()


def test_rule_boundary_is_the_stated_depth(learned):
    """The rule's boundary is the towel sphere TOWEL_DEPTH below the top, and clearance matches the brute force."""
    _, wipe, guide = learned
    scene = tasks.nominal_scene("cleaning")
    rule = wiping.cleaning_checker(scene)
    q0 = guide[(wipe.start + wipe.stop) // 2]
    Q = np.array([_towel_at(h, q0) for h in np.linspace(-0.009, 0.0, 19)])
    depth = wiping.towel_depth_below(Q, scene)
    hit = rule.in_collision(Q)
    clear = depth < wiping.TOWEL_DEPTH - 2e-4
    deep = depth > wiping.TOWEL_DEPTH + 2e-4
    assert clear.any() and deep.any()
    assert not hit[clear].any() and hit[deep].all()
    np.testing.assert_allclose(rule.clearance(Q), np.minimum(rule.reference_clearance(Q), 0.05),
                               atol=1e-9)


def test_rule_needs_the_towel():
    """The towel-table rule is refused for the spoon and for a negative depth, naming the field."""
    with pytest.raises(ValueError, match="towel_depth"):
        Checker(tasks.nominal_scene("sugar"), "spoon", towel_depth=0.005)
    with pytest.raises(ValueError, match="towel_depth"):
        Checker(tasks.nominal_scene("cleaning"), "towel", towel_depth=-0.001)


def test_cleaning_case_puts_the_bowl_across_the_guide(learned):
    """The test scene's bowl stands on the middle of the S and cuts the guiding path in the wipe."""
    m, wipe, guide = learned
    scene = tasks.cleaning_case()
    ob = scene.obstacles[0]
    mid = tasks.wipe_curve(scene, 1001)[500]
    np.testing.assert_allclose(ob.pose.position[:2], mid[:2] + tasks.CLEANING_BOWL_OFFSET, atol=1e-4)
    assert ob.size == tasks.CLEANING_BOWL
    assert ob.pose.position[2] == pytest.approx(scene.table.height + ob.size["height"] / 2)
    problem = planning.build_problem(m, scene, wiping.cleaning_checker(scene), guide=guide)
    hit = np.flatnonzero(guide_components(problem) < 0)
    assert hit.size and wipe.start < hit[0] < wipe.stop
    a = tasks.cleaning_case(offset=(0, 0), jitter=0.02, seed=1).obstacles[0].pose.position
    b = tasks.cleaning_case(offset=(0, 0), jitter=0.02, seed=1).obstacles[0].pose.position
    np.testing.assert_array_equal(a, b)
    assert 0 < np.hypot(*(a[:2] - mid[:2])) <= 0.01 + 1e-4
    with pytest.raises(ValueError, match="radius"):
        tasks.cleaning_case(radius=0.0)


def test_wipe_report_known_answer(learned):
    """The guiding path wipes on the table all along; raising 20 slots of it marks exactly those as lifted."""
    _, wipe, guide = learned
    scene = tasks.nominal_scene("cleaning")
    t = np.arange(len(guide))
    full = wiping.wipe_report(guide, t, scene, wipe, guide)
    assert full.on_table_fraction == 1.0 and full.lifted_slots == [] and full.tracked_fraction == 1.0
    q = guide.copy()
    lifted = np.arange(wipe.start + 40, wipe.start + 60)
    q[lifted] = [_towel_at(0.02, guide[s]) for s in lifted]
    rep = wiping.wipe_report(q, t, scene, wipe, guide)
    assert rep.lifted_slots == lifted.tolist()
    assert rep.on_table_fraction == pytest.approx(1 - len(lifted) / (wipe.stop - wipe.start))
    assert rep.slot_height[40:60] == pytest.approx(0.02, abs=1e-4)
    assert wiping.slot_runs(rep.lifted_slots) == [[int(lifted[0]), int(lifted[-1])]]


def test_plan_avoids_the_bowl_where_the_guide_hits_it(learned):
    """A small-budget MC-RRM plan never touches the bowl the guide runs into and never pushes the
    towel into the table. How much of the wipe it keeps on the table is a result (chapter 7):
    the first plans of seeds 0-2 keep 37-56% of the wipe slots."""
    m, wipe, guide = learned
    scene = tasks.cleaning_case()
    checker = wiping.cleaning_checker(scene)
    problem = planning.build_problem(m, scene, checker, guide=guide)
    plan = planning.plan_problem(problem, "mcrrm", samples=3000, seed=0, converge_window=None)
    assert plan.solved
    t, q = planning.timed_trajectory(plan, m.dt)
    with sim.World(scene, "towel") as world:
        guide_bowl = wiping.obstacle_clearance(world, guide[wipe], cap=0.05)
        plan_bowl = wiping.obstacle_clearance(world, q, cap=0.05)
    assert guide_bowl.min() < 0 < plan_bowl.min()
    rep = wiping.wipe_report(plan.q, plan.t, scene, wipe, guide)
    assert 0 < rep.on_table_fraction <= 1
    assert rep.max_depth <= wiping.TOWEL_DEPTH


def test_outcome_sentence_says_what_the_plan_did():
    """wiping.outcome reads the summary: fractions, lifted runs, a lift to the wipe's end, contact."""
    s = {"towel_on_table_fraction": 0.46, "on_table_free_fraction": 0.72, "wipe_slots": [265, 588],
         "lifted_runs": [[300, 310], [414, 588]]}
    text = wiping.outcome(s, collided=False, max_depth=0.0005)
    assert "72% of the wiping slots where the guiding path is free (46% of all)" in text
    assert "2 runs (slots 300-310, 414-588)" in text and "until the end of the wipe" in text
    assert "no contact" in text and "0.5 mm (allowed 5 mm)" in text
    s.update(lifted_runs=[[438, 518]], on_table_free_fraction=1.0)
    text = wiping.outcome(s, collided=True, max_depth=0.001)
    assert "1 run (slots 438-518)" in text and "end of the wipe" not in text
    assert "finds a contact" in text
    assert "never lifted" in wiping.outcome({**s, "lifted_runs": []}, False, 0.0)
