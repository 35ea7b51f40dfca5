"""A hand-built sugar task model in the nominal scene, for the execution-phase tests and benchmarks.

Not a test module (no ``test_`` prefix): ``tests/test_planning.py`` imports it.

The real demonstrations (``dgmp.learning.demos``) are not needed: :data:`KEYFRAMES` are five level spoon
poses on the straight line from 7 cm above the nominal bowl to 9 cm above the nominal cup,
collision-free in the nominal scene (computed by :func:`carry_keyframes`, which takes ~10 s, so
they are stored, in ``dgmp.planning.CARRY_KEYFRAMES``); :func:`carry_path` interpolates them in
joint space (monotone cubic, PCHIP) over T slots. :func:`hand_model` turns that path
into a :class:`dgmp.learning.model.TaskModel` whose means are exactly the path (joint angles, and the
tool points expressed in the chair, bowl and cup frames of the nominal scene) with constant
isotropic covariances, so H(path[t], t) = 0 and the guiding path is the path itself.

A jar (``tasks.obstacle("jar", JAR_XY)``) on the table beyond the line from the bowl to the
cup stands across this path (the spoon is carried 7-9 cm above the table, the jar is 8.5 cm
tall): about 80 of 200 guide points in the middle collide, the start and the goal are free.

``carry_path`` and ``hand_model`` live in :mod:`dgmp.planning` (the benchmark uses them too).
"""

from __future__ import annotations

import functools

import numpy as np

from dgmp import planning
from dgmp.world import tasks
from dgmp.world.collision import Checker

LANDMARKS = ("chair", "bowl", "cup")
JAR_XY = (0.29, -0.02)
"""Where the jar stands on the table, metres: across the middle of the carry."""

KEYFRAMES = planning.CARRY_KEYFRAMES
"""Output of ``carry_keyframes()`` (radians), stored in ``dgmp.planning``."""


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


carry_path = planning.carry_path
hand_model = planning.hand_model


def jar_scene(xy=JAR_XY):
    """The nominal sugar scene with the jar at ``xy`` on the table."""
    return tasks.nominal_scene("sugar").with_obstacles(tasks.obstacle("jar", xy))
