"""The sugar-transfer and table-cleaning tasks: nominal scenes, obstacle presets, reachable poses.

Sec. 4 of the paper: the Nao sits at a table; in the sugar task it scoops
sugar from a bowl with a spoon and carries it, level, to a cup; in the
cleaning task it wipes the table along an S-shaped curve with a clump of paper
towel.  This module holds the nominal layouts (the scene of the
demonstrations), the paper's novel obstacles, the jar (Fig. 6) and the
canister (Fig. 7), and small inverse-kinematics helpers for task poses.

Layout (world frame of :mod:`dgmp.robot`: x forward, y left, z up, metres):
the table's near edge is 0.115 m in front of the hip axis, over the thighs
(the knees fit under it), and its top is 0.24 m above the floor, 9 cm below
the seated Nao's shoulders.  The bowl stands on the robot's right front and
the cup on its left front, so carrying sugar from the bowl to the cup crosses
the table in front of the robot.  The Nao's arm is short (the hand stays
between 0.16 and 0.22 m from the shoulder because the elbow bends at most
88.5 degrees), so bowl and cup stand about a quarter metre ahead of the hip.
``tests/test_scene.py`` checks with inverse kinematics that the spoon can dip
into the bowl, be carried level and be tipped over the cup, that the hip and
elbow give redundancy, and that the S-shaped wipe is in reach, all within the
joint limits and without collisions (fast checker and PyBullet).

Helpers: :func:`spoon_targets` turns a spoon pose (tip, heading, pitch,
roll) into tracked-point targets and a tray normal; :func:`solve_free_ik`
runs :func:`dgmp.robot.solve_ik` from several starts and keeps the clearest
collision-free solution; :func:`example_poses` gives one scoop, carry and pour
configuration.  Angles are radians.
"""

from __future__ import annotations

import numpy as np

from dgmp import robot
from dgmp.scene import BOWL, Obstacle, Pose, Scene, Table

__all__ = [
    "TABLE", "NOMINAL_BOWL", "NOMINAL_CUP", "NOMINAL_CHAIR", "NOMINAL_WIPE_CENTER",
    "OBSTACLE_PRESETS", "nominal_scene", "obstacle", "wipe_curve", "spoon_targets", "solve_free_ik",
    "example_poses",
]

TABLE = Table()
"""The nominal table (top 0.24 m, near edge 0.115 m, 0.385 x 0.70 m)."""

NOMINAL_CHAIR = Pose([0.02, 0.0, 0.111])
"""Centre of the seat top (the stool under the robot), metres."""
NOMINAL_BOWL = Pose([0.255, -0.125, TABLE.height])
"""Base centre of the sugar bowl, on the robot's right front."""
NOMINAL_CUP = Pose([0.245, 0.085, TABLE.height])
"""Base centre of the cup, on the robot's left front."""
NOMINAL_WIPE_CENTER = Pose([0.21, -0.07, TABLE.height])
"""Centre of the area to wipe (the cleaning task's ``table`` landmark), on the table top."""

OBSTACLE_PRESETS = {
    "jar": {"shape": "cylinder", "size": {"radius": 0.045, "height": 0.085}},
    "canister": {"shape": "cylinder", "size": {"radius": 0.030, "height": 0.160}},
    "bowl": {"shape": "cylinder", "size": {"radius": BOWL.radius, "height": BOWL.height}},
}
"""Novel obstacles: the jar (low and wide, Fig. 6), the canister (tall and
narrower, Fig. 7) and, for the cleaning task, a bowl (Fig. 9) as its bounding
cylinder."""


def nominal_scene(task: str) -> Scene:
    """The scene of the demonstrations: no obstacles, landmarks at their nominal poses.

    Parameters
    ----------
    task : str
        ``"sugar"`` (landmarks chair, bowl, cup) or ``"cleaning"`` (chair, table).

    Returns
    -------
    Scene
    """
    if task == "sugar":
        return Scene("sugar", {"chair": NOMINAL_CHAIR, "bowl": NOMINAL_BOWL, "cup": NOMINAL_CUP},
                     (), TABLE)
    if task == "cleaning":
        return Scene("cleaning", {"chair": NOMINAL_CHAIR, "table": NOMINAL_WIPE_CENTER}, (), TABLE)
    raise ValueError(f"task: expected 'sugar' or 'cleaning', got {task!r}")


def obstacle(name: str, xy, table: Table = TABLE) -> Obstacle:
    """A preset obstacle standing on the table top.

    Parameters
    ----------
    name : str
        A key of :data:`OBSTACLE_PRESETS` (``"jar"``, ``"canister"``, ``"bowl"``).
    xy : array_like, shape (2,)
        Position of its centre on the table, metres.
    table : Table
        The table it stands on.

    Returns
    -------
    Obstacle
    """
    if name not in OBSTACLE_PRESETS:
        raise ValueError(f"obstacle: expected one of {sorted(OBSTACLE_PRESETS)}, got {name!r}")
    preset = OBSTACLE_PRESETS[name]
    height = preset["size"]["height"]
    x, y = np.asarray(xy, float)
    return Obstacle(preset["shape"], Pose([x, y, table.height + height / 2]),
                    dict(preset["size"]), name)


def wipe_curve(scene: Scene, n: int = 100, length: float = 0.16, width: float = 0.10) -> np.ndarray:
    """The S-shaped wiping curve on the table top around the ``table`` landmark.

    One and a half periods of a sine across the table (the robot's y), swept
    forward (x): the S of Sec. 4's cleaning task.

    Parameters
    ----------
    scene : Scene
        A cleaning scene (uses the ``table`` landmark, falls back to the
        nominal centre).
    n : int
        Number of points.
    length : float
        Extent along x (toward and away from the robot), metres.
    width : float
        Extent along y, metres.

    Returns
    -------
    ndarray, shape (n, 3)
        Points on the table top, metres, in wiping order.
    """
    center = scene.landmarks.get("table", NOMINAL_WIPE_CENTER)
    s = np.linspace(0.0, 1.0, n)
    local = np.column_stack([
        (s - 0.5) * length,
        0.5 * width * np.sin(3.0 * np.pi * (s - 0.5)),
        np.zeros(n),
    ])
    R = center.rotation
    pts = local @ R.T + center.position
    pts[:, 2] = scene.table.height
    return pts



def spoon_targets(tip, heading: float, pitch: float = 0.0, roll: float = 0.0):
    """Tracked-point targets and tray normal for a spoon pose given by its tip and angles.

    Parameters
    ----------
    tip : array_like, shape (3,)
        Tip position, metres.
    heading : float
        Horizontal direction from the hand point to the tip, radians from +x
        toward +y.
    pitch : float
        Tip-down angle of the handle below horizontal, radians (0 = level).
    roll : float
        Rotation of the tray about the handle, radians; positive tilts the
        tray normal toward the right of the heading (pouring to that side).

    Returns
    -------
    points : ndarray, shape (2, 3)
        Targets of the hand point and the tip, metres.
    up : ndarray, shape (3,)
        Target direction of the tray normal (the tool's z axis).
    """
    tip = np.asarray(tip, float)
    ch, sh, cp, sp = np.cos(heading), np.sin(heading), np.cos(pitch), np.sin(pitch)
    d = np.array([ch * cp, sh * cp, -sp])
    up0 = np.array([ch * sp, sh * sp, cp])
    up = np.cos(roll) * up0 + np.sin(roll) * np.cross(d, up0)
    return np.stack([tip - robot.SPOON_LENGTH * d, tip]), up


def solve_free_ik(checker, targets, up=None, rng=None, starts: int = 8, tol: float = 2e-3,
                  up_tol: float = np.radians(5.0), min_clearance: float = 0.003, q0=None, **ik):
    """Collision-free inverse kinematics from several starts, keeping the clearest solution.

    Parameters
    ----------
    checker : dgmp.collision.Checker
        The scene's fast checker (its tool is used).
    targets : array_like, shape (N, P, 3) or (P, 3)
        Tracked-point targets, metres.
    up : array_like, shape (N, 3) or (3,), optional
        Target tool z axis (see :func:`dgmp.robot.solve_ik`).
    rng : numpy.random.Generator, optional
        Source of the random starts (default ``numpy.random.default_rng(0)``).
    starts : int
        Number of random starts (besides :data:`dgmp.robot.REST_Q` and ``q0``).
    tol : float
        Largest accepted point error, metres.
    up_tol : float
        Largest accepted angle between the tool z axis and ``up``, radians.
    min_clearance : float
        Smallest accepted checker clearance, metres.
    q0 : array_like, shape (N, 6) or (6,), optional
        An extra start (e.g. the previous keyframe).
    **ik
        Passed to :func:`dgmp.robot.solve_ik`.

    Returns
    -------
    Q : ndarray, shape (N, 6)
        Best solutions (largest clearance among the accepted), radians.
    ok : ndarray of bool, shape (N,)
        Whether an accepted solution was found.
    clearance : ndarray, shape (N,)
        Checker clearance of the returned solutions, metres.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    targets = np.asarray(targets, float)
    if targets.ndim == 2:
        targets = targets[None]
    n = len(targets)
    tool = checker.tool
    seeds = [robot.REST_Q] + ([] if q0 is None else [q0])
    seeds += [rng.uniform(robot.LOWER, robot.UPPER, size=(n, 6)) for _ in range(starts)]
    best_Q = np.repeat(robot.REST_Q[None], n, axis=0)
    best_c = np.full(n, -np.inf)
    ok = np.zeros(n, bool)
    for seed in seeds:
        Q, err = robot.solve_ik(targets, tool, seed, up=up, **ik)
        good = err < tol
        if up is not None:
            z = robot.fk(Q, tool).frames[:, -1, :3, 2]
            u = np.broadcast_to(np.asarray(up, float), (n, 3))
            good &= np.einsum("ni,ni->n", z, u) > np.cos(up_tol)
        c = checker.clearance(Q)
        good &= c >= min_clearance
        better = good & (c > best_c)
        best_Q[better], best_c[better] = Q[better], c[better]
        ok |= good
    return best_Q, ok, np.where(ok, best_c, np.nan)


def example_poses(scene: Scene, checker, rng=None) -> dict[str, np.ndarray]:
    """One collision-free configuration each for dipping, carrying level and pouring (sugar task).

    * ``scoop``: the tip 2.2 cm above the bowl's base, 1.2 cm past its axis,
      the handle pitched 35 degrees down (headings 0-20 degrees tried);
    * ``carry``: the tip 10 cm above the table half-way from the bowl to the
      cup, the spoon level (headings 20-60 degrees);
    * ``pour``: the tip 8.5 cm above the cup's base (2.5 cm over its rim),
      the handle level and the tray rolled 70 degrees (headings 30-80).

    Parameters
    ----------
    scene : Scene
        A sugar scene.
    checker : dgmp.collision.Checker
        Its checker (spoon).
    rng : numpy.random.Generator, optional
        Source of IK starts.

    Returns
    -------
    dict of str to ndarray, shape (6,)
        ``"rest"``, ``"scoop"``, ``"carry"``, ``"pour"`` configurations, radians.

    Raises
    ------
    ValueError
        If no collision-free solution is found for one of them.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    bowl, cup = scene.landmarks["bowl"].position, scene.landmarks["cup"].position
    deg = np.radians
    wanted = {
        "scoop": [(bowl + [0.012 * np.cos(h), 0.012 * np.sin(h), 0.022], h, deg(35), 0.0)
                  for h in deg([0, 10, 20])],
        "carry": [((bowl + cup) / 2 + [0.0, 0.0, 0.10], h, 0.0, 0.0) for h in deg(np.arange(20, 70, 10))],
        "pour": [(cup + [0.0, 0.0, 0.085], h, 0.0, r) for r in deg([70, -70])
                 for h in deg(np.arange(30, 90, 10))],
    }
    out = {"rest": robot.REST_Q.copy()}
    for name, poses in wanted.items():
        targets, ups = zip(*(spoon_targets(*p) for p in poses))
        Q, ok, clearance = solve_free_ik(checker, np.array(targets), np.array(ups), rng=rng,
                                         starts=8, iters=150)
        if not ok.any():
            raise ValueError(f"scene: no collision-free {name} pose found")
        out[name] = Q[np.nanargmax(np.where(ok, clearance, np.nan))]
    return out
