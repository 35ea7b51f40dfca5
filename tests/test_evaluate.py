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


# --- the contact check's skipped queries -------------------------------------------------------

def assert_same_report(fast, ref):
    """Field for field, min_clearance bit for bit, the contacts in the same order."""
    assert fast == ref
    assert np.float64(fast.min_clearance).tobytes() == np.float64(ref.min_clearance).tobytes()
    assert list(fast.contacts.items()) == list(ref.contacts.items())


def counted_calls(monkeypatch):
    """A list whose length counts pybullet.getClosestPoints calls from now on."""
    import pybullet

    calls, query = [], pybullet.getClosestPoints
    monkeypatch.setattr(pybullet, "getClosestPoints",
                        lambda *a, **k: calls.append(None) or query(*a, **k))
    return calls


def random_trajectory(rng, keys=6):
    """Keyframes uniform within the joint limits, half a second apart (radians, seconds)."""
    q = rng.uniform(robot.LOWER, robot.UPPER, size=(keys, 6))
    return 0.5 * np.arange(keys), q


@pytest.fixture(scope="module")
def scrape_paths():
    """From a dip pitched 45 degrees straight down and back up (the tip moved in joint space by
    the pseudo-inverse): the first such path whose spoon scrapes the bowl's floor (allowed:
    min_clearance 0) and the first pushed in deeper (a bowl contact), with their reports."""
    scene = tasks.nominal_scene("sugar")
    bowl = scene.landmarks["bowl"].position
    poses = [(bowl + [0.012 * np.cos(h), 0.012 * np.sin(h), 0.022], h, np.radians(45), 0.0)
             for h in np.radians(np.arange(-40, 50, 10))]
    targets, ups = zip(*(tasks.spoon_targets(*p) for p in poses))
    Q, ok, c = tasks.solve_free_ik(Checker(scene), np.array(targets), np.array(ups),
                                   rng=np.random.default_rng(0), starts=4, iters=150)
    dip = Q[int(np.nanargmax(np.where(ok, c, np.nan)))]
    down = np.linalg.pinv(robot.tool_points_jacobian(dip, "spoon")[0, 3:6]) @ [0.0, 0.0, -1.0]
    found = {}
    with sim.World(scene) as w:
        for depth in np.arange(0.020, 0.030, 0.0005):
            q = interpolate(dip, dip + depth * down, dip, n=20)
            t = DT * np.arange(len(q))
            ref = ev._contact_report_exhaustive(w, t, q)
            kind = ("scrape" if ref.min_clearance == 0.0 and not ref.collided
                    else "deep" if "bowl" in ref.contacts else None)
            if kind is not None and kind not in found:
                found[kind] = (t, q, ref)
            if len(found) == 2:
                break
    assert set(found) == {"scrape", "deep"}
    return scene, found


def test_bounded_contact_check_equals_the_exhaustive_one_on_the_validation_plans(monkeypatch):
    """On every committed validation plan contact_report is _contact_report_exhaustive's report,
    from under a twentieth of its PyBullet queries."""
    from dgmp.judging import sugar

    runs = sugar.validation_plans()
    assert len(runs) >= 10
    calls = counted_calls(monkeypatch)
    made = {"bounded": 0, "exhaustive": 0}
    for run in runs:
        with sim.World(run["scene"], "spoon") as w:
            start = len(calls)
            ref = ev._contact_report_exhaustive(w, run["t"], run["q"])
            made["exhaustive"] += len(calls) - start
            start = len(calls)
            fast = ev.contact_report(w, run["t"], run["q"])
            made["bounded"] += len(calls) - start
        assert_same_report(fast, ref)
    assert made["bounded"] < made["exhaustive"] / 20, made


def test_bounded_contact_check_equals_the_exhaustive_one_through_contacts(carry, scrape_paths,
                                                                         monkeypatch):
    """Through the jar, through a ball, scraping the bowl's floor (an allowed contact, clearance
    0) and pushing into it, with the default and a coarser step and cap: the same reports; with
    bounds raised by 1 cm (unsound) the jar carry's report differs."""
    t, q = carry
    scene, found = scrape_paths
    cases = [(pf.jar_scene(), t, q), (tasks.nominal_scene("sugar"), t, q)]
    path = q[0] + np.linspace(0, 1, 60)[:, None] * (q[-1] - q[0])
    ball = Obstacle("sphere", Pose(robot.tool_points(path[30], "spoon")[0, 1]), {"radius": 0.02},
                    "ball")
    cases.append((tasks.nominal_scene("sugar").with_obstacles(ball), DT * np.arange(60), path))
    cases += [(scene, ft, fq) for ft, fq, _ in found.values()]
    kinds = set()
    for sc, ti, qi in cases:
        with sim.World(sc) as w:
            for step, cap in ((ev.CHECK_STEP, ev.CLEARANCE_CAP), (0.05, 0.05)):
                ref = ev._contact_report_exhaustive(w, ti, qi, step=step, cap=cap)
                fast = ev.contact_report(w, ti, qi, step=step, cap=cap)
                assert_same_report(fast, ref)
                kinds.add(ref.collided)
    assert kinds == {True, False}
    monkeypatch.setattr(ev, "_BOUND_TOL", -0.01)
    with sim.World(pf.jar_scene()) as w:
        assert ev.contact_report(w, t, q) != ev._contact_report_exhaustive(w, t, q)


def test_bounded_contact_check_equals_the_exhaustive_one_for_the_towel():
    """The wiping task (towel, allowed on the table): the cleaning demonstrations with and
    without a bowl across the wipe give the same reports."""
    from dgmp.learning import demos
    from dgmp.world.scene import Scene

    table = tasks.nominal_scene("cleaning").table
    collided = []
    for d in demos.load_demonstrations(DEMOS.parent / "cleaning")[:2]:
        bowl = tasks.obstacle("bowl", d.landmarks["table"].position[:2] + [0.0, 0.03])
        for obstacles in ((), (bowl,)):
            with sim.World(Scene("cleaning", dict(d.landmarks), obstacles, table), "towel") as w:
                ref = ev._contact_report_exhaustive(w, d.t, d.q)
                assert_same_report(ev.contact_report(w, d.t, d.q), ref)
                collided.append(ref.collided)
    assert any(collided) and not all(collided)


def test_bounded_contact_check_equals_the_exhaustive_one_on_random_trajectories(tmp_path):
    """Seeded random trajectories through scenes with cylinder, box, sphere and mesh obstacles,
    two of one name and one named like the cup (one object queried twice): the same reports."""
    import trimesh

    path = tmp_path / "wedge.obj"
    trimesh.creation.cylinder(radius=0.05, height=0.12, sections=7).export(path)
    tilt = np.array([0.3, 0.0, 0.0, np.sqrt(1 - 0.09)])
    sugar = tasks.nominal_scene("sugar")
    scenes = [
        (sugar.with_obstacles(tasks.obstacle("jar", (0.30, -0.05)),
                              tasks.obstacle("canister", (0.22, 0.02))), "spoon"),
        (sugar.with_obstacles(
            Obstacle("box", Pose([0.26, -0.05, 0.30], tilt), {"extents": [0.06, 0.04, 0.1]}, "cup"),
            Obstacle("sphere", Pose([0.22, 0.05, 0.35]), {"radius": 0.03}, "ball"),
            Obstacle("sphere", Pose([0.15, -0.15, 0.40]), {"radius": 0.04}, "ball"),
            Obstacle("mesh", Pose([0.30, 0.0, 0.28], tilt), {"file": str(path), "scale": 1.0},
                     "wedge")), "spoon"),
        (tasks.nominal_scene("cleaning").with_obstacles(tasks.obstacle("bowl", (0.22, -0.05))),
         "towel")]
    rng = np.random.default_rng(7)
    contacted = set()
    for sc, tool in scenes:
        with sim.World(sc, tool) as w:
            for _ in range(3):
                t, q = random_trajectory(rng)
                ref = ev._contact_report_exhaustive(w, t, q)
                assert_same_report(ev.contact_report(w, t, q), ref)
                contacted |= set(ref.contacts)
    assert {"table", "self"} <= contacted and len(contacted) >= 4, contacted


def test_axis_reach_bounds_how_far_robot_points_move():
    """Between random configuration pairs no point of a link's shapes moves farther than
    axis_reach @ |dq| (in the world), nor, for a self pair, relative to the other link; half
    that bound is exceeded (the bound is not loose by a factor of two everywhere)."""
    rng = np.random.default_rng(3)
    tool = robot.get_tool("spoon")
    shapes = robot.link_shapes(tool)
    frame_of = {"head": "torso", "LArm": "torso"}

    def surface(shape):
        """Points on a shape's surface, its link frame (S, 3)."""
        u = rng.normal(size=(64, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        if isinstance(shape, robot.Sphere):
            return shape.center + shape.radius * u
        if isinstance(shape, robot.Capsule):
            s = rng.uniform(0, 1, (64, 1))
            return shape.a + s * (shape.b - shape.a) + shape.radius * u
        if isinstance(shape, robot.Box):
            signs = rng.choice([-1.0, 1.0], size=(64, 3))
            return (signs * shape.half_extents) @ shape.rotation.T + shape.center
        return shape.vertices

    points = {link: np.vstack([surface(s) for s in shapes[link]]) for link in robot.MOVING_LINKS}
    reach = robot.axis_reach(tool)
    qa = rng.uniform(robot.LOWER, robot.UPPER, size=(300, 6))
    qb = np.clip(qa + rng.normal(0, 0.3, size=qa.shape), robot.LOWER, robot.UPPER)
    Fa, Fb = robot.fk(qa, tool).frames, robot.fk(qb, tool).frames
    index = robot.LINK_NAMES.index

    def placed(F, link, frame=None):
        """Link points (N, S, 3) in the world or in ``frame``'s link frame."""
        T = F[:, index(frame_of.get(link, link))]
        P = np.einsum("nij,sj->nsi", T[:, :3, :3], points[link]) + T[:, None, :3, 3]
        if frame is None:
            return P
        G = F[:, index(frame)]
        return np.einsum("nji,nsj->nsi", G[:, :3, :3], P - G[:, None, :3, 3])

    dq = np.abs(qb - qa)
    tight = 0.0
    for link in robot.MOVING_LINKS:
        moved = np.linalg.norm(placed(Fb, link) - placed(Fa, link), axis=2).max(axis=1)
        bound = dq @ reach[link]
        assert np.all(moved <= bound + 1e-12), link
        tight = max(tight, float(np.max(moved / bound)))
    assert tight > 0.5
    with sim.World(tasks.nominal_scene("sugar")) as w:
        for qk in ev._Queries(w).queries[-len(robot.SELF_PAIRS):]:
            if qk.frame == "world":
                continue
            moved = np.linalg.norm(placed(Fb, qk.names[0], qk.frame)
                                   - placed(Fa, qk.names[0], qk.frame), axis=2).max(axis=1)
            assert np.all(moved <= dq @ qk.reach + 1e-12), (qk.names, qk.frame)


def test_cover_bounds_never_exceed_pybullet_distances(tmp_path):
    """Where a cover bound is non-negative it is below the raw distance PyBullet reports (random
    configurations near the table, the vessels and obstacles), and the tool's tight cover holds
    every point of the spoon's shapes."""
    import trimesh

    path = tmp_path / "wedge.obj"
    trimesh.creation.cylinder(radius=0.05, height=0.12, sections=7).export(path)
    scene = tasks.nominal_scene("sugar").with_obstacles(
        tasks.obstacle("jar", (0.30, -0.05)),
        Obstacle("mesh", Pose([0.22, 0.05, 0.30]), {"file": str(path), "scale": 1.0}, "wedge"))
    rng = np.random.default_rng(11)
    Q = np.clip(robot.REST_Q + rng.normal(0, 0.8, size=(400, 6)), robot.LOWER, robot.UPPER)
    checked = 0
    with sim.World(scene) as w:
        queries = ev._Queries(w)
        bound = ev._cover_bounds(queries, Q, 0.05)
        for i, q in enumerate(Q):
            w.set_q(q)
            for k in np.flatnonzero((bound[:, i] >= 0) & (bound[:, i] < 0.05)):
                raw = queries.query(k, 0.1)[1]
                assert bound[k, i] <= raw, (queries.queries[k].label, bound[k, i], raw)
                checked += 1
    assert checked > 500
    centres, radii = ev._tool_cover(robot.TOOLS["spoon"])
    for shape in robot.TOOLS["spoon"].shapes:
        if isinstance(shape, robot.Hull):
            v = shape.vertices
            w_ = rng.dirichlet(np.ones(len(v)) * 0.05, size=2000)
            pts = np.vstack([v, w_ @ v])
        else:
            u = rng.uniform(-1, 1, size=(2000, 3))
            pts = (u * shape.half_extents) @ shape.rotation.T + shape.center
        gap = np.linalg.norm(pts[:, None] - centres[None], axis=2) - radii
        assert np.all(gap.min(axis=1) <= 1e-12), shape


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
