"""Table cleaning with a novel obstacle (Sec. 4, Fig. 9): the towel-table rule and the wipe's measures.

The paper's second task: the Nao wipes the table along an S-shaped curve with a clump of paper
towel; in execution a bowl, never seen in the six demonstrations, stands on the table, and
"to be successful, the robot needed to learn that the paper towel needed to be kept on the
surface of the table and avoid obstacles".  This module holds what that task needs beyond the
sugar task's pipeline:

* **The towel-table rule for planning** (:func:`cleaning_checker`).  The towel is soft and is
  pressed onto the table, so :mod:`dgmp.world.collision` and :mod:`dgmp.world.sim` never count its
  contact with the table (:func:`dgmp.world.robot.env_links`); but then nothing stops a plan from
  pushing the
  towel *through* the table top.  The planner's checker therefore uses
  ``Checker(scene, "towel", towel_depth=TOWEL_DEPTH)``: the towel sphere may rest on the table
  top and be pressed into it by at most :data:`TOWEL_DEPTH` (5 mm, twice the deepest press in
  the demonstrations, 2.4 mm); deeper is a collision.  Arm and hand are checked against the
  table as always, and the bowl, like every obstacle, counts for the towel too.
* **Measures of an executed wipe** (:func:`wipe_report`): the towel point's height above the
  table top at every aligned slot of the wiping section, the fraction of those slots with the
  towel on the surface (within :data:`ON_TABLE_TOL`), the slots where it lifts, how far it
  strays from the guiding path's towel point at the same slot, the smallest distance of the
  towel and of the whole robot to the obstacle (PyBullet, :func:`obstacle_clearance`), and how
  the planner's time alignment k(x) agrees with the plan's slots (the loop limitation, below).

The loop limitation
-------------------
MC-RRM aligns a new node in time by the slot of the nearest guide point, k(x) (Sec. 3.2.2).
The cleaning motion comes close to itself in joint space: it starts and ends at the same rest
pose, and the towel is lowered onto the start of the S and lifted off its end over the same
patch of table.  A configuration with the towel lifted above the middle of the S is then often
nearer to a guide point of the lowering or lifting than to one of the wipe, and a node there
gets a slot far from the moment it is used at.  :func:`wipe_report` measures this as
``|k(q_k) - t_k|`` over the plan's executed configurations.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dgmp.world import robot
from dgmp.world.collision import Checker
from dgmp.world.scene import Scene

__all__ = ["TOWEL_DEPTH", "ON_TABLE_TOL", "TRACK_TOL", "cleaning_checker", "towel_points",
           "towel_heights", "towel_depth_below", "slot_runs", "obstacle_clearance",
           "WipeReport", "wipe_report", "outcome", "CleaningRun", "run_cleaning", "runs_table",
           "time_gap_table"]

TOWEL_DEPTH = 0.005
"""How far the towel sphere may be pressed into the table top in a plan, metres."""
ON_TABLE_TOL = 0.005
"""The towel is on the table surface when its point is within this height of the top, metres."""
TRACK_TOL = 0.01
"""A wiping slot is wiped where the demonstrations wipe when the towel point is within this
horizontal distance of the guiding path's towel point at that slot, metres."""


def cleaning_checker(scene: Scene, towel_depth: float = TOWEL_DEPTH, **options) -> Checker:
    """The planner's collision checker for table cleaning: the towel may press the table, not pierce it.

    Parameters
    ----------
    scene : Scene
        A cleaning scene.
    towel_depth : float
        Largest allowed depth of the towel sphere below the table top, metres.
    **options
        Further :class:`dgmp.world.collision.Checker` arguments (``margin``, ...).

    Returns
    -------
    Checker
        ``Checker(scene, "towel", towel_depth=towel_depth, **options)``.
    """
    return Checker(scene, "towel", towel_depth=towel_depth, **options)


def towel_points(Q) -> np.ndarray:
    """The towel's tracked point (the bottom of the clump in the hand frame).

    Parameters
    ----------
    Q : array_like, shape (K, 6) or (6,)
        Joint angles, radians.

    Returns
    -------
    ndarray, shape (K, 3)
        World positions, metres.
    """
    return robot.tool_points(robot.as_batch(Q), "towel")[:, 0]


def towel_heights(Q, scene: Scene) -> np.ndarray:
    """Height of the towel point above the table top (negative: pressed into it).

    Parameters
    ----------
    Q : array_like, shape (K, 6) or (6,)
        Joint angles, radians.
    scene : Scene

    Returns
    -------
    ndarray, shape (K,)
        Metres.
    """
    return towel_points(Q)[:, 2] - scene.table.height


def towel_depth_below(Q, scene: Scene) -> np.ndarray:
    """How far the towel sphere's lowest point is below the table top where it is over the slab.

    The quantity the towel-table rule of :func:`cleaning_checker` bounds.

    Parameters
    ----------
    Q : array_like, shape (K, 6) or (6,)
        Joint angles, radians.
    scene : Scene

    Returns
    -------
    ndarray, shape (K,)
        Metres, >= 0 (0 when above the top or not over the table).
    """
    kin = robot.fk(robot.as_batch(Q), "towel").frames[:, -1]
    sphere = robot.TOOLS["towel"].shapes[0]
    centre = kin[:, :3, 3] + kin[:, :3, :3] @ sphere.center
    (x0, x1), (y0, y1) = scene.table.x_range, scene.table.y_range
    over = ((centre[:, 0] >= x0) & (centre[:, 0] <= x1) & (centre[:, 1] >= y0)
            & (centre[:, 1] <= y1))
    depth = scene.table.height - (centre[:, 2] - sphere.radius)
    return np.where(over, np.maximum(depth, 0.0), 0.0)


def slot_runs(slots) -> list[list[int]]:
    """Runs of consecutive integers, as ``[first, last]`` pairs.

    Parameters
    ----------
    slots : array_like of int, shape (n,)
        Sorted, distinct.

    Returns
    -------
    list of [int, int]
    """
    s = np.asarray(slots, dtype=int)
    if s.size == 0:
        return []
    cut = np.flatnonzero(np.diff(s) > 1)
    starts = np.r_[s[0], s[cut + 1]]
    ends = np.r_[s[cut], s[-1]]
    return [[int(a), int(b)] for a, b in zip(starts, ends)]


def obstacle_clearance(world, q, index: int = 0, links=None, cap: float = 0.2) -> np.ndarray:
    """Smallest PyBullet distance from robot links to one obstacle at each configuration.

    Parameters
    ----------
    world : dgmp.world.sim.World
        The scene's world.
    q : array_like, shape (K, 6)
        Joint angles, radians.
    index : int
        Which obstacle of ``world.scene.obstacles``.
    links : sequence of str, optional
        Robot links to measure (default every link); e.g. ``["tool"]`` for the towel alone.
    cap : float
        Distances are measured up to this value and clipped at it, metres.

    Returns
    -------
    ndarray, shape (K,)
        Signed distances, metres (negative: penetration).
    """
    import pybullet as pb

    q = robot.as_batch(q)
    body = world.obstacles[index]
    wanted = None if links is None else {world.link_index[name] for name in links}
    out = np.full(len(q), float(cap))
    for k, qk in enumerate(q):
        world.set_q(qk)
        for pt in pb.getClosestPoints(world.robot, body, cap, physicsClientId=world.client):
            if wanted is None or pt[3] in wanted:
                out[k] = min(out[k], pt[8])
    return out


@dataclass
class WipeReport:
    """How a cleaning plan wipes: the towel on the table, lifts, tracking, the time alignment.

    Attributes
    ----------
    wipe : slice
        The aligned slots of the wiping section.
    slot_height : ndarray, shape (W,)
        Largest |height| of the towel point above the table top over the plan's configurations
        at each wiping slot (signed: the value of largest magnitude), metres.
    on_table : ndarray of bool, shape (W,)
        Whether every configuration of the plan at that slot has the towel within ``tolerance``.
    on_table_fraction : float
        Fraction of the wiping slots on the surface.
    lifted_slots : list of int
        Wiping slots with the towel above ``tolerance``.
    pressed_slots : list of int
        Wiping slots with the towel more than ``tolerance`` below the top.
    track_error : ndarray, shape (W,)
        Largest horizontal distance at each slot from the guiding path's towel point, metres.
    tracked_fraction : float
        Fraction of the wiping slots with ``track_error`` <= ``track_tol``.
    max_depth : float
        Deepest press of the towel sphere into the table over the whole plan, metres.
    time_gap : ndarray, shape (K,)
        |k(q_k) - t_k| for every configuration of the plan, slots (None when no problem given).
    blocked : ndarray of bool, shape (W,)
        Wiping slots where the guiding path collides (the towel must lift or detour there);
        all False when not given.
    tolerance, track_tol : float
        The thresholds used, metres.
    """

    wipe: slice
    slot_height: np.ndarray
    on_table: np.ndarray
    on_table_fraction: float
    lifted_slots: list
    pressed_slots: list
    track_error: np.ndarray
    tracked_fraction: float
    max_depth: float
    time_gap: np.ndarray | None = None
    blocked: np.ndarray | None = None
    tolerance: float = ON_TABLE_TOL
    track_tol: float = TRACK_TOL
    extra: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """The scalar figures as a plain dict (for tables and ``dgmp.study.report.record``)."""
        out = {"wipe_slots": [self.wipe.start, self.wipe.stop - 1],
               "towel_on_table_fraction": float(self.on_table_fraction),
               "lifted_slots": len(self.lifted_slots),
               "lifted_runs": slot_runs(self.lifted_slots),
               "pressed_slots": len(self.pressed_slots),
               "max_lift_m": float(max(self.slot_height.max(), 0.0)),
               "max_depth_m": float(self.max_depth),
               "tracked_fraction": float(self.tracked_fraction),
               "max_track_error_m": float(self.track_error.max()),
               "tolerance_m": float(self.tolerance), "track_tol_m": float(self.track_tol)}
        blocked = np.zeros(len(self.on_table), bool) if self.blocked is None else self.blocked
        free = ~blocked
        slots = np.arange(self.wipe.start, self.wipe.stop)
        out.update(blocked_slots=int(blocked.sum()), blocked_runs=slot_runs(slots[blocked]),
                   on_table_free_fraction=float(self.on_table[free].mean()) if free.any() else None,
                   lifted_free_slots=int(np.isin(self.lifted_slots, slots[free]).sum()))
        if self.time_gap is not None:
            out.update(time_gap_median=float(np.median(self.time_gap)),
                       time_gap_max=int(self.time_gap.max()),
                       time_gap_over_10_fraction=float(np.mean(self.time_gap > 10)))
        return out


def wipe_report(q, t, scene: Scene, wipe: slice, guide, problem=None, blocked=None,
                tolerance: float = ON_TABLE_TOL, track_tol: float = TRACK_TOL) -> WipeReport:
    """Measure a cleaning trajectory on the aligned time axis (a plan, or the guiding path itself).

    Parameters
    ----------
    q : array_like, shape (K, 6)
        Configurations, radians (``Plan.q``).
    t : array_like of int, shape (K,)
        Their aligned slots, non-decreasing (``Plan.t``); every wiping slot must occur.
    scene : Scene
        The cleaning scene.
    wipe : slice
        Aligned slots of the wiping section (e.g. ``model.phase_slots(model, demos, "wipe")``).
    guide : array_like, shape (T, 6)
        The guiding path, radians (its towel point is where the demonstrations wipe).
    problem : dgmp.problem.PlanningProblem, optional
        When given, the planner's time alignment k(q) is compared with ``t``.
    blocked : array_like of bool, shape (T,), optional
        Slots where the guiding path collides (e.g. ``dgmp.problem.guide_components(problem) < 0``);
        the summary then also counts the on-table fraction and the lifts over the free slots.
    tolerance : float
        The towel is on the surface within this height of the table top, metres.
    track_tol : float
        Horizontal tolerance of the tracking measure, metres.

    Returns
    -------
    WipeReport

    Raises
    ------
    ValueError
        If shapes disagree, ``t`` decreases, or a wiping slot has no configuration.
    """
    q = robot.as_batch(q)
    t = np.asarray(t, dtype=int)
    guide = np.asarray(guide, dtype=float)
    if t.shape != (len(q),):
        raise ValueError(f"t: expected shape ({len(q)},), got {t.shape}")
    if np.any(np.diff(t) < 0):
        raise ValueError("t: slots must not decrease")
    if not (0 <= wipe.start < wipe.stop <= len(guide)):
        raise ValueError(f"wipe: expected slots within 0..{len(guide)}, got {wipe}")
    slots = np.arange(wipe.start, wipe.stop)
    sel = (t >= wipe.start) & (t < wipe.stop)
    present = np.zeros(len(slots), bool)
    present[t[sel] - wipe.start] = True
    if not present.all():
        raise ValueError(f"t: wiping slot {slots[~present][0]} has no configuration")
    h = towel_heights(q[sel], scene)
    idx = t[sel] - wipe.start
    hi = np.full(len(slots), -np.inf)
    lo = np.full(len(slots), np.inf)
    np.maximum.at(hi, idx, h)
    np.minimum.at(lo, idx, h)
    slot_height = np.where(hi >= -lo, hi, lo)
    on = (hi <= tolerance) & (lo >= -tolerance)
    gp = towel_points(guide[t[sel]])
    err = np.hypot(*(towel_points(q[sel])[:, :2] - gp[:, :2]).T)
    track = np.zeros(len(slots))
    np.maximum.at(track, idx, err)
    gap = None
    if problem is not None:
        from dgmp.problem import time_index

        gap = np.abs(time_index(problem, q) - t)
    if blocked is not None:
        blocked = np.asarray(blocked, bool)
        if blocked.shape != (len(guide),):
            raise ValueError(f"blocked: expected shape ({len(guide)},), got {blocked.shape}")
        blocked = blocked[wipe]
    return WipeReport(wipe=wipe, slot_height=slot_height, on_table=on,
                      on_table_fraction=float(on.mean()),
                      lifted_slots=[int(s) for s in slots[hi > tolerance]],
                      pressed_slots=[int(s) for s in slots[lo < -tolerance]],
                      track_error=track, tracked_fraction=float(np.mean(track <= track_tol)),
                      max_depth=float(towel_depth_below(q, scene).max()), time_gap=gap,
                      blocked=blocked,
                      tolerance=tolerance, track_tol=track_tol)


def outcome(summary: dict, collided: bool, max_depth: float,
            towel_depth: float = TOWEL_DEPTH) -> str:
    """What one executed wiping plan did, as a sentence for a chapter to print.

    Parameters
    ----------
    summary : dict
        :meth:`WipeReport.summary` of the plan.
    collided : bool
        Whether PyBullet found a contact in its execution (``evaluate.contact_report``).
    max_depth : float
        Deepest press of the towel into the table top in the execution, metres.
    towel_depth : float
        The checker's allowed press (:data:`TOWEL_DEPTH`), metres.

    Returns
    -------
    str
        E.g. "the towel is on the table at 100% of the wiping slots where the guiding path is
        free (60% of all); lifted in 1 run (slots 438-518); PyBullet finds no contact; deepest
        press 0.5 mm (allowed 5 mm)."
    """
    free = summary.get("on_table_free_fraction")
    parts = [f"the towel is on the table at {summary['towel_on_table_fraction']:.0%} of the "
             f"wiping slots" if free is None else
             f"the towel is on the table at {free:.0%} of the wiping slots where the guiding path "
             f"is free ({summary['towel_on_table_fraction']:.0%} of all)"]
    runs = summary["lifted_runs"]
    if runs:
        text = (f"lifted in {len(runs)} run{'s' if len(runs) > 1 else ''} (slots "
                + ", ".join(f"{a}-{b}" for a, b in runs) + ")")
        if runs[-1][1] >= summary["wipe_slots"][1]:
            text += ", the last one until the end of the wipe: the S after it is not wiped"
        parts.append(text)
    else:
        parts.append("never lifted")
    parts.append("PyBullet finds a contact" if collided else "PyBullet finds no contact")
    parts.append(f"deepest press {1e3 * max_depth:.1f} mm (allowed {1e3 * towel_depth:g} mm)")
    return "; ".join(parts) + "."


@dataclass
class CleaningRun:
    """One MC-RRM cleaning plan, executed in PyBullet and judged (:func:`run_cleaning`).

    Attributes
    ----------
    time_rule : str
        The planner's time alignment (``"nearest"``, the paper's k(x), or ``"parent"``).
    plan : dgmp.problem.Plan
    plan_seconds : float
        Wall seconds of the planner (the problem's build not included).
    t_exec, q_exec : ndarray or None
        The timed execution, seconds (K,) and radians (K, 6); None when unsolved.
    contacts : dgmp.judging.evaluate.ContactReport or None
        PyBullet's contacts along the execution.
    report : WipeReport or None
        The wipe's measures on the plan's aligned slots.
    bowl_clearance, towel_bowl_clearance : float
        Smallest distance of the robot and of the towel to the obstacle in the execution,
        metres (capped at 0.1; NaN when unsolved).
    exec_depth : float
        Deepest press of the towel into the table top in the execution, metres.
    """

    time_rule: str
    plan: object
    plan_seconds: float
    t_exec: np.ndarray | None = None
    q_exec: np.ndarray | None = None
    contacts: object = None
    report: WipeReport | None = None
    bowl_clearance: float = float("nan")
    towel_bowl_clearance: float = float("nan")
    exec_depth: float = float("nan")

    def outcome(self, towel_depth: float = TOWEL_DEPTH) -> str:
        """:func:`outcome` of the execution, or why there is none."""
        if not self.plan.solved:
            return f"no plan ({self.plan.status})"
        return outcome(self.report.summary(), self.contacts.collided, self.exec_depth,
                       towel_depth)


def run_cleaning(problem, scene: Scene, dt: float, wipe: slice, *, time_rule: str = "nearest",
                 samples: int = 10_000, seed: int = 0, blocked=None,
                 tolerance: float = ON_TABLE_TOL) -> CleaningRun:
    """Plan the wipe with MC-RRM, execute the plan in PyBullet and measure it (chapter 7).

    Parameters
    ----------
    problem : dgmp.problem.PlanningProblem
        Of :func:`dgmp.planning.build_problem` with the :func:`cleaning_checker`; its engine
        picks the planner (:func:`dgmp.planning.time_rules` says which rules it has).
    scene : Scene
        The cleaning scene (one obstacle, index 0).
    dt : float
        Seconds per aligned slot (``TaskModel.dt``).
    wipe : slice
        Aligned slots of the wiping section (``model.phase_slots(model, demos, "wipe")``).
    time_rule : str
        ``"nearest"`` (the paper's k(x)) or ``"parent"``.
    samples, seed : int
        MC-RRM's sample budget (the default stopping rule may end it earlier) and seed.
    blocked : ndarray of bool, shape (T,), optional
        Slots where the guiding path collides (:func:`wipe_report`).
    tolerance : float
        Height within which the towel is on the table, metres.

    Returns
    -------
    CleaningRun
    """
    import time

    from dgmp import planning
    from dgmp.judging import evaluate
    from dgmp.world import sim

    options = {} if time_rule == "nearest" else {"time_rule": time_rule}
    clock = time.perf_counter()
    plan = planning.plan_problem(problem, "mcrrm", samples=samples, seed=seed, **options)
    run = CleaningRun(time_rule, plan, time.perf_counter() - clock)
    if not plan.solved:
        return run
    run.t_exec, run.q_exec = planning.timed_trajectory(plan, dt)
    with sim.World(scene, "towel") as world:
        run.contacts = evaluate.contact_report(world, run.t_exec, run.q_exec)
        run.bowl_clearance = float(obstacle_clearance(world, run.q_exec, cap=0.1).min())
        run.towel_bowl_clearance = float(obstacle_clearance(world, run.q_exec, links=["tool"],
                                                            cap=0.1).min())
    run.report = wipe_report(plan.q, plan.t, scene, wipe, problem.guide, problem,
                             blocked=blocked, tolerance=tolerance)
    run.exec_depth = float(towel_depth_below(run.q_exec, scene).max())
    return run


def runs_table(runs: dict, build_seconds: float = 0.0):
    """Chapter 7's table of cleaning runs: one column per run (``{name: CleaningRun}``).

    ``build_seconds`` (the checker and the guiding path) is added to each plan's seconds.
    Returns a pandas DataFrame (rows: status, samples, seconds, cost and, for solved plans,
    the wipe's measures, the clearances and PyBullet's contacts).
    """
    import pandas as pd

    rows = {}
    for name, r in runs.items():
        p = r.plan
        row = {"status": p.status, "samples": p.samples,
               "planning seconds": round(build_seconds + r.plan_seconds, 1),
               "cost": round(p.cost, 1)}
        if p.solved:
            s = r.report.summary()
            row.update({
                "towel on the table, wiping slots": f"{s['towel_on_table_fraction']:.0%}",
                "... of the slots where the guide is free": f"{s['on_table_free_fraction']:.0%}",
                "wiping slots lifted": s["lifted_slots"],
                "lifted where the guide is free": s["lifted_free_slots"],
                "lifted runs (slots)": s["lifted_runs"],
                "highest lift (mm)": round(1e3 * s["max_lift_m"], 1),
                "slots wiped within 1 cm of the guide": f"{s['tracked_fraction']:.0%}",
                "deepest press into the table (mm)": round(1e3 * r.exec_depth, 2),
                "min clearance robot-bowl (mm)": round(1e3 * r.bowl_clearance, 1),
                "min clearance towel-bowl (mm)": round(1e3 * r.towel_bowl_clearance, 1),
                "PyBullet contact": r.contacts.collided,
                "contacts": ", ".join(r.contacts.contacts) or "none",
                "execution seconds": round(float(r.t_exec[-1]), 1)})
        rows[name] = row
    return pd.DataFrame(rows)


def time_gap_table(runs: dict):
    """How each solved run's time alignment kept to the task (chapter 7's loop section).

    Per run (``{name: CleaningRun}``): the median and largest |k(q) - t| over the executed
    configurations, the longest edge of the node path in slots, the first lift, the tracking
    and the towel on the table where the guide is free, the cost. Returns a pandas DataFrame.
    """
    import pandas as pd

    rows = {}
    for name, r in runs.items():
        p = r.plan
        if not p.solved:
            continue
        s = r.report.summary()
        nt = p.node_times[p.path_nodes]
        e = int(np.argmax(np.diff(nt)))
        rows[name] = {
            "median |k(q) - t| (slots)": s["time_gap_median"],
            "largest |k(q) - t| (slots)": s["time_gap_max"],
            "configurations with |k(q) - t| > 10": f"{s['time_gap_over_10_fraction']:.0%}",
            "longest edge of the path (slots)": int(nt[e + 1] - nt[e]),
            "... from slot, to slot": (int(nt[e]), int(nt[e + 1])),
            "first lift of the towel, slots": tuple(s["lifted_runs"][0]) if s["lifted_runs"]
            else "none",
            "wiping slots within 1 cm of the guide": f"{s['tracked_fraction']:.0%}",
            "towel on the table where the guide is free": f"{s['on_table_free_fraction']:.0%}",
            "cost": round(p.cost, 1)}
    return pd.DataFrame(rows)
