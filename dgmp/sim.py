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

For the grain simulation of later steps: the body ids are attributes
(``robot``, ``table``, ``chair``, ``floor``, ``bowl``, ``cup``,
``obstacles``), :attr:`World.joint_indices` are the PyBullet indices of the
six planned joints, :meth:`World.set_q` teleports them and ``client`` is the
physics client id to pass to PyBullet calls (position control, stepping).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb

from dgmp import robot
from dgmp.scene import CHAIR_HALF_EXTENTS, TASK_TOOL, Scene, vessel_mesh

__all__ = ["World", "Camera", "CAMERAS", "cache_dir"]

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
