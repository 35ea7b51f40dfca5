"""The seated Nao stand-in: kinematic chain, collision geometry, tools, URDF export.

The paper (Sec. 4) runs DGMP on an Aldebaran Nao seated at a table, using six
degrees of freedom: the hip pitch (leaning the torso) and the five joints of
the right arm.  This module is that robot as data plus batched numpy
kinematics; :mod:`dgmp.world.sim` loads the URDF written by :func:`write_urdf` into
PyBullet, and :mod:`dgmp.world.collision` uses :func:`collision_spheres` and
:func:`link_shapes` for its fast checks.

Conventions
-----------
* World frame: x forward (the robot faces +x), y to the robot's left, z up.
  The origin is on the floor directly below the HipPitch joint.
* Quaternions are (x, y, z, w), as PyBullet uses them.  Rotations act on
  column vectors; a frame ``a2b`` maps coordinates in frame a to frame b.
* Configurations ``q`` are radians in the order of :data:`JOINT_NAMES`.  Every
  function takes a single configuration of shape (6,) or a batch of shape
  (N, 6); the result always has the batch axis (a single configuration gives
  N = 1).
* Lengths are metres.

Joints (order fixed, later steps rely on it)::

    HipPitch, RShoulderPitch, RShoulderRoll, RElbowYaw, RElbowRoll, RWristYaw

Where the numbers come from
---------------------------
* Arm joint offsets, axes and limits: ``nao.urdf`` of the ``qibullet`` package
  (robot_data/nao.urdf, robot ``NaoH25V50``): RShoulderPitch at
  (0, -0.098, 0.100) from the torso, axis y, [-2.08567, 2.08567];
  RShoulderRoll at (0, 0, 0), axis z, [-1.32645, 0.314159]; RElbowYaw at
  (0.105, -0.015, 0), axis x, [-2.08567, 2.08567]; RElbowRoll at (0, 0, 0),
  axis z, [0.0349066, 1.54462]; RWristYaw at (0.05595, 0, 0), axis x,
  [-1.82387, 1.82387]; the hand frame ``r_gripper`` (the RHand joint) at
  (0.05775, 0, -0.01213).  ``tests/test_robot.py`` parses that file and checks
  every number.
* HipPitch: the Nao's two hip-pitch joints sit 0.085 m below the torso origin
  (LHipYawPitch/RHipYawPitch at (0, +-0.05, -0.085)); here one hip joint with
  axis +y at (0, 0, -0.085) from the torso tilts the whole upper body, with the
  limits of the Nao's RHipPitch, [-1.53589, 0.48398].  Positive values lean
  the torso forward (a right-handed rotation about +y turns the torso's up
  axis toward +x).
* Seated legs: thigh 0.100 m (RKneePitch at (0, 0, -0.1)), shin 0.1029 m
  (RAnklePitch), ankle height 0.04511 m (r_sole); thighs horizontal and shins
  vertical with the soles on the floor put the hip axis at
  :data:`HIP_HEIGHT` = 0.1029 + 0.04511 m.
* Rest poses: the arm values of qibullet's ``Stand`` posture
  (robot_posture.py), arms hanging beside the body; the right shoulder roll is
  opened to -0.40 rad so that the tool clears the chair and thigh
  (:data:`REST_Q`).
* Link thicknesses, the head, the chair and the tools are our own plausible
  values for a 58 cm robot (the Nao's meshes are not used): see the constants
  below.

Tools
-----
The tool frame has its origin at the hand point (the Nao's ``r_gripper``).
The spoon is a teaspoon scaled to the Nao's hand: a flat handle, a neck rising
24 degrees and a bowl (:data:`SPOON_BOWL`, :func:`spoon_bowl_mesh`,
:func:`spoon_mesh`, :func:`spoon_bowl_depth_at`), a thin ellipsoidal-cap
shell whose rim is 4.0 x 2.6 cm inside (4.25 x 2.83 cm outside), 8 mm deep and
1 mm thick, holding 3.6 ml to the rim; the whole spoon is 12.2 cm long.  A
real teaspoon is 14-15.7 cm long with a bowl of 4.5-5.0 x 3.2-3.5 cm
(gfoverflow.com, "What does a teaspoon look like"; restaurantsupply.com,
"Teaspoons": 5.5-6.25 in long, 2.5-6 ml), so this one is a teaspoon at about
0.8 scale.  The 8 mm depth and the 1 mm thickness are our choices (no
published depth was found).

Its tool x axis runs along the handle to the tip and z is the normal of the
bowl's rim plane (the cavity opens toward +z).  The tracked points are the
hand point and the tip (:data:`SPOON_LENGTH` = 10.8 cm from the hand point),
the paper's 6-D end-effector vector (Sec. 4); the tip is the bowl's outer
front end at the height of its deepest inner point (the rim plane is 8 mm
above it), so the bowl is level when both points are at the same height (and
the spoon is not rolled).  The handle leaves the fist 30 degrees off the
forearm axis (:data:`SPOON_HANDLE_IN_HAND`): a level spoon is then held with
the forearm raised and the elbow low, the spoon dips into the bowl with the
forearm near horizontal, and RWristYaw (about the forearm axis) rolls the
spoon to pour.  The towel is a 2.2 cm sphere under the palm; its one tracked
point is its bottom.

Collision model
---------------
Every link carries primitives (capsules, boxes, spheres) that cover its visual
shape; the URDF uses the same primitives for collision and visuals.  The
spoon's bowl is a :class:`Hull`, its convex hull (the outer cap closed by the
rim plane): a moving concave mesh would not collide with the concave bowl and
cup meshes in Bullet, and the bowl's outside is convex, so contacts with the
world are exact; only the cavity is filled.  The URDF gives it as a mesh
(PyBullet's distances to it are exact to within +0.5 mm, see
:data:`BULLET_HULL_MARGIN`), with the concave shell as its visual.  The legs
and pelvis (``base_link``) and the chair are fixed; the torso, head and left
arm (links ``torso``, ``head``, ``LArm``) move with HipPitch only; the right
arm and the tool move.  Contacts that count, here, in :mod:`dgmp.world.collision`
and in :mod:`dgmp.world.sim`, are the link pairs of :data:`SELF_PAIRS` (the right
arm and tool against the body; not the upper arm against the torso, which
meet at the shoulder, nor the torso group against the legs, which meet at the
pelvis) and every moving link against the scene (:func:`env_links`; the towel
is soft and may touch the table).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dgmp import files

__all__ = [
    "JOINT_NAMES", "LOWER", "UPPER", "REST_Q", "HIP_HEIGHT", "LINK_NAMES",
    "Sphere", "Capsule", "Box", "Hull", "Tool", "TOOLS", "Kinematics", "BULLET_HULL_MARGIN",
    "fk", "chain_columns", "tool_points", "tool_points_jacobian", "solve_ik",
    "collision_spheres", "covering_spheres", "link_shapes", "write_urdf", "urdf_string", "urdf_meshes",
    "obj_text", "env_links", "axis_reach", "AXIS_REACH_SLACK",
    "MOVING_LINKS", "SELF_PAIRS", "FIXED_TO_TORSO", "SPOON_LENGTH", "TOWEL_RADIUS",
    "SpoonBowl", "SPOON_BOWL", "spoon_bowl_mesh", "spoon_mesh", "spoon_bowl_depth_at",
    "as_batch", "within_limits", "get_tool", "joint_table",
]

JOINT_NAMES = (
    "HipPitch", "RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw",
)
"""The six joints DGMP plans for (Sec. 4: one hip pitch and five right-arm joints)."""

LOWER = np.array([-1.53589, -2.08567, -1.32645, -2.08567, 0.0349066, -1.82387])
"""Lower joint limits, radians, shape (6,) (qibullet nao.urdf; HipPitch = RHipPitch)."""

UPPER = np.array([0.48398, 2.08567, 0.314159, 2.08567, 1.54462, 1.82387])
"""Upper joint limits, radians, shape (6,)."""

THIGH_LENGTH = 0.1       # nao.urdf RKneePitch origin (0, 0, -0.1)
TIBIA_LENGTH = 0.1029    # nao.urdf RAnklePitch origin (0, 0, -0.1029)
ANKLE_HEIGHT = 0.04511   # nao.urdf RLeg_effector_fixedjoint origin (0, 0, -0.04511)
HIP_HEIGHT = TIBIA_LENGTH + ANKLE_HEIGHT
"""Height of the HipPitch axis above the floor, metres (shins vertical, feet on the floor)."""
HIP_TO_TORSO = 0.085     # nao.urdf RHipYawPitch origin (0, -0.05, -0.085)
HIP_Y = 0.05             # lateral offset of each leg (same joint)

# Right arm values of qibullet's "Stand" posture (robot_posture.py).
_STAND_RIGHT_ARM = (1.44258487, -0.224456757, 1.20227683, 0.417271346, 0.099999994)
_STAND_LEFT_ARM = (1.4425844, 0.224456817, -1.20227683, -0.417271525, 0.0999999791)

REST_Q = np.array([0.0, _STAND_RIGHT_ARM[0], -0.40, *_STAND_RIGHT_ARM[2:]])
"""Seated rest pose, radians, shape (6,): torso upright, right arm hanging beside the body.

The arm values of qibullet's ``Stand`` posture with RShoulderRoll opened from
-0.224 to -0.40 rad, so that the spoon or towel clears the chair and the thigh
by about 2.5 cm.
"""

LINK_NAMES = (
    "hip", "torso", "RShoulder", "RBicep", "RElbow", "RForeArm", "r_wrist", "r_gripper", "tool",
)
"""Moving links, in chain order; :func:`fk` returns one frame per link.

``hip`` is the frame of the HipPitch joint (at the hip axis), ``torso`` the
Nao's torso frame 0.085 m above it, ``r_gripper`` the Nao's hand frame (the
hand point), ``tool`` the frame of the held tool (origin at the hand point).
"""

# ---------------------------------------------------------------------------
# Chain: (link, parent link index (-1 = world-fixed base_link), origin xyz in
# the parent frame, joint index into JOINT_NAMES or None for a fixed joint,
# joint axis).  All origins have zero rotation, as in nao.urdf; the tool mount
# rotation is added per tool.
_X, _Y, _Z = np.eye(3)
_CHAIN = (
    ("hip", -1, (0.0, 0.0, HIP_HEIGHT), 0, _Y),
    ("torso", 0, (0.0, 0.0, HIP_TO_TORSO), None, None),
    ("RShoulder", 1, (0.0, -0.098, 0.1), 1, _Y),       # nao.urdf RShoulderPitch
    ("RBicep", 2, (0.0, 0.0, 0.0), 2, _Z),             # nao.urdf RShoulderRoll
    ("RElbow", 3, (0.105, -0.015, 0.0), 3, _X),        # nao.urdf RElbowYaw
    ("RForeArm", 4, (0.0, 0.0, 0.0), 4, _Z),           # nao.urdf RElbowRoll
    ("r_wrist", 5, (0.05595, 0.0, 0.0), 5, _X),        # nao.urdf RWristYaw
    ("r_gripper", 6, (0.05775, 0.0, -0.01213), None, None),  # nao.urdf RHand
    ("tool", 7, (0.0, 0.0, 0.0), None, None),           # rotation: Tool.mount
)
_JOINT_LINK = tuple(i for i, c in enumerate(_CHAIN) if c[3] is not None)  # link of joint j
_JOINT_AXIS = np.array([_CHAIN[i][4] for i in _JOINT_LINK])               # (6, 3) local axes
_AXIS_INDEX = tuple(int(np.argmax(a)) for a in _JOINT_AXIS)               # 0=x, 1=y, 2=z

# Left arm, fixed in the torso frame (nao.urdf L* joints; rest = Stand posture).
_LEFT_CHAIN = (
    ("LShoulder", (0.0, 0.098, 0.1), _Y),
    ("LBicep", (0.0, 0.0, 0.0), _Z),
    ("LElbow", (0.105, 0.015, 0.0), _X),
    ("LForeArm", (0.0, 0.0, 0.0), _Z),
    ("l_wrist", (0.05595, 0.0, 0.0), _X),
)
_L_HAND_OFFSET = (0.05775, 0.0, -0.01231)  # nao.urdf LHand


# ---------------------------------------------------------------------------
# Primitive shapes (in a link frame).

@dataclass(frozen=True)
class Sphere:
    """A sphere in a link frame.

    Parameters
    ----------
    center : ndarray, shape (3,)
        Centre in the link frame, metres.
    radius : float
        Radius, metres.
    rgba : tuple of 4 float
        Colour used for the URDF visual.
    """

    center: np.ndarray
    radius: float
    rgba: tuple = (0.85, 0.85, 0.85, 1.0)


@dataclass(frozen=True)
class Capsule:
    """A capsule: all points within ``radius`` of the segment from ``a`` to ``b``.

    Parameters
    ----------
    a, b : ndarray, shape (3,)
        Segment end points in the link frame, metres.
    radius : float
        Radius, metres.
    rgba : tuple of 4 float
        Colour used for the URDF visual.
    """

    a: np.ndarray
    b: np.ndarray
    radius: float
    rgba: tuple = (0.85, 0.85, 0.85, 1.0)


@dataclass(frozen=True)
class Box:
    """An oriented box.

    Parameters
    ----------
    center : ndarray, shape (3,)
        Centre in the link frame, metres.
    half_extents : ndarray, shape (3,)
        Half side lengths along the box axes, metres.
    rotation : ndarray, shape (3, 3)
        Box axes in the link frame (columns); identity for an axis-aligned box.
    rgba : tuple of 4 float
        Colour used for the URDF visual.
    """

    center: np.ndarray
    half_extents: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    rgba: tuple = (0.85, 0.85, 0.85, 1.0)


@dataclass(frozen=True)
class Hull:
    """A convex polyhedron: the convex hull of ``vertices``.

    Parameters
    ----------
    vertices : ndarray, shape (V, 3)
        Points in the link frame, metres; the solid is their convex hull.
    rgba : tuple of 4 float
        Colour used for the URDF visual.
    name : str
        Stem of the mesh files the URDF refers to.
    visual : tuple of ndarray, optional
        (vertices (V', 3), faces (F, 3)) of the URDF visual mesh, when it is
        not the hull itself (the spoon's concave bowl).
    """

    vertices: np.ndarray
    rgba: tuple = (0.85, 0.85, 0.85, 1.0)
    name: str = "hull"
    visual: tuple | None = None


_WHITE = (0.92, 0.92, 0.90, 1.0)
_GREY = (0.45, 0.47, 0.50, 1.0)
_ORANGE = (1.0, 0.42, 0.04, 1.0)
_STEEL = (0.75, 0.77, 0.80, 1.0)
_TOWEL = (0.97, 0.97, 0.92, 1.0)


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix (3, 3) about a unit ``axis`` by ``angle`` radians (Rodrigues)."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def _left_arm_frames() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Poses (R, p) in the torso frame of the fixed left arm's links at its rest pose."""
    frames = {}
    rot, pos = np.eye(3), np.zeros(3)
    for (name, origin, axis), angle in zip(_LEFT_CHAIN, _STAND_LEFT_ARM):
        pos = pos + rot @ np.asarray(origin)
        rot = rot @ _rot(axis, angle)
        frames[name] = (rot, pos)
    rot, pos = frames["l_wrist"]
    frames["l_gripper"] = (rot, pos + rot @ np.asarray(_L_HAND_OFFSET))
    return frames


def _arm_shapes(side: int) -> dict[str, list]:
    """Capsules of one arm in its own link frames; ``side`` is -1 (right) or +1 (left)."""
    s = float(side)
    return {
        "Bicep": [Capsule(np.array([0.008, s * 0.002, 0.0]), np.array([0.097, s * 0.014, 0.0]),
                          0.027, _WHITE)],
        "ForeArm": [Capsule(np.array([0.0, 0.0, 0.0]), np.array([0.045, 0.0, 0.0]), 0.025, _WHITE)],
        "wrist": [Capsule(np.array([0.004, 0.0, -0.004]), np.array([0.064, 0.0, -0.014]),
                          0.023, _GREY)],
    }


def _torso_shapes() -> dict[str, list]:
    """Torso (with both shoulder joints), head and the fixed left arm, in the torso frame.

    The shoulder spheres are centred on the shoulder-pitch axes, so they do
    not move with the arm joints and belong to the torso.
    """
    torso = [
        # Two vertical capsules side by side: 0.15 m wide, 0.10 m deep.
        Capsule(np.array([-0.008, 0.024, -0.01]), np.array([-0.008, 0.024, 0.078]), 0.048, _WHITE),
        Capsule(np.array([-0.008, -0.024, -0.01]), np.array([-0.008, -0.024, 0.078]), 0.048, _WHITE),
        Sphere(np.array([0.0, -0.098, 0.1]), 0.030, _ORANGE),   # RShoulderPitch (nao.urdf)
        Sphere(np.array([0.0, 0.098, 0.1]), 0.030, _ORANGE),    # LShoulderPitch (nao.urdf)
    ]
    # HeadYaw joint at (0, 0, 0.1265) from the torso (nao.urdf); head centre above it.
    head = [Sphere(np.array([0.0, 0.0, 0.1265 + 0.058]), 0.062, _WHITE)]
    frames = _left_arm_frames()
    arm = _arm_shapes(+1)
    left = []
    for key, link in (("Bicep", "LBicep"), ("ForeArm", "LForeArm"), ("wrist", "l_wrist")):
        rot, pos = frames[link]
        left += [_transform_shape(shape, rot, pos) for shape in arm[key]]
    return {"torso": torso, "head": head, "LArm": left}


def _leg_shapes() -> list:
    """Pelvis, thighs, shins and feet of the seated legs, in the world (base_link) frame."""
    h = HIP_HEIGHT
    shapes: list = [Box(np.array([-0.012, 0.0, h + 0.005]), np.array([0.045, 0.072, 0.035]),
                        np.eye(3), _GREY)]
    for y in (HIP_Y, -HIP_Y):
        knee = np.array([THIGH_LENGTH, y, h])
        shapes += [
            Capsule(np.array([0.0, y, h]), knee, 0.037, _WHITE),                        # thigh
            Capsule(knee, knee - np.array([0.0, 0.0, TIBIA_LENGTH]), 0.033, _WHITE),    # shin
            Box(np.array([THIGH_LENGTH + 0.025, y, 0.018]), np.array([0.075, 0.042, 0.018]),
                np.eye(3), _WHITE),                                                    # foot
        ]
    return shapes


def _transform_shape(shape, rot: np.ndarray, pos: np.ndarray):
    """Express ``shape`` (in frame F) in frame G, given F's pose (rot, pos) in G."""
    if isinstance(shape, Sphere):
        return Sphere(rot @ shape.center + pos, shape.radius, shape.rgba)
    if isinstance(shape, Capsule):
        return Capsule(rot @ shape.a + pos, rot @ shape.b + pos, shape.radius, shape.rgba)
    return Box(rot @ shape.center + pos, shape.half_extents, rot @ shape.rotation, shape.rgba)


# ---------------------------------------------------------------------------
# Tools.

@dataclass(frozen=True)
class Tool:
    """A tool held rigidly in the right hand.

    Parameters
    ----------
    name : str
        ``"spoon"`` or ``"towel"``.
    mount : ndarray, shape (3, 3)
        Rotation of the tool frame in the hand frame ``r_gripper`` (the tool
        frame's origin is the hand point).
    points : ndarray, shape (P, 3)
        Tracked points in the tool frame, metres.
    point_names : tuple of str
        Names of the tracked points.
    shapes : tuple
        Collision and visual primitives in the tool frame.
    touches_table : bool
        True for the towel: its contact with the table top is allowed.
    """

    name: str
    mount: np.ndarray
    points: np.ndarray
    point_names: tuple
    shapes: tuple
    touches_table: bool = False


def _frame_from_axes(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Right-handed rotation with first column along ``x`` and third close to ``z``."""
    x = np.asarray(x, float) / np.linalg.norm(x)
    y = np.cross(z, x)
    y /= np.linalg.norm(y)
    return np.column_stack([x, y, np.cross(x, y)])


SPOON_LENGTH = 0.108   # hand point to tip, metres
# Spoon: a handle, a neck and a thin ellipsoidal-cap bowl.  Tool frame: origin
# at the hand point, x along the handle toward the tip, z the bowl's up normal
# (normal to the rim plane).  The tip is the bowl's outer front end at the
# height of the bowl's deepest inner point, so the spoon is level (rim plane
# horizontal) when the hand point and the tip are at the same height and the
# spoon is not rolled.

@dataclass(frozen=True)
class SpoonBowl:
    """The spoon's bowl, a thin ellipsoidal-cap shell, in the tool frame.

    Attributes
    ----------
    center : ndarray, shape (3,)
        Centre of the inner rim ellipse, tool frame, metres.  The rim plane is
        normal to tool z and the cavity opens toward +z.
    semi_axes : tuple of float
        (a, b): semi-axes of the inner rim ellipse along tool x and y, metres.
    depth : float
        Rim plane to the deepest inside point, metres.
    thickness : float
        Shell thickness at the bottom (along tool z), metres.
    """

    center: np.ndarray
    semi_axes: tuple
    depth: float
    thickness: float


# The inner surface is the lower part of an ellipsoid with vertical semi-axis
# C = 2 * depth, cut by the rim plane; its horizontal semi-axes are the rim's
# divided by s = sqrt(1 - (1 - depth / C)^2) (= sqrt(3)/2).  Across the width
# the wall meets the rim at about 62 degrees from horizontal, along the length
# at about 50 degrees (a circular arc through the rim and the bottom gives 63
# and 44).  The outer surface is the ellipsoid with every semi-axis longer by
# the thickness, same centre; it reaches the rim plane on a wider ellipse, and
# a flat annulus joins the two rims.  The bowl's outer front end is the tip
# (x = SPOON_LENGTH), its deepest inner point is at z = 0 (the tip's height),
# its rim plane at z = depth.
_BOWL_A, _BOWL_B, _BOWL_DEPTH, _BOWL_T = 0.020, 0.013, 0.008, 0.001
_BOWL_C = 2.0 * _BOWL_DEPTH
_bowl_s = np.sqrt(1.0 - (1.0 - _BOWL_DEPTH / _BOWL_C) ** 2)
_BOWL_AXES_IN = np.array([_BOWL_A / _bowl_s, _BOWL_B / _bowl_s, _BOWL_C])
_BOWL_AXES_OUT = _BOWL_AXES_IN + _BOWL_T
_bowl_s_out = np.sqrt(1.0 - ((_BOWL_C - _BOWL_DEPTH) / _BOWL_AXES_OUT[2]) ** 2)
_BOWL_RIM_OUT = _BOWL_AXES_OUT[:2] * _bowl_s_out          # outer rim semi-axes
_BOWL_CENTER = np.array([SPOON_LENGTH - _BOWL_RIM_OUT[0], 0.0, _BOWL_DEPTH])
_BOWL_ELLIPSOID_CENTER = np.array([_BOWL_CENTER[0], 0.0, _BOWL_C])

# Handle and neck (boxes): the flat handle from the fist (3 mm thick, 8 mm
# wide, ending under the bowl's back rim) and a neck rising 24 degrees from it
# to the rim.
_NECK_P0, _NECK_P1 = np.array([0.056, 0.0, 0.0015]), np.array([0.0675, 0.0, 0.0065])
_neck_dir = (_NECK_P1 - _NECK_P0) / np.linalg.norm(_NECK_P1 - _NECK_P0)
_NECK_ROT = np.column_stack([_neck_dir, _Y, np.cross(_neck_dir, _Y)])
_SPOON_HANDLE_SHAPES = (
    Box(np.array([0.026, 0.0, 0.0015]), np.array([0.040, 0.004, 0.0015]), np.eye(3), _STEEL),
    Box(0.5 * (_NECK_P0 + _NECK_P1), np.array([0.5 * np.linalg.norm(_NECK_P1 - _NECK_P0), 0.004, 0.0015]),
        _NECK_ROT, _STEEL),
)

SPOON_BOWL = SpoonBowl(_BOWL_CENTER, (_BOWL_A, _BOWL_B), _BOWL_DEPTH, _BOWL_T)
"""The spoon's bowl (:class:`SpoonBowl`): rim 4.0 x 2.6 cm, 8 mm deep, 1 mm thick."""


def spoon_bowl_depth_at(xy) -> np.ndarray:
    """Height of the bowl's inner (upper) surface above tool points (x, y).

    Parameters
    ----------
    xy : array_like, shape (..., 2)
        Tool-frame (x, y) points, metres.

    Returns
    -------
    ndarray, shape (...)
        Tool z of the inner surface, metres (0 at the deepest point,
        ``SPOON_BOWL.depth`` on the rim); NaN outside the rim ellipse.  A point
        (x, y, z) is in the bowl when ``depth_at(x, y) <= z <= SPOON_BOWL.depth``.
    """
    xy = np.asarray(xy, float)
    if xy.ndim < 1 or xy.shape[-1] != 2:
        raise ValueError(f"xy: expected shape (..., 2), got {xy.shape}")
    u = (xy[..., 0] - _BOWL_CENTER[0]) / _BOWL_A
    v = xy[..., 1] / _BOWL_B
    inside = u * u + v * v <= 1.0
    rho2 = (((xy[..., 0] - _BOWL_CENTER[0]) / _BOWL_AXES_IN[0]) ** 2
            + (xy[..., 1] / _BOWL_AXES_IN[1]) ** 2)
    z = _BOWL_C - _BOWL_C * np.sqrt(np.clip(1.0 - rho2, 0.0, None))
    return np.where(inside, z, np.nan)


def _cap_surface(axes: np.ndarray, rim: np.ndarray, n_rings: int, n_seg: int) -> np.ndarray:
    """Vertices of an ellipsoid's lower cap below the rim plane: centre, then rings.

    Ring k (1..n_rings) lies on the normalised rim radius sin(k/n_rings * pi/2),
    the last one on the rim; shape (1 + n_rings * n_seg, 3), tool frame.
    """
    phi = np.linspace(0.0, 2.0 * np.pi, n_seg, endpoint=False)
    rho = np.sin(0.5 * np.pi * np.arange(1, n_rings + 1) / n_rings)
    x = rim[0] * rho[:, None] * np.cos(phi)
    y = rim[1] * rho[:, None] * np.sin(phi)
    z = _BOWL_C - axes[2] * np.sqrt(np.clip(1.0 - (x / axes[0]) ** 2 - (y / axes[1]) ** 2, 0.0, None))
    z[-1] = _BOWL_DEPTH                                  # the rim exactly in its plane
    ring = np.stack([x + _BOWL_CENTER[0], y, z], axis=-1).reshape(-1, 3)
    bottom = np.array([[_BOWL_CENTER[0], 0.0, _BOWL_C - axes[2]]])
    return np.vstack([bottom, ring])


def _cap_faces(offset: int, n_rings: int, n_seg: int, flip: bool) -> np.ndarray:
    """Triangles of :func:`_cap_surface`'s vertices (a fan, then quads between rings)."""
    j = np.arange(n_seg)
    jn = (j + 1) % n_seg
    faces = [np.column_stack([np.zeros(n_seg, int), 1 + j, 1 + jn])]
    for k in range(n_rings - 1):
        a, b = 1 + k * n_seg, 1 + (k + 1) * n_seg
        faces += [np.column_stack([a + j, b + j, b + jn]), np.column_stack([a + j, b + jn, a + jn])]
    f = np.vstack(faces) + offset
    return f[:, ::-1] if flip else f


@functools.lru_cache(maxsize=None)
def _bowl_mesh_data(n_rings: int = 16, n_seg: int = 64) -> tuple[np.ndarray, np.ndarray]:
    inner = _cap_surface(_BOWL_AXES_IN, np.array([_BOWL_A, _BOWL_B]), n_rings, n_seg)
    outer = _cap_surface(_BOWL_AXES_OUT, _BOWL_RIM_OUT, n_rings, n_seg)
    n = len(inner)
    j = np.arange(n_seg)
    jn = (j + 1) % n_seg
    ri, ro = 1 + (n_rings - 1) * n_seg, n + 1 + (n_rings - 1) * n_seg
    rim = np.vstack([np.column_stack([ri + j, ro + j, ro + jn]), np.column_stack([ri + j, ro + jn, ri + jn])])
    # Inner surface seen from the cavity (+z) counter-clockwise, outer from below.
    faces = np.vstack([_cap_faces(0, n_rings, n_seg, flip=False), _cap_faces(n, n_rings, n_seg, flip=True),
                       rim])
    return np.vstack([inner, outer]), faces


def spoon_bowl_mesh():
    """The bowl's shell as a closed triangle mesh, tool frame, metres.

    Returns
    -------
    trimesh.Trimesh
        Watertight shell between the inner and outer ellipsoidal caps, closed
        by the flat rim annulus; its vertices lie on the exact surfaces.
    """
    import trimesh

    vertices, faces = _bowl_mesh_data()
    return trimesh.Trimesh(vertices.copy(), faces.copy(), process=True)


def spoon_mesh():
    """The whole spoon (handle, neck, bowl) as one triangle mesh, tool frame, metres.

    Returns
    -------
    trimesh.Trimesh
        The handle and neck boxes and :func:`spoon_bowl_mesh`, concatenated
        (each part closed; the parts overlap where they join).
    """
    import trimesh

    parts = []
    for box in _SPOON_HANDLE_SHAPES:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = box.rotation, box.center
        parts.append(trimesh.creation.box(extents=2.0 * np.asarray(box.half_extents), transform=T))
    return trimesh.util.concatenate(parts + [spoon_bowl_mesh()])


def _bowl_outer_vertices() -> np.ndarray:
    """Vertices of the bowl's outer cap and outer rim (their hull is the bowl's convex hull)."""
    vertices, _ = _bowl_mesh_data()
    return vertices[len(vertices) // 2:]


# Collision and visual shapes in the tool frame: the handle and neck boxes and
# the bowl's convex hull (the outer cap closed by the rim plane; its visual is
# the concave shell).  The hull is what PyBullet sees (see write_urdf): exact
# outside, filled inside the cavity; the fast checker's spheres contain it.
_SPOON_SHAPES = _SPOON_HANDLE_SHAPES + (
    Hull(_bowl_outer_vertices(), _STEEL, "spoon_bowl", _bowl_mesh_data()),
)

# Mount: the handle leaves the fist 30 degrees off the forearm axis (hand x),
# tilted toward the hand's -y/-z side; the bowl opens toward the hand's +y/+z
# side.  Then a level spoon over the table is held with the forearm raised
# about 30 degrees and the elbow low, the tip dips into the bowl with the
# forearm near horizontal, and turning the wrist (RWristYaw, about the forearm
# axis) rolls the bowl to pour.  tests/test_scene.py checks all three by
# inverse kinematics.
SPOON_TILT = np.radians(30.0)
_tilt_dir = -np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)
SPOON_HANDLE_IN_HAND = np.cos(SPOON_TILT) * _X + np.sin(SPOON_TILT) * _tilt_dir
"""Unit handle direction (hand point toward tip) in the hand frame r_gripper."""
SPOON_NORMAL_IN_HAND = np.sin(SPOON_TILT) * _X - np.cos(SPOON_TILT) * _tilt_dir
"""Unit normal of the bowl's rim plane (pointing out of the cavity) in the hand frame."""

# Towel: a clump (sphere) under the palm; the tracked point is its bottom.
# The Nao's hand frame has the palm toward -z (the hand point sits 12 mm below
# the wrist axis), so the towel hangs along -z of the hand frame.
TOWEL_RADIUS = 0.022
_TOWEL_CENTER = np.array([0.0, 0.0, -0.030])

TOOLS = {
    "spoon": Tool(
        "spoon", _frame_from_axes(SPOON_HANDLE_IN_HAND, SPOON_NORMAL_IN_HAND),
        np.array([[0.0, 0.0, 0.0], [SPOON_LENGTH, 0.0, 0.0]]), ("hand", "tip"), _SPOON_SHAPES),
    "towel": Tool(
        "towel", np.eye(3),
        np.array([_TOWEL_CENTER - [0.0, 0.0, TOWEL_RADIUS]]), ("towel",),
        (Sphere(_TOWEL_CENTER, TOWEL_RADIUS, _TOWEL),), touches_table=True),
}
"""The two tools: ``"spoon"`` (P = 2: hand point, spoon tip) and ``"towel"`` (P = 1)."""


def get_tool(tool) -> Tool:
    """Return the :class:`Tool` for a name or a Tool."""
    if isinstance(tool, Tool):
        return tool
    if tool not in TOOLS:
        raise ValueError(f"tool: expected one of {sorted(TOOLS)}, got {tool!r}")
    return TOOLS[tool]


def link_shapes(tool="spoon") -> dict[str, list]:
    """Collision/visual primitives of every link that has any, in that link's frame.

    Parameters
    ----------
    tool : str or Tool
        The held tool.

    Returns
    -------
    dict
        Keys ``base_link`` (fixed legs and pelvis, world frame), ``torso``,
        ``head`` and ``LArm`` (all three in the torso frame: head and left arm
        are fixed to the torso), ``RBicep``, ``RForeArm``, ``r_wrist`` and
        ``tool``, each a list of :class:`Sphere`, :class:`Capsule` and
        :class:`Box`.
    """
    arm = _arm_shapes(-1)
    return {
        "base_link": _leg_shapes(),
        **_torso_shapes(),
        "RBicep": arm["Bicep"],
        "RForeArm": arm["ForeArm"],
        "r_wrist": arm["wrist"],
        "tool": list(get_tool(tool).shapes),
    }


FIXED_TO_TORSO = ("head", "LArm")
"""Links rigidly attached to the torso (frames equal to the torso frame)."""

MOVING_LINKS = ("torso", "head", "LArm", "RBicep", "RForeArm", "r_wrist", "tool")
"""Links with collision geometry that move (with HipPitch and the arm)."""

SELF_PAIRS = tuple(
    [(a, b) for a in ("RForeArm", "r_wrist", "tool") for b in ("base_link", "torso", "head", "LArm")]
    + [("RBicep", b) for b in ("base_link", "head", "LArm")]
    + [("tool", "RBicep")]
)
"""Self-collision link pairs that count: the right arm and tool against the body.

Not counted: neighbours along the arm, the upper arm against the torso (they
meet at the shoulder), and the torso group against the legs (they meet at the
pelvis; the Nao's hip limits keep them apart).
"""


def env_links(tool="spoon") -> dict[str, tuple[str, ...]]:
    """Moving links checked against each kind of scene object.

    Parameters
    ----------
    tool : str or Tool
        The held tool; the towel may touch the table.

    Returns
    -------
    dict
        ``{"table": links, "other": links}``: ``other`` covers the floor,
        chair, bowl, cup and obstacles.
    """
    tool = get_tool(tool)
    table = tuple(l for l in MOVING_LINKS if not (l == "tool" and tool.touches_table))
    return {"table": table, "other": MOVING_LINKS}


# ---------------------------------------------------------------------------
# Batched kinematics.

def as_batch(Q) -> np.ndarray:
    """Return configurations as a float array of shape (N, 6).

    Parameters
    ----------
    Q : array_like, shape (6,) or (N, 6)
        Joint angles, radians.

    Raises
    ------
    ValueError
        If the last axis is not of length 6 or values are not finite.
    """
    Q = np.asarray(Q, dtype=float)
    if Q.ndim == 1:
        Q = Q[None, :]
    if Q.ndim != 2 or Q.shape[1] != len(JOINT_NAMES):
        raise ValueError(f"Q: expected shape (6,) or (N, 6), got {Q.shape}")
    if not np.all(np.isfinite(Q)):
        raise ValueError("Q: contains NaN or infinite values")
    return Q


def joint_table() -> dict[str, list]:
    """The six joints as table columns (for display).

    Returns
    -------
    dict
        ``joint``, ``parent link``, ``offset (m)`` (joint origin in the parent
        frame), ``axis``, ``lower (rad)``, ``upper (rad)``, ``lower (deg)``,
        ``upper (deg)``, one entry per joint of :data:`JOINT_NAMES`.
    """
    rows = {k: [] for k in ("joint", "parent link", "offset (m)", "axis", "lower (rad)", "upper (rad)",
                            "lower (deg)", "upper (deg)")}
    for j, name in enumerate(JOINT_NAMES):
        link = _CHAIN[_JOINT_LINK[j]]
        parent = "base_link" if link[1] < 0 else LINK_NAMES[link[1]]
        rows["joint"].append(name)
        rows["parent link"].append(parent)
        rows["offset (m)"].append(tuple(float(v) for v in link[2]))
        rows["axis"].append("xyz"[_AXIS_INDEX[j]])
        rows["lower (rad)"].append(float(LOWER[j]))
        rows["upper (rad)"].append(float(UPPER[j]))
        rows["lower (deg)"].append(round(float(np.degrees(LOWER[j])), 1))
        rows["upper (deg)"].append(round(float(np.degrees(UPPER[j])), 1))
    return rows


def within_limits(Q, tol: float = 1e-9) -> np.ndarray:
    """Whether each configuration lies within the joint limits.

    Parameters
    ----------
    Q : array_like, shape (N, 6) or (6,)
        Joint angles, radians.
    tol : float
        Allowed excess, radians.

    Returns
    -------
    ndarray of bool, shape (N,)
    """
    Q = as_batch(Q)
    return np.all((Q >= LOWER - tol) & (Q <= UPPER + tol), axis=1)


_PLANE = ((1, 2), (2, 0), (0, 1))   # the pair of axes a rotation about x, y, z mixes


def chain_columns(Q: np.ndarray, mount: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Link frames in structure-of-arrays form, for speed.

    Parameters
    ----------
    Q : ndarray, shape (N, 6)
        Joint angles, radians.
    mount : ndarray, shape (3, 3)
        Tool mount rotation in the hand frame.

    Returns
    -------
    list of (C, p), one per link of :data:`LINK_NAMES`
        ``C`` of shape (3, 3, N): ``C[j]`` is the j-th column (x, y or z axis
        of the link frame) as a (3, N) array; ``p`` of shape (3, N) the
        origin; both in the world frame.
    """
    n = Q.shape[0]
    cos, sin = np.cos(Q).T, np.sin(Q).T                  # (6, N)
    out = []
    for _, parent, origin, joint, _ in _CHAIN:
        if parent < 0:
            C = np.zeros((3, 3, n))
            C[0, 0] = C[1, 1] = C[2, 2] = 1.0
            p = np.zeros((3, n))
        else:
            C, p = out[parent]
            C = C.copy()
        p = p + sum(C[j] * origin[j] for j in range(3) if origin[j] != 0.0) if any(origin) else p.copy()
        if joint is not None:
            i, k = _PLANE[_AXIS_INDEX[joint]]
            c, s = cos[joint], sin[joint]
            ci, ck = C[i], C[k]
            C[i], C[k] = ci * c + ck * s, ck * c - ci * s
        out.append((C, p))
    C, p = out[-1]
    out[-1] = (np.stack([sum(C[i] * mount[i, j] for i in range(3)) for j in range(3)]), p)
    return out


@dataclass(frozen=True)
class Kinematics:
    """Result of :func:`fk`.

    Attributes
    ----------
    frames : ndarray, shape (N, L, 4, 4)
        Link-to-world transforms of :data:`LINK_NAMES` (L = 9).
    points : ndarray, shape (N, P, 3)
        The tool's tracked points in the world frame, metres.
    """

    frames: np.ndarray
    points: np.ndarray

    def frame(self, name: str) -> np.ndarray:
        """Link-to-world transforms (N, 4, 4) of the link ``name``."""
        return self.frames[:, LINK_NAMES.index(name)]


def fk(Q, tool="spoon") -> Kinematics:
    """Batched forward kinematics of the seated robot.

    Parameters
    ----------
    Q : array_like, shape (N, 6) or (6,)
        Joint angles, radians, in the order of :data:`JOINT_NAMES`.
    tool : str or Tool
        The held tool (sets the ``tool`` frame and the tracked points).

    Returns
    -------
    Kinematics
        ``frames`` (N, 9, 4, 4) link-to-world transforms and ``points``
        (N, P, 3) tracked tool points in the world frame.
    """
    Q = as_batch(Q)
    tool = get_tool(tool)
    n = Q.shape[0]
    cols = chain_columns(Q, tool.mount)
    frames = np.zeros((n, len(cols), 4, 4))
    frames[:, :, 3, 3] = 1.0
    for i, (C, p) in enumerate(cols):
        frames[:, i, :3, :3] = C.transpose(2, 1, 0)
        frames[:, i, :3, 3] = p.T
    C, p = cols[-1]
    # points[n, k, i] = sum_j C[j, i, n] * points_tool[k, j] + p[i, n]
    points = np.einsum("jin,kj->nki", C, tool.points) + p.T[:, None, :]
    return Kinematics(frames, points)


@functools.lru_cache(maxsize=None)
def point_chain() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The walk from the hand frame to the base, as arrays (:func:`tool_points`, and the compiled
    cost of :mod:`dgmp.fast.cost`).

    A point v fixed in link L is ``origin_L + Rot(q_joint(L)) v`` in L's parent frame; the
    rotation about the joint's x, y or z axis mixes two coordinates.

    Returns
    -------
    joint : ndarray of int64, shape (S,)
        Joint index of each step (into :data:`JOINT_NAMES`), -1 for a fixed link.
    plane : ndarray of int64, shape (S, 2)
        The two coordinates (i, k) the joint's rotation mixes:
        ``v_i, v_k <- c v_i - s v_k, s v_i + c v_k``.
    origin : ndarray, shape (S, 3)
        The link origin in its parent frame, added after the rotation, metres.

    Computed once; the arrays are read-only.
    """
    parent, origin, joint, plane = frame_chain()
    walk = _walk_links()
    out = (joint[walk], plane[walk], origin[walk])
    for a in out:
        a.setflags(write=False)                           # cached: shared by every caller
    return out


def _walk_links() -> list[int]:
    """Links of :func:`point_chain`'s walk, from the hand to the base (indices of LINK_NAMES)."""
    parent = [c[1] for c in _CHAIN]
    walk, link = [], LINK_NAMES.index("r_gripper")
    while link >= 0:
        walk.append(link)
        link = parent[link]
    return walk


def walk_steps(frame: str = "world") -> int:
    """How many steps of :func:`point_chain`'s walk bring a hand-frame point into ``frame``.

    After the step of link L a walked point is in the frame of L's parent; the whole walk
    (``"world"``) ends in the world frame.

    Parameters
    ----------
    frame : str
        ``"world"`` or a link of the walk above the hand: ``"torso"``, ``"hip"``,
        ``"RShoulder"``, ... (:data:`LINK_NAMES`).

    Returns
    -------
    int
        The number of steps S_f; the point is in ``frame`` after steps 0 .. S_f - 1.
    """
    walk = _walk_links()
    if frame == "world":
        return len(walk)
    if frame not in LINK_NAMES or LINK_NAMES.index(frame) not in walk[1:]:
        raise ValueError(f"frame: expected 'world' or one of "
                         f"{[LINK_NAMES[k] for k in walk[1:]]}, got {frame!r}")
    parent = [c[1] for c in _CHAIN]
    return next(s + 1 for s, link in enumerate(walk) if parent[link] == LINK_NAMES.index(frame))


@functools.lru_cache(maxsize=None)
def frame_chain() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The chain of :func:`chain_columns` as arrays (the compiled link frames of
    :mod:`dgmp.fast.collide`), one row per link of :data:`LINK_NAMES`.

    Returns
    -------
    parent : ndarray of int64, shape (L,)
        Index of the parent link, -1 for the base.
    origin : ndarray, shape (L, 3)
        The link origin in its parent frame, metres.
    joint : ndarray of int64, shape (L,)
        Joint index (into :data:`JOINT_NAMES`), -1 for a fixed link.
    plane : ndarray of int64, shape (L, 2)
        The two frame columns (i, k) the joint's rotation mixes:
        ``C_i, C_k <- c C_i + s C_k, c C_k - s C_i``.

    Computed once; the arrays are read-only.
    """
    out = (np.array([c[1] for c in _CHAIN], dtype=np.int64),
           np.array([c[2] for c in _CHAIN], dtype=float),
           np.array([-1 if c[3] is None else c[3] for c in _CHAIN], dtype=np.int64),
           np.array([_PLANE[_AXIS_INDEX[c[3]]] if c[3] is not None else (0, 0) for c in _CHAIN],
                    dtype=np.int64))
    for a in out:
        a.setflags(write=False)
    return out


def _points_in_world(Q: np.ndarray, local: np.ndarray, steps: int | None = None) -> np.ndarray:
    """World positions of points fixed in the ``r_gripper`` (hand) frame, without link frames.

    The chain is walked backward from the hand to the base: a point v in a link frame is
    ``origin + Rot(q_j) v`` in its parent frame, where the rotation about the joint's x, y or
    z axis mixes two coordinates.  That is 6 planar rotations and a few constant offsets per
    point, against the 9 full 3 x 3 frame products of :func:`fk`.

    Parameters
    ----------
    Q : ndarray, shape (N, 6)
        Joint angles, radians.
    local : ndarray, shape (P, 3)
        Points in the ``r_gripper`` frame, metres.
    steps : int, optional
        Stop after this many steps of the walk (:func:`walk_steps`): the points in that link's
        frame; default the whole walk, the world frame.

    Returns
    -------
    ndarray, shape (N, P, 3)
        World positions, metres.
    """
    cos, sin = np.cos(Q.T), np.sin(Q.T)                   # (6, N)
    v = [local[:, a, None] for a in range(3)]             # coordinates, each (P, 1) then (P, N)
    for joint, (i, k), origin in list(zip(*point_chain()))[:steps]:
        if joint >= 0:                                    # v <- Rot(q_joint) v
            c, s = cos[joint], sin[joint]
            v[i], v[k] = c * v[i] - s * v[k], s * v[i] + c * v[k]
        for a in range(3):                                # v <- origin + v
            if origin[a] != 0.0:
                v[a] = v[a] + origin[a]
    out = np.empty((Q.shape[0], local.shape[0], 3))
    for a in range(3):
        out[:, :, a] = np.broadcast_to(v[a], (local.shape[0], Q.shape[0])).T
    return out


def tool_points(Q, tool="spoon", frame: str = "world") -> np.ndarray:
    """Tracked tool points in the world frame, or in the frame of a link (e.g. the torso).

    Computed without building link frames (:func:`_points_in_world`); equal to
    ``fk(Q, tool).points`` to rounding (``tests/test_robot.py``).

    Parameters
    ----------
    Q : array_like, shape (N, 6) or (6,)
        Joint angles, radians.
    tool : str or Tool
        ``"spoon"`` (hand point, spoon tip) or ``"towel"`` (towel bottom).
    frame : str
        ``"world"``, or a link between the base and the hand (:func:`walk_steps`): the points
        in that link's frame, ``R_Lᵀ (x - o_L)``.

    Returns
    -------
    ndarray, shape (N, P, 3)
        Positions, metres.
    """
    Q = as_batch(Q)
    tool = get_tool(tool)
    return _points_in_world(Q, tool.points @ tool.mount.T, walk_steps(frame))  # tool -> hand frame


def _joint_axes(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World joint axes (N, 6, 3) and joint positions (N, 6, 3) from link frames."""
    links = np.asarray(_JOINT_LINK)
    F = frames[:, links]                               # (N, 6, 4, 4)
    axes = np.einsum("njab,jb->nja", F[:, :, :3, :3], _JOINT_AXIS)
    return axes, F[:, :, :3, 3]


def tool_points_jacobian(Q, tool="spoon", frame: str = "world") -> np.ndarray:
    """Analytic Jacobian of the tracked tool points with respect to the joints.

    For revolute joint j with world axis a_j through o_j, a point p moves as
    dp/dq_j = a_j x (p - o_j); every tracked point is downstream of all six
    joints.  Axes and joint positions come straight from :func:`chain_columns`
    (no 4 x 4 frames).  In a link's frame (``frame``, see :func:`tool_points`) the
    rows are ``R_Lᵀ dp/dq_j`` for the joints between that link and the hand and zero
    for the joints nearer the base, which move the points and the frame alike.

    Parameters
    ----------
    Q : array_like, shape (N, 6) or (6,)
        Joint angles, radians.
    tool : str or Tool
        The held tool.
    frame : str
        ``"world"`` or a link of :func:`walk_steps`.

    Returns
    -------
    ndarray, shape (N, 3P, 6)
        Rows ordered point by point (x, y, z of point 0, then point 1, ...),
        metres per radian.
    """
    Q = as_batch(Q)
    tool = get_tool(tool)
    cols = chain_columns(Q, tool.mount)
    C, p = cols[-1]
    pts = np.einsum("jin,kj->kin", C, tool.points) + p[None]       # (P, 3, N) world
    n, P = Q.shape[0], len(tool.points)
    J = np.empty((n, P, 3, len(JOINT_NAMES)))
    for j, link in enumerate(_JOINT_LINK):
        Cl, o = cols[link]
        a = Cl[_AXIS_INDEX[j]]                                        # world axis a_j, (3, N)
        lever = pts - o[None]                                         # p - o_j, (P, 3, N)
        J[:, :, 0, j] = (a[1] * lever[:, 2] - a[2] * lever[:, 1]).T   # a_j x (p - o_j)
        J[:, :, 1, j] = (a[2] * lever[:, 0] - a[0] * lever[:, 2]).T
        J[:, :, 2, j] = (a[0] * lever[:, 1] - a[1] * lever[:, 0]).T
    if frame != "world":
        walk_steps(frame)                                              # checks the name
        L = LINK_NAMES.index(frame)
        Cf = cols[L][0]                                               # the frame's axes (3, 3, N)
        J = np.einsum("ain,npik->npak", Cf, J)                        # R_Lᵀ dp/dq
        ancestors, link = set(), L
        while link >= 0:
            ancestors.add(link)
            link = _CHAIN[link][1]
        J[..., [j for j, link in enumerate(_JOINT_LINK) if link in ancestors]] = 0.0
    return J.reshape(n, 3 * P, len(JOINT_NAMES))


def solve_ik(targets, tool="spoon", q0=None, *, up=None, up_weight: float = 0.05,
             weights=None, iters: int = 200, damping: float = 1e-3, tol: float = 1e-5,
             rest_weight: float = 0.0, q_rest=None, polish: int = 30):
    """Batched damped-least-squares inverse kinematics for the tracked points.

    Minimises sum_k w_k |p_k(q) - target_k|^2 (+ up_weight^2 |z_tool(q) - up|^2
    when ``up`` is given) inside the joint limits, by Levenberg-Marquardt steps
    projected onto the limits.  ``rest_weight`` adds a small pull toward
    ``q_rest`` so that the redundant hip/elbow settle on natural postures; the
    pull is then dropped for ``polish`` more iterations so that the targets
    are met exactly (the minimal-norm steps keep the chosen posture).

    Parameters
    ----------
    targets : array_like, shape (N, P, 3) or (P, 3)
        Target positions of the tracked points, metres.
    tool : str or Tool
        The held tool.
    q0 : array_like, shape (N, 6) or (6,), optional
        Initial configurations (default :data:`REST_Q`).
    up : array_like, shape (N, 3) or (3,), optional
        Desired world direction of the tool's z axis (bowl normal / palm up).
    up_weight : float
        Weight of the ``up`` residual, metres per unit vector difference.
    weights : array_like, shape (P,), optional
        Per-point weights (default 1).
    iters : int
        Maximum iterations.
    damping : float
        Levenberg-Marquardt damping, metres squared.
    tol : float
        Stop when every residual norm is below ``tol`` metres.
    rest_weight : float or array_like, shape (6,)
        Weight of the residual q - q_rest, metres per radian (per joint when
        an array).
    q_rest : array_like, shape (6,), optional
        Posture the rest term pulls toward (default :data:`REST_Q`).
    polish : int
        Iterations without the rest term at the end (when it is used).

    Returns
    -------
    Q : ndarray, shape (N, 6)
        Solutions within the joint limits, radians.
    error : ndarray, shape (N,)
        Largest distance of a tracked point from its target, metres.
    """
    tool = get_tool(tool)
    targets = np.asarray(targets, float)
    if targets.ndim == 2:
        targets = targets[None]
    n, p = targets.shape[0], targets.shape[1]
    if p != len(tool.points):
        raise ValueError(f"targets: tool {tool.name!r} has {len(tool.points)} points, got {p}")
    Q = as_batch(REST_Q if q0 is None else q0).copy()
    if Q.shape[0] == 1 and n > 1:
        Q = np.repeat(Q, n, axis=0)
    Q = np.clip(Q, LOWER, UPPER)
    w = np.ones(p) if weights is None else np.asarray(weights, float)
    w3 = np.repeat(np.sqrt(w), 3)
    q_rest = REST_Q if q_rest is None else np.asarray(q_rest, float)
    rest_w = np.broadcast_to(np.asarray(rest_weight, float), (6,))
    up_t = None if up is None else np.broadcast_to(np.asarray(up, float), (n, 3))
    use_rest = bool(np.any(rest_w > 0))
    for it in range(iters + (polish if use_rest else 0)):
        kin = fk(Q, tool)
        res = (kin.points - targets).reshape(n, 3 * p) * w3
        J = tool_points_jacobian(Q, tool) * w3[None, :, None]
        if up_t is not None:
            z = kin.frames[:, -1, :3, 2]
            axes, _ = _joint_axes(kin.frames)
            Jz = np.cross(axes, z[:, None, :]).transpose(0, 2, 1)        # (N, 3, 6)
            res = np.concatenate([res, up_weight * (z - up_t)], axis=1)
            J = np.concatenate([J, up_weight * Jz], axis=1)
        if use_rest and it < iters:
            res = np.concatenate([res, rest_w * (Q - q_rest)], axis=1)
            J = np.concatenate([J, np.broadcast_to(np.diag(rest_w), (n, 6, 6))], axis=1)
        elif not use_rest:
            point_err = np.linalg.norm((kin.points - targets), axis=2).max(axis=1)
            if np.all(point_err < tol):
                break
        JtJ = J.transpose(0, 2, 1) @ J + damping * np.eye(6)
        step = np.linalg.solve(JtJ, -(J.transpose(0, 2, 1) @ res[:, :, None]))[:, :, 0]
        Q = np.clip(Q + step, LOWER, UPPER)
    err = np.linalg.norm(tool_points(Q, tool) - targets, axis=2).max(axis=1)
    return Q, err


# ---------------------------------------------------------------------------
# Covering spheres for the fast checker.

def _cover_capsule(c: Capsule, overshoot: float) -> tuple[np.ndarray, np.ndarray]:
    """Spheres covering a capsule: radius r + overshoot, centres on the segment.

    Centres spaced s = 2 sqrt(R^2 - r^2) apart cover every point within r of
    the segment (a point at lateral distance <= r and axial offset <= s/2 from
    a centre is within R of it).
    """
    R = c.radius + overshoot
    spacing = 2.0 * np.sqrt(R * R - c.radius * c.radius)
    length = np.linalg.norm(c.b - c.a)
    k = max(int(np.ceil(length / spacing)), 1) + 1
    t = np.linspace(0.0, 1.0, k)[:, None]
    return c.a + t * (c.b - c.a), np.full(k, R)


def _cover_box(b: Box, counts: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Spheres circumscribing a grid of ``counts`` cells that tile a box."""
    cells = [(np.arange(k) + 0.5) / k * 2.0 - 1.0 for k in counts]
    grid = np.stack(np.meshgrid(*cells, indexing="ij"), axis=-1).reshape(-1, 3)
    local = grid * b.half_extents
    R = np.linalg.norm(b.half_extents / np.asarray(counts))
    return local @ b.rotation.T + b.center, np.full(len(local), R)


def covering_spheres(shape, overshoot: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Spheres covering one primitive.

    Parameters
    ----------
    shape : Sphere, Capsule or Box
    overshoot : float
        How far a capsule's covering may extend beyond it, metres (boxes get
        a grid whose spheres extend at most about that far past the thinnest
        axis).

    Returns
    -------
    centres : ndarray, shape (S, 3)
        In the shape's frame, metres.
    radii : ndarray, shape (S,)
        Metres.
    """
    if isinstance(shape, Sphere):
        return shape.center[None, :], np.array([shape.radius])
    if isinstance(shape, Capsule):
        return _cover_capsule(shape, overshoot)
    if isinstance(shape, Hull):
        raise ValueError(f"shape: no generic covering of a Hull ({shape.name!r}); the spoon's bowl "
                         "has its own (collision_spheres)")
    # Box: split each axis into cells no longer than needed for the overshoot.
    h = np.asarray(shape.half_extents)
    counts = [1, 1, 1]
    while np.linalg.norm(h / counts) - h.min() / counts[int(np.argmin(h))] > overshoot:
        i = int(np.argmax(h / counts))
        counts[i] += 1
    return _cover_box(shape, tuple(counts))


# The spoon is covered by the grids of the earlier box-shaped spoon, which the
# bowl and neck lie inside: a row of 11 spheres along the handle and a 4 x 3
# grid over the envelope x 0.064-0.108, |y| <= 0.016, z -0.002-0.008 (tests
# check that they contain every shape).  They pass the bowl's hull by up to
# about 11 mm at its thin rim (a tighter cover of 32 balls would pass it by 4.7
# mm), but keep the checker's answers, and with them the committed
# demonstrations (generated with it), unchanged.
_SPOON_ENVELOPE = Box(np.array([0.086, 0.0, 0.003]), np.array([0.022, 0.016, 0.005]))


def _spoon_cover() -> tuple[np.ndarray, np.ndarray]:
    handle = _cover_box(_SPOON_SHAPES[0], (11, 1, 1))
    envelope = _cover_box(_SPOON_ENVELOPE, (4, 3, 1))
    return np.vstack([handle[0], envelope[0]]), np.concatenate([handle[1], envelope[1]])


def collision_spheres(tool="spoon", overshoot: float = 1e-3) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Spheres covering every moving link, for :mod:`dgmp.world.collision`.

    Each capsule is covered by spheres of radius r + ``overshoot`` along its
    axis; spheres are kept as they are; boxes by circumscribed spheres of a
    grid of cells.  The union of a link's spheres contains the link's
    primitives, so a distance computed from the spheres is a lower bound of
    the distance PyBullet computes for the primitives.

    Parameters
    ----------
    tool : str or Tool
        The held tool.
    overshoot : float
        Largest distance a capsule's covering extends beyond it, metres.

    Returns
    -------
    dict
        ``{link name: (centres (S, 3) in the link frame, radii (S,))}`` for
        every link of :data:`MOVING_LINKS`; ``head`` and ``LArm`` are in the
        torso frame.
    """
    tool = get_tool(tool)
    shapes = link_shapes(tool)
    out = {}
    for link in MOVING_LINKS:
        if link == "tool" and tool.name == "spoon":
            out[link] = _spoon_cover()
            continue
        parts = [covering_spheres(s, overshoot) for s in shapes[link]]
        out[link] = (np.vstack([c for c, _ in parts]), np.concatenate([r for _, r in parts]))
    return out


def _support(shape) -> tuple[np.ndarray, float]:
    """Points (n, 3) and a radius whose dilation contains a shape (its link frame, metres):
    a capsule's ends, a sphere's centre, a box's corners, a hull's vertices."""
    if isinstance(shape, Sphere):
        return shape.center[None, :], shape.radius
    if isinstance(shape, Capsule):
        return np.stack([shape.a, shape.b]), shape.radius
    if isinstance(shape, Box):
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return (signs * shape.half_extents) @ shape.rotation.T + shape.center, 0.0
    return np.asarray(shape.vertices, float), 0.0


AXIS_REACH_SLACK = 1e-3
"""Added to every bound of :func:`axis_reach`, metres."""


def axis_reach(tool="spoon") -> dict[str, np.ndarray]:
    """How far each link's geometry can be from each joint axis, over all configurations.

    ``reach[L][j]`` bounds the distance of any point of link L's shapes (:func:`link_shapes`)
    from the axis of joint j, in every configuration (0 when L does not move with joint j).
    Then between two configurations q and q' no point of L moves more than
    ``reach[L] @ abs(q' - q)``: along the straight segment a point's speed is at most
    ``sum_j |dq_j| dist(p, axis_j)``.  Shapes rigid in joint j's link give the exact largest
    distance from its axis (a distance to a line is convex, so a shape's largest is at its
    corners or ends, plus its radius); for a joint further up the chain, the next joint's
    origin's distance from the axis plus the lengths down the chain (triangle inequality).
    Each bound is raised by :data:`AXIS_REACH_SLACK`.

    Parameters
    ----------
    tool : str or Tool
        The held tool.

    Returns
    -------
    dict
        ``{link: ndarray (6,)}`` for the links of :data:`MOVING_LINKS` (``head`` and ``LArm``
        move with the torso), metres per radian.
    """
    tool = get_tool(tool)
    shapes = link_shapes(tool)
    out = {}
    for link in MOVING_LINKS:
        supports = [_support(s) for s in shapes[link]]
        pts = np.vstack([p for p, _ in supports])
        rad = np.concatenate([np.full(len(p), r) for p, r in supports])
        i = LINK_NAMES.index("torso" if link in FIXED_TO_TORSO else link)
        reach = np.zeros(len(JOINT_NAMES))
        extent = None                             # distance bound from the current joint origin
        while i >= 0:
            name, parent, origin, joint, _ = _CHAIN[i]
            if joint is not None:
                off_axis = np.delete(pts, _AXIS_INDEX[joint], axis=1)
                if extent is None:                # shapes rigid in this joint's link
                    reach[joint] = np.max(np.linalg.norm(off_axis, axis=1) + rad)
                    extent = float(np.max(np.linalg.norm(pts, axis=1) + rad))
                else:                             # pts: the origin of the next joint down
                    reach[joint] = float(np.linalg.norm(off_axis[0])) + extent
                    extent = float(np.linalg.norm(pts[0])) + extent
                reach[joint] += AXIS_REACH_SLACK
                pts, rad = np.zeros((1, 3)), np.zeros(1)
            rot = tool.mount if name == "tool" else np.eye(3)
            pts = pts @ rot.T + np.asarray(origin)          # into the parent link's frame
            i = parent
        out[link] = reach
    return out


# ---------------------------------------------------------------------------
# URDF export.

def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (fixed axes x, y, z) of a rotation matrix: R = Rz(y) Ry(p) Rx(r)."""
    pitch = np.arcsin(-np.clip(R[2, 0], -1.0, 1.0))
    if abs(R[2, 0]) < 1.0 - 1e-12:
        roll = np.arctan2(R[2, 1], R[2, 2])
        yaw = np.arctan2(R[1, 0], R[0, 0])
    else:
        roll = np.arctan2(-R[1, 2], R[1, 1])
        yaw = 0.0
    return float(roll), float(pitch), float(yaw)


def _fmt(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.atleast_1d(v))


BULLET_HULL_MARGIN = 0.001
"""PyBullet's collision margin of a mesh (convex hull) shape, metres.

Measured (PyBullet 3.2.x, DIRECT): ``getClosestPoints`` between a URDF mesh link and a box or
sphere reports the exact distance minus 1.0 mm (``getDynamicsInfo`` lists the margin, 0.001;
``changeDynamics(collisionMargin=0)`` does not change it).  :func:`urdf_meshes` therefore
exports each hull eroded by this margin, so that PyBullet's rounded shape (eroded hull grown by
the margin) lies inside the true hull and touches it on its faces: probes off the spoon's bowl
then measure their exact distance to within +0.5 mm, never less (tests/test_sim.py)."""


def _eroded_hull(vertices: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of the hull of ``vertices`` with every facet moved ``delta`` inward."""
    return _eroded_hull_cached(vertices.tobytes(), vertices.shape, float(delta))


@functools.lru_cache(maxsize=8)
def _eroded_hull_cached(data: bytes, shape: tuple, delta: float) -> tuple[np.ndarray, np.ndarray]:
    from scipy.spatial import ConvexHull, HalfspaceIntersection

    vertices = np.frombuffer(data).reshape(shape)
    planes = ConvexHull(vertices).equations.copy()
    planes[:, 3] += delta
    inner = HalfspaceIntersection(planes, vertices.mean(axis=0)).intersections
    hull = ConvexHull(inner)
    pts = hull.points[hull.vertices]
    index = np.full(len(hull.points), -1)
    index[hull.vertices] = np.arange(len(hull.vertices))
    faces = index[hull.simplices]
    # orient every triangle outward (scipy's simplices are not consistently ordered)
    n = np.cross(pts[faces[:, 1]] - pts[faces[:, 0]], pts[faces[:, 2]] - pts[faces[:, 0]])
    flip = np.einsum("ij,ij->i", n, hull.equations[:, :3]) < 0
    faces[flip] = faces[flip][:, ::-1]
    return pts, faces


def obj_text(vertices: np.ndarray, faces: np.ndarray) -> str:
    """Wavefront OBJ text of a triangle mesh: vertices (V, 3), faces (F, 3) of vertex indices."""
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


def urdf_meshes(tool="spoon") -> dict[str, str]:
    """The mesh files the URDF of :func:`urdf_string` refers to.

    Parameters
    ----------
    tool : str or Tool
        The held tool.

    Returns
    -------
    dict
        ``{stem: OBJ text}``: for every :class:`Hull` of the robot's links, ``<name>_collision``
        (the hull eroded by :data:`BULLET_HULL_MARGIN`, which PyBullet grows back) and
        ``<name>_visual`` (the visual mesh, or the hull).  Empty for a robot of primitives only.
    """
    out = {}
    for shapes in link_shapes(tool).values():
        for shape in shapes:
            if isinstance(shape, Hull):
                eroded = _eroded_hull(shape.vertices, BULLET_HULL_MARGIN)
                out[f"{shape.name}_collision"] = obj_text(*eroded)
                visual = shape.visual if shape.visual is not None else _eroded_hull(shape.vertices, 0.0)
                out[f"{shape.name}_visual"] = obj_text(*visual)
    return out


def _shape_xml(shape, mesh_paths: dict) -> tuple[str, str] | tuple[str, str, str]:
    """(origin xml, geometry xml) of a primitive in its link frame; a hull's geometry is
    (collision xml, visual xml), mesh files named by ``mesh_paths``."""
    if isinstance(shape, Hull):
        return ('<origin xyz="0 0 0" rpy="0 0 0"/>',
                f'<mesh filename="{mesh_paths[shape.name + "_collision"]}"/>',
                f'<mesh filename="{mesh_paths[shape.name + "_visual"]}"/>')
    if isinstance(shape, Sphere):
        return f'<origin xyz="{_fmt(shape.center)}" rpy="0 0 0"/>', \
            f'<sphere radius="{shape.radius:.9g}"/>'
    if isinstance(shape, Capsule):
        axis = shape.b - shape.a
        length = float(np.linalg.norm(axis))
        z = axis / length
        helper = _X if abs(z[0]) < 0.9 else _Y
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        R = np.column_stack([x, np.cross(z, x), z])
        mid = 0.5 * (shape.a + shape.b)
        return f'<origin xyz="{_fmt(mid)}" rpy="{_fmt(_rpy(R))}"/>', \
            f'<capsule radius="{shape.radius:.9g}" length="{length:.9g}"/>'
    return f'<origin xyz="{_fmt(shape.center)}" rpy="{_fmt(_rpy(shape.rotation))}"/>', \
        f'<box size="{_fmt(2.0 * np.asarray(shape.half_extents))}"/>'


def _link_xml(name: str, shapes: list, mass: float, mesh_paths: dict) -> str:
    """One URDF <link> with visuals and collisions from ``shapes``."""
    lines = [f'  <link name="{name}">',
             f'    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{mass:.9g}"/>'
             f'<inertia ixx="{1e-4 * mass:.3g}" ixy="0" ixz="0" iyy="{1e-4 * mass:.3g}" iyz="0" '
             f'izz="{1e-4 * mass:.3g}"/></inertial>']
    for k, shape in enumerate(shapes):
        origin, geom, *visual = _shape_xml(shape, mesh_paths)
        lines.append(f'    <visual>{origin}<geometry>{visual[0] if visual else geom}</geometry>'
                     f'<material name="{name}_{k}"><color rgba="{_fmt(shape.rgba)}"/></material></visual>')
        lines.append(f'    <collision>{origin}<geometry>{geom}</geometry></collision>')
    lines.append("  </link>")
    return "\n".join(lines)


# Masses, kg (nao.urdf link masses, rounded; the tool masses are ours).
_MASSES = {"base_link": 0.0, "hip": 0.01, "torso": 1.05, "head": 0.68, "LArm": 0.58,
           "RShoulder": 0.093, "RBicep": 0.158,
           "RElbow": 0.065, "RForeArm": 0.078, "r_wrist": 0.185, "r_gripper": 0.01, "tool": 0.02}


def urdf_string(tool="spoon", mesh_paths: dict | None = None) -> str:
    """The URDF text of the seated robot holding ``tool`` (see :func:`write_urdf`).

    Parameters
    ----------
    tool : str or Tool
        The held tool.
    mesh_paths : dict, optional
        ``{stem: path}`` of the files holding :func:`urdf_meshes`; default ``<stem>.obj``
        (relative to the URDF file).
    """
    tool = get_tool(tool)
    shapes = link_shapes(tool)
    paths = {stem: f"{stem}.obj" for stem in urdf_meshes(tool)}
    paths.update({k: str(v) for k, v in (mesh_paths or {}).items()})
    parts = ['<?xml version="1.0"?>', f'<robot name="seated_nao_{tool.name}">',
             _link_xml("base_link", shapes["base_link"], _MASSES["base_link"], paths)]
    for i, (name, parent, origin, joint, axis) in enumerate(_CHAIN):
        parent_name = "base_link" if parent < 0 else LINK_NAMES[parent]
        rpy = _rpy(tool.mount) if name == "tool" else (0.0, 0.0, 0.0)
        if joint is None:
            parts.append(f'  <joint name="{name}_fixed" type="fixed"><parent link="{parent_name}"/>'
                         f'<child link="{name}"/><origin xyz="{_fmt(origin)}" rpy="{_fmt(rpy)}"/></joint>')
        else:
            parts.append(
                f'  <joint name="{JOINT_NAMES[joint]}" type="revolute"><parent link="{parent_name}"/>'
                f'<child link="{name}"/><origin xyz="{_fmt(origin)}" rpy="0 0 0"/>'
                f'<axis xyz="{_fmt(axis)}"/><limit lower="{LOWER[joint]:.9g}" upper="{UPPER[joint]:.9g}" '
                f'effort="2.0" velocity="8.0"/><dynamics damping="0.1"/></joint>')
        parts.append(_link_xml(name, shapes.get(name, []), _MASSES[name], paths))
        if name == "torso":
            for fixed in FIXED_TO_TORSO:
                parts.append(f'  <joint name="{fixed}_fixed" type="fixed"><parent link="torso"/>'
                             f'<child link="{fixed}"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>')
                parts.append(_link_xml(fixed, shapes[fixed], _MASSES[fixed], paths))
    parts.append("</robot>\n")
    return "\n".join(parts)


def write_urdf(path, tool="spoon") -> Path:
    """Write the robot (visual + collision shapes) as a URDF that PyBullet loads.

    The base link (legs, pelvis) is meant to be loaded with a fixed base at
    the world origin; link frames equal :func:`fk`'s frames.  Primitives
    become URDF boxes, capsules and spheres; a :class:`Hull` (the spoon's
    bowl) becomes a mesh, which PyBullet takes as its convex hull: written
    beside the URDF as ``<path stem>_<mesh stem>.obj`` (:func:`urdf_meshes`).

    Parameters
    ----------
    path : str or Path
        Output file; written atomically (temporary file, then rename).
    tool : str or Tool
        The held tool.

    Returns
    -------
    Path
        The written path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = {}
    for stem, text in urdf_meshes(tool).items():
        names[stem] = f"{path.stem}_{stem}.obj"
        files.atomic_write_text(path.parent / names[stem], text)
    files.atomic_write_text(path, urdf_string(tool, names))
    return path
