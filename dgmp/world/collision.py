"""The fast batched collision checker the planner calls (robot spheres against exact primitives).

The planner's inner loop (Sec. 3.2.1, MC-RRM) checks many thousands of
configurations and straight C-space edges; PyBullet (:mod:`dgmp.world.sim`) is the
reference and too slow for that, so this module answers the same question in
numpy for a whole batch at once.

Model
-----
* Every moving link of the robot is covered by spheres
  (:func:`dgmp.world.robot.collision_spheres`): capsules by spheres of radius
  r + 1 mm along their axis, boxes by circumscribed spheres of a grid.  The
  union contains the link's PyBullet primitives.
* Everything the moving links can hit is an exact primitive with an exact
  signed distance: the floor (a half-space), the table slab and legs and the
  chair (boxes), the bowl and cup (solids of revolution: the signed distance in
  3-D equals the 2-D signed distance of (r, z) to their profile polygon),
  cylinder, box and sphere obstacles, and the robot's own body (capsules,
  boxes and spheres of the legs, torso, head and left arm, and the upper arm
  for the tool).  Mesh obstacles use the planes of their convex hull, whose
  largest signed distance is a lower bound of the true distance.
* The counted pairs are those of :data:`dgmp.world.robot.SELF_PAIRS` and
  :func:`dgmp.world.robot.env_links`, the same ones :class:`dgmp.world.sim.World` queries.

A sphere centre's signed distance minus its radius is a lower bound of the
distance between the PyBullet shapes (when they do not overlap), and a
configuration is reported in collision when any bound is below ``margin``
(1 mm by default): the checker never calls free what PyBullet calls in
contact, up to PyBullet's own numerical tolerance (well under the margin).

Speed
-----
All steps are vectorised over the batch (no Python loop over configurations)
and avoid work that cannot matter:

* Signed distance functions are 1-Lipschitz, so for a sphere set with a
  bounding sphere (centre m, radius R), sd(m) - R bounds all its spheres; the
  individual spheres are evaluated only for configurations where that bound is
  below the threshold.
* Static geometry (floor, table, chair and legs in the world frame; torso,
  head and left arm in the torso frame) is sampled once on a 1 cm grid of
  exact signed distances.  For a point p and its nearest grid node v,
  sd(p) >= sd(v) - |p - v|; only spheres whose grid bound is small are
  evaluated exactly.  Grids are cached per process.
* The torso, head and left arm move with the hip only: their clearance to the
  scene is tabulated over the hip angle at scene construction; between
  samples the table is corrected by the largest speed of a sphere about the
  hip axis (metres per radian), which keeps it a lower bound.
* Configurations found in collision are dropped from later tests.

``python -m dgmp.study.bench collision`` compares the speed with PyBullet.

Engines
-------
``Checker(scene, engine="fast")`` (default) computes the bounds in one compiled loop per
configuration (:mod:`dgmp.fast.collide`: :func:`~dgmp.fast.collide.bounds` over the flat tables
of :func:`~dgmp.fast.collide.pack`, the hip table by
:func:`~dgmp.fast.collide.sphere_clearance`, the vessels' profile distance by
:func:`~dgmp.fast.collide.profile_sd`). ``engine="reference"`` runs the NumPy steps of this
module instead (``Checker._bounds_numpy``, the hip table as ``min(sd - radius)`` over the
spheres and primitives, :func:`_sd_polygon_numpy`); every precomputation has a NumPy form, so
no compiled kernel is called. Both give the same answers (``tests/test_engines.py``).
"""

from __future__ import annotations

import functools

import numpy as np
from numba import njit

from dgmp import check_engine
from dgmp.fast import collide as fastcollide
from dgmp.fast.collide import profile_sd
from dgmp.world import robot
from dgmp.world.scene import CHAIR_HALF_EXTENTS, TASK_TOOL, Scene

__all__ = ["Checker", "Primitive", "DistanceGrid", "bounding_sphere", "chair_primitive",
           "obstacle_primitive", "table_primitives", "tool_cache"]


# ---------------------------------------------------------------------------
# Signed distance functions; points are (..., 3) arrays in the primitive frame.

def _norm3(x, y, z):
    return np.sqrt(x * x + y * y + z * z)


def _local(P: np.ndarray, origin: np.ndarray, rot: np.ndarray | None):
    """Components (x, y, z) of points P (..., 3) in a frame (origin, axes = columns of rot)."""
    x = P[..., 0] - origin[0]
    y = P[..., 1] - origin[1]
    z = P[..., 2] - origin[2]
    if rot is None:
        return x, y, z
    return (x * rot[0, 0] + y * rot[1, 0] + z * rot[2, 0],
            x * rot[0, 1] + y * rot[1, 1] + z * rot[2, 1],
            x * rot[0, 2] + y * rot[1, 2] + z * rot[2, 2])


def _sd_box(x, y, z, half):
    """Signed distance to a centred box with half extents ``half``."""
    ex, ey, ez = np.abs(x) - half[0], np.abs(y) - half[1], np.abs(z) - half[2]
    outside = _norm3(np.maximum(ex, 0.0), np.maximum(ey, 0.0), np.maximum(ez, 0.0))
    return outside + np.minimum(np.maximum(np.maximum(ex, ey), ez), 0.0)


def _sd_rect(qx, qy):
    """Signed distance given the per-axis excesses of a 2-D box (|x| - hx, |y| - hy)."""
    ox, oy = np.maximum(qx, 0.0), np.maximum(qy, 0.0)
    return np.sqrt(ox * ox + oy * oy) + np.minimum(np.maximum(qx, qy), 0.0)


def _sd_segment(x, y, z, a, b):
    """Distance to the segment a-b."""
    ab = b - a
    ax, ay, az = x - a[0], y - a[1], z - a[2]
    t = np.clip((ax * ab[0] + ay * ab[1] + az * ab[2]) / float(ab @ ab), 0.0, 1.0)
    return _norm3(ax - t * ab[0], ay - t * ab[1], az - t * ab[2])


def _sd_polygon(r, z, poly, engine: str = "fast"):
    """Signed distance of 2-D points (r >= 0, z) to a closed profile polygon (K, 2) of a solid of revolution.

    Edges on the axis (r = 0 at both ends) are not surfaces of the solid: they
    count for the inside test but not for the distance. Arrays of any (common) shape.
    ``engine="reference"``: :func:`_sd_polygon_numpy`; else compiled, one loop per point.
    """
    if engine == "reference":
        return _sd_polygon_numpy(r, z, poly)
    r, z = np.broadcast_arrays(np.asarray(r, float), np.asarray(z, float))
    out = _sd_polygon_flat(np.ascontiguousarray(r).ravel(), np.ascontiguousarray(z).ravel(),
                           np.ascontiguousarray(poly, dtype=float))
    return out.reshape(r.shape)


def _sd_polygon_numpy(r, z, poly):
    """:func:`_sd_polygon` in NumPy, one pass per polygon edge: the distance to the nearest
    edge, negative inside by the crossing number of a ray toward +r."""
    r, z = np.broadcast_arrays(np.asarray(r, float), np.asarray(z, float))
    best = None
    inside = np.zeros(r.shape, bool)
    k = len(poly)
    for i in range(k):
        (ar, az), (br, bz) = poly[i], poly[(i + 1) % k]
        er, ez = br - ar, bz - az
        if ar != 0.0 or br != 0.0:                     # not an edge on the axis
            wr, wz = r - ar, z - az
            t = np.clip((wr * er + wz * ez) / (er * er + ez * ez), 0.0, 1.0)
            d2 = (wr - t * er) ** 2 + (wz - t * ez) ** 2
            best = d2 if best is None else np.minimum(best, d2)
        if ez != 0.0:
            inside ^= ((az <= z) != (bz <= z)) & (r < ar + (z - az) * er / ez)
    return np.where(inside, -np.sqrt(best), np.sqrt(best))


@njit(cache=True, nogil=True)
def _sd_polygon_flat(r, z, poly):  # pragma: no cover (compiled)
    """:func:`_sd_polygon` of 1-D arrays r, z (N,): :func:`dgmp.fast.collide.profile_sd` per point."""
    n = r.shape[0]
    flat = poly.ravel()
    out = np.empty(n)
    for m in range(n):
        out[m] = profile_sd(r[m], z[m], flat, 0, flat.shape[0])
    return out


class Primitive:
    """One obstacle primitive with an exact (or lower-bound) signed distance.

    Parameters
    ----------
    kind : str
        ``"halfspace"`` (z above ``z``), ``"box"`` (``center``, ``half``,
        ``rot``), ``"sphere"`` (``center``, ``radius``), ``"capsule"``
        (``a``, ``b``, ``radius``), ``"cylinder"`` (``center``, ``rot``,
        ``radius``, ``half_height``; axis = local z), ``"revolved"``
        (``origin``, ``rot``, ``profile`` (K, 2) in (r, z)) or ``"hull"``
        (``normals`` (F, 3), ``offsets`` (F,)).
    frame : str
        Frame of the parameters: ``"world"``, ``"torso"`` or ``"RBicep"``.
    name : str
        Scene object or robot link the primitive belongs to (``"table"``,
        ``"bowl"``, ``"base_link"``, ``"head"``, ...).
    pad : float
        Growth of the shape, metres: :meth:`sd` is the shape's signed distance minus ``pad``.
    engine : str
        ``"fast"`` or ``"reference"``: how a ``"revolved"`` shape's profile distance is
        computed (:func:`_sd_polygon`); the other kinds are NumPy either way.
    **params
        Shape parameters, metres.
    """

    def __init__(self, kind: str, frame: str, name: str, pad: float = 0.0,
                 engine: str = "fast", **params):
        self.kind, self.frame, self.name = kind, frame, name
        self.pad = float(pad)
        self.engine = check_engine(engine)
        self.p = {k: np.asarray(v, float) for k, v in params.items()}
        rot = self.p.get("rot")
        if rot is not None and np.allclose(rot, np.eye(3)):
            self.p["rot"] = None
        # Bounding sphere used to skip the (costlier) exact test of revolved shapes.
        self.bsphere = None
        if kind == "revolved":
            prof = self.p["profile"]
            h = prof[:, 1].max()
            axis = (np.eye(3) if self.p["rot"] is None else self.p["rot"])[:, 2]
            self.bsphere = (self.p["origin"] + axis * h / 2,
                            float(np.sqrt(prof[:, 0].max() ** 2 + (h / 2) ** 2)))

    @classmethod
    def from_shape(cls, shape, frame: str, name: str) -> "Primitive":
        """From a :mod:`dgmp.world.robot` Sphere, Capsule or Box in ``frame``."""
        if isinstance(shape, robot.Sphere):
            return cls("sphere", frame, name, center=shape.center, radius=shape.radius)
        if isinstance(shape, robot.Capsule):
            return cls("capsule", frame, name, a=shape.a, b=shape.b, radius=shape.radius)
        return cls("box", frame, name, center=shape.center, half=shape.half_extents,
                   rot=shape.rotation)

    def sd(self, P: np.ndarray) -> np.ndarray:
        """Signed distance of points to the primitive (grown by ``pad``).

        Parameters
        ----------
        P : ndarray, shape (..., 3)
            Points in the primitive's frame, metres.

        Returns
        -------
        ndarray, shape (...)
            Metres, negative inside (a lower bound for ``"hull"``); ``pad`` lower than the
            shape's own signed distance (the shape grown by ``pad``, its corners rounded).
        """
        d = self._sd(P)
        return d - self.pad if self.pad else d

    def _sd(self, P: np.ndarray) -> np.ndarray:
        """:meth:`sd` without the pad."""
        p, k = self.p, self.kind
        if k == "halfspace":
            return P[..., 2] - p["z"]
        if k == "sphere":
            x, y, z = _local(P, p["center"], None)
            return _norm3(x, y, z) - p["radius"]
        if k == "capsule":
            return _sd_segment(P[..., 0], P[..., 1], P[..., 2], p["a"], p["b"]) - p["radius"]
        if k == "box":
            return _sd_box(*_local(P, p["center"], p["rot"]), p["half"])
        if k == "cylinder":
            x, y, z = _local(P, p["center"], p["rot"])
            return _sd_rect(np.sqrt(x * x + y * y) - p["radius"], np.abs(z) - p["half_height"])
        if k == "revolved":
            x, y, z = _local(P, p["origin"], p["rot"])
            return _sd_polygon(np.sqrt(x * x + y * y), z, p["profile"], self.engine)
        if k == "hull":
            return np.max(P @ p["normals"].T - p["offsets"], axis=-1)
        raise ValueError(f"kind: unknown primitive kind {k!r}")

    def bound(self, P: np.ndarray) -> np.ndarray:
        """A cheap lower bound of :meth:`sd` (exact except for revolved shapes far away)."""
        if self.bsphere is None:
            return self.sd(P)
        c, r = self.bsphere
        x, y, z = _local(P, c, None)
        outer = _norm3(x, y, z) - r - self.pad
        near = outer < 0.05
        if not np.any(near):
            return outer
        out = outer.copy()
        out[near] = self.sd(P[near])
        return out


def _min_sd(prims: list, P: np.ndarray, exact: bool = True) -> np.ndarray:
    """Smallest signed distance of points P (..., 3) over ``prims``."""
    out = None
    for prim in prims:
        d = prim.sd(P) if exact else prim.bound(P)
        out = d if out is None else np.minimum(out, d)
    return out


class DistanceGrid:
    """Exact signed distances of a set of primitives sampled on a regular grid.

    Parameters
    ----------
    prims : list of Primitive
        Primitives, all in one frame.
    lo, hi : array_like, shape (3,)
        Grid corners, metres.
    step : float
        Node spacing, metres.

    Notes
    -----
    :meth:`bound` returns sd(v) - |p - v| for the node v nearest to p (clamped
    to the grid), a lower bound of the true signed distance because signed
    distance functions are 1-Lipschitz.
    """

    def __init__(self, prims: list, lo, hi, step: float = 0.01):
        self.prims = list(prims)
        self.lo = np.asarray(lo, float)
        self.step = float(step)
        self.shape = np.ceil((np.asarray(hi, float) - self.lo) / step).astype(int) + 1
        axes = [self.lo[i] + step * np.arange(self.shape[i]) for i in range(3)]
        values = np.empty(tuple(self.shape), np.float32)
        yy, zz = np.meshgrid(axes[1], axes[2], indexing="ij")
        for i, x in enumerate(axes[0]):
            pts = np.stack([np.full_like(yy, x), yy, zz], axis=-1)
            values[i] = _min_sd(self.prims, pts)
        # float32 rounding: subtract a micrometre so the stored values stay lower bounds.
        self.values = (values.ravel() - np.float32(1e-6)).astype(np.float32)
        self._strides = np.array([self.shape[1] * self.shape[2], self.shape[2], 1])
        self._hi_index = self.shape - 1
        self._factory = None              # (function, args) that rebuilds it from a cache

    def __reduce__(self):
        # Cached grids pickle as their recipe (a few bytes) and are rebuilt, once per process, on load.
        if self._factory is not None:
            return self._factory
        return super().__reduce__()

    def bound(self, P: np.ndarray) -> np.ndarray:
        """Lower bound (...,) of the signed distance at points P (..., 3)."""
        f = (P - self.lo) / self.step
        i = np.clip(np.rint(f), 0, self._hi_index)
        d = (f - i) * self.step
        flat = (i @ self._strides).astype(np.intp)
        return self.values[flat] - np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2)

    def exact(self, P: np.ndarray) -> np.ndarray:
        """Exact signed distance at points P (..., 3): the minimum over the primitives."""
        return _min_sd(self.prims, P)


# Grid extents: everywhere a sphere of the right arm or tool can be.
_WORLD_BOX = ((-0.40, -0.60, -0.02), (0.70, 0.45, 0.72))
_TORSO_BOX = ((-0.40, -0.55, -0.40), (0.45, 0.35, 0.45))


def _static_primitives(table, chair: tuple | None, with_table: bool = True) -> list:
    """The floor, the table's boxes (optional) and the chair (its position and quaternion as one
    tuple, or None), world frame."""
    prims = [Primitive("halfspace", "world", "floor", z=0.0)]
    if with_table:
        prims += table_primitives(table)
    if chair is not None:
        prims.append(chair_primitive(np.array(chair[:3]), np.array(chair[3:])))
    return prims


@functools.lru_cache(maxsize=8)
def _static_grid(table, chair: tuple, with_table: bool, step: float) -> DistanceGrid:
    """Cached world grid of floor, table (optional), chair and the robot's legs."""
    prims = _static_primitives(table, chair, with_table)
    prims += [Primitive.from_shape(s, "world", "base_link")
              for s in robot.link_shapes()["base_link"]]
    grid = DistanceGrid(prims, *_WORLD_BOX, step=step)
    grid._factory = (_static_grid, (table, chair, with_table, step))
    return grid


@functools.lru_cache(maxsize=2)
def _torso_grid(step: float) -> DistanceGrid:
    """Cached torso-frame grid of the torso, shoulders, head and left arm."""
    shapes = robot.link_shapes()
    prims = [Primitive.from_shape(s, "torso", link) for link in ("torso", "head", "LArm")
             for s in shapes[link]]
    grid = DistanceGrid(prims, *_TORSO_BOX, step=step)
    grid._factory = (_torso_grid, (step,))
    return grid


def tool_cache(fn):
    """``functools.lru_cache`` for a function of a tool and hashable arguments, keyed by the
    tool's name for the tools of :data:`dgmp.world.robot.TOOLS`; any other Tool is computed afresh."""
    cached = functools.lru_cache(maxsize=8)(lambda name, *args: fn(robot.TOOLS[name], *args))

    @functools.wraps(fn)
    def wrapper(tool, *args):
        if robot.TOOLS.get(tool.name) is tool:
            return cached(tool.name, *args)
        return fn(tool, *args)
    return wrapper


@tool_cache
def _hip_spheres(tool: robot.Tool, overshoot: float, hip_samples: int) -> tuple:
    """Cached spheres of the torso, head and left arm (those the tool's arm is checked
    against) at ``hip_samples`` hip angles over the joint's range.

    Returns
    -------
    hip : ndarray, shape (H,)
        The hip angles, radians.
    centres : ndarray, shape (H, S, 3)
        Sphere centres in the world frame at each, metres.
    radii : ndarray, shape (S,)
    speed : float
        The fastest any centre moves with the hip, metres per radian.
    """
    spheres = robot.collision_spheres(tool, overshoot)
    links = [l for l in ("torso", "head", "LArm") if l in robot.env_links(tool)["other"]]
    tc = np.vstack([spheres[l][0] for l in links])
    tr = np.concatenate([spheres[l][1] for l in links])
    hip = np.linspace(robot.LOWER[0], robot.UPPER[0], hip_samples)
    Qh = np.zeros((hip_samples, 6))
    Qh[:, 0] = hip
    Ct, pt = robot.chain_columns(Qh, np.eye(3))[robot.LINK_NAMES.index("torso")]
    centres = np.ascontiguousarray(np.einsum("jin,sj->nsi", Ct, tc) + pt.T[:, None, :])
    rel = tc + [0.0, 0.0, robot.HIP_TO_TORSO]          # sphere centres relative to the hip
    speed = float(np.max(np.hypot(rel[:, 0], rel[:, 2])))
    for a in (hip, centres, tr):
        a.setflags(write=False)
    return hip, centres, tr, speed


def _sphere_clearance(centres: np.ndarray, radii: np.ndarray, prims: list, start: np.ndarray,
                      engine: str) -> np.ndarray:
    """min(start, min over spheres s and primitives i of ``sd_i(centre_s) - radius_s``), (H,),
    for sphere centres (H, S, 3) in the primitives' frame and radii (S,), metres: compiled
    (:func:`dgmp.fast.collide.sphere_clearance`) or, for ``engine="reference"``, in NumPy."""
    if engine != "reference":
        return fastcollide.sphere_clearance(centres, radii, *fastcollide.pack_prims(prims), start)
    if not prims:
        return np.array(start, dtype=float)
    return np.minimum(start, (_min_sd(prims, centres) - radii).min(axis=1))


@tool_cache
def _static_hip_table(tool: robot.Tool, overshoot: float, hip_samples: int, table,
                      chair: tuple | None, engine: str = "fast") -> np.ndarray:
    """Cached clearance (H,) of the spheres of :func:`_hip_spheres` from the floor, the table
    (when the tool's arm is checked against it) and the chair, metres."""
    prims = _static_primitives(table, chair, "torso" in robot.env_links(tool)["table"])
    _, centres, radii, _ = _hip_spheres(tool, overshoot, hip_samples)
    out = _sphere_clearance(centres, radii, prims, np.full(hip_samples, np.inf), engine)
    out.setflags(write=False)
    return out


def table_primitives(table) -> list:
    """The table's boxes (top and legs) as world-frame primitives."""
    return [Primitive("box", "world", "table", center=c, half=h, rot=np.eye(3))
            for c, h in table.boxes()]


def chair_primitive(position: np.ndarray, quaternion: np.ndarray) -> Primitive:
    """The chair at a pose (metres, xyzw quaternion) as a world-frame primitive."""
    from dgmp.world.scene import quat_to_matrix

    R = quat_to_matrix(quaternion)
    height = position[2]
    half = np.array([CHAIR_HALF_EXTENTS[0], CHAIR_HALF_EXTENTS[1], height / 2])
    return Primitive("box", "world", "chair", center=position + R @ [0.0, 0.0, -height / 2],
                     half=half, rot=R)


@tool_cache
def _arm_geometry(tool: robot.Tool, overshoot: float) -> dict:
    """Cached robot geometry of a checker: ``spheres`` (:func:`dgmp.world.robot.collision_spheres`),
    the head and left-arm primitives in the torso frame (``bicep_body``), the upper arm's in its
    own frame (``bicep_prim``), and ``chunks``: per arm link, its spheres split into groups of
    small bounding spheres, (centres (S, 3), radii (S,), bounding centre (3,), radius)."""
    spheres = robot.collision_spheres(tool, overshoot)
    shapes = robot.link_shapes(tool)
    chunks = {}
    for link in ("RBicep", "RForeArm", "r_wrist", "tool"):
        centers, radii = spheres[link]
        chunks[link] = [(centers[c], radii[c], *bounding_sphere(centers[c], radii[c]))
                        for c in _split(centers, 0.03)]
    return {"spheres": spheres,
            "bicep_body": [Primitive.from_shape(s, "torso", l) for l in ("head", "LArm")
                           for s in shapes[l]],
            "bicep_prim": [Primitive.from_shape(s, "RBicep", "RBicep") for s in shapes["RBicep"]],
            "chunks": chunks}


def _split(centers: np.ndarray, max_radius: float) -> list[np.ndarray]:
    """Split a link's spheres into chunks along their main axis (small bounding spheres)."""
    if len(centers) == 1:
        return [np.arange(1)]
    c = centers - centers.mean(axis=0)
    axis = np.linalg.svd(c, full_matrices=False)[2][0]
    s = c @ axis
    k = max(1, int(np.ceil((s.max() - s.min()) / (2 * max_radius))))
    return [chunk for chunk in np.array_split(np.argsort(s), k) if len(chunk)]


def bounding_sphere(centers: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, float]:
    """A sphere containing all given spheres: centre of their box, enclosing radius."""
    mid = 0.5 * ((centers - radii[:, None]).min(axis=0) + (centers + radii[:, None]).max(axis=0))
    return mid, float(np.max(np.linalg.norm(centers - mid, axis=1) + radii))


class _Test:
    """One group-against-obstacles test: a grid or a list of exact primitives in one frame."""

    def __init__(self, frame: str, grid: DistanceGrid | None = None, prims: list | None = None):
        self.frame, self.grid, self.prims = frame, grid, prims

    def coarse(self, P: np.ndarray) -> np.ndarray:
        if self.grid is not None:
            return self.grid.bound(P)
        return _min_sd(self.prims, P, exact=False)

    def fine(self, P: np.ndarray, radii: np.ndarray, threshold: float) -> np.ndarray:
        """Per-configuration minimum over spheres (P: (M, S, 3)) of sd - radius."""
        if self.grid is None:
            return (_min_sd(self.prims, P) - radii).min(axis=1)
        d = self.grid.bound(P) - radii
        flagged = d < threshold
        if np.any(flagged):
            d[flagged] = self.grid.exact(P[flagged]) - np.broadcast_to(radii, d.shape)[flagged]
        return d.min(axis=1)


def frame_tables(mount: np.ndarray) -> tuple:
    """The arguments of :func:`dgmp.fast.collide.link_frames` after the sines and cosines, for
    a tool mount rotation (3, 3)."""
    parent, origin, joint, plane = robot.frame_chain()
    links = np.array([robot.LINK_NAMES.index(n) for n in fastcollide.LINKS], dtype=np.int64)
    frames = np.array([-1] + [robot.LINK_NAMES.index(n) for n in fastcollide.FRAMES[1:]],
                      dtype=np.int64)
    return parent, origin, joint, plane, np.ascontiguousarray(mount, dtype=float), links, frames


class Checker:
    """Batched, conservative collision checking for one scene and tool.

    Parameters
    ----------
    scene : Scene
        The scene (table, chair, bowl, cup, obstacles).
    tool : str, optional
        ``"spoon"`` or ``"towel"``; default the task's tool.
    margin : float
        Safety margin, metres: a configuration is in collision when a lower
        bound of a counted distance is below it.
    overshoot : float
        How far the covering spheres may extend past a capsule, metres.
    grid_step : float
        Spacing of the precomputed distance grids, metres.
    hip_samples : int
        Number of hip angles of the torso-group clearance table.
    obstacle_pad : float
        Extra clearance from the novel obstacles (``scene.obstacles``), metres: each is grown
        by this (its signed distance lowered; default 0). For searches that should keep clear
        of them, such as the guide repair of :mod:`dgmp.planning.repair`.
    towel_depth : float, optional
        The towel-table rule (table cleaning; only for a tool that touches the table, the
        towel).  ``None`` (default): the towel is not checked against the table at all, as in
        :mod:`dgmp.world.sim`.  A depth d >= 0, metres: the towel may rest on the table top and be
        pressed into it by up to d, and a configuration whose towel sphere reaches more than d
        below the top (over the slab) is in collision; the arm and hand are checked against the
        table as always.  Implemented as the slab with its top lowered by d + margin + the
        covering spheres' overshoot, checked against the tool's spheres.
    engine : str
        ``"fast"`` (default): the compiled bounds of :mod:`dgmp.fast.collide`;
        ``"reference"``: the NumPy steps of this module only (module docstring, "Engines").

    Notes
    -----
    All methods take a batch (N, 6) or a single configuration (6,) and return
    arrays with the batch axis.
    """

    def __init__(self, scene: Scene, tool: str | None = None, margin: float = 1e-3,
                 overshoot: float = 1e-3, grid_step: float = 0.01, hip_samples: int = 2048,
                 towel_depth: float | None = None, obstacle_pad: float = 0.0,
                 engine: str = "fast"):
        if not (np.isfinite(obstacle_pad) and obstacle_pad >= 0):
            raise ValueError(f"obstacle_pad: expected a finite number >= 0, got {obstacle_pad!r}")
        self.engine = check_engine(engine)
        self._options = dict(tool=tool, margin=margin, overshoot=overshoot, grid_step=grid_step,
                             hip_samples=hip_samples, towel_depth=towel_depth, engine=engine)
        self.obstacle_pad = float(obstacle_pad)
        self.scene = scene
        self.tool = robot.get_tool(TASK_TOOL[scene.task] if tool is None else tool)
        self.margin = float(margin)
        self.overshoot = float(overshoot)
        arm = _arm_geometry(self.tool, self.overshoot)
        self.towel_depth = None if towel_depth is None else float(towel_depth)
        self.towel_prims = []            # the lowered slab of the towel-table rule
        if self.towel_depth is not None:
            if not self.tool.touches_table:
                raise ValueError(f"towel_depth: only for a tool that touches the table, "
                                 f"not {self.tool.name!r}")
            if not (np.isfinite(self.towel_depth) and self.towel_depth >= 0):
                raise ValueError(f"towel_depth: expected a finite number >= 0, got {towel_depth!r}")
            extra = float(np.max(arm["spheres"]["tool"][1]) - min(s.radius for s in self.tool.shapes))
            self.towel_prims = [_pressed_slab(scene.table, self.towel_depth + self.margin + extra)]

        # Scene primitives (world frame).
        chair = scene.landmarks.get("chair")
        chair_key = None if chair is None else tuple(np.r_[chair.position, chair.quaternion])
        self.static_prims = _static_primitives(scene.table, chair_key)
        self.compact_prims = []
        for vessel, pose in scene.vessels():
            self.compact_prims.append(Primitive("revolved", "world", vessel.name,
                                                engine=engine, origin=pose.position,
                                                rot=pose.rotation, profile=vessel.profile))
        for ob in scene.obstacles:
            self.compact_prims.append(obstacle_primitive(ob, self.obstacle_pad))

        # Torso, head and left arm: clearance table over the hip angle.
        # (floor, table and chair cached: _static_hip_table)
        self._hip_grid, pts, tr, self._hip_speed = _hip_spheres(self.tool, self.overshoot,
                                                                hip_samples)
        static = _static_hip_table(self.tool, self.overshoot, hip_samples, scene.table,
                                   chair_key, engine)
        self._hip_table = _sphere_clearance(pts, tr, self.compact_prims, static, engine)
        self._hip_step = self._hip_grid[1] - self._hip_grid[0]

        # Right-arm and tool groups, each with its tests.
        world_grid = _static_grid(scene.table, chair_key, True, grid_step)
        towel_grid = (_static_grid(scene.table, chair_key, False, grid_step)
                      if self.tool.touches_table else world_grid)
        torso_grid = _torso_grid(grid_step)
        bicep_body, bicep_prim = arm["bicep_body"], arm["bicep_prim"]
        self.groups = []
        for link in ("RBicep", "RForeArm", "r_wrist", "tool"):
            tests = [_Test("world", grid=towel_grid if link == "tool" else world_grid)]
            if self.compact_prims:
                tests.append(_Test("world", prims=self.compact_prims))
            if link == "RBicep":
                tests.append(_Test("torso", prims=bicep_body))
            else:
                tests.append(_Test("torso", grid=torso_grid))
            if link == "tool":
                tests.append(_Test("RBicep", prims=bicep_prim))
                if self.towel_prims:
                    tests.append(_Test("world", prims=self.towel_prims))
            for centers, radii, mid, rad in arm["chunks"][link]:
                self.groups.append({"link": link, "centers": centers, "radii": radii,
                                    "mid": mid, "rad": rad, "tests": tests})

    # -- kinematics ------------------------------------------------------
    def _poses(self, Q: np.ndarray) -> dict:
        """(C (3, 3, N), p (3, N)) of the arm links in the world, torso and RBicep frames."""
        cols = robot.chain_columns(Q, self.tool.mount)
        world = {name: cols[robot.LINK_NAMES.index(name)]
                 for name in ("torso", "RBicep", "RForeArm", "r_wrist", "tool")}
        out = {}
        for link in ("RBicep", "RForeArm", "r_wrist", "tool"):
            out[(link, "world")] = world[link]
            for frame in ("torso", "RBicep"):
                if frame == "RBicep" and link != "tool":
                    continue
                Cf, pf = world[frame]
                C, p = world[link]
                Crel = np.einsum("ian,jan->jin", Cf, C)        # Crel[j][i] = C_f[i] . C[j]
                prel = np.einsum("ian,an->in", Cf, p - pf)
                out[(link, frame)] = (Crel, prel)
        return out

    def __getstate__(self):
        state = self.__dict__.copy()
        state.pop("_packed", None)     # the compiled tables: rebuilt on first use
        return state

    # -- core ------------------------------------------------------------
    def _bounds(self, Q, threshold: float, stop_at_hit: bool) -> np.ndarray:
        """Lower bounds (N,) of the smallest counted distance; refined below ``threshold``.

        The compiled loop of :func:`dgmp.fast.collide.bounds` over :meth:`_bounds_numpy`'s
        steps (the same formulas; the link frames of :func:`dgmp.fast.collide.link_frames`, as
        :meth:`_poses` computes them); :meth:`_bounds_numpy` itself for the reference engine."""
        if self.engine == "reference":
            return self._bounds_numpy(Q, threshold, stop_at_hit)
        Q = robot.as_batch(Q)
        packed = self.__dict__.get("_packed")
        if packed is None:
            packed = self._packed = (frame_tables(self.tool.mount),
                                     fastcollide.pack(self))
        poses = fastcollide.link_frames(np.cos(Q), np.sin(Q), *packed[0])
        return fastcollide.bounds(poses, np.ascontiguousarray(Q[:, 0], dtype=float),
                                  float(threshold), bool(stop_at_hit), self._hip_table,
                                  float(self._hip_grid[0]), float(self._hip_step),
                                  float(self._hip_speed), *packed[1])

    def _bounds_numpy(self, Q, threshold: float, stop_at_hit: bool) -> np.ndarray:
        """:meth:`_bounds` in NumPy steps over the groups (the reference of the compiled loop)."""
        Q = robot.as_batch(Q)
        # Torso group: table lookup over the hip angle.
        f = (Q[:, 0] - self._hip_grid[0]) / self._hip_step
        k = np.clip(np.rint(f), 0, len(self._hip_grid) - 1).astype(np.intp)
        best = self._hip_table[k] - self._hip_speed * np.abs(f - k) * self._hip_step
        alive = best >= threshold
        poses = self._poses(Q)
        for grp in self.groups:
            for test in grp["tests"]:
                if stop_at_hit:
                    live = np.flatnonzero(alive)
                    if len(live) == 0:
                        return best
                else:
                    live = None
                C, p = poses[(grp["link"], test.frame)]
                if live is not None and len(live) < len(Q):
                    C, p = C[:, :, live], p[:, live]
                m = grp["mid"]
                mid = (p + C[0] * m[0] + C[1] * m[1] + C[2] * m[2]).T
                coarse = test.coarse(mid) - grp["rad"]
                near = coarse < threshold
                rows = np.arange(len(coarse)) if live is None else live
                far = ~near
                best[rows[far]] = np.minimum(best[rows[far]], coarse[far])
                sel = np.flatnonzero(near)
                if len(sel) == 0:
                    continue
                Cs = C[:, :, sel]
                pts = np.einsum("jim,sj->msi", Cs, grp["centers"]) + p[:, sel].T[:, None, :]
                d = test.fine(pts, grp["radii"], threshold)
                idx = rows[sel]
                best[idx] = np.minimum(best[idx], d)
                if stop_at_hit:
                    alive[idx[d < threshold]] = False
        return best

    # -- public API ------------------------------------------------------
    def with_obstacle_pad(self, pad: float) -> "Checker":
        """A checker of the same scene and settings whose obstacles are grown by ``pad`` metres."""
        if pad == self.obstacle_pad:
            return self
        return Checker(self.scene, obstacle_pad=pad, **self._options)

    def in_collision(self, Q) -> np.ndarray:
        """Conservative collision test.

        Parameters
        ----------
        Q : array_like, shape (N, 6) or (6,)
            Joint angles, radians.

        Returns
        -------
        ndarray of bool, shape (N,)
            True when some counted distance may be below ``margin``.
        """
        return self._bounds(Q, self.margin, stop_at_hit=True) < self.margin

    def clearance(self, Q, cap: float = 0.05) -> np.ndarray:
        """Lower bound of the distance to the nearest counted contact.

        Parameters
        ----------
        Q : array_like, shape (N, 6) or (6,)
            Joint angles, radians.
        cap : float
            Bounds are refined only below ``cap`` and the result is clipped at
            ``cap``, metres.

        Returns
        -------
        ndarray, shape (N,)
            Metres.  Where PyBullet's shapes do not touch, never above their
            distance; negative values mean overlap (their size is not a
            penetration depth).
        """
        return np.minimum(self._bounds(Q, cap, stop_at_hit=False), cap)

    def edge_free(self, Qa, Qb, step: float = 0.02, ends: bool = True) -> np.ndarray:
        """Whether straight C-space segments are free, checked at resolution ``step``.

        Every edge is sampled at its end points and at evenly spaced points
        such that no joint moves more than ``step`` between samples; all
        samples of all edges are checked in one batch.

        Parameters
        ----------
        Qa, Qb : array_like, shape (M, 6) or (6,)
            Segment end points, radians.
        step : float
            Largest joint change between checked samples, radians.
        ends : bool
            Check the end points too (default). False for end points already known to be
            free (a planner's nodes): only the samples between them are checked, and a
            segment shorter than ``step`` in every joint has none.

        Returns
        -------
        ndarray of bool, shape (M,)
        """
        Qa, Qb = robot.as_batch(Qa), robot.as_batch(Qb)
        if Qa.shape != Qb.shape:
            raise ValueError(f"Qb: expected shape {Qa.shape} like Qa, got {Qb.shape}")
        if not step > 0:
            raise ValueError(f"step: expected a positive number, got {step}")
        m = len(Qa)
        if m == 0:
            return np.zeros(0, bool)
        segments = np.maximum(np.ceil(np.abs(Qb - Qa).max(axis=1) / step).astype(int), 1)
        first = 0 if ends else 1                          # samples first .. segments - first
        counts = segments + 1 - 2 * first
        edge = np.repeat(np.arange(m), counts)
        if edge.size == 0:
            return np.ones(m, bool)
        starts = np.cumsum(counts) - counts
        t = (np.arange(counts.sum()) - starts[edge] + first) / segments[edge]
        pts = Qa[edge] + t[:, None] * (Qb - Qa)[edge]
        hit = self.in_collision(pts)
        return np.bincount(edge[hit], minlength=m) == 0

    def reference_clearance(self, Q) -> np.ndarray:
        """Brute-force minimum over every counted sphere-primitive pair (no grids, tables or pruning).

        Slow; for tests of the accelerated paths.

        Parameters
        ----------
        Q : array_like, shape (N, 6) or (6,)

        Returns
        -------
        ndarray, shape (N,)
            Metres.
        """
        Q = robot.as_batch(Q)
        spheres = robot.collision_spheres(self.tool, self.overshoot)
        shapes = robot.link_shapes(self.tool)
        env = robot.env_links(self.tool)
        kin = robot.fk(Q, self.tool).frames
        frame_of = {"torso": "torso", "head": "torso", "LArm": "torso", "RBicep": "RBicep",
                    "RForeArm": "RForeArm", "r_wrist": "r_wrist", "tool": "tool"}
        body = {"base_link": [Primitive.from_shape(s, "world", "base_link") for s in shapes["base_link"]]}
        for l in ("torso", "head", "LArm"):
            body[l] = [Primitive.from_shape(s, "torso", l) for s in shapes[l]]
        body["RBicep"] = [Primitive.from_shape(s, "RBicep", "RBicep") for s in shapes["RBicep"]]
        best = np.full(len(Q), np.inf)
        for link, (centers, radii) in spheres.items():
            T = kin[:, robot.LINK_NAMES.index(frame_of[link])]
            P = np.einsum("nij,sj->nsi", T[:, :3, :3], centers) + T[:, None, :3, 3]
            for prim in self.static_prims + self.compact_prims:
                ok = env["table"] if prim.name == "table" else env["other"]
                if link in ok:
                    best = np.minimum(best, (prim.sd(P) - radii).min(axis=1))
            if link == "tool":
                for prim in self.towel_prims:
                    best = np.minimum(best, (prim.sd(P) - radii).min(axis=1))
            for a, b in robot.SELF_PAIRS:
                if a != link:
                    continue
                for prim in body[b]:
                    if prim.frame == "world":
                        L = P
                    else:
                        F = kin[:, robot.LINK_NAMES.index(prim.frame)]
                        L = np.einsum("nji,nsj->nsi", F[:, :3, :3], P - F[:, None, :3, 3])
                    best = np.minimum(best, (prim.sd(L) - radii).min(axis=1))
        return best


def obstacle_primitive(ob, pad: float = 0.0) -> Primitive:
    """The world-frame primitive of a scene obstacle (convex hull planes for meshes), grown by
    ``pad`` metres."""
    R, c = ob.pose.rotation, ob.pose.position
    if ob.shape == "cylinder":
        return Primitive("cylinder", "world", ob.name, pad, center=c, rot=R,
                         radius=ob.size["radius"], half_height=ob.size["height"] / 2)
    if ob.shape == "sphere":
        return Primitive("sphere", "world", ob.name, pad, center=c, radius=ob.size["radius"])
    if ob.shape == "box":
        return Primitive("box", "world", ob.name, pad, center=c,
                         half=np.asarray(ob.size["extents"]) / 2, rot=R)
    from dgmp.world.scene import obstacle_mesh

    hull = obstacle_mesh(ob).convex_hull
    normals = hull.face_normals @ R.T
    offsets = np.einsum("fi,fi->f", hull.triangles[:, 0] @ R.T + c, normals)
    return Primitive("hull", "world", ob.name, pad, normals=normals, offsets=offsets)


def _pressed_slab(table, lower: float) -> Primitive:
    """The table slab with its top lowered by ``lower`` metres (the towel-table rule of Checker)."""
    (center, half) = table.boxes()[0]
    if not lower < 2 * half[2]:
        raise ValueError(f"towel_depth: {lower:.4f} m is not less than the slab's thickness "
                         f"{2 * half[2]:.4f} m")
    return Primitive("box", "world", "table", center=center - [0.0, 0.0, lower / 2],
                     half=half - [0.0, 0.0, lower / 2], rot=np.eye(3))
