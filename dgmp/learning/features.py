"""Motion features: joint angles and tool points in each landmark's frame (Sec. 3.1.1).

A demonstration's feature trajectory stacks, per time sample,

* the configuration feature ``X^(0) = X^θ``: the 6 joint angles (radians), and
* one landmark-based feature per landmark j: the tracked tool points expressed in that
  landmark's local frame, ``x^(j) = R_jᵀ (x - o_j)`` (metres), where ``(R_j, o_j)`` is the
  landmark-to-world pose (``landmark2world``) and x the tool points in the world frame.

The paper writes the same map as ``x^(j) = R_ji (x^(1) - o_ji)`` with its ``R_ji`` the
world-to-landmark rotation and ``x^(1)`` the points relative to the robot's torso, "explicitly
defined to be a landmark" (landmark 1). Ours is the ``torso`` landmark of
:data:`ROBOT_LANDMARKS`: the Nao's torso frame, which leans with the hip pitch, so its pose is
the configuration's own (:func:`dgmp.world.robot.tool_points` with ``frame="torso"``), not sensed in
the scene. The scene landmarks (``chair``, ``bowl``, ``cup``, ``table``) are sensed poses; the
robot's base is fixed at the world origin, so the ``chair`` (the seat under the robot) is the
robot-fixed one.

For the sugar task the tool points are the hand point and the spoon tip (a 6-D vector per
landmark: hand x, y, z, then tip x, y, z); for table cleaning the towel point (3-D). The
stacked vector of one sample is ``[θ (6), x^(1) (3P), ..., x^(M) (3P)]``;
:func:`feature_blocks` gives the column slice of each feature.

References
----------
Ye, G. and Alterovitz, R., "Demonstration-Guided Motion Planning", Sec. 3.1.1.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from dgmp.world import robot

__all__ = ["ROBOT_LANDMARKS", "scene_landmarks", "scene_frames", "landmark_points",
           "landmark_frames", "to_local", "to_world", "feature_blocks", "motion_features",
           "spoon_tilt", "level_section", "longest_run"]


ROBOT_LANDMARKS = ("torso",)
"""Landmarks on the robot: frames that move with the configuration, not sensed in a scene.
``torso`` is the Nao's torso frame (:data:`dgmp.world.robot.LINK_NAMES`), the paper's landmark 1."""


def scene_landmarks(names: Sequence[str]) -> tuple[str, ...]:
    """The names among ``names`` whose poses come from the scene (not :data:`ROBOT_LANDMARKS`)."""
    return tuple(n for n in names if n not in ROBOT_LANDMARKS)


def scene_frames(landmarks: Mapping, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """:func:`landmark_frames` of the scene landmarks among ``names`` (:func:`scene_landmarks`);
    arrays of shape (0, 3, 3) and (0, 3) when there are none."""
    names = scene_landmarks(names)
    if not names:
        return np.zeros((0, 3, 3)), np.zeros((0, 3))
    return landmark_frames(landmarks, names)


def landmark_points(q: np.ndarray, names: Sequence[str], R: np.ndarray, o: np.ndarray,
                    tool: str) -> np.ndarray:
    """The tracked tool points in the frame of each named landmark.

    Parameters
    ----------
    q : ndarray, shape (N, 6)
        Configurations, radians.
    names : sequence of str
        Landmarks, in feature order; robot landmarks (:data:`ROBOT_LANDMARKS`) are placed by
        the configuration itself.
    R, o : ndarray, shape (S, 3, 3) and (S, 3)
        Landmark-to-world poses of the scene landmarks among ``names``, in their order
        (:func:`scene_frames`).
    tool : str
        Tool whose points are tracked.

    Returns
    -------
    ndarray, shape (N, M, P, 3)
        ``out[n, j, p]``: point p of configuration n in landmark j's frame, metres.
    """
    q = np.asarray(q, float)
    world = robot.tool_points(q, tool)                                   # K(θ), (N, P, 3)
    in_scene = iter(range(len(R)))
    scene = to_local(world, R, o) if len(R) else None
    out = [robot.tool_points(q, tool, frame=n) if n in ROBOT_LANDMARKS else scene[:, next(in_scene)]
           for n in names]
    return np.stack(out, axis=1) if out else np.zeros((len(q), 0) + world.shape[1:])


def landmark_frames(landmarks: Mapping, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Rotations and origins of the named landmarks.

    Parameters
    ----------
    landmarks : mapping of str to Pose
        Landmark poses: objects with ``position`` (3,) metres and ``quaternion`` (4,)
        (x, y, z, w; normalised here).
    names : sequence of str
        Which landmarks, in feature order.

    Returns
    -------
    R : ndarray, shape (M, 3, 3)
        Landmark-to-world rotations (the landmark's axes as columns).
    o : ndarray, shape (M, 3)
        Landmark origins in the world frame, metres.

    Raises
    ------
    ValueError
        If a name is missing from ``landmarks`` (naming it and the available ones), or a pose
        has the wrong shape, a non-finite value or a zero quaternion (naming the landmark).
    """
    names = list(names)
    if not names:
        raise ValueError("landmarks: no landmark names given")
    missing = [n for n in names if n not in landmarks]
    if missing:
        raise ValueError(f"landmarks: missing {missing}; have {sorted(landmarks)}")
    R = np.empty((len(names), 3, 3))
    o = np.empty((len(names), 3))
    for k, name in enumerate(names):
        p = landmarks[name]
        try:
            pos = np.asarray(p.position, float)
            quat = np.asarray(p.quaternion, float)
        except (AttributeError, TypeError, ValueError) as exc:
            raise ValueError(f"landmarks.{name}: expected a pose with 'position' and "
                             f"'quaternion' ({exc})") from None
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ValueError(f"landmarks.{name}.position: expected 3 finite numbers, got {pos}")
        norm = np.linalg.norm(quat) if quat.shape == (4,) else 0.0
        if quat.shape != (4,) or not np.isfinite(norm) or norm < 1e-9:
            raise ValueError(f"landmarks.{name}.quaternion: expected 4 finite numbers (x, y, z, w) "
                             f"with non-zero norm, got {quat}")
        R[k] = Rotation.from_quat(quat / norm).as_matrix()   # landmark2world
        o[k] = pos
    return R, o


def to_local(points: np.ndarray, R: np.ndarray, o: np.ndarray) -> np.ndarray:
    """Express world points in each landmark frame, ``R_jᵀ (x - o_j)`` (Sec. 3.1.1).

    Parameters
    ----------
    points : ndarray, shape (N, P, 3)
        Tool points in the world frame, metres.
    R : ndarray, shape (M, 3, 3)
        Landmark-to-world rotations.
    o : ndarray, shape (M, 3)
        Landmark origins, metres.

    Returns
    -------
    ndarray, shape (N, M, P, 3)
        ``out[n, j, p]`` is point p of sample n in landmark j's frame, metres.
    """
    points = np.asarray(points, float)
    if points.ndim != 3 or points.shape[2] != 3:
        raise ValueError(f"points: expected shape (N, P, 3), got {points.shape}")
    # x^(j) = R_jᵀ (x - o_j), Sec. 3.1.1 (our R_j is landmark2world, the paper's R_ji its inverse)
    return np.einsum("mji,nmpj->nmpi", R, points[:, None, :, :] - o[None, :, None, :])


def to_world(local: np.ndarray, R: np.ndarray, o: np.ndarray) -> np.ndarray:
    """Map landmark-frame points back to the world, ``R_j x + o_j`` (the inverse of :func:`to_local`).

    This is how the learned local means are placed in an execution scene,
    ``x̂_t^(j) -> R_j x̂_t^(j) + o_j`` (Sec. 3.1.2).

    Parameters
    ----------
    local : ndarray, shape (N, M, P, 3)
        Points in each of the M landmark frames, metres.
    R : ndarray, shape (M, 3, 3)
    o : ndarray, shape (M, 3)

    Returns
    -------
    ndarray, shape (N, M, P, 3)
        The same points in the world frame, metres.
    """
    local = np.asarray(local, float)
    if local.ndim != 4 or local.shape[1] != len(R) or local.shape[3] != 3:
        raise ValueError(f"local: expected shape (N, {len(R)}, P, 3), got {local.shape}")
    return np.einsum("mij,nmpj->nmpi", R, local) + o[None, :, None, :]


def feature_blocks(n_points: int, n_landmarks: int) -> list[slice]:
    """Slices of the stacked feature vector: joint angles, then one block per landmark.

    Parameters
    ----------
    n_points : int
        Tracked tool points P (each contributes 3 coordinates to a landmark block).
    n_landmarks : int
        Number of landmarks M.

    Returns
    -------
    list of slice
        ``[slice(0, 6), slice(6, 6 + 3P), ...]``, M + 1 blocks in all, covering
        ``6 + 3 P M`` columns.
    """
    if int(n_points) != n_points or n_points < 1:
        raise ValueError(f"n_points: expected a positive integer, got {n_points!r}")
    if int(n_landmarks) != n_landmarks or n_landmarks < 0:
        raise ValueError(f"n_landmarks: expected a non-negative integer, got {n_landmarks!r}")
    d = 3 * int(n_points)
    n_joints = len(robot.JOINT_NAMES)
    return [slice(0, n_joints)] + [slice(n_joints + j * d, n_joints + (j + 1) * d)
                                   for j in range(int(n_landmarks))]


def motion_features(q: np.ndarray, landmarks: Mapping, names: Sequence[str],
                    tool: str) -> np.ndarray:
    """Stacked motion-feature trajectory of one demonstration (Sec. 3.1.1).

    Parameters
    ----------
    q : ndarray, shape (T, 6)
        Joint angles over time, radians.
    landmarks : mapping of str to Pose
        The landmark poses sensed in that demonstration.
    names : sequence of str
        Landmarks to use, in order (e.g. ``("torso", "chair", "bowl", "cup")``); the robot
        landmarks (:data:`ROBOT_LANDMARKS`) need no pose in ``landmarks``.
    tool : str
        Tool whose tracked points are used (``"spoon"`` or ``"towel"``).

    Returns
    -------
    ndarray, shape (T, 6 + 3 P M)
        ``[θ, x^(1), ..., x^(M)]`` per time sample (radians, then metres); blocks as in
        :func:`feature_blocks`.
    """
    q = np.asarray(q, float)
    if q.ndim != 2 or q.shape[1] != len(robot.JOINT_NAMES):
        raise ValueError(f"q: expected shape (T, {len(robot.JOINT_NAMES)}), got {q.shape}")
    if tool not in robot.TOOLS:
        raise ValueError(f"tool: expected one of {sorted(robot.TOOLS)}, got {tool!r}")
    R, o = scene_frames(landmarks, names)
    local = landmark_points(q, names, R, o, tool)            # (T, M, P, 3)
    return np.concatenate([q, local.reshape(len(q), -1)], axis=1)   # X^E = [X^(0), X^(j)...]


def spoon_tilt(points: np.ndarray) -> np.ndarray:
    """Tilt of the spoon: the angle of the hand-to-tip vector from the horizontal plane.

    "Two points on the robot were chosen such that the appropriate tilt and level of the spoon
    could be learned" (Sec. 4): this is the tilt those two points encode.

    Parameters
    ----------
    points : ndarray, shape (..., 2, 3) or (..., 6)
        Hand point then spoon tip, metres, in a frame whose z axis is vertical (the world, or a
        level landmark such as the chair); a 6-vector is hand x, y, z then tip x, y, z, as in
        a spoon landmark feature block.

    Returns
    -------
    ndarray, shape (...)
        Radians, positive when the tip is above the hand, 0 when the spoon is level.
    """
    points = np.asarray(points, float)
    if points.shape[-1] == 6:
        points = points.reshape(*points.shape[:-1], 2, 3)
    if points.ndim < 2 or points.shape[-2:] != (2, 3):
        raise ValueError(f"points: expected shape (..., 2, 3) or (..., 6), got {points.shape}")
    d = points[..., 1, :] - points[..., 0, :]
    return np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1]))


def level_section(tilt: np.ndarray, max_tilt: float) -> slice:
    """The longest run of time slots in which every demonstration holds the spoon level.

    Works on any signed deviation from a level: the spoon tilt, or the towel's height above the
    table top (the wiping section).

    Parameters
    ----------
    tilt : ndarray, shape (N, T) or (T,)
        Deviation of N aligned demonstrations (or of one) from level, e.g. the spoon tilt in
        radians (:func:`spoon_tilt`) or a height in metres.
    max_tilt : float
        Largest ``|tilt|`` that counts as level, in the units of ``tilt``.

    Returns
    -------
    slice
        ``slice(start, stop)`` of the longest run of slots where ``|tilt| <= max_tilt`` in every
        row (the first one on ties); ``slice(0, 0)`` if there is none.
    """
    tilt = np.atleast_2d(np.asarray(tilt, float))
    if tilt.ndim != 2:
        raise ValueError(f"tilt: expected shape (N, T) or (T,), got {tilt.shape}")
    if not (np.isfinite(max_tilt) and max_tilt >= 0):
        raise ValueError(f"max_tilt: expected a finite angle >= 0, got {max_tilt!r}")
    return longest_run(np.all(np.abs(tilt) <= max_tilt, axis=0))


def longest_run(mask: np.ndarray) -> slice:
    """The longest run of True in a boolean sequence.

    Parameters
    ----------
    mask : ndarray of bool, shape (T,)

    Returns
    -------
    slice
        ``slice(start, stop)`` of the longest run (the first one on ties); ``slice(0, 0)`` if
        ``mask`` has no True.
    """
    mask = np.asarray(mask, bool)
    if mask.ndim != 1:
        raise ValueError(f"mask: expected shape (T,), got {mask.shape}")
    edges = np.diff(np.r_[0, mask.astype(int), 0])        # +1 at run starts, -1 after run ends
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    if not len(starts):
        return slice(0, 0)
    k = int(np.argmax(stops - starts))
    return slice(int(starts[k]), int(stops[k]))
