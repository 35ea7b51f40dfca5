"""Kinesthetic demonstrations: the data type, its files, and the synthetic demonstrator.

A demonstration is what the robot records while a person moves its passive joints through the
task (Sec. 3): the joint angles over time, ``X_i^θ`` (T_i, 6), and the landmark poses sensed in
that demonstration, ``(R_ji, o_ji)``.

Files (the format of ``DESIGN.md``)
-----------------------------------
One CSV per demonstration with the header ``t,<joint names>`` (seconds, radians), and a JSON
sidecar of the same stem: ``{"task": ..., "tool": ..., "landmarks": {"bowl": {"position": [x, y,
z], "quaternion": [x, y, z, w]}, ...}, "phases": {"carry": [start, end], ...}}``. ``task``,
``tool`` and ``phases`` are optional (a real recording may carry only the landmarks); the tool
defaults to the task's. Any sample rate and length load.

The synthetic demonstrator
--------------------------
We cannot record a person, so :func:`demonstrate` plays one (see its docstring): it moves the
arm through task-space keyframes placed relative to the landmarks (:mod:`dgmp.world.tasks`), keeps
what the task constrains (the spoon level while carrying, the towel on the table while wiping)
by solving inverse kinematics at every sample, and varies what it does not constrain (carrying
height and route, spoon headings, posture, timing), as a human demonstrator does.  Every
generated demonstration is checked (no contact in PyBullet, joint limits, the constraints)
before it is kept.  :func:`generate` makes a whole set from a seed, reproducibly;
``dgmp demos`` writes it.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dgmp.world import robot, scene
from dgmp.world.joints_csv import joints_csv_text, read_joints_csv

TASK_TOOLS = {"sugar": "spoon", "cleaning": "towel"}
SAME_TOLERANCE = 1e-6
"""Largest joint difference (radians) at which two demonstrations count as the same (a copy:
the files hold 6 decimals)."""
STILL_STD = 0.005
"""A demonstration in which no joint's standard deviation over time exceeds this (radians,
0.3 degrees, 2.5 times the synthetic encoder noise :data:`ENCODER_NOISE`) never moves."""


@dataclass(frozen=True)
class Demonstration:
    """One recorded demonstration.

    Attributes
    ----------
    t : ndarray, shape (T,)
        Sample times, seconds, strictly increasing.
    q : ndarray, shape (T, 6)
        Joint angles in the order of ``robot.JOINT_NAMES``, radians.
    landmarks : dict of str to scene.Pose
        Landmark poses sensed in this demonstration.
    task : str
        ``"sugar"`` or ``"cleaning"`` (or another task name for real recordings).
    tool : str
        Tool held in the hand, a key of ``robot.TOOLS``.
    name : str
        File stem, e.g. ``"demo_00"``.
    phases : dict of str to (float, float)
        Optional start and end times (seconds) of named parts of the demonstration, e.g.
        ``"carry"``: written by the synthetic demonstrator, absent from real recordings.
    """

    t: np.ndarray
    q: np.ndarray
    landmarks: dict = field(default_factory=dict)
    task: str = "sugar"
    tool: str = "spoon"
    name: str = "demo"
    phases: dict = field(default_factory=dict)


def write_demonstration(demo: Demonstration, directory: str | Path) -> Path:
    """Write ``<name>.csv`` and ``<name>.json`` into ``directory`` (atomically); return the CSV path."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    sidecar = {"task": demo.task, "tool": demo.tool,
               "landmarks": {k: scene.pose_to_json(p) for k, p in demo.landmarks.items()}}
    if demo.phases:
        sidecar["phases"] = {k: [float(a), float(b)] for k, (a, b) in demo.phases.items()}
    csv_path = directory / f"{demo.name}.csv"
    scene.atomic_write_text(directory / f"{demo.name}.json", json.dumps(sidecar, indent=2) + "\n")
    scene.atomic_write_text(csv_path, joints_csv_text(demo.t, demo.q, t_decimals=4, q_decimals=6))
    return csv_path


def read_demonstration(csv_path: str | Path) -> Demonstration:
    """Read and validate one demonstration (the CSV and its JSON sidecar).

    The CSV may come from a spreadsheet: a UTF-8 byte-order mark, CRLF line ends and
    trailing blank lines are accepted.

    Raises
    ------
    ValueError
        Naming the file and the row or field: a folder, missing sidecar, a file that is not
        UTF-8 text, unknown or missing joint columns, non-numeric, NaN or infinite values,
        non-increasing time, joint values outside the robot's limits, fewer than 2 samples.

    Warns
    -----
    UserWarning
        When the sidecar's ``task`` is not one of :data:`TASK_TOOLS`.
    """
    csv_path = Path(csv_path)
    if csv_path.is_dir():
        raise ValueError(f"{csv_path}: is a folder, expected a demonstration CSV file")
    sidecar_path = csv_path.with_suffix(".json")
    if not sidecar_path.exists():
        raise ValueError(f"{csv_path}: missing landmark sidecar {sidecar_path.name}")
    t, q = read_joints_csv(csv_path, "demonstration CSV")
    try:
        side = json.loads(scene.read_text_file(sidecar_path, "landmark sidecar (JSON)"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{sidecar_path}: not valid JSON ({exc})") from None
    if not isinstance(side, dict) or not isinstance(side.get("landmarks"), dict):
        raise ValueError(f"{sidecar_path}: field 'landmarks' missing or not an object")
    if not side["landmarks"]:
        raise ValueError(f"{sidecar_path}: field 'landmarks' is empty")
    landmarks = {name: scene.pose_from_json(p, f"{sidecar_path}: landmarks.{name}")
                 for name, p in side["landmarks"].items()}
    task = side.get("task", "sugar")
    if not isinstance(task, str):
        raise ValueError(f"{sidecar_path}: field 'task': expected a string, got {task!r:.40}")
    if task not in TASK_TOOLS:
        warnings.warn(f"{sidecar_path}: task {task!r} is not one of {sorted(TASK_TOOLS)}; "
                      f"learned as given, but no command of dgmp plans or judges it",
                      UserWarning, stacklevel=2)
    tool = side.get("tool", TASK_TOOLS.get(task))
    if not isinstance(tool, str) or tool not in robot.TOOLS:
        raise ValueError(f"{sidecar_path}: field 'tool': {tool!r} is not one of {sorted(robot.TOOLS)}")
    phases = side.get("phases", {})
    if not isinstance(phases, dict):
        raise ValueError(f"{sidecar_path}: field 'phases': expected an object, got {phases!r:.40}")
    for key, span in phases.items():
        if (not isinstance(span, list) or len(span) != 2
                or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in span)
                or span[1] < span[0]):
            raise ValueError(f"{sidecar_path}: field 'phases.{key}': expected [start, end] seconds "
                             f"with start <= end, got {span!r:.40}")
    return Demonstration(t=t, q=q, landmarks=landmarks,
                         task=task, tool=tool, name=csv_path.stem,
                         phases={k: (float(a), float(b)) for k, (a, b) in phases.items()})


def load_demonstrations(directory: str | Path) -> list[Demonstration]:
    """Read every ``*.csv`` demonstration in ``directory`` (sorted by name) and validate the set.

    Raises
    ------
    ValueError
        If the folder does not exist, holds fewer than 2 demonstrations, or a file is invalid
        (see :func:`read_demonstration`), or the demonstrations disagree on landmarks or tool.

    Warns
    -----
    UserWarning
        For a demonstration whose joint angles repeat an earlier one's (within
        :data:`SAME_TOLERANCE`: a copied file adds no variation to learn from), and for one that
        never moves (no joint's standard deviation above :data:`STILL_STD`).
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise ValueError(f"{directory}: not a directory of demonstrations")
    demos = [read_demonstration(p) for p in sorted(directory.glob("*.csv"))]
    if len(demos) < 2:
        raise ValueError(f"{directory}: found {len(demos)} demonstration(s); need at least 2")
    first = demos[0]
    for d in demos[1:]:
        if set(d.landmarks) != set(first.landmarks):
            raise ValueError(f"{directory / d.name}.json: landmarks {sorted(d.landmarks)} differ from "
                             f"{first.name}'s {sorted(first.landmarks)}")
        if d.tool != first.tool:
            raise ValueError(f"{directory / d.name}.json: tool {d.tool!r} differs from "
                             f"{first.name}'s {first.tool!r}")
    for i, d in enumerate(demos):
        same = [e.name for e in demos[:i] if e.q.shape == d.q.shape
                and np.max(np.abs(e.q - d.q), initial=0.0) <= SAME_TOLERANCE]
        if same:
            warnings.warn(f"{directory / d.name}.csv: the same joint angles as {same[0]} "
                          f"(a repeated demonstration adds no variation to learn from)",
                          UserWarning, stacklevel=2)
        spread = float(d.q.std(axis=0).max())
        if spread <= STILL_STD:
            warnings.warn(f"{directory / d.name}.csv: never moves (largest joint standard "
                          f"deviation {spread:.2g} rad, at most {STILL_STD} rad)",
                          UserWarning, stacklevel=2)
    return demos


# ---------------------------------------------------------------------------
# The synthetic kinesthetic demonstrator.
#
# A person moving the robot's passive joints (Sec. 3) keeps what the task needs and varies the
# rest.  The demonstrator below does the same by construction: the constrained parts (the spoon
# level while carrying, the towel on the table while wiping) are task-space paths solved densely
# by inverse kinematics at every sample; the free parts (the reach from rest and the return) are
# smooth joint-space moves through a randomly drawn via posture; carrying height, route, spoon
# headings, posture and timing are drawn per demonstration.

RATE = 50.0
"""Sample rate of the generated demonstrations, Hz."""
ENCODER_NOISE = 0.002
"""Standard deviation of the joint-encoder noise added to every sample, radians."""
DEFAULT_N = {"sugar": 7, "cleaning": 6}
"""Demonstrations per task (Sec. 4: "We conducted 7 kinesthetic demonstrations", "Six
demonstrations were recorded" of the table cleaning)."""
DEFAULT_SEED = {"sugar": 0, "cleaning": 0}
"""Seeds of the committed sets ``data/demos/sugar`` and ``data/demos/cleaning``."""
MAX_TILT = np.radians(10.0)
"""Largest spoon tilt (hand-to-tip vector from horizontal) accepted while carrying, radians."""
MAX_BOWL_TILT = np.radians(12.0)
"""Largest angle of the spoon-bowl normal from vertical accepted while carrying, radians."""
MAX_TOWEL_HEIGHT = 0.01
"""Largest distance of the towel point from the table top accepted while wiping, metres."""
MIN_CLEARANCE = 0.002
"""Smallest fast-checker clearance accepted along a demonstration, metres."""
ATTEMPTS = 12
"""Random draws :func:`demonstrate` tries for one scene before giving up."""

_IK_TOL = 1e-3          # metres: largest tracked-point error along a constrained path
_UP_TOL = np.radians(2.0)
_VIA_CLEARANCE = 0.006  # metres: clearance wanted along the joint-space moves (before noise)
# Region of the via postures of the reach and the return: the arm raised out to the right
# side, the tool held beside the body above the table top (found by a search of the joint space
# for postures joined to the rest pose and to the bowl by straight joint-space moves).
_VIA_BOX = (np.array([-0.25, 0.55, -1.32, 0.30, 0.035, -1.80]),
            np.array([0.05, 1.00, -1.10, 1.90, 0.30, -0.80]))


def _min_jerk(u):
    """Minimum-jerk profile 10u^3 - 15u^4 + 6u^5 on [0, 1] (zero velocity and acceleration at both ends)."""
    u = np.clip(u, 0.0, 1.0)
    return u ** 3 * (10.0 - 15.0 * u + 6.0 * u * u)


def _phase(n: int, warp: float = 0.0, shift: float = 0.0) -> np.ndarray:
    """Path parameter at the n samples after the start of a stage (the last is 1).

    ``s = min_jerk(w(u))`` with ``w(u) = u + warp / 2pi (sin(2pi u - shift) + sin(shift))``, a
    monotone map of [0, 1] onto itself for |warp| < 1: ``warp`` makes one part of the stage
    slower and another faster (an uneven stretch).
    """
    u = np.arange(1, n + 1) / n
    w = u + warp / (2 * np.pi) * (np.sin(2 * np.pi * u - shift) + np.sin(shift))
    return _min_jerk(w)


def _curve(way: np.ndarray, s: np.ndarray, angle_scale: float = 0.05) -> np.ndarray:
    """Points of a smooth curve through the waypoints (K, D) at parameters s in [0, 1].

    Two waypoints give the straight segment; more give a natural cubic spline with knots at
    the cumulative chord length (positions plus ``angle_scale`` metres per radian of the
    angle columns, if any).
    """
    from scipy.interpolate import CubicSpline

    way = np.asarray(way, float)
    if len(way) == 2:
        return way[0] + s[:, None] * (way[1] - way[0])
    step = np.linalg.norm(np.diff(way[:, :3], axis=0), axis=1)
    if way.shape[1] > 3:
        step = step + angle_scale * np.abs(np.diff(way[:, 3:], axis=0)).sum(axis=1)
    knots = np.r_[0.0, np.cumsum(step)] / step.sum()
    return CubicSpline(knots, way, axis=0, bc_type="natural")(s)


def _through(qa: np.ndarray, via: np.ndarray, qb: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Joint-space quadratic from qa (s = 0) through via (s = 1/2) to qb (s = 1); via: (..., 6)."""
    c = 2.0 * via - 0.5 * (qa + qb)
    s = s[:, None, None] if np.ndim(via) == 2 else s[:, None]
    return (1 - s) ** 2 * qa + 2 * s * (1 - s) * c + s ** 2 * qb


def _choose_via(checker, qa, qb, rng, n: int = 400, k: int = 24):
    """A via posture for a smooth collision-free joint-space move from qa to qb, or None.

    Candidates are drawn uniformly in ``_VIA_BOX`` (plus the straight move, no via); each is
    scored by the clearance along its quadratic curve (:func:`_through`, ``k`` samples).  Among
    those clear by ``_VIA_CLEARANCE`` one of the five shortest is picked at random, so the
    posture of the unconstrained reach varies between demonstrations.
    """
    V = rng.uniform(*_VIA_BOX, size=(n, 6))
    V = np.vstack([0.5 * (qa + qb), V])
    s = np.linspace(0.0, 1.0, k)
    C = _through(qa, V, qb, s)                                     # (k, n + 1, 6)
    clear = checker.clearance(C.reshape(-1, 6)).reshape(k, -1).min(axis=0)
    ok = np.flatnonzero(clear >= _VIA_CLEARANCE)
    if ok.size == 0:
        return None
    if ok[0] == 0:
        return V[0]                                                # the straight move is clear
    length = np.abs(np.diff(C[:, ok], axis=0)).sum(axis=(0, 2))
    best = ok[np.argsort(length)[:5]]
    return V[rng.choice(best)]


def _track(targets, up, q_start, tool: str, chunk: int = 5, **ik):
    """Inverse kinematics along a path, each chunk warm-started from the previous solution.

    Parameters
    ----------
    targets : ndarray, shape (N, P, 3)
        Tracked-point targets, metres.
    up : ndarray, shape (N, 3) or None
        Tool z-axis targets.
    q_start : ndarray, shape (6,)
        Configuration at the start of the path (solving the first chunk from it keeps every
        sample on the same inverse-kinematics branch).
    tool : str
    chunk : int
        Samples solved together in one batched call (all warm-started from the last solution).
    **ik
        Passed to :func:`dgmp.world.robot.solve_ik`.

    Returns
    -------
    Q : ndarray, shape (N, 6)
    err : ndarray, shape (N,)
        Largest tracked-point error, metres.
    """
    n = len(targets)
    Q, err = np.empty((n, 6)), np.empty(n)
    q = np.asarray(q_start, float)
    for a in range(0, n, chunk):
        b = min(a + chunk, n)
        Qc, ec = robot.solve_ik(targets[a:b], tool, np.repeat(q[None], b - a, axis=0),
                                up=None if up is None else up[a:b], **ik)
        Q[a:b], err[a:b], q = Qc, ec, Qc[-1]
    return Q, err


class _Rejected(Exception):
    """A random draw of the demonstrator that failed a check (the next draw is tried)."""


class _Recorder:
    """Builds a demonstration stage by stage at a fixed sample rate, noting the phases."""

    def __init__(self, q0: np.ndarray, rate: float):
        self.rate = rate
        self.parts = [np.asarray(q0, float)[None]]
        self.n = 1
        self.phases: dict[str, list[float]] = {}
        self.tracked: list[tuple] = []          # (Q, err, up target or None) of IK stages

    @property
    def q(self) -> np.ndarray:
        return self.parts[-1][-1]

    def samples(self, duration: float) -> int:
        return max(int(round(duration * self.rate)), 1)

    def add(self, Q: np.ndarray, phase: str | None = None) -> None:
        if phase is not None:
            start = (self.n - 1) / self.rate
            self.phases.setdefault(phase, [start, start])
            self.phases[phase][1] = (self.n - 1 + len(Q)) / self.rate
        self.parts.append(Q)
        self.n += len(Q)

    def hold(self, duration: float, phase: str | None = None) -> None:
        self.add(np.repeat(self.q[None], self.samples(duration), axis=0), phase)

    def joint_move(self, checker, q_goal, duration: float, rng, phase: str) -> None:
        via = _choose_via(checker, self.q, q_goal, rng)
        if via is None:
            raise _Rejected(f"{phase}: no collision-free via posture")
        self.add(_through(self.q, via, q_goal, _phase(self.samples(duration))), phase)

    def path(self, targets_fn, way, duration: float, tool: str, phase: str, warp=(0.0, 0.0),
             up_tol: float = _UP_TOL, lag=None, **ik) -> None:
        s = _phase(self.samples(duration), *warp)
        P = _curve(way, s)
        for column, late in (lag or {}).items():          # this column starts moving later
            P[:, column] = _curve(way[:, column:column + 1],
                                  _min_jerk((s - late) / (1.0 - late)))[:, 0]
        targets, up = targets_fn(P)
        Q, err = _track(targets, up, self.q, tool, **ik)
        if err.max() > _IK_TOL:
            raise _Rejected(f"{phase}: inverse kinematics off the path by {err.max():.2g} m")
        if up is not None:
            z = robot.fk(Q, tool).frames[:, -1, :3, 2]
            worst = np.degrees(np.arccos(np.clip(np.einsum("ni,ni->n", z, up), -1, 1))).max()
            if np.radians(worst) > up_tol:
                raise _Rejected(f"{phase}: tool axis off its target by {worst:.1f} deg")
        self.add(Q, phase)

    def result(self):
        Q = np.vstack(self.parts)
        return np.arange(len(Q)) / self.rate, Q, self.phases


def _spoon_targets(P):
    from dgmp.world import tasks

    return tasks.spoon_pose_targets(P)


def _towel_targets(P):
    return np.asarray(P, float)[:, None, :], np.broadcast_to([0.0, 0.0, 1.0], (len(P), 3))


def _feasible_headings(checker, poses_fn, headings, rng) -> np.ndarray:
    """Which candidate headings make every keyframe of ``poses_fn(heading)`` reachable, collision-free."""
    from dgmp.world import tasks

    P = np.concatenate([poses_fn(h) for h in headings])
    k = len(P) // len(headings)
    targets, up = tasks.spoon_pose_targets(P)
    _, ok, _ = tasks.solve_free_ik(checker, targets, up, rng=rng, starts=3, up_weight=0.1,
                                   min_clearance=0.004, iters=150)
    return ok.reshape(len(headings), k).all(axis=1)


BOWL_HEADINGS = np.radians(np.arange(-20.0, 30.1, 2.5))
"""Candidate spoon headings at the bowl, radians (the arm reaches the bowl with the handle
pointing forward, within a window of about 10-20 degrees that moves with the bowl)."""
CUP_HEADINGS = np.radians(np.arange(30.0, 80.1, 2.5))
"""Candidate spoon headings above the cup and while pouring, radians."""
_BOWL_KEYS = ("approach", "dip", "scoop1", "scoop2", "lift")


def bowl_headings(scene, rng, checker=None, **keyframes) -> np.ndarray:
    """The spoon headings at which the robot can scoop from the scene's bowl.

    A heading of :data:`BOWL_HEADINGS` qualifies when every bowl keyframe of
    :func:`dgmp.world.tasks.sugar_keyframes` (approach, dip, the scoop, lift) has a collision-free
    inverse-kinematics solution (:func:`dgmp.world.tasks.solve_free_ik`, clearance >= 4 mm).

    Parameters
    ----------
    scene : Scene
        A sugar scene.
    rng : numpy.random.Generator
        Source of the inverse-kinematics starts.
    checker : dgmp.world.collision.Checker, optional
        The scene's checker (built when omitted).
    **keyframes
        Passed to :func:`dgmp.world.tasks.sugar_keyframes` (``pitch``, ``dip_depth``,
        ``approach_height``).

    Returns
    -------
    ndarray
        The feasible headings, radians (empty when the bowl is out of reach).
    """
    from dgmp.world import tasks
    from dgmp.world.collision import Checker

    checker = Checker(scene, "spoon") if checker is None else checker
    ok = _feasible_headings(checker, lambda h: np.stack(
        [tasks.sugar_keyframes(scene, h, 0.0, 0.0, **keyframes)[k] for k in _BOWL_KEYS]),
        BOWL_HEADINGS, rng)
    return BOWL_HEADINGS[ok]


def _pick(rng, values: np.ndarray, ok: np.ndarray, what: str) -> float:
    """A random feasible value, preferring those whose neighbours are feasible too."""
    if not ok.any():
        raise _Rejected(f"no feasible {what}")
    inner = ok.copy()
    inner[1:] &= ok[:-1]
    inner[:-1] &= ok[1:]
    pool = values[inner] if inner.any() else values[ok]
    return float(rng.choice(pool))


def _sugar_draw(scene, checker, rng, rate):
    """One random sugar demonstration in ``scene`` (raises _Rejected when a check fails)."""
    from dgmp.world import tasks

    deg = np.radians
    pitch = deg(rng.uniform(30.0, 36.0))
    dip_depth = rng.uniform(-0.002, 0.004)
    approach_height = rng.uniform(-0.008, 0.010)
    # Unconstrained by the task (Sec. 4: the learner must find that only the level matters):
    carry_height = rng.uniform(0.070, 0.160)                 # the high-variance carrying height
    carry_offset = rng.uniform([-0.03, -0.015], [0.03, 0.015])   # and route
    cup_height = rng.uniform(-0.004, 0.010)
    pour_roll = deg(rng.uniform(-115.0, -100.0))

    def keys(hb=0.0, hc=deg(55.0), hp=deg(45.0)):
        return tasks.sugar_keyframes(scene, hb, hc, hp, pitch, dip_depth, approach_height,
                                     carry_height, carry_offset, cup_height, pour_roll)

    H = BOWL_HEADINGS
    ok = _feasible_headings(checker, lambda h: np.stack([keys(hb=h)[k] for k in _BOWL_KEYS]), H, rng)
    hb = _pick(rng, H, ok, "spoon heading at the bowl")
    H = CUP_HEADINGS
    ok = _feasible_headings(checker, lambda h: keys(hc=h)["above_cup"][None], H, rng)
    hc = _pick(rng, H, ok, "spoon heading above the cup")
    ok = _feasible_headings(checker, lambda h: keys(hp=h)["pour"][None], H, rng)
    hp = _pick(rng, H, ok, "spoon heading for pouring")
    K = keys(hb, hc, hp)

    targets, up = tasks.spoon_pose_targets(K["approach"][None])
    Qa, ok, _ = tasks.solve_free_ik(checker, targets, up, rng=rng, starts=6, up_weight=0.1,
                                    min_clearance=0.004)
    if not ok[0]:
        raise _Rejected("approach: no collision-free pose")

    d = lambda lo, hi: rng.uniform(lo, hi)                   # noqa: E731 (stage durations, s)
    slow = rng.integers(3)                                   # which stage is the slow one
    pause_at = rng.integers(3)                               # where the demonstrator pauses
    pause = rng.uniform(0.3, 0.8)
    # tol=0: always run the iterations (solve_ik stops on the point error alone, which would
    # leave a pure roll of the spoon bowl about the handle undone).
    ik = dict(up_weight=0.1, iters=25, tol=0.0)
    rec = _Recorder(robot.REST_Q, rate)
    rec.hold(d(0.3, 0.8), "rest")
    rec.joint_move(checker, Qa[0], d(2.2, 3.0), rng, "reach")
    if pause_at == 0:
        rec.hold(pause, "reach")
    way = np.stack([K["approach"], K["dip"]])
    rec.path(_spoon_targets, way, d(0.9, 1.3) * (1.7 if slow == 0 else 1.0), "spoon", "dip", **ik)
    way = np.stack([K["dip"], K["scoop1"], K["scoop2"], K["lift"]])
    rec.path(_spoon_targets, way, d(1.6, 2.2), "spoon", "scoop", **ik)
    if pause_at == 1:
        rec.hold(pause, "carry")
    way = np.stack([K["lift"], K["carry"], K["above_cup"]])
    warp = (rng.uniform(-0.6, 0.6), rng.uniform(0, 2 * np.pi))
    rec.path(_spoon_targets, way, d(2.4, 3.4) * (1.6 if slow == 1 else 1.0), "spoon", "carry",
             warp=warp, **ik)
    if pause_at == 2:
        rec.hold(pause, "carry")
    # Over the cup first, then roll: the roll (column 5) starts 40% into the stage, so the
    # grains leave the spoon bowl only once it has (nearly) stopped moving sideways.
    way = np.stack([K["above_cup"], K["pour"]])
    rec.path(_spoon_targets, way, d(1.1, 1.5) * (1.6 if slow == 2 else 1.0), "spoon", "pour",
             lag={5: 0.4}, **ik)
    rec.hold(d(0.5, 0.9), "pour")
    back = K["above_cup"] + [0.0, 0.0, rng.uniform(0.0, 0.02), 0.0, 0.0, 0.0]
    rec.path(_spoon_targets, np.stack([K["pour"], back]), d(0.7, 1.0), "spoon", "unroll", **ik)
    rec.joint_move(checker, robot.REST_Q, d(2.2, 3.0), rng, "return")
    rec.hold(d(0.2, 0.5), "return")
    return rec.result()


def _cleaning_draw(scene, checker, rng, rate):
    """One random cleaning demonstration in ``scene`` (raises _Rejected when a check fails)."""
    from dgmp.world import tasks

    K = tasks.cleaning_keyframes(scene, rng.uniform(0.035, 0.09), rng.uniform(0.035, 0.09))
    # Posture through redundancy: a per-demonstration rest-pull target for hip and elbow.
    q_rest = robot.REST_Q.copy()
    q_rest[0] = rng.uniform(-0.30, 0.20)
    q_rest[3] = rng.uniform(0.2, 1.6)
    rest_w = np.array([0.05, 0.0, 0.0, 0.02, 0.0, 0.0])
    Qa, ok, _ = tasks.solve_free_ik(checker, K["above_start"][None, None], up=[0.0, 0.0, 1.0],
                                    rng=rng, starts=6, up_tol=np.radians(30), up_weight=0.02,
                                    rest_weight=rest_w, q_rest=q_rest, min_clearance=0.004)
    if not ok[0]:
        raise _Rejected("above the wipe: no collision-free pose")
    d = lambda lo, hi: rng.uniform(lo, hi)                   # noqa: E731
    ik = dict(up_weight=0.02, rest_weight=rest_w, q_rest=Qa[0], iters=15, polish=25, chunk=10,
              up_tol=np.radians(35.0))        # the palm roughly down: a soft target
    slow = rng.integers(2)
    pause_at = rng.integers(2)
    rec = _Recorder(robot.REST_Q, rate)
    rec.hold(d(0.3, 0.8), "rest")
    rec.joint_move(checker, Qa[0], d(2.2, 3.0), rng, "reach")
    rec.path(_towel_targets, np.stack([K["above_start"], K["wipe"][0]]),
             d(0.9, 1.4) * (1.7 if slow == 0 else 1.0), "towel", "lower", **ik)
    if pause_at == 0:
        rec.hold(d(0.3, 0.8), "lower")
    warp = (rng.uniform(-0.6, 0.6), rng.uniform(0, 2 * np.pi))
    rec.path(_towel_targets, K["wipe"], d(4.5, 6.0) * (1.4 if slow == 1 else 1.0), "towel",
             "wipe", warp=warp, **ik)
    if pause_at == 1:
        rec.hold(d(0.3, 0.8), "lift")
    rec.path(_towel_targets, np.stack([K["wipe"][-1], K["above_end"]]), d(0.8, 1.2), "towel",
             "lift", **ik)
    rec.joint_move(checker, robot.REST_Q, d(2.2, 3.0), rng, "return")
    rec.hold(d(0.2, 0.5), "return")
    return rec.result()


def _check(task: str, scene, t, Q, phases, checker, world) -> None:
    """Every check a generated demonstration must pass (raises _Rejected naming the first failure)."""
    if not robot.within_limits(Q).all():
        raise _Rejected("joint values outside the limits")
    clearance = checker.clearance(Q)
    if clearance.min() < MIN_CLEARANCE:
        k = int(np.argmin(clearance))
        raise _Rejected(f"fast checker: clearance {clearance[k]:.4f} m at t = {t[k]:.2f} s")
    if not checker.edge_free(Q[:-1], Q[1:], step=0.01).all():
        raise _Rejected("fast checker: a contact between two samples")
    contact = world.in_collision(Q)
    if contact.any():
        raise _Rejected(f"PyBullet: contact at t = {t[np.argmax(contact)]:.2f} s")
    if task == "sugar":
        m = _phase_mask(t, phases["carry"])
        tilt, normal = spoon_tilt(Q[m]), bowl_normal_tilt(Q[m])
        if tilt.max() >= MAX_TILT or normal.max() >= MAX_BOWL_TILT:
            raise _Rejected(f"carry: spoon tilt {np.degrees(tilt.max()):.1f} deg, spoon-bowl normal "
                            f"{np.degrees(normal.max()):.1f} deg from vertical")
    else:
        m = _phase_mask(t, phases["wipe"])
        dz = robot.tool_points(Q[m], "towel")[:, 0, 2] - scene.table.height
        if np.abs(dz).max() > MAX_TOWEL_HEIGHT:
            raise _Rejected(f"wipe: towel {np.abs(dz).max():.4f} m off the table top")


def _phase_mask(t: np.ndarray, span) -> np.ndarray:
    """Samples within a phase span (start, end), seconds (half a sample of slack at both ends)."""
    half = 0.25 * np.min(np.diff(t)) if len(t) > 1 else 0.0
    return (t >= span[0] - half) & (t <= span[1] + half)


def spoon_tilt(Q) -> np.ndarray:
    """Spoon tilt: the angle of the hand-to-tip vector from horizontal.

    Parameters
    ----------
    Q : array_like, shape (N, 6) or (6,)
        Joint angles, radians.

    Returns
    -------
    ndarray, shape (N,)
        Radians, >= 0.
    """
    pts = robot.tool_points(Q, "spoon")
    d = pts[:, 1] - pts[:, 0]
    return np.abs(np.arcsin(np.clip(d[:, 2] / np.linalg.norm(d, axis=1), -1.0, 1.0)))


def bowl_normal_tilt(Q) -> np.ndarray:
    """Angle of the spoon bowl's normal (the tool z axis) from vertical.

    Parameters
    ----------
    Q : array_like, shape (N, 6) or (6,)
        Joint angles, radians.

    Returns
    -------
    ndarray, shape (N,)
        Radians, in [0, pi].
    """
    z = robot.fk(Q, "spoon").frames[:, -1, :3, 2]
    return np.arccos(np.clip(z[:, 2], -1.0, 1.0))


def carry_height(demo: Demonstration) -> float:
    """Carrying height of a sugar demonstration: the spoon tip's height above the table half-way.

    The tip's position during the ``carry`` phase is projected onto the horizontal line from the
    bowl to the cup; the height is read where the projection is closest to half-way.

    Parameters
    ----------
    demo : Demonstration
        A sugar demonstration with a ``carry`` phase and ``bowl`` and ``cup`` landmarks.

    Returns
    -------
    float
        Metres above the table top of :data:`dgmp.world.tasks.TABLE`.
    """
    from dgmp.world import tasks

    if "carry" not in demo.phases:
        raise ValueError(f"{demo.name}: phases: no 'carry' phase (not a generated sugar demonstration?)")
    m = _phase_mask(demo.t, demo.phases["carry"])
    tip = robot.tool_points(demo.q[m], "spoon")[:, 1]
    b, c = demo.landmarks["bowl"].position[:2], demo.landmarks["cup"].position[:2]
    s = (tip[:, :2] - b) @ (c - b) / float((c - b) @ (c - b))
    return float(tip[np.argmin(np.abs(s - 0.5)), 2] - tasks.TABLE.height)


def demonstrate(task: str, scene, rng, name: str = "demo", attempts: int = ATTEMPTS,
                rate: float = RATE, noise: float = ENCODER_NOISE) -> Demonstration:
    """One synthetic kinesthetic demonstration of a task in a scene.

    Sugar (Sec. 4): from the rest pose, reach above the bowl with the spoon tipped down, dip
    the spoon bowl into the bowl, scoop it up level, carry it level to above the cup at a random
    height and route, roll the spoon bowl over the cup to pour, hold, roll back and return to rest.
    Cleaning: reach above the start of the S-shaped wipe, lower the towel onto the table, wipe
    the S with the towel point on the table top, lift and return to rest.

    Keyframes are task-space poses relative to the landmarks
    (:func:`dgmp.world.tasks.sugar_keyframes`, :func:`dgmp.world.tasks.cleaning_keyframes`); the
    constrained stages (dip, scoop, carry, pour; the wipe) are solved by inverse kinematics at every
    sample, warm-started along the path, so the spoon stays level and the towel on the table
    throughout, not only at keyframes; the reach and the return are smooth joint-space moves through
    a random via posture.  Per draw the carrying height and route, the spoon headings (feasible
    ones, found by inverse kinematics), the posture (hip and elbow rest-pull targets for the towel),
    the stage durations, one slow stage and one pause, and a speed warp of the carry or wipe are
    random.  Every stage has a minimum-jerk profile; the samples are at ``rate`` Hz; Gaussian
    encoder noise is added last and the values are clipped to the limits and rounded to 6 decimals
    (as written to CSV).

    A draw is kept only if the recorded demonstration passes every check: joint limits, no
    contact (fast checker at every sample and between samples, then PyBullet at every sample),
    and for sugar the spoon tilt below :data:`MAX_TILT` and the spoon-bowl normal within
    :data:`MAX_BOWL_TILT` of vertical during the carry, for cleaning the towel point within
    :data:`MAX_TOWEL_HEIGHT` of the table top during the wipe.  Otherwise the next draw is tried.

    Parameters
    ----------
    task : str
        ``"sugar"`` or ``"cleaning"``.
    scene : Scene
        The scene of this demonstration (no obstacles).
    rng : numpy.random.Generator
        Source of every random choice.
    name : str
        Name (file stem) of the demonstration.
    attempts : int
        Draws before giving up.
    rate : float
        Sample rate, Hz.
    noise : float
        Encoder noise (standard deviation), radians.

    Returns
    -------
    Demonstration
        With ``phases``: the start and end times (seconds) of ``rest``, ``reach``, ``dip``,
        ``scoop``, ``carry``, ``pour``, ``unroll``, ``return`` (sugar) or ``rest``, ``reach``,
        ``lower``, ``wipe``, ``lift``, ``return`` (cleaning).

    Raises
    ------
    ValueError
        For an unknown task or a scene of another task, or when no draw passes the checks
        (the message gives the last reason).
    """
    from dgmp.world import sim
    from dgmp.world.collision import Checker

    if task not in DEFAULT_N:
        raise ValueError(f"task: expected 'sugar' or 'cleaning', got {task!r}")
    if scene.task != task:
        raise ValueError(f"scene.task: expected {task!r}, got {scene.task!r}")
    tool = TASK_TOOLS[task]
    checker = Checker(scene, tool)
    draw = _sugar_draw if task == "sugar" else _cleaning_draw
    reason = ""
    with sim.World(scene, tool) as world:
        for _ in range(int(attempts)):
            try:
                t, Q, phases = draw(scene, checker, rng, rate)
                # Sec. 3: the encoders record the joint angles as a function of time, X_i^θ.
                Q = Q + rng.normal(0.0, noise, Q.shape)
                Q = np.round(np.clip(Q, robot.LOWER, robot.UPPER), 6)
                t = np.round(t, 6)
                _check(task, scene, t, Q, phases, checker, world)
            except _Rejected as exc:
                reason = str(exc)
                continue
            phases = {k: (round(float(a), 6), round(float(b), 6)) for k, (a, b) in phases.items()}
            # The landmark poses (R_ji, o_ji) sensed in this demonstration (Sec. 3.1).
            return Demonstration(t=t, q=Q, landmarks=dict(scene.landmarks), task=task, tool=tool,
                                 name=name, phases=phases)
    raise ValueError(f"scene: no valid {task} demonstration in {attempts} draws ({reason})")


def demo_scene(task: str, rng):
    """The scene of one demonstration: the bowl placed at random (sugar) or the nominal scene (cleaning).

    Parameters
    ----------
    task : str
    rng : numpy.random.Generator

    Returns
    -------
    Scene
    """
    from dgmp.world import tasks

    if task == "sugar":
        return tasks.sample_sugar_scene(rng)
    return tasks.nominal_scene(task)


def generate_one(task: str, seed: int, index: int, scenes: int = 4) -> Demonstration:
    """Demonstration ``index`` of the set generated with ``seed`` (see :func:`generate`).

    Each demonstration has its own random stream, ``numpy.random.default_rng([seed, index])``,
    so any one of a set can be regenerated alone.  If no draw passes the checks in a scene, a
    new scene is drawn (at most ``scenes`` of them).

    Returns
    -------
    Demonstration
        Named ``demo_<index:02d>``.
    """
    rng = np.random.default_rng([int(seed), int(index)])
    reason = ""
    for _ in range(scenes):
        sc = demo_scene(task, rng)
        try:
            return demonstrate(task, sc, rng, name=f"demo_{index:02d}")
        except ValueError as exc:
            reason = str(exc)
    raise RuntimeError(f"{task} demonstration {index}: no valid demonstration in {scenes} scenes "
                       f"({reason})")


def generate(task: str, n: int | None = None, seed: int | None = None,
             progress=None) -> list[Demonstration]:
    """A set of synthetic demonstrations of a task.

    Parameters
    ----------
    task : str
        ``"sugar"`` (default 7 demonstrations, each with the bowl placed at random within
        :data:`dgmp.world.tasks.SUGAR_BOWL_RADIUS` of its nominal spot, the cup fixed) or
        ``"cleaning"`` (default 6, the nominal scene).
    n : int, optional
        Number of demonstrations (default :data:`DEFAULT_N`).
    seed : int, optional
        Seed (default :data:`DEFAULT_SEED`); the same seed gives the same set, bit for bit.
    progress : callable, optional
        Called as ``progress(done, n, demonstration)`` after each demonstration (e.g. the
        progress lines of ``dgmp demos``); it does not change the set.

    Returns
    -------
    list of Demonstration
        ``demo_00``, ``demo_01``, ...

    Raises
    ------
    ValueError
        For an unknown task, ``n < 1`` or a negative seed.
    """
    if task not in DEFAULT_N:
        raise ValueError(f"task: expected 'sugar' or 'cleaning', got {task!r}")
    n = DEFAULT_N[task] if n is None else n
    seed = DEFAULT_SEED[task] if seed is None else seed
    if int(n) != n or n < 1:
        raise ValueError(f"n: expected a positive integer, got {n!r}")
    if int(seed) != seed or seed < 0:
        raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
    out = []
    for i in range(int(n)):
        out.append(generate_one(task, int(seed), i))
        if progress is not None:
            progress(i + 1, int(n), out[-1])
    return out


def write_demonstrations(demos, directory: str | Path) -> Path:
    """Write a set of demonstrations into ``directory``, all or nothing.

    The files are written into a temporary sibling folder that then replaces ``directory``
    (an existing folder may hold only demonstration files, ``*.csv`` and ``*.json``).

    Parameters
    ----------
    demos : sequence of Demonstration
    directory : str or Path

    Returns
    -------
    Path
        The folder.

    Raises
    ------
    ValueError
        If ``directory`` exists and is not a folder of demonstration files.
    """
    import shutil
    import tempfile

    directory = Path(directory)
    if directory.exists():
        if not directory.is_dir():
            raise ValueError(f"{directory}: exists and is not a directory")
        other = [p.name for p in directory.iterdir() if p.suffix not in (".csv", ".json")]
        if other:
            raise ValueError(f"{directory}: holds files other than demonstrations ({other[:3]}); "
                             "not replacing it")
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=directory.parent, prefix=f".{directory.name}.tmp"))
    os.chmod(tmp, 0o755)                      # mkdtemp makes it private
    try:
        for d in demos:
            write_demonstration(d, tmp)
        old = None
        if directory.exists():
            old = Path(tempfile.mkdtemp(dir=directory.parent, prefix=f".{directory.name}.old"))
            os.rename(directory, old / directory.name)
        os.rename(tmp, directory)
        if old is not None:
            shutil.rmtree(old)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return directory
