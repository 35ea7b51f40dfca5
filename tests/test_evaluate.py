"""Tests of dgmp.judging.evaluate: contacts and clearance in PyBullet, when the scoop ends, the grain
simulation's verdict (injected spill), and the planner-independent feasibility criterion."""

from pathlib import Path

import numpy as np
import pytest

import planning_fixtures as pf
from dgmp import planning
from dgmp.judging import evaluate as ev
from dgmp.problem import Plan
from dgmp.world import robot, sim, tasks
from dgmp.world.collision import Checker
from dgmp.world.scene import BOWL, Obstacle, Pose

T = 200
DT = 0.05
DEMOS = Path(__file__).resolve().parents[1] / "data" / "demos" / "sugar"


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
    res = ev.evaluate(scene, t, path, judge="contact")
    assert res["collided"] and res["contacts"] == ["ball"] and not res["success"]
    assert res["status"] == "collision: ball" and res["min_clearance_m"] < 0
    assert Checker(scene).in_collision(path[28:33]).any()      # the fast checker agrees
    raised = Obstacle("sphere", Pose(tip + [0, 0, 0.2]), {"radius": 0.02}, "ball")
    res = ev.evaluate(tasks.nominal_scene("sugar").with_obstacles(raised), t, path,
                      judge="contact")
    assert not res["collided"] and res["status"] == "no_scoop"     # it never dipped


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


# --- the scoop ---------------------------------------------------------------------------------

def test_scoop_fills_the_spoon_when_it_leaves_the_sugar_opening_upward(scoop_poses):
    """Rest -> dip -> lift: the spoon enters the sugar and is filled when its whole bowl is out."""
    scene = tasks.nominal_scene("sugar")
    q = interpolate(robot.REST_Q, scoop_poses["dip"], scoop_poses["lift"], pf.carry_path(T)[0])
    k = ev.scoop_exit_index(scene, q)
    assert k is not None and 40 < k <= 120                      # on the way up
    w = ev.spoon_in_bowl_frame(scene, q)
    bottom, rim, up = w["bottom"][:, 2], w["rim"][:, :, 2], w["up"]
    in_sugar = np.flatnonzero(bottom < ev.SUGAR_BED_HEIGHT)
    assert in_sugar.size and in_sugar[0] < k                    # it was in the sugar before
    assert bottom[k] > ev.SUGAR_BED_HEIGHT and np.all(rim[k] > ev.SUGAR_BED_HEIGHT)
    assert np.any(bottom[in_sugar[0]:k] < ev.SUGAR_BED_HEIGHT) and up[k] > 0
    assert np.all(np.any(rim[in_sugar[0]:k] <= ev.SUGAR_BED_HEIGHT, axis=1)
                  | (bottom[in_sugar[0]:k] <= ev.SUGAR_BED_HEIGHT))  # k is the first time out


def test_a_plan_that_skips_the_dip_has_not_scooped(scoop_poses, carry):
    """Above the bowl without dipping, a carry alone, or a trajectory cut before it leaves: None."""
    scene = tasks.nominal_scene("sugar")
    assert ev.scoop_exit_index(scene, interpolate(scoop_poses["lift"], pf.carry_path(T)[0])) is None
    assert ev.scoop_exit_index(scene, pf.carry_path(T)) is None
    q = interpolate(robot.REST_Q, scoop_poses["dip"], scoop_poses["lift"])
    k = ev.scoop_exit_index(scene, q)
    assert k is not None and ev.scoop_exit_index(scene, q[:k]) is None
    t, path = carry
    res = ev.evaluate(scene, t, path, judge="contact")
    assert res["status"] == "no_scoop" and not res["scooped"] and not res["success"]


def test_scoop_rule_on_hand_made_spoon_heights(monkeypatch):
    """In, out facing down (nothing), in again, out facing up (filled there); never in: None."""
    h = ev.SUGAR_BED_HEIGHT
    z = h + np.array([0.02, -0.004, -0.004, 0.003, 0.02, -0.002, 0.001, 0.004, 0.02])
    up = np.array([1.0, 0.9, 0.5, -0.3, -0.2, 0.8, 0.9, 0.95, 1.0])
    rim_low = np.array([0, 1, 1, 0, 0, 1, 1, 0, 0], bool)        # the rim still in the sugar
    fake = lambda scene, q, tool="spoon": {
        "bottom": np.column_stack([np.zeros((len(z), 2)), z]),
        "rim": np.stack([np.column_stack([np.zeros((len(z), 2)), z + 0.008 - 0.012 * rim_low])] * 4, 1),
        "up": up}
    monkeypatch.setattr(ev, "spoon_in_bowl_frame", fake)
    scene = tasks.nominal_scene("sugar")
    assert ev.scoop_exit_index(scene, np.zeros((len(z), 6))) == 7   # index 3 leaves facing down
    up[7] = -0.1                                                     # the second exit facing down too
    assert ev.scoop_exit_index(scene, np.zeros((len(z), 6))) is None
    z[:] = h + 0.01                                                  # never in the sugar
    assert ev.scoop_exit_index(scene, np.zeros((len(z), 6))) is None


def test_the_demonstrations_scoop():
    """Every committed demonstration (the task done right) fills its spoon during its scoop phase."""
    from dgmp.learning import demos
    from dgmp.world.scene import Scene

    table = tasks.nominal_scene("sugar").table
    for d in demos.load_demonstrations(DEMOS):
        scene = Scene("sugar", dict(d.landmarks), (), table)
        T_, Q = ev.densified(d.t, d.q)
        k = ev.scoop_exit_index(scene, Q)
        assert k is not None, d.name
        start, end = d.phases["scoop"]
        assert start < T_[k] < end, d.name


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


# --- the grain simulation's verdict ----------------------------------------------------------

@pytest.fixture(scope="module")
def guide_run():
    """The learned model's guiding path in the nominal scene, timed as every plan is, and the
    moment of its carry at which the spoon tip is farthest from both the bowl and the cup."""
    from dgmp.learning import demos, model

    ds = demos.load_demonstrations(DEMOS)
    m = model.learn(ds)
    scene = tasks.nominal_scene("sugar")
    plan = planning.plan_problem(planning.build_problem(m, scene), "mean")
    t, q = planning.timed_trajectory(plan, m.dt, tool=m.tool)
    slots = ev.plan_slots(plan, m.dt)
    a, b = model.phase_spans(m, ds)["carry"]
    tip = robot.tool_points(q, "spoon")[:, 1, :2]
    far = np.min([np.linalg.norm(tip - scene.landmarks[v].position[:2], axis=1)
                  for v in ("bowl", "cup")], axis=0)
    far[(slots < a) | (slots > b)] = -1.0
    return scene, t, q, float(t[np.argmax(far)])


def test_the_guiding_path_in_the_empty_scene_succeeds_without_a_spilled_grain(guide_run):
    """The model's own motion scoops, carries and pours: success, no grain spilled, the same twice."""
    scene, t, q, _ = guide_run
    first = ev.evaluate(scene, t, q)
    assert first["status"] == "success", first
    assert first["scooped"] and first["spilled_grains"] == 0
    assert first["delivered_fraction"] >= ev.DELIVERED_MIN
    again = ev.evaluate(scene, t, q)
    assert {k: again[k] for k in first if k != "seconds"} == {
        k: first[k] for k in first if k != "seconds"}


@pytest.mark.parametrize("judge", ["fast", "reference"])
def test_an_injected_60_degree_tilt_mid_carry_spills(guide_run, judge):
    """The same path with the spoon rolled 60 degrees (past the level spoonful's measured
    spilling tilt, chapter 2) for half a second between the bowl and the cup spills, under both
    judges, grains counted where they land (the table or the bowl's outside, 8-10 cm away, or
    "other" while still falling); the run is cut a second after the tilt, so the reference judge
    simulates only the carry."""
    from dgmp.judging import sugar

    scene, t, q, middle = guide_run
    tilted = sugar.tilted_carry(t, q, 60.0, middle - 0.3, middle + 0.3, ramp=0.1)
    keep = t <= middle + 1.3
    res = ev.evaluate(scene, t[keep], tilted[keep], judge=judge)
    assert res["scooped"] and not res["collided"], res
    assert res["status"] == "spilled" and res["spilled_grains"] > ev.SPILLED_MAX_GRAINS
    assert sum(res["spilled_on"].values()) == res["spilled_grains"]
    assert res["spilled_on"].get("table", 0) + res["spilled_on"].get("bowl", 0) > 0, res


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
    """Mismatched or non-increasing times, bad shapes and an unknown judge raise ValueError."""
    t, q = carry
    scene = tasks.nominal_scene("sugar")
    with pytest.raises(ValueError, match="t: expected"):
        ev.evaluate(scene, t[:-1], q, judge="contact")
    with pytest.raises(ValueError, match="t: expected"):
        ev.evaluate(scene, t[::-1], q, judge="contact")
    with pytest.raises(ValueError, match="q: expected shape"):
        ev.evaluate(scene, t, q[:, :5], judge="contact")
    with pytest.raises(ValueError, match="judge"):
        ev.evaluate(scene, t, q, judge="grains")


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
