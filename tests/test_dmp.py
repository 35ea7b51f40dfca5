"""Tests of dgmp.planning.dmp: DMPs with obstacle avoidance (Pastor et al. 2009) on the sugar task."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dgmp import planning
from dgmp.learning import demos as demos_mod
from dgmp.learning import features
from dgmp.learning import model as model_mod
from dgmp.planning import dmp
from dgmp.problem import trajectory_cost
from dgmp.study import experiment
from dgmp.world import robot, tasks
from dgmp.world.scene import Obstacle, Pose

DEMOS = Path(__file__).resolve().parents[1] / "data" / "demos" / "sugar"


@pytest.fixture(scope="module")
def learned():
    """The sugar model learned from the committed demonstrations, and its DMP skill."""
    ds = demos_mod.load_demonstrations(DEMOS)
    m = model_mod.learn(ds)
    return ds, m, dmp.learn_skill(m, ds)


def _start(m, skill):
    p, R = dmp._control_pose(m.joint_mean[:1], m.tool, skill.control_point)
    return p[0], R[0]


def _angle(R1, R2):
    """Rotation angle (n,) between rotation matrices (n, 3, 3), radians."""
    c = (np.einsum("nij,nij->n", R1, R2) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


def test_segments_follow_the_recorded_phases(learned):
    """One segment per recorded phase, contiguous over 0..T-1, in the phase's landmark frame."""
    ds, m, skill = learned
    segs = skill.segments
    assert [s.phase for s in segs] == ["rest", "reach", "dip", "scoop", "carry", "pour",
                                       "unroll", "return"]
    assert segs[0].start == 0 and segs[-1].end == m.T - 1
    assert all(a.end == b.start for a, b in zip(segs[:-1], segs[1:]))
    assert {s.phase: s.landmark for s in segs}["scoop"] == "bowl"
    assert {s.phase: s.landmark for s in segs}["pour"] == "cup"


def test_each_primitive_reproduces_its_demonstration(learned):
    """Run from its demonstrated start to its goal, each DMP stays within 5 mm and 2 deg of it."""
    _, _, skill = learned
    for seg in skill.segments:
        n = seg.end - seg.start
        Yp = dmp._run(seg.position, seg.demo_p[0], seg.demo_p[-1], n)
        Yr = dmp._run(seg.orientation, np.r_[seg.demo_p[0], seg.demo_q[0]],
                      np.r_[seg.demo_p[-1], seg.demo_q[-1]], n)
        err = np.linalg.norm(Yp - seg.demo_p, axis=1).max()
        ang = _angle(dmp._matrices(Yr[:, 3:]), dmp._matrices(seg.demo_q)).max()
        assert err < 5e-3, (seg.phase, err)
        assert np.degrees(ang) < 2.0, (seg.phase, np.degrees(ang))
        # cross-check: CartesianDMP's own position part (a separate integrator of the same
        # transformation system) gives the same positions as the 3-D DMP
        np.testing.assert_allclose(Yr[:, :3], Yp, atol=5e-4)


def test_rollout_without_obstacles_is_the_demonstrated_motion(learned):
    """With the landmarks at their demonstrated mean, the chained rollout is the mean path."""
    ds, m, skill = learned
    scene = tasks.nominal_scene("sugar")
    mean = {k: Pose(np.mean([d.landmarks[k].position for d in ds], axis=0))
            for k in features.scene_landmarks(m.landmarks)}  # demonstration quaternions: identity
    assert all(np.allclose(d.landmarks[k].quaternion, [0, 0, 0, 1]) for d in ds for k in mean)
    scene = replace(scene, landmarks=mean)
    start = (mean[skill.segments[0].landmark].position + skill.segments[0].demo_p[0],
             dmp._matrices(skill.segments[0].demo_q[:1])[0])
    roll = dmp.rollout(skill, scene, start)
    assert roll.p.shape == (m.T, 3) and roll.R.shape == (m.T, 3, 3)
    assert np.all(np.isinf(roll.clearance))
    for seg in skill.segments:
        demo = seg.demo_p + mean[seg.landmark].position
        dev = np.linalg.norm(roll.p[seg.start:seg.end + 1] - demo, axis=1)
        ang = _angle(roll.R[seg.start:seg.end + 1], dmp._matrices(seg.demo_q))
        assert dev.max() < 6e-3, (seg.phase, dev.max())
        assert np.degrees(ang.max()) < 2.0, (seg.phase, np.degrees(ang.max()))


def test_moving_the_bowl_moves_the_scoop_not_the_pour(learned):
    """Moving the bowl by 4 cm moves the end of the scoop by that much and leaves the pour's end."""
    _, m, skill = learned
    scene = tasks.nominal_scene("sugar")
    shift = np.array([0.02, -0.035, 0.0])
    bowl = scene.landmarks["bowl"]
    moved = replace(scene, landmarks={**scene.landmarks,
                                      "bowl": Pose(bowl.position + shift, bowl.quaternion)})
    a = dmp.rollout(skill, scene, _start(m, skill))
    b = dmp.rollout(skill, moved, _start(m, skill))
    seg = {s.phase: s for s in skill.segments}
    end_scoop, end_pour = seg["scoop"].end, seg["pour"].end
    np.testing.assert_allclose(b.p[end_scoop] - a.p[end_scoop], shift, atol=1e-3)
    assert np.linalg.norm(b.p[end_pour] - a.p[end_pour]) < 1e-3
    assert np.linalg.norm(b.p[0] - a.p[0]) == 0.0


def test_clearance_grows_with_the_coupling_gain(learned):
    """A small obstacle 1.5 cm beside the carry: the spoon's clearance grows with gamma."""
    _, m, skill = learned
    seg = {s.phase: s for s in skill.segments}["carry"]
    frame = (np.eye(3), np.zeros(3))            # the carry's own (landmark) frame as the world
    n = seg.end - seg.start
    free = dmp._run(seg.position, seg.demo_p[0], seg.demo_p[-1], n)
    centre = free[n // 2] + np.array([0.015, 0.0, 0.0])
    probe = Obstacle("sphere", Pose(centre), {"radius": 0.005}, "probe")
    clear = []
    for gamma in (0.0, 300.0, 1000.0, 3000.0):
        term = dmp.ObstacleCoupling([probe], frame, gamma, 20 / np.pi,
                                    seg.position.execution_time_) if gamma else None
        Y = dmp._run(seg.position, seg.demo_p[0], seg.demo_p[-1], n, term)
        clear.append(dmp.nearest_surface_points([probe], Y)[1].min())
    assert np.all(np.diff(clear) > 1e-3), clear
    assert clear[0] < 0.011 and clear[-1] > clear[0] + 0.01, clear
    # the rollout wires the same term in: a probe on the carry of the nominal scene is avoided
    scene = tasks.nominal_scene("sugar")
    lm = scene.landmarks[seg.landmark].position
    near = scene.with_obstacles(replace(probe, pose=Pose(centre + lm)))
    a = dmp.rollout(skill, near, _start(m, skill), dmp.DMPOptions(gamma=0.0))
    b = dmp.rollout(skill, near, _start(m, skill))
    sl = slice(seg.start, seg.end + 1)
    assert b.clearance[sl].min() > a.clearance[sl].min() + 3e-3


def test_pastor_term_matches_the_library():
    """pastor_term equals movement_primitives' obstacle_avoidance_acceleration_3d."""
    from movement_primitives.dmp import obstacle_avoidance_acceleration_3d

    rng = np.random.default_rng(7)
    for _ in range(200):
        y, v, o = rng.normal(0, 0.1, (3, 3))
        ref = obstacle_avoidance_acceleration_3d(y, v, o, 1000.0, 20 / np.pi)
        np.testing.assert_allclose(dmp.pastor_term(y, v, o, 1000.0, 20 / np.pi), ref,
                                   rtol=1e-6, atol=1e-12)   # the library adds 1e-10 to |d||v|


def test_coupling_steers_perpendicular_and_away():
    """The coupling term is perpendicular to the velocity, points away, and respects influence."""
    rng = np.random.default_rng(3)
    ob = Obstacle("sphere", Pose([0.3, 0.0, 0.3]), {"radius": 0.0}, "point")
    term = dmp.ObstacleCoupling([ob], (np.eye(3), np.zeros(3)), gamma=1000.0,
                                beta=20 / np.pi, tau=2.0)
    n_active = 0
    for _ in range(50):
        y = np.array([0.3, 0.0, 0.3]) + rng.normal(0, 0.05, 3)
        yd = (np.array([0.3, 0.0, 0.3]) - y) + rng.normal(0, 0.03, 3)   # mostly toward it
        cd, cdd = term.coupling(y, yd)
        assert np.all(cd == 0)
        assert abs(np.dot(cdd, yd)) <= 1e-9 * (1 + np.linalg.norm(cdd) * np.linalg.norm(yd))
        assert np.dot(cdd, np.array([0.3, 0.0, 0.3]) - y) <= 1e-12
        n_active += np.linalg.norm(cdd) > 1e-6
    assert n_active > 40
    assert np.all(term.coupling(np.zeros(3), np.zeros(3))[1] == 0)   # at rest: no term
    near = dmp.ObstacleCoupling([ob], (np.eye(3), np.zeros(3)), 1000.0, 20 / np.pi, 2.0,
                                influence=0.05)
    y, yd = np.array([0.3, 0.1, 0.31]), np.array([0.0, -1.0, 0.0])   # 10 cm away, heading to it
    assert np.linalg.norm(term.coupling(y, yd)[1]) > 1.0
    assert np.all(near.coupling(y, yd)[1] == 0)                       # beyond the influence
    assert np.linalg.norm(near.coupling(y - [0, 0.07, 0], yd)[1]) > 1.0


@pytest.mark.parametrize("shape,size", [("cylinder", {"radius": 0.03, "height": 0.16}),
                                        ("box", {"extents": [0.06, 0.04, 0.1]}),
                                        ("sphere", {"radius": 0.04})])
def test_nearest_surface_points_agree_with_trimesh(shape, size):
    """Nearest surface points of a rotated solid agree with trimesh on its mesh (points outside)."""
    import trimesh
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_euler("xyz", [0.3, -0.2, 0.7])
    ob = Obstacle(shape, Pose([0.25, -0.02, 0.32], rot.as_quat()), size)
    if shape == "cylinder":
        mesh = trimesh.creation.cylinder(size["radius"], size["height"], sections=256)
    elif shape == "box":
        mesh = trimesh.creation.box(size["extents"])
    else:
        mesh = trimesh.creation.icosphere(4, size["radius"])
    mesh.apply_transform(ob.pose.matrix())
    rng = np.random.default_rng(0)
    y = ob.pose.position + rng.normal(0, 0.08, (200, 3))
    # outside the (convex) mesh: in front of at least one face plane
    front = np.einsum("fj,nfj->nf", mesh.face_normals, y[:, None] - mesh.triangles[None, :, 0])
    y = y[(front > 1e-4).any(axis=1)]
    pts, dist = dmp.nearest_surface_points([ob], y)
    F = len(mesh.faces)
    cand = trimesh.triangles.closest_point(np.tile(mesh.triangles, (len(y), 1, 1)),
                                           np.repeat(y, F, axis=0)).reshape(len(y), F, 3)
    d = np.linalg.norm(cand - y[:, None], axis=2)
    ref_pts, ref_dist = cand[np.arange(len(y)), d.argmin(axis=1)], d.min(axis=1)
    assert len(y) > 100
    np.testing.assert_allclose(dist[0], ref_dist, atol=3e-4)
    np.testing.assert_allclose(pts[0], ref_pts, atol=3e-3)


def test_plan_is_on_the_time_axis_and_within_limits(learned):
    """plan_dmp with a jar: T configurations on slots 0..T-1, within the limits, cost = H sum."""
    ds, m, skill = learned
    scene = tasks.nominal_scene("sugar").with_obstacles(tasks.obstacle("jar", (0.29, -0.02)))
    guide = np.clip(m.joint_mean, robot.LOWER, robot.UPPER)    # any guide: it gives the start
    problem = planning.build_problem(m, scene, guide=guide)
    res = dmp.run_dmp(m, scene, ds, problem=problem, skill=skill)
    plan = res.plan
    assert plan.status == "solved" and plan.method == "dmp"
    assert plan.q.shape == (m.T, 6)
    np.testing.assert_array_equal(plan.t, np.arange(m.T))
    assert np.all(robot.within_limits(plan.q))
    np.testing.assert_array_equal(plan.q[0], problem.guide[0])
    assert plan.cost == pytest.approx(trajectory_cost(problem, plan.q, plan.t), rel=1e-12)
    assert res.ik_error.max() <= dmp.DMPOptions().ik_tol
    # the arm follows the primitive: the spoon's control point is where the DMP put it
    p, _ = dmp._control_pose(plan.q, m.tool, skill.control_point)
    assert np.median(np.linalg.norm(p - res.rollout.p, axis=1)) < 2e-3
    t, q = planning.timed_trajectory(plan, m.dt)                      # executable
    assert len(t) >= m.T
    free = tasks.nominal_scene("sugar")                               # (faster: no coupling)
    strict = dmp.run_dmp(m, free, ds, problem=planning.build_problem(m, free, guide=guide),
                         skill=skill, options=dmp.DMPOptions(ik_tol=1e-6, ik_iters=1)).plan
    assert strict.status == "no_solution" and strict.q.shape == (0, 6)
    assert strict.cost == np.inf


def test_bad_input_raises(learned):
    """Missing demonstrations, phases or landmarks and bad options raise ValueError naming them."""
    ds, m, skill = learned
    scene = tasks.nominal_scene("sugar")
    with pytest.raises(ValueError, match="missing"):
        dmp.learn_skill(m, ds[:3])
    with pytest.raises(ValueError, match="tool"):
        dmp.learn_skill(m, [replace(d, tool="towel") for d in ds])
    no_phases = [replace(d, phases={}) for d in ds]
    with pytest.raises(ValueError, match="no phases"):
        dmp.learn_skill(m, no_phases)
    with pytest.raises(ValueError, match="alignment"):
        dmp.learn_skill(replace(m, aligned=None), ds)
    with pytest.raises(ValueError, match="gamma"):
        dmp.DMPOptions(gamma=-1.0)
    with pytest.raises(ValueError, match="beta"):
        dmp.DMPOptions(beta=0.0)
    with pytest.raises(ValueError, match="n_weights"):
        dmp.DMPOptions(n_weights=0)
    with pytest.raises(ValueError, match="ik_tol"):
        dmp.DMPOptions(ik_tol=0.0)
    with pytest.raises(ValueError, match="influence"):
        dmp.DMPOptions(influence=-0.1)
    no_bowl = replace(scene, landmarks={k: v for k, v in scene.landmarks.items() if k != "bowl"})
    with pytest.raises(ValueError, match="bowl"):
        dmp.rollout(skill, no_bowl, _start(m, skill))
    guide = np.repeat(robot.REST_Q[None], m.T, axis=0)
    problem = planning.build_problem(m, scene, guide=guide)
    with pytest.raises(ValueError, match="q_start"):
        dmp.plan_dmp(m, scene, ds, problem=problem, skill=skill, q_start=np.zeros(5))
    with pytest.raises(ValueError, match="q_start"):
        dmp.plan_dmp(m, scene, ds, problem=problem, skill=skill, q_start=robot.UPPER + 0.1)
    with pytest.raises(ValueError, match="demos"):
        dmp.plan_dmp(m, scene, None, problem=problem, skill=skill)
    with pytest.raises(ValueError, match="demos"):
        experiment.run([("c", scene)], m, methods=("dmp",), jobs=1, progress=False)
