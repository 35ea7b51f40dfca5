"""Synthetic demonstrations with known structure, for the learning and guiding-path tests.

Not a test module (no ``test_`` prefix): ``tests/test_features.py``, ``tests/test_model.py`` and
``tests/test_guide.py`` import it. Two families:

* :func:`joint_demos`: a smooth base joint trajectory; every demonstration is the base plus a
  per-demonstration offset ``a_i`` along one fixed joint direction (large), plus small noise in
  every joint, replayed under a random monotone time warp with its own length and duration. So
  the joint covariance has one known high-variance direction. Optionally a ``bowl`` landmark
  that moves with the demonstration: it is placed where that demonstration's tool is at the
  middle of the motion, so in the bowl frame the tool is consistent there although it varies in
  the world.
* :func:`sugar_demos`: spoon demonstrations built with ``robot.solve_ik`` from task-space
  keyframes relative to the bowl and the cup: scoop (spoon tipped down into the bowl), lift,
  carry *level* from the bowl to the cup at a height that varies per demonstration (evenly
  spread over +-3 cm), pour over the cup. The bowl moves per demonstration (+-2 cm), the cup a little.

Landmarks are :class:`Pose`, a namedtuple stand-in for ``scene.Pose`` (``position`` (3,),
``quaternion`` (4,) x, y, z, w).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from scipy.interpolate import CubicSpline, PchipInterpolator
from scipy.spatial.transform import Rotation

from dgmp.learning.demos import Demonstration
from dgmp.world import robot

Pose = namedtuple("Pose", ["position", "quaternion"])

def pose(position, rotvec=(0.0, 0.0, 0.0)) -> Pose:
    """A landmark pose from a position (m) and a rotation vector (rad)."""
    return Pose(np.asarray(position, float), Rotation.from_rotvec(rotvec).as_quat())


def random_warp(rng: np.random.Generator, n_knots: int = 6, strength: float = 0.4):
    """A random monotone piecewise-linear phase map [0, 1] -> [0, 1], as (knots_in, knots_out)."""
    inc = rng.uniform(1 - strength, 1 + strength, n_knots)
    out = np.r_[0.0, np.cumsum(inc)]
    return np.linspace(0, 1, n_knots + 1), out / out[-1]


def smooth_phase(warp, T: int) -> np.ndarray:
    """Phase of each of T samples under a warp, made smooth by a monotone cubic (PCHIP) spline."""
    return np.clip(PchipInterpolator(*warp)(np.linspace(0, 1, T)), 0.0, 1.0)


# ---------------------------------------------------------------------------
# joint-space demonstrations

Q_CENTRE = np.array([0.10, 0.10, -0.30, 0.10, 1.00, -0.10])
"""Centre of the base joint motion of :func:`joint_demos`, radians (arm raised in front)."""

HIGH_DIRECTION = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]) / np.sqrt(2.0)
"""The high-variance joint direction of :func:`joint_demos`: hip pitch and elbow roll together."""


def base_joint_motion(u: np.ndarray) -> np.ndarray:
    """Smooth joint trajectory (len(u), 6) over phase u in [0, 1], well inside the limits."""
    u = np.asarray(u, float)[:, None]
    amp = np.array([0.15, 0.35, 0.25, 0.30, 0.30, 0.40])
    freq = np.array([1.0, 1.5, 1.0, 2.0, 1.0, 1.5])
    phase0 = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 2.5])
    return Q_CENTRE + amp * np.sin(np.pi * freq * u + phase0) - amp * np.sin(phase0)


def joint_demos(rng: np.random.Generator, n: int = 7, T0: int = 200, spread: float = 0.12,
                noise: float = 0.002, tool: str = "spoon", moving_bowl: bool = False,
                consistent: bool = False) -> list[Demonstration]:
    """Demonstrations = base + a_i * HIGH_DIRECTION + noise, under random time warps.

    Parameters
    ----------
    rng : numpy.random.Generator
    n : int
        Number of demonstrations.
    T0 : int
        Nominal length; each demonstration has 0.85-1.15 T0 samples.
    spread : float
        Standard deviation of the per-demonstration offset a_i, radians (a_i are centred so the
        mean offset is zero).
    noise : float
        Standard deviation of a smooth per-demonstration wiggle in every joint, radians.
    tool : str
        Tool name.
    moving_bowl : bool
        Add a ``bowl`` landmark placed at the demonstration's tool position at phase 0.5 (so the
        tool is consistent in the bowl frame there); otherwise the bowl sits at one fixed pose.
    consistent : bool
        All demonstrations equal up to timing (no offset, no noise).

    Returns
    -------
    list of Demonstration
        Landmarks ``chair`` (fixed, under the robot) and ``bowl``.
    """
    a = rng.normal(size=n) * spread
    a -= a.mean()
    demos = []
    for i in range(n):
        T = int(rng.integers(int(0.85 * T0), int(1.15 * T0)))
        u = smooth_phase(random_warp(rng), T)
        q = base_joint_motion(u)
        if not consistent:
            s = np.linspace(0, 1, T)[:, None]
            wiggle = noise * np.sin(np.pi * s * rng.uniform(0.5, 2.0, 6) + rng.uniform(0, 6.3, 6))
            q = q + a[i] * HIGH_DIRECTION + wiggle
        q = np.clip(q, robot.LOWER, robot.UPPER)
        if moving_bowl:
            mid = robot.tool_points(base_joint_motion(np.array([0.5])) + (0 if consistent else a[i])
                                    * HIGH_DIRECTION, tool)[0, 0]
            bowl = pose(mid - np.array([0.0, 0.0, 0.05]))
        else:
            bowl = pose([0.25, 0.0, 0.24])
        landmarks = {"chair": pose([0.0, 0.0, 0.10]), "bowl": bowl}
        duration = rng.uniform(8.0, 12.0)
        demos.append(Demonstration(t=np.linspace(0.0, duration, T), q=q, landmarks=landmarks,
                                   task="sugar", tool=tool, name=f"demo_{i:02d}"))
    return demos


# ---------------------------------------------------------------------------
# sugar-like spoon demonstrations built with inverse kinematics

Q_SUGAR_REF = np.array([0.10, 0.0, -0.20, 1.0, 1.0, 0.0])
"""Reference configuration; the keyframes are placed around its (levelled) hand point."""
CARRY = (0.35, 0.75)
"""Phase interval in which the spoon is carried level from the bowl to the cup."""
SCOOP_PITCH = np.deg2rad(25.0)
POUR_PITCH = np.deg2rad(30.0)
BOWL_FROM_SCOOP = np.array([0.06, 0.03, -0.10])
"""Bowl origin relative to the nominal scoop hand point, metres (the bowl moves with the scoop)."""
CUP_FROM_POUR = np.array([0.06, 0.03, -0.12])


def _reference_spoon():
    """Hand point (3,) and horizontal handle direction (3,) of the spoon at Q_SUGAR_REF."""
    P = robot.tool_points(Q_SUGAR_REF, "spoon")[0]
    d = P[1] - P[0]
    d[2] = 0.0
    return P[0], d / np.linalg.norm(d)


def spoon_points(hand: np.ndarray, pitch: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Hand point and tip (N, 2, 3) of a spoon at ``hand`` (N, 3) with horizontal handle
    ``direction`` (3,), tipped down (tip lower) by ``pitch`` (N,) radians."""
    pitch = np.asarray(pitch, float)[:, None]
    down = np.array([0.0, 0.0, -1.0])
    d = np.cos(pitch) * direction + np.sin(pitch) * down
    return np.stack([hand, hand + robot.SPOON_LENGTH * d], axis=1)


def _smoothstep(x):
    return x * x * x * (10 - 15 * x + 6 * x * x)   # minimum-jerk profile on [0, 1]


def sugar_keyframes(db: np.ndarray, dz: float, dc: np.ndarray):
    """Keyframes (phase (K,), hand (K, 3), pitch (K,)) for bowl offset db, carry height dz, cup offset dc.

    start above the bowl -> scoop (tipped 25 deg, moves with the bowl) -> lifted level at the
    carry height -> carried level to the cup (same height) -> pour (tipped 30 deg, moves with the
    cup).
    """
    h0, _ = _reference_spoon()
    carry_end = h0 + np.array([0.0, 0.06, 0.0])
    phase = np.array([0.0, 0.2, CARRY[0], CARRY[1], 1.0])
    hand = np.array([h0 + db + [-0.02, -0.02, 0.03],
                     h0 + db + [0.0, 0.0, -0.02],
                     h0 + db + [0.0, 0.0, dz],
                     carry_end + dc + [0.0, 0.0, dz],
                     carry_end + dc + [0.01, 0.0, -0.01]])
    pitch = np.array([0.0, SCOOP_PITCH, 0.0, 0.0, POUR_PITCH])
    return phase, hand, pitch


def sugar_path(u: np.ndarray, db: np.ndarray, dz: float, dc: np.ndarray):
    """Hand positions (len(u), 3) and spoon pitch (len(u),) over phase u, minimum-jerk between keyframes."""
    knots, hands, pitches = sugar_keyframes(db, dz, dc)
    seg = np.clip(np.searchsorted(knots, u, side="right") - 1, 0, len(knots) - 2)
    x = _smoothstep((u - knots[seg]) / (knots[seg + 1] - knots[seg]))
    hand = hands[seg] + x[:, None] * (hands[seg + 1] - hands[seg])
    pitch = pitches[seg] + x * (pitches[seg + 1] - pitches[seg])
    return hand, pitch


def sugar_demos(rng: np.random.Generator, n: int = 7, T0: int = 500, n_ik: int = 101,
                height_spread: float = 0.03) -> list[Demonstration]:
    """Spoon demonstrations: scoop in the bowl, carry level at a varying height, pour in the cup.

    Parameters
    ----------
    rng : numpy.random.Generator
    n : int
        Number of demonstrations.
    T0 : int
        Nominal length; each has 0.9-1.1 T0 samples over 9-11 s.
    n_ik : int
        Phases per demonstration solved by inverse kinematics of the two tracked points (exact
        to 1e-6 m; the roll about the handle, which they do not fix, is left to the
        damped-least-squares steps from the warm start); joint angles in between are
        cubic-spline interpolated.
    height_spread : float
        Carry height offsets, evenly spaced over +-height_spread (in random order), metres.

    Returns
    -------
    list of Demonstration
        Landmarks ``chair`` (fixed), ``bowl`` (moved +-2 cm per demonstration, the scoop moves
        with it) and ``cup`` (+-5 mm, the pour moves with it); tool ``spoon``.
    """
    h0, direction = _reference_spoon()
    dz = rng.permutation(np.linspace(-height_spread, height_spread, n))   # evenly spread
    db = np.c_[rng.uniform(-0.02, 0.02, (n, 2)), np.zeros(n)]
    dc = np.c_[rng.uniform(-0.005, 0.005, (n, 2)), np.zeros(n)]
    # keyframes first (warm start Q_SUGAR_REF), then every phase warm-started from the
    # joint-space interpolation of its keyframes, so all samples stay on one IK branch
    keys = [sugar_keyframes(db[i], dz[i], dc[i]) for i in range(n)]
    key_targets = np.concatenate([spoon_points(k[1], k[2], direction) for k in keys])
    Qk, err = robot.solve_ik(key_targets, q0=Q_SUGAR_REF, iters=400, tol=1e-10)
    if err.max() > 1e-4:
        raise RuntimeError(f"sugar_demos: keyframe IK error {err.max():.2e} m (robot changed?)")
    Qk = Qk.reshape(n, len(keys[0][0]), 6)
    u_ik = np.linspace(0.0, 1.0, n_ik)
    targets, starts = [], []
    for i in range(n):
        hand, pitch = sugar_path(u_ik, db[i], dz[i], dc[i])
        targets.append(spoon_points(hand, pitch, direction))
        starts.append(np.stack([np.interp(u_ik, keys[i][0], Qk[i][:, j]) for j in range(6)], 1))
    Q, err = robot.solve_ik(np.concatenate(targets), q0=np.concatenate(starts), iters=400,
                            tol=1e-10)
    if err.max() > 1e-4:
        raise RuntimeError(f"sugar_demos: IK error {err.max():.2e} m (robot changed?)")
    Q = Q.reshape(n, n_ik, 6)
    nominal_scoop = h0 + np.array([0.0, 0.0, -0.02])
    nominal_pour = h0 + np.array([0.01, 0.06, -0.01])
    demos = []
    for i in range(n):
        T = int(rng.integers(int(0.9 * T0), int(1.1 * T0)))
        u = smooth_phase(random_warp(rng, strength=0.3), T)
        q = np.clip(CubicSpline(u_ik, Q[i], axis=0)(u), robot.LOWER, robot.UPPER)
        landmarks = {"chair": pose([-0.01, 0.0, 0.11]),
                     "bowl": pose(nominal_scoop + BOWL_FROM_SCOOP + db[i]),
                     "cup": pose(nominal_pour + CUP_FROM_POUR + dc[i])}
        demos.append(Demonstration(t=np.linspace(0.0, rng.uniform(9.0, 11.0), T), q=q,
                                   landmarks=landmarks, task="sugar", tool="spoon",
                                   name=f"demo_{i:02d}"))
    return demos
