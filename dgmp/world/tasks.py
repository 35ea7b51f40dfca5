"""The sugar-transfer and table-cleaning tasks: nominal scenes, obstacle presets, reachable poses.

Sec. 4 of the paper: the Nao sits at a table; in the sugar task it scoops
sugar from a bowl with a spoon and carries it, level, to a cup; in the
cleaning task it wipes the table along an S-shaped curve with a clump of paper
towel.  This module holds the nominal layouts (the scene of the
demonstrations), the paper's novel obstacles, the jar (Fig. 6) and the
canister (Fig. 7), and small inverse-kinematics helpers for task poses.

Layout (world frame of :mod:`dgmp.world.robot`: x forward, y left, z up, metres):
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
roll) into tracked-point targets and a spoon-bowl normal; :func:`solve_free_ik`
runs :func:`dgmp.world.robot.solve_ik` from several starts and keeps the clearest
collision-free solution; :func:`example_poses` gives one scoop, carry and pour
configuration.  Angles are radians.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dgmp.world import robot
from dgmp.world.collision import Checker
from dgmp.world.scene import (BOWL, CUP, Obstacle, Pose, Scene, Table, atomic_write_text,
                              check_keys, from_json, obstacle_mesh, read_text_file, to_json)

__all__ = [
    "TABLE", "NOMINAL_BOWL", "NOMINAL_CUP", "NOMINAL_CHAIR", "NOMINAL_WIPE_CENTER",
    "OBSTACLE_PRESETS", "nominal_scene", "obstacle", "wipe_curve", "spoon_targets", "solve_free_ik",
    "example_poses",
    "SUGAR_CASE_SEED", "SUGAR_HELDOUT_SEED", "CASE_GAP", "SUGAR_BLOCKING_SPOTS", "layout_problem",
    "blocking_spot", "sugar_cases", "write_cases", "read_cases", "CASES_KEYS", "CASE_KEYS",
    "SUGAR_BOWL_RADIUS", "SUGAR_APPROACH", "SUGAR_DIP", "SUGAR_SCOOP", "SUGAR_ABOVE_CUP",
    "SUGAR_POUR", "spoon_pose_targets", "sugar_keyframes", "sample_sugar_scene",
    "cleaning_keyframes", "CLEANING_CASE_SEED", "CLEANING_BOWL",
    "CLEANING_BOWL_OFFSET", "cleaning_case",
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
    """Tracked-point targets and spoon-bowl normal for a spoon pose given by its tip and angles.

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
        Rotation of the spoon bowl about the handle, radians; positive tilts the
        spoon-bowl normal toward the right of the heading (pouring to that side).

    Returns
    -------
    points : ndarray, shape (2, 3)
        Targets of the hand point and the tip, metres.
    up : ndarray, shape (3,)
        Target direction of the spoon-bowl normal (the tool's z axis).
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
    checker : dgmp.world.collision.Checker
        The scene's fast checker (its tool is used).
    targets : array_like, shape (N, P, 3) or (P, 3)
        Tracked-point targets, metres.
    up : array_like, shape (N, 3) or (3,), optional
        Target tool z axis (see :func:`dgmp.world.robot.solve_ik`).
    rng : numpy.random.Generator, optional
        Source of the random starts (default ``numpy.random.default_rng(0)``).
    starts : int
        Number of random starts (besides :data:`dgmp.world.robot.REST_Q` and ``q0``).
    tol : float
        Largest accepted point error, metres.
    up_tol : float
        Largest accepted angle between the tool z axis and ``up``, radians.
    min_clearance : float
        Smallest accepted checker clearance, metres.
    q0 : array_like, shape (N, 6) or (6,), optional
        An extra start (e.g. the previous keyframe).
    **ik
        Passed to :func:`dgmp.world.robot.solve_ik`.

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
      the handle level and the spoon bowl rolled 70 degrees (headings 30-80).

    Parameters
    ----------
    scene : Scene
        A sugar scene.
    checker : dgmp.world.collision.Checker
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


# ---------------------------------------------------------------------------
# Test-case sets (Sec. 4: "we created 27 test cases ... the sugar bowl's location varied within
# a 4 inch range and the obstacle was placed in a 2.5 inch range").

SUGAR_CASE_SEED = 2024
"""Seed of the committed case set ``data/cases/sugar.json`` (used while developing the planners)."""
SUGAR_HELDOUT_SEED = 2025
"""Seed of the held-out case set ``data/cases/sugar-heldout.json``: the same generator, another
seed, fixed before any of its cases was planned; those cases are used for nothing but reporting."""
CASE_GAP = 0.01
"""Smallest gap between the footprints of bowl, cup and obstacle, and to the table edges, metres."""
SUGAR_BLOCKING_SPOTS = {"jar": (0.284, -0.008), "canister": (0.259, 0.0)}
"""Where each preset obstacle blocks the demonstrated carry in the nominal scene (x, y), metres.

Made by ``dgmp.study.experiment.blocking_spots(model, demos)`` from the demonstrations in
``data/demos/sugar`` (:func:`blocking_spot` on their mean, blocking the carry while the dip and
the pour stay free), with the model learned on the sensed landmarks (chair, bowl, cup): the
committed case sets were drawn around these spots before the torso joined the model's landmarks.
With the torso the aligned mean moves the jar's spot by 8 mm, to (0.290, -0.013); the spots
stay as they were, so the case sets are the ones the planners were developed and reported on.  The tall canister can stand across the carry just beyond the bowl-cup
line; the low jar cannot block the carry anywhere without also blocking the dip or the pour
(the level spoon passes over it; only the forearm, on the robot's side of the line, comes
low), so its spot blocks the rest of the route, the return to rest, just beyond the line.
Stored so that the case generator does not need the demonstrations."""


def _footprint_radius(ob: Obstacle) -> float:
    """Radius of a circle on the table containing the obstacle's footprint, metres."""
    if ob.shape in ("cylinder", "sphere"):
        return float(ob.size["radius"])
    if ob.shape == "box":
        return 0.5 * float(np.hypot(*np.asarray(ob.size["extents"], float)[:2]))
    v = obstacle_mesh(ob).vertices
    return float(np.max(np.hypot(v[:, 0], v[:, 1])))


def _bottom(ob: Obstacle) -> float:
    """Height of the obstacle's lowest point (a lower bound for meshes: their centre), metres."""
    z = float(ob.pose.position[2])
    if ob.shape == "sphere":
        return z - float(ob.size["radius"])
    if ob.shape in ("cylinder", "box"):
        R = ob.pose.rotation
        if ob.shape == "cylinder":
            r, h = float(ob.size["radius"]), float(ob.size["height"])
            axis_z = abs(R[2, 2])
            return z - 0.5 * h * axis_z - r * np.sqrt(max(0.0, 1.0 - axis_z ** 2))
        return z - 0.5 * float(np.abs(R[2]) @ np.asarray(ob.size["extents"], float))
    return z


def layout_problem(scene: Scene, gap: float = CASE_GAP) -> str:
    """Why a sugar layout is not physically possible, or ``""`` when it is.

    Bowl, cup and the obstacles standing on the table (their lowest point at the table top)
    are discs on the table top (their largest horizontal radius); each must lie on the table
    at least ``gap`` inside its edges, and no two may come closer than ``gap``.  Obstacles
    above the table (a hanging lamp) are not checked.

    Parameters
    ----------
    scene : Scene
        A sugar scene.
    gap : float
        Metres.

    Returns
    -------
    str
        The first problem found (e.g. ``"jar overlaps bowl"``), empty if none.
    """
    discs = [("bowl", scene.landmarks["bowl"].position[:2], BOWL.radius),
             ("cup", scene.landmarks["cup"].position[:2], CUP.radius)]
    discs += [(ob.name, ob.pose.position[:2], _footprint_radius(ob)) for ob in scene.obstacles
              if _bottom(ob) <= scene.table.height + 1e-3]
    (x0, x1), (y0, y1) = scene.table.x_range, scene.table.y_range
    for name, (x, y), r in discs:
        if x - r < x0 + gap or x + r > x1 - gap or y - r < y0 + gap or y + r > y1 - gap:
            return f"{name} is not on the table"
    for i in range(len(discs)):
        for j in range(i + 1, len(discs)):
            (a, pa, ra), (b, pb, rb) = discs[i], discs[j]
            if np.hypot(*(pa - pb)) < ra + rb + gap:
                return f"{a} overlaps {b}"
    return ""


def blocking_spot(route_q, preset: str, scene: Scene | None = None, block=None, keep_free=None,
                  step: float = 0.005, lateral: float = 0.06,
                  gap: float = CASE_GAP) -> tuple[float, float]:
    """The spot where a preset obstacle blocks a demonstrated route the most.

    Candidates are a grid (spacing ``step``) around the straight line from the bowl to the cup:
    from the bowl's centre to the cup's, and up to ``lateral`` to either side of the line.  A
    candidate must stand clear of bowl and cup (:func:`layout_problem`) and must leave the
    configurations ``keep_free`` of the route collision-free (the dip and the pour: an
    obstacle there makes the task impossible, not harder).  Each is scored by the number of
    configurations ``block`` (the carry) the fast checker finds in collision with the obstacle
    in place; when no candidate blocks any of them, by the collisions of the whole route.  The
    highest score wins; ties go to the spot nearest the line, then to the one nearest its
    middle.

    Parameters
    ----------
    route_q : array_like, shape (T, 6)
        The route to block (the mean of the demonstrations), radians.
    preset : str
        A key of :data:`OBSTACLE_PRESETS`.
    scene : Scene, optional
        Default the nominal sugar scene.
    block, keep_free : array_like of int or bool, optional
        Indices (or masks) into ``route_q``: the part to block (default all of it) and the part
        that must stay free (default none).
    step, lateral, gap : float
        Metres.

    Returns
    -------
    tuple of float
        (x, y) of the obstacle's centre, metres.

    Raises
    ------
    ValueError
        If no candidate spot makes the route collide.
    """
    scene = nominal_scene("sugar") if scene is None else scene
    route_q = robot.as_batch(route_q)
    n = len(route_q)
    block_mask = np.ones(n, bool) if block is None else np.zeros(n, bool)
    if block is not None:
        block_mask[np.asarray(block)] = True
    keep_mask = np.zeros(n, bool)
    if keep_free is not None:
        keep_mask[np.asarray(keep_free)] = True
    a = scene.landmarks["bowl"].position[:2]
    b = scene.landmarks["cup"].position[:2]
    along = (b - a) / np.linalg.norm(b - a)
    normal = np.array([along[1], -along[0]])          # points away from the robot (+x side)
    s = np.arange(0.0, np.linalg.norm(b - a) + 1e-9, step)
    u = np.arange(-lateral, lateral + 1e-9, step)
    found = []                                          # (carry hits, all hits, |u|, |s - mid|, xy)
    for si in s:
        for ui in u:
            xy = a + si * along + ui * normal
            sc = scene.with_obstacles(obstacle(preset, xy, scene.table))
            if layout_problem(sc, gap):
                continue
            hit = Checker(sc).in_collision(route_q)
            if hit[keep_mask].any() or not hit.any():
                continue
            found.append((int(hit[block_mask].sum()), int(hit.sum()), round(abs(ui), 9),
                          abs(si - s[-1] / 2), (float(xy[0]), float(xy[1]))))
    if not found:
        raise ValueError(f"route_q: no spot near the bowl-cup line where a {preset} blocks it")
    use_block = any(f[0] > 0 for f in found)
    best = min(found, key=lambda f: (-(f[0] if use_block else f[1]), f[2], f[3]))
    return best[4]


def sugar_cases(n: int = 27, bowl_range: float = 0.1016, obstacle_range: float = 0.0635,
                presets=("jar", "canister"), seed: int = SUGAR_CASE_SEED, spots=None,
                gap: float = CASE_GAP, max_draws: int = 1000,
                prefix: str = "sugar") -> list[tuple[str, Scene]]:
    """Sugar test cases: the bowl moved, one novel obstacle across the carry (Sec. 4).

    Case i holds one obstacle, ``presets[i % len(presets)]`` (jar and canister alternate); its
    centre is drawn uniformly in a disc of diameter ``obstacle_range`` around that preset's
    blocking spot (:data:`SUGAR_BLOCKING_SPOTS`), and the bowl's centre uniformly in a disc of
    diameter ``bowl_range`` around its nominal place.  The paper's "within a 4 inch range" is
    read as the whole extent (a disc 4 in across), not a radius: the paper says "radius" for
    the demonstrations' bowl placement in the sentence before, and a 4-inch radius would put the
    bowl over the table's near edge.  A draw in which the objects overlap or leave the table
    (:func:`layout_problem`) is drawn again; the cup stays at its nominal place.

    The generator cannot make a case that is infeasible because the obstacle is too close to
    the rest pose (the paper's 3 of 27): with the default ranges the obstacle stays at least
    0.13 m from the robot at rest (:data:`dgmp.world.robot.REST_Q`; measured with the fast
    checker's obstacle pad, data/README.md). Other causes of infeasibility (no collision-free
    pose of the task, no level carry) are left to :func:`dgmp.judging.evaluate.feasibility`
    (chapter 6 prints its verdict for every case).

    Parameters
    ----------
    n : int
        Number of cases (the paper's 27).
    bowl_range, obstacle_range : float
        Diameters of the placement discs, metres (4 in and 2.5 in).
    presets : sequence of str
        Obstacle presets (keys of :data:`OBSTACLE_PRESETS`), used in turn.
    seed : int
        Seed of the placements.
    spots : dict of str to (x, y), optional
        Blocking spot of each preset (default :data:`SUGAR_BLOCKING_SPOTS`).
    gap : float
        Smallest gap between objects and to the table edges, metres.
    max_draws : int
        Draws allowed per case before giving up.
    prefix : str
        Start of the case ids (``"heldout"`` for :data:`SUGAR_HELDOUT_SEED`'s set, so that its
        ids, plan files and seeds differ from the committed set's).

    Returns
    -------
    list of (str, Scene)
        ``("<prefix>-00", scene), ...``.

    Raises
    ------
    ValueError
        For a bad argument, or when ``max_draws`` draws give no valid layout.
    """
    if int(n) != n or n < 1:
        raise ValueError(f"n: expected a positive integer, got {n!r}")
    if not isinstance(prefix, str) or not prefix:
        raise ValueError(f"prefix: expected a non-empty string, got {prefix!r}")
    for name, value in (("bowl_range", bowl_range), ("obstacle_range", obstacle_range)):
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")
    presets = tuple(presets)
    if not presets:
        raise ValueError("presets: expected at least one obstacle preset")
    spots = dict(SUGAR_BLOCKING_SPOTS if spots is None else spots)
    for p in presets:
        if p not in OBSTACLE_PRESETS:
            raise ValueError(f"presets: expected names from {sorted(OBSTACLE_PRESETS)}, got {p!r}")
        if p not in spots:
            raise ValueError(f"spots: no blocking spot for preset {p!r}")
    rng = np.random.default_rng(seed)
    base = nominal_scene("sugar")

    def in_disc(diameter):
        r = 0.5 * diameter * np.sqrt(rng.uniform())       # uniform over the disc's area
        a = rng.uniform(0.0, 2.0 * np.pi)
        return r * np.array([np.cos(a), np.sin(a)])

    width = len(str(n - 1))
    cases = []
    for i in range(int(n)):
        preset = presets[i % len(presets)]
        for _ in range(max_draws):
            # rounded to 0.1 mm (+ 0.0 turns -0.0 into 0.0)
            bowl_xy = np.round(NOMINAL_BOWL.position[:2] + in_disc(bowl_range), 4) + 0.0
            ob_xy = np.round(np.asarray(spots[preset], float) + in_disc(obstacle_range), 4) + 0.0
            sc = base.with_landmark("bowl", Pose([*bowl_xy, NOMINAL_BOWL.position[2]]))
            sc = sc.with_obstacles(obstacle(preset, ob_xy, sc.table))
            if not layout_problem(sc, gap):
                break
        else:
            raise ValueError(f"sugar_cases: no valid layout for case {i} in {max_draws} draws "
                             f"(bowl_range={bowl_range}, obstacle_range={obstacle_range})")
        cases.append((f"{prefix}-{i:0{width}d}", sc))
    return cases


def write_cases(path, cases) -> Path:
    """Write a case set as JSON (``{"cases": [{"id": ..., "scene": {...}}, ...]}``), atomically.

    One case per line, so that a changed case shows as a changed line.

    Parameters
    ----------
    path : str or Path
    cases : sequence of (str, Scene)

    Returns
    -------
    Path
    """

    ids = [cid for cid, _ in cases]
    if len(set(ids)) != len(ids):
        raise ValueError(f"cases: case ids must be unique, got {ids}")
    lines = [json.dumps({"id": str(cid), "scene": to_json(sc)}) for cid, sc in cases]
    return atomic_write_text(path, '{"cases": [\n' + ",\n".join(lines) + "\n]}\n")


CASES_KEYS = ("cases",)
"""The keys of a case-set file (``data/schema/cases.schema.json``)."""
CASE_KEYS = ("id", "scene")
"""The keys of one case."""


def read_cases(path, task: str | None = None) -> list[tuple[str, Scene]]:
    """Read and validate a case-set file (the ``CASES.json`` format of DESIGN.md).

    Parameters
    ----------
    path : str or Path
    task : str, optional
        When given, every scene must be of this task.

    Returns
    -------
    list of (str, Scene)

    Raises
    ------
    ValueError
        Naming the file and the field: unreadable or non-UTF-8 file, invalid JSON, an unknown
        key (:data:`CASES_KEYS`, :data:`CASE_KEYS`; the closest known one named), no ``cases`` list, an
        empty list, a case that is not an object, a missing, empty, non-string or repeated
        ``id``, a missing or invalid ``scene`` (validated by :func:`dgmp.world.scene.from_json`),
        a scene of another task.
    """
    path = Path(path)
    text = read_text_file(path, "case file")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if isinstance(data, dict):
        check_keys(data, CASES_KEYS, str(path))
    if not isinstance(data, dict) or "cases" not in data:
        raise ValueError(f"{path}: cases: missing field (expected an object "
                         '{"cases": [{"id": ..., "scene": {...}}, ...]})')
    items = data["cases"]
    if not isinstance(items, list) or not items:
        raise ValueError(f"{path}: cases: expected a non-empty list, got {items!r:.60}")
    out, seen = [], set()
    for i, item in enumerate(items):
        where = f"cases[{i}]"
        if not isinstance(item, dict):
            raise ValueError(f"{path}: {where}: expected an object with 'id' and 'scene', "
                             f"got {type(item).__name__}")
        check_keys(item, CASE_KEYS, str(path), where)
        cid = item.get("id")
        if not isinstance(cid, str) or not cid.strip():
            raise ValueError(f"{path}: {where}.id: expected a non-empty string, got {cid!r}")
        if cid in seen:
            raise ValueError(f"{path}: {where}.id: {cid!r} repeats an earlier case id")
        seen.add(cid)
        if "scene" not in item:
            raise ValueError(f"{path}: {where}.scene: missing field")
        sc = from_json(item["scene"], source=f"{path}: {where}.scene", base_dir=path.parent)
        if task is not None and sc.task != task:
            raise ValueError(f"{path}: {where}.scene.task: expected {task!r}, got {sc.task!r}")
        out.append((cid, sc))
    return out


# ---------------------------------------------------------------------------
# Demonstration keyframes (Sec. 3 and 4: what the demonstrator of dgmp.learning.demos moves the arm
# through).  Spoon poses are rows (tip x, y, z, heading, pitch, roll) in the world frame (metres,
# radians; the angles of spoon_targets); they are placed relative to the bowl and the cup.

SUGAR_BOWL_RADIUS = 0.06
"""Radius of the disc (metres) in which the demonstrations place the bowl around its nominal spot.

The paper moves the bowl "randomly within a 5 inch radius" (0.127 m) across the
demonstrations.  On our table a 0.127 m disc reaches over the table's near edge and into the
cup, and the seated stand-in cannot dip into its far part: with the demonstrator of
:mod:`dgmp.learning.demos`, bowl centres 0.127 m from nominal in 8 directions gave 4 layouts off the
table or overlapping the cup and 4 the robot could not scoop from; at 0.09 m 4 of the 6 valid
layouts worked, at 0.05-0.07 m all but one in 15.  The demonstrations use 0.06 m, a disc
entirely on the table, clear of the cup and within reach, and larger than the test cases'
(4 inches across, :func:`sugar_cases`)."""

SUGAR_APPROACH = np.array([-0.010, 0.0, 0.085])
"""Spoon tip above the bowl before dipping, in the bowl frame (x along the heading), metres."""
SUGAR_DIP = np.array([-0.005, 0.0, 0.025])
"""Spoon tip at the bottom of the dip, bowl frame (x along the heading), metres: 2 cm above the
bowl's floor, which the spoon bowl's collision spheres cannot come closer to."""
SUGAR_SCOOP = ((np.array([0.000, 0.0, 0.040]), np.radians(20.0)),
               (np.array([0.005, 0.0, 0.055]), np.radians(10.0)),
               (np.array([0.005, 0.0, 0.080]), 0.0))
"""The scoop: tip positions (bowl frame, x along the heading) and handle pitches after the dip;
the spoon bowl comes up level, its floor 3.5 cm above the rim."""
SUGAR_ABOVE_CUP = np.array([-0.010, 0.0, 0.100])
"""Level spoon tip above the cup at the end of the carry, cup frame (x along the heading)."""
SUGAR_POUR = np.array([0.022, -0.028, 0.090])
"""Spoon tip while pouring, cup frame (x along the heading), metres (4 cm above the rim)."""


def _heading_offset(offset, heading) -> np.ndarray:
    """Offsets (..., 3) given along the heading (x), left of it (y) and up (z), in the world."""
    offset = np.asarray(offset, float)
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([c * offset[..., 0] - s * offset[..., 1],
                     s * offset[..., 0] + c * offset[..., 1], offset[..., 2]], axis=-1)


def spoon_pose_targets(P):
    """Vectorised :func:`spoon_targets`: tracked-point targets and spoon-bowl normals of spoon poses.

    Parameters
    ----------
    P : array_like, shape (N, 6)
        Rows (tip x, y, z, heading, pitch, roll): metres and radians.

    Returns
    -------
    points : ndarray, shape (N, 2, 3)
        Targets of the hand point and the tip, metres.
    up : ndarray, shape (N, 3)
        Target spoon-bowl normals (the tool's z axis).
    """
    P = np.atleast_2d(np.asarray(P, float))
    tip, h, p, r = P[:, :3], P[:, 3], P[:, 4], P[:, 5]
    ch, sh, cp, sp = np.cos(h), np.sin(h), np.cos(p), np.sin(p)
    d = np.stack([ch * cp, sh * cp, -sp], axis=1)
    up0 = np.stack([ch * sp, sh * sp, cp], axis=1)
    up = np.cos(r)[:, None] * up0 + np.sin(r)[:, None] * np.cross(d, up0)
    return np.stack([tip - robot.SPOON_LENGTH * d, tip], axis=1), up


def sugar_keyframes(scene: Scene, bowl_heading: float, cup_heading: float, pour_heading: float,
                    pitch: float = np.radians(33.0), dip_depth: float = 0.0,
                    approach_height: float = 0.0, carry_height: float = 0.10,
                    carry_offset=(0.0, 0.0), cup_height: float = 0.0,
                    pour_roll: float = np.radians(-105.0)) -> dict[str, np.ndarray]:
    """Spoon poses of one sugar demonstration, relative to the bowl and the cup.

    ``approach`` (tip above the bowl, pitched down), ``dip`` (the spoon bowl in the sugar bowl below the rim),
    ``scoop1``, ``scoop2``, ``lift`` (the scoop: the spoon bowl comes up level out of the bowl),
    ``carry`` (a level via point between bowl and cup: the carrying height and the lateral route
    offset, the high-variance parts), ``above_cup`` (level over the cup) and ``pour`` (over the
    cup, the spoon bowl rolled about the handle).

    Parameters
    ----------
    scene : Scene
        A sugar scene (landmarks ``bowl`` and ``cup``).
    bowl_heading, cup_heading, pour_heading : float
        Spoon headings at the bowl, above the cup and while pouring, radians.
    pitch : float
        Handle pitch while dipping, radians (tip down).
    dip_depth, approach_height, cup_height : float
        Added to the heights of :data:`SUGAR_DIP`, :data:`SUGAR_APPROACH` and
        :data:`SUGAR_ABOVE_CUP` / :data:`SUGAR_POUR`, metres.
    carry_height : float
        Height of the tip above the table at the carry via point, metres.
    carry_offset : array_like, shape (2,)
        Horizontal offset of the via point from the middle of the bowl-cup line, metres.
    pour_roll : float
        Roll of the spoon bowl while pouring, radians (negative pours to the left of the heading).

    Returns
    -------
    dict of str to ndarray, shape (6,)
        Spoon poses (tip x, y, z, heading, pitch, roll), world frame.
    """
    bowl = scene.landmarks["bowl"].position
    cup = scene.landmarks["cup"].position

    def at(base, offset, heading, p, roll=0.0):
        return np.r_[base + _heading_offset(offset, heading), heading, p, roll]

    up = np.array([0.0, 0.0, 1.0])
    out = {"approach": at(bowl, SUGAR_APPROACH + approach_height * up, bowl_heading, pitch),
           "dip": at(bowl, SUGAR_DIP + dip_depth * up, bowl_heading, pitch)}
    for name, (offset, p) in zip(("scoop1", "scoop2", "lift"), SUGAR_SCOOP):
        out[name] = at(bowl, offset, bowl_heading, p)
    mid = 0.5 * (bowl + cup)
    via = np.r_[mid[:2] + np.asarray(carry_offset, float), scene.table.height + carry_height]
    out["carry"] = np.r_[via, 0.5 * (bowl_heading + cup_heading), 0.0, 0.0]
    out["above_cup"] = at(cup, SUGAR_ABOVE_CUP + cup_height * up, cup_heading, 0.0)
    out["pour"] = at(cup, SUGAR_POUR + cup_height * up, pour_heading, 0.0, pour_roll)
    return out


def sample_sugar_scene(rng, radius: float = SUGAR_BOWL_RADIUS, gap: float = CASE_GAP,
                       max_draws: int = 1000) -> Scene:
    """A demonstration scene: the bowl placed uniformly in a disc around its nominal spot.

    Parameters
    ----------
    rng : numpy.random.Generator
    radius : float
        Disc radius, metres (default :data:`SUGAR_BOWL_RADIUS`).
    gap : float
        Smallest gap of bowl and cup to each other and to the table edges
        (:func:`layout_problem`), metres; draws that break it are drawn again.
    max_draws : int
        Draws before giving up.

    Returns
    -------
    Scene
        The nominal sugar scene with the bowl moved (cup and chair fixed), positions rounded
        to 0.1 mm.
    """
    base = nominal_scene("sugar")
    for _ in range(max_draws):
        # Sec. 4: "We varied the placement of the sugar bowl randomly within a 5 inch radius".
        r = radius * np.sqrt(rng.uniform())                    # uniform over the disc's area
        a = rng.uniform(0.0, 2.0 * np.pi)
        xy = np.round(NOMINAL_BOWL.position[:2] + r * np.array([np.cos(a), np.sin(a)]), 4)
        sc = base.with_landmark("bowl", Pose([*xy, NOMINAL_BOWL.position[2]]))
        if not layout_problem(sc, gap):
            return sc
    raise ValueError(f"radius: no valid bowl placement within {radius} m in {max_draws} draws")


def cleaning_keyframes(scene: Scene, approach_height: float = 0.06, retreat_height: float = 0.06,
                       n: int = 200) -> dict[str, np.ndarray]:
    """Towel-point waypoints of one cleaning demonstration, relative to the ``table`` landmark.

    Parameters
    ----------
    scene : Scene
        A cleaning scene.
    approach_height, retreat_height : float
        Heights above the table of the towel point before lowering it onto the start of the wipe
        and after lifting it off the end, metres.
    n : int
        Points of the wipe.

    Returns
    -------
    dict of str to ndarray
        ``above_start`` (3,), ``wipe`` (n, 3) (the S of :func:`wipe_curve`, on the table top:
        the same relative to the table landmark in every demonstration) and ``above_end`` (3,),
        metres, world frame.
    """
    wipe = wipe_curve(scene, n)
    up = np.array([0.0, 0.0, 1.0])
    return {"above_start": wipe[0] + approach_height * up, "wipe": wipe,
            "above_end": wipe[-1] + retreat_height * up}


# ---------------------------------------------------------------------------
# The table-cleaning test scene (Sec. 4, Fig. 9: "During task execution, a new obstacle was put
# on the table").

CLEANING_CASE_SEED = 9
"""Seed of the optional jitter of :func:`cleaning_case` (Fig. 9 of the paper)."""
CLEANING_BOWL = {"radius": 0.03, "height": 0.04}
"""The cleaning task's novel bowl (bounding cylinder, metres): 6 cm across, 4 cm tall, sized to
the 16 x 10 cm S of :func:`wipe_curve` (the sugar bowl would cover most of the S)."""
CLEANING_BOWL_OFFSET = (0.035, 0.0)
"""Shift of the bowl from the middle of the S, metres: 3.5 cm away from the robot, so that it
stands across the middle crossing of the S (the towel's centre, 2.2 cm above its bottom point,
cannot pass there low) with the rest of the S free on the robot's side."""


def cleaning_case(radius: float = CLEANING_BOWL["radius"], height: float = CLEANING_BOWL["height"],
                  along: float = 0.5, offset=CLEANING_BOWL_OFFSET, jitter: float = 0.0,
                  seed: int = CLEANING_CASE_SEED, scene: Scene | None = None) -> Scene:
    """The cleaning scene with a bowl (its bounding cylinder) standing across the S-shaped wipe.

    The bowl's centre is the point of :func:`wipe_curve` at the fraction ``along`` of the
    wipe (0.5: the middle of the S, where the wiping path crosses the table landmark), moved
    by ``offset`` and by a uniform draw from a disc of diameter ``jitter`` (seeded).

    Parameters
    ----------
    radius, height : float
        The bowl's bounding cylinder, metres (default :data:`CLEANING_BOWL`; the ``"bowl"``
        preset is the sugar bowl, 12.4 cm across, nearly as wide as the whole S).
    along : float
        Where on the wipe, as a fraction of its points, 0 to 1.
    offset : array_like, shape (2,)
        Shift of the centre on the table (x, y), metres.
    jitter : float
        Diameter of the disc of the random shift, metres (0: none).
    seed : int
        Seed of the random shift.
    scene : Scene, optional
        The scene to add the obstacle to (default the nominal cleaning scene).

    Returns
    -------
    Scene
    """
    if not (np.isfinite(along) and 0.0 <= along <= 1.0):
        raise ValueError(f"along: expected a number in [0, 1], got {along!r}")
    if not (np.isfinite(jitter) and jitter >= 0):
        raise ValueError(f"jitter: expected a finite number >= 0, got {jitter!r}")
    base = nominal_scene("cleaning") if scene is None else scene
    n = 1001
    xy = wipe_curve(base, n)[int(round(along * (n - 1))), :2] + np.asarray(offset, float)
    if jitter > 0:
        rng = np.random.default_rng(seed)
        r = 0.5 * jitter * np.sqrt(rng.uniform())        # uniform over the disc's area
        a = rng.uniform(0.0, 2.0 * np.pi)
        xy = xy + r * np.array([np.cos(a), np.sin(a)])
    for name, value in (("radius", radius), ("height", height)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name}: expected a positive number, got {value!r}")
    x, y = np.round(xy, 4) + 0.0
    return base.with_obstacles(Obstacle("cylinder", Pose([x, y, base.table.height + height / 2]),
                                        {"radius": float(radius), "height": float(height)}, "bowl"))
