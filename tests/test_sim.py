"""Tests of dgmp.world.sim: the PyBullet world, its reference queries and rendering."""

import numpy as np
import pybullet as pb
import pytest

from dgmp.world import robot, sim, tasks
from dgmp.world.scene import BOWL


@pytest.fixture(scope="module")
def sugar_world():
    sc = tasks.nominal_scene("sugar").with_obstacles(tasks.obstacle("jar", (0.25, -0.02)))
    with sim.World(sc, "spoon") as world:
        yield world


def test_world_exposes_bodies_and_joints(sugar_world):
    """Body ids of robot, table, chair, floor, bowl, cup and obstacles are distinct PyBullet bodies."""
    w = sugar_world
    ids = [w.robot, w.table, w.chair, w.floor, w.bowl, w.cup, *w.obstacles]
    assert len(set(ids)) == len(ids) == 7
    assert pb.getNumBodies(physicsClientId=w.client) == 7
    names = [pb.getJointInfo(w.robot, j, physicsClientId=w.client)[1].decode() for j in w.joint_indices]
    assert tuple(names) == robot.JOINT_NAMES
    assert w.link_index["base_link"] == -1 and "tool" in w.link_index


def test_set_q_get_q_and_link_frames(sugar_world):
    """set_q teleports the joints; link frames then equal the batched FK."""
    w = sugar_world
    q = np.array([0.2, 0.4, -0.3, 1.0, 1.1, -0.5])
    w.set_q(q)
    np.testing.assert_allclose(w.get_q(), q)
    kin = robot.fk(q, "spoon")
    for name in ("torso", "r_gripper", "tool"):
        np.testing.assert_allclose(w.link_frame(name)[:3, 3], kin.frame(name)[0, :3, 3], atol=1e-7)


def test_reference_contacts_known_cases(sugar_world):
    """The rest pose is free; the arm swung through the table is in contact; clearance agrees in sign."""
    w = sugar_world
    assert not w.in_collision(robot.REST_Q)
    assert w.clearance(robot.REST_Q) > 0.01
    through = robot.REST_Q.copy()
    through[1] = 0.9
    assert w.in_collision(through)
    assert w.clearance(through) < 0
    Q = np.random.default_rng(20).uniform(robot.LOWER, robot.UPPER, size=(150, 6))
    contact = w.in_collision(Q)
    assert contact.shape == (150,) and contact.any() and not contact.all()
    distance = w.clearance(Q, max_distance=0.02)
    np.testing.assert_array_equal(contact, distance < 0)


def test_bowl_and_cup_are_concave(sugar_world):
    """A ball inside the bowl's cavity does not touch the bowl mesh; one in its wall does (no convex hull)."""
    w = sugar_world
    c = w.client
    bowl = tasks.NOMINAL_BOWL.position
    ball = pb.createCollisionShape(pb.GEOM_SPHERE, radius=0.01, physicsClientId=c)
    probe = pb.createMultiBody(0.0, ball, basePosition=list(bowl + [0, 0, 0.025]), physicsClientId=c)
    try:
        d = min(p[8] for p in pb.getClosestPoints(probe, w.bowl, 0.1, physicsClientId=c))
        assert d == pytest.approx(0.025 - 0.005 - 0.01, abs=1e-3)        # above the inner floor
        wall = BOWL.profile[1:3].mean(axis=0)                             # middle of the outer wall
        pb.resetBasePositionAndOrientation(probe, list(bowl + [wall[0], 0, wall[1]]), [0, 0, 0, 1],
                                           physicsClientId=c)
        assert min(p[8] for p in pb.getClosestPoints(probe, w.bowl, 0.1, physicsClientId=c)) < 0
        cup = tasks.NOMINAL_CUP.position
        pb.resetBasePositionAndOrientation(probe, list(cup + [0, 0, 0.03]), [0, 0, 0, 1], physicsClientId=c)
        assert min(p[8] for p in pb.getClosestPoints(probe, w.cup, 0.1, physicsClientId=c)) > 0.01
    finally:
        pb.removeBody(probe, physicsClientId=c)


def test_spoon_collides_as_the_bowl_hull_and_handle(sugar_world):
    """Probes off the bowl's outer surface are at their exact distance (within 0.5 mm, never nearer);
    the tool link is the bowl's convex hull, so a probe over the cavity touches the rim plane."""
    w = sugar_world
    c, tool = w.client, w.link_index["tool"]
    w.set_q(robot.REST_Q)
    T = w.link_frame("tool")
    rng = np.random.default_rng(21)
    u = rng.normal(size=(4000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    axes, centre = robot._BOWL_AXES_OUT, robot._BOWL_ELLIPSOID_CENTER
    s = centre + axes * u                                          # on the outer ellipsoid
    n = u / axes
    n /= np.linalg.norm(n, axis=1, keepdims=True)                  # its outward normal
    keep = (s[:, 2] < robot.SPOON_BOWL.depth) & (n[:, 2] < -0.05) & (s[:, 0] > 0.075)  # not the neck
    s, n = s[keep][:60], n[keep][:60]
    gaps = rng.uniform(0.0005, 0.01, size=len(s))
    radius = 0.002
    ball = pb.createCollisionShape(pb.GEOM_SPHERE, radius=radius, physicsClientId=c)
    probe = pb.createMultiBody(0.0, ball, basePosition=[0, 0, -1], physicsClientId=c)

    def distance(p_tool):
        p = T[:3, :3] @ p_tool + T[:3, 3]
        pb.resetBasePositionAndOrientation(probe, list(p), [0, 0, 0, 1], physicsClientId=c)
        return min(q[8] for q in pb.getClosestPoints(w.robot, probe, 0.05, linkIndexA=tool,
                                                      physicsClientId=c))
    try:
        err = np.array([distance(p + (g + radius) * v) - g for p, v, g in zip(s, n, gaps)])
        assert len(err) == 60 and np.all(err > -1e-6) and np.all(err < 5e-4)
        over = robot.SPOON_BOWL.center + [0.0, 0.0, 0.003 + radius]          # 3 mm above the rim plane
        assert distance(over) == pytest.approx(0.003, abs=1e-5)
        inside = robot.SPOON_BOWL.center - [0.0, 0.0, 0.004]                  # in the cavity
        assert distance(inside) < 0
    finally:
        pb.removeBody(probe, physicsClientId=c)


def test_towel_may_touch_the_table():
    """With the towel pressed on the table the towel-table contact is ignored but the hand still counts."""
    sc = tasks.nominal_scene("cleaning")
    target = np.array([[0.2, -0.07, sc.table.height - 0.004]])     # 4 mm into the table top
    Q, err = robot.solve_ik(target[None], "towel", np.array([0.1, 0.5, -0.1, 1.3, 1.2, 0.0]),
                            up=[0, 0, 1.0], up_weight=0.02)
    assert err[0] < 1e-3
    with sim.World(sc, "towel") as w:
        w.set_q(Q[0])
        towel = w.link_index["tool"]
        d = [p[8] for p in pb.getClosestPoints(w.robot, w.table, 0.0, linkIndexA=towel,
                                               physicsClientId=w.client)]
        assert min(d) < 0                                         # the shapes do overlap
        assert not w.in_collision(Q[0])
        low = Q[0].copy()
        low[1] += 0.4                                             # shoulder down: hand into the table
        assert w.in_collision(low)


def test_render_shows_the_scene(sugar_world):
    """render returns a non-blank RGB image; moving the arm changes it; named and custom cameras work."""
    w = sugar_world
    img = w.render(robot.REST_Q, "front")
    cam = sim.CAMERAS["front"]
    assert img.shape == (cam.height, cam.width, 3) and img.dtype == np.uint8
    assert img.std() > 20 and len(np.unique(img.reshape(-1, 3), axis=0)) > 100
    raised = robot.REST_Q.copy()
    raised[1] = -0.5
    moved = w.render(raised, "front")
    assert np.mean(np.any(moved != img, axis=2)) > 0.005
    small = w.render(None, sim.Camera(width=64, height=48))
    assert small.shape == (48, 64, 3)


def test_generated_files_go_to_the_cache(tmp_path, monkeypatch):
    """URDF and meshes are written once into $DGMP_CACHE, named by content, and reused."""
    monkeypatch.setenv("DGMP_CACHE", str(tmp_path))
    sc = tasks.nominal_scene("sugar")
    with sim.World(sc, "spoon"):
        pass
    files = sorted(p.name for p in tmp_path.iterdir())
    assert any(f.startswith("seated_nao_spoon-") and f.endswith(".urdf") for f in files)
    assert any(f.startswith("bowl-") for f in files) and any(f.startswith("cup-") for f in files)
    assert any(f.startswith("spoon_bowl_collision-") and f.endswith(".obj") for f in files)
    mtimes = {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    w = sim.World(sc, "spoon")
    w.close()
    w.close()                                                     # idempotent
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()} == mtimes
