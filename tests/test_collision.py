"""Tests of dgmp.world.collision: conservative agreement with PyBullet, exact distances, edges."""

import dataclasses

import numpy as np
import pytest
import trimesh

from dgmp.fast import collide as fastcollide
from dgmp.world import collision, robot, tasks
from dgmp.world.collision import Checker, DistanceGrid, Primitive, _sd_polygon, _sd_polygon_numpy
from dgmp.world.scene import BOWL, Obstacle, Pose
from dgmp.world.sim import World

N_RANDOM = 20_000


def _scenes():
    sugar = tasks.nominal_scene("sugar")
    cleaning = tasks.nominal_scene("cleaning")
    return {
        "sugar": (sugar, "spoon"),
        "sugar+jar": (sugar.with_obstacles(tasks.obstacle("jar", (0.25, -0.02))), "spoon"),
        "sugar+canister": (sugar.with_obstacles(tasks.obstacle("canister", (0.25, -0.03))), "spoon"),
        "cleaning+bowl": (cleaning.with_obstacles(tasks.obstacle("bowl", (0.24, -0.06))), "towel"),
    }


SCENES = _scenes()


@pytest.mark.parametrize("name", list(SCENES))
def test_never_free_when_pybullet_in_contact(name):
    """On 20,000 random configurations the checker never calls free what PyBullet calls in contact, and
    calls at most 5% of PyBullet-free configurations in collision."""
    sc, tool = SCENES[name]
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    Q = rng.uniform(robot.LOWER, robot.UPPER, size=(N_RANDOM, 6))
    fast = Checker(sc, tool).in_collision(Q)
    with World(sc, tool) as world:
        ref = world.in_collision(Q)
    missed = int(np.sum(ref & ~fast))
    false_alarm = np.sum(fast & ~ref) / np.sum(~ref)
    print(f"{name}: PyBullet contact {ref.mean():.3f}, missed {missed}, false alarms {false_alarm:.4f}")
    assert missed == 0
    assert false_alarm <= 0.05
    assert 0.05 < ref.mean() < 0.95          # the sample exercises both answers


def test_negative_control_without_margin_misses_contacts():
    """With the spheres shrunk by 5 mm (a negative margin) the same comparison does miss contacts."""
    sc, tool = SCENES["sugar+jar"]
    rng = np.random.default_rng(7)
    Q = rng.uniform(robot.LOWER, robot.UPPER, size=(3000, 6))
    loose = Checker(sc, tool, margin=-0.005).in_collision(Q)
    with World(sc, tool) as world:
        ref = world.in_collision(Q)
    assert np.sum(ref & ~loose) > 0


def test_clearance_bounds_pybullet_distance_from_below():
    """Where PyBullet's shapes are apart, the checker's clearance is at most their distance, and close."""
    sc, tool = SCENES["sugar+jar"]
    checker = Checker(sc, tool)
    rng = np.random.default_rng(8)
    Q = rng.uniform(robot.LOWER, robot.UPPER, size=(400, 6))
    with World(sc, tool) as world:
        ref = world.clearance(Q, max_distance=0.05)
    fast = checker.clearance(Q, cap=0.05)
    apart = ref > 0
    assert apart.sum() > 100
    assert np.all(fast[apart] <= ref[apart] + 1e-6)
    near = apart & (ref < 0.04)
    # covering overshoot: a few millimetres, up to 13 mm past the spoon bowl's thin rim (the
    # spoon's spheres cover the envelope of the earlier box-shaped spoon, robot._spoon_cover)
    assert np.median(ref[near] - fast[near]) < 0.003
    assert np.all(fast[near] > ref[near] - 0.014)
    assert np.all(fast[~apart] < checker.margin)


def test_accelerated_checker_equals_brute_force():
    """Grids, hip table and pruning give the brute-force sphere minimum (never more, within 0.2 mm)."""
    for name in ("sugar+canister", "cleaning+bowl"):
        sc, tool = SCENES[name]
        checker = Checker(sc, tool)
        Q = np.random.default_rng(9).uniform(robot.LOWER, robot.UPPER, size=(3000, 6))
        brute = checker.reference_clearance(Q)
        fast = checker.clearance(Q, cap=0.05)
        capped = np.minimum(brute, 0.05)
        assert np.all(fast <= capped + 1e-9)
        assert np.all(fast >= capped - 2e-4)
        np.testing.assert_array_equal(checker.in_collision(Q), brute < checker.margin)


def test_single_configuration_keeps_batch_axis():
    """A (6,) configuration gives (1,) results; the rest pose is free in every scene."""
    for sc, tool in SCENES.values():
        checker = Checker(sc, tool)
        assert checker.in_collision(robot.REST_Q).shape == (1,)
        assert not checker.in_collision(robot.REST_Q)[0]
        assert checker.clearance(robot.REST_Q)[0] > 0.01


def test_signed_distances_known_answers():
    """Box, sphere, capsule, cylinder and the bowl's solid of revolution give textbook distances."""
    box = Primitive("box", "world", "b", center=[1.0, 0, 0], half=[0.1, 0.2, 0.3], rot=np.eye(3))
    np.testing.assert_allclose(box.sd(np.array([[1.5, 0, 0], [1.0, 0, 0], [1.4, 0.6, 0]])),
                               [0.4, -0.1, 0.5])
    sphere = Primitive("sphere", "world", "s", center=[0, 0, 1.0], radius=0.5)
    np.testing.assert_allclose(sphere.sd(np.array([0.0, 0.0, 0.0])), 0.5)
    cap = Primitive("capsule", "world", "c", a=[0, 0, 0], b=[0, 0, 1.0], radius=0.1)
    np.testing.assert_allclose(cap.sd(np.array([[0.5, 0, 0.5], [0, 0, 1.3]])), [0.4, 0.2])
    R = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])        # local z axis along world -y
    cyl = Primitive("cylinder", "world", "y", center=[0, 0, 0], rot=R, radius=0.1, half_height=0.5)
    np.testing.assert_allclose(cyl.sd(np.array([[0.0, 0.7, 0.0], [0.3, 0.0, 0.0], [0.0, 0.0, 0.0]])),
                               [0.2, 0.2, -0.1])
    bowl = Primitive("revolved", "world", "bowl", origin=[0.2, 0.1, 0.5], rot=np.eye(3), profile=BOWL.profile)
    above_centre = np.array([0.2, 0.1, 0.5 + 0.02])            # in the cavity, 15 mm over the floor
    below = np.array([0.2 + 0.01, 0.1, 0.5 - 0.03])                       # 3 cm under the base
    in_floor = np.array([0.2, 0.1, 0.5 + 0.0025])
    np.testing.assert_allclose(bowl.sd(np.stack([above_centre, below, in_floor])), [0.015, 0.03, -0.0025])


def test_distance_grid_is_a_lower_bound():
    """Grid bounds never exceed the exact signed distance and are within half a cell diagonal of it."""
    prims = [Primitive("box", "world", "t", center=[0.3, 0, 0.23], half=[0.2, 0.3, 0.01], rot=np.eye(3)),
             Primitive("capsule", "world", "c", a=[0, 0.05, 0.15], b=[0.1, 0.05, 0.15], radius=0.037)]
    grid = DistanceGrid(prims, (-0.1, -0.3, 0.0), (0.6, 0.3, 0.5), step=0.01)
    P = np.random.default_rng(10).uniform((-0.3, -0.5, -0.1), (0.8, 0.5, 0.7), size=(20000, 3))
    exact = grid.exact(P)
    bound = grid.bound(P)
    assert np.all(bound <= exact + 1e-9)
    inside = np.all((P > (-0.1, -0.3, 0.0)) & (P < (0.6, 0.3, 0.5)), axis=1)
    assert np.all(bound[inside] >= exact[inside] - 0.01 * np.sqrt(3) - 1e-6)


def test_edge_free_is_the_dense_check_of_every_edge():
    """edge_free equals checking each edge's interpolated points one by one, and catches a table crossing."""
    sc, tool = SCENES["sugar+jar"]
    checker = Checker(sc, tool)
    rng = np.random.default_rng(11)
    free = rng.uniform(robot.LOWER, robot.UPPER, size=(4000, 6))
    free = free[~checker.in_collision(free)][:60]
    Qa, Qb = free[:30], free[30:60]
    Qb[:10] = Qa[:10] + 0.003                           # short edges next to free configurations
    step = 0.05
    result = checker.edge_free(Qa, Qb, step)
    for a, b, r in zip(Qa, Qb, result):
        k = max(int(np.ceil(np.abs(b - a).max() / step)), 1)
        pts = a + np.linspace(0, 1, k + 1)[:, None] * (b - a)
        assert r == (not checker.in_collision(pts).any())
    assert result[:10].sum() >= 8
    above = robot.REST_Q.copy()
    above[1] = -0.3                                      # arm forward over the table
    through = above.copy()
    through[1] = 0.9                                     # arm swung down through the table
    assert not checker.in_collision(above)[0]
    assert checker.in_collision(through)[0]
    assert not checker.edge_free(above, through, 0.02)[0]
    with pytest.raises(ValueError, match="Qb"):
        checker.edge_free(Qa, Qb[:3])
    with pytest.raises(ValueError, match="step"):
        checker.edge_free(Qa, Qb, 0.0)


def test_edge_free_without_ends_checks_only_the_samples_between_them():
    """ends=False checks the interpolated samples strictly between the end points: the same
    answer as the full check for free end points, True for a segment shorter than the step
    even between colliding ends, and it still catches a crossing of the table."""
    sc, tool = SCENES["sugar+jar"]
    checker = Checker(sc, tool)
    rng = np.random.default_rng(12)
    Q = rng.uniform(robot.LOWER, robot.UPPER, size=(6000, 6))
    free = Q[~checker.in_collision(Q)][:400]
    Qa, Qb = free[:200], free[200:]
    Qb[:50] = Qa[:50] + rng.uniform(-0.04, 0.04, (50, 6))   # one to three segments
    np.testing.assert_array_equal(checker.edge_free(Qa, Qb, 0.02, ends=False),
                                  checker.edge_free(Qa, Qb, 0.02))
    hit = Q[checker.in_collision(Q)][:5]
    assert checker.edge_free(hit, hit + 0.01, 0.02, ends=False).all()
    assert not checker.edge_free(hit, hit + 0.01, 0.02).any()
    above = robot.REST_Q.copy()
    above[1] = -0.3
    through = above.copy()
    through[1] = 0.9
    assert not checker.edge_free(above, through, 0.02, ends=False)[0]
    assert checker.edge_free(Qa[:0], Qb[:0], 0.02, ends=False).shape == (0,)


def test_mesh_obstacle_is_conservative(tmp_path):
    """A mesh obstacle (convex hull planes) never lets the checker miss a PyBullet contact."""
    path = tmp_path / "wedge.obj"
    trimesh.creation.cylinder(radius=0.05, height=0.12, sections=7).export(path)
    q = np.array([0.3, 0.0, 0.0, np.sqrt(1 - 0.09)])
    ob = Obstacle("mesh", Pose([0.26, -0.03, 0.30], q), {"file": str(path), "scale": 1.0}, "wedge")
    sc = tasks.nominal_scene("sugar").with_obstacles(ob)
    Q = np.random.default_rng(12).uniform(robot.LOWER, robot.UPPER, size=(4000, 6))
    fast = Checker(sc, "spoon").in_collision(Q)
    with World(sc, "spoon") as world:
        ref = world.in_collision(Q)
    assert np.sum(ref & ~fast) == 0
    assert np.sum(fast & ~ref) / np.sum(~ref) < 0.05


def test_checker_pickles_small_and_defaults_to_the_task_tool():
    """A checker survives pickling (for worker processes) as a small object; the tool defaults by task."""
    import pickle

    sc, _ = SCENES["cleaning+bowl"]
    checker = Checker(sc)
    assert checker.tool.name == "towel" and Checker(SCENES["sugar"][0]).tool.name == "spoon"
    data = pickle.dumps(checker)
    assert len(data) < 1_000_000
    Q = np.random.default_rng(13).uniform(robot.LOWER, robot.UPPER, size=(2000, 6))
    np.testing.assert_array_equal(pickle.loads(data).in_collision(Q), checker.in_collision(Q))


def test_obstacle_pad_grows_only_the_obstacles():
    """A sphere obstacle padded by p is the sphere of radius r + p; a padded cylinder lies between
    the cylinder and the one grown by p in radius and at both ends; bad pads are refused."""
    base = tasks.nominal_scene("sugar")
    Q = np.random.default_rng(14).uniform(robot.LOWER, robot.UPPER, size=(6000, 6))
    pad = 0.02

    def ball(r):
        return base.with_obstacles(Obstacle("sphere", Pose([0.25, -0.02, 0.33]), {"radius": r}, "ball"))

    padded = Checker(ball(0.03), "spoon").with_obstacle_pad(pad)
    np.testing.assert_array_equal(padded.in_collision(Q), Checker(ball(0.03 + pad), "spoon").in_collision(Q))
    plain, _ = SCENES["sugar+canister"]
    ob = plain.obstacles[0]
    big = base.with_obstacles(Obstacle("cylinder", ob.pose, {"radius": ob.size["radius"] + pad,
                                                             "height": ob.size["height"] + 2 * pad}))
    inner = Checker(plain, "spoon").in_collision(Q)
    mid = Checker(plain, "spoon", obstacle_pad=pad).in_collision(Q)
    outer = Checker(big, "spoon").in_collision(Q)
    assert np.all(mid[inner]) and np.all(outer[mid]) and mid.sum() > inner.sum()
    # the table, bowl and cup are not grown: without obstacles the pad changes nothing
    np.testing.assert_array_equal(Checker(base, "spoon", obstacle_pad=pad).in_collision(Q),
                                  Checker(base, "spoon").in_collision(Q))
    for bad in (-0.01, np.nan):
        with pytest.raises(ValueError, match="obstacle_pad"):
            Checker(base, "spoon", obstacle_pad=bad)


def test_revolved_signed_distance_matches_the_vectorised_reference():
    """The compiled profile distance equals the edge-by-edge NumPy one, inside and out, on the
    axis and for any array shape."""
    rng = np.random.default_rng(4)
    for vessel, _ in tasks.nominal_scene("sugar").vessels():
        r = np.abs(rng.normal(0, 0.1, (50, 40)))
        z = rng.normal(0.03, 0.08, (50, 40))
        r[:5] = 0.0
        got = _sd_polygon(r, z, vessel.profile)
        ref = _sd_polygon_numpy(r, z, vessel.profile)
        assert got.shape == r.shape
        np.testing.assert_array_equal(_sd_polygon(r, z, vessel.profile, "reference"), ref)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-15)
        assert (got < 0).any() and (got > 0).any()


def test_compiled_link_frames_equal_the_numpy_frames():
    """dgmp.fast.collide.link_frames gives Checker._poses's link frames bitwise, for both tools'
    mounts, in the slots the compiled loop reads."""
    rng = np.random.default_rng(16)
    Q = rng.uniform(robot.LOWER, robot.UPPER, size=(500, 6))
    for sc, tool in SCENES.values():
        checker = Checker(sc, tool)
        got = fastcollide.link_frames(np.cos(Q), np.sin(Q), *collision.frame_tables(checker.tool.mount))
        seen = np.zeros(12, dtype=bool)
        for (link, frame), (C, p) in checker._poses(Q).items():
            slot = 3 * fastcollide.LINKS.index(link) + fastcollide.FRAMES.index(frame)
            np.testing.assert_array_equal(got[:, slot, :9], C.transpose(2, 0, 1).reshape(len(Q), 9))
            np.testing.assert_array_equal(got[:, slot, 9:], p.T)
            seen[slot] = True
        assert not got[:, ~seen].any()       # the unused slots stay zero
        assert seen.sum() == 9              # 4 links in the world and torso frames, the tool in RBicep


def test_compiled_bounds_equal_the_numpy_steps(tmp_path):
    """dgmp.fast.collide's loop gives Checker._bounds_numpy's bounds (clearance) and collisions
    in scenes with every primitive kind: vessels, cylinder, box, sphere, mesh hull, towel rule."""
    path = tmp_path / "wedge.obj"
    trimesh.creation.cylinder(radius=0.05, height=0.12, sections=7).export(path)
    sugar, cleaning = tasks.nominal_scene("sugar"), tasks.nominal_scene("cleaning")
    q = np.array([0.3, 0.0, 0.0, np.sqrt(1 - 0.09)])
    checkers = [Checker(sc, tool) for sc, tool in SCENES.values()] + [
        Checker(sugar.with_obstacles(
            Obstacle("box", Pose([0.26, -0.05, 0.30], q), {"extents": [0.06, 0.04, 0.1]}, "box"),
            Obstacle("sphere", Pose([0.22, 0.05, 0.35]), {"radius": 0.03}, "ball"),
            Obstacle("mesh", Pose([0.30, 0.0, 0.28], q), {"file": str(path), "scale": 1.0}, "wedge")),
            "spoon", obstacle_pad=0.01),
        Checker(cleaning, "towel", towel_depth=0.005)]
    rng = np.random.default_rng(15)
    Q = rng.uniform(robot.LOWER, robot.UPPER, size=(3000, 6))
    for checker in checkers:
        fast, ref = checker._bounds(Q, 0.05, False), checker._bounds_numpy(Q, 0.05, False)
        np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-12)
        hit = checker._bounds(Q, checker.margin, True) < checker.margin
        np.testing.assert_array_equal(hit, checker._bounds_numpy(Q, checker.margin, True) < checker.margin)
        assert 0 < hit.sum() < len(Q)


def test_hip_table_is_the_smallest_distance_of_the_torso_spheres(tmp_path):
    """The clearance table over the hip angle (compiled, floor, table and chair cached) equals
    min over spheres and primitives of sd - radius computed with NumPy in scenes with vessels,
    obstacles, a padded mesh and for a tool that is not one of robot.TOOLS: bitwise, except
    for the mesh hull's plane distances (BLAS products in NumPy), to rounding."""
    from dgmp.world.collision import _min_sd
    path = tmp_path / "wedge.obj"
    trimesh.creation.cylinder(radius=0.05, height=0.12, sections=7).export(path)
    sugar = tasks.nominal_scene("sugar")
    towel = robot.TOOLS["towel"]
    other = dataclasses.replace(towel, shapes=(dataclasses.replace(towel.shapes[0], radius=0.01),))
    checkers = [Checker(sc, tool) for sc, tool in SCENES.values()] + [
        Checker(sugar.with_obstacles(
            Obstacle("mesh", Pose([0.10, -0.12, 0.36]), {"file": str(path), "scale": 1.0}, "w")),
            "spoon", obstacle_pad=0.02),
        Checker(tasks.nominal_scene("cleaning"), other, hip_samples=300)]
    for checker in checkers:
        spheres = robot.collision_spheres(checker.tool, checker.overshoot)
        env = robot.env_links(checker.tool)
        links = [l for l in ("torso", "head", "LArm") if l in env["other"]]
        centres = np.vstack([spheres[l][0] for l in links])
        radii = np.concatenate([spheres[l][1] for l in links])
        Q = np.zeros((len(checker._hip_grid), 6))
        Q[:, 0] = checker._hip_grid
        C, p = robot.chain_columns(Q, np.eye(3))[robot.LINK_NAMES.index("torso")]
        pts = np.einsum("jin,sj->nsi", C, centres) + p.T[:, None, :]
        prims = [q for q in checker.static_prims + checker.compact_prims
                 if q.name != "table" or "torso" in env["table"]]
        ref = (_min_sd(prims, pts) - radii).min(axis=1)
        if any(q.kind == "hull" for q in prims):
            np.testing.assert_allclose(checker._hip_table, ref, rtol=0, atol=1e-15)
        else:
            np.testing.assert_array_equal(checker._hip_table, ref)
    assert len(checkers[-1]._hip_table) == 300
    def tool_radius(checker):
        return max(g["radii"].max() for g in checker.groups if g["link"] == "tool")
    assert tool_radius(checkers[-1]) < tool_radius(checkers[-3])        # its own, smaller towel
