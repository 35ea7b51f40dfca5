"""A hand-built sugar task model in the nominal scene, for the execution-phase tests and benchmarks.

Not a test module (no ``test_`` prefix): ``tests/test_planning.py`` imports it.

The real demonstrations (``dgmp.demos``) are not needed: :data:`KEYFRAMES` are five level spoon
poses on the straight line from 7 cm above the nominal bowl to 9 cm above the nominal cup,
collision-free in the nominal scene (computed by :func:`carry_keyframes`, which takes ~10 s, so
they are stored); :func:`carry_path` interpolates them in joint space (monotone cubic, PCHIP)
over T slots. :func:`hand_model` turns that path
into a :class:`dgmp.model.TaskModel` whose means are exactly the path (joint angles, and the
tool points expressed in the chair, bowl and cup frames of the nominal scene) with constant
isotropic covariances, so H(path[t], t) = 0 and the guiding path is the path itself.

A jar (``tasks.obstacle("jar", JAR_XY)``) on the table beyond the line from the bowl to the
cup stands across this path (the spoon is carried 7-9 cm above the table, the jar is 8.5 cm
tall): about 80 of 200 guide points in the middle collide, the start and the goal are free.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.interpolate import PchipInterpolator

from dgmp import features, robot, tasks
from dgmp.collision import Checker
from dgmp.model import TaskModel

LANDMARKS = ("chair", "bowl", "cup")
JAR_XY = (0.29, -0.02)
"""Where the jar stands on the table, metres: across the middle of the carry."""

KEYFRAMES = np.array([[-0.144002, 0.92745, -0.200159, 1.517157, 1.312434, -0.578269],
                      [-0.168256, 0.902103, -0.043427, 1.399339, 1.274827, -0.605039],
                      [-0.130086, 0.861999, 0.121695, 1.29308, 1.260663, -0.639471],
                      [-0.081636, 0.714043, 0.309502, 1.211286, 1.130067, -0.651922],
                      [0.132229, 0.373769, 0.293691, 0.897364, 1.130561, -0.25802]])
"""Output of ``carry_keyframes()`` (radians), stored."""


@functools.lru_cache(maxsize=4)
def carry_keyframes(heights: tuple = (0.07, 0.07, 0.07, 0.08, 0.09), seed: int = 0) -> np.ndarray:
    """Joint angles (n, 6) of level spoon poses from above the bowl to above the cup.

    Keyframe i has its tip at fraction i / (n - 1) of the way from the bowl to the cup,
    ``heights[i]`` metres above the table top.

    Each keyframe is the collision-free IK solution (nominal sugar scene) closest to the
    previous one among headings -20..90 deg, so consecutive keyframes lie on one IK branch.
    """
    scene = tasks.nominal_scene("sugar")
    checker = Checker(scene, "spoon")
    bowl = scene.landmarks["bowl"].position
    cup = scene.landmarks["cup"].position
    rng = np.random.default_rng(seed)
    keys, prev = [], None
    for s, height in zip(np.linspace(0.0, 1.0, len(heights)), heights):
        tip = bowl + s * (cup - bowl) + [0.0, 0.0, height]
        poses = [tasks.spoon_targets(tip, h) for h in np.radians(np.arange(-20, 100, 10))]
        P = np.array([p for p, _ in poses])
        U = np.array([u for _, u in poses])
        Q, ok, clearance = tasks.solve_free_ik(checker, P, U, rng=rng, starts=8, iters=150,
                                               q0=prev)
        if not ok.any():
            raise RuntimeError(f"carry_keyframes: no level spoon pose at s={s:.2f}")
        if prev is None:
            i = int(np.argmax(np.where(ok, clearance, -np.inf)))
        else:
            i = int(np.argmin(np.where(ok, np.abs(Q - prev).max(axis=1), np.inf)))
        prev = Q[i]
        keys.append(Q[i])
    return np.array(keys)


def carry_path(T: int = 200) -> np.ndarray:
    """The carry from bowl to cup, (T, 6) radians: PCHIP through :data:`KEYFRAMES`."""
    keys = KEYFRAMES
    return PchipInterpolator(np.linspace(0.0, 1.0, len(keys)), keys, axis=0)(
        np.linspace(0.0, 1.0, T))


def hand_model(path: np.ndarray, scene=None, joint_std: float = 0.1, point_std: float = 0.02,
               dt: float = 0.05, landmarks=LANDMARKS) -> TaskModel:
    """A TaskModel whose means are ``path`` and its tool points, with isotropic covariances.

    Parameters
    ----------
    path : ndarray, shape (T, 6)
        Mean joint angles θ̂_t, radians.
    scene : Scene, optional
        Where the landmark frames are taken (default the nominal sugar scene).
    joint_std, point_std : float
        Standard deviation of every joint (radians) and tool-point coordinate (metres).
    dt : float
        Seconds per slot.
    landmarks : tuple of str
        Landmark frames of the model.

    Returns
    -------
    TaskModel
        ``H(path[t], t) == 0`` in ``scene``.
    """
    scene = tasks.nominal_scene("sugar") if scene is None else scene
    T = len(path)
    R, o = features.landmark_frames(scene.landmarks, landmarks)
    local = features.to_local(robot.tool_points(path, "spoon"), R, o)        # (T, M, P, 3)
    mean = np.hstack([path, local.reshape(T, -1)])
    P = len(robot.TOOLS["spoon"].points)
    cov = [np.tile(np.eye(6) * joint_std ** 2, (T, 1, 1))]
    cov += [np.tile(np.eye(3 * P) * point_std ** 2, (T, 1, 1)) for _ in landmarks]
    return TaskModel(tool="spoon", landmarks=tuple(landmarks), mean=mean, cov=cov,
                     weight=[np.linalg.inv(c) for c in cov], dt=dt,
                     floors=(joint_std,) + (point_std,) * len(landmarks))


def jar_scene(xy=JAR_XY):
    """The nominal sugar scene with the jar at ``xy`` on the table."""
    return tasks.nominal_scene("sugar").with_obstacles(tasks.obstacle("jar", xy))
