"""Scenes: landmark poses, the table, the bowl and cup, obstacles; JSON IO with validation.

A :class:`Scene` is everything the planner and the simulator need to know
about the world besides the robot (Sec. 4: "We provided the shape and
locations of the bowl and obstacle ... to the motion planner").  The robot's
base is fixed at the world origin (see :mod:`dgmp.world.robot` for the frame
conventions: x forward, y left, z up, origin on the floor below the hip
joint; quaternions (x, y, z, w); metres).

Landmarks (the paper's environment landmarks, Sec. 3.1.1)
    sugar task: ``chair``, ``bowl``, ``cup``; cleaning task: ``chair``,
    ``table``.  A landmark is a :class:`Pose`.  The bowl's and the cup's
    poses are the centre of their base on the table top, z up; the chair's is
    the centre of the seat top; the table landmark marks the centre of the
    area to wipe, on the table top.

Geometry
    The table is a slab with four legs (:class:`Table`); the chair is a stool
    block under the robot; the bowl and the cup are hollow solids of
    revolution (:data:`BOWL`, :data:`CUP`, profiles in (r, z)), meshed with
    trimesh for PyBullet by :func:`vessel_mesh`.  Obstacles are cylinders
    (axis along their local z), boxes, spheres or convex meshes, posed at
    their geometric centre.

JSON format (``SCENE.json``, see DESIGN.md)::

    {"task": "sugar",
     "landmarks": {"bowl": {"position": [x, y, z], "quaternion": [x, y, z, w]}, ...},
     "obstacles": [{"shape": "cylinder", "position": [...], "quaternion": [...],
                    "size": {"radius": r, "height": h}, "name": "jar"}],
     "table": {"height": 0.24, "x_range": [x0, x1], "y_range": [y0, y1],
               "thickness": 0.02}}

Sizes by shape: cylinder ``{"radius", "height"}``, box ``{"extents": [lx, ly,
lz]}`` (full side lengths), sphere ``{"radius"}``, mesh ``{"file", "scale"}``
(an OBJ or STL file, relative paths are relative to the JSON file; its convex
hull is the obstacle).  ``"table"`` and ``"obstacles"`` are optional
(defaults: :class:`Table` and none); an obstacle's ``"name"`` is optional.
Every problem raises :class:`ValueError` naming the file and the field, an unknown key too
(with the closest known one). ``data/schema/scene.schema.json`` is the same format as a JSON
Schema, for editors and other tools; ``tests/test_scene.py`` holds the two in agreement.
"""

from __future__ import annotations

import difflib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dgmp.files import atomic_write_text  # noqa: F401 (scene.atomic_write_text, kept for callers)

__all__ = [
    "Pose", "Obstacle", "Table", "Vessel", "Scene", "BOWL", "CUP", "CHAIR_HALF_EXTENTS",
    "SHAPES", "TASKS", "REQUIRED_LANDMARKS", "TASK_TOOL", "vessel_mesh", "obstacle_mesh",
    "to_json", "from_json", "read_scene", "write_scene", "quat_to_matrix", "matrix_to_quat",
    "pose_to_json", "pose_from_json", "atomic_write_text", "read_text_file", "check_keys",
    "SCENE_KEYS", "POSE_KEYS", "OBSTACLE_KEYS", "SIZE_KEYS", "TABLE_KEYS",
]

TASKS = ("sugar", "cleaning")
SHAPES = ("cylinder", "box", "sphere", "mesh")
REQUIRED_LANDMARKS = {"sugar": ("chair", "bowl", "cup"), "cleaning": ("chair", "table")}
"""Landmarks each task needs (Sec. 4: chair, cup and bowl for the sugar task)."""
TASK_TOOL = {"sugar": "spoon", "cleaning": "towel"}
"""The tool each task is done with."""
SCENE_KEYS = ("task", "landmarks", "obstacles", "table")
"""The keys of a scene object; any other is an error."""
POSE_KEYS = ("position", "quaternion")
"""The keys of a landmark pose."""
OBSTACLE_KEYS = ("shape", "name", "position", "quaternion", "size")
"""The keys of an obstacle."""
SIZE_KEYS = {"cylinder": ("radius", "height"), "sphere": ("radius",), "box": ("extents",),
             "mesh": ("file", "scale")}
"""The keys of an obstacle's ``size``, by shape."""
TABLE_KEYS = ("height", "x_range", "y_range", "thickness", "leg")
"""The keys of the ``table`` object (each optional)."""


def check_keys(obj: dict, known, source: str, fld: str = "") -> None:
    """Raise ``ValueError`` for the first key of ``obj`` not in ``known``, naming the closest one.

    Parameters
    ----------
    obj : dict
        A parsed JSON object.
    known : sequence of str
        Its allowed keys.
    source : str
        The file (prefix of the message).
    fld : str
        Path of ``obj`` in the file, e.g. ``"obstacles[0]"`` (empty: the top level).

    Raises
    ------
    ValueError
        ``"<source>: <fld>.<key>: unknown field (did you mean 'x'?); expected keys [...]"``.
    """
    for key in obj:
        if key not in known:
            close = difflib.get_close_matches(str(key), list(known), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            name = f"{fld}.{key}" if fld else str(key)
            raise ValueError(f"{source}: {name}: unknown field{hint}; expected keys "
                             f"{list(known)}")


def read_text_file(path, what: str) -> str:
    """The text of a UTF-8 file (a leading byte-order mark dropped), or a ``ValueError``.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file should be, for the message, e.g. ``"scene file"``.

    Returns
    -------
    str

    Raises
    ------
    ValueError
        ``"<path>: cannot read <what>: <reason>"`` for a missing file, a folder or no
        permission; ``"<path>: not a UTF-8 text file (...)"`` for binary or other encodings.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read {what}: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a UTF-8 text file (byte 0x{data[exc.start]:02x} at offset "
                         f"{exc.start}); expected a {what}") from None


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion (x, y, z, w)."""
    x, y, z, w = np.asarray(q, float)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(R) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (3, 3)."""
    R = np.asarray(R, float)
    w = math.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = math.sqrt(max(0.0, 1 + R[0, 0] - R[1, 1] - R[2, 2])) / 2
    y = math.sqrt(max(0.0, 1 - R[0, 0] + R[1, 1] - R[2, 2])) / 2
    z = math.sqrt(max(0.0, 1 - R[0, 0] - R[1, 1] + R[2, 2])) / 2
    x = math.copysign(x, R[2, 1] - R[1, 2])
    y = math.copysign(y, R[0, 2] - R[2, 0])
    z = math.copysign(z, R[1, 0] - R[0, 1])
    q = np.array([x, y, z, w])
    return q / np.linalg.norm(q)


@dataclass(frozen=True)
class Pose:
    """A rigid pose in the world frame.

    Parameters
    ----------
    position : array_like, shape (3,)
        Metres.
    quaternion : array_like, shape (4,)
        Unit quaternion (x, y, z, w); default identity.
    """

    position: np.ndarray
    quaternion: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))

    def __post_init__(self):
        object.__setattr__(self, "position", np.asarray(self.position, float).reshape(3))
        object.__setattr__(self, "quaternion", np.asarray(self.quaternion, float).reshape(4))

    @property
    def rotation(self) -> np.ndarray:
        """Rotation matrix (3, 3) of the pose (frame axes as columns)."""
        return quat_to_matrix(self.quaternion)

    def matrix(self) -> np.ndarray:
        """Homogeneous transform (4, 4), frame-to-world."""
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.position
        return T

    def __eq__(self, other):
        return (isinstance(other, Pose) and np.array_equal(self.position, other.position)
                and np.array_equal(self.quaternion, other.quaternion))

    __hash__ = None


@dataclass(frozen=True)
class Obstacle:
    """A novel obstacle on the table.

    Parameters
    ----------
    shape : str
        One of :data:`SHAPES`.
    pose : Pose
        Pose of the geometric centre (a cylinder's axis is its local z).
    size : dict
        Shape parameters, metres: cylinder ``radius``, ``height``; box
        ``extents`` (3 full side lengths); sphere ``radius``; mesh ``file``
        (path) and ``scale`` (float).
    name : str
        Label (e.g. ``"jar"``); defaults to the shape.
    """

    shape: str
    pose: Pose
    size: dict
    name: str = ""

    def __post_init__(self):
        if not self.name:
            object.__setattr__(self, "name", self.shape)


@dataclass(frozen=True)
class Table:
    """The table: a slab with its top at ``height`` and four square legs.

    Parameters
    ----------
    height : float
        Height of the table top above the floor, metres.
    x_range : tuple of 2 float
        Near and far edge, metres (the near edge faces the robot).
    y_range : tuple of 2 float
        Right and left edge, metres.
    thickness : float
        Slab thickness, metres.
    leg : float
        Side length of the square legs, metres (inset at the corners).
    """

    height: float = 0.24
    x_range: tuple = (0.115, 0.50)
    y_range: tuple = (-0.35, 0.35)
    thickness: float = 0.02
    leg: float = 0.03

    def boxes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Axis-aligned boxes (centre (3,), half extents (3,)) of slab and legs, metres."""
        (x0, x1), (y0, y1), h, t = self.x_range, self.y_range, self.height, self.thickness
        out = [(np.array([(x0 + x1) / 2, (y0 + y1) / 2, h - t / 2]),
                np.array([(x1 - x0) / 2, (y1 - y0) / 2, t / 2]))]
        a = self.leg / 2
        leg_h = (h - t) / 2
        for x in (x0 + a, x1 - a):
            for y in (y0 + a, y1 - a):
                out.append((np.array([x, y, leg_h]), np.array([a, a, leg_h])))
        return out


@dataclass(frozen=True)
class Vessel:
    """A hollow solid of revolution about its local z axis (bowl, cup).

    Parameters
    ----------
    name : str
        ``"bowl"`` or ``"cup"``.
    profile : ndarray, shape (K, 2)
        Cross-section polygon in (r, z), metres, counter-clockwise, starting
        and ending on the axis (r = 0); z = 0 is the base on the table.
    """

    name: str
    profile: np.ndarray

    @property
    def radius(self) -> float:
        """Largest outer radius, metres."""
        return float(self.profile[:, 0].max())

    @property
    def height(self) -> float:
        """Height of the rim above the base, metres."""
        return float(self.profile[:, 1].max())


# A sugar bowl and a cup sized for a 58 cm robot: the bowl (12.4 cm across the
# rim, 4.5 cm deep) is wide enough for the 3.2 x 4.4 cm spoon bowl to dip in.
BOWL = Vessel("bowl", np.array([
    (0.0, 0.0), (0.040, 0.0), (0.062, 0.045), (0.058, 0.045), (0.0365, 0.005), (0.0, 0.005)]))
"""The sugar bowl: base radius 4 cm, rim radius 6.2 cm, 4.5 cm tall, 4 mm wall."""
CUP = Vessel("cup", np.array([
    (0.0, 0.0), (0.035, 0.0), (0.035, 0.060), (0.031, 0.060), (0.031, 0.005), (0.0, 0.005)]))
"""The cup: radius 3.5 cm, 6 cm tall, 4 mm wall."""

CHAIR_HALF_EXTENTS = np.array([0.05, 0.085, 0.0])
"""Half extents of the stool's footprint (x, y), metres; it reaches from the floor to the chair landmark."""


def vessel_mesh(vessel: Vessel, pose: Pose | None = None, sections: int = 96):
    """Watertight triangle mesh of a vessel (trimesh), optionally posed.

    The polygonal mesh lies inside the exact solid of revolution: outer
    surfaces use vertices on the true circles (inscribed polygons), inner
    surfaces (faces looking at the axis) push their vertices out by
    1 / cos(pi / sections) so that the polygon circumscribes the true circle.
    A distance to the exact solid is then never larger than the distance to
    the mesh, which keeps :mod:`dgmp.world.collision` conservative.

    Parameters
    ----------
    vessel : Vessel
        The profile.
    pose : Pose, optional
        World pose of the base centre; the mesh stays in the vessel frame if
        omitted.
    sections : int
        Number of segments around the axis.

    Returns
    -------
    trimesh.Trimesh
    """
    import trimesh

    prof = np.array(vessel.profile, float)
    inner = _inner_points(prof)
    prof[inner, 0] /= np.cos(np.pi / sections)
    mesh = trimesh.creation.revolve(prof, sections=sections)
    if pose is not None:
        mesh.apply_transform(pose.matrix())
    return mesh


def _inner_points(profile: np.ndarray) -> np.ndarray:
    """Indices of off-axis profile points on faces that look toward the axis.

    The profile is counter-clockwise in (r, z), so the solid lies to the left
    of each edge; a point is inner when an adjacent off-axis edge has its
    outward normal pointing toward smaller r.
    """
    k = len(profile)
    idx = []
    for i in range(k):
        if profile[i, 0] == 0.0:
            continue
        for j in (i - 1, i):
            if 0 <= j < k - 1:
                d = profile[j + 1] - profile[j]
                normal_r = d[1]          # outward normal of a ccw edge is (dz, -dr)
                if normal_r < -1e-12 and profile[j, 0] > 0 and profile[j + 1, 0] > 0:
                    idx.append(i)
    return np.unique(np.array(idx, int))


def obstacle_mesh(obstacle: Obstacle):
    """The obstacle's mesh in its own frame (trimesh), scaled; mesh obstacles only."""
    import trimesh

    mesh = trimesh.load(obstacle.size["file"], force="mesh")
    mesh.apply_scale(float(obstacle.size.get("scale", 1.0)))
    return mesh


@dataclass(frozen=True)
class Scene:
    """A task scene: landmark poses, table and obstacles.

    Parameters
    ----------
    task : str
        ``"sugar"`` or ``"cleaning"``.
    landmarks : dict of str to Pose
        At least :data:`REQUIRED_LANDMARKS` of the task.
    obstacles : tuple of Obstacle
        Novel obstacles (none in the demonstrations).
    table : Table
        The table.
    """

    task: str
    landmarks: dict
    obstacles: tuple = ()
    table: Table = Table()

    def vessels(self) -> list[tuple[Vessel, Pose]]:
        """The hollow vessels of the scene with their poses: bowl and cup when present."""
        out = []
        for vessel in (BOWL, CUP):
            if vessel.name in self.landmarks:
                out.append((vessel, self.landmarks[vessel.name]))
        return out

    def with_obstacles(self, *obstacles: Obstacle) -> "Scene":
        """A copy with ``obstacles`` added."""
        return Scene(self.task, dict(self.landmarks), tuple(self.obstacles) + tuple(obstacles),
                     self.table)

    def with_landmark(self, name: str, pose: Pose) -> "Scene":
        """A copy with landmark ``name`` set to ``pose``."""
        landmarks = dict(self.landmarks)
        landmarks[name] = pose
        return Scene(self.task, landmarks, self.obstacles, self.table)


# ---------------------------------------------------------------------------
# JSON.

def pose_to_json(pose: Pose) -> dict:
    """``{"position": [x, y, z], "quaternion": [x, y, z, w]}`` of a pose (JSON-compatible)."""
    return {"position": [float(v) for v in pose.position],
            "quaternion": [float(v) for v in pose.quaternion]}


_pose_json = pose_to_json


def pose_from_json(obj, where: str) -> Pose:
    """Validate and build a :class:`Pose` from ``{"position": [...], "quaternion": [...]}``.

    Parameters
    ----------
    obj : dict
        The parsed JSON object.
    where : str
        Prefix of error messages, e.g. ``"demo.json: landmarks.bowl"``.

    Returns
    -------
    Pose

    Raises
    ------
    ValueError
        ``"<where>.position: ..."`` or ``"<where>.quaternion: ..."`` for a
        missing field, a wrong type or a non-unit quaternion.
    """
    source, _, fld = where.rpartition(": ")
    rd = _Reader(source or "<pose>", None)
    return rd.pose(obj, fld or where)


def to_json(scene: Scene) -> dict:
    """The scene as a JSON-compatible dict in the format of DESIGN.md.

    Parameters
    ----------
    scene : Scene

    Returns
    -------
    dict
    """
    obstacles = []
    for ob in scene.obstacles:
        d = {"shape": ob.shape, "name": ob.name, **_pose_json(ob.pose), "size": {}}
        for key, value in ob.size.items():
            d["size"][key] = (str(value) if key == "file" else
                              [float(v) for v in value] if np.ndim(value) else float(value))
        obstacles.append(d)
    t = scene.table
    return {
        "task": scene.task,
        "landmarks": {name: _pose_json(p) for name, p in scene.landmarks.items()},
        "obstacles": obstacles,
        "table": {"height": float(t.height), "x_range": [float(v) for v in t.x_range],
                  "y_range": [float(v) for v in t.y_range], "thickness": float(t.thickness),
                  "leg": float(t.leg)},
    }


class _Reader:
    """Validation helpers that prefix every message with the source file."""

    def __init__(self, source: str, base_dir: Path | None):
        self.source = source
        self.base_dir = base_dir

    def fail(self, fld: str, message: str):
        raise ValueError(f"{self.source}: {fld}: {message}")

    def get(self, obj: dict, key: str, fld: str, kind=None, optional=False, default=None):
        if not isinstance(obj, dict):
            self.fail(fld, f"expected an object, got {type(obj).__name__}")
        if key not in obj:
            if optional:
                return default
            self.fail(f"{fld}.{key}" if fld else key, "missing field")
        value = obj[key]
        name = f"{fld}.{key}" if fld else key
        if kind is not None and not isinstance(value, kind):
            self.fail(name, f"expected {getattr(kind, '__name__', kind)}, got {type(value).__name__}")
        return value

    def keys(self, obj, known, fld: str) -> None:
        if isinstance(obj, dict):
            check_keys(obj, known, self.source, fld)

    def number(self, value, fld: str, positive=False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(fld, f"expected a number, got {type(value).__name__}")
        if not math.isfinite(value):
            self.fail(fld, f"expected a finite number, got {value}")
        if positive and value <= 0:
            self.fail(fld, f"expected a positive size, got {value}")
        return float(value)

    def vector(self, value, n: int, fld: str, positive=False) -> np.ndarray:
        if not isinstance(value, list) or len(value) != n:
            self.fail(fld, f"expected a list of {n} numbers, got {value!r}")
        return np.array([self.number(v, f"{fld}[{i}]", positive) for i, v in enumerate(value)])

    def quaternion(self, value, fld: str) -> np.ndarray:
        q = self.vector(value, 4, fld)
        norm = np.linalg.norm(q)
        if abs(norm - 1.0) > 1e-3:
            self.fail(fld, f"expected a unit quaternion (x, y, z, w), got norm {norm:.6g}")
        return q / norm

    def pose(self, obj, fld: str, known=POSE_KEYS) -> Pose:
        self.keys(obj, known, fld)
        return Pose(self.vector(self.get(obj, "position", fld), 3, f"{fld}.position"),
                    self.quaternion(self.get(obj, "quaternion", fld), f"{fld}.quaternion"))


def from_json(data, source: str = "<scene>", base_dir=None) -> Scene:
    """Build a :class:`Scene` from parsed JSON, validating every field.

    Parameters
    ----------
    data : dict or str
        The parsed JSON object, or JSON text.
    source : str
        Name used in error messages (normally the file path).
    base_dir : str or Path, optional
        Directory that relative mesh paths are resolved against.

    Returns
    -------
    Scene

    Raises
    ------
    ValueError
        Naming the source and the field: an unknown key (and the closest known one), a
        missing field, a wrong type, a non-unit quaternion, a non-positive size, an unknown
        task or shape, a missing or unreadable mesh file.
    """
    rd = _Reader(source, Path(base_dir) if base_dir is not None else None)
    if isinstance(data, str):
        try:
            data = json.loads(data)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{source}: not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        rd.fail("(top level)", f"expected an object, got {type(data).__name__}")
    rd.keys(data, SCENE_KEYS, "")
    task = rd.get(data, "task", "", str)
    if task not in TASKS:
        rd.fail("task", f"expected one of {list(TASKS)}, got {task!r}")
    lm_obj = rd.get(data, "landmarks", "", dict)
    landmarks = {}
    for name, obj in lm_obj.items():
        landmarks[name] = rd.pose(obj, f"landmarks.{name}")
    for name in REQUIRED_LANDMARKS[task]:
        if name not in landmarks:
            close = difflib.get_close_matches(name, [k for k in landmarks
                                                     if k not in REQUIRED_LANDMARKS[task]], n=1)
            hint = f"; is {close[0]!r} misspelt?" if close else ""
            rd.fail(f"landmarks.{name}", f"missing landmark (task {task!r} needs "
                                         f"{list(REQUIRED_LANDMARKS[task])}){hint}")
    obstacles = []
    for i, obj in enumerate(rd.get(data, "obstacles", "", list, optional=True, default=[])):
        fld = f"obstacles[{i}]"
        rd.keys(obj, OBSTACLE_KEYS, fld)
        shape = rd.get(obj, "shape", fld, str)
        if shape not in SHAPES:
            rd.fail(f"{fld}.shape", f"expected one of {list(SHAPES)}, got {shape!r}")
        pose = rd.pose(obj, fld, OBSTACLE_KEYS)
        size_obj = rd.get(obj, "size", fld, dict)
        rd.keys(size_obj, SIZE_KEYS[shape], f"{fld}.size")
        size = _read_size(rd, shape, size_obj, f"{fld}.size")
        name = rd.get(obj, "name", fld, str, optional=True, default="")
        obstacles.append(Obstacle(shape, pose, size, name))
    table = Table()
    t_obj = rd.get(data, "table", "", dict, optional=True)
    if t_obj is not None:
        rd.keys(t_obj, TABLE_KEYS, "table")
        d = Table()
        height = rd.number(rd.get(t_obj, "height", "table", optional=True, default=d.height),
                           "table.height", positive=True)
        xr = rd.vector(rd.get(t_obj, "x_range", "table", optional=True, default=list(d.x_range)),
                       2, "table.x_range")
        yr = rd.vector(rd.get(t_obj, "y_range", "table", optional=True, default=list(d.y_range)),
                       2, "table.y_range")
        thick = rd.number(rd.get(t_obj, "thickness", "table", optional=True, default=d.thickness),
                          "table.thickness", positive=True)
        leg = rd.number(rd.get(t_obj, "leg", "table", optional=True, default=d.leg),
                        "table.leg", positive=True)
        if xr[1] <= xr[0]:
            rd.fail("table.x_range", f"expected near < far, got {list(xr)}")
        if yr[1] <= yr[0]:
            rd.fail("table.y_range", f"expected right < left, got {list(yr)}")
        if thick >= height:
            rd.fail("table.thickness", f"expected less than the height {height}, got {thick}")
        table = Table(height, (float(xr[0]), float(xr[1])), (float(yr[0]), float(yr[1])), thick, leg)
    return Scene(task, landmarks, tuple(obstacles), table)


def _read_size(rd: _Reader, shape: str, obj: dict, fld: str) -> dict:
    """Validate the ``size`` object of one obstacle."""
    if shape == "cylinder":
        return {"radius": rd.number(rd.get(obj, "radius", fld), f"{fld}.radius", positive=True),
                "height": rd.number(rd.get(obj, "height", fld), f"{fld}.height", positive=True)}
    if shape == "sphere":
        return {"radius": rd.number(rd.get(obj, "radius", fld), f"{fld}.radius", positive=True)}
    if shape == "box":
        return {"extents": rd.vector(rd.get(obj, "extents", fld), 3, f"{fld}.extents", positive=True)}
    file = rd.get(obj, "file", fld, str)
    path = Path(file)
    if not path.is_absolute() and rd.base_dir is not None:
        path = rd.base_dir / path
    if not path.is_file():
        rd.fail(f"{fld}.file", f"mesh file not found: {str(path)!r}")
    scale = rd.number(rd.get(obj, "scale", fld, optional=True, default=1.0), f"{fld}.scale",
                      positive=True)
    problem = _mesh_problem(path)
    if problem:
        rd.fail(f"{fld}.file", f"{str(path)!r} is not a usable mesh: {problem}")
    return {"file": str(path), "scale": scale}


def _mesh_problem(path: Path) -> str:
    """What is wrong with a mesh file as an obstacle ("" when it loads and has a solid hull)."""
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many kinds on garbage input
        return f"cannot be read as a mesh ({type(exc).__name__}: {' '.join(str(exc).split())[:80]})"
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.vertices) < 4:
        return "fewer than 4 vertices (expected an OBJ or STL with a solid convex hull)"
    from scipy.spatial import ConvexHull

    try:
        volume = float(ConvexHull(np.asarray(mesh.vertices, float)).volume)
    except Exception:  # scipy's QhullError: all points on a plane or a line
        volume = 0.0
    if not volume > 0:
        return "its convex hull is flat (zero volume)"
    return ""


def read_scene(path) -> Scene:
    """Read and validate a scene JSON file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Scene

    Raises
    ------
    ValueError
        When the file is missing, is not UTF-8 text or not JSON, or fails validation;
        the message names the file and the field.
    """
    path = Path(path)
    text = read_text_file(path, "scene file")
    return from_json(text, source=str(path), base_dir=path.parent)


def write_scene(scene: Scene, path) -> Path:
    """Write a scene as JSON, atomically (temporary file in the same directory, then rename).

    Parameters
    ----------
    scene : Scene
    path : str or Path

    Returns
    -------
    Path
    """
    return atomic_write_text(path, json.dumps(to_json(scene), indent=2) + "\n")
