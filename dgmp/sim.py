"""The PyBullet world built from a :class:`~dgmp.scene.Scene`: reference contact checks and rendering.

PyBullet is the stand-in for the real Nao and its table (Sec. 4).  A
:class:`World` holds one DIRECT-mode physics client with

* the robot, loaded from the URDF that :func:`dgmp.robot.write_urdf` exports
  (fixed base at the world origin, link frames equal to :func:`dgmp.robot.fk`),
* the floor, the table (slab and legs), the chair (a stool block),
* the bowl and the cup as exact concave triangle meshes
  (``GEOM_FORCE_CONCAVE_TRIMESH``, static bodies) from
  :func:`dgmp.scene.vessel_mesh`,
* the obstacles (cylinders, boxes, spheres, convex meshes).

:meth:`World.in_collision` and :meth:`World.clearance` are the reference
answers that the fast checker :mod:`dgmp.collision` must agree with
(conservatively); they query exactly the link pairs of
:data:`dgmp.robot.SELF_PAIRS` and :func:`dgmp.robot.env_links` with
``getClosestPoints``.  A configuration is in contact when some counted pair
has a negative signed distance (penetration).

Generated files (URDF, OBJ meshes) go to a cache directory (environment
variable ``DGMP_CACHE``, default ``~/.cache/dgmp``), named by a hash of their
content and written atomically, so parallel processes can share it.

:func:`simulate_sugar` executes a trajectory under position control with simulated sugar grains
in the spoon and counts where they end up (in the cup, in the spoon, back in the bowl, spilled);
it is what judges spills.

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

from dgmp import robot
from dgmp.scene import BOWL, CHAIR_HALF_EXTENTS, CUP, TASK_TOOL, Scene, vessel_mesh

__all__ = ["World", "Camera", "CAMERAS", "cache_dir", "simulate_sugar", "SugarResult",
           "GRAIN_RADIUS", "GRAIN_MASS", "GRAIN_FRICTION", "GRAIN_ROLLING_FRICTION", "SIM_RATE",
           "SIM_SOLVER_ITERATIONS"]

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
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    return path


def _mesh_obj_text(mesh) -> str:
    """Wavefront OBJ text of a trimesh mesh (vertices and triangular faces only)."""
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    return "\n".join(lines) + "\n"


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
        PyBullet joint indices of :data:`dgmp.robot.JOINT_NAMES`.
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
        urdf = _cached_file(robot.urdf_string(self.tool), f"seated_nao_{self.tool.name}", ".urdf")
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

        # The pairs that count (same definition as dgmp.collision).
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

GRAIN_RADIUS = 0.00325
"""Radius of a simulated sugar grain (a clump of sugar), metres.

Big enough that 30 grains (:data:`dgmp.evaluate.GRAINS`) make a heaped spoonful: a bottom layer of
5 x 4 grains that the tray's 8 mm walls hold, and 10 more on top.  A rigid layer of spheres
pressed against a wall does not spill until the tray is tipped past vertical, so only grains
heaped above the bottom layer can show a moderately tilted carry: with 3 mm grains (24 in the
bottom layer) a tray rolled 50-65 degrees from level in mid-carry lost at most the 6 on top,
sometimes into the bowl, which the evaluation's 80% delivery rule does not catch; with 3.25 mm
grains it lost 7 to 14 of the 30 in each of the demonstrations so tilted."""
GRAIN_MASS = 0.0002
"""Mass of a grain, kilograms (0.2 g)."""
GRAIN_FRICTION = 0.6
"""Sliding friction coefficient of grains, spoon, vessels and table (sugar on steel or glaze).

A grain on a bare surface slides only where it is steeper than atan(0.6) = 31 degrees; in the
tray the walls (8 mm) hold the bottom layer of grains even at steeper tilts, and the grains
heaped above it are the ones a tilted spoon loses (see :data:`GRAIN_RADIUS`)."""
GRAIN_ROLLING_FRICTION = 4e-4
"""Rolling friction of a grain, metres (PyBullet's rolling-friction length): sugar clumps do not
roll like marbles; a grain starts rolling only on a slope steeper than
atan(4e-4 / GRAIN_RADIUS) = 7 degrees."""
SIM_RATE = 240.0
"""Physics steps per second of the grain simulation."""
SIM_SOLVER_ITERATIONS = 20
"""Constraint-solver iterations per physics step of the grain simulation."""


@dataclass
class SugarResult:
    """Outcome of :func:`simulate_sugar`.

    Attributes
    ----------
    n_grains : int
        Grains loaded into the spoon.
    in_cup, in_spoon, in_bowl, spilled : int
        Where they are at the end: inside the cup, still in (or on) the spoon, back inside the
        bowl, anywhere else (table, floor, chair, obstacles, the robot's body).
    spilled_on : dict of str to int
        Spilled grains by what they rest on (``"table"``, ``"floor"``, ``"chair"``,
        ``"robot"``, an obstacle's name, or ``"other"`` when touching nothing).
    load_time : float
        When the grains were put into the tray, seconds.
    where : list of str
        Each grain's place: ``"cup"``, ``"spoon"``, ``"bowl"`` or ``"spilled"``.
    final_positions : ndarray, shape (n_grains, 3)
        Grain positions at the end, metres.
    history : dict of str to ndarray, optional
        With ``record=True``: ``t`` (seconds) and the counts ``spoon``, ``cup``, ``bowl``,
        ``spilled`` (everything else, falling grains included) every 0.05 s after loading.
    vessels : dict of str to (ndarray (3,), float)
        Centre and rim radius of the bowl and the cup (for plots).
    tracking_error : float
        Largest difference between the commanded and the simulated joint angles, radians.
    seconds : float
        Wall-clock time of the simulation.
    images : list of ndarray
        Rendered images at the requested times (see ``render_at``).
    """

    n_grains: int
    in_cup: int
    in_spoon: int
    in_bowl: int
    spilled: int
    spilled_on: dict
    load_time: float
    where: list
    final_positions: np.ndarray
    history: dict | None
    vessels: dict
    tracking_error: float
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


def _grain_slots(n: int, rng) -> np.ndarray:
    """Positions (n, 3) of grains in the spoon tray, tool frame: a heap of jittered layers.

    The tray's inside is read off the spoon's boxes (:data:`dgmp.robot.TOOLS`): the bottom
    plate (second box) and the walls (the third box's thickness).  Layers alternate between a
    square grid (5 x 4 grains of :data:`GRAIN_RADIUS`) and the hollows of the layer below (4 x 3);
    the slots of the last, partial layer are drawn at random.  Thirty grains fill the tray and
    heap above its
    8 mm walls, as a spoonful of sugar does.
    """
    shapes = robot.TOOLS["spoon"].shapes
    plate, wall = shapes[1], shapes[2]
    t = 2.0 * wall.half_extents[0]
    x0, x1 = plate.center[0] - plate.half_extents[0] + t, plate.center[0] + plate.half_extents[0] - t
    w = plate.half_extents[1] - t
    d = 2.0 * GRAIN_RADIUS + 4e-4
    nx, ny = int((x1 - x0) // d), int(2 * w // d)
    xs = x0 + 0.5 * (x1 - x0 - nx * d) + d * (np.arange(nx) + 0.5)
    ys = -w + 0.5 * (2 * w - ny * d) + d * (np.arange(ny) + 0.5)
    square = np.array([(x, y) for x in xs for y in ys])
    hollow = np.array([(x, y) for x in xs[:-1] + d / 2 for y in ys[:-1] + d / 2])
    pts, z = [], GRAIN_RADIUS + 5e-4
    k = 0
    while sum(len(p) for p in pts) < n:
        grid = square if k % 2 == 0 else hollow
        left = n - sum(len(p) for p in pts)
        if left < len(grid):
            grid = grid[np.sort(rng.choice(len(grid), size=left, replace=False))]
        pts.append(np.column_stack([grid, np.full(len(grid), z)]))
        z += d / np.sqrt(2.0)
        k += 1
    pts = np.vstack(pts)
    return pts + rng.uniform(-1e-4, 1e-4, size=pts.shape) * [1.0, 1.0, 0.0]


def _in_vessel(p: np.ndarray, pose, vessel, slack: float = 0.004) -> np.ndarray:
    """Whether points (N, 3) are inside a vessel's cavity (below its rim, within its inner radius)."""
    local = (p - pose.position) @ pose.rotation
    r = np.hypot(local[:, 0], local[:, 1])
    inner = vessel.profile[3, 0]
    return (r < inner + slack) & (local[:, 2] > -slack) & (local[:, 2] < vessel.height + slack)


def simulate_sugar(world, t, q, load_time: float, n_grains: int = 30, seed: int = 0,
                   settle: float = 1.0, record: bool = False, rate: float = SIM_RATE,
                   render_at=(), camera="close") -> SugarResult:
    """Execute a trajectory with sugar grains in the spoon and count where they end up.

    The six joints are driven along the trajectory by PyBullet's position control
    (``setJointMotorControlArray``, targets and target velocities interpolated linearly in time)
    while the simulation is stepped at ``rate`` Hz under gravity.  Before ``load_time`` the
    spoon is empty and the robot is only placed on the trajectory (nothing to simulate); at
    ``load_time`` (the end of the scoop) ``n_grains`` spheres (:data:`GRAIN_RADIUS`,
    :data:`GRAIN_MASS`) are put into the tray on a jittered one-layer grid, with the tray's
    velocity; the sugar in the bowl itself is not simulated.  Grains and spoon have
    :data:`GRAIN_FRICTION`, the grains :data:`GRAIN_ROLLING_FRICTION` and no restitution.  The
    robot does not collide with the scene during the simulation (contacts are judged
    separately, e.g. by :func:`dgmp.evaluate.contact_report`), so a grazing plan still follows
    its trajectory.  After the trajectory ends the robot holds its last configuration for
    ``settle`` seconds, then every grain is classified.

    Parameters
    ----------
    world : World or Scene
        A :class:`World` holding the spoon (its state is restored afterwards: grains removed,
        gravity and engine parameters reset, collision filters restored), or a sugar scene to
        build one from.
    t : array_like, shape (K,)
        Seconds, strictly increasing.
    q : array_like, shape (K, 6)
        Joint angles, radians.
    load_time : float
        When the grains are put into the spoon, seconds (clipped to [t[0], t[-1]]).
    n_grains : int
        Number of grains.
    seed : int
        Seed of the grains' placement jitter.
    settle : float
        Seconds simulated after the end of the trajectory.
    record : bool
        Keep the counts over time (:attr:`SugarResult.history`).
    rate : float
        Physics steps per second.
    render_at : sequence of float
        Times (seconds, on the clock of ``t``; those before ``load_time`` are skipped) at which
        to render the scene with the grains
        (:meth:`World.render`); the images are in :attr:`SugarResult.images`.
    camera : Camera or str
        The camera of those images.

    Returns
    -------
    SugarResult
    """
    import time as _time

    clock = _time.perf_counter()
    own = isinstance(world, Scene)
    if own:
        world = World(world, "spoon")
    if world.tool.name != "spoon":
        raise ValueError(f"world: the grain simulation needs the spoon, got {world.tool.name!r}")
    t = np.asarray(t, float)
    q = robot.as_batch(q)
    if t.shape != (len(q),) or len(t) < 2 or not np.all(np.diff(t) > 0):
        raise ValueError(f"t: expected {len(q)} strictly increasing times, got shape {t.shape}")
    if int(n_grains) != n_grains or n_grains < 1:
        raise ValueError(f"n_grains: expected a positive integer, got {n_grains!r}")
    rng = np.random.default_rng(seed)
    c, body = world.client, world.robot
    joints = world.joint_indices
    tool_link = world.link_index["tool"]
    load_time = float(np.clip(load_time, t[0], t[-1]))
    saved = pb.getPhysicsEngineParameters(physicsClientId=c)
    env = [world.floor, world.table, world.chair, *world.obstacles,
           *(b for b in (world.bowl, world.cup) if b is not None)]
    links = [-1, *range(pb.getNumJoints(body, physicsClientId=c))]
    grains: list[int] = []
    try:
        pb.setPhysicsEngineParameter(fixedTimeStep=1.0 / rate,
                                     numSolverIterations=SIM_SOLVER_ITERATIONS,
                                     numSubSteps=0, physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        for b in env:
            for link in links:
                pb.setCollisionFilterPair(body, b, link, -1, 0, physicsClientId=c)
        pb.changeDynamics(body, tool_link, lateralFriction=GRAIN_FRICTION,
                          rollingFriction=GRAIN_ROLLING_FRICTION, restitution=0.0,
                          physicsClientId=c)
        for b in env:
            pb.changeDynamics(b, -1, lateralFriction=GRAIN_FRICTION, restitution=0.0,
                              physicsClientId=c)

        def command(time_s):
            qd = np.array([np.interp(time_s, t, q[:, j]) for j in range(6)])
            k = int(np.clip(np.searchsorted(t, time_s, side="right") - 1, 0, len(t) - 2))
            vd = (q[k + 1] - q[k]) / (t[k + 1] - t[k]) if t[0] <= time_s < t[-1] else np.zeros(6)
            return qd, vd

        q0, v0 = command(load_time)
        for j, (a, v) in zip(joints, zip(q0, v0)):
            pb.resetJointState(body, j, float(a), float(v), physicsClientId=c)
        # Grains in the tray, moving with it.
        s = pb.getLinkState(body, tool_link, computeLinkVelocity=1, computeForwardKinematics=1,
                            physicsClientId=c)
        R = np.array(pb.getMatrixFromQuaternion(s[5])).reshape(3, 3)
        origin, v_lin, v_ang = np.array(s[4]), np.array(s[6]), np.array(s[7])
        com = np.array(s[0])
        shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=GRAIN_RADIUS, physicsClientId=c)
        visual = pb.createVisualShape(pb.GEOM_SPHERE, radius=GRAIN_RADIUS,
                                      rgbaColor=[1.0, 1.0, 1.0, 1.0], physicsClientId=c)
        for local in _grain_slots(int(n_grains), rng):
            p = origin + R @ local
            g = pb.createMultiBody(GRAIN_MASS, shape, visual, basePosition=list(map(float, p)),
                                   physicsClientId=c)
            pb.changeDynamics(g, -1, lateralFriction=GRAIN_FRICTION, restitution=0.0,
                              rollingFriction=GRAIN_ROLLING_FRICTION,
                              spinningFriction=GRAIN_ROLLING_FRICTION,
                              ccdSweptSphereRadius=0.8 * GRAIN_RADIUS, physicsClientId=c)
            vel = v_lin + np.cross(v_ang, p - com)
            pb.resetBaseVelocity(g, list(map(float, vel)), [0.0, 0.0, 0.0], physicsClientId=c)
            grains.append(g)

        def positions():
            return np.array([pb.getBasePositionAndOrientation(g, physicsClientId=c)[0]
                             for g in grains])

        # "In the spoon": inside the tray's box (plate and walls) grown by 3 mm, up to 12 mm
        # above the walls, in the tool frame.
        boxes = robot.TOOLS["spoon"].shapes[1:]
        lo = np.min([b.center - b.half_extents for b in boxes], axis=0) - [0.003, 0.003, 0.003]
        hi = np.max([b.center + b.half_extents for b in boxes], axis=0) + [0.003, 0.003, 0.012]

        def classify(P):
            T = world.link_frame("tool")
            local = (P - T[:3, 3]) @ T[:3, :3]
            spoon = np.all((local > lo) & (local < hi), axis=1)
            cup = _in_vessel(P, world.scene.landmarks["cup"], CUP) & ~spoon
            bowl = (_in_vessel(P, world.scene.landmarks["bowl"], BOWL) & ~spoon & ~cup
                    if "bowl" in world.scene.landmarks else np.zeros(len(P), bool))
            return np.where(spoon, "spoon", np.where(cup, "cup", np.where(bowl, "bowl",
                                                                              "spilled")))

        steps = int(np.ceil((t[-1] - load_time + settle) * rate))
        every = max(int(round(0.05 * rate)), 1)
        hist = {"t": [], "spoon": [], "cup": [], "bowl": [], "spilled": []}
        track_err = 0.0
        forces = [20.0] * 6
        pending = sorted(float(x) for x in render_at if x >= load_time)
        images: list = []
        for i in range(steps + 1):
            now = load_time + i / rate
            if record and i % every == 0:
                w = classify(positions())
                hist["t"].append(now)
                for key in ("spoon", "cup", "bowl", "spilled"):
                    hist[key].append(int(np.sum(w == key)))
            while pending and now >= pending[0] - 0.5 / rate:
                images.append(world.render(None, camera))
                pending.pop(0)
            if i == steps:
                break
            if not record and not pending and i % every == 0 and i > 0:
                # Nothing left to carry: every grain out of the spoon and at rest.
                w = classify(positions())
                if not np.any(w == "spoon") and max(
                        np.linalg.norm(pb.getBaseVelocity(g, physicsClientId=c)[0])
                        for g in grains) < 0.02:
                    break
            qd, vd = command(min(now + 1.0 / rate, t[-1]))
            pb.setJointMotorControlArray(body, joints, pb.POSITION_CONTROL,
                                         targetPositions=list(map(float, qd)),
                                         targetVelocities=list(map(float, vd)), forces=forces,
                                         positionGains=[0.3] * 6, velocityGains=[1.0] * 6,
                                         physicsClientId=c)
            pb.stepSimulation(physicsClientId=c)
            if i % every == 0:
                track_err = max(track_err, float(np.abs(world.get_q() - qd).max()))
        P = positions()
        where = classify(P)
        spilled_on: dict[str, int] = {}
        names = {world.table: "table", world.floor: "floor", world.chair: "chair", body: "robot"}
        names.update({b: ob.name for b, ob in zip(world.obstacles, world.scene.obstacles)})
        for g, w in zip(grains, where):
            if w != "spilled":
                continue
            touching = {pt[2] for pt in pb.getContactPoints(bodyA=g, physicsClientId=c)}
            on = next((names[b] for b in (world.table, world.floor, world.chair, body,
                                          *world.obstacles) if b in touching), "other")
            spilled_on[on] = spilled_on.get(on, 0) + 1
        vessels = {v.name: (pose.position.copy(), v.radius) for v, pose in world.scene.vessels()}
        counts = {k: int(np.sum(where == k)) for k in ("cup", "spoon", "bowl", "spilled")}
        return SugarResult(
            n_grains=int(n_grains), in_cup=counts["cup"], in_spoon=counts["spoon"],
            in_bowl=counts["bowl"], spilled=counts["spilled"], spilled_on=spilled_on,
            load_time=load_time, where=list(where), final_positions=P,
            history={k: np.asarray(v) for k, v in hist.items()} if record else None,
            vessels=vessels, tracking_error=track_err,
            seconds=_time.perf_counter() - clock, images=images)
    finally:
        for g in grains:
            pb.removeBody(g, physicsClientId=c)
        for b in env:
            for link in links:
                pb.setCollisionFilterPair(body, b, link, -1, 1, physicsClientId=c)
        pb.setGravity(saved["gravityAccelerationX"], saved["gravityAccelerationY"],
                      saved["gravityAccelerationZ"], physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=saved["fixedTimeStep"],
                                     numSolverIterations=saved["numSolverIterations"],
                                     numSubSteps=saved["numSubSteps"], physicsClientId=c)
        pb.setJointMotorControlArray(body, joints, pb.VELOCITY_CONTROL, forces=[0.0] * 6,
                                     physicsClientId=c)
        world.set_q(q[-1])
        if own:
            world.close()
