"""The PyBullet world built from a :class:`~dgmp.world.scene.Scene`: reference contact checks and rendering.

PyBullet is the stand-in for the real Nao and its table (Sec. 4).  A
:class:`World` holds one DIRECT-mode physics client with

* the robot, loaded from the URDF that :func:`dgmp.world.robot.write_urdf` exports
  (fixed base at the world origin, link frames equal to :func:`dgmp.world.robot.fk`),
* the floor, the table (slab and legs), the chair (a stool block),
* the bowl and the cup as exact concave triangle meshes
  (``GEOM_FORCE_CONCAVE_TRIMESH``, static bodies) from
  :func:`dgmp.world.scene.vessel_mesh`,
* the obstacles (cylinders, boxes, spheres, convex meshes).

:meth:`World.in_collision` and :meth:`World.clearance` are the reference
answers that the fast checker :mod:`dgmp.world.collision` must agree with
(conservatively); they query exactly the link pairs of
:data:`dgmp.world.robot.SELF_PAIRS` and :func:`dgmp.world.robot.env_links` with
``getClosestPoints``.  A configuration is in contact when some counted pair
has a negative signed distance (penetration).

Generated files (URDF, OBJ meshes) go to a cache directory (environment
variable ``DGMP_CACHE``, default ``~/.cache/dgmp``), named by a hash of their
content and written atomically, so parallel processes can share it.

:func:`simulate_sugar` judges where the sugar a trajectory scooped ends up (in the cup, in the
spoon, back in the bowl, spilled, and on what): from the moment the spoon leaves the sugar bed it
holds a settled, level teaspoonful (:func:`spoon_fill`) of 3 mm sucrose grains whose friction is
chosen against sugar's angle of repose (:func:`pour_pile`, :data:`REPOSE_ANGLE`).  The
reference judge simulates every grain in PyBullet, with the spoon a kinematic concave mesh that
follows the robot's tool link; the fast judge (:mod:`dgmp.judging.sugar`) applies the reference's
measured tilt-spill curves.

For the grain simulation: the body ids are attributes
(``robot``, ``table``, ``chair``, ``floor``, ``bowl``, ``cup``,
``obstacles``), :attr:`World.joint_indices` are the PyBullet indices of the
six planned joints, :meth:`World.set_q` teleports them and ``client`` is the
physics client id to pass to PyBullet calls (position control, stepping).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as pb

from dgmp.files import atomic_path, atomic_write_text
from dgmp.world import robot
from dgmp.world.scene import BOWL, CHAIR_HALF_EXTENTS, CUP, TASK_TOOL, Scene, vessel_mesh

__all__ = ["World", "Camera", "CAMERAS", "cache_dir", "simulate_grains", "SugarResult",
           "spoon_fill", "in_spoon", "in_vessel", "classify_grains", "pour_pile", "pile_angle",
           "executed_motion", "SERVO_HZ",
           "Pile", "GRAIN_RADIUS", "GRAIN_MASS", "GRAIN_FRICTION", "GRAIN_ROLLING_FRICTION",
           "SUCROSE_DENSITY", "SPOON_FRICTION", "REPOSE_ANGLE", "REPOSE_TOLERANCE", "SIM_RATE",
           "SIM_SOLVER_ITERATIONS", "FILL_SEED"]

_TABLE_RGBA = (0.72, 0.55, 0.36, 1.0)
_CHAIR_RGBA = (0.35, 0.25, 0.18, 1.0)
_FLOOR_RGBA = (0.80, 0.80, 0.78, 1.0)
_VESSEL_RGBA = {"bowl": (0.25, 0.45, 0.80, 1.0), "cup": (0.85, 0.20, 0.20, 1.0)}
_OBSTACLE_RGBA = (0.30, 0.65, 0.35, 1.0)


def cache_dir() -> Path:
    """Directory for generated URDF and mesh files (``$DGMP_CACHE`` or ``~/.cache/dgmp``)."""
    path = Path(os.environ.get("DGMP_CACHE", Path.home() / ".cache" / "dgmp"))
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        path = Path(tempfile.gettempdir()) / "dgmp-cache"
        path.mkdir(parents=True, exist_ok=True)
    return path


def _cached_file(text: str, stem: str, suffix: str) -> Path:
    """Write ``text`` to ``<cache>/<stem>-<hash><suffix>`` once (atomically); return the path."""
    digest = hashlib.sha1(text.encode()).hexdigest()[:16]
    path = cache_dir() / f"{stem}-{digest}{suffix}"
    if not path.exists():
        atomic_write_text(path, text)
    return path


def _mesh_obj_text(mesh) -> str:
    """Wavefront OBJ text of a trimesh mesh (:func:`dgmp.world.robot.obj_text`)."""
    return robot.obj_text(mesh.vertices, mesh.faces)


@dataclass(frozen=True)
class Camera:
    """A PyBullet camera looking at ``target``.

    Parameters
    ----------
    target : tuple of 3 float
        Point looked at, metres.
    distance : float
        Distance from the target, metres.
    yaw, pitch : float
        Camera yaw and pitch, degrees (PyBullet's convention: yaw 0 looks
        along +y, -90 along +x; negative pitch looks down).
    width, height : int
        Image size, pixels.
    fov : float
        Vertical field of view, degrees.
    """

    target: tuple = (0.16, -0.02, 0.24)
    distance: float = 0.75
    yaw: float = 50.0
    pitch: float = -28.0
    width: int = 480
    height: int = 360
    fov: float = 45.0


CAMERAS = {
    "front": Camera(),
    "side": Camera(target=(0.15, 0.0, 0.22), distance=0.8, yaw=0.0, pitch=-12.0),
    "top": Camera(target=(0.2, -0.02, 0.24), distance=0.75, yaw=-90.0, pitch=-89.0),
    "behind": Camera(target=(0.22, -0.04, 0.26), distance=0.75, yaw=-120.0, pitch=-48.0),
    "close": Camera(target=(0.24, -0.07, 0.28), distance=0.38, yaw=35.0, pitch=-35.0),
}
"""Named cameras: ``front`` (three-quarter view from the front right), ``side``
(from the robot's right), ``top`` (top-down), ``behind`` (over the right
shoulder), ``close`` (the hand and the bowl)."""


class World:
    """A PyBullet (DIRECT) world of one scene, with the robot holding a tool.

    Parameters
    ----------
    scene : Scene
        Table, landmarks (bowl and cup placed at theirs) and obstacles.
    tool : str, optional
        ``"spoon"`` or ``"towel"``; default the task's tool (spoon for sugar,
        towel for cleaning).

    Attributes
    ----------
    client : int
        PyBullet physics client id.
    robot, floor, table, chair : int
        Body ids.
    bowl, cup : int or None
        Body ids of the vessels (None when the scene has none).
    obstacles : list of int
        Body ids of the scene's obstacles, in scene order.
    joint_indices : list of int
        PyBullet joint indices of :data:`dgmp.world.robot.JOINT_NAMES`.
    link_index : dict of str to int
        PyBullet link index of every robot link (``base_link`` is -1).

    Notes
    -----
    Use as a context manager (``with World(scene) as w: ...``) or call
    :meth:`close`.
    """

    def __init__(self, scene: Scene, tool: str | None = None):
        self.scene = scene
        self.tool = robot.get_tool(TASK_TOOL[scene.task] if tool is None else tool)
        self.client = pb.connect(pb.DIRECT)
        c = self.client
        meshes = {stem: _cached_file(text, stem, ".obj")                # the spoon's bowl
                  for stem, text in robot.urdf_meshes(self.tool).items()}
        urdf = _cached_file(robot.urdf_string(self.tool, meshes), f"seated_nao_{self.tool.name}",
                            ".urdf")
        self.robot = pb.loadURDF(str(urdf), basePosition=[0, 0, 0], useFixedBase=True,
                                 physicsClientId=c)
        self.link_index = {"base_link": -1}
        joint_by_name = {}
        for i in range(pb.getNumJoints(self.robot, physicsClientId=c)):
            info = pb.getJointInfo(self.robot, i, physicsClientId=c)
            joint_by_name[info[1].decode()] = i
            self.link_index[info[12].decode()] = i
        self.joint_indices = [joint_by_name[name] for name in robot.JOINT_NAMES]

        self.floor = self._box_body([(np.array([0.0, 0.0, -0.01]), np.array([2.0, 2.0, 0.01]))],
                                    _FLOOR_RGBA)
        self.table = self._box_body(scene.table.boxes(), _TABLE_RGBA)
        chair = scene.landmarks.get("chair")
        height = chair.position[2] if chair is not None else robot.HIP_HEIGHT - 0.037
        half = np.array([CHAIR_HALF_EXTENTS[0], CHAIR_HALF_EXTENTS[1], height / 2])
        chair_pos = (chair.position if chair is not None else np.array([-0.01, 0.0, height]))
        chair_quat = chair.quaternion if chair is not None else np.array([0, 0, 0, 1.0])
        self.chair = self._box_body([(np.array([0.0, 0.0, -height / 2]), half)], _CHAIR_RGBA,
                                    chair_pos, chair_quat)
        self.bowl = self.cup = None
        for vessel, pose in scene.vessels():
            body = self._vessel_body(vessel, pose)
            setattr(self, vessel.name, body)
        self.obstacles = [self._obstacle_body(ob) for ob in scene.obstacles]

        # The pairs that count (same definition as dgmp.world.collision).
        li = self.link_index
        self._self_pairs = [(li[a], li[b]) for a, b in robot.SELF_PAIRS]
        env = robot.env_links(self.tool)
        self._env_queries = [(self.table, {li[l] for l in env["table"]})]
        others = [self.floor, self.chair] + [b for b in (self.bowl, self.cup) if b is not None]
        for body in others + self.obstacles:
            self._env_queries.append((body, {li[l] for l in env["other"]}))
        self.set_q(robot.REST_Q)

    # -- bodies -------------------------------------------------------------
    def _box_body(self, boxes, rgba, position=(0, 0, 0), quaternion=(0, 0, 0, 1)) -> int:
        c = self.client
        halves = [list(map(float, h)) for _, h in boxes]
        centers = [list(map(float, ctr)) for ctr, _ in boxes]
        col = pb.createCollisionShapeArray([pb.GEOM_BOX] * len(boxes), halfExtents=halves,
                                           collisionFramePositions=centers, physicsClientId=c)
        vis = pb.createVisualShapeArray([pb.GEOM_BOX] * len(boxes), halfExtents=halves,
                                        visualFramePositions=centers,
                                        rgbaColors=[list(rgba)] * len(boxes), physicsClientId=c)
        return pb.createMultiBody(0.0, col, vis, basePosition=list(map(float, position)),
                                  baseOrientation=list(map(float, quaternion)), physicsClientId=c)

    def _vessel_body(self, vessel, pose) -> int:
        c = self.client
        path = _cached_file(_mesh_obj_text(vessel_mesh(vessel)), vessel.name, ".obj")
        col = pb.createCollisionShape(pb.GEOM_MESH, fileName=str(path),
                                      flags=pb.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_MESH, fileName=str(path),
                                   rgbaColor=list(_VESSEL_RGBA[vessel.name]), physicsClientId=c)
        return pb.createMultiBody(0.0, col, vis, basePosition=list(map(float, pose.position)),
                                  baseOrientation=list(map(float, pose.quaternion)),
                                  physicsClientId=c)

    def _obstacle_body(self, ob) -> int:
        c = self.client
        rgba = list(_OBSTACLE_RGBA)
        if ob.shape == "cylinder":
            r, h = float(ob.size["radius"]), float(ob.size["height"])
            col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=r, height=h, physicsClientId=c)
            vis = pb.createVisualShape(pb.GEOM_CYLINDER, radius=r, length=h, rgbaColor=rgba,
                                       physicsClientId=c)
        elif ob.shape == "sphere":
            r = float(ob.size["radius"])
            col = pb.createCollisionShape(pb.GEOM_SPHERE, radius=r, physicsClientId=c)
            vis = pb.createVisualShape(pb.GEOM_SPHERE, radius=r, rgbaColor=rgba, physicsClientId=c)
        elif ob.shape == "box":
            half = [float(v) / 2 for v in ob.size["extents"]]
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
            vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=rgba,
                                       physicsClientId=c)
        else:  # mesh: PyBullet uses the convex hull of a mesh file's vertices
            import trimesh

            mesh = trimesh.load(ob.size["file"], force="mesh")
            mesh.apply_scale(float(ob.size.get("scale", 1.0)))
            path = _cached_file(_mesh_obj_text(mesh), "obstacle", ".obj")
            col = pb.createCollisionShape(pb.GEOM_MESH, fileName=str(path), physicsClientId=c)
            vis = pb.createVisualShape(pb.GEOM_MESH, fileName=str(path), rgbaColor=rgba,
                                       physicsClientId=c)
        return pb.createMultiBody(0.0, col, vis, basePosition=list(map(float, ob.pose.position)),
                                  baseOrientation=list(map(float, ob.pose.quaternion)),
                                  physicsClientId=c)

    # -- state --------------------------------------------------------------
    def set_q(self, q) -> None:
        """Teleport the six joints to ``q`` (shape (6,), radians), zero velocity."""
        q = robot.as_batch(q)[0]
        for j, value in zip(self.joint_indices, q):
            pb.resetJointState(self.robot, j, float(value), 0.0, physicsClientId=self.client)

    def get_q(self) -> np.ndarray:
        """Current joint angles, shape (6,), radians."""
        states = pb.getJointStates(self.robot, self.joint_indices, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def link_frame(self, name: str) -> np.ndarray:
        """Link-to-world transform (4, 4) of robot link ``name`` at the current state."""
        c = self.client
        if name == "base_link":
            return np.eye(4)
        s = pb.getLinkState(self.robot, self.link_index[name], computeForwardKinematics=True,
                            physicsClientId=c)
        T = np.eye(4)
        T[:3, :3] = np.array(pb.getMatrixFromQuaternion(s[5])).reshape(3, 3)
        T[:3, 3] = s[4]
        return T

    # -- queries ------------------------------------------------------------
    def _min_distance(self, max_distance: float) -> float:
        """Smallest signed distance over the counted pairs, capped at ``max_distance``."""
        c = self.client
        best = max_distance
        for body, links in self._env_queries:
            for pt in pb.getClosestPoints(self.robot, body, max_distance, physicsClientId=c):
                if pt[3] in links and pt[8] < best:
                    best = pt[8]
        for a, b in self._self_pairs:
            for pt in pb.getClosestPoints(self.robot, self.robot, max_distance, linkIndexA=a,
                                          linkIndexB=b, physicsClientId=c):
                if pt[8] < best:
                    best = pt[8]
        return best

    def _contact(self) -> bool:
        """Whether some counted pair penetrates at the current state."""
        c = self.client
        for body, links in self._env_queries:
            for pt in pb.getClosestPoints(self.robot, body, 0.0, physicsClientId=c):
                if pt[3] in links and pt[8] < 0.0:
                    return True
        for a, b in self._self_pairs:
            for pt in pb.getClosestPoints(self.robot, self.robot, 0.0, linkIndexA=a, linkIndexB=b,
                                          physicsClientId=c):
                if pt[8] < 0.0:
                    return True
        return False

    def in_collision(self, q):
        """Reference contact check.

        Parameters
        ----------
        q : array_like, shape (6,) or (N, 6)
            Joint angles, radians.

        Returns
        -------
        bool or ndarray of bool, shape (N,)
            True where a counted link pair penetrates (signed distance < 0):
            the arm or tool against the body, any moving link against the
            floor, table, chair, bowl, cup or an obstacle.  A single
            configuration gives a bool; a batch is checked one at a time.
        """
        Q = robot.as_batch(q)
        out = np.empty(len(Q), bool)
        for i, qi in enumerate(Q):
            self.set_q(qi)
            out[i] = self._contact()
        return bool(out[0]) if np.ndim(q) == 1 else out

    def clearance(self, q, max_distance: float = 0.5):
        """Reference signed distance to the nearest counted contact.

        Parameters
        ----------
        q : array_like, shape (6,) or (N, 6)
            Joint angles, radians.
        max_distance : float
            Distances beyond this are reported as ``max_distance``, metres.

        Returns
        -------
        float or ndarray, shape (N,)
            Metres; negative when penetrating.
        """
        Q = robot.as_batch(q)
        out = np.empty(len(Q))
        for i, qi in enumerate(Q):
            self.set_q(qi)
            out[i] = self._min_distance(max_distance)
        return float(out[0]) if np.ndim(q) == 1 else out

    def render(self, q=None, camera: Camera | str = "front") -> np.ndarray:
        """Render the scene with PyBullet's software renderer (works headless).

        Parameters
        ----------
        q : array_like, shape (6,), optional
            Joint angles to show (default: the current state).
        camera : Camera or str
            A :class:`Camera` or a key of :data:`CAMERAS`.

        Returns
        -------
        ndarray of uint8, shape (H, W, 3)
            RGB image.
        """
        if q is not None:
            self.set_q(q)
        cam = CAMERAS[camera] if isinstance(camera, str) else camera
        view = pb.computeViewMatrixFromYawPitchRoll(list(cam.target), cam.distance, cam.yaw,
                                                    cam.pitch, 0.0, 2, physicsClientId=self.client)
        proj = pb.computeProjectionMatrixFOV(cam.fov, cam.width / cam.height, 0.02, 5.0,
                                             physicsClientId=self.client)
        _, _, rgba, _, _ = pb.getCameraImage(cam.width, cam.height, view, proj,
                                             renderer=pb.ER_TINY_RENDERER,
                                             lightDirection=[1.0, -1.5, 3.0], shadow=1,
                                             physicsClientId=self.client)
        img = np.reshape(np.asarray(rgba, dtype=np.uint8), (cam.height, cam.width, 4))
        return img[:, :, :3].copy()

    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if self.client is not None and self.client >= 0:
            try:
                pb.disconnect(physicsClientId=self.client)
            except pb.error:
                pass
            self.client = -1

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


# ---------------------------------------------------------------------------
# Sugar grains (Sec. 4: the spoon must carry the sugar to the cup without spilling it).

GRAIN_RADIUS = 0.0015
"""Radius of a simulated sugar grain, metres (3 mm grains: coarser than granulated sugar's
0.5-1 mm crystals, so that a teaspoonful is about 120 grains that PyBullet can afford)."""
SUCROSE_DENSITY = 1587.0
"""Density of crystalline sucrose, kg/m^3 (1.587 g/cm^3, CRC Handbook of Chemistry and Physics,
"Physical constants of organic compounds", sucrose)."""
GRAIN_MASS = SUCROSE_DENSITY * 4.0 / 3.0 * np.pi * GRAIN_RADIUS ** 3
"""Mass of a grain, kilograms (a solid sucrose sphere of :data:`GRAIN_RADIUS`: 22 mg)."""
GRAIN_FRICTION = 1.0
"""Sliding-friction coefficient given to grains, vessels, table and robot.

Bullet combines two bodies' coefficients by their product, so grain on grain slides with 1.0;
the vessels, table and robot get the same coefficient (only where spilled grains come to rest
depends on it), the spoon its own (:data:`SPOON_FRICTION`).  Chosen against the angle of repose
(:data:`REPOSE_ANGLE`; :func:`pour_pile`, angle by :func:`pile_angle`).  Piles of a few hundred
grains measure it only to a few degrees: with 1.0, 250 grains gave 32.7 and 33.0 degrees (seeds
0 and 1) and 300 grains 37.1 (seed 0); with 250 grains, 0.9 gave 34.1, 0.75 gave 32.6 and 34.3,
0.7 gave 30.0, and grains free to roll (rolling friction 5e-4) 31.3.  1.0 is the largest
coefficient tried; the measured angles lie at or below the published value."""
GRAIN_ROLLING_FRICTION = 3e-3
"""Rolling and spinning friction of a grain (PyBullet's coefficients, metres of lever arm).

Sugar crystals are angular and do not roll like marbles.  With 3e-3 a single grain does not
roll at all (on a plane of friction 0.7 it stayed put up to 25 degrees and slid at 30, the
sliding limit atan(0.49)); with 5e-4 it rolled away at 20 degrees."""
SPOON_FRICTION = 0.4
"""Sliding-friction coefficient of the spoon's steel against a grain (the product with
:data:`GRAIN_FRICTION` = 1.0 is what Bullet applies).

Not measured for sugar: granular food materials on steel have static coefficients of 0.2-0.43
(dried distillers grains on mild, galvanized and stainless steel and five other surfaces,
Applied Engineering in Agriculture, https://digitalcommons.usu.edu/bioeng_facpub/116/) and
0.22 for dry oats on mild steel (http://solarmaize.com/node/191); the upper end is used.  With
the spoon at the grains' 1.0 the teaspoonful held on to the spoon's wall up to 60 degrees and
kept a third of its grains with the spoon rolled to 90 degrees."""
REPOSE_ANGLE = 38.7
"""Angle of repose the grains are calibrated to, degrees.

The published value used: "sugar crystal", effective angle of internal friction 38.67 +- 1.17
degrees measured on a Schulze RST-01 ring shear tester (Properties of used bulk materials,
https://bsc.clanweb.eu/properties-of-used-bulk-materials).  For a cohesionless, free-flowing
material the angle of repose of a poured heap approximates the angle of internal friction
(Al-Hashemi and Al-Amoudi, "A review on the angle of repose of granular materials", Powder
Technology 330 (2018) 397-417)."""
REPOSE_TOLERANCE = 4.0
"""Tolerance of the calibration, degrees: a pile of a few hundred 3 mm grains is four to six
grains high, and its measured flank angle varies by a few degrees with the seed and the number
of grains (see :data:`GRAIN_FRICTION`)."""
SIM_RATE = 1000.0
"""Physics steps per second of the grain simulation (1 ms: at 2 ms with 10 solver iterations a
level spoonful crept out of the spoon)."""
SIM_SOLVER_ITERATIONS = 30
"""Constraint-solver iterations per physics step of the grain simulation."""
SERVO_HZ = 5.0
"""Natural frequency of the joint servos' tracking, hertz (a stated model, not a measured one).

The robot executes a trajectory through position servos that do not follow sample-to-sample
jitter: each joint angle follows its command as a critically damped second-order system of this
natural frequency (a lag of 1 / (pi SERVO_HZ) = 64 ms).  Replayed without it, the 2 mrad encoder
noise of a 50 Hz recording shakes the spoon's bowl at a median 5.5 m/s^2 during a carry."""
FILL_SEED = 0
"""Seed of the settled teaspoonful every judged plan starts from (:func:`spoon_fill`)."""
_FILL_VERSION = 1


def _grain_engine(c: int) -> dict:
    """Set the grain simulation's step, solver and gravity on client ``c``; return the old ones."""
    saved = pb.getPhysicsEngineParameters(physicsClientId=c)
    pb.setPhysicsEngineParameter(fixedTimeStep=1.0 / SIM_RATE,
                                 numSolverIterations=SIM_SOLVER_ITERATIONS, numSubSteps=0,
                                 physicsClientId=c)
    pb.setGravity(0, 0, -9.81, physicsClientId=c)
    return saved


def _restore_engine(c: int, saved: dict) -> None:
    pb.setGravity(saved["gravityAccelerationX"], saved["gravityAccelerationY"],
                  saved["gravityAccelerationZ"], physicsClientId=c)
    pb.setPhysicsEngineParameter(fixedTimeStep=saved["fixedTimeStep"],
                                 numSolverIterations=saved["numSolverIterations"],
                                 numSubSteps=saved["numSubSteps"], physicsClientId=c)


def _add_grains(c: int, positions, velocities=None, *, sleeping: bool = False,
                rolling_friction: float | None = None, friction: float | None = None) -> list[int]:
    """Create grain bodies (spheres of :data:`GRAIN_RADIUS`) at ``positions`` (N, 3), metres."""
    rolling = GRAIN_ROLLING_FRICTION if rolling_friction is None else rolling_friction
    mu = GRAIN_FRICTION if friction is None else friction
    shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=GRAIN_RADIUS, physicsClientId=c)
    visual = pb.createVisualShape(pb.GEOM_SPHERE, radius=GRAIN_RADIUS,
                                  rgbaColor=[1.0, 1.0, 1.0, 1.0], physicsClientId=c)
    out = []
    for i, p in enumerate(np.asarray(positions, float).reshape(-1, 3)):
        g = pb.createMultiBody(GRAIN_MASS, shape, visual, basePosition=list(map(float, p)),
                               physicsClientId=c)
        extra = {"activationState": pb.ACTIVATION_STATE_ENABLE_SLEEPING} if sleeping else {}
        pb.changeDynamics(g, -1, lateralFriction=mu, rollingFriction=rolling,
                          spinningFriction=rolling, restitution=0.0, physicsClientId=c, **extra)
        if velocities is not None:
            pb.resetBaseVelocity(g, list(map(float, velocities[i])), [0.0, 0.0, 0.0],
                                 physicsClientId=c)
        out.append(g)
    return out


def _positions(c: int, grains) -> np.ndarray:
    if not len(grains):
        return np.zeros((0, 3))
    return np.array([pb.getBasePositionAndOrientation(g, physicsClientId=c)[0] for g in grains])


# -- calibration: the angle of repose -----------------------------------------

@dataclass
class Pile:
    """A pile of grains poured onto a flat surface (:func:`pour_pile`).

    Attributes
    ----------
    positions : ndarray, shape (N, 3)
        Grain centres at rest, metres (the surface at z = 0, the pour axis at x = y = 0).
    angle : float
        Angle of repose measured on the pile's flank, degrees (:func:`pile_angle`).
    radius, height : ndarray, shape (M,)
        The flank's surface grains: distance from the pile's axis and top height, metres.
    fit : tuple of float
        (slope, intercept) of the line fitted to the flank (height against radius).
    friction, rolling_friction : float
        The grain constants the pile was poured with.
    seconds : float
        Wall-clock time of the simulation.
    """

    positions: np.ndarray
    angle: float
    radius: np.ndarray
    height: np.ndarray
    fit: tuple
    friction: float
    rolling_friction: float
    seconds: float


def pile_angle(positions) -> tuple[float, np.ndarray, np.ndarray, tuple]:
    """Angle of repose of a conical pile from its grains' positions.

    The pile's surface grains are those with no other grain more than half a radius higher
    within 1.5 grain radii horizontally.  A straight line, grain top height against distance
    from the pile's axis (the median x, y), is fitted by least squares to the surface grains
    whose tops lie between 20% and 80% of the pile's height and above the first layer (the
    flank, without the rounded top and the grains rolled out at the foot).

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Grain centres, metres, on a surface at z = 0.

    Returns
    -------
    angle : float
        atan of minus the fitted slope, degrees.
    radius, height : ndarray, shape (M,)
        Distance from the axis and top height of the flank's surface grains, metres.
    fit : tuple of float
        (slope, intercept) of the flank line.
    """
    from scipy.spatial import cKDTree

    P = np.asarray(positions, float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 20:
        raise ValueError(f"positions: expected shape (N >= 20, 3), got {P.shape}")
    d = P[:, :2] - np.median(P[:, :2], axis=0)
    r = np.hypot(d[:, 0], d[:, 1])
    top = P[:, 2] + GRAIN_RADIUS
    H = top.max()
    if H < 4 * GRAIN_RADIUS:
        raise ValueError(f"positions: no flank to fit, the pile is {1000 * H:.1f} mm high "
                         "(less than two grain diameters)")
    tree = cKDTree(P[:, :2])
    surface = np.array([not np.any(P[nb, 2] > P[i, 2] + 0.5 * GRAIN_RADIUS)
                        for i, nb in enumerate(tree.query_ball_point(P[:, :2], 1.5 * GRAIN_RADIUS))])
    flank = surface & (top > 0.2 * H) & (top < 0.8 * H) & (top > 2 * GRAIN_RADIUS + 1e-4)
    if flank.sum() < 10:
        raise ValueError(f"positions: no flank to fit ({int(flank.sum())} surface grains on it)")
    slope, intercept = np.polyfit(r[flank], top[flank], 1)
    return float(np.degrees(np.arctan(-slope))), r[flank], top[flank], (float(slope), float(intercept))


def pour_pile(n_grains: int = 300, seed: int = 0, *, friction: float = GRAIN_FRICTION,
              rolling_friction: float = GRAIN_ROLLING_FRICTION, rate: float = 50.0,
              drop: float = 0.004, settle: float = 1.0) -> Pile:
    """Pour grains onto a flat surface from a point above the pile's top; measure the heap.

    A fixed-funnel test (the ISO 4324 way of measuring an angle of repose, in miniature): the
    grains are released one by one, ``rate`` per second, from a small random spot (standard
    deviation 1.5 mm) on the vertical axis, ``drop`` above the pile's current top, onto a
    horizontal surface of the same friction; after the last grain the pile settles for
    ``settle`` seconds.  Step, solver and gravity are those of the grain simulation
    (:data:`SIM_RATE`, :data:`SIM_SOLVER_ITERATIONS`); grains at rest may sleep.

    Parameters
    ----------
    n_grains : int
        Grains poured.
    seed : int
        Seed of the release spots.
    friction, rolling_friction : float
        Grain (and surface) sliding friction and grain rolling and spinning friction.
    rate : float
        Grains released per second.
    drop : float
        Release height above the pile's top, metres.
    settle : float
        Seconds simulated after the last release.

    Returns
    -------
    Pile
    """
    import time as _time

    if int(n_grains) != n_grains or n_grains < 50:
        raise ValueError(f"n_grains: expected an integer >= 50, got {n_grains!r}")
    if rate <= 0:
        raise ValueError(f"rate: expected a positive number of grains per second, got {rate!r}")
    clock = _time.perf_counter()
    rng = np.random.default_rng(seed)
    c = pb.connect(pb.DIRECT)
    try:
        _grain_engine(c)
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.2, 0.2, 0.01], physicsClientId=c)
        floor = pb.createMultiBody(0.0, col, basePosition=[0, 0, -0.01], physicsClientId=c)
        pb.changeDynamics(floor, -1, lateralFriction=friction, restitution=0.0, physicsClientId=c)
        every = max(int(round(SIM_RATE / rate)), 1)
        grains: list[int] = []
        top = 0.0
        for step in range(int(n_grains) * every + int(round(settle * SIM_RATE))):
            if step % every == 0 and len(grains) < n_grains:
                if grains and len(grains) % 20 == 0:
                    top = float(_positions(c, grains[-60:])[:, 2].max()) + GRAIN_RADIUS
                p = np.array([*rng.normal(0.0, 0.0015, 2), top + drop])
                grains += _add_grains(c, p[None], sleeping=True, friction=friction,
                                      rolling_friction=rolling_friction)
            pb.stepSimulation(physicsClientId=c)
        P = _positions(c, grains)
    finally:
        pb.disconnect(c)
    angle, radius, height, fit = pile_angle(P)
    return Pile(P, angle, radius, height, fit, float(friction), float(rolling_friction),
                _time.perf_counter() - clock)


# -- the spoon and its level teaspoonful -----------------------------------------

def _spoon_body(c: int) -> int:
    """The spoon (:func:`dgmp.world.robot.spoon_mesh`) as a static concave triangle-mesh body.

    Static (mass 0) so that Bullet accepts the concave mesh; it is moved kinematically by
    resetting its pose and velocity every step (the grains see the velocity in their contacts).
    """
    path = _cached_file(_mesh_obj_text(robot.spoon_mesh()), "spoon", ".obj")
    col = pb.createCollisionShape(pb.GEOM_MESH, fileName=str(path),
                                  flags=pb.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=c)
    vis = pb.createVisualShape(pb.GEOM_MESH, fileName=str(path), rgbaColor=[0.75, 0.75, 0.78, 1],
                               physicsClientId=c)
    body = pb.createMultiBody(0.0, col, vis, physicsClientId=c)
    pb.changeDynamics(body, -1, lateralFriction=SPOON_FRICTION, restitution=0.0, physicsClientId=c)
    return body


def _move_spoon(c: int, body: int, T: np.ndarray, v: np.ndarray, w: np.ndarray) -> None:
    """Put the spoon body at tool pose ``T`` (4, 4) with origin velocity ``v`` and spin ``w``."""
    pb.resetBasePositionAndOrientation(body, list(map(float, T[:3, 3])),
                                       _quat_from_matrix(T[:3, :3]), physicsClientId=c)
    pb.resetBaseVelocity(body, list(map(float, v)), list(map(float, w)), physicsClientId=c)


def _quat_from_matrix(R: np.ndarray) -> list:
    from scipy.spatial.transform import Rotation

    return list(map(float, Rotation.from_matrix(R).as_quat()))


def in_spoon(local) -> np.ndarray:
    """Whether grain centres (N, 3), given in the tool frame, are in (or heaped on) the bowl.

    Inside the rim ellipse grown by a grain radius, above the bowl's underside and at most
    two grain diameters above the rim plane.
    """
    local = np.asarray(local, float).reshape(-1, 3)
    B = robot.SPOON_BOWL
    a, b = B.semi_axes
    u = (local[:, 0] - B.center[0]) / (a + GRAIN_RADIUS)
    v = local[:, 1] / (b + GRAIN_RADIUS)
    return ((u * u + v * v <= 1.0) & (local[:, 2] > -B.thickness - GRAIN_RADIUS)
            & (local[:, 2] < B.depth + 4 * GRAIN_RADIUS))


def _fill_key(seed: int) -> str:
    mesh = robot.spoon_mesh()
    text = repr((_FILL_VERSION, seed, GRAIN_RADIUS, GRAIN_MASS, GRAIN_FRICTION, SPOON_FRICTION,
                 GRAIN_ROLLING_FRICTION, SIM_RATE, SIM_SOLVER_ITERATIONS,
                 np.round(mesh.vertices, 7).tobytes().hex()[:4096], len(mesh.faces)))
    return hashlib.sha1(text.encode()).hexdigest()[:16]


_FILLS: dict = {}


def spoon_fill(seed: int = FILL_SEED) -> np.ndarray:
    """The settled, level teaspoonful: grain centres in the tool frame, shape (N, 3), metres.

    Computed once per seed: with the spoon held level and still, 200 grains are rained into
    the bowl (one every 4 ms, from 12 mm above the rim, at random spots over the inner 80%
    of the rim ellipse); after 1.5 s every grain outside the bowl or with its centre above the
    rim plane is removed (the spoonful "struck level"), and the rest settles for 0.3 s more.
    The result is cached in memory and in :func:`cache_dir` (keyed by the grain constants, the
    spoon mesh and the seed).

    Parameters
    ----------
    seed : int
        Seed of the rain's release spots.

    Returns
    -------
    ndarray, shape (N, 3)
        Tool-frame grain centres (N is about 110 for the spoon of
        :data:`dgmp.world.robot.SPOON_BOWL`).
    """
    if seed in _FILLS:
        return _FILLS[seed].copy()
    path = cache_dir() / f"spoon-fill-{_fill_key(seed)}.npy"
    if path.exists():
        P = np.load(path)
    else:
        P = _make_fill(seed)
        with atomic_path(path, ".npy") as tmp, open(tmp, "wb") as fh:
            np.save(fh, P)
    _FILLS[seed] = P
    return P.copy()


def _make_fill(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    B = robot.SPOON_BOWL
    a, b = B.semi_axes
    c = pb.connect(pb.DIRECT)
    try:
        _grain_engine(c)
        _spoon_body(c)
        grains: list[int] = []
        for step in range(1500):
            if step % 4 == 0 and len(grains) < 200:
                while True:
                    u = rng.uniform(-1.0, 1.0, 2)
                    if u @ u <= 1.0:
                        break
                p = [B.center[0] + 0.8 * a * u[0], 0.8 * b * u[1], B.depth + 0.012]
                grains += _add_grains(c, [p])
            pb.stepSimulation(physicsClientId=c)
        P = _positions(c, grains)
        keep = in_spoon(P) & (P[:, 2] <= B.depth)
        for g, k in zip(grains, keep):
            if not k:
                pb.removeBody(g, physicsClientId=c)
        grains = [g for g, k in zip(grains, keep) if k]
        for _ in range(300):
            pb.stepSimulation(physicsClientId=c)
        P = _positions(c, grains)
    finally:
        pb.disconnect(c)
    return P[in_spoon(P)]


# -- judging a trajectory -------------------------------------------------------

"""The grain judges: ``"reference"`` simulates every grain of the teaspoonful from the moment
the spoon leaves the sugar bed to the end; ``"fast"`` (:func:`dgmp.judging.sugar.fast_judge`)
applies
the reference's measured tilt-spill curves to the spoon's motion."""


@dataclass
class SugarResult:
    """Outcome of :func:`simulate_sugar`.

    Attributes
    ----------
    n_grains : int
        Grains in the spoon when it left the sugar bed (the level teaspoonful).
    in_cup, in_spoon, in_bowl, spilled : int
        Where they are at the end: inside the cup, still in the spoon, back inside the
        bowl, anywhere else (table, floor, chair, obstacles, the robot's body).
    spilled_on : dict of str to int
        Spilled grains by what they rest on (``"table"``, ``"floor"``, ``"chair"``,
        ``"robot"``, an obstacle's name, ``"cup"`` or ``"bowl"`` for a grain on a vessel's
        outside, or ``"other"`` when touching nothing).
    fill_time : float
        When the spoon was filled (left the sugar bed), seconds.
    where : list of str
        Each grain's place: ``"cup"``, ``"spoon"``, ``"bowl"`` or ``"spilled"``.
    final_positions : ndarray, shape (n_grains, 3)
        Grain positions at the end, metres (the fast judge: where it predicts them).
    history : dict of str to ndarray, optional
        With ``record=True``: ``t`` (seconds) and the counts ``spoon``, ``cup``, ``bowl``,
        ``spilled`` (everything else, falling grains included) every 0.05 s after filling.
    vessels : dict of str to (ndarray (3,), float)
        Centre and rim radius of the bowl and the cup (for plots).
    judge : str
        ``"reference"`` or ``"fast"``.
    seconds : float
        Wall-clock time of the judgement.
    images : list of ndarray
        Rendered images at the requested times (reference judge, see ``render_at``).
    """

    n_grains: int
    in_cup: int
    in_spoon: int
    in_bowl: int
    spilled: int
    spilled_on: dict
    fill_time: float
    where: list
    final_positions: np.ndarray
    history: dict | None
    vessels: dict
    judge: str
    seconds: float
    images: list = field(default_factory=list)

    @property
    def cup_fraction(self) -> float:
        """Fraction of the grains delivered to the cup."""
        return self.in_cup / self.n_grains if self.n_grains else float("nan")

    @property
    def spoon_fraction(self) -> float:
        """Fraction of the grains still in the spoon."""
        return self.in_spoon / self.n_grains if self.n_grains else float("nan")

    @property
    def bowl_fraction(self) -> float:
        """Fraction of the grains that fell back into the bowl."""
        return self.in_bowl / self.n_grains if self.n_grains else float("nan")

    @property
    def spilled_fraction(self) -> float:
        """Fraction of the grains spilled (outside cup, spoon and bowl)."""
        return self.spilled / self.n_grains if self.n_grains else float("nan")


def in_vessel(p: np.ndarray, pose, vessel, slack: float = 0.004) -> np.ndarray:
    """Whether points (N, 3) are inside a vessel's cavity (below its rim, within its inner radius)."""
    local = (np.asarray(p, float).reshape(-1, 3) - pose.position) @ pose.rotation
    r = np.hypot(local[:, 0], local[:, 1])
    inner = vessel.profile[3, 0]
    return (r < inner + slack) & (local[:, 2] > -slack) & (local[:, 2] < vessel.height + slack)


def classify_grains(world, P: np.ndarray, tool_frame: np.ndarray) -> np.ndarray:
    """Place of each grain (N,) from its position (N, 3): spoon, cup, bowl or spilled.

    ``tool_frame`` (4, 4) is the spoon's pose; the spoon wins over the vessels (a spoon in the
    cup still holds its grains), the cup over the bowl.
    """
    P = np.asarray(P, float).reshape(-1, 3)
    local = (P - tool_frame[:3, 3]) @ tool_frame[:3, :3]
    spoon = in_spoon(local)
    lm = world.scene.landmarks
    cup = (in_vessel(P, lm["cup"], CUP) if "cup" in lm else np.zeros(len(P), bool)) & ~spoon
    bowl = (in_vessel(P, lm["bowl"], BOWL) if "bowl" in lm else np.zeros(len(P), bool)) & ~spoon & ~cup
    return np.where(spoon, "spoon", np.where(cup, "cup", np.where(bowl, "bowl", "spilled")))


def executed_motion(t, q, rate: float = SIM_RATE, hold: float = 0.0
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The joint motion the robot executes for a commanded trajectory, sampled at ``rate``.

    The command (linear interpolation of ``q`` in time, then ``q[-1]`` held for ``hold``
    seconds) passes through the servo model of :data:`SERVO_HZ`: the discrete (bilinear)
    critically damped second-order low-pass omega^2 / (s + omega)^2, starting at rest at
    ``q[0]``.  A trajectory that ends moving is thus brought to rest by the servos, not
    stopped dead.

    Parameters
    ----------
    t : ndarray, shape (K,)
        Seconds, strictly increasing.
    q : ndarray, shape (K, 6)
        Commanded joint angles, radians.
    rate : float
        Samples per second of the result.
    hold : float
        Seconds after ``t[-1]`` with the last command held.

    Returns
    -------
    ts : ndarray, shape (M,)
        Seconds, from ``t[0]`` to ``t[-1] + hold``.
    Q, V : ndarray, shape (M, 6)
        Executed joint angles (radians) and velocities (radians per second).
    """
    from scipy import signal

    t, q = trajectory(t, q)
    ts = t[0] + np.arange(int(np.floor((t[-1] + max(hold, 0.0) - t[0]) * rate + 1e-9)) + 1) / rate
    U = np.column_stack([np.interp(ts, t, q[:, j]) for j in range(q.shape[1])])
    w = 2.0 * np.pi * SERVO_HZ
    b, a = signal.bilinear([w * w], [1.0, 2.0 * w, w * w], fs=rate)
    zi = signal.lfilter_zi(b, a)
    Q = np.column_stack([signal.lfilter(b, a, U[:, j], zi=zi * U[0, j])[0] for j in range(U.shape[1])])
    V = np.gradient(Q, ts, axis=0) if len(ts) > 1 else np.zeros_like(Q)
    return ts, Q, V


def trajectory(t, q) -> tuple[np.ndarray, np.ndarray]:
    """Validated times (K,) and joint angles (K, 6) of a trajectory."""
    t = np.asarray(t, float)
    q = robot.as_batch(q)
    if t.shape != (len(q),) or len(t) < 2 or not np.all(np.diff(t) > 0):
        raise ValueError(f"t: expected {len(q)} strictly increasing times, got shape {t.shape}")
    return t, q


def _body_names(world) -> dict[int, str]:
    """What a spilled grain can rest on: body id -> name (table, floor, chair, robot, obstacles)."""
    names = {world.table: "table", world.floor: "floor", world.chair: "chair", world.robot: "robot"}
    names.update({b: ob.name for b, ob in zip(world.obstacles, world.scene.obstacles)})
    return names


def _vessel_info(world) -> dict:
    return {v.name: (pose.position.copy(), v.radius) for v, pose in world.scene.vessels()}


def simulate_grains(world, t, q, fill_time: float, seed: int, settle: float, record: bool,
                    render_at, camera) -> SugarResult:
    """Every grain of the teaspoonful simulated along a validated trajectory: the reference
    grain physics of :func:`dgmp.judging.sugar.simulate_sugar` (``judge="reference"``; its
    docstring gives the model and the arguments)."""
    import time as _time

    clock = _time.perf_counter()
    fill = spoon_fill(seed)
    c, body = world.client, world.robot
    joints = world.joint_indices
    tool_link = world.link_index["tool"]
    env = [world.floor, world.table, world.chair, *world.obstacles,
           *(b for b in (world.bowl, world.cup) if b is not None)]
    links = [-1, *range(pb.getNumJoints(body, physicsClientId=c))]
    grains: list[int] = []
    spoon = None
    saved = _grain_engine(c)
    try:
        for b in env:
            for link in links:
                pb.setCollisionFilterPair(body, b, link, -1, 0, physicsClientId=c)
        for b in env:
            pb.changeDynamics(b, -1, lateralFriction=GRAIN_FRICTION, restitution=0.0,
                              physicsClientId=c)
        for link in links:
            pb.changeDynamics(body, link, lateralFriction=GRAIN_FRICTION, restitution=0.0,
                              physicsClientId=c)
        spoon = _spoon_body(c)
        for link in links:   # the spoon is rigidly held: robot-spoon contacts are meaningless
            pb.setCollisionFilterPair(body, spoon, link, -1, 0, physicsClientId=c)

        ts, QE, VE = executed_motion(t, q, SIM_RATE, hold=settle)

        def pose(time_s):
            k = int(np.clip(np.rint((time_s - ts[0]) * SIM_RATE), 0, len(ts) - 1))
            qd, vd = QE[k], VE[k]
            for j, a, v in zip(joints, qd, vd):
                pb.resetJointState(body, j, float(a), float(v), physicsClientId=c)
            s = pb.getLinkState(body, tool_link, computeLinkVelocity=1,
                                computeForwardKinematics=1, physicsClientId=c)
            T = np.eye(4)
            T[:3, :3] = np.array(pb.getMatrixFromQuaternion(s[5])).reshape(3, 3)
            T[:3, 3] = s[4]
            w = np.array(s[7])
            v = np.array(s[6]) + np.cross(w, T[:3, 3] - np.array(s[0]))
            return T, v, w

        T, v, w = pose(fill_time)
        P0 = fill @ T[:3, :3].T + T[:3, 3]
        grains = _add_grains(c, P0, v + np.cross(w, P0 - T[:3, 3]))
        for g in grains:
            pb.setCollisionFilterPair(g, body, -1, tool_link, 0, physicsClientId=c)
        _move_spoon(c, spoon, T, v, w)

        end = t[-1] + settle
        steps = int(np.ceil((end - fill_time) * SIM_RATE))
        every = int(round(0.05 * SIM_RATE))
        hist = {"t": [], "spoon": [], "cup": [], "bowl": [], "spilled": []}
        pending = sorted(float(x) for x in render_at if x >= fill_time)
        images: list = []
        for i in range(steps + 1):
            now = fill_time + i / SIM_RATE
            if i % every == 0 or i == steps:
                P = _positions(c, grains)
                where = classify_grains(world, P, T)
                if record:
                    hist["t"].append(now)
                    for key in ("spoon", "cup", "bowl", "spilled"):
                        hist[key].append(int(np.sum(where == key)))
                if i > 0 and not np.any(where == "spoon") and max(
                        np.linalg.norm(pb.getBaseVelocity(g, physicsClientId=c)[0])
                        for g in grains) < 0.02:
                    break   # the spoon is empty and every grain at rest
            while pending and now >= pending[0] - 0.5 / SIM_RATE:
                images.append(world.render(None, camera))
                pending.pop(0)
            if i == steps:
                break
            T, v, w = pose(now)
            _move_spoon(c, spoon, T, v, w)
            pb.stepSimulation(physicsClientId=c)
        T, _, _ = pose(min(now, end))
        P = _positions(c, grains)
        where = classify_grains(world, P, T)
        names = {**_body_names(world), spoon: "robot"}
        for b in (world.bowl, world.cup):
            if b is not None:
                names[b] = "bowl" if b == world.bowl else "cup"
        spilled_on: dict[str, int] = {}
        for g, wh in zip(grains, where):
            if wh != "spilled":
                continue
            touching = [pt[2] for pt in pb.getContactPoints(bodyA=g, physicsClientId=c)
                        if pt[2] in names]
            on = names[touching[0]] if touching else "other"
            spilled_on[on] = spilled_on.get(on, 0) + 1
        counts = {k: int(np.sum(where == k)) for k in ("cup", "spoon", "bowl", "spilled")}
        return SugarResult(
            n_grains=len(grains), in_cup=counts["cup"], in_spoon=counts["spoon"],
            in_bowl=counts["bowl"], spilled=counts["spilled"], spilled_on=spilled_on,
            fill_time=fill_time, where=list(where), final_positions=P,
            history={k: np.asarray(v) for k, v in hist.items()} if record else None,
            vessels=_vessel_info(world), judge="reference",
            seconds=_time.perf_counter() - clock, images=images)
    finally:
        for g in grains:
            pb.removeBody(g, physicsClientId=c)
        if spoon is not None:
            pb.removeBody(spoon, physicsClientId=c)
        for b in env:
            for link in links:
                pb.setCollisionFilterPair(body, b, link, -1, 1, physicsClientId=c)
        _restore_engine(c, saved)
        world.set_q(q[-1])
