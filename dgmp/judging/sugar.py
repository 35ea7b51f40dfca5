"""The grain judges: where a plan's teaspoonful ends up, and the fast judge validated against
the reference.

:func:`simulate_sugar` judges a trajectory by simulating every grain of a level
teaspoonful (``judge="reference"``, :func:`dgmp.world.sim.simulate_grains`, tens of seconds per
plan) or by :func:`fast_judge` (``judge="fast"``, a fraction of a second).  This module holds what the fast judge rests on
and how it is checked:

* :func:`tilt_spill`, :func:`tilt_spill_curve`: the filled spoon (the reference physics, no
  robot) tilted slowly to a static tilt and held; the fraction of the grains that leave it.
  Measured for a roll about the spoon's long axis (tool x, grains leave over the side) and a
  pitch about its cross axis (tool y, tip down, grains leave over the tip).
* :data:`CURVE_FILE`: both curves, measured once (``python -m dgmp.judging.sugar curves``) and
  committed; :func:`spill_curves` reads them.
* :func:`fast_judge`: the curves applied to the spoon's tilt against the apparent gravity
  along the trajectory, and ballistic flights (ray casts in the PyBullet world) of the grains
  that leave, to tell cup, bowl and spilled apart.
* :func:`agreement`: both judges on a set of trajectories, and their confusion matrix.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb

from dgmp import files
from dgmp.world import robot, sim
from dgmp.world.scene import BOWL, CUP, Scene

__all__ = ["JUDGES", "simulate_sugar", "TiltSpill", "tilt_spill", "tilt_spill_curve", "CURVE_FILE", "spill_curves",
           "spilled_by_tilt", "fast_judge", "tilted_carry", "validation_set", "validation_plans", "agreement_problems",
           "AGREEMENT_MIN", "AGREEMENT_MAX_MISSED",
           "save_validation_plans", "PLAN_DIR", "agreement",
           "confusion", "TILT_AXES"]

TILT_AXES = {"roll": np.array([1.0, 0.0, 0.0]), "pitch": np.array([0.0, 1.0, 0.0])}
"""Tilt axes in the tool frame, through the bowl's rim centre: ``roll`` about the spoon's long
axis (grains leave over the side), ``pitch`` about the cross axis, tip down."""

CURVE_FILE = Path(__file__).resolve().parents[2] / "data" / "sugar" / "tilt_spill.csv"
"""The committed tilt-spill curves (columns ``axis,tilt_deg,spilled_fraction,n_grains``)."""

TILT_SPEED = 90.0
"""Tilting speed of the static-tilt test, degrees per second (a quarter turn in one second)."""
TILT_HOLD = 1.0
"""Seconds the spoon is held at its tilt before the grains are counted."""


@dataclass
class TiltSpill:
    """A tilt-spill curve (:func:`tilt_spill_curve`).

    Attributes
    ----------
    axis : str
        ``"roll"`` or ``"pitch"`` (:data:`TILT_AXES`).
    tilts : ndarray, shape (K,)
        Static tilts, degrees.
    spilled : ndarray, shape (K,)
        Fraction of the teaspoonful's grains out of the spoon after the hold.
    n_grains : int
        Grains in the teaspoonful.
    seconds : float
        Wall-clock time of the measurement.
    """

    axis: str
    tilts: np.ndarray
    spilled: np.ndarray
    n_grains: int
    seconds: float

    @property
    def threshold(self) -> float:
        """The first tilt (degrees) at which a grain left the spoon (NaN if none did)."""
        hit = np.nonzero(self.spilled > 0)[0]
        return float(self.tilts[hit[0]]) if len(hit) else float("nan")


def _tilted(axis: np.ndarray, angle: float) -> np.ndarray:
    """Tool pose (4, 4): rotated by ``angle`` (radians) about ``axis`` through the rim centre, 0.3 m up."""
    from scipy.spatial.transform import Rotation

    c = robot.SPOON_BOWL.center
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(axis * angle).as_matrix()
    T[:3, 3] = c - T[:3, :3] @ c + [0.0, 0.0, 0.3]
    return T


def tilt_spill(tilt: float, axis: str = "roll", seed: int = sim.FILL_SEED,
               speed: float = TILT_SPEED, hold: float = TILT_HOLD) -> tuple[int, int]:
    """Tilt the level teaspoonful to ``tilt`` degrees, hold it, count the grains that left.

    The spoon alone (the concave mesh of :func:`dgmp.world.robot.spoon_mesh`, no robot, nothing
    below it) starts level with :func:`dgmp.world.sim.spoon_fill` settled in it, turns at ``speed``
    about the axis :data:`TILT_AXES` ``[axis]`` through the rim centre, and is held at the
    tilt for ``hold`` seconds; the grain physics is the reference judge's.  Grains more than
    5 cm from the rim centre have left for good and are removed.

    Parameters
    ----------
    tilt : float
        Final tilt, degrees, in [0, 180].
    axis : str
        ``"roll"`` or ``"pitch"``.
    seed : int
        Seed of the teaspoonful.
    speed : float
        Tilting speed, degrees per second.
    hold : float
        Seconds held at the tilt.

    Returns
    -------
    spilled, n_grains : int
        Grains out of the spoon after the hold, and grains in the teaspoonful.
    """
    if axis not in TILT_AXES:
        raise ValueError(f"axis: expected one of {sorted(TILT_AXES)}, got {axis!r}")
    if not 0.0 <= tilt <= 180.0:
        raise ValueError(f"tilt: expected degrees in [0, 180], got {tilt!r}")
    if speed <= 0 or hold < 0:
        raise ValueError(f"speed, hold: expected speed > 0 and hold >= 0, got {speed!r}, {hold!r}")
    fill = sim.spoon_fill(seed)
    u = TILT_AXES[axis]
    center = robot.SPOON_BOWL.center
    c = pb.connect(pb.DIRECT)
    try:
        sim._grain_engine(c)
        spoon = sim._spoon_body(c)
        T = _tilted(u, 0.0)
        grains = sim._add_grains(c, fill @ T[:3, :3].T + T[:3, 3])
        omega = np.radians(speed)
        ramp = np.radians(tilt) / omega
        steps = int(np.ceil((ramp + hold) * sim.SIM_RATE))
        gone = 0
        for i in range(steps):
            now = i / sim.SIM_RATE
            angle = min(now, ramp) * omega
            T = _tilted(u, angle)
            w = T[:3, :3] @ u * (omega if now < ramp else 0.0)
            pivot = T[:3, :3] @ center + T[:3, 3]
            sim._move_spoon(c, spoon, T, np.cross(w, T[:3, 3] - pivot), w)
            pb.stepSimulation(physicsClientId=c)
            if i % 50 == 49:
                P = sim._positions(c, grains)
                far = np.linalg.norm(P - pivot, axis=1) > 0.05
                for g in np.asarray(grains)[far]:
                    pb.removeBody(int(g), physicsClientId=c)
                gone += int(far.sum())
                grains = [g for g, f in zip(grains, far) if not f]
        P = sim._positions(c, grains)
        local = (P - T[:3, 3]) @ T[:3, :3]
        left = gone + int(np.sum(~sim.in_spoon(local)))
    finally:
        pb.disconnect(c)
    return left, len(fill)


def tilt_spill_curve(tilts=np.arange(0.0, 91.0, 5.0), axis: str = "roll",
                     seed: int = sim.FILL_SEED, speed: float = TILT_SPEED,
                     hold: float = TILT_HOLD) -> TiltSpill:
    """The fraction of the teaspoonful spilled at each static tilt (:func:`tilt_spill`).

    Parameters
    ----------
    tilts : array_like, shape (K,)
        Tilts, degrees.
    axis, seed, speed, hold
        As in :func:`tilt_spill`.

    Returns
    -------
    TiltSpill
    """
    clock = _time.perf_counter()
    tilts = np.asarray(tilts, float).ravel()
    if not len(tilts):
        raise ValueError("tilts: expected at least one tilt")
    out, n = [], 0
    for a in tilts:
        left, n = tilt_spill(float(a), axis, seed, speed, hold)
        out.append(left / n)
    return TiltSpill(axis, tilts, np.array(out), n, _time.perf_counter() - clock)


_CURVES: dict = {}


def spill_curves(path=CURVE_FILE) -> dict[str, TiltSpill]:
    """The committed tilt-spill curves, ``{"roll": TiltSpill, "pitch": TiltSpill}``.

    Made by ``python -m dgmp.judging.sugar curves`` (:func:`tilt_spill_curve` every 5 degrees from 0
    to 90 for both axes); a test re-measures some of their points.
    """
    path = Path(path)
    key = str(path)
    if key not in _CURVES:
        import csv

        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        curves = {}
        for axis in TILT_AXES:
            r = [row for row in rows if row["axis"] == axis]
            if not r:
                raise ValueError(f"path: {path} has no rows for axis {axis!r}")
            tilts = np.array([float(x["tilt_deg"]) for x in r])
            order = np.argsort(tilts)
            curves[axis] = TiltSpill(axis, tilts[order],
                                     np.array([float(x["spilled_fraction"]) for x in r])[order],
                                     int(r[0]["n_grains"]), float("nan"))
        _CURVES[key] = curves
    return _CURVES[key]


def spilled_by_tilt(tilt, downhill, curves=None) -> np.ndarray:
    """Fraction of the teaspoonful a static tilt spills, from the measured curves.

    Parameters
    ----------
    tilt : array_like, shape (N,)
        Angle between the spoon's rim normal (tool z) and the apparent "up", degrees.
    downhill : array_like, shape (N,)
        Direction the apparent gravity pulls the grains in the rim plane, radians from tool x.
    curves : dict, optional
        :func:`spill_curves` (the default).

    Returns
    -------
    ndarray, shape (N,)
        ``cos^2 * pitch(tilt) + sin^2 * roll(tilt)`` of the downhill direction (each curve
        interpolated linearly in the tilt); 1 past 90 degrees (an upturned spoon keeps no
        loose grains).
    """
    curves = spill_curves() if curves is None else curves
    tilt = np.asarray(tilt, float)
    c2 = np.cos(np.asarray(downhill, float)) ** 2
    roll, pitch = curves["roll"], curves["pitch"]
    f = (c2 * np.interp(tilt, pitch.tilts, pitch.spilled)
         + (1.0 - c2) * np.interp(tilt, roll.tilts, roll.spilled))
    return np.where(tilt > 90.0, 1.0, np.clip(f, 0.0, 1.0))


FAST_RATE = 100.0
"""Samples per second of the fast judge's look at the spoon's motion."""


def _rim_point(downhill: float) -> np.ndarray:
    """The rim point (3,), tool frame, in the downhill direction, one grain radius outside."""
    B = robot.SPOON_BOWL
    a, b = B.semi_axes
    d = np.array([np.cos(downhill), np.sin(downhill)])
    s = 1.0 / np.sqrt((d[0] / a) ** 2 + (d[1] / b) ** 2)
    return np.array([B.center[0] + (s + sim.GRAIN_RADIUS) * d[0], (s + sim.GRAIN_RADIUS) * d[1],
                     B.depth + sim.GRAIN_RADIUS])


def _first_hit(c: int, path: np.ndarray, robot_body: int, tool_link: int):
    """First hit (segment index, ray result) along a polyline (M, 3), the spoon itself skipped."""
    hits = pb.rayTestBatch(path[:-1].tolist(), path[1:].tolist(), physicsClientId=c)
    for s, h in enumerate(hits):
        start = path[s]
        for _ in range(8):
            if h[0] < 0:
                break
            if not (h[0] == robot_body and h[1] == tool_link):
                frac = (np.linalg.norm(np.array(h[3]) - path[s])
                        / max(np.linalg.norm(path[s + 1] - path[s]), 1e-12))
                return s, (h[0], h[1], frac, h[3])
            d = path[s + 1] - np.array(h[3])
            if np.linalg.norm(d) < 1e-6:
                break
            start = np.array(h[3]) + 1e-4 * d / np.linalg.norm(d)
            h = pb.rayTest(start.tolist(), path[s + 1].tolist(), physicsClientId=c)[0]
    return None


def fast_judge(world, t, q, fill_time: float, *, seed: int = sim.FILL_SEED, settle: float = 1.0,
               record: bool = False, curves=None) -> sim.SugarResult:
    """Judge a trajectory from the measured tilt-spill curves (the fast judge).

    The rule, stated: the spoon's motion after ``fill_time`` is sampled at :data:`FAST_RATE`
    (forward kinematics of the executed joint motion, :func:`dgmp.world.sim.executed_motion`, as the
    reference executes it); the apparent gravity at the bowl's rim centre is g minus its
    acceleration (finite differences).  Its angle to the rim normal is the tilt, its direction in the
    rim plane the downhill direction, and :func:`spilled_by_tilt` the fraction of the grains a
    static tilt of that size spills.  Spilling is irreversible: by each moment the spoon has
    lost the largest fraction reached so far (top grains of the fill first).  A grain leaves
    from the rim, one grain radius outside, in the downhill direction of that moment, with
    the rim's velocity, and flies ballistically; the first thing its path meets in the
    PyBullet world (ray casts, the robot posed at the moment it left; the spoon excluded)
    says where it ends: inside the cup's or the bowl's cavity, or spilled on what it hit.
    Grains never reached by the curve stay in the spoon.

    Parameters
    ----------
    world : dgmp.world.sim.World
        The world holding the spoon (its joint state is restored to the trajectory's end).
    t : ndarray, shape (K,)
        Seconds, strictly increasing.
    q : ndarray, shape (K, 6)
        Joint angles, radians.
    fill_time : float
        When the spoon leaves the sugar bed full, seconds.
    seed : int
        Seed of the teaspoonful (:func:`dgmp.world.sim.spoon_fill`).
    settle : float
        Seconds after the end, the last command held (the servos bring the spoon to rest).
    record : bool
        Keep the counts over time.
    curves : dict, optional
        Tilt-spill curves (default :func:`spill_curves`).

    Returns
    -------
    dgmp.world.sim.SugarResult
        With ``judge="fast"``; falling grains are counted as spilled in the history until
        they land.
    """
    clock = _time.perf_counter()
    t, q = sim.trajectory(t, q)
    fill = sim.spoon_fill(seed)
    n = len(fill)
    dt = 1.0 / FAST_RATE
    te, QE, _ = sim.executed_motion(t, q, sim.SIM_RATE, hold=settle)
    step = int(round(sim.SIM_RATE / FAST_RATE))
    keep = np.arange(int(np.searchsorted(te, fill_time - 1e-9)), len(te), step)
    if len(keep) < 3:
        keep = np.arange(max(len(te) - 3, 0), len(te))
    ts, Q = te[keep], QE[keep]
    T = robot.fk(Q).frame("tool")
    center = T[:, :3, :3] @ robot.SPOON_BOWL.center + T[:, :3, 3]
    vel = np.gradient(center, ts, axis=0)
    acc = np.gradient(vel, ts, axis=0)
    g_app = np.array([0.0, 0.0, -9.81]) - acc
    down = np.einsum("nji,nj->ni", T[:, :3, :3], g_app / np.linalg.norm(g_app, axis=1)[:, None])
    tilt = np.degrees(np.arccos(np.clip(-down[:, 2], -1.0, 1.0)))
    downhill = np.arctan2(down[:, 1], down[:, 0])
    frac = np.maximum.accumulate(spilled_by_tilt(tilt, downhill, curves))
    n_out = np.floor(frac * n + 1e-9).astype(int)
    order = np.argsort(-fill[:, 2], kind="stable")          # the top of the fill leaves first
    where = np.array(["spoon"] * n, dtype=object)
    final = fill @ T[-1, :3, :3].T + T[-1, :3, 3]
    landed_at = np.full(n, np.inf)
    spilled_on: dict[str, int] = {}
    c = world.client
    body, tool_link = world.robot, world.link_index["tool"]
    names = sim._body_names(world)
    vessels = {b: (name, v) for b, name, v in ((world.bowl, "bowl", BOWL), (world.cup, "cup", CUP))
               if b is not None}
    taus = np.linspace(0.0, 0.6, 61)
    try:
        for i in np.nonzero(np.diff(np.concatenate([[0], n_out])))[0]:
            leaving = order[(n_out[i - 1] if i else 0):n_out[i]]
            world.set_q(Q[i])
            p0 = T[i, :3, :3] @ _rim_point(downhill[i]) + T[i, :3, 3]
            j = min(i + 1, len(ts) - 1)
            p1 = T[j, :3, :3] @ _rim_point(downhill[i]) + T[j, :3, 3]
            jm = max(i - 1, 0)
            pm = T[jm, :3, :3] @ _rim_point(downhill[i]) + T[jm, :3, 3]
            v0 = (p1 - pm) / max(ts[j] - ts[jm], dt)
            path = p0 + np.outer(taus, v0) + 0.5 * np.outer(taus ** 2, [0.0, 0.0, -9.81])
            hit = _first_hit(c, path, body, tool_link)
            if hit is None:
                place, on, point, tau = "spilled", "other", path[-1], taus[-1]
            else:
                s, h = hit
                point = np.array(h[3])
                tau = taus[s] + h[2] * (taus[s + 1] - taus[s])
                if h[0] in vessels:
                    name, v = vessels[h[0]]
                    lm = world.scene.landmarks[name]
                    inside = sim.in_vessel(point[None], lm, v, slack=0.001)[0]
                    place, on = (name, None) if inside else ("spilled", name)
                else:
                    place, on = "spilled", names.get(h[0], "other")
            for g in leaving:
                where[g] = place
                final[g] = point + [0.0, 0.0, sim.GRAIN_RADIUS]
                landed_at[g] = ts[i] + tau
                if on is not None:
                    spilled_on[on] = spilled_on.get(on, 0) + 1
    finally:
        world.set_q(q[-1])
    where = list(where)
    counts = {key: int(sum(w == key for w in where)) for key in ("cup", "spoon", "bowl", "spilled")}
    history = None
    if record:
        h_t = np.arange(fill_time, t[-1] + settle + 1e-9, 0.05)
        left = n_out[np.clip(np.searchsorted(ts, h_t, side="right") - 1, 0, len(ts) - 1)]
        history = {"t": h_t, "spoon": n - left}
        for key in ("cup", "bowl"):
            m = np.array([w == key for w in where])
            history[key] = np.array([int(np.sum(m & (landed_at <= x))) for x in h_t])
        history["spilled"] = n - history["spoon"] - history["cup"] - history["bowl"]
    return sim.SugarResult(
        n_grains=n, in_cup=counts["cup"], in_spoon=counts["spoon"], in_bowl=counts["bowl"],
        spilled=counts["spilled"], spilled_on=spilled_on, fill_time=float(fill_time),
        where=where, final_positions=final, history=history, vessels=sim._vessel_info(world),
        judge="fast", seconds=_time.perf_counter() - clock)


JUDGES = ("reference", "fast")
"""The grain judges of :func:`simulate_sugar`."""


def simulate_sugar(world, t, q, fill_time: float, *, judge: str = "fast", seed: int = sim.FILL_SEED,
                   settle: float = 1.0, record: bool = False, render_at=(),
                   camera="close") -> sim.SugarResult:
    """Where the teaspoonful a trajectory scooped ends up: cup, spoon, bowl or spilled.

    At ``fill_time`` (the moment the plan's spoon leaves the sugar bed, decided by the caller) the
    spoon holds the settled level teaspoonful :func:`dgmp.world.sim.spoon_fill` (``seed``), moving
    with the spoon.  From then on the trajectory is executed to its end and held for ``settle``
    seconds (the servos bring the robot to rest, :func:`dgmp.world.sim.executed_motion`), and every
    grain is placed.

    ``judge="reference"``: every grain is simulated in PyBullet (spheres of
    :data:`dgmp.world.sim.GRAIN_RADIUS`, :data:`dgmp.world.sim.GRAIN_MASS`,
    :data:`dgmp.world.sim.GRAIN_FRICTION`, :data:`dgmp.world.sim.GRAIN_ROLLING_FRICTION`, no
    restitution; :data:`dgmp.world.sim.SIM_RATE` steps per second and
    :data:`dgmp.world.sim.SIM_SOLVER_ITERATIONS` solver iterations).  The robot executes the
    trajectory through the servo model of :func:`dgmp.world.sim.executed_motion` (its joints set
    every step, with their velocities); the spoon is a separate static concave triangle mesh
    (:func:`dgmp.world.robot.spoon_mesh`) moved every step by a pose and velocity reset to the
    robot's tool link, whose own collision shapes are kept out of the grains' way.  The robot does
    not collide with the spoon body or the scene during the simulation (contacts are judged
    separately, e.g. by :func:`dgmp.judging.evaluate.contact_report`); grains collide with
    everything (the robot's body, table, chair, floor, vessels, obstacles).

    ``judge="fast"``: :func:`fast_judge`, the reference's tilt-spill curves
    applied to the spoon's tilt against the apparent gravity, with ballistic flights of the
    grains that leave.

    Parameters
    ----------
    world : World or Scene
        A :class:`dgmp.world.sim.World` holding the spoon (its state is restored afterwards: grains
        and the spoon body removed, gravity and engine parameters reset, collision filters
        restored), or a sugar scene to build one from.
    t : array_like, shape (K,)
        Seconds, strictly increasing.
    q : array_like, shape (K, 6)
        Joint angles, radians.
    fill_time : float
        When the spoon leaves the sugar bed full, seconds (within [t[0], t[-1]]).
    judge : str
        ``"fast"`` or ``"reference"``.
    seed : int
        Seed of the teaspoonful (:func:`dgmp.world.sim.spoon_fill`).
    settle : float
        Seconds simulated after the end of the trajectory.
    record : bool
        Keep the counts over time (:attr:`dgmp.world.sim.SugarResult.history`).
    render_at : sequence of float
        Times (seconds, on the clock of ``t``; those before ``fill_time`` are skipped) at which
        to render the scene with the grains (reference judge only).
    camera : dgmp.world.sim.Camera or str
        The camera of those images.

    Returns
    -------
    dgmp.world.sim.SugarResult
    """
    if judge not in JUDGES:
        raise ValueError(f"judge: expected one of {JUDGES}, got {judge!r}")
    own = isinstance(world, Scene)
    if own:
        world = sim.World(world, "spoon")
    try:
        if world.tool.name != "spoon":
            raise ValueError(f"world: the grain simulation needs the spoon, got {world.tool.name!r}")
        t, q = sim.trajectory(t, q)
        if not t[0] <= fill_time <= t[-1]:
            raise ValueError(f"fill_time: expected a time in [{t[0]}, {t[-1]}], got {fill_time!r}")
        if settle < 0:
            raise ValueError(f"settle: expected a non-negative number of seconds, got {settle!r}")
        if judge == "fast":
            return fast_judge(world, t, q, fill_time, seed=seed, settle=settle, record=record)
        return sim.simulate_grains(world, t, q, float(fill_time), seed, settle, record, render_at,
                                   camera)
    finally:
        if own:
            world.close()


def tilted_carry(t, q, tilt: float, start: float, end: float, ramp: float = 0.5) -> np.ndarray:
    """A trajectory with an injected wrist roll that tilts the spoon's rim normal by ``tilt`` degrees.

    The wrist yaw (the last joint) follows a trapezoid bump in time: up over ``ramp`` seconds
    from ``start``, held, back to the original by ``end``; its height is found by bisection so
    that the largest angle between the tool z axis and the vertical during the bump is
    ``tilt`` (the trajectory's own tilt included).

    Parameters
    ----------
    t : ndarray, shape (K,)
        Seconds.
    q : ndarray, shape (K, 6)
        Joint angles, radians.
    tilt : float
        Largest tilt during the bump, degrees (0 returns ``q`` unchanged).
    start, end, ramp : float
        Bump start and end and ramp duration, seconds.

    Returns
    -------
    ndarray, shape (K, 6)
    """
    q = robot.as_batch(q).copy()
    t = np.asarray(t, float)
    if t.shape != (len(q),):
        raise ValueError(f"t: expected {len(q)} times, got shape {t.shape}")
    if not (ramp > 0 and end - start >= 2 * ramp):
        raise ValueError(f"start, end, ramp: expected end - start >= 2 ramp > 0, got {start}, {end}, {ramp}")
    if tilt == 0:
        return q
    bump = np.clip((t - start) / ramp, 0, 1) * np.clip((end - t) / ramp, 0, 1)

    def tilt_of(amp):
        qq = q.copy()
        qq[:, 5] = q[:, 5] + amp * bump
        up = robot.fk(qq).frame("tool")[:, :3, 2]
        return np.degrees(np.arccos(np.clip(up[bump > 0, 2], -1, 1))).max(), qq

    best = None
    for sign in (1.0, -1.0):
        room = (robot.UPPER[5] - q[bump > 0, 5]).min() if sign > 0 else (q[bump > 0, 5] - robot.LOWER[5]).min()
        if tilt_of(sign * room)[0] < tilt:
            continue
        lo, hi = 0.0, float(room)
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if tilt_of(sign * mid)[0] < tilt:
                lo = mid
            else:
                hi = mid
        if best is None or hi < best[0]:
            best = (hi, tilt_of(sign * hi)[1])
    if best is None:
        raise ValueError(f"tilt: {tilt} degrees is out of the wrist's reach on this trajectory")
    return best[1]


def validation_set(demonstrations, tilts=(15.0, 25.0, 35.0, 45.0, 60.0)) -> list[dict]:
    """Trajectories both judges are run on: demonstrations and tilted carries.

    Every demonstration as recorded (scoop, carry, pour into the cup, up to the end of its
    ``unroll`` phase: the return to rest carries no sugar), and the first demonstration with its
    carry tilted by :func:`tilted_carry` to each of ``tilts`` (the bump over the middle 60% of
    the carry, ramps of a tenth of it).

    Parameters
    ----------
    demonstrations : list of dgmp.learning.demos.Demonstration
        Sugar demonstrations with ``scoop`` and ``carry`` phases.
    tilts : sequence of float
        Injected tilts, degrees.

    Returns
    -------
    list of dict
        Keys ``name``, ``scene``, ``t``, ``q``, ``fill_time`` (the end of the scoop).
    """
    from dgmp.world import tasks

    out = []
    for d in demonstrations:
        scene = tasks.nominal_scene("sugar")
        for name, pose in d.landmarks.items():
            scene = scene.with_landmark(name, pose)
        keep = d.t <= d.phases.get("unroll", (d.t[-1], d.t[-1]))[1] + 1e-9
        out.append({"name": d.name, "scene": scene, "t": d.t[keep], "q": d.q[keep],
                    "fill_time": float(d.phases["scoop"][1])})
    d, base = demonstrations[0], out[0]
    a, b = d.phases["carry"]
    for tilt in tilts:
        q = tilted_carry(base["t"], base["q"], tilt, a + 0.2 * (b - a), a + 0.8 * (b - a),
                         0.1 * (b - a))
        out.append({**base, "name": f"{d.name}, carry tilted {tilt:g} deg", "q": q})
    return out


PLAN_DIR = Path(__file__).resolve().parents[2] / "data" / "sugar" / "plans"
"""Planned trajectories of the judges' validation set (:func:`save_validation_plans`)."""


def save_validation_plans(plans_dir, cases, methods, per_method: int = 2, results=None,
                          out=PLAN_DIR) -> list[Path]:
    """Copy some saved plans of each method into the judges' validation set.

    For each method, the first ``per_method`` cases (in case-set order) whose plan scooped
    (a finite ``fill_time``); with ``results`` (the run's RESULTS table), that many among its
    successes and that many among its failures (spills and collisions alike).  Each is written to ``out/<case>-<method>.npz`` with its case's scene (JSON), ``t``, ``q``
    and ``fill_time``, so the set does not depend on a later run of the experiments.

    Parameters
    ----------
    plans_dir : str or Path
        Plans saved by :func:`dgmp.study.experiment.run_experiment` (``<case>-<method>.npz``).
    cases : list of (str, Scene)
        The case set those plans were made for (the development set, never the held-out one).
    methods : sequence of str
    per_method : int
    results : pandas.DataFrame, optional
        Columns ``case``, ``method``, ``success``.
    out : str or Path

    Returns
    -------
    list of Path
        The files written.
    """
    import json

    from dgmp import planning
    from dgmp.world import scene as scenes

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    verdict = {} if results is None else {
        (r.case, r.method): bool(r.success) for r in results.itertuples()}
    for method in methods:
        kept: dict = {}
        for cid, sc in cases:
            src = planning.plan_path(plans_dir, cid, method)
            group = verdict.get((cid, method))
            if kept.get(group, 0) >= per_method or not src.exists():
                continue
            plan = planning.load_plan(src)
            if not np.isfinite(plan["fill_time"]):
                continue
            kept[group] = kept.get(group, 0) + 1
            dst = out / src.name
            with files.atomic_path(dst, ".npz") as tmp, open(tmp, "wb") as fh:
                np.savez_compressed(fh, t=plan["t"], q=plan["q"], fill_time=plan["fill_time"],
                                    scene=json.dumps(scenes.to_json(sc)))
            written.append(dst)
    return written


def validation_plans(plan_dir=PLAN_DIR) -> list[dict]:
    """The planned trajectories saved by :func:`save_validation_plans`, as :func:`validation_set`
    returns trajectories (``name`` is ``<case>-<method>``)."""
    import json

    from dgmp.world import scene as scenes

    out = []
    for path in sorted(Path(plan_dir).glob("*.npz")):
        with np.load(path) as z:
            out.append({"name": path.stem,
                        "scene": scenes.from_json(json.loads(str(z["scene"])), str(path)),
                        "t": z["t"], "q": z["q"], "fill_time": float(z["fill_time"])})
    return out


def _judge_row(tr: dict, seed: int, judges=("reference", "fast")) -> dict:
    """One row of :func:`agreement`: the given judges on one trajectory."""
    from dgmp.judging import evaluate

    row = {"name": tr["name"]}
    with sim.World(tr["scene"], "spoon") as world:
        report = evaluate.contact_report(world, tr["t"], tr["q"])
        row["collides"] = bool(report.collided)
        for judge in judges:
            r = simulate_sugar(world, tr["t"], tr["q"], tr["fill_time"], judge=judge, seed=seed)
            row.update({"grains": r.n_grains, f"{judge}_spilled": r.spilled,
                        f"{judge}_cup": r.in_cup, f"{judge}_spoon": r.in_spoon,
                        f"{judge}_bowl": r.in_bowl, f"{judge}_seconds": round(r.seconds, 3)})
    return row


def agreement(trajectories, *, seed: int = sim.FILL_SEED, reference=None, jobs: int = 1):
    """Both judges on each trajectory, side by side.

    Parameters
    ----------
    trajectories : list of dict
        As :func:`validation_set` returns them.
    seed : int
        Seed of the teaspoonful.
    reference : pandas.DataFrame, optional
        Reference rows already measured (an earlier return value, e.g. read from
        ``data/sugar/agreement.csv``), used instead of simulating again for the names it has.
    jobs : int
        Processes (each trajectory is independent).

    Returns
    -------
    pandas.DataFrame
        One row per trajectory (index ``name``): ``grains``, ``reference_spilled``,
        ``reference_cup``, ``reference_spoon``, ``reference_bowl``, ``reference_seconds`` and
        the same for ``fast``, ``collides`` (the robot or the spoon contacts the scene:
        such a plan fails whatever its grains do, and the reference lets the spoon pass
        through the obstacle, which the fast judge does not see), and the verdicts
        ``reference_spills``, ``fast_spills`` (some grain spilled).
    """
    import pandas as pd
    from concurrent.futures import ProcessPoolExecutor

    known = set(reference.index) if reference is not None else set()
    judges = [("fast",) if tr["name"] in known else ("reference", "fast") for tr in trajectories]
    if jobs > 1:
        with ProcessPoolExecutor(jobs) as ex:
            rows = list(ex.map(_judge_row, trajectories, [seed] * len(trajectories), judges))
    else:
        rows = [_judge_row(tr, seed, j) for tr, j in zip(trajectories, judges)]
    for row in rows:
        if row["name"] in known:
            old = reference.loc[row["name"]]
            row.update({k: old[k] for k in old.index if k.startswith("reference_")
                        and not k.endswith("_spills")})
    df = pd.DataFrame(rows).set_index("name")
    counts = [f"{j}_{k}" for j in ("reference", "fast") for k in ("spilled", "cup", "spoon", "bowl")]
    df = df[["grains", *counts, "reference_seconds", "fast_seconds", "collides"]].astype(
        {**{k: int for k in counts}, "collides": bool})
    df["reference_spills"] = df["reference_spilled"] > 0
    df["fast_spills"] = df["fast_spilled"] > 0
    return df


AGREEMENT_MIN = 0.9
"""Agreement required of the fast judge on the collision-free validation trajectories: the same
verdict (some grain spilled or none) on at least this share of them..."""
AGREEMENT_MAX_MISSED = 0.05
"""...and no trajectory where the reference spills more than this share of the teaspoonful
and the fast judge spills nothing."""


def agreement_problems(table) -> list[str]:
    """Where an :func:`agreement` table falls short of :data:`AGREEMENT_MIN` and
    :data:`AGREEMENT_MAX_MISSED` on its collision-free rows (empty: the fast judge passes)."""
    free = table[~table["collides"].astype(bool)]
    same = free["reference_spills"] == free["fast_spills"]
    problems = []
    if len(free) and same.mean() < AGREEMENT_MIN:
        problems.append(f"same verdict on {int(same.sum())} of {len(free)} collision-free "
                        f"trajectories, below {AGREEMENT_MIN:.0%}")
    missed = free[(free["reference_spilled"] > AGREEMENT_MAX_MISSED * free["grains"])
                  & ~free["fast_spills"]]
    problems += [f"{name}: the reference spills {int(r.reference_spilled)} of {int(r.grains)} "
                 f"grains, the fast judge none" for name, r in missed.iterrows()]
    return problems


def confusion(table):
    """2 x 2 confusion matrix of the verdict "some grain spilled": reference rows, fast columns."""
    import pandas as pd

    m = pd.crosstab(table["reference_spills"].map({True: "spills", False: "no spill"}),
                    table["fast_spills"].map({True: "spills", False: "no spill"}))
    m = m.reindex(index=["no spill", "spills"], columns=["no spill", "spills"], fill_value=0)
    m.index.name, m.columns.name = "reference", "fast"
    return m


def _write_curves(path, tilts, jobs: int = 1) -> None:
    """Measure both curves at ``tilts`` (in ``jobs`` processes) and write :data:`CURVE_FILE`'s format."""
    import csv
    import io
    from concurrent.futures import ProcessPoolExecutor

    from dgmp.files import atomic_write_text

    tasks = [(float(a), axis) for axis in TILT_AXES for a in tilts]
    clock = _time.perf_counter()
    if jobs > 1:
        with ProcessPoolExecutor(jobs) as ex:
            results = list(ex.map(tilt_spill, *zip(*tasks)))
    else:
        results = [tilt_spill(a, axis) for a, axis in tasks]
    rows = [{"axis": axis, "tilt_deg": f"{a:g}", "spilled_fraction": f"{left / n:.6f}",
             "n_grains": n} for (a, axis), (left, n) in zip(tasks, results)]
    text = io.StringIO(newline="")
    w = csv.DictWriter(text, fieldnames=["axis", "tilt_deg", "spilled_fraction", "n_grains"])
    w.writeheader()
    w.writerows(rows)
    path = atomic_write_text(path, text.getvalue())
    print(f"{len(tasks)} tilts in {_time.perf_counter() - clock:.0f} s -> {path}")


def main(argv=None) -> int:
    """``python -m dgmp.judging.sugar {curves,plans,agreement}``: measure and save.

    ``curves`` writes :data:`CURVE_FILE` (both axes, every 5 degrees from 0 to 90);
    ``plans --from DIR`` copies plans of chapter 6's run on the development cases into
    :data:`PLAN_DIR` (:func:`save_validation_plans`); ``agreement`` writes
    ``data/sugar/agreement.csv`` (:func:`agreement` on :func:`validation_set` of the committed
    demonstrations and on :func:`validation_plans`).
    """
    import argparse

    repo = Path(__file__).resolve().parents[2]
    ap = argparse.ArgumentParser(prog="python -m dgmp.judging.sugar")
    ap.add_argument("what", choices=["curves", "plans", "agreement"])
    ap.add_argument("--out", default=None)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--reference", default=None,
                    help="agreement: a CSV with reference_* columns to reuse instead of simulating")
    ap.add_argument("--from", dest="source", default=str(repo / "book" / "results" / "sugar" / "plans"),
                    help="plans: the folder of saved plans (default: chapter 6's)")
    ap.add_argument("--cases", default=str(repo / "data" / "cases" / "sugar.json"),
                    help="plans: the case set of those plans (default: the development set)")
    ap.add_argument("--methods", nargs="+", default=["mcrrm", "mean", "rrt", "rrt-connect",
                                                      "mcrrm-repair"])
    ap.add_argument("--per-method", type=int, default=2,
                    help="plans: per method, this many successes and this many failures "
                         "(by the RESULTS.csv beside --from)")
    args = ap.parse_args(argv)
    if args.what == "curves":
        _write_curves(args.out or CURVE_FILE, np.arange(0.0, 91.0, 5.0), args.jobs)
    elif args.what == "plans":
        from dgmp.world import tasks

        import pandas as pd

        results = Path(args.source).parent / "RESULTS.csv"
        written = save_validation_plans(
            args.source, tasks.read_cases(args.cases), args.methods, args.per_method,
            pd.read_csv(results) if results.exists() else None, args.out or PLAN_DIR)
        print("\n".join(str(p) for p in written))
    else:
        from dgmp.learning import demos
        import pandas as pd

        ref = pd.read_csv(args.reference, index_col="name") if args.reference else None
        runs = validation_set(demos.load_demonstrations(repo / "data" / "demos" / "sugar"))
        table = agreement(runs + validation_plans(), reference=ref, jobs=args.jobs)
        from dgmp.files import atomic_write_text

        atomic_write_text(args.out or repo / "data" / "sugar" / "agreement.csv", table.to_csv())
        print(table.to_string())
        print(confusion(table).to_string())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
