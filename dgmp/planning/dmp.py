"""Dynamic movement primitives with obstacle avoidance: a peer learning-from-demonstration method.

The paper sets DGMP against learning methods that "can also incorporate consideration of
obstacles using potential fields [20], but this approach is sensitive to local minima" (Sec. 2).
Reference [20] is Pastor, Hoffmann, Asfour and Schaal (2009): dynamic movement primitives
(DMPs) learned from a demonstration, generalised to a new start and goal, with a coupling term
that steers the end effector around point obstacles.  This module runs that method on our
sugar task, with the DMPs of the maintained library ``movement_primitives`` (0.9.1), so that
chapter 8 can compare it with MC-RRM on the same demonstrations and the same 27 cases.

The method, as implemented here
-------------------------------
1. **Segments** (:func:`learn_skill`).  The demonstrations record their phases (rest, reach,
   dip, scoop, carry, pour, unroll, return; :mod:`dgmp.learning.demos`); read through the model's
   alignment (:func:`dgmp.learning.model.phase_spans`) they cut the aligned time axis 0..T-1 into
   contiguous segments, one DMP per segment, each ending where the next begins (Pastor et al.
   build a task from a sequence of primitives in the same way, each with its own goal).
2. **Task space** (Pastor et al. run the DMPs on the end-effector pose and map to joints by
   inverse kinematics).  The state of a segment's DMP is the pose of the spoon: the position
   of its *control point* (default :data:`CONTROL_POINT`, the centre of the spoon bowl, where the
   sugar is and the part that passes closest to an obstacle) and the orientation of the tool
   frame, as a quaternion.  Position: ``movement_primitives.dmp.DMP`` with three dimensions;
   orientation: ``CartesianDMP`` (Ude et al. 2014's quaternion DMP; only its orientation part
   is used, because ``CartesianDMP.open_loop`` hands one coupling term to both its position
   and its quaternion integrator, and a 3-D obstacle term makes no sense on a quaternion).
   Both use Pastor et al.'s modified transformation system (``smooth_scaling=True``):
   τ²ÿ = α(β(g - y) - τẏ - β(g - y₀)z) + f(z) + C, so a moved goal scales no shape by
   (g - y₀), which is the point of their formulation.
3. **What is learned.** Each segment is expressed in the frame of one landmark, by default
   the one its phase is about (:data:`PHASE_LANDMARKS`: the bowl for reach, dip and scoop, the
   cup for carry, pour and unroll, the chair for rest and return); a phase without one gets
   the landmark in whose frame the demonstrations agree best at the segment's end (smallest
   trace of the learned tool-point covariance ``model.cov`` there).  The DMP imitates the
   *mean* of the demonstrations' spoon poses in that frame on the aligned time axis (the
   demonstrations' landmark poses are known; orientations are averaged as sign-aligned
   normalised quaternions).  Pastor et al. learned from one demonstration; the mean uses all
   of them, as DGMP does, and the alignment is DGMP's own (``model.aligned``).
4. **Generalisation** (:func:`rollout`).  Segment k starts at the state where segment k-1
   ended (at rest: every DMP ends with zero velocity) and its goal is the demonstrated segment
   end *in its landmark's frame*, mapped into the new scene: the scoop goes to the moved bowl,
   the pour to the cup.  Its duration is the segment's slots times ``model.dt``, and it is
   sampled every ``model.dt``, so the output has exactly one pose per aligned slot.
5. **Obstacles** (:class:`ObstacleCoupling`, :func:`pastor_term`).  Pastor et al.'s coupling
   term for a point obstacle o, p(y, v) = γ R v φ exp(-βφ), with φ the angle between the
   velocity and o - y and R the rotation by 90° about (o - y) × v (the value of
   ``movement_primitives``' ``obstacle_avoidance_acceleration_3d``, computed without its
   per-call overhead; γ = 1000, β = 20/π, the library's defaults, and v = τẏ as in Pastor
   et al.'s transformation system).  It has no distance term: an obstacle anywhere ahead steers as
   much as a near one.  Our obstacles are solids (cylinder, box, sphere, the convex hull of a
   mesh), not points: each is the point obstacle at its surface point nearest to the control
   point, recomputed at every integration step, and the terms of several obstacles add.  The
   term acts on the control point's position only: the orientation DMP keeps the demonstrated
   orientation (a level spoon while carrying) whatever the detour, and nothing steers the rest
   of the spoon or the arm (Pastor et al.'s term acts on the end effector alone).  The bowl and
   the cup are landmarks the demonstrations dealt with, not obstacles.
6. **Joints.**  The spoon poses become targets of the tracked tool points (hand and tip) and
   of the spoon-bowl normal (``robot.solve_ik``'s ``up``), solved in one batched damped-least-squares
   call within the joint limits, seeded at every slot with the model's mean joint trajectory
   and pulled weakly toward it (``posture_weight``: a rest posture resolving the redundancy,
   here the demonstrated posture of that slot), the pull dropped for the last iterations so
   that the targets are met where the arm can.  The
   primitives know nothing of the arm: near the RShoulderRoll limit (the reach toward a moved
   bowl, a detour) the arm cannot follow them exactly.  A plan whose spoon misses its targets
   anywhere by more than ``ik_tol`` (default 3 cm: a real arm's tracking controller would
   execute a few centimetres of error in free space, and the evaluation judges what is
   executed) is "no_solution".
7. **Integration.**  The DMPs are integrated with the library's Euler scheme at ``dt / 10``
   (:data:`STEP_FUNCTION`, :data:`SUBSTEPS`), not its default RK4, whose step evaluates the
   forcing term one step ahead (see :data:`STEP_FUNCTION`).

What it does not do: check collisions (the experiment's PyBullet evaluation judges contacts and
spills), or look ahead.  The coupling term is purely local, the paper's point: heading straight
at an obstacle (φ = 0) it vanishes, so a spoon carried straight at a canister goes through it;
and the attractor pulls the spoon back to the demonstrated path once the obstacle is passed.

References
----------
Pastor, P., Hoffmann, H., Asfour, T. and Schaal, S. (2009). Learning and generalization of motor
skills by learning from demonstration. ICRA, 763-768 (the paper's ref. [20]).
Ijspeert, A. J., Nakanishi, J., Hoffmann, H., Pastor, P. and Schaal, S. (2013). Dynamical
movement primitives: learning attractor models for motor behaviors. Neural Computation 25(2).
Ude, A., Nemec, B., Petric, T. and Morimoto, J. (2014). Orientation in Cartesian space dynamic
movement primitives. ICRA.
Fabisch, A. movement_primitives (software, BSD-3), https://github.com/dfki-ric/movement_primitives
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from time import perf_counter

import numpy as np
from scipy.spatial.transform import Rotation

from dgmp.learning import features
from dgmp.problem import Plan, trajectory_cost
from dgmp.world import robot

__all__ = ["STEP_FUNCTION", "SUBSTEPS", "PHASE_LANDMARKS", "CONTROL_POINT", "DMPOptions",
           "Segment", "Skill", "ObstacleCoupling", "nearest_surface_points", "pastor_term",
           "learn_skill", "rollout", "Rollout", "tool_targets", "DMPResult", "plan_dmp",
           "run_dmp"]

STEP_FUNCTION = "euler-cython"
"""Integrator of the DMPs (``movement_primitives``' Euler scheme, compiled).  Not the library's
default RK4: its step from t - dt to t evaluates the forcing term at the phases of t, t + dt/2
and t + dt, one step ahead, which shifts a fast primitive by one step (1.2 cm on our reach at
0.55 m/s)."""
SUBSTEPS = 10
"""Euler sub-steps per aligned slot (``int_dt = model.dt / SUBSTEPS``)."""

PHASE_LANDMARKS = {"rest": "chair", "reach": "bowl", "dip": "bowl", "scoop": "bowl",
                   "carry": "cup", "pour": "cup", "unroll": "cup", "return": "chair",
                   "lower": "table", "wipe": "table", "lift": "table"}
"""The landmark of each recorded phase of the sugar and cleaning demonstrations (the bowl for
the scoop, the cup for the pour).  A phase not listed, or whose landmark the model lacks, gets
the landmark in whose frame the demonstrations agree best at the phase's end."""

CONTROL_POINT = np.array([0.086, 0.0, 0.0])
"""Point of the spoon the position DMP moves, in the tool frame, metres: the centre of the spoon bowl
(the spoon bowl floor spans x = 0.064..0.108 in the tool frame, ``robot._SPOON_SHAPES``)."""


@dataclass(frozen=True)
class DMPOptions:
    """Options of :func:`plan_dmp` (see the module docstring).

    Parameters
    ----------
    gamma : float
        Gain γ of the obstacle coupling term (default 1000, ``movement_primitives``' default,
        after Ijspeert et al. 2013), >= 0; 0 switches the avoidance off.
    beta : float
        Decay β of the coupling term over the steering angle φ, rad⁻¹ (default 20/π, the
        library's), > 0; the term is largest at φ = 1/β.
    n_weights : int
        Radial basis functions per dimension of each segment's forcing term, >= 1.
    ik_tol : float
        Largest tracked-point error the inverse kinematics may leave at any slot, metres, > 0.
    up_weight : float
        Weight of the spoon-bowl-normal residual in the inverse kinematics (``robot.solve_ik``).
    ik_iters : int
        Iterations of the inverse kinematics, >= 1 (then 30 more without the posture term).
    posture_weight : float
        Weight of the pull toward the demonstrated posture (``model.joint_mean`` at the same
        slot) in the inverse kinematics, metres per radian, >= 0 (a rest posture resolving the
        arm's redundancy); ``robot.solve_ik``'s ``rest_weight``.
    control_point : tuple of float or None
        The moved point in the tool frame, metres; None: :data:`CONTROL_POINT` for the spoon,
        the tracked point for the towel.
    phase_landmarks : dict of str to str or None
        The landmark of each phase; None: :data:`PHASE_LANDMARKS`.
    influence : float or None
        Not in Pastor et al.: an obstacle acts only while the control point is within this
        distance of its surface, metres (> 0); None (default): everywhere, as in their term.
    """

    gamma: float = 1000.0
    beta: float = 20.0 / math.pi
    n_weights: int = 20
    ik_tol: float = 0.03
    up_weight: float = 0.1
    ik_iters: int = 100
    posture_weight: float = 0.01
    control_point: tuple | None = None
    phase_landmarks: dict | None = None
    influence: float | None = None

    def __post_init__(self):
        if not (math.isfinite(self.gamma) and self.gamma >= 0):
            raise ValueError(f"gamma: expected a finite number >= 0, got {self.gamma!r}")
        if not (math.isfinite(self.beta) and self.beta > 0):
            raise ValueError(f"beta: expected a finite number > 0, got {self.beta!r}")
        if int(self.n_weights) != self.n_weights or self.n_weights < 1:
            raise ValueError(f"n_weights: expected a positive integer, got {self.n_weights!r}")
        if not (math.isfinite(self.ik_tol) and self.ik_tol > 0):
            raise ValueError(f"ik_tol: expected a finite number > 0, got {self.ik_tol!r}")
        if not (math.isfinite(self.up_weight) and self.up_weight >= 0):
            raise ValueError(f"up_weight: expected a finite number >= 0, got {self.up_weight!r}")
        if not (math.isfinite(self.posture_weight) and self.posture_weight >= 0):
            raise ValueError(f"posture_weight: expected a finite number >= 0, got "
                             f"{self.posture_weight!r}")
        if int(self.ik_iters) != self.ik_iters or self.ik_iters < 1:
            raise ValueError(f"ik_iters: expected a positive integer, got {self.ik_iters!r}")
        if self.influence is not None and not (math.isfinite(self.influence)
                                               and self.influence > 0):
            raise ValueError(f"influence: expected None or a finite number > 0, got "
                             f"{self.influence!r}")
        if self.control_point is not None:
            cp = np.asarray(self.control_point, float)
            if cp.shape != (3,) or not np.all(np.isfinite(cp)):
                raise ValueError(f"control_point: expected 3 finite numbers, got "
                                 f"{self.control_point!r}")


# --------------------------------------------------------------------------------------------
# Poses: (p, q) with p (n, 3) metres and q (n, 4) quaternions (w, x, y, z) as pytransform3d and
# movement_primitives use them (the scene's are (x, y, z, w)).
# --------------------------------------------------------------------------------------------

def _wxyz(R: np.ndarray) -> np.ndarray:
    """Quaternions (n, 4) w, x, y, z of rotation matrices (n, 3, 3)."""
    return Rotation.from_matrix(R).as_quat()[..., [3, 0, 1, 2]]


def _matrices(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of quaternions (n, 4) w, x, y, z."""
    return Rotation.from_quat(np.asarray(q_wxyz)[..., [1, 2, 3, 0]]).as_matrix()


def _continuous(q: np.ndarray) -> np.ndarray:
    """Quaternions (n, 4) with signs flipped so that consecutive ones have dot product >= 0."""
    q = np.array(q, dtype=float)
    flip = np.cumprod(np.r_[1.0, np.sign(np.einsum("ij,ij->i", q[1:], q[:-1]) + 1e-300)])
    return q * flip[:, None]


def _landmark(landmarks, name: str, where: str):
    """(R (3, 3), o (3,)) of landmark ``name``: landmark-to-world rotation and origin."""
    if name not in landmarks:
        raise ValueError(f"{where}: landmark {name!r} missing (has {sorted(landmarks)})")
    pose = landmarks[name]
    R = Rotation.from_quat(np.asarray(pose.quaternion, float)).as_matrix()
    return R, np.asarray(pose.position, float)


def _control_pose(Q: np.ndarray, tool: str, cp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World position (n, 3) of the control point and tool rotation (n, 3, 3) at joints Q (n, 6)."""
    F = robot.fk(Q, tool).frame("tool")
    R = F[:, :3, :3]
    return F[:, :3, 3] + R @ cp, R


# --------------------------------------------------------------------------------------------
# Obstacles as moving point obstacles
# --------------------------------------------------------------------------------------------

def _obstacle_frame(ob) -> tuple[np.ndarray, np.ndarray]:
    """Obstacle-to-world rotation (3, 3) and centre (3,)."""
    return (Rotation.from_quat(np.asarray(ob.pose.quaternion, float)).as_matrix(),
            np.asarray(ob.pose.position, float))


def _nearest_one(ob, y: np.ndarray, hull=None, frame=None) -> np.ndarray:
    """Surface point (n, 3) of obstacle ``ob`` nearest to each of the points y (n, 3), world."""
    R, c = _obstacle_frame(ob) if frame is None else frame
    local = (y - c) @ R                                   # obstacle frame: R^T (y - c)
    if ob.shape == "cylinder" and len(local) == 1:        # fast path of the coupling term
        r, h = float(ob.size["radius"]), 0.5 * float(ob.size["height"])
        x, yy, z = local[0]
        rho = math.hypot(x, yy)
        ux, uy = (x / rho, yy / rho) if rho > 0 else (1.0, 0.0)
        if rho < r and abs(z) < h:                        # inside: nearest of side and caps
            if r - rho <= h - abs(z):
                s = np.array([ux * r, uy * r, z])
            else:
                s = np.array([x, yy, math.copysign(h, z)])
        else:
            k = min(rho, r)
            s = np.array([ux * k, uy * k, min(max(z, -h), h)])
        return (R @ s + c)[None]
    if ob.shape == "sphere":
        r = float(ob.size["radius"])
        d = np.linalg.norm(local, axis=1, keepdims=True)
        u = np.where(d > 0, local / np.maximum(d, 1e-300), np.array([0.0, 0.0, 1.0]))
        s = r * u
    elif ob.shape == "box":
        h = 0.5 * np.asarray(ob.size["extents"], float)
        s = np.clip(local, -h, h)
        inside = np.all(np.abs(local) < h, axis=1)
        if inside.any():                                  # to the nearest face
            gap = h - np.abs(local[inside])
            axis = np.argmin(gap, axis=1)
            si = local[inside].copy()
            rows = np.arange(len(si))
            si[rows, axis] = np.sign(si[rows, axis] + 1e-300) * h[axis]
            s[inside] = si
    elif ob.shape == "cylinder":
        r, h = float(ob.size["radius"]), 0.5 * float(ob.size["height"])
        rho = np.linalg.norm(local[:, :2], axis=1)
        u = np.where(rho[:, None] > 0, local[:, :2] / np.maximum(rho, 1e-300)[:, None],
                     np.array([1.0, 0.0]))
        s = np.column_stack([u * np.minimum(rho, r)[:, None], np.clip(local[:, 2], -h, h)])
        inside = (rho < r) & (np.abs(local[:, 2]) < h)
        side = inside & (r - rho <= h - np.abs(local[:, 2]))
        cap = inside & ~side
        s[side, :2] = u[side] * r
        s[cap, 2] = np.sign(local[cap, 2] + 1e-300) * h
    elif ob.shape == "mesh":                              # the convex hull is the obstacle
        import trimesh

        tri = hull.triangles                              # (F, 3, 3); no rtree needed
        F = len(tri)
        cand = trimesh.triangles.closest_point(np.tile(tri, (len(local), 1, 1)),
                                               np.repeat(local, F, axis=0)).reshape(-1, F, 3)
        best = np.argmin(np.linalg.norm(cand - local[:, None], axis=2), axis=1)
        s = cand[np.arange(len(local)), best]
    else:
        raise ValueError(f"obstacle {ob.name!r}: unknown shape {ob.shape!r}")
    return s @ R.T + c


def _hulls(obstacles) -> list:
    """Convex hulls (obstacle frame) of the mesh obstacles, None for the others."""
    out = []
    for ob in obstacles:
        if ob.shape == "mesh":
            from dgmp.world.scene import obstacle_mesh

            out.append(obstacle_mesh(ob).convex_hull)
        else:
            out.append(None)
    return out


def nearest_surface_points(obstacles, y) -> tuple[np.ndarray, np.ndarray]:
    """The nearest surface point of every obstacle to every point, and the distances.

    Parameters
    ----------
    obstacles : sequence of dgmp.world.scene.Obstacle
        Cylinders (axis = local z), boxes, spheres, meshes (their convex hull).
    y : array_like, shape (n, 3) or (3,)
        Points in the world frame, metres.

    Returns
    -------
    points : ndarray, shape (m, n, 3)
        Nearest surface point of obstacle j to point i, world frame, metres.
    distance : ndarray, shape (m, n)
        |y_i - points_ji|, metres (0 on the surface; a point inside a solid gets the distance
        to its nearest face, also positive).
    """
    y = np.atleast_2d(np.asarray(y, float))
    if y.shape[1] != 3:
        raise ValueError(f"y: expected shape (n, 3), got {y.shape}")
    hulls = _hulls(obstacles)
    pts = np.array([_nearest_one(ob, y, hull) for ob, hull in zip(obstacles, hulls)]
                   ).reshape(len(obstacles), len(y), 3)
    return pts, np.linalg.norm(pts - y[None], axis=2)


class ObstacleCoupling:
    """Pastor et al.'s obstacle-avoidance coupling term over the scene's solid obstacles.

    ``coupling(y, yd)`` is the interface of ``movement_primitives`` coupling terms: y and yd are
    the position DMP's state (3,) and velocity (3,) in the segment's landmark frame; it returns
    (0, C) with C = Σ_j γ R_j v φ_j exp(-β φ_j) (Pastor et al. 2009; the library's
    ``obstacle_avoidance_acceleration_3d``), o_j being obstacle j's surface point nearest to y.
    Pastor et al. write the transformation system in the scaled velocity v = τẏ
    (τv̇ = K(g - x) - Dv - K(g - x₀)s + Kf(s) + p(x, v)), the library in ẏ
    (τ²ÿ = ... + C); the two agree when C = p(y, τẏ), so the term is evaluated at v = τẏ and
    γ, β keep the meaning (and the values) of Pastor et al.'s.

    Parameters
    ----------
    obstacles : sequence of dgmp.world.scene.Obstacle
    frame : (ndarray (3, 3), ndarray (3,))
        Landmark-to-world rotation and origin of the DMP's frame.
    gamma, beta : float
        See :class:`DMPOptions`.
    tau : float
        The DMP's duration τ, seconds (default 1: the term in ẏ itself).
    influence : float or None
        Distance beyond which an obstacle does not act, metres (None: no limit).
    """

    def __init__(self, obstacles, frame, gamma: float, beta: float, tau: float = 1.0,
                 influence: float | None = None):
        self.obstacles = tuple(obstacles)
        self.R, self.o = (np.asarray(frame[0], float), np.asarray(frame[1], float))
        self.gamma = float(gamma)
        self.beta = float(beta)
        self.tau = float(tau)
        self.influence = None if influence is None else float(influence)
        self._hulls = _hulls(self.obstacles)
        self._frames = [_obstacle_frame(ob) for ob in self.obstacles]

    def nearest(self, y: np.ndarray) -> np.ndarray:
        """Nearest surface points (m, 3) of the obstacles to y (3,), both in the DMP's frame."""
        yw = self.R @ y + self.o
        pts = [_nearest_one(ob, yw[None], h, f)[0]
               for ob, h, f in zip(self.obstacles, self._hulls, self._frames)]
        return (np.array(pts).reshape(-1, 3) - self.o) @ self.R

    def coupling(self, y, yd):
        """(velocity term (3,) = 0, acceleration term (3,)) at position y, velocity yd."""
        y = np.asarray(y, float)
        v = self.tau * np.asarray(yd, float)                  # v = τẏ (Pastor et al.)
        cdd = np.zeros(3)
        speed = math.sqrt(v @ v)
        if self.gamma == 0.0 or not self.obstacles or speed == 0.0:
            return np.zeros(3), cdd
        for o in self.nearest(y):       # the terms of several obstacles add (Pastor et al.)
            if self.influence is not None and np.linalg.norm(o - y) > self.influence:
                continue
            cdd += pastor_term(y, v, o, self.gamma, self.beta, speed)
        return np.zeros(3), cdd


def pastor_term(y, v, o, gamma: float, beta: float, speed: float | None = None) -> np.ndarray:
    """Pastor et al.'s (2009) obstacle term p(y, v) = γ R v φ exp(-βφ) for a point obstacle.

    φ is the angle between v and o - y; R rotates by 90° about r = (o - y) × v, and since
    r ⟂ v, R v = r̂ × v (Rodrigues).  The same value as ``movement_primitives``'
    ``obstacle_avoidance_acceleration_3d`` (``tests/test_dmp.py``), without its per-call
    matrix construction (this runs at every integration step).

    Parameters
    ----------
    y, v, o : ndarray, shape (3,)
        Position, velocity and the obstacle point (any consistent units).
    gamma, beta : float
    speed : float, optional
        |v| when already known.

    Returns
    -------
    ndarray, shape (3,)
    """
    d = o - y
    speed = math.sqrt(v @ v) if speed is None else speed
    dist = math.sqrt(d @ d)
    r = np.cross(d, v)
    nr = math.sqrt(r @ r)
    if speed == 0.0 or dist == 0.0 or nr == 0.0:        # no steering direction (φ = 0 or π)
        return np.zeros(3)
    phi = math.acos(max(-1.0, min(1.0, (d @ v) / (dist * speed))))
    return gamma * np.cross(r / nr, v) * phi * math.exp(-beta * phi)   # Pastor et al. (2009)


# --------------------------------------------------------------------------------------------
# Learning
# --------------------------------------------------------------------------------------------

@dataclass
class Segment:
    """One learned primitive: a phase of the task between two aligned slots.

    Attributes
    ----------
    phase : str
        Name of the demonstrations' phase (e.g. ``"carry"``).
    landmark : str
        Landmark whose frame the primitive lives in.
    start, end : int
        First and last aligned slot (the next segment starts at ``end``).
    position : movement_primitives.dmp.DMP
        Three-dimensional DMP of the control point, in the landmark frame.
    orientation : movement_primitives.dmp.CartesianDMP
        Its quaternion part is the tool orientation in the landmark frame.
    demo_p : ndarray, shape (end - start + 1, 3)
        The imitated mean control-point positions, landmark frame, metres.
    demo_q : ndarray, shape (end - start + 1, 4)
        The imitated mean orientations (w, x, y, z), landmark frame.
    """

    phase: str
    landmark: str
    start: int
    end: int
    position: object
    orientation: object
    demo_p: np.ndarray
    demo_q: np.ndarray


@dataclass
class Skill:
    """The learned sequence of primitives of one task (:func:`learn_skill`).

    Attributes
    ----------
    segments : list of Segment
        Contiguous in time: ``segments[0].start == 0``, ``segments[-1].end == T - 1``.
    T : int
        Aligned slots.
    dt : float
        Seconds per slot.
    tool : str
    control_point : ndarray, shape (3,)
        In the tool frame, metres.
    """

    segments: list
    T: int
    dt: float
    tool: str
    control_point: np.ndarray


def _default_control_point(tool: str) -> np.ndarray:
    return CONTROL_POINT.copy() if tool == "spoon" else robot.get_tool(tool).points[0].copy()


def learn_skill(model, demos, options: DMPOptions = DMPOptions()) -> Skill:
    """Learn one position DMP and one orientation DMP per phase of the demonstrations.

    Parameters
    ----------
    model : dgmp.learning.model.TaskModel
        Learned from ``demos`` (its alignment ``aligned``/``taus`` and ``demo_names`` are used).
    demos : sequence of dgmp.learning.demos.Demonstration
        The demonstrations, with their landmark poses and recorded phases.
    options : DMPOptions

    Returns
    -------
    Skill

    Raises
    ------
    ValueError
        If the model has no alignment, a demonstration of the model is missing from
        ``demos`` or holds another tool, the demonstrations recorded no phases, or a landmark
        is missing.
    """
    from movement_primitives.dmp import DMP, CartesianDMP

    from dgmp.learning import model as model_mod

    if model.aligned is None or model.taus is None:
        raise ValueError("model: has no alignment (model.aligned is None); learn it with "
                         "dgmp.learning.model.learn")
    demos = list(demos)
    by_name = {getattr(d, "name", ""): d for d in demos}
    missing = [n for n in model.demo_names if n not in by_name]
    if missing or not model.demo_names:
        raise ValueError(f"demos: the model was learned from {list(model.demo_names)}, "
                         f"missing {missing or 'all'}")
    ordered = [by_name[n] for n in model.demo_names]
    other = [d.name for d in ordered if getattr(d, "tool", model.tool) != model.tool]
    if other:
        raise ValueError(f"demos: {other} hold a different tool than the model's "
                         f"{model.tool!r} (demonstrations of another task?)")
    phases = model_mod.phase_spans(model, ordered)
    if not phases:
        raise ValueError("demos: no phases recorded (Demonstration.phases); the DMP segments "
                         "come from them")
    T, dt = model.T, float(model.dt)
    cp = (_default_control_point(model.tool) if options.control_point is None
          else np.asarray(options.control_point, float))
    # Phase boundaries: each phase runs from its start slot to the next phase's start.
    order = sorted(phases.items(), key=lambda kv: kv[1][0])
    cuts = [0, *sorted({int(a) for _, (a, _) in order if 0 < a < T - 1}), T - 1]
    names = _segment_names(order, cuts)               # names[k]: segment cuts[k]..cuts[k+1]
    N = len(ordered)
    Q = model.aligned[:, :, :6].reshape(-1, 6)
    P_world, R_world = _control_pose(Q, model.tool, cp)
    P_world = P_world.reshape(N, T, 3)
    R_world = R_world.reshape(N, T, 3, 3)
    point_blocks = model.cov[1:]                           # one (T, 3P, 3P) per landmark
    landmark_of = PHASE_LANDMARKS if options.phase_landmarks is None else options.phase_landmarks
    segments = []
    for k in range(len(cuts) - 1):
        a, b = cuts[k], cuts[k + 1]
        lm = landmark_of.get(names[k])
        if lm not in model.landmarks:                      # where the demos agree best at the end
            scene = [j for j, n in enumerate(model.landmarks) if n not in features.ROBOT_LANDMARKS]
            lm = model.landmarks[scene[int(np.argmin([np.trace(point_blocks[j][b]) for j in scene]))]]
        p_loc = np.empty((N, b - a + 1, 3))
        q_loc = np.empty((N, b - a + 1, 4))
        for i, d in enumerate(ordered):
            Rl, ol = _landmark(d.landmarks, lm, getattr(d, "name", "demo"))
            p_loc[i] = (P_world[i, a:b + 1] - ol) @ Rl     # landmark frame: R^T (p - o)
            q_loc[i] = _continuous(_wxyz(Rl.T @ R_world[i, a:b + 1]))
        q_loc *= np.sign(np.einsum("nti,ti->nt", q_loc, q_loc[0]) + 1e-300)[:, :, None]
        p_mean = p_loc.mean(axis=0)
        q_mean = q_loc.mean(axis=0)
        q_mean /= np.linalg.norm(q_mean, axis=1, keepdims=True)
        tau = (b - a) * dt
        times = dt * np.arange(b - a + 1)
        pos = DMP(3, execution_time=tau, dt=dt, n_weights_per_dim=int(options.n_weights),
                  int_dt=dt / SUBSTEPS, smooth_scaling=True)
        pos.imitate(times, p_mean)
        rot = CartesianDMP(execution_time=tau, dt=dt, n_weights_per_dim=int(options.n_weights),
                           int_dt=dt / SUBSTEPS, smooth_scaling=True)
        rot.imitate(times, np.hstack([p_mean, q_mean]))
        segments.append(Segment(names[k], lm, a, b, pos, rot, p_mean, q_mean))
    return Skill(segments, T, dt, model.tool, cp)


def _segment_names(order, cuts) -> list[str]:
    """Phase name of each segment cuts[k]..cuts[k+1]: the last phase starting at or before it."""
    names = []
    for a in cuts[:-1]:
        started = [n for n, (s, _) in order if s <= a]
        names.append(started[-1] if started else order[0][0])
    return names


# --------------------------------------------------------------------------------------------
# Execution
# --------------------------------------------------------------------------------------------

@dataclass
class Rollout:
    """A skill run in a scene (:func:`rollout`), in the world frame.

    Attributes
    ----------
    p : ndarray, shape (T, 3)
        Control-point positions, metres, one per aligned slot.
    R : ndarray, shape (T, 3, 3)
        Tool orientations.
    clearance : ndarray, shape (T,)
        Distance of the control point to the nearest obstacle surface, metres (inf without
        obstacles).
    """

    p: np.ndarray
    R: np.ndarray
    clearance: np.ndarray


def _run(dmp, start, goal, n: int, coupling=None) -> np.ndarray:
    """Open-loop run of a DMP from start to goal: the first n + 1 states (one per slot)."""
    dmp.configure(start_y=np.asarray(start, float), goal_y=np.asarray(goal, float))
    _, Y = dmp.open_loop(coupling_term=coupling, step_function=STEP_FUNCTION)
    if len(Y) < n + 1:                       # np.arange(0, τ + dt, dt) rounding
        Y = np.vstack([Y, np.repeat(Y[-1:], n + 1 - len(Y), axis=0)])
    return Y[:n + 1]


def rollout(skill: Skill, scene, start_pose, options: DMPOptions = DMPOptions(),
            obstacles=None) -> Rollout:
    """Run the skill's primitives one after the other in a scene (module docstring, 4-5).

    Parameters
    ----------
    skill : Skill
    scene : dgmp.world.scene.Scene
        Supplies the landmark poses (the goals) and, unless ``obstacles`` is given, the
        obstacles.
    start_pose : (ndarray (3,), ndarray (3, 3))
        World position of the control point and tool rotation at slot 0.
    options : DMPOptions
        ``gamma`` and ``beta`` of the coupling term.
    obstacles : sequence of Obstacle, optional
        Overrides ``scene.obstacles`` (e.g. () for the demonstrated motion without avoidance).

    Returns
    -------
    Rollout
    """
    obstacles = tuple(scene.obstacles if obstacles is None else obstacles)
    p0, R0 = np.asarray(start_pose[0], float), np.asarray(start_pose[1], float)
    ps, Rs = [p0[None]], [R0[None]]
    for seg in skill.segments:
        Rl, ol = _landmark(scene.landmarks, seg.landmark, "scene")
        n = seg.end - seg.start
        y0 = (p0 - ol) @ Rl
        q0 = _wxyz((Rl.T @ R0)[None])[0]
        qg = seg.demo_q[-1] * np.sign(np.dot(seg.demo_q[-1], q0) + 1e-300)
        coupling = (ObstacleCoupling(obstacles, (Rl, ol), options.gamma, options.beta,
                                     seg.position.execution_time_, options.influence)
                    if obstacles and options.gamma > 0 else None)
        Yp = _run(seg.position, y0, seg.demo_p[-1], n, coupling)            # Pastor et al. (2009)
        Yr = _run(seg.orientation, np.r_[y0, q0], np.r_[seg.demo_p[-1], qg], n)
        p_w = Yp @ Rl.T + ol
        R_w = Rl @ _matrices(Yr[:, 3:])
        ps.append(p_w[1:])
        Rs.append(R_w[1:])
        p0, R0 = p_w[-1], R_w[-1]
    p = np.vstack(ps)
    R = np.concatenate(Rs)
    if obstacles:
        clearance = nearest_surface_points(obstacles, p)[1].min(axis=0)
    else:
        clearance = np.full(len(p), np.inf)
    return Rollout(p, R, clearance)


def tool_targets(p: np.ndarray, R: np.ndarray, tool: str, control_point) -> tuple:
    """Inverse-kinematics targets of a tool pose sequence.

    Parameters
    ----------
    p : ndarray, shape (n, 3)
        Control-point positions, world, metres.
    R : ndarray, shape (n, 3, 3)
        Tool orientations.
    tool : str
    control_point : array_like, shape (3,)
        In the tool frame, metres.

    Returns
    -------
    targets : ndarray, shape (n, P, 3)
        World positions of the tool's tracked points.
    up : ndarray, shape (n, 3)
        Tool z axis (the spoon-bowl normal for the spoon).
    """
    local = robot.get_tool(tool).points - np.asarray(control_point, float)   # (P, 3)
    targets = p[:, None, :] + np.einsum("nij,pj->npi", R, local)
    return targets, R[:, :, 2].copy()


@dataclass
class DMPResult:
    """Everything :func:`run_dmp` computed, for diagnostics and figures.

    Attributes
    ----------
    plan : Plan
        The plan (:func:`plan_dmp` returns it alone).
    rollout : Rollout
        The primitives' spoon poses in the scene, one per slot.
    ik_error : ndarray, shape (T,)
        Largest tracked-point distance from its target at each slot after the inverse
        kinematics, metres (how far the arm could not follow the primitive).
    q : ndarray, shape (T, 6)
        The joint trajectory, radians, whether or not it met ``ik_tol``.
    skill : Skill
    """

    plan: Plan
    rollout: Rollout
    ik_error: np.ndarray
    q: np.ndarray
    skill: Skill


def plan_dmp(model, scene, demos, *, options: DMPOptions = DMPOptions(), problem=None,
             q_start=None, skill: Skill | None = None) -> Plan:
    """Plan a task execution with DMPs and obstacle avoidance (Pastor et al. 2009).

    ``run_dmp(...).plan``; see :func:`run_dmp`.
    """
    return run_dmp(model, scene, demos, options=options, problem=problem, q_start=q_start,
                   skill=skill).plan


def run_dmp(model, scene, demos, *, options: DMPOptions = DMPOptions(), problem=None,
            q_start=None, skill: Skill | None = None) -> DMPResult:
    """Plan a task execution with DMPs and obstacle avoidance, keeping the diagnostics.

    Parameters
    ----------
    model : dgmp.learning.model.TaskModel
        Learned from ``demos``.
    scene : dgmp.world.scene.Scene
        The execution scene (landmarks, obstacles).
    demos : sequence of dgmp.learning.demos.Demonstration
        The demonstrations the model was learned from, with their phases.
    options : DMPOptions
    problem : dgmp.problem.PlanningProblem, optional
        The scene's planning problem (``planning.build_problem(model, scene)``), for the cost
        (H + floor, as for MC-RRM) and the start; built when omitted.
    q_start : array_like, shape (6,), optional
        Start configuration, radians (default ``problem.guide[0]``, the start of every method).
    skill : Skill, optional
        A skill learned by :func:`learn_skill` from the same model and demos (learned when
        omitted).

    Returns
    -------
    DMPResult
        Its ``plan``: ``q`` (T, 6) within the joint limits, one configuration per aligned slot
        (``t`` = 0..T-1), ``cost`` = Σ_{t>=1} H(q_t, t) + floor (``dgmp.problem.trajectory_cost``),
        status "solved"; or status "no_solution" (empty ``q``, cost inf) when the inverse
        kinematics misses a target by more than ``options.ik_tol`` at some slot.  Collisions
        are not checked.  ``seconds`` is the execution phase (rollout, inverse kinematics,
        cost), not the learning of the skill nor the building of ``problem``.

    Raises
    ------
    ValueError
        For bad input (see :func:`learn_skill`), a scene without a landmark of the skill, or a
        start configuration of the wrong shape or outside the joint limits.
    """
    if demos is None:
        raise ValueError("demos: the DMPs are learned from the demonstrations (got None)")
    if problem is None:
        from dgmp import planning

        problem = planning.build_problem(model, scene)
    if problem.T != model.T:
        raise ValueError(f"problem: has {problem.T} slots, the model {model.T}")
    q0 = problem.guide[0] if q_start is None else np.asarray(q_start, float)
    if q0.shape != (6,) or not np.all(np.isfinite(q0)):
        raise ValueError(f"q_start: expected 6 finite joint angles, got shape {q0.shape}")
    if not robot.within_limits(q0[None], tol=1e-9)[0]:
        raise ValueError(f"q_start: {q0} is outside the joint limits")
    if skill is None:
        skill = learn_skill(model, demos, options)
    clock = perf_counter()              # the execution phase only (as MC-RRM's plan time)
    p0, R0 = _control_pose(q0[None], model.tool, skill.control_point)
    roll = rollout(skill, scene, (p0[0], R0[0]), options)
    targets, up = tool_targets(roll.p, roll.R, model.tool, skill.control_point)
    seed = np.array(model.joint_mean, dtype=float)       # the demonstrated posture per slot
    seed[0] = q0
    Q, err = robot.solve_ik(targets, model.tool, seed, up=up, up_weight=options.up_weight,
                            iters=int(options.ik_iters), tol=0.0,
                            rest_weight=options.posture_weight, q_rest=seed, polish=30)
    Q[0] = q0
    err[0] = 0.0
    T = model.T
    t = np.arange(T)
    if float(err.max()) > options.ik_tol:
        plan = Plan(q=np.zeros((0, 6)), t=np.zeros(0, dtype=np.int64), cost=math.inf,
                    status="no_solution", history=[], samples=0,
                    seconds=perf_counter() - clock, method="dmp", nodes=np.zeros((0, 6)),
                    edges=np.zeros((0, 2), dtype=np.int64),
                    component=np.zeros(0, dtype=np.int64), sample_points=np.zeros((0, 6)))
        return DMPResult(plan, roll, err, Q, skill)
    cost = trajectory_cost(problem, Q, t)
    seconds = perf_counter() - clock
    plan = Plan(q=Q.copy(), t=t, cost=cost, status="solved", history=[(0, cost, seconds)],
                samples=0, seconds=seconds, method="dmp", nodes=Q.copy(),
                edges=np.stack([t[:-1], t[1:]], axis=1), component=np.full(T, -1),
                sample_points=np.zeros((0, 6)), path_nodes=t.copy(), node_times=t.copy())
    return DMPResult(plan, roll, err, Q, skill)
