"""Tests of dgmp.evaluate: contacts and clearance in PyBullet, when the scoop ends, the grain
simulation's verdict (injected spill), and the planner-independent feasibility criterion."""

import numpy as np
import pytest

import planning_fixtures as pf
from dgmp import evaluate as ev
from dgmp import planning, robot, sim, tasks
from dgmp.collision import Checker
from dgmp.mcrrm import Plan
from dgmp.scene import BOWL, Obstacle, Pose

T = 200
DT = 0.05


@pytest.fixture(scope="module")
def carry():
    """The fixtures' level carry from above the bowl to above the cup, timed at DT."""
    return DT * np.arange(T), pf.carry_path(T)


@pytest.fixture(scope="module")
def scoop_poses():
    """Collision-free dip and lift configurations in the nominal scene."""
    scene = tasks.nominal_scene("sugar")
    checker = Checker(scene)
    out = {}
    for name in ("dip", "lift"):
        targets, ups = zip(*(tasks.spoon_targets(*p) for p in ev.task_poses(scene)[name][0]))
        Q, ok, c = tasks.solve_free_ik(checker, np.array(targets), np.array(ups),
                                       rng=np.random.default_rng(0), starts=4, iters=150)
        assert ok.any()
        out[name] = Q[int(np.nanargmax(np.where(ok, c, np.nan)))]
    return out


def interpolate(*keys, n=40):
    """Joint-space straight segments through keyframes, n configurations per segment."""
    parts = [a + np.linspace(0, 1, n, endpoint=False)[:, None] * (b - a)
             for a, b in zip(keys[:-1], keys[1:])]
    return np.vstack(parts + [keys[-1][None]])


def slot_plan(q, t):
    q = np.asarray(q, float)
    return Plan(q=q, t=np.asarray(t), cost=1.0, status="solved", history=[], samples=0,
                seconds=0.0, method="test", nodes=q, edges=np.zeros((0, 2), int),
                component=np.full(len(q), -1), sample_points=np.zeros((0, q.shape[1])))


# --- contacts and clearance ------------------------------------------------------------------

def test_carry_hits_the_jar_and_clears_the_nominal_scene(carry):
    """The carry collides with the jar (first contact mid-carry) and is free without it."""
    t, q = carry
    with sim.World(pf.jar_scene()) as w:
        hit = ev.contact_report(w, t, q)
    assert hit.collided and set(hit.contacts) == {"jar"} and hit.nearest == "jar"
    assert hit.min_clearance < 0
    assert 0.2 * t[-1] < hit.contacts["jar"] < 0.8 * t[-1]
    with sim.World(tasks.nominal_scene("sugar")) as w:
        free = ev.contact_report(w, t, q)
    assert not free.collided and free.contacts == {} and 0 < free.min_clearance <= ev.CLEARANCE_CAP


def test_clearance_equals_pybullet_reference_at_the_checked_configurations(carry):
    """min_clearance is the minimum of World.clearance over the densified configurations."""
    t, q = carry[0][::10], carry[1][::10]                     # coarse: densified to 0.05 rad
    scene = tasks.nominal_scene("sugar").with_obstacles(tasks.obstacle("canister", (0.36, 0.0)))
    with sim.World(scene) as w:
        rep = ev.contact_report(w, t, q, step=0.05)
        _, Q = ev._densify(t, q, 0.05)
        ref = w.clearance(Q, max_distance=ev.CLEARANCE_CAP)
    assert rep.checked == len(Q) > len(q)
    assert np.abs(np.diff(Q, axis=0)).max() <= 0.05 + 1e-12
    assert rep.min_clearance == pytest.approx(min(ref.min(), ev.CLEARANCE_CAP), abs=1e-9)


def test_injected_collision_straight_through_an_obstacle_is_detected(carry):
    """A straight joint-space move through a ball is a collision; with the ball raised it is not."""
    _, q = carry
    a, b = q[0], q[-1]
    path = a + np.linspace(0, 1, 60)[:, None] * (b - a)
    tip = robot.tool_points(path[30], "spoon")[0, 1]
    t = DT * np.arange(len(path))
    ball = Obstacle("sphere", Pose(tip), {"radius": 0.02}, "ball")
    scene = tasks.nominal_scene("sugar").with_obstacles(ball)
    res = ev.evaluate(scene, t, path, load_time=0.0, grains=0)
    assert res["collided"] and res["contacts"] == ["ball"] and not res["success"]
    assert res["failure"] == "collision: ball" and res["min_clearance_m"] < 0
    assert Checker(scene).in_collision(path[28:33]).any()      # the fast checker agrees
    raised = Obstacle("sphere", Pose(tip + [0, 0, 0.2]), {"radius": 0.02}, "ball")
    res = ev.evaluate(tasks.nominal_scene("sugar").with_obstacles(raised), t, path,
                      load_time=0.0, grains=0)
    assert not res["collided"] and res["success"] and res["failure"] == ""


def test_only_a_shallow_touch_of_the_bowls_inside_is_allowed():
    """Spoon contacts on the bowl's floor or inner wall are allowed; rim, outside, deep ones not."""
    scene = tasks.nominal_scene("sugar")
    o = scene.landmarks["bowl"].position
    with sim.World(scene) as w:
        qs = ev._Queries(w)
        tool = qs.tool_link
        arm = w.link_index["RForeArm"]
        allowed = lambda p, d=-0.001, link=tool, label="bowl": qs.allowed(label, link, o + p, d)
        assert allowed([0.0, 0.0, 0.005])                       # inner floor
        assert allowed([0.0, 0.047, 0.025])                     # inner wall (r 4.7 cm at z 2.5)
        assert not allowed([0.0, 0.052, 0.025])                 # outer wall at that height
        assert not allowed([0.06, 0.0, BOWL.height])            # rim top
        assert not allowed([0.0, 0.0, 0.0])                     # base underneath
        assert not allowed([0.0, 0.0, 0.005], d=-0.004)         # deeper than SCRAPE_DEPTH
        assert not allowed([0.0, 0.0, 0.005], link=arm)         # not the spoon
        assert not allowed([0.0, 0.0, 0.005], label="cup")


# --- when the scoop ends ---------------------------------------------------------------------

def test_scoop_end_is_the_first_level_pose_above_the_rim_after_the_dip(scoop_poses):
    """Rest -> dip -> lift: the scoop ends on the way up, at the first level pose 1 cm over the rim."""
    scene = tasks.nominal_scene("sugar")
    q = interpolate(robot.REST_Q, scoop_poses["dip"], scoop_poses["lift"], pf.carry_path(T)[0])
    k = ev.scoop_end_index(scene, q)
    assert k is not None and 40 < k <= 120                      # during the lift
    bowl = scene.landmarks["bowl"].position
    tip = robot.tool_points(q, "spoon")[:, 1] - bowl
    up = robot.fk(q, "spoon").frames[:, -1, :3, 2]
    assert tip[k, 2] > BOWL.height + ev.LIFT_MARGIN and up[k, 2] > np.cos(ev.LEVEL_TOL)
    inside = (np.hypot(tip[:, 0], tip[:, 1]) < 0.058) & (0 < tip[:, 2]) & (tip[:, 2] < BOWL.height)
    dip = int(np.flatnonzero(inside)[0])
    between = np.arange(dip + 1, k)
    assert not np.any((tip[between, 2] > BOWL.height + ev.LIFT_MARGIN)
                      & (up[between, 2] > np.cos(ev.LEVEL_TOL)))
    # Moving above the bowl without dipping never scoops; before the dip is not a scoop end.
    assert ev.scoop_end_index(scene, interpolate(scoop_poses["lift"], pf.carry_path(T)[0])) is None
    assert ev.scoop_end_index(scene, pf.carry_path(T)) is None
    assert ev.scoop_end_index(scene, q[:dip]) is None


def test_plan_slots_ride_along_the_timed_trajectory():
    """plan_slots has one slot per timed sample, equals plan.t at the plan's points, never decreases."""
    rng = np.random.default_rng(3)
    q = np.cumsum(rng.normal(0, 0.05, (12, 6)), axis=0)
    q[5] = q[4] + 0.5                                            # a fast step: stretched in time
    t = np.array([0, 2, 3, 3, 5, 6, 9, 10, 10, 12, 15, 16])
    plan = slot_plan(q, t)
    times, Q = planning.timed_trajectory(plan, DT)
    slots = ev.plan_slots(plan, DT)
    assert slots.shape == times.shape
    assert np.all(np.diff(slots) >= -1e-6)
    for k in range(len(q)):
        i = np.flatnonzero(np.all(np.isclose(Q, q[k], atol=1e-12), axis=1))
        assert np.isclose(slots[i], t[k], atol=1e-5).any()


def test_plan_load_time_is_when_the_plan_reaches_the_scoop_slot(scoop_poses):
    """A plan is loaded when its slot reaches the scoop's end slot; no slot loads at 0."""
    scene = tasks.nominal_scene("sugar")
    guide = interpolate(robot.REST_Q, scoop_poses["dip"], scoop_poses["lift"], n=30)
    k = ev.scoop_end_index(scene, guide)
    plan = slot_plan(guide, np.arange(len(guide)))
    assert ev.plan_load_time(plan, DT, k) == pytest.approx(DT * k)
    sparse = slot_plan(guide[::2], np.arange(0, len(guide), 2))  # half the points, same slots
    assert ev.plan_load_time(sparse, DT, k) == pytest.approx(DT * k)
    assert ev.plan_load_time(plan, DT, None) == 0.0
    assert ev.scoop_end_index(scene, pf.carry_path(T)) is None  # a carry-only guide: slot None


def test_scoop_end_slot_reads_the_recorded_phases_through_the_alignment():
    """The scoop-end slot is the median over demonstrations of where the alignment reaches it."""
    from types import SimpleNamespace as NS

    T_ = 101
    rates = (1.0, 1.5, 2.0)                                    # samples per slot of each demo
    taus = np.array([r * np.arange(T_) for r in rates])
    demos = [NS(name=f"d{i}", t=0.02 * np.arange(int(r * (T_ - 1)) + 1),
                phases={"scoop": (0.0, 0.02 * r * s)})          # scoop ends at slot s
             for i, (r, s) in enumerate(zip(rates, (30, 40, 44)))]
    model = NS(taus=taus, demo_names=("d0", "d1", "d2"), T=T_)
    assert ev.scoop_end_slot(model, demos) == 40
    assert ev.scoop_end_slot(model, demos[:1]) == 30
    no_phase = [NS(name=d.name, t=d.t, phases={}) for d in demos]
    assert ev.scoop_end_slot(model, no_phase) is None
    assert ev.scoop_end_slot(NS(taus=None, demo_names=(), T=T_), demos) is None


# --- the grain simulation's verdict ----------------------------------------------------------

def test_injected_spill_tilting_the_spoon_60_degrees_mid_carry(carry):
    """Rolling the tray to 60 degrees mid-carry spills more than allowed; held level it spills none."""
    t, q = carry
    scene = tasks.nominal_scene("sugar")
    tilted_q = q.copy()
    ramp = np.clip((np.arange(T) - 70) / 20.0, 0, 1) * np.clip((150 - np.arange(T)) / 20.0, 0, 1)
    tilted_q[:, 5] = np.clip(q[:, 5] + np.radians(68) * ramp, robot.LOWER[5], robot.UPPER[5])
    up = robot.fk(tilted_q, "spoon").frames[:, -1, :3, 2]
    assert np.degrees(np.arccos(up[:, 2])).max() == pytest.approx(60, abs=1.0)
    with sim.World(scene) as world:
        level = ev.evaluate(scene, t, q, load_time=0.0, seed=1, world=world)
        tilted = ev.evaluate(scene, t, tilted_q, load_time=0.0, seed=1, world=world)
    assert level["grains"] == tilted["grains"] == ev.GRAINS
    assert level["spilled_fraction"] == 0.0 and level["in_spoon_fraction"] == 1.0
    assert level["failure"] == "not delivered"          # this carry never pours
    assert tilted["spilled_fraction"] > ev.SPILLED_MAX and not tilted["success"]
    assert tilted["failure"] == "spilled" and not tilted["collided"]


# --- feasibility -----------------------------------------------------------------------------

def test_nominal_and_jar_scenes_are_feasible():
    """The nominal scene and the jar case are feasible (poses reachable, level carry found)."""
    ok, reason = ev.feasibility(pf.jar_scene())
    assert ok, reason
    assert "connected" in reason


def test_obstacle_on_the_cup_or_at_the_rest_pose_is_infeasible():
    """A lid over the cup or a ball where the spoon rests makes the task infeasible, with a reason."""
    nominal = tasks.nominal_scene("sugar")
    cup = nominal.landmarks["cup"].position
    lid = Obstacle("box", Pose(cup + [0, 0, 0.09]), {"extents": [0.1, 0.1, 0.06]}, "lid")
    ok, reason = ev.feasibility(nominal.with_obstacles(lid))
    assert not ok and ("approach" in reason or "pour" in reason)
    tip = robot.tool_points(robot.REST_Q, "spoon")[0, 1]
    ball = Obstacle("sphere", Pose(tip), {"radius": 0.02}, "ball")
    ok, reason = ev.feasibility(nominal.with_obstacles(ball))
    assert not ok and reason == "the rest pose is in collision"


def test_evaluate_rejects_malformed_trajectories(carry):
    """Mismatched or non-increasing times, bad shapes and negative grain counts raise ValueError."""
    t, q = carry
    scene = tasks.nominal_scene("sugar")
    with pytest.raises(ValueError, match="t: expected"):
        ev.evaluate(scene, t[:-1], q, grains=0)
    with pytest.raises(ValueError, match="t: expected"):
        ev.evaluate(scene, t[::-1], q, grains=0)
    with pytest.raises(ValueError, match="q: expected shape"):
        ev.evaluate(scene, t, q[:, :5], grains=0)
    with pytest.raises(ValueError, match="grains"):
        ev.evaluate(scene, t, q, grains=-1)


# --- how a plan passes the obstacle (Figure 8) -----------------------------------------------

def test_obstacle_passage_tells_over_from_beside(carry):
    """A low box under the carry is passed over (tip above its top); a jar moved aside, beside."""
    _, q = carry
    tip = robot.tool_points(q, "spoon")[:, -1]
    mid = tip[len(tip) // 2]
    table = tasks.nominal_scene("sugar").table.height
    low = Obstacle("box", Pose([mid[0], mid[1], table + 0.01]), {"extents": [0.04, 0.04, 0.02]},
                   "low box")
    over = ev.obstacle_passage(tasks.nominal_scene("sugar").with_obstacles(low), q)[0]
    assert over["kind"] == "above" and over["over"][len(q) // 2]
    assert 0 < over["height_above_m"] < mid[2] - table
    aside = pf.jar_scene((mid[0] + 0.12, mid[1]))
    side = ev.obstacle_passage(aside, q)[0]
    assert side["kind"] == "side" and not side["over"].any() and side["distance_m"] > 0.05
    assert np.isnan(side["height_above_m"])


def test_obstacle_footprint_and_top_of_a_cylinder():
    """An upright cylinder's footprint is its circle and its top is centre + height/2."""
    jar = tasks.obstacle("jar", (0.3, 0.0))
    fp = ev.obstacle_footprint(jar)
    r = np.linalg.norm(fp - jar.pose.position[:2], axis=1)
    assert np.allclose(r, jar.size["radius"])
    assert ev.obstacle_top(jar) == pytest.approx(jar.pose.position[2] + jar.size["height"] / 2)
