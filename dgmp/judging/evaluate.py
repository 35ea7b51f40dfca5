"""Success and feasibility of a plan in a scene (Sec. 4, the sugar experiment).

The paper judges every executed plan on the real Nao: "A test case was considered *successful*
if the robot (1) scoops sugar from the bowl and transfers it to the cup without spilling on the
table or obstacle, and (2) does not contact the obstacle, bowl, or cup. We considered a test
case to be *feasible* if it was possible for the robot to successfully accomplish the task given
its kinematic constraints."  Here the real robot is the PyBullet world of :mod:`dgmp.world.sim`:

:func:`evaluate`
    executes a timed joint trajectory (``t`` seconds, ``q`` radians, e.g. from
    :func:`dgmp.planning.timed_trajectory` or a ``PLAN.csv``): the contact check below, the scoop
    rule below, and the sugar-grain simulation :func:`dgmp.judging.sugar.simulate_sugar` from the
    moment the plan's own scoop fills the spoon.  It returns the fields of a ``RESULTS.csv`` row
    (DESIGN.md) except ``feasible``, plus the details.
:func:`contact_report`
    the contact part: every configuration of the trajectory, densified so that no joint moves more
    than :data:`CHECK_STEP` between checked configurations, is queried in PyBullet
    (``getClosestPoints``) against the table (except for the towel, which wipes it), floor, chair,
    bowl, cup, obstacles and the robot's own body (the link pairs of :mod:`dgmp.world.robot`); a
    negative signed distance is a contact.  The one contact allowed is the spoon touching the
    *inside* of the bowl *under the sugar's surface* while it scoops (the paper forbids contact with
    the bowl; a spoon pushed through the sugar to the bowl's floor scrapes it), down to
    :data:`SCRAPE_DEPTH`.  The minimum clearance is the smallest signed distance, capped at
    :data:`CLEARANCE_CAP` (the sign says contact; an allowed scrape counts as 0).  The queries
    whose answers provably cannot change the result are skipped (lower bounds of their
    distances show it); the result is that of making every query.
:func:`feasibility`
    the criterion that does not depend on the planner being judged (see its docstring).

The scoop
---------
The bowl holds a bed of sugar whose flat surface is :data:`SUGAR_BED_HEIGHT` above the bowl's base
(the bowl filled to 5 mm below its rim).  The bed is not simulated grain by grain (a bed of 3 mm
grains runs hundreds of times slower than real time); the rule is geometric
(:func:`scoop_exit_index`): the spoon is *in the sugar* while the deepest point of its bowl is below
the surface inside the bowl, and the scoop is made when the spoon then *leaves the bed* (its whole
bowl above the surface) with its opening facing upward.  At that moment the spoon is filled with a
settled level teaspoonful (the saved fill state of :mod:`dgmp.world.sim`) and the grain simulation
takes over: grains that do not fit a tilted spoon fall back into the bowl, which is not a spill.  A
spoon that never enters the sugar, or leaves it facing down, has scooped nothing: status
``no_scoop``.  The rule is the same for every trajectory, whoever planned it; no method is given
sugar at a fixed time.

Success
-------
All thresholds are here and every page that quotes one reads it from here:

* no contact except the allowed scrape (status ``collision: <objects>``);
* the spoon scooped (``no_scoop``);
* at most :data:`SPILLED_MAX_GRAINS` grains come to rest outside the cup, the spoon and the
  bowl, i.e. on the table, the floor, the chair, an obstacle, the robot or the cup's outside
  (``spilled``);
* at least :data:`DELIVERED_MIN` of the teaspoonful ends in the cup (``not_delivered``); grains
  that fall back into the bowl are not spilled, but not delivered either.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from dgmp.learning import model as model_mod
from dgmp.planning.baselines import RRTConnectOptions, plan_rrt_connect
from dgmp.problem import PlanningProblem
from dgmp.world import robot, tasks
from dgmp.world.collision import (Checker, Primitive, bounding_sphere, chair_primitive,
                                  obstacle_primitive, table_primitives, tool_cache)
from dgmp.world.scene import BOWL, Scene

__all__ = [
    "DELIVERED_MIN", "SPILLED_MAX_GRAINS", "SUGAR_BED_HEIGHT", "CHECK_STEP", "CLEARANCE_CAP",
    "SCRAPE_DEPTH", "LEVEL_TOL", "FEASIBILITY_SAMPLES", "JUDGES", "STATUSES", "ContactReport",
    "contact_report", "densified", "spoon_in_bowl_frame", "scoop_exit_index",
    "key_slots", "plan_slots", "evaluate", "feasibility", "task_poses",
]

SUGAR_BED_HEIGHT = BOWL.height - 0.005
"""Height of the sugar's surface above the bowl's base, metres (the bowl filled to 5 mm below
its rim; its inside floor is 5 mm above the base)."""
SPILLED_MAX_GRAINS = 0
"""Success allows this many grains at rest outside the cup, the spoon and the bowl: none."""
DELIVERED_MIN = 0.8
"""Success needs at least this fraction of the teaspoonful in the cup ("transfers it to the
cup": most of the spoonful; a few grains may stay on the spoon or fall back into the bowl)."""
CHECK_STEP = 0.02
"""Largest joint change between contact-checked configurations, radians (the planner's edge step)."""
CLEARANCE_CAP = 0.02
"""Clearances are measured up to this distance, metres (PyBullet's closest-point queries get
slow beyond it); a trajectory that never comes closer reports exactly this value."""
SCRAPE_DEPTH = 0.002
"""The spoon may touch the inside of the bowl under the sugar to this depth, metres."""
LEVEL_TOL = np.radians(15.0)
"""A spoon whose opening's normal is within this angle of vertical is level, radians (the
feasibility check's level carry)."""
FEASIBILITY_SAMPLES = 20_000
"""Sample budget of each connecting search of :func:`feasibility`."""
JUDGES = ("fast", "reference", "contact")
"""``judge`` of :func:`evaluate`: the fast grain simulation, the reference one (every grain, see
:mod:`dgmp.world.sim`), or contacts and the scoop only (no grains)."""
STATUSES = ("success", "collision", "no_scoop", "spilled", "not_delivered")
"""The verdicts of :func:`evaluate` (``collision`` is followed by ``: <objects>``)."""
_INNER_WALL = BOWL.profile[int(np.argmax(BOWL.profile[:, 0])) + 1:][::-1][1:]
"""The bowl's inner wall in (r, z), from the inside floor's edge up to the rim's inner edge."""

# ---------------------------------------------------------------------------
# Contacts and clearance.

@dataclass
class ContactReport:
    """What the robot touched while executing a trajectory.

    Attributes
    ----------
    min_clearance : float
        Smallest signed distance over the counted pairs, metres, capped at ``cap``; negative
        when something was contacted (an allowed scrape of the bowl's inside counts as 0).
    collided : bool
        Whether a counted pair was in contact (signed distance < 0) at some configuration.
    contacts : dict of str to float
        Each contacted object (``"table"``, ``"floor"``, ``"chair"``, ``"bowl"``, ``"cup"``,
        an obstacle's name, ``"self"``) and the first time it was touched, seconds.
    nearest : str
        The object at the minimum clearance (``""`` if nothing came within ``cap``).
    checked : int
        Number of configurations queried.
    """

    min_clearance: float
    collided: bool
    contacts: dict = field(default_factory=dict)
    nearest: str = ""
    checked: int = 0


def densified(t, q, step: float = CHECK_STEP) -> tuple[np.ndarray, np.ndarray]:
    """A timed trajectory with configurations inserted so no joint moves more than ``step``.

    Parameters
    ----------
    t : array_like, shape (K,)
        Seconds.
    q : array_like, shape (K, 6)
        Radians.
    step : float
        Radians (default :data:`CHECK_STEP`, as the contact check and the scoop rule read it).

    Returns
    -------
    T : ndarray, shape (M,)
    Q : ndarray, shape (M, 6)
    """
    return _densify(np.asarray(t, float), robot.as_batch(q), float(step))


def _densify(t: np.ndarray, q: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Insert configurations on each straight step so no joint moves more than ``step``."""
    if len(q) < 2:
        return t, q
    n = np.maximum(np.ceil(np.abs(np.diff(q, axis=0)).max(axis=1) / step).astype(int), 1)
    k = np.repeat(np.arange(len(n)), n)
    frac = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / n[k]
    Q = np.vstack([q[k] + frac[:, None] * (q[k + 1] - q[k]), q[-1:]])
    T = np.concatenate([t[k] + frac * (t[k + 1] - t[k]), t[-1:]])
    return T, Q


def _bowl_inner_distance(r: float, z: float) -> float:
    """Distance in the (r, z) profile plane from a point to the bowl's inner surface, metres.

    The inner surface is the profile from the rim's inner edge down the wall to the floor and
    the axis: the points of :data:`dgmp.world.scene.BOWL` after the outermost rim point.
    """
    prof = BOWL.profile
    start = int(np.argmax(prof[:, 0])) + 1          # (0.062, 0.045) is the outer rim edge
    inner = prof[start:]
    best = np.inf
    for a, b in zip(inner[:-1], inner[1:]):
        ab = b - a
        s = np.clip(((r - a[0]) * ab[0] + (z - a[1]) * ab[1]) / float(ab @ ab), 0.0, 1.0)
        best = min(best, float(np.hypot(r - a[0] - s * ab[0], z - a[1] - s * ab[1])))
    return best


@dataclass(frozen=True)
class _Query:
    """One counted PyBullet query of :class:`_Queries` and what bounds its distance.

    Attributes
    ----------
    label : str
        The object it concerns (``"self"`` for a self pair).
    body : int
        PyBullet body id of the object (the robot for a self pair).
    links : set of int or None
        The robot's counted PyBullet link indices (None for a self pair).
    pair : tuple of int or None
        A self pair's two PyBullet link indices (``linkIndexA``, ``linkIndexB``).
    names : tuple of str
        The counted robot links (:data:`dgmp.world.robot.LINK_NAMES`).
    prims : list of dgmp.world.collision.Primitive
        The exact shape of what they are checked against, in ``frame`` coordinates.
    frame : str
        ``"world"``, or the robot link of a self pair's other link (``"torso"``, ``"RBicep"``).
    reach : ndarray, shape (6,)
        How far the counted links can move relative to ``frame`` per radian of each joint,
        metres (:func:`dgmp.world.robot.axis_reach`).
    """

    label: str
    body: int
    links: set | None
    pair: tuple | None
    names: tuple
    prims: list
    frame: str
    reach: np.ndarray


def _frame(link: str) -> str:
    """The frame of a robot link's shapes (:func:`dgmp.world.robot.link_shapes`)."""
    return "world" if link == "base_link" else "torso" if link in robot.FIXED_TO_TORSO else link


def _joints_moving(frame: str) -> list[int]:
    """The joints that move a robot link's frame (none for ``"world"``)."""
    parent, _, joint, _ = robot.frame_chain()
    i = robot.LINK_NAMES.index(frame) if frame in robot.LINK_NAMES else -1
    out = []
    while i >= 0:
        if joint[i] >= 0:
            out.append(int(joint[i]))
        i = parent[i]
    return out


class _Queries:
    """The counted PyBullet queries of a world, labelled by the object they concern.

    ``queries`` (:class:`_Query`) lists them in the order they are made: the table, floor,
    chair, bowl, cup and obstacles (each counting the links of
    :func:`dgmp.world.robot.env_links`), then the self pairs of
    :data:`dgmp.world.robot.SELF_PAIRS` (label ``"self"``).
    """

    def __init__(self, world):
        import pybullet as pb

        self.world = world
        li = world.link_index
        env = robot.env_links(world.tool)
        reach = robot.axis_reach(world.tool)
        scene = world.scene
        names = [ob.name for ob in scene.obstacles]
        labels = [n if names.count(n) == 1 else f"{n}[{i}]" for i, n in enumerate(names)]
        chair = pb.getBasePositionAndOrientation(world.chair, physicsClientId=world.client)
        vessels = {v.name: Primitive("revolved", "world", v.name, engine="reference",
                                     origin=pose.position, rot=pose.rotation, profile=v.profile)
                   for v, pose in scene.vessels()}
        bodies = [("table", world.table, env["table"], table_primitives(scene.table)),
                  ("floor", world.floor, env["other"],
                   [Primitive("halfspace", "world", "floor", z=0.0)]),
                  ("chair", world.chair, env["other"],
                   [chair_primitive(np.array(chair[0]), np.array(chair[1]))])]
        bodies += [(name, getattr(world, name), env["other"], [vessels[name]])
                   for name in ("bowl", "cup") if getattr(world, name) is not None]
        for lab, body, ob in zip(labels, world.obstacles, scene.obstacles):
            grown = robot.BULLET_HULL_MARGIN if ob.shape == "mesh" else 0.0  # PyBullet's margin
            bodies.append((lab, body, env["other"], [obstacle_primitive(ob, grown)]))
        self.queries = [_Query(lab, body, {li[l] for l in links}, None, tuple(links), prims,
                               "world", np.max([reach[l] for l in links], axis=0))
                        for lab, body, links, prims in bodies]
        shapes = robot.link_shapes(world.tool)
        for a, b in robot.SELF_PAIRS:
            frame = _frame(b)
            relative = np.where(np.isin(np.arange(6), _joints_moving(frame)), 0.0, reach[a])
            self.queries.append(_Query("self", world.robot, None, (li[a], li[b]), (a,),
                                       [Primitive.from_shape(s, frame, b) for s in shapes[b]],
                                       frame, relative))
        self.tool_link = li["tool"]
        bowl = world.scene.landmarks.get("bowl")
        self.bowl2world = None if bowl is None else (bowl.rotation, bowl.position)

    def allowed(self, label: str, link: int, point_on_b, distance: float) -> bool:
        """Whether a contact is the spoon scraping the bowl's inside under the sugar's surface
        (shallower than SCRAPE_DEPTH)."""
        if label != "bowl" or link != self.tool_link or self.bowl2world is None:
            return False
        if self.world.tool.name != "spoon" or distance < -SCRAPE_DEPTH:
            return False
        R, o = self.bowl2world
        p = R.T @ (np.asarray(point_on_b) - o)
        return (p[2] < SUGAR_BED_HEIGHT
                and _bowl_inner_distance(float(np.hypot(p[0], p[1])), float(p[2])) < 1e-3)

    def query(self, k: int, cap: float) -> tuple[float, float]:
        """Query k's smallest counted signed distance at the current state, metres: as counted
        (an allowed scrape is 0) and raw; both inf when nothing counted is within ``cap``."""
        import pybullet as pb

        qk, c, rob = self.queries[k], self.world.client, self.world.robot
        if qk.pair is None:
            points = pb.getClosestPoints(rob, qk.body, cap, physicsClientId=c)
        else:
            points = pb.getClosestPoints(rob, rob, cap, linkIndexA=qk.pair[0],
                                         linkIndexB=qk.pair[1], physicsClientId=c)
        counted = raw = np.inf
        for pt in points:
            if qk.links is not None and pt[3] not in qk.links:
                continue
            d = pt[8]
            raw = min(raw, d)
            if d < 0 and self.allowed(qk.label, pt[3], pt[6], d):
                d = 0.0
            counted = min(counted, d)
        return counted, raw

    def distances(self, cap: float) -> dict:
        """Smallest counted signed distance per object at the current state (objects within cap)."""
        out = {}
        for k, qk in enumerate(self.queries):
            d = self.query(k, cap)[0]
            if d < out.get(qk.label, np.inf):
                out[qk.label] = d
        return out


_BOUND_TOL = 1e-3
"""What the lower bounds of :func:`_contact_report_bounded` give away to PyBullet's numerics,
metres (its distances differ from the exact ones, and between nearby configurations, by far
less)."""


_TOOL_CELL = 0.006
"""Grid spacing of the tool's sphere cover in :func:`_cover_bounds`, metres."""


@tool_cache
def _tool_cover(tool: robot.Tool) -> tuple[np.ndarray, np.ndarray]:
    """Spheres whose union contains the tool's PyBullet shapes, tool frame.

    Spheres and capsules are covered as by :func:`dgmp.world.robot.covering_spheres`; a box or
    a hull (the spoon) by the circumscribed spheres of the cells of a :data:`_TOOL_CELL` grid
    over its bounding box whose sphere reaches it (a lower bound of its signed distance at the
    centre is below the radius): for the spoon, spheres of radius at most 4.5 mm (the fast
    checker's 9 mm spheres pass its bowl by up to 11 mm,
    :func:`dgmp.world.robot.collision_spheres`).

    Returns
    -------
    centres : ndarray, shape (S, 3)
        Metres.
    radii : ndarray, shape (S,)
        Metres.
    """
    from scipy.spatial import ConvexHull

    parts = []
    for shape in tool.shapes:
        if isinstance(shape, (robot.Sphere, robot.Capsule)):
            parts.append(robot.covering_spheres(shape))
            continue
        if isinstance(shape, robot.Hull):
            corners = shape.vertices
            planes = ConvexHull(corners).equations                # unit normals, offsets
            sd = lambda P: np.max(P @ planes[:, :3].T + planes[:, 3], axis=1)
        else:
            signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
            corners = (signs * shape.half_extents) @ shape.rotation.T + shape.center
            sd = Primitive.from_shape(shape, "tool", "tool").sd
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        n = np.maximum(np.ceil((hi - lo) / _TOOL_CELL), 1).astype(int)
        half = (hi - lo) / n / 2
        axes = [lo[a] + half[a] * (2 * np.arange(n[a]) + 1) for a in range(3)]
        centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        radius = float(np.linalg.norm(half))
        keep = sd(centres) <= radius
        parts.append((centres[keep], np.full(int(keep.sum()), radius)))
    out = np.vstack([c for c, _ in parts]), np.concatenate([r for _, r in parts])
    for a in out:
        a.setflags(write=False)                           # cached: shared by every caller
    return out


def _cover_bounds(queries: _Queries, Q: np.ndarray, cap: float) -> np.ndarray:
    """Lower bounds of every query's raw distance at every configuration, from sphere covers.

    The spheres of :func:`dgmp.world.robot.collision_spheres` contain each link's PyBullet
    shapes, and a query's primitives contain what PyBullet checks them against (the vessel
    meshes lie inside their exact solids, :func:`dgmp.world.scene.vessel_mesh`), so where the
    smallest sd(centre) - radius over the counted links' spheres is d >= 0, the shapes do not
    overlap and are at least d apart.  A link's spheres are evaluated only where their
    bounding sphere is within ``cap``; against the vessels, whose PyBullet queries (concave
    meshes) cost the most, the tool's tighter :func:`_tool_cover` then raises the bound where
    it is still within ``cap``.

    Parameters
    ----------
    queries : _Queries
    Q : ndarray, shape (M, 6)
        Radians.
    cap : float
        Metres.

    Returns
    -------
    ndarray, shape (U, M)
        d - :data:`_BOUND_TOL`, metres (meaningful only where >= 0).
    """
    world = queries.world
    spheres = robot.collision_spheres(world.tool)                 # {link: (centres, radii)}
    bounding = {link: bounding_sphere(*sph) for link, sph in spheres.items()}
    tight = _tool_cover(world.tool)                                # against the vessels
    vessels = [v.name for v, _ in world.scene.vessels()]
    frames = robot.fk(Q, world.tool).frames                         # link2world (M, 9, 4, 4)
    index = robot.LINK_NAMES.index
    placed = {}

    def place(link, frame, cover, points):
        """Points (S, 3) of a link (its ``cover``) in ``frame`` at every configuration (M, S, 3)."""
        key = link, frame, cover
        if key not in placed:
            T = frames[:, index(_frame(link))]
            R, p = T[:, :3, :3], T[:, :3, 3]
            if frame != "world":
                F = frames[:, index(frame)]
                R = F[:, :3, :3].transpose(0, 2, 1) @ R
                p = np.einsum("mji,mj->mi", F[:, :3, :3], p - F[:, :3, 3])
            P = (R.reshape(-1, 3) @ points.T).reshape(len(Q), 3, -1).transpose(0, 2, 1)
            placed[key] = P + p[:, None]
        return placed[key]

    out = np.full((len(queries.queries), len(Q)), np.inf)
    for k, qk in enumerate(queries.queries):
        for link in qk.names:
            mid, rad = bounding[link]
            covers = [("spheres", *spheres[link])]
            if link == "tool" and qk.label in vessels:
                covers.append(("tight", *tight))
            for prim in qk.prims:
                bound = prim.bound(place(link, qk.frame, "bounding", mid[None])[:, 0]) - rad
                for cover, centres, radii in covers:               # finer covers where near
                    near = np.flatnonzero(bound < cap + _BOUND_TOL)
                    if not near.size:
                        break
                    P = place(link, qk.frame, cover, centres)[near]
                    bound[near] = np.maximum(bound[near], (prim.bound(P) - radii).min(axis=1))
                np.minimum(out[k], bound, out=out[k])
    return out - _BOUND_TOL


def contact_report(world, t, q, step: float = CHECK_STEP, cap: float = CLEARANCE_CAP
                   ) -> ContactReport:
    """Contacts and minimum clearance of a joint trajectory in a PyBullet world.

    The robot is placed (teleported) at every configuration of the trajectory, densified so
    that no joint moves more than ``step`` between checked configurations; the commanded
    trajectory is checked, not the simulated tracking of it (position control follows it to
    well under a millimetre).  Only the queries that could change the report are made
    (:func:`_contact_report_bounded`); the report is that of making every query at every
    configuration (``_contact_report_exhaustive``).

    Parameters
    ----------
    world : dgmp.world.sim.World
        The scene's world (its tool decides whether the table counts).
    t : array_like, shape (K,)
        Seconds.
    q : array_like, shape (K, 6)
        Radians.
    step : float
        Radians.
    cap : float
        Metres.

    Returns
    -------
    ContactReport
    """
    T, Q = _checked_configurations(t, q, step)
    return _contact_report_bounded(world, T, Q, cap)


def _checked_configurations(t, q, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Validated ``t`` and ``q``, densified: T (M,) seconds, Q (M, 6) radians."""
    t = np.asarray(t, float)
    q = robot.as_batch(q)
    if t.shape != (len(q),):
        raise ValueError(f"t: expected shape ({len(q)},), got {t.shape}")
    return _densify(t, q, step)


def _contact_report_exhaustive(world, t, q, step: float = CHECK_STEP,
                               cap: float = CLEARANCE_CAP) -> ContactReport:
    """:func:`contact_report` by every query at every checked configuration (its reference)."""
    T, Q = _checked_configurations(t, q, step)
    queries = _Queries(world)
    best, nearest, contacts = cap, "", {}
    for ti, qi in zip(T, Q):
        world.set_q(qi)
        for label, d in queries.distances(cap).items():
            if d < 0 and label not in contacts:
                contacts[label] = float(ti)
            if d < best:
                best, nearest = d, label
    return ContactReport(min_clearance=float(best), collided=bool(contacts), contacts=contacts,
                         nearest=nearest, checked=len(Q))


def _replay(queries: _Queries, T: np.ndarray, results: dict, cap: float) -> ContactReport:
    """The report of the exhaustive loop from the query results it needs.

    Configuration by configuration, the objects' smallest counted distances (query order) set
    the first contact of each object (signed distance < 0) and the running minimum (strictly
    smaller values only, so ties go to the first).

    Parameters
    ----------
    queries : _Queries
    T : ndarray, shape (M,)
        Seconds of the checked configurations.
    results : dict
        ``{(k, i): counted distance}`` of query k at configuration i (metres, inf when nothing
        was within ``cap``).
    cap : float
        Metres.
    """
    at = {}
    for k, i in sorted(results, key=lambda ki: (ki[1], ki[0])):
        at.setdefault(i, []).append(k)
    best, nearest, contacts = cap, "", {}
    for i in sorted(at):
        out = {}
        for k in at[i]:
            label, d = queries.queries[k].label, results[k, i]
            if d < out.get(label, np.inf):
                out[label] = d
        for label, d in out.items():
            if d < 0 and label not in contacts:
                contacts[label] = float(T[i])
            if d < best:
                best, nearest = d, label
    return ContactReport(min_clearance=float(best), collided=bool(contacts), contacts=contacts,
                         nearest=nearest, checked=len(T))


def _contact_report_bounded(world, T: np.ndarray, Q: np.ndarray, cap: float) -> ContactReport:
    """:func:`_contact_report_exhaustive` with only the queries its report depends on.

    The report depends on a query k at configuration i only if its counted distance could be
    negative (a contact) or the smallest of the whole trajectory (the minimum, and the object
    attaining it first).  Its raw distance (before the scrape rule, which only raises it) is
    bounded from below by the larger of

    * the cover bound (:func:`_cover_bounds`), and
    * the motion bound: a raw distance d measured by the same query at configuration j (its
      cap when nothing was found) less ``reach @ |q_i - q_j|``: no point of the counted links
      moves farther relative to the object (:func:`dgmp.world.robot.axis_reach`).

    Both are lowered by :data:`_BOUND_TOL` and used only where non-negative (no penetration
    depth is relied on).  The queries are made lowest bound first, each tightening its own
    bounds, until every bound left is non-negative and above the smallest distance found (or
    at least ``cap``): then that is the trajectory's minimum, every query that could attain it
    or a contact has been made, and :func:`_replay` gives the exhaustive loop's report.  Every
    query is the exhaustive loop's own call.  An object whose queries are not adjacent (an
    obstacle named like a fixed object) is queried whole at a configuration, which keeps the
    order of the objects there.

    Parameters
    ----------
    world : dgmp.world.sim.World
    T : ndarray, shape (M,)
        Seconds.
    Q : ndarray, shape (M, 6)
        The checked configurations, radians.
    cap : float
        Metres.

    Returns
    -------
    ContactReport
    """
    queries = _Queries(world)
    labels = [qk.label for qk in queries.queries]
    together = []                       # the queries made with query k at a configuration
    for k, label in enumerate(labels):
        same = [j for j, other in enumerate(labels) if other == label]
        together.append(same if same[-1] - same[0] + 1 != len(same) else [k])
    reach = np.array([qk.reach for qk in queries.queries])          # (U, 6), metres per radian
    lower = _cover_bounds(queries, Q, cap)                          # (U, M), metres
    lower[~(lower >= 0)] = -np.inf
    results, ceiling, placed = {}, cap, None
    while True:
        k, i = np.unravel_index(np.argmin(lower), lower.shape)
        if lower[k, i] > ceiling or lower[k, i] >= cap:
            break
        if placed != i:
            world.set_q(Q[i])
            placed = i
        for j in together[k]:
            d, raw = queries.query(j, cap)
            results[j, i] = d
            ceiling = min(ceiling, d)
            moved = min(raw, cap) - _BOUND_TOL - np.abs(Q - Q[i]) @ reach[j]
            lower[j] = np.maximum(lower[j], np.where(moved >= 0, moved, -np.inf))
            lower[j, i] = np.inf                                    # made
    world.set_q(Q[-1])                  # where the exhaustive loop leaves the robot
    return _replay(queries, T, results, cap)


# ---------------------------------------------------------------------------
# The scoop: when the plan's own motion fills the spoon.

def _spoon_bowl_points(n: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """The spoon bowl's deepest inner point (3,) and its inner rim (n, 3), tool frame, metres."""
    b = robot.SPOON_BOWL
    phi = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    rim = b.center + np.column_stack([b.semi_axes[0] * np.cos(phi), b.semi_axes[1] * np.sin(phi),
                                      np.zeros(n)])
    return b.center - [0.0, 0.0, b.depth], rim


def spoon_in_bowl_frame(scene: Scene, q, tool: str = "spoon") -> dict:
    """Where the spoon's bowl is relative to the sugar bowl, at every configuration.

    Parameters
    ----------
    scene : Scene
        A sugar scene (its ``bowl`` landmark).
    q : array_like, shape (K, 6)
        Joint angles, radians.
    tool : str
        The held tool (the spoon).

    Returns
    -------
    dict
        ``bottom`` (K, 3): the spoon bowl's deepest inner point, ``rim`` (K, n, 3): its inner
        rim, both in the bowl frame, metres; ``up`` (K,): the z component (bowl frame) of the
        spoon bowl's opening normal (1 opening straight up, < 0 facing down).
    """
    Q = robot.as_batch(q)
    if robot.get_tool(tool).name != "spoon":
        raise ValueError(f"tool: the scoop needs the spoon, got {tool!r}")
    bowl = scene.landmarks["bowl"]
    R, o = bowl.rotation, bowl.position
    frames = robot.fk(Q, tool).frames[:, -1]                     # tool2world (K, 4, 4)
    bottom_in_tool, rim_in_tool = _spoon_bowl_points()
    rot, pos = frames[:, :3, :3], frames[:, :3, 3]
    bottom = (np.einsum("kij,j->ki", rot, bottom_in_tool) + pos - o) @ R
    rim = (np.einsum("kij,nj->kni", rot, rim_in_tool) + pos[:, None] - o) @ R
    return {"bottom": bottom, "rim": rim, "up": (rot[:, :, 2] @ R)[:, 2]}


def scoop_exit_index(scene: Scene, q, tool: str = "spoon") -> int | None:
    """Index of the configuration at which the plan's own scoop fills the spoon, or None.

    The rule (module docstring, *The scoop*): the spoon is *in the sugar* while the deepest
    inner point of its bowl is below the bed's surface (:data:`SUGAR_BED_HEIGHT` in the bowl
    frame) and within the bowl's inner radius at that height; it *leaves the bed* at the first
    configuration after that at which its whole bowl (rim and deepest point) is above the
    surface.  If it leaves with its
    opening upward (the opening's normal above horizontal), that configuration is returned: the
    spoon is filled level there.  If it leaves facing down, it has scooped nothing, and a later
    dip may still fill it.

    Parameters
    ----------
    scene : Scene
        A sugar scene (its ``bowl`` landmark).
    q : array_like, shape (K, 6)
        Joint trajectory, radians (densely sampled: the rule reads the configurations given).
    tool : str
        The held tool (the spoon).

    Returns
    -------
    int or None
        None when the spoon never enters the sugar, or never leaves it opening upward.
    """
    where = spoon_in_bowl_frame(scene, q, tool)
    bottom, rim, up = where["bottom"], where["rim"], where["up"]
    radius = np.interp(SUGAR_BED_HEIGHT, _INNER_WALL[:, 1], _INNER_WALL[:, 0])
    in_sugar = (bottom[:, 2] < SUGAR_BED_HEIGHT) & (np.hypot(bottom[:, 0], bottom[:, 1]) < radius)
    out = np.all(rim[:, :, 2] > SUGAR_BED_HEIGHT, axis=1) & (bottom[:, 2] > SUGAR_BED_HEIGHT)
    k = 0
    while True:
        entered = np.flatnonzero(in_sugar[k:])
        if entered.size == 0:
            return None
        first = k + int(entered[0])
        left = np.flatnonzero(out[first:])
        if left.size == 0:
            return None
        k = first + int(left[0])
        if up[k] > 0.0:
            return k


def plan_slots(plan, dt: float) -> np.ndarray:
    """The aligned slot at every sample of ``planning.timed_trajectory(plan, dt)``.

    The timing is computed by :func:`dgmp.planning.timed_trajectory` itself: the slot index is
    carried through it as an extra coordinate scaled far below any joint step (1e-9 per
    slot), so it is interpolated exactly like the joints and never changes the timing.

    Parameters
    ----------
    plan : dgmp.problem.Plan
        A solved plan (``q`` (K, 6), ``t`` (K,) slots).
    dt : float
        Seconds per slot.

    Returns
    -------
    ndarray, shape (M,)
        Fractional slot of each executed sample (M = length of the timed trajectory).
    """
    from dataclasses import replace

    from dgmp.planning import timed_trajectory

    scale = 1e-9
    carried = replace(plan, q=np.column_stack([plan.q, scale * np.asarray(plan.t, float)]))
    _, qs = timed_trajectory(carried, dt)
    return qs[:, -1] / scale


def key_slots(model, demos) -> tuple[int, ...]:
    """The task's key moments on the aligned axis: where each recorded phase ends.

    For the sugar task: the spoon down in the bowl (end of the dip), lifted level (end of the
    scoop), over the cup (end of the carry), tipped (end of the pour) and back upright (end of
    the unroll). They are the via points of the RRT baselines (``via`` of ``RRTOptions`` and
    ``RRTConnectOptions``): they are told where the task goes, but not how.

    Parameters
    ----------
    model : dgmp.learning.model.TaskModel
    demos : sequence of Demonstration

    Returns
    -------
    tuple of int
        Increasing slots strictly between 0 and T - 1 (empty without recorded phases).
    """
    ends = {b for _, b in model_mod.phase_spans(model, demos).values()}
    return tuple(sorted(s for s in ends if 0 < s < model.T - 1))


# ---------------------------------------------------------------------------
# Evaluation.

def evaluate(scene: Scene, t, q, tool: str | None = None, judge: str = "fast",
             seed: int | None = None, world=None) -> dict:
    """Execute a timed trajectory in PyBullet and judge it (the paper's success, Sec. 4).

    Parameters
    ----------
    scene : Scene
    t : array_like, shape (K,)
        Seconds, strictly increasing.
    q : array_like, shape (K, 6)
        Radians, within the joint limits.
    tool : str, optional
        Default the task's tool (the spoon for sugar).
    judge : str
        One of :data:`JUDGES`: ``"fast"`` (default) or ``"reference"`` grain simulation of
        :func:`dgmp.judging.sugar.simulate_sugar`, or ``"contact"`` (contacts and the scoop only:
        success then means the spoon scooped and nothing was contacted; the fractions are NaN).
    seed : int, optional
        Seed of the teaspoonful the spoon is filled with (:func:`dgmp.world.sim.spoon_fill`);
        default :data:`dgmp.world.sim.FILL_SEED`, the one settled fill every plan is judged with.
    world : dgmp.world.sim.World, optional
        A world of ``scene`` to reuse (built and closed here when omitted).

    Returns
    -------
    dict
        ``success`` (bool), ``status`` (one of :data:`STATUSES`, ``collision: <objects>`` for a
        contact), ``spilled_fraction``, ``delivered_fraction`` (in the cup),
        ``in_spoon_fraction``, ``in_bowl_fraction`` (fractions of the teaspoonful; all NaN when
        nothing was loaded, for ``judge="contact"`` and for cleaning),
        ``spilled_grains``, ``spilled_on`` (what the spilled grains rest on),
        ``min_clearance_m``, ``collided``, ``contacts`` (sorted object names), ``scooped``,
        ``fill_time`` (seconds, or None), ``grains`` (loaded), ``judge``, ``seconds`` (wall time).

    Raises
    ------
    ValueError
        For mismatched or malformed ``t`` and ``q``, or an unknown ``judge``.
    """
    from dgmp.judging.sugar import simulate_sugar
    from dgmp.world import sim

    clock = time.perf_counter()
    t = np.asarray(t, float)
    q = np.asarray(q, float)
    if q.ndim != 2 or q.shape[1] != len(robot.JOINT_NAMES) or len(q) < 2:
        raise ValueError(f"q: expected shape (K, 6) with K >= 2, got {q.shape}")
    if t.shape != (len(q),) or not np.all(np.diff(t) > 0):
        raise ValueError(f"t: expected {len(q)} strictly increasing times, got shape {t.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        raise ValueError("t/q: contain NaN or infinite values")
    if judge not in JUDGES:
        raise ValueError(f"judge: expected one of {list(JUDGES)}, got {judge!r}")
    own = world is None
    world = sim.World(scene, tool) if own else world
    nan = float("nan")
    try:
        report = contact_report(world, t, q)
        out = {"success": False, "status": "", "spilled_fraction": nan,
               "delivered_fraction": nan, "in_spoon_fraction": nan, "in_bowl_fraction": nan,
               "spilled_grains": 0, "spilled_on": {}, "min_clearance_m": report.min_clearance,
               "collided": report.collided, "contacts": sorted(report.contacts),
               "scooped": False, "fill_time": None, "grains": 0, "judge": judge}
        sugar_task = scene.task == "sugar"
        if sugar_task:
            # The scoop rule reads the trajectory densified like the contact check.
            T, Q = densified(t, q)
            k = scoop_exit_index(scene, Q, world.tool.name)
            if k is not None:
                out.update(scooped=True, fill_time=float(T[k]))
        weighed = sugar_task and out["scooped"] and judge != "contact"
        if weighed:
            sugar = simulate_sugar(world, t, q, out["fill_time"], judge=judge,
                                       seed=sim.FILL_SEED if seed is None else int(seed))
            out.update(grains=int(sugar.n_grains), spilled_grains=int(sugar.spilled),
                       spilled_on=dict(sugar.spilled_on),
                       spilled_fraction=sugar.spilled / sugar.n_grains,
                       delivered_fraction=sugar.in_cup / sugar.n_grains,
                       in_spoon_fraction=sugar.in_spoon / sugar.n_grains,
                       in_bowl_fraction=sugar.in_bowl / sugar.n_grains)
        # Success, Sec. 4: scoop, carry to the cup without spilling, and touch nothing.
        if report.collided:
            out["status"] = "collision: " + ", ".join(sorted(report.contacts))
        elif sugar_task and not out["scooped"]:
            out["status"] = "no_scoop"
        elif weighed and out["spilled_grains"] > SPILLED_MAX_GRAINS:
            out["status"] = "spilled"
        elif weighed and not out["delivered_fraction"] >= DELIVERED_MIN:
            out["status"] = "not_delivered"
        else:
            out["status"] = "success"
        out["success"] = out["status"] == "success"
    finally:
        if own:
            world.close()
    out["seconds"] = time.perf_counter() - clock
    return out


# ---------------------------------------------------------------------------
# Feasibility.

def task_poses(scene: Scene) -> dict[str, list[list]]:
    """The spoon poses the sugar task must reach, relative to the bowl and the cup.

    Each pose is a list of tiers, each tier a list of alternative spoon poses ``(tip (3,),
    heading, pitch, roll)`` for :func:`dgmp.world.tasks.spoon_targets` (radians, metres, world frame
    of this scene); the pose is reachable when one alternative is, and the tiers are tried in
    order (the first holds the usual poses, the second looser ones, tried only when the first
    has none).  Headings run from -40 to 80 degrees (the handle pointing from straight ahead
    to the robot's left, where the level spoon is held):

    * ``dip``: tip 2.2 cm above the bowl's base, 1.2 cm past its axis along the handle,
      pitched 35 degrees down (as :func:`dgmp.world.tasks.example_poses`); then 25 or 45 degrees,
      the tip 1 cm off the axis either way;
    * ``lift``: tip 2 cm above the bowl's rim over its centre or 2 cm nearer the robot, level;
      then 3.5 cm above the rim (the demonstrations' lift), 1.5 cm off centre either way;
    * ``approach``: tip 3 cm above the cup's rim over its centre, level; then 4 or 6 cm above
      the rim, 1.5 cm off centre either way (the tip still over the cup's opening);
    * ``pour``: tip 2.5 cm above the cup's rim, level handle, the spoon bowl rolled 70 degrees
      either way (as :func:`dgmp.world.tasks.example_poses`); then rolled 80 or 90 degrees, 4 cm
      above the rim, 1 cm off centre either way.
    """
    from dgmp.world.scene import CUP

    bowl, cup = scene.landmarks["bowl"].position, scene.landmarks["cup"].position
    deg = np.radians
    wide = deg(np.arange(-40, 90, 10))
    narrow = deg(np.arange(-40, 50, 10))
    shifts = lambda d: [(0.0, 0.0), (d, 0.0), (-d, 0.0), (0.0, d), (0.0, -d)]
    return {
        "dip": [
            [(bowl + [0.012 * np.cos(h), 0.012 * np.sin(h), 0.022], h, deg(35), 0.0)
             for h in narrow],
            [(bowl + [dx, dy, 0.022], h, deg(p), 0.0) for p in (25, 45)
             for dx, dy in shifts(0.01) for h in narrow]],
        "lift": [
            [(bowl + [dx, 0.0, BOWL.height + 0.02], h, 0.0, 0.0) for dx in (0.0, -0.02)
             for h in wide],
            [(bowl + [dx, dy, BOWL.height + 0.035], h, 0.0, 0.0) for dx, dy in shifts(0.015)
             for h in wide]],
        "approach": [
            [(cup + [0.0, 0.0, CUP.height + 0.03], h, 0.0, 0.0) for h in wide],
            [(cup + [dx, dy, CUP.height + z], h, 0.0, 0.0) for z in (0.04, 0.06)
             for dx, dy in shifts(0.015) for h in wide]],
        "pour": [
            [(cup + [0.0, 0.0, CUP.height + 0.025], h, 0.0, r) for r in deg([70, -70])
             for h in deg(np.arange(-20, 90, 10))],
            [(cup + [dx, dy, CUP.height + 0.04], h, 0.0, r) for r in deg([80, -80, 90, -90])
             for dx, dy in shifts(0.01) for h in deg(np.arange(-20, 90, 10))]],
    }


class _LevelCollision:
    """``in_collision`` that also rejects a tilted spoon (normal beyond ``tol`` from vertical)."""

    def __init__(self, checker: Checker, tol: float):
        self.checker, self.cos_tol = checker, float(np.cos(tol))

    def __call__(self, Q: np.ndarray) -> np.ndarray:
        up = robot.fk(Q, self.checker.tool).frames[:, -1, :3, 2]
        return self.checker.in_collision(Q) | (up[:, 2] < self.cos_tol)


class _Edges:
    """``edge_free`` of any ``in_collision``, checked every ``step`` radians (picklable)."""

    def __init__(self, in_collision, step: float = CHECK_STEP):
        self.in_collision, self.step = in_collision, float(step)

    def __call__(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        A, B = robot.as_batch(A), robot.as_batch(B)
        n = np.maximum(np.ceil(np.abs(B - A).max(axis=1) / self.step).astype(int), 1) + 1
        e = np.repeat(np.arange(len(A)), n)
        first = np.cumsum(n) - n
        s = (np.arange(n.sum()) - first[e]) / (n[e] - 1)
        hit = self.in_collision(A[e] + s[:, None] * (B - A)[e])
        return ~np.logical_or.reduceat(hit, first)


class _Unit:
    """A constant cost of 1 (the connecting searches ignore cost)."""

    def __call__(self, Q: np.ndarray, t: np.ndarray) -> np.ndarray:
        return np.ones(len(Q))


def feasibility(scene: Scene, samples: int = FEASIBILITY_SAMPLES, seed: int = 0,
                checker: Checker | None = None, ik_starts: int = 4) -> tuple[bool, str]:
    """Whether the sugar task can be done at all in a scene, independently of the planners judged.

    The criterion (the paper's "possible for the robot to successfully accomplish the task
    given its kinematic constraints", made checkable):

    1. the rest pose :data:`dgmp.world.robot.REST_Q`, where every execution starts and ends, is
       collision-free;
    2. each pose of :func:`task_poses` (dip into the bowl, lift out of it level, level above
       the cup, tipped over the cup) has a collision-free inverse-kinematics solution
       (:func:`dgmp.world.tasks.solve_free_ik`, clearance >= 3 mm, several starts);
    3. a long-budget search connects them in order, rest -> dip -> lift -> approach -> pour -> rest:
       RRT-Connect (:func:`dgmp.planning.baselines.plan_rrt_connect`) with ``samples`` samples per
       segment, collision-checked every :data:`CHECK_STEP` rad by the fast checker; the carry
       from lift to approach must keep the spoon bowl level (normal within :data:`LEVEL_TOL` of
       vertical) at every checked configuration, or the sugar would spill.

    No learned model is involved: the poses are defined by the task relative to the bowl and
    the cup.  RRT-Connect is also a judged baseline, but here it only answers whether
    level-carry paths exist (with a far larger budget per segment and the level constraint
    the baseline does not know), not what an execution looks like.  The checker is
    conservative by a millimetre or two, so a scene whose only passages are narrower than
    that counts as infeasible.

    Parameters
    ----------
    scene : Scene
        A sugar scene.
    samples : int
        Budget of each RRT-Connect segment.
    seed : int
        Seed of the IK starts and the searches.
    checker : Checker, optional
        The scene's checker (built when omitted).
    ik_starts : int
        Random IK starts per pose.

    Returns
    -------
    feasible : bool
    reason : str
        What failed (e.g. ``"no collision-free pour pose"``), or what was confirmed.
    """
    if scene.task != "sugar":
        raise ValueError(f"scene.task: feasibility is defined for the sugar task, got {scene.task!r}")
    checker = Checker(scene, "spoon") if checker is None else checker
    rng = np.random.default_rng(seed)
    if checker.in_collision(robot.REST_Q)[0]:
        return False, "the rest pose is in collision"
    poses = {"rest": robot.REST_Q}
    for name, tiers in task_poses(scene).items():
        for wanted in tiers:
            targets, ups = zip(*(tasks.spoon_targets(*p) for p in wanted))
            Q, ok, clearance = tasks.solve_free_ik(checker, np.array(targets), np.array(ups),
                                                   rng=rng, starts=ik_starts, iters=150)
            if ok.any():
                poses[name] = Q[int(np.nanargmax(np.where(ok, clearance, np.nan)))]
                break
        else:
            return False, f"no collision-free {name} pose"
    free = _Edges(checker.in_collision)
    level_coll = _LevelCollision(checker, LEVEL_TOL)
    level = _Edges(level_coll)
    segments = [("rest", "dip", checker.in_collision, free),
                ("dip", "lift", checker.in_collision, free),
                ("lift", "approach", level_coll, level),
                ("approach", "pour", checker.in_collision, free),
                ("pour", "rest", checker.in_collision, free)]
    used = 0
    for a, b, coll, edges in segments:
        # RRT-Connect's default step for free motion; a tenth of a radian inside the thin
        # level-spoon region, where a long step would leave it.
        d_max = 0.1 if coll is level_coll else None
        problem = PlanningProblem(robot.LOWER, robot.UPPER, np.stack([poses[a], poses[b]]),
                                  np.tile(np.eye(6), (2, 1, 1)), _Unit(), coll, edges)
        bad = coll(problem.guide)
        if bad.any():         # only the level constraint can do this (the poses are free)
            return False, f"the {a if bad[0] else b} pose is not level enough for the carry"
        result = plan_rrt_connect(problem, RRTConnectOptions(d_max=d_max, max_samples=samples),
                                  rng=rng)
        used += result.samples
        if not result.solved:
            what = "a level carry" if a == "lift" else "a path"
            return False, f"no {what} from {a} to {b} within {samples} samples"
    return True, f"rest, dip, lift, approach and pour poses reachable and connected ({used} samples)"


# --- how a plan passes the obstacles (Figure 8) ----------------------------------------------

def obstacle_footprint(obstacle, n: int = 64) -> np.ndarray:
    """The obstacle's outline seen from above, as a polygon.

    Parameters
    ----------
    obstacle : dgmp.world.scene.Obstacle
    n : int
        Vertices of a circular outline.

    Returns
    -------
    ndarray, shape (M, 2)
        World (x, y) of the convex outline, metres (counter-clockwise).
    """
    from scipy.spatial import ConvexHull

    from dgmp.world.scene import obstacle_mesh

    R, c = obstacle.pose.rotation, obstacle.pose.position
    if obstacle.shape in ("cylinder", "sphere") and (obstacle.shape == "sphere"
                                                     or abs(R[2, 2]) > 1 - 1e-9):
        a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
        r = float(obstacle.size["radius"])
        return c[:2] + r * np.column_stack([np.cos(a), np.sin(a)])
    if obstacle.shape == "box":
        e = np.asarray(obstacle.size["extents"], float) / 2
        v = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * e
    elif obstacle.shape == "cylinder":                        # tilted: sample both rims
        a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
        r, h = float(obstacle.size["radius"]), float(obstacle.size["height"])
        ring = np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros(n)])
        v = np.vstack([ring + [0, 0, -h / 2], ring + [0, 0, h / 2]])
    else:
        v = np.asarray(obstacle_mesh(obstacle).vertices)
    xy = (v @ R.T + c)[:, :2]
    return xy[ConvexHull(xy).vertices]


def obstacle_passage(scene: Scene, q, tool: str = "spoon") -> list[dict]:
    """How a trajectory's tool passes each obstacle: over it, or around its side.

    A tool point (hand point or spoon tip) whose (x, y) lies inside an obstacle's footprint
    (:func:`obstacle_footprint`) is over that obstacle (it cannot be inside it in a
    collision-free plan); a trajectory that is never over it goes around.

    Parameters
    ----------
    scene : Scene
    q : array_like, shape (K, 6)
        Joint angles along the trajectory, radians.
    tool : str

    Returns
    -------
    list of dict
        Per obstacle: ``name``, ``kind`` ("above" or "side"), ``over`` (K,) bool (some tool
        point above the footprint), ``height_above_m`` (least height of a tool point over the
        obstacle's top while over it, metres; NaN when never over), ``distance_m`` (least
        horizontal distance from a tool point to the footprint's outline when never over,
        else 0, metres).
    """
    from matplotlib.path import Path as MplPath

    q = np.atleast_2d(np.asarray(q, dtype=float))
    pts = robot.tool_points(q, tool)                          # (K, P, 3)
    out = []
    for ob in scene.obstacles:
        poly = obstacle_footprint(ob)
        inside = MplPath(poly).contains_points(pts[..., :2].reshape(-1, 2)).reshape(pts.shape[:2])
        over = inside.any(axis=1)
        top = obstacle_top(ob)
        height = float((pts[..., 2][inside] - top).min()) if inside.any() else float("nan")
        if inside.any():
            dist = 0.0
        else:
            seg_a, seg_b = poly, np.roll(poly, -1, axis=0)
            p = pts[..., :2].reshape(-1, 1, 2)
            ab = seg_b - seg_a
            u = np.clip(((p - seg_a) * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
            dist = float(np.linalg.norm(p - (seg_a + u[..., None] * ab), axis=-1).min())
        out.append({"name": ob.name, "kind": "above" if over.any() else "side", "over": over,
                    "height_above_m": height, "distance_m": dist})
    return out


def obstacle_top(obstacle) -> float:
    """Height of the highest point of an obstacle (world z, metres)."""
    from dgmp.world.scene import obstacle_mesh

    R, z = obstacle.pose.rotation, float(obstacle.pose.position[2])
    if obstacle.shape == "sphere":
        return z + float(obstacle.size["radius"])
    if obstacle.shape == "cylinder":
        r, h, az = float(obstacle.size["radius"]), float(obstacle.size["height"]), abs(R[2, 2])
        return z + 0.5 * h * az + r * np.sqrt(max(0.0, 1.0 - az ** 2))
    if obstacle.shape == "box":
        return z + 0.5 * float(np.abs(R[2]) @ np.asarray(obstacle.size["extents"], float))
    v = obstacle_mesh(obstacle).vertices @ R.T + obstacle.pose.position
    return float(v[:, 2].max())
