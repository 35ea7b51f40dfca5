"""Tests of dgmp.world.robot: joint data against the Nao reference, FK against PyBullet, Jacobians, IK, URDF."""

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pybullet as pb
import pytest

from dgmp.world import robot


def _qibullet_nao_urdf() -> ET.Element:
    qibullet = pytest.importorskip("qibullet")
    path = Path(qibullet.__file__).parent / "robot_data" / "nao.urdf"
    return ET.parse(path).getroot()


def _vec(text: str) -> np.ndarray:
    return np.array([float(v) for v in text.split()])


@pytest.fixture(scope="module")
def nao_joints() -> dict:
    root = _qibullet_nao_urdf()
    return {j.get("name"): j for j in root.findall("joint")}  # not <transmission> children


@pytest.fixture(scope="module")
def bullet(tmp_path_factory):
    """A DIRECT client with the exported robot (spoon) loaded; yields (client, body, links, joints)."""
    client = pb.connect(pb.DIRECT)
    path = robot.write_urdf(tmp_path_factory.mktemp("urdf") / "robot_spoon.urdf", "spoon")
    body = pb.loadURDF(str(path), useFixedBase=True, physicsClientId=client)
    links, joints = {}, {}
    for i in range(pb.getNumJoints(body, physicsClientId=client)):
        info = pb.getJointInfo(body, i, physicsClientId=client)
        joints[info[1].decode()] = i
        links[info[12].decode()] = i
    yield client, body, links, joints
    pb.disconnect(client)


ARM_CHAIN = {  # our joint -> nao.urdf joint
    "RShoulderPitch": "RShoulderPitch",
    "RShoulderRoll": "RShoulderRoll",
    "RElbowYaw": "RElbowYaw",
    "RElbowRoll": "RElbowRoll",
    "RWristYaw": "RWristYaw",
}


def test_arm_joints_match_qibullet_nao_urdf(nao_joints):
    """Every arm joint's offset, axis and limits equal the qibullet nao.urdf values."""
    for j, name in enumerate(robot.JOINT_NAMES):
        if name == "HipPitch":
            continue
        ref = nao_joints[ARM_CHAIN[name]]
        link = robot._CHAIN[robot._JOINT_LINK[j]]
        np.testing.assert_allclose(link[2], _vec(ref.find("origin").get("xyz")), atol=0, rtol=0)
        np.testing.assert_allclose(_vec(ref.find("origin").get("rpy")), 0.0)
        np.testing.assert_allclose(link[4], _vec(ref.find("axis").get("xyz")))
        limit = ref.find("limit")
        assert robot.LOWER[j] == float(limit.get("lower")), name
        assert robot.UPPER[j] == float(limit.get("upper")), name


def test_hip_and_hand_match_qibullet_nao_urdf(nao_joints):
    """HipPitch uses RHipPitch's limits and the pelvis offset; the hand point is the RHand origin."""
    hip = nao_joints["RHipPitch"].find("limit")
    assert robot.LOWER[0] == float(hip.get("lower"))
    assert robot.UPPER[0] == float(hip.get("upper"))
    pelvis = _vec(nao_joints["RHipYawPitch"].find("origin").get("xyz"))
    assert robot.HIP_TO_TORSO == pytest.approx(-pelvis[2])
    hand = _vec(nao_joints["RHand"].find("origin").get("xyz"))
    np.testing.assert_allclose(robot._CHAIN[robot.LINK_NAMES.index("r_gripper")][2], hand)
    knee = _vec(nao_joints["RKneePitch"].find("origin").get("xyz"))
    ankle = _vec(nao_joints["RAnklePitch"].find("origin").get("xyz"))
    sole = _vec(nao_joints["RLeg_effector_fixedjoint"].find("origin").get("xyz"))
    assert robot.THIGH_LENGTH == pytest.approx(-knee[2])
    assert robot.HIP_HEIGHT == pytest.approx(-(ankle[2] + sole[2]))


def test_fk_matches_pybullet_link_states(bullet):
    """Batched FK equals PyBullet's link frames (getLinkState) for 1000 random configurations, to 1e-6 m."""
    client, body, links, joints = bullet
    rng = np.random.default_rng(1)
    Q = rng.uniform(robot.LOWER, robot.UPPER, size=(1000, 6))
    kin = robot.fk(Q, "spoon")
    idx = [links[name] for name in robot.LINK_NAMES]
    jidx = [joints[name] for name in robot.JOINT_NAMES]
    pos_err = rot_err = 0.0
    for n, q in enumerate(Q):
        for j, v in zip(jidx, q):
            pb.resetJointState(body, j, v, physicsClientId=client)
        states = pb.getLinkStates(body, idx, computeForwardKinematics=True, physicsClientId=client)
        pos = np.array([s[4] for s in states])
        rot = np.array([pb.getMatrixFromQuaternion(s[5]) for s in states]).reshape(-1, 3, 3)
        pos_err = max(pos_err, np.abs(pos - kin.frames[n, :, :3, 3]).max())
        rot_err = max(rot_err, np.abs(rot - kin.frames[n, :, :3, :3]).max())
    assert pos_err < 1e-6
    assert rot_err < 1e-5


def test_single_configuration_keeps_batch_axis():
    """A (6,) configuration gives the same results as a batch of one, with the batch axis."""
    kin1 = robot.fk(robot.REST_Q)
    kinb = robot.fk(robot.REST_Q[None])
    assert kin1.frames.shape == (1, len(robot.LINK_NAMES), 4, 4)
    assert robot.tool_points(robot.REST_Q, "spoon").shape == (1, 2, 3)
    assert robot.tool_points(robot.REST_Q, "towel").shape == (1, 1, 3)
    assert robot.tool_points_jacobian(robot.REST_Q, "spoon").shape == (1, 6, 6)
    np.testing.assert_array_equal(kin1.frames, kinb.frames)


def test_fk_frames_are_rigid_transforms():
    """Link rotations are orthonormal with determinant 1 and tracked points sit at their tool offsets."""
    rng = np.random.default_rng(2)
    Q = rng.uniform(robot.LOWER, robot.UPPER, size=(200, 6))
    for tool in ("spoon", "towel"):
        kin = robot.fk(Q, tool)
        R = kin.frames[:, :, :3, :3]
        np.testing.assert_allclose(R @ R.transpose(0, 1, 3, 2), np.broadcast_to(np.eye(3), R.shape),
                                   atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
        if tool == "spoon":
            length = np.linalg.norm(kin.points[:, 1] - kin.points[:, 0], axis=1)
            np.testing.assert_allclose(length, robot.SPOON_LENGTH)
            np.testing.assert_allclose(kin.points[:, 0], kin.frame("r_gripper")[:, :3, 3], atol=1e-12)


def test_rejects_bad_configuration_shapes():
    """Configurations of the wrong shape or with NaN raise ValueError naming Q."""
    with pytest.raises(ValueError, match="Q: expected shape"):
        robot.fk(np.zeros(5))
    with pytest.raises(ValueError, match="Q: contains NaN"):
        robot.fk(np.full(6, np.nan))
    with pytest.raises(ValueError, match="tool"):
        robot.fk(robot.REST_Q, "fork")


@pytest.mark.parametrize("tool", ["spoon", "towel"])
def test_jacobian_matches_finite_differences(tool):
    """The analytic tool-point Jacobian equals central finite differences of FK."""
    rng = np.random.default_rng(3)
    Q = rng.uniform(robot.LOWER, robot.UPPER, size=(50, 6))
    J = robot.tool_points_jacobian(Q, tool)
    h = 1e-6
    num = np.empty_like(J)
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        plus = robot.tool_points(Q + dq, tool).reshape(len(Q), -1)
        minus = robot.tool_points(Q - dq, tool).reshape(len(Q), -1)
        num[:, :, j] = (plus - minus) / (2 * h)
    np.testing.assert_allclose(J, num, atol=1e-8)


def test_ik_reaches_targets_generated_by_fk():
    """IK from random starts recovers tracked-point targets produced by FK of random configurations."""
    rng = np.random.default_rng(4)
    Q_true = rng.uniform(robot.LOWER, robot.UPPER, size=(200, 6))
    targets = robot.tool_points(Q_true, "spoon")
    best = np.full(len(Q_true), np.inf)
    for _ in range(4):
        q0 = rng.uniform(robot.LOWER, robot.UPPER, size=(200, 6))
        Q, err = robot.solve_ik(targets, "spoon", q0, iters=150)
        assert np.all(robot.within_limits(Q))
        np.testing.assert_allclose(np.linalg.norm(robot.tool_points(Q) - targets, axis=2).max(axis=1), err)
        best = np.minimum(best, err)
    assert np.mean(best < 1e-3) > 0.9


def test_covering_spheres_contain_the_link_primitives():
    """Points sampled inside every moving link's primitives lie inside that link's covering spheres."""
    rng = np.random.default_rng(5)
    for tool in ("spoon", "towel"):
        shapes = robot.link_shapes(tool)
        spheres = robot.collision_spheres(tool)
        assert set(spheres) == set(robot.MOVING_LINKS)
        for link in robot.MOVING_LINKS:
            centers, radii = spheres[link]
            pts = np.vstack([_sample_inside(s, rng, 400) for s in shapes[link]])
            d = np.linalg.norm(pts[:, None, :] - centers[None], axis=2) - radii
            assert np.all(d.min(axis=1) <= 1e-12), (tool, link)
    # the spoon's bowl: points of the smooth outer surface (between the hull's vertices too)
    centers, radii = robot.collision_spheres("spoon")["tool"]
    u = rng.normal(size=(20000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    p = robot._BOWL_ELLIPSOID_CENTER + robot._BOWL_AXES_OUT * u
    p = p[p[:, 2] <= robot.SPOON_BOWL.depth]
    assert len(p) > 1000
    # and points filling the solid hull (below the rim plane, inside the outer ellipsoid)
    box = rng.uniform([0.064, -0.016, -0.002], [0.109, 0.016, 0.009], size=(40000, 3))
    inside = np.sum(((box - robot._BOWL_ELLIPSOID_CENTER) / robot._BOWL_AXES_OUT) ** 2, axis=1) <= 1
    p = np.vstack([p, box[inside & (box[:, 2] <= robot.SPOON_BOWL.depth)]])
    assert len(p) > 10000
    d = np.linalg.norm(p[:, None, :] - centers[None], axis=2) - radii
    assert np.all(d.min(axis=1) <= 0.0)
    with pytest.raises(ValueError, match="shape"):
        robot.covering_spheres(robot.TOOLS["spoon"].shapes[2])       # the bowl has its own cover


def _sample_inside(shape, rng, n):
    """Uniform-ish points inside a primitive, including its surface."""
    if isinstance(shape, robot.Hull):                                  # vertices and convex mixtures
        v = shape.vertices
        w = rng.dirichlet(np.full(4, 0.3), size=n)
        return np.vstack([v, np.einsum("nk,nki->ni", w, v[rng.integers(len(v), size=(n, 4))])])
    u = rng.uniform(-1, 1, size=(n, 3))
    if isinstance(shape, robot.Box):
        local = u * shape.half_extents
        local[: n // 4] = np.sign(local[: n // 4]) * shape.half_extents   # corners
        return local @ shape.rotation.T + shape.center
    direction = u / np.linalg.norm(u, axis=1, keepdims=True)
    r = shape.radius * rng.uniform(0, 1, size=(n, 1)) ** (1 / 3)
    r[: n // 4] = shape.radius                                          # surface
    if isinstance(shape, robot.Sphere):
        return shape.center + r * direction
    t = rng.uniform(0, 1, size=(n, 1))
    return shape.a + t * (shape.b - shape.a) + r * direction


def test_spoon_level_means_rim_plane_horizontal():
    """The hand-to-tip line is parallel to the bowl's rim plane, so equal heights and no roll mean a level bowl."""
    rng = np.random.default_rng(6)
    Q = rng.uniform(robot.LOWER, robot.UPPER, size=(100, 6))
    kin = robot.fk(Q, "spoon")
    axis = kin.points[:, 1] - kin.points[:, 0]
    normal = kin.frame("tool")[:, :3, 2]
    np.testing.assert_allclose(np.einsum("ni,ni->n", axis, normal), 0.0, atol=1e-12)
    hand = robot.SPOON_HANDLE_IN_HAND
    assert np.degrees(np.arccos(hand[0])) == pytest.approx(30.0)   # 30 deg off the forearm axis


def test_write_urdf_exports_the_same_joints(tmp_path):
    """The exported URDF has the six revolute joints with our limits and loads in PyBullet."""
    for tool in ("spoon", "towel"):
        path = robot.write_urdf(tmp_path / f"{tool}.urdf", tool)
        assert not list(tmp_path.glob("*.tmp"))
        root = ET.parse(path).getroot()
        revolute = {j.get("name"): j for j in root.iter("joint") if j.get("type") == "revolute"}
        assert tuple(revolute) == robot.JOINT_NAMES
        for j, name in enumerate(robot.JOINT_NAMES):
            limit = revolute[name].find("limit")
            assert float(limit.get("lower")) == pytest.approx(robot.LOWER[j], abs=1e-9)
            assert float(limit.get("upper")) == pytest.approx(robot.UPPER[j], abs=1e-9)
        n_collision = sum(len(link.findall("collision")) for link in root.iter("link"))
        assert n_collision == sum(len(v) for v in robot.link_shapes(tool).values())
        client = pb.connect(pb.DIRECT)
        try:
            body = pb.loadURDF(str(path), useFixedBase=True, physicsClientId=client)
            assert pb.getNumJoints(body, physicsClientId=client) == len(robot.LINK_NAMES) + 2
        finally:
            pb.disconnect(client)


def test_rest_pose_is_within_limits_and_seated():
    """The rest pose is within the limits, upright, and holds the hand beside the body below the table."""
    assert robot.within_limits(robot.REST_Q)[0]
    assert robot.REST_Q[0] == 0.0
    hand = robot.tool_points(robot.REST_Q, "spoon")[0, 0]
    assert hand[2] < 0.2 and hand[1] < -0.1


# --- lean tool points (added with the planner speed-up, helper C3) ---------------------------

@pytest.mark.parametrize("tool", ["spoon", "towel"])
def test_lean_tool_points_equal_fk_points(tool):
    """tool_points (backward chain walk, no frames) equals the points of fk's 4x4 frames to 1e-14 m."""
    rng = np.random.default_rng(7)
    Q = rng.uniform(robot.LOWER, robot.UPPER, size=(500, 6))
    kin = robot.fk(Q, tool)
    np.testing.assert_allclose(robot.tool_points(Q, tool), kin.points, rtol=0, atol=1e-14)
    # independent reference: the tool frame applied to the tool's points by hand
    tool_obj = robot.get_tool(tool)
    F = kin.frame("tool")
    ref = np.einsum("nij,pj->npi", F[:, :3, :3], tool_obj.points) + F[:, None, :3, 3]
    np.testing.assert_allclose(robot.tool_points(Q, tool), ref, rtol=0, atol=1e-14)


# --- the spoon's bowl (issue 21) ----------------------------------------------------------------

def test_spoon_bowl_mesh_is_a_closed_shell_inside_the_old_box_spoon_envelope():
    """The bowl shell is watertight with outward normals, 1 mm thick, and stays where the spoon bowl was."""
    mesh = robot.spoon_bowl_mesh()
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    lo, hi = mesh.bounds
    assert lo[0] >= 0.064 and hi[0] == pytest.approx(robot.SPOON_LENGTH, abs=1e-12)
    assert np.all(np.abs(mesh.vertices[:, 1]) <= 0.016)
    assert lo[2] == pytest.approx(-robot.SPOON_BOWL.thickness) and hi[2] == pytest.approx(robot.SPOON_BOWL.depth)
    # a closed shell of area S and thickness t has volume about S t / 2 (inner and outer faces)
    assert mesh.volume == pytest.approx(0.5 * mesh.area * robot.SPOON_BOWL.thickness, rel=0.1)
    whole = robot.spoon_mesh()
    assert whole.bounds[0][0] < 0.0 < whole.bounds[1][0]        # the handle reaches back into the fist


def test_spoon_bowl_depth_at_matches_the_rim_and_the_mesh():
    """The inner surface is 0 at the bottom, the rim's height on the rim, NaN outside, and holds the mesh's inner vertices."""
    bowl = robot.SPOON_BOWL
    (a, b), cx = bowl.semi_axes, bowl.center[0]
    assert robot.spoon_bowl_depth_at([cx, 0.0]) == pytest.approx(0.0, abs=1e-15)
    phi = np.linspace(0, 2 * np.pi, 13)
    rim = np.column_stack([cx + a * (1 - 1e-12) * np.cos(phi), b * (1 - 1e-12) * np.sin(phi)])
    np.testing.assert_allclose(robot.spoon_bowl_depth_at(rim), bowl.depth, atol=1e-7)
    assert np.all(np.isnan(robot.spoon_bowl_depth_at([[cx + 1.01 * a, 0.0], [cx, 1.01 * b], [0.0, 0.0]])))
    # the mesh's vertices on the inner surface (inside the rim, above the outer surface) lie on it
    v = robot.spoon_bowl_mesh().vertices
    z = robot.spoon_bowl_depth_at(v[:, :2])
    on_inner = np.isfinite(z) & (np.abs(v[:, 2] - z) < 2e-4)
    assert on_inner.sum() > 500
    np.testing.assert_allclose(v[on_inner, 2], z[on_inner], atol=1e-12)
    # rim centre and the deepest point: monotone along the long axis
    x = np.linspace(cx, cx + a * 0.999, 50)
    assert np.all(np.diff(robot.spoon_bowl_depth_at(np.column_stack([x, 0 * x]))) > 0)
    with pytest.raises(ValueError, match="xy"):
        robot.spoon_bowl_depth_at(np.zeros((4, 3)))
