"""Tests for dgmp.learning.features: landmark frames, local coordinates, feature blocks (Sec. 3.1.1)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dgmp.learning import features
from dgmp.world import robot
from learning_demos import Pose, base_joint_motion, pose

RNG_SEED = 11


def random_pose(rng):
    """A random landmark pose: position within 0.5 m, uniformly random rotation."""
    return Pose(rng.uniform(-0.5, 0.5, 3), Rotation.random(random_state=rng).as_quat())


# ---------------------------------------------------------------------------
# known answers


def test_identity_landmark_gives_world_coordinates():
    """A landmark at the origin with identity rotation leaves the tool points unchanged."""
    q = base_joint_motion(np.linspace(0, 1, 30))
    X = features.motion_features(q, {"chair": pose([0, 0, 0])}, ["chair"], "spoon")
    np.testing.assert_allclose(X[:, 6:], robot.tool_points(q, "spoon").reshape(30, 6), atol=1e-15)


def test_translated_rotated_landmark_known_answer():
    """Landmark at (1, 2, 3) turned 90 deg about z: world (1, 3, 3) is local (1, 0, 0), etc."""
    lm = {"bowl": Pose(np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]))}
    R, o = features.landmark_frames(lm, ["bowl"])
    np.testing.assert_allclose(R[0], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_array_equal(o[0], [1.0, 2.0, 3.0])
    world = np.array([[[1.0, 3.0, 3.0], [0.0, 2.0, 3.0], [1.0, 2.0, 4.5]]])   # (1, P=3, 3)
    local = features.to_local(world, R, o)
    np.testing.assert_allclose(local[0, 0], [[1, 0, 0], [0, 1, 0], [0, 0, 1.5]], atol=1e-15)


def test_quaternion_convention_is_xyzw_and_normalised():
    """Quaternions are read as (x, y, z, w); a scaled quaternion gives the same frame."""
    quat = Rotation.from_rotvec([0.3, -0.2, 0.9]).as_quat()   # scipy: scalar last
    R1, _ = features.landmark_frames({"a": Pose(np.zeros(3), quat)}, ["a"])
    R2, _ = features.landmark_frames({"a": Pose(np.zeros(3), 3.0 * quat)}, ["a"])
    np.testing.assert_allclose(R1[0], Rotation.from_rotvec([0.3, -0.2, 0.9]).as_matrix(), atol=1e-14)
    np.testing.assert_allclose(R2, R1, atol=1e-14)


def test_tool_frame_landmark_sees_the_tool_definition():
    """A landmark placed at the tool frame of sample k sees the spoon points as defined in robot.TOOLS."""
    q = base_joint_motion(np.linspace(0, 1, 20))
    k = 7
    tool2world = robot.fk(q[k], "spoon").frame("tool")[0]
    lm = {"hand": Pose(tool2world[:3, 3], Rotation.from_matrix(tool2world[:3, :3]).as_quat())}
    X = features.motion_features(q, lm, ["hand"], "spoon")
    np.testing.assert_allclose(X[k, 6:].reshape(2, 3), robot.TOOLS["spoon"].points, atol=1e-12)
    assert np.abs(X[k + 3, 6:] - X[k, 6:]).max() > 1e-3       # other samples differ: not vacuous


# ---------------------------------------------------------------------------
# properties


def test_point_fixed_to_moving_landmark_keeps_local_coordinates():
    """Moving a landmark and the points rigidly together (translation + rotation) keeps local coordinates."""
    rng = np.random.default_rng(RNG_SEED)
    pts = rng.uniform(-0.3, 0.3, (5, 2, 3))
    lm = random_pose(rng)
    G = Rotation.random(random_state=rng)
    shift = rng.uniform(-1, 1, 3)
    R0 = Rotation.from_quat(lm.quaternion)
    moved = Pose(G.apply(lm.position) + shift, (G * R0).as_quat())
    pts_moved = G.apply(pts.reshape(-1, 3)).reshape(pts.shape) + shift
    a = features.to_local(pts, *features.landmark_frames({"b": lm}, ["b"]))
    b = features.to_local(pts_moved, *features.landmark_frames({"b": moved}, ["b"]))
    np.testing.assert_allclose(b, a, atol=1e-12)
    # the world coordinates did change, and an unmoved landmark sees the change
    c = features.to_local(pts_moved, *features.landmark_frames({"b": lm}, ["b"]))
    assert np.abs(c - a).max() > 1e-2


def test_to_world_inverts_to_local():
    """to_world(to_local(x)) == x for several landmarks at once."""
    rng = np.random.default_rng(RNG_SEED + 1)
    lms = {n: random_pose(rng) for n in ("chair", "bowl", "cup")}
    R, o = features.landmark_frames(lms, ["chair", "bowl", "cup"])
    pts = rng.normal(size=(4, 2, 3))
    local = features.to_local(pts, R, o)
    assert local.shape == (4, 3, 2, 3)
    back = features.to_world(local, R, o)
    np.testing.assert_allclose(back, np.broadcast_to(pts[:, None], back.shape), atol=1e-12)


def test_local_coordinates_preserve_distances():
    """The hand-to-tip distance of the spoon is the same in every landmark frame (rigid maps)."""
    rng = np.random.default_rng(RNG_SEED + 2)
    q = base_joint_motion(np.linspace(0, 1, 25))
    lms = {n: random_pose(rng) for n in ("chair", "bowl", "cup")}
    X = features.motion_features(q, lms, ["chair", "bowl", "cup"], "spoon")
    for b in features.feature_blocks(2, 3)[1:]:
        d = np.linalg.norm(X[:, b][:, 3:] - X[:, b][:, :3], axis=1)
        np.testing.assert_allclose(d, robot.SPOON_LENGTH, rtol=1e-12)


# ---------------------------------------------------------------------------
# shapes and blocks


def test_feature_blocks_sugar_and_cleaning():
    """Sugar (2 points, 3 landmarks): 6 + 3 x 6 columns; cleaning (1 point, 2 landmarks): 6 + 2 x 3."""
    assert features.feature_blocks(2, 3) == [slice(0, 6), slice(6, 12), slice(12, 18), slice(18, 24)]
    assert features.feature_blocks(1, 2) == [slice(0, 6), slice(6, 9), slice(9, 12)]
    assert features.feature_blocks(1, 0) == [slice(0, 6)]


@pytest.mark.parametrize("tool,names", [("spoon", ("chair", "bowl", "cup")), ("towel", ("chair", "table"))])
def test_motion_features_shape_and_blocks(tool, names):
    """motion_features is (T, 6 + 3PM): joint angles first, then each landmark's block in order."""
    rng = np.random.default_rng(RNG_SEED + 3)
    q = base_joint_motion(np.linspace(0, 1, 40))
    lms = {n: random_pose(rng) for n in names}
    X = features.motion_features(q, lms, names, tool)
    P = len(robot.TOOLS[tool].points)
    blocks = features.feature_blocks(P, len(names))
    assert X.shape == (40, 6 + 3 * P * len(names)) and blocks[-1].stop == X.shape[1]
    np.testing.assert_array_equal(X[:, blocks[0]], q)
    pts = robot.tool_points(q, tool)
    for j, n in enumerate(names):
        R, o = features.landmark_frames(lms, [n])
        np.testing.assert_allclose(X[:, blocks[j + 1]], features.to_local(pts, R, o).reshape(40, -1),
                                   atol=1e-14)
    # the order of the names is the order of the blocks
    Xr = features.motion_features(q, lms, names[::-1], tool)
    np.testing.assert_array_equal(Xr[:, blocks[1]], X[:, blocks[-1]])


# ---------------------------------------------------------------------------
# errors


def test_missing_landmark_raises_naming_it():
    """Asking for a landmark the poses do not have raises ValueError naming it."""
    q = base_joint_motion(np.linspace(0, 1, 5))
    with pytest.raises(ValueError, match="cup"):
        features.motion_features(q, {"chair": pose([0, 0, 0])}, ["chair", "cup"], "spoon")


def test_bad_inputs_raise():
    """Wrong q shape, an unknown tool, a zero quaternion and a bad position raise ValueError."""
    lm = {"chair": pose([0, 0, 0])}
    with pytest.raises(ValueError, match="q: expected shape"):
        features.motion_features(np.zeros((5, 5)), lm, ["chair"], "spoon")
    with pytest.raises(ValueError, match="tool: .*fork"):
        features.motion_features(np.zeros((5, 6)), lm, ["chair"], "fork")
    with pytest.raises(ValueError, match="chair.quaternion"):
        features.landmark_frames({"chair": Pose(np.zeros(3), np.zeros(4))}, ["chair"])
    with pytest.raises(ValueError, match="chair.position"):
        features.landmark_frames({"chair": Pose(np.array([0.0, np.nan, 0.0]), np.r_[0, 0, 0, 1.0])},
                                 ["chair"])


def test_spoon_tilt_known_answers_and_sign():
    """A level spoon has tilt 0, a tip raised by angle a has tilt +a (any heading), lowered -a."""
    rng = np.random.default_rng(3)
    a = rng.uniform(-1.4, 1.4, 50)
    heading = rng.uniform(-np.pi, np.pi, 50)
    hand = rng.normal(size=(50, 3))
    d = np.c_[np.cos(a) * np.cos(heading), np.cos(a) * np.sin(heading), np.sin(a)]
    pts = np.stack([hand, hand + robot.SPOON_LENGTH * d], axis=1)
    np.testing.assert_allclose(features.spoon_tilt(pts), a, atol=1e-12)
    np.testing.assert_allclose(features.spoon_tilt(pts.reshape(50, 6)), a, atol=1e-12)
    np.testing.assert_allclose(features.spoon_tilt(pts * [1, 1, -1]), -a, atol=1e-12)
    # the robot's spoon: tilt from forward kinematics equals the angle of hand->tip
    Q = rng.uniform(robot.LOWER, robot.UPPER, size=(20, 6))
    P = robot.tool_points(Q, "spoon")
    v = P[:, 1] - P[:, 0]
    np.testing.assert_allclose(np.sin(features.spoon_tilt(P)), v[:, 2] / np.linalg.norm(v, axis=1))
    with pytest.raises(ValueError, match="points"):
        features.spoon_tilt(np.zeros((4, 3, 3)))


def test_level_section_finds_the_longest_level_run_of_all_demonstrations():
    """The longest run of slots where every row is level; one tilted row breaks a run."""
    tilt = np.zeros((3, 20))
    tilt[:, :4] = 0.5                     # tilted start
    tilt[:, 15:] = -0.5                   # tilted end
    assert features.level_section(tilt, 0.1) == slice(4, 15)
    tilt[1, 8] = 0.2                      # one demonstration tilts at slot 8: runs 4-8, 9-15
    assert features.level_section(tilt, 0.1) == slice(9, 15)
    assert features.level_section(tilt, 0.3) == slice(4, 15)
    assert features.level_section(np.ones(5), 0.1) == slice(0, 0)
    assert features.level_section(np.zeros(5), 0.0) == slice(0, 5)
    with pytest.raises(ValueError, match="max_tilt"):
        features.level_section(tilt, -1.0)


def test_longest_run_known_answers():
    """The longest run of True, the first on ties, empty when there is none."""
    assert features.longest_run([0, 1, 1, 0, 1, 1, 1, 0]) == slice(4, 7)
    assert features.longest_run([1, 1, 0, 1, 1]) == slice(0, 2)
    assert features.longest_run([1, 1, 1]) == slice(0, 3)
    assert features.longest_run([0, 0]) == slice(0, 0)
    with pytest.raises(ValueError, match="mask"):
        features.longest_run(np.ones((2, 2)))
