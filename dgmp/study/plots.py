"""One function per figure; each returns a matplotlib Figure and never calls show()."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter


def figure4(problem, plan, obstacles, snapshot_samples=None) -> Figure:
    """Figure 4: MC-RRM in a 2-D C-space whose guiding path crosses a polygonal obstacle.

    (a) the guiding path and its collision-free components C_i (blue) around the obstacle
    (green); (b, c) mixture samples (yellow) and the growing roadmap (purple) at two sample
    counts; (d) the lowest-cost path (green) on the final roadmap.

    Parameters
    ----------
    problem : dgmp.problem.PlanningProblem
        A 2-D problem (e.g. ``dgmp.world.planar.planar_problem()``).
    plan : dgmp.problem.Plan
        An MC-RRM plan made with ``MCRRMOptions(snapshots=(s1, s2, ...))``. Only edges known
        to be free are drawn: with lazy validation (the default) that is the extension edges
        and the connection edges some shortest path needed; make the plan with
        ``lazy=False`` to draw every free edge of the roadmap, as the paper's figure does.
    obstacles : sequence of ndarray, shape (V_i, 2)
        The obstacle polygons, for drawing.
    snapshot_samples : (int, int), optional
        Sample counts of the snapshots for (b) and (c); default the first two stored with
        more than 0 samples.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Polygon

    from dgmp.problem import guide_components

    if problem.dim != 2:
        raise ValueError(f"problem: figure4 needs a 2-D problem, got D={problem.dim}")
    snaps = {s.samples: s for s in plan.snapshots}
    if snapshot_samples is None:
        snapshot_samples = sorted(s for s in snaps if s > 0)[:2]
    missing = [s for s in snapshot_samples if s not in snaps]
    if len(snapshot_samples) != 2 or missing:
        raise ValueError(f"plan.snapshots: need two snapshots for panels (b, c), have "
                         f"{sorted(snaps)}, asked for {snapshot_samples}")
    blue, purple, yellow, green = "#1f4fd1", "#8a3ab9", "#f2c200", "#2e9d3a"

    # show the region the roadmap explored (within the joint limits), not the whole square
    pts = np.vstack([problem.guide, plan.nodes, *[np.asarray(P) for P in obstacles]])
    margin = 0.05 * (problem.upper - problem.lower)
    lo = np.maximum(pts.min(axis=0) - margin, problem.lower)
    hi = np.minimum(pts.max(axis=0) + margin, problem.upper)
    aspect = (hi[1] - lo[1]) / (hi[0] - lo[0])
    fig = Figure(figsize=(9.0, 9.0 * min(max(aspect, 0.35), 1.2) + 0.8), layout="constrained")
    axes = fig.subplots(2, 2).ravel()

    def frame(ax, title):
        for P in obstacles:
            ax.add_patch(Polygon(np.asarray(P), closed=True, facecolor=green, alpha=0.55,
                                 edgecolor=green, zorder=1))
        g = problem.guide
        ax.plot(g[:, 0], g[:, 1], ls="--", lw=0.8, color="0.45", zorder=2)
        ax.plot(*g[0], "ko", ms=5, zorder=6)
        ax.plot(*g[-1], "k*", ms=9, zorder=6)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=10)
        ax.set_xticks([])
        ax.set_yticks([])

    def roadmap(ax, nodes, edges, component, pending, alpha=0.35, lw=0.4, dots=True):
        if len(pending) == len(edges):
            edges = edges[~pending]  # never checked: may cross the obstacle
        if len(edges):
            ax.add_collection(LineCollection(nodes[edges], colors=purple, linewidths=lw,
                                             alpha=alpha, zorder=3))
        if dots:
            comp = component >= 0
            ax.plot(nodes[comp, 0], nodes[comp, 1], ".", color=blue, ms=2, zorder=4)

    labels = guide_components(problem)
    frame(axes[0], "(a) guiding path: components $C_i$")
    hit = problem.guide[labels < 0]
    axes[0].plot(hit[:, 0], hit[:, 1], "x", color="0.35", ms=3, zorder=4, label="in collision")
    for c in range(labels.max() + 1):
        pts = problem.guide[labels == c]
        axes[0].plot(pts[:, 0], pts[:, 1], "-o", color=blue, ms=3, lw=1.5, zorder=4,
                     label="components $C_i$" if c == 0 else None)
    axes[0].legend(loc="lower right", fontsize=8)
    for ax, s, letter in zip(axes[1:3], snapshot_samples, "bc"):
        snap = snaps[s]
        frame(ax, f"({letter}) {s} samples: GMM samples and roadmap")
        ax.plot(snap.sample_points[:, 0], snap.sample_points[:, 1], "o", color=yellow,
                mec="0.4", mew=0.3, ms=3, zorder=5)
        roadmap(ax, snap.nodes, snap.edges, snap.component, snap.pending)
    frame(axes[3], f"(d) lowest-cost path ({plan.samples} samples, cost {plan.cost:.3g})")
    roadmap(axes[3], plan.nodes, plan.edges, plan.component, plan.pending, alpha=0.05, lw=0.3,
            dots=False)
    if plan.solved:
        axes[3].plot(plan.q[:, 0], plan.q[:, 1], "-", color=green, lw=2.5, zorder=7)
    return fig


# ---------------------------------------------------------------------------
# Chapter 1: the robot, the scenes and the fast collision checker.

_LINK_COLORS = {"torso": "#9aa4b1", "head": "#9aa4b1", "LArm": "#9aa4b1", "RBicep": "#e07b39",
                "RForeArm": "#d1495b", "r_wrist": "#8a3ab9", "tool": "#1f77b4", "body": "#c8ccd2"}


def best_cost_curve(history, samples: np.ndarray) -> np.ndarray:
    """The best cost of an anytime run at given sample counts (a step function of its history).

    Parameters
    ----------
    history : list of (int, float, float)
        ``Plan.history``: (samples, best cost, seconds) at every Dijkstra run since the first
        solution.
    samples : ndarray, shape (S,)
        Sample counts.

    Returns
    -------
    ndarray, shape (S,)
        The cost of the last run at or before each count; ``nan`` before the first solution
        and after the run's last entry (the run stopped).
    """
    samples = np.asarray(samples)
    if not history:
        return np.full(samples.shape, np.nan)
    s = np.array([h[0] for h in history])
    c = np.array([h[1] for h in history], dtype=float)
    i = np.searchsorted(s, samples, side="right") - 1
    out = np.where(i >= 0, c[np.clip(i, 0, None)], np.nan)
    out[samples > s[-1]] = np.nan
    return out


def figure5(histories: dict, title: str | None = None, colors: dict | None = None) -> Figure:
    """Figure 5: minimal path cost versus number of samples (log axes), several seeds per method.

    Each method is drawn as the median over its seeds (line), the range over the seeds (band)
    and every seed (thin lines), from the first sample count at which every seed has a
    solution to the last count every run reached.

    Parameters
    ----------
    histories : dict of str to list
        Method label (e.g. ``"MC-RRM"``, ``"PRM"``) -> one ``Plan.history`` per seed.
    title : str, optional
    colors : dict of str to color, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    if not histories or any(len(v) == 0 for v in histories.values()):
        raise ValueError("histories: expected at least one run for every method")
    colors = {"MC-RRM": "#2e9d3a", "PRM": "#8a3ab9", **(colors or {})}
    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax = fig.subplots()
    for k, (label, runs) in enumerate(histories.items()):
        counts = np.unique(np.concatenate([[h[0] for h in run] for run in runs if run]
                                          or [np.zeros(0)]))
        counts = counts[counts > 0]
        if counts.size == 0:
            continue
        C = np.array([best_cost_curve(run, counts) for run in runs])   # (seeds, S)
        ok = np.all(np.isfinite(C), axis=0)
        color = colors.get(label, f"C{k}")
        if ok.any():
            x, Cs = counts[ok], C[:, ok]
            ax.fill_between(x, Cs.min(axis=0), Cs.max(axis=0), step="post", color=color,
                            alpha=0.2, lw=0)
            for row in Cs:
                ax.step(x, row, where="post", color=color, lw=0.6, alpha=0.6)
            ax.step(x, np.median(Cs, axis=0), where="post", color=color, lw=2.0,
                    label=f"{label} (median of {len(runs)} seeds, range shaded)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("number of samples")
    ax.set_ylabel("minimal path cost")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=9)
    if title:
        ax.set_title(title, fontsize=10)
    return fig


def _shade_slots(ax, mask, color="#d63a3a", alpha=0.15, label=None):
    """Shade the runs of True in ``mask`` (T,) along a slot axis."""
    mask = np.asarray(mask, dtype=bool)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for k, (a, b) in enumerate(zip(edges[::2], edges[1::2])):
        ax.axvspan(a - 0.5, b - 0.5, color=color, alpha=alpha, lw=0,
                   label=label if k == 0 else None)


def guide_joints_figure(model, guide, collides=None, k: float = 2.0) -> Figure:
    """The guiding path against the demonstration mean, joint by joint (chapter 4, Sec. 3.2.2).

    Parameters
    ----------
    model : dgmp.learning.model.TaskModel
        The learned model: mean joint angles θ̂_t and their sample covariances.
    guide : ndarray, shape (T, 6)
        The guiding path, radians.
    collides : ndarray of bool, shape (T,), optional
        Guide points in collision in an execution scene, shaded.
    k : float
        Half-width of the band around the mean, in standard deviations.

    Returns
    -------
    matplotlib.figure.Figure
        Six panels (one per joint): θ̂_t ± k σ (grey) and the guiding path (green), degrees.
    """
    from dgmp.world import robot

    guide = np.asarray(guide, dtype=float)
    if guide.shape != (model.T, 6):
        raise ValueError(f"guide: expected shape ({model.T}, 6), got {guide.shape}")
    t = np.arange(model.T)
    mean = model.joint_mean
    sd = np.sqrt(np.clip(np.diagonal(model.cov[0], axis1=1, axis2=2), 0, None))
    fig = Figure(figsize=(9.0, 5.6), layout="constrained")
    axes = fig.subplots(2, 3, sharex=True).ravel()
    for j, ax in enumerate(axes):
        ax.fill_between(t, np.degrees(mean[:, j] - k * sd[:, j]),
                        np.degrees(mean[:, j] + k * sd[:, j]), color="0.8",
                        label=f"mean ± {k:g} sd")
        ax.plot(t, np.degrees(mean[:, j]), color="0.3", lw=1.2, label="demonstration mean")
        ax.plot(t, np.degrees(guide[:, j]), color="#2e9d3a", lw=1.4, ls="--",
                label="guiding path")
        if collides is not None:
            _shade_slots(ax, collides, label="guide in collision")
        ax.set_title(robot.JOINT_NAMES[j], fontsize=10)
        ax.set_ylabel("degrees", fontsize=8)
        ax.grid(alpha=0.3)
    for ax in axes[3:]:
        ax.set_xlabel("aligned time slot t")
    axes[0].legend(fontsize=7, loc="best")
    return fig


def guide_task_figure(model, scene, guide, collides=None, point: int = -1,
                      tool: str | None = None) -> Figure:
    """The guiding path against the demonstration mean in task space (chapter 4).

    Parameters
    ----------
    model : dgmp.learning.model.TaskModel
    scene : dgmp.world.scene.Scene
        The execution scene (its landmarks place the model, its obstacles are drawn).
    guide : ndarray, shape (T, 6)
        The guiding path, radians.
    collides : ndarray of bool, shape (T,), optional
        Guide points in collision in ``scene``, marked.
    point : int
        Tracked tool point to draw (default the last: the spoon tip).
    tool : str, optional
        Default the model's tool.

    Returns
    -------
    matplotlib.figure.Figure
        (left) top view of the scene with the point's path under the demonstration mean
        θ̂_t (forward kinematics, grey), under the guiding path (green) and the mean of each
        landmark's model placed in the scene (R_j x̂_t + o_j, dotted); (right) the point's
        height above the table over time, with the tops of the obstacles; guide points in
        collision in red.
    """
    from dgmp.world import robot

    tool = model.tool if tool is None else tool
    guide = np.asarray(guide, dtype=float)
    if guide.shape != (model.T, 6):
        raise ValueError(f"guide: expected shape ({model.T}, 6), got {guide.shape}")
    p_mean = robot.tool_points(model.joint_mean, tool)[:, point]
    p_guide = robot.tool_points(guide, tool)[:, point]
    local_means = model.cost(scene).mean_points_world()[:, :, point]      # (T, M, 3)
    fig = Figure(figsize=(10.0, 4.8), layout="constrained")
    ax, bx = fig.subplots(1, 2, width_ratios=[1.0, 1.3])
    xy = _draw_scene_top(ax, scene)
    name = robot.get_tool(tool).point_names[point]
    for j, lm in enumerate(model.landmarks):
        ax.plot(*xy(local_means[:, j, :2]).T, ls=":", lw=1.0, color=f"C{j}",
                label=f"{lm} model mean", zorder=7)
    ax.plot(*xy(p_mean[:, :2]).T, color="0.25", lw=1.4, label="demonstration mean (FK)",
            zorder=8)
    ax.plot(*xy(p_guide[:, :2]).T, color="#2e9d3a", lw=1.4, ls="--", label="guiding path",
            zorder=9)
    t = np.arange(model.T)
    top = scene.table.height
    bx.plot(t, p_mean[:, 2] - top, color="0.25", lw=1.4, label="demonstration mean (FK)")
    bx.plot(t, p_guide[:, 2] - top, color="#2e9d3a", lw=1.4, ls="--", label="guiding path")
    for ob in scene.obstacles:
        h = _obstacle_top(ob) - top
        bx.axhline(h, color="#2e9d3a", lw=0.8, alpha=0.6)
        bx.annotate(f"top of the {ob.name}", (0, h), fontsize=7, va="bottom")
    if collides is not None:
        hit = np.asarray(collides, dtype=bool)
        ax.plot(*xy(p_guide[hit, :2]).T, "x", color="#d63a3a", ms=4, zorder=10,
                label="guide in collision")
        bx.plot(t[hit], p_guide[hit, 2] - top, "x", color="#d63a3a", ms=4,
                label="guide in collision")
        _shade_slots(bx, hit)
    # zoom on the paths, the vessels and the obstacles
    keep = [p_mean[:, :2], p_guide[:, :2], local_means[:, :, :2].reshape(-1, 2)]
    keep += [pose.position[None, :2] + v.radius * np.array([[1, 1], [-1, -1]])
             for v, pose in scene.vessels()]
    keep += [ob.pose.position[None, :2] for ob in scene.obstacles]
    page = xy(np.vstack(keep))
    lo, hi = page.min(axis=0) - 0.03, page.max(axis=0) + 0.03
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2)
    ax.set_title(f"{name} seen from above", fontsize=10)
    bx.set_xlabel("aligned time slot t")
    bx.set_ylabel(f"{name} height above the table (m)")
    bx.grid(alpha=0.3)
    bx.legend(fontsize=7)
    bx.set_title(f"{name} height", fontsize=10)
    return fig


def _obstacle_top(ob) -> float:
    """Height of the highest point of an obstacle, metres."""
    from dgmp.judging.evaluate import obstacle_top

    return obstacle_top(ob)


def robot_renders(images, titles=None, ncols=None, width=3.6, row_titles=None,
                  fontsize: float = 10) -> Figure:
    """A grid of rendered images (e.g. from :meth:`dgmp.world.sim.World.render`).

    Titles are wrapped to the width of their panel, so long ones (a method, its status and a
    time) take two lines instead of running into the neighbouring titles.

    Parameters
    ----------
    images : sequence of ndarray, shape (H, W, 3)
        RGB images.
    titles : sequence of str, optional
        One title per image.
    ncols : int, optional
        Number of columns (default: all in one row up to 4).
    width : float
        Width of one panel, inches.
    row_titles : sequence of str, optional
        One title per row, above it (e.g. the method and its status, the panel titles then
        giving only the time).
    fontsize : float
        Of the panel titles, points (row titles are 1 pt larger).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import textwrap

    n = len(images)
    ncols = min(n, 4) if ncols is None else ncols
    nrows = int(np.ceil(n / ncols))
    if row_titles is not None and len(row_titles) != nrows:
        raise ValueError(f"row_titles: expected {nrows} (one per row), got {len(row_titles)}")
    h, w = images[0].shape[:2]
    lines = 1
    chars = max(int(width * 72 / (0.62 * fontsize)), 8)    # DejaVu Sans: ~0.6 em per char
    if titles is not None:
        titles = [textwrap.fill(str(tt), chars) for tt in titles]
        lines = max(tt.count("\n") + 1 for tt in titles)
    extra = 0.3 if row_titles is not None else 0.0
    fig = Figure(figsize=(width * ncols, nrows * (width * h / w + 0.2 * lines + 0.15 + extra)),
                 layout="constrained")
    if row_titles is None:
        axes = np.atleast_1d(fig.subplots(nrows, ncols)).ravel()
    else:
        rows = np.atleast_1d(fig.subfigures(nrows, 1))
        axes = []
        for sub, label in zip(rows, row_titles):
            sub.suptitle(label, fontsize=fontsize + 1, fontweight="bold")
            axes += list(np.atleast_1d(sub.subplots(1, ncols)))
    for i, ax in enumerate(axes):
        ax.axis("off")
        if i < n:
            ax.imshow(images[i])
            if titles is not None:
                ax.set_title(titles[i], fontsize=fontsize)
    return fig


def _robot_circles(q, tool):
    """World centres (S, 3), radii (S,) and link labels of the covering spheres at ``q``."""
    from dgmp.world import robot

    kin = robot.fk(q, tool)
    frame_of = {"head": "torso", "LArm": "torso"}
    centers, radii, labels = [], [], []
    for link, (c, r) in robot.collision_spheres(tool).items():
        T = kin.frame(frame_of.get(link, link))[0]
        centers.append(c @ T[:3, :3].T + T[:3, 3])
        radii.append(r)
        labels += [link] * len(r)
    for shape in robot.link_shapes(tool)["base_link"]:
        c, r = robot.covering_spheres(shape, 2e-3)
        centers.append(c)
        radii.append(r)
        labels += ["body"] * len(r)
    return np.vstack(centers), np.concatenate(radii), np.array(labels)


def _draw_circles(ax, xy, radii, labels, alpha=0.55, body_z=0.5, moving_z=5.0):
    """Draw covering spheres as discs: fixed body parts at ``body_z``, moving links at ``moving_z``."""
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    for is_body, z in ((True, body_z), (False, moving_z)):
        idx = [i for i, lab in enumerate(labels) if (lab == "body") == is_body]
        if idx:
            ax.add_collection(PatchCollection([Circle(xy[i], radii[i]) for i in idx],
                                              facecolor=[_LINK_COLORS[labels[i]] for i in idx],
                                              edgecolor="none", alpha=alpha, zorder=z))


def _draw_scene_top(ax, scene, robot_q=None, tool="spoon"):
    """Draw a scene seen from above (x forward is up the page, y left is left)."""
    from matplotlib.patches import Circle, Polygon, Rectangle

    from dgmp.world.scene import CHAIR_HALF_EXTENTS, obstacle_mesh

    def xy(p):                      # world (x, y) -> page (-y, x): the robot faces up
        p = np.atleast_2d(p)
        return np.column_stack([-p[:, 1], p[:, 0]])

    t = scene.table
    (x0, x1), (y0, y1) = t.x_range, t.y_range
    ax.add_patch(Rectangle((-y1, x0), y1 - y0, x1 - x0, facecolor="#c9a47a", edgecolor="#7a5a3a",
                           alpha=0.9, zorder=1))
    chair = scene.landmarks.get("chair")
    if chair is not None:
        hx, hy = CHAIR_HALF_EXTENTS[:2]
        c = chair.position
        ax.add_patch(Rectangle((-c[1] - hy, c[0] - hx), 2 * hy, 2 * hx, facecolor="#6b4f3a",
                               alpha=0.6, zorder=0))
    if robot_q is not None:
        centers, radii, labels = _robot_circles(robot_q, tool)
        _draw_circles(ax, xy(centers), radii, labels)
    colors = {"bowl": "#2f6fd6", "cup": "#d63a3a"}
    for vessel, pose in scene.vessels():
        p = xy(pose.position)[0]
        inner = vessel.profile[3, 0]
        ax.add_patch(Circle(p, vessel.radius, facecolor=colors[vessel.name], alpha=0.8, zorder=2))
        ax.add_patch(Circle(p, inner, facecolor="white", alpha=0.5, zorder=3))
        ax.annotate(vessel.name, p + [0, vessel.radius + 0.012], ha="center", fontsize=8, zorder=5)
    for ob in scene.obstacles:
        R, c = ob.pose.rotation, ob.pose.position
        if ob.shape in ("cylinder", "sphere"):
            patch = Circle(xy(c)[0], ob.size["radius"])
        elif ob.shape == "box":
            e = np.asarray(ob.size["extents"]) / 2
            corners = np.array([[sx * e[0], sy * e[1], 0] for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))])
            patch = Polygon(xy(corners @ R.T + c), closed=True)
        else:
            from scipy.spatial import ConvexHull

            v = obstacle_mesh(ob).vertices @ R.T + c
            hull = ConvexHull(v[:, :2])
            patch = Polygon(xy(v[hull.vertices]), closed=True)
        patch.set(facecolor="#2e9d3a", alpha=0.85, zorder=4)
        ax.add_patch(patch)
        ax.annotate(ob.name, xy(c)[0], ha="center", va="center", fontsize=7, color="white", zorder=6)
    ax.set_aspect("equal")
    ax.set_xlim(-y1 - 0.02, -y0 + 0.02)
    ax.set_ylim(-0.15, x1 + 0.02)
    ax.set_xlabel("$-y$ (m): robot's right is to the right")
    ax.set_ylabel("$x$ (m): forward")
    return xy


def scene_top_view(scenes, titles=None, wipe=None, robot_q=None) -> Figure:
    """Task scenes seen from above: table, chair, robot spheres, bowl, cup and obstacles.

    Parameters
    ----------
    scenes : sequence of Scene
        One panel each.
    titles : sequence of str, optional
        Panel titles.
    wipe : sequence of (ndarray (K, 3) or None), optional
        A wiping curve per panel (e.g. :func:`dgmp.world.tasks.wipe_curve`), drawn
        as a line.
    robot_q : ndarray, shape (6,), optional
        Configuration of the robot to draw (default :data:`dgmp.world.robot.REST_Q`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from dgmp.world import robot

    robot_q = robot.REST_Q if robot_q is None else robot_q
    n = len(scenes)
    fig = Figure(figsize=(3.6 * n, 3.9), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, n))
    for i, (ax, sc) in enumerate(zip(axes, scenes)):
        tool = "spoon" if sc.task == "sugar" else "towel"
        xy = _draw_scene_top(ax, sc, robot_q, tool)
        if wipe is not None and wipe[i] is not None:
            w = xy(wipe[i])
            ax.plot(w[:, 0], w[:, 1], "-", color="k", lw=1.5, zorder=7)
            ax.plot(*w[0], "ko", ms=4, zorder=7)
            ax.annotate("wipe", w[len(w) // 2] + [0.03, 0], fontsize=8, zorder=7)
        if titles is not None:
            ax.set_title(titles[i], fontsize=10)
        if i:
            ax.set_ylabel("")
    return fig


def collision_model(q, tool="spoon", scene=None) -> Figure:
    """The robot's covering spheres at ``q`` from the side and from above.

    The right arm and the tool are coloured by link; the torso group (grey)
    moves with the hip only; the legs (light grey) are fixed.  The tool's
    tracked points are black dots.

    Parameters
    ----------
    q : ndarray, shape (6,)
        Joint angles, radians.
    tool : str
        ``"spoon"`` or ``"towel"``.
    scene : Scene, optional
        Drawn from above in the second panel (table, bowl, cup, obstacles).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    from dgmp.world import robot

    centers, radii, labels = _robot_circles(q, tool)
    points = robot.tool_points(q, tool)[0]
    fig = Figure(figsize=(10.0, 4.6), layout="constrained")
    side, top = fig.subplots(1, 2)
    _draw_circles(side, centers[:, [0, 2]], radii, labels)
    side.plot(points[:, 0], points[:, 2], "ko", ms=3, zorder=5)
    side.axhline(0.0, color="0.3", lw=1)
    if scene is not None:
        t = scene.table
        side.add_patch(Rectangle((t.x_range[0], t.height - t.thickness), t.x_range[1] - t.x_range[0],
                                 t.thickness, facecolor="#c9a47a", edgecolor="#7a5a3a", zorder=0))
        vessel_colors = {"bowl": "#2f6fd6", "cup": "#d63a3a"}
        for vessel, pose in scene.vessels():          # cross-section through the axis
            r, z = vessel.profile[:, 0], vessel.profile[:, 1]
            for sign in (1, -1):
                side.fill(pose.position[0] + sign * r, pose.position[2] + z,
                          color=vessel_colors[vessel.name], alpha=0.8, zorder=1)
    side.set_aspect("equal")
    side.set_xlim(-0.25, 0.45)
    side.set_ylim(-0.01, 0.5)
    side.set_xlabel("$x$ (m)")
    side.set_ylabel("$z$ (m)")
    side.set_title("side view (from the robot's right)", fontsize=10)
    if scene is not None:
        _draw_scene_top(top, scene, q, tool)
    else:
        xy = np.column_stack([-centers[:, 1], centers[:, 0]])
        _draw_circles(top, xy, radii, labels)
        top.set_aspect("equal")
        top.set_xlim(-0.35, 0.35)
        top.set_ylim(-0.15, 0.45)
    top.plot(-points[:, 1], points[:, 0], "ko", ms=3, zorder=8)
    top.set_title("top view", fontsize=10)
    handles = [Line2D([], [], marker="o", ls="", color=_LINK_COLORS[k], label=lab, ms=8)
               for k, lab in (("RBicep", "upper arm"), ("RForeArm", "forearm"), ("r_wrist", "hand"),
                              ("tool", tool), ("torso", "torso, head, left arm"), ("body", "legs"))]
    handles.append(Line2D([], [], marker="o", ls="", color="k", label="tracked points", ms=4))
    fig.legend(handles=handles, loc="outside right center", fontsize=8)
    return fig


def checker_agreement(ref_contact, fast_contact, ref_clearance=None, fast_clearance=None,
                      cap: float = 0.05) -> Figure:
    """The fast checker against PyBullet: contact counts and clearances.

    Parameters
    ----------
    ref_contact, fast_contact : ndarray of bool, shape (N,)
        PyBullet's and the checker's answers on the same configurations.
    ref_clearance, fast_clearance : ndarray, shape (M,), optional
        Clearances (metres) of a subset, both capped at ``cap``.
    cap : float
        Clearance cap, metres.

    Returns
    -------
    matplotlib.figure.Figure
    """
    ref_contact, fast_contact = np.asarray(ref_contact, bool), np.asarray(fast_contact, bool)
    panels = 1 if ref_clearance is None else 2
    fig = Figure(figsize=(4.8 * panels, 3.8), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, panels))
    counts = {
        "both free": np.sum(~ref_contact & ~fast_contact),
        "both contact": np.sum(ref_contact & fast_contact),
        "false alarm": np.sum(~ref_contact & fast_contact),
        "missed": np.sum(ref_contact & ~fast_contact),
    }
    colors = ["#2e9d3a", "#d1495b", "#f2a900", "#000000"]
    ax = axes[0]
    bars = ax.bar(list(counts), list(counts.values()), color=colors)
    ax.bar_label(bars, fontsize=8)
    ax.set_ylabel("configurations")
    fa = counts["false alarm"] / max(np.sum(~ref_contact), 1)
    ax.set_title(f"{len(ref_contact)} random configurations: false alarms {100 * fa:.1f}% "
                 f"of the free", fontsize=9)
    ax.tick_params(axis="x", labelsize=8)
    if ref_clearance is not None:
        ax = axes[1]
        r, f = np.asarray(ref_clearance), np.asarray(fast_clearance)
        ax.plot([-0.01, cap], [-0.01, cap], "-", color="0.5", lw=1)
        ax.plot(r, f, ".", ms=3, color="#1f4fd1")
        ax.set_xlim(-0.01, cap + 0.002)
        ax.set_ylim(-0.01, cap + 0.002)
        ax.set_aspect("equal")
        ax.set_xlabel("PyBullet distance (m)")
        ax.set_ylabel("checker lower bound (m)")
        ax.set_title("clearance: the checker stays below the diagonal", fontsize=9)
    return fig


# ---------------------------------------------------------------------------
# Chapter 3: learning (features, alignment, statistics), Fig. 3.

_XYZ_COLORS = ("#1f4fd1", "#2e9d3a", "#d62728")   # x blue, y green, z red (Fig. 3's red vertical)


def _default_landmark(model) -> str:
    """The landmark a figure draws when none is named: the table, else the first scene landmark."""
    from dgmp.learning import features

    return "table" if "table" in model.landmarks else features.scene_landmarks(model.landmarks)[0]


def _landmark_block(model, landmark):
    """Column slice of ``landmark``'s feature block in the model's stacked feature vector."""
    if landmark not in model.landmarks:
        raise ValueError(f"landmark: {landmark!r} is not one of the model's {list(model.landmarks)}")
    return model.blocks[1 + model.landmarks.index(landmark)]


def _band(ax, t, mean, sd, color, label, k=2.0):
    """Mean line and a ±k·sd band."""
    ax.fill_between(t, mean - k * sd, mean + k * sd, color=color, alpha=0.25, lw=0)
    ax.plot(t, mean, color=color, lw=1.4, label=label)


def figure3(model, landmark=None, point=-1, section=None) -> Figure:
    """Figure 3: mean and ±2σ band of the joint angles (left) and of the tool point (right).

    The paper's Fig. 3 shows the table-cleaning model: the 6 joint-angle trajectories and the
    3-D end-effector (towel) trajectory over the aligned time, the vertical coordinate in red,
    with low variance in the middle (wiping) section.

    Parameters
    ----------
    model : dgmp.learning.model.TaskModel
        A learned model (``model.cov`` are the unbiased sample covariances, unregularised).
    landmark : str, optional
        Frame of the tool trajectory; default ``"table"`` if the model has it (its z is then the
        height above the table top), else the model's first landmark.
    point : int
        Which tracked point (default the last: the towel, or the spoon tip).
    section : slice, optional
        Slots to shade on both panels (e.g. the wiping section).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from dgmp.world import robot

    if landmark is None:
        landmark = _default_landmark(model)
    block = _landmark_block(model, landmark)
    n_points = len(robot.TOOLS[model.tool].points)
    p = range(n_points)[point]
    cols = np.arange(block.start + 3 * p, block.start + 3 * p + 3)
    k_block = 1 + model.landmarks.index(landmark)
    t = np.arange(model.T) * model.dt
    fig = Figure(figsize=(11.0, 4.2), layout="constrained")
    left, right = fig.subplots(1, 2)
    sd_q = np.sqrt(np.einsum("tii->ti", model.cov[0]))                    # sqrt diag Σ̂_t^θ
    colors = [f"C{j}" for j in range(6)]
    for j, name in enumerate(robot.JOINT_NAMES):
        _band(left, t, model.joint_mean[:, j], sd_q[:, j], colors[j], name)
    left.set_xlabel("aligned time (s)")
    left.set_ylabel("joint angle (rad)")
    left.set_title(f"joint angles: mean ± 2σ ({len(model.demo_names) or '?'} demonstrations)",
                   fontsize=10)
    left.legend(fontsize=7, ncols=2, loc="best")
    cov = model.cov[k_block]
    sd_x = np.sqrt(np.einsum("tii->ti", cov))[:, 3 * p: 3 * p + 3]
    point_name = robot.TOOLS[model.tool].point_names[p]
    for c, (axis, color) in enumerate(zip("xyz", _XYZ_COLORS)):
        _band(right, t, model.mean[:, cols[c]], sd_x[:, c], color, f"{axis}")
    right.axhline(0.0, color="0.6", lw=0.6, ls=":")
    right.set_xlabel("aligned time (s)")
    right.set_ylabel(f"{point_name} point in the {landmark} frame (m)")
    right.set_title(f"{point_name} trajectory: mean ± 2σ, vertical coordinate in red", fontsize=10)
    right.legend(fontsize=8, loc="best")
    if section is not None and section.stop > section.start:
        for ax in (left, right):
            ax.axvspan(t[section.start], t[section.stop - 1], color="0.85", zorder=0, lw=0)
    for ax in (left, right):
        ax.set_xlim(t[0], t[-1])
    return fig


def alignment_figure(demos, model, joints=None, landmark=None, point=-1) -> Figure:
    """The demonstrations before and after the temporal alignment.

    Top row: as recorded, over each demonstration's own time; bottom row: resampled onto the
    aligned time slots (the mean in black). Columns: two joint angles and the height (z in
    ``landmark``'s frame) of a tracked point.

    Parameters
    ----------
    demos : sequence of dgmp.learning.demos.Demonstration
        The demonstrations the model was learned from, in the same order.
    model : dgmp.learning.model.TaskModel
        Learned from ``demos`` (must hold ``aligned``).
    joints : (int, int), optional
        Joint indices to show; default the two whose mean moves the most.
    landmark : str, optional
        Frame of the height; default ``"table"`` if present, else the model's first landmark.
    point : int
        Tracked point whose height is shown (default the last: towel or spoon tip).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from dgmp.learning import features
    from dgmp.world import robot

    if model.aligned is None:
        raise ValueError("model: has no aligned demonstrations (model.aligned is None)")
    if len(demos) != len(model.aligned):
        raise ValueError(f"demos: {len(demos)} demonstrations, the model was learned from "
                         f"{len(model.aligned)}")
    if joints is None:
        span = np.ptp(model.joint_mean, axis=0)
        joints = tuple(int(j) for j in np.sort(np.argsort(span)[-2:]))
    if landmark is None:
        landmark = _default_landmark(model)
    block = _landmark_block(model, landmark)
    p = range(len(robot.TOOLS[model.tool].points))[point]
    zcol = block.start + 3 * p + 2
    point_name = robot.TOOLS[model.tool].point_names[p]
    cols = [*joints, zcol]
    labels = [f"{robot.JOINT_NAMES[j]} (rad)" for j in joints] + \
             [f"{point_name} height in the {landmark} frame (m)"]
    t_al = np.arange(model.T) * model.dt
    fig = Figure(figsize=(12.0, 6.0), layout="constrained")
    axes = fig.subplots(2, 3, sharey="col")
    for i, d in enumerate(demos):
        X = features.motion_features(d.q, d.landmarks, model.landmarks, model.tool)
        for c, col in enumerate(cols):
            axes[0, c].plot(d.t - d.t[0], X[:, col], lw=0.9, color=f"C{i % 10}", label=d.name)
            axes[1, c].plot(t_al, model.aligned[i, :, col], lw=0.9, color=f"C{i % 10}")
    for c, (col, label) in enumerate(zip(cols, labels)):
        axes[1, c].plot(t_al, model.mean[:, col], color="k", lw=1.6, ls="--", label="mean")
        axes[0, c].set_title(label, fontsize=9)
        axes[1, c].set_xlabel("aligned time (s)")
        axes[0, c].set_xlabel("recorded time (s)")
    axes[0, 0].set_ylabel("before alignment")
    axes[1, 0].set_ylabel("after alignment")
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].legend(fontsize=7)
    return fig


def alignment_rounds_figure(model, tol=None) -> Figure:
    """Convergence of the iterative alignment: warp change and DTW cost per round.

    Parameters
    ----------
    model : dgmp.learning.model.TaskModel or dict of str to TaskModel
        A learned model (``model.history``: one ``align.RoundRecord`` per round), or several
        keyed by a label (e.g. ``{"cleaning": m1, "sugar": m2}``), drawn together.
    tol : float, optional
        The convergence threshold (``LearnOptions.tol``, slots) to draw.

    Returns
    -------
    matplotlib.figure.Figure
    """
    models = model if isinstance(model, dict) else {"": model}
    for label, m in models.items():
        if not m.history:
            raise ValueError(f"model{f' {label!r}' if label else ''}: has no alignment history "
                             f"(model.history is empty)")
    fig = Figure(figsize=(9.5, 3.6), layout="constrained")
    a, b = fig.subplots(1, 2)
    last = 1
    titles = []
    for k, (label, m) in enumerate(models.items()):
        h = m.history
        rounds = np.array([r.round for r in h])
        mean_change = np.array([r.mean_change for r in h])
        max_change = np.array([r.max_change for r in h])
        cost = np.array([r.total_cost for r in h])
        weighted = np.array([r.metric == "mahalanobis" for r in h])
        later = rounds > 1
        color = f"C{k}" if label else "#1f4fd1"
        prefix = f"{label}: " if label else ""
        a.semilogy(rounds[later], mean_change[later], "o-", color=color,
                   label=f"{prefix}mean |Δg_i|")
        a.semilogy(rounds[later], max_change[later], "s--", color=color, alpha=0.6,
                   label=f"{prefix}max |Δg_i|")
        b.plot(rounds[weighted], cost[weighted] / cost[weighted][0] if label else cost[weighted],
               "o-", color=color, label=label or None)
        last = max(last, int(rounds[-1]))
        titles.append(f"{prefix}{m.rounds} rounds, {'converged' if m.converged else 'not converged'}")
    if tol is not None:
        a.axhline(tol, color="#d62728", lw=1, ls=":", label=f"tolerance {tol:g} slots")
    for ax in (a, b):
        ax.set_xlabel("alignment round")
        ax.set_xticks(np.arange(1, last + 1))
        ax.set_xlim(0.5, last + 0.5)
    a.set_ylabel("warp change since the last round (slots)")
    a.set_title("; ".join(titles), fontsize=9)
    fig.legend(*a.get_legend_handles_labels(), loc="outside lower center", fontsize=7,
               ncols=min(len(a.get_lines()), 5))
    if len(models) > 1 or next(iter(models)):
        b.set_ylabel("weighted-DTW cost / its round-2 value")
        b.legend(fontsize=8)
    else:
        b.set_ylabel("total weighted-DTW cost")
    b.set_title("DTW cost under each round's own weights\n(they change every round; round 1 is "
                "Euclidean)", fontsize=9)
    return fig


def spoon_tilt_figure(model, landmark="chair", carry=None) -> Figure:
    """The spoon's tilt is a low-variance feature while carrying; its height is not.

    (a) the tilt (angle of hand-to-tip from horizontal) of every aligned demonstration;
    (b) the carrying height (hand point z); (c) the spread across demonstrations, over time, of
    the tip-minus-hand height (what tilting changes) and of the hand height (what raising
    changes), both from the model's covariance of the 6-D hand+tip feature in ``landmark``'s
    frame.

    Parameters
    ----------
    model : dgmp.learning.model.TaskModel
        A spoon model holding ``aligned``.
    landmark : str
        A level landmark (z vertical): default ``"chair"``, the robot-fixed frame.
    carry : slice, optional
        Slots of the carry to shade; default the longest run in which every demonstration holds
        the spoon within 5 degrees of level (:func:`dgmp.learning.features.level_section`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from dgmp.learning import features

    if model.tool != "spoon":
        raise ValueError(f"model: spoon_tilt_figure needs a spoon model, got tool {model.tool!r}")
    if model.aligned is None:
        raise ValueError("model: has no aligned demonstrations (model.aligned is None)")
    block = _landmark_block(model, landmark)
    P = model.aligned[:, :, block]                                      # (N, T, 6) hand, tip
    tilt = features.spoon_tilt(P)                                       # (N, T) radians
    if carry is None:
        carry = features.level_section(tilt, np.deg2rad(5.0))
    S = model.cov[1 + model.landmarks.index(landmark)]                  # Σ̂_t, (T, 6, 6)
    u = np.array([0, 0, -1, 0, 0, 1.0])                                 # tip z - hand z
    sd_dz = np.sqrt(np.einsum("i,tij,j->t", u, S, u))
    sd_h = np.sqrt(S[:, 2, 2])
    t = np.arange(model.T) * model.dt
    fig = Figure(figsize=(13.0, 3.8), layout="constrained")
    a, b, c = fig.subplots(1, 3)
    for i in range(len(P)):
        a.plot(t, np.rad2deg(tilt[i]), lw=0.8, color=f"C{i % 10}")
        b.plot(t, P[i, :, 2], lw=0.8, color=f"C{i % 10}")
    a.set_ylabel("spoon tilt (deg, tip up > 0)")
    a.set_title("(a) tilt of each aligned demonstration", fontsize=10)
    b.set_ylabel(f"hand height in the {landmark} frame (m)")
    b.set_title("(b) carrying height of each demonstration", fontsize=10)
    c.semilogy(t, 1e3 * sd_dz, color="#d62728", label="σ of tip − hand height (tilt)")
    c.semilogy(t, 1e3 * sd_h, color="#1f4fd1", label="σ of hand height")
    c.set_ylabel("standard deviation across demonstrations (mm)")
    c.set_title("(c) spread of tilt vs. height", fontsize=10)
    c.legend(fontsize=8)
    for ax in (a, b, c):
        ax.set_xlabel("aligned time (s)")
        ax.set_xlim(t[0], t[-1])
        if carry.stop > carry.start:
            ax.axvspan(t[carry.start], t[carry.stop - 1], color="0.88", zorder=0, lw=0)
    if carry.stop > carry.start:
        c.text(0.5 * (t[carry.start] + t[carry.stop - 1]), c.get_ylim()[1], "carry",
               ha="center", va="top", fontsize=8, color="0.35")
    return fig


# ---------------------------------------------------------------------------
# Chapter 2: the demonstrations.

def _phase_spans(ax, phases, names, alpha=0.10):
    """Shade the named phases of one demonstration (start, end seconds) on a time axis."""
    colors = {"dip": "#1f77b4", "scoop": "#1f77b4", "carry": "#2ca02c", "pour": "#d62728",
              "wipe": "#2ca02c", "lower": "#1f77b4", "lift": "#1f77b4"}
    for name in names:
        if name in phases:
            a, b = phases[name]
            ax.axvspan(a, b, color=colors.get(name, "0.5"), alpha=alpha, lw=0, zorder=0)


def demo_joints_figure(demos, shade: int | None = 0) -> Figure:
    """The recorded joint angles of every demonstration over time, one panel per joint.

    Parameters
    ----------
    demos : sequence of dgmp.learning.demos.Demonstration
        Overlaid, one colour each, on their own (unaligned) time axes.
    shade : int, optional
        Index of the demonstration whose constrained phases (dip/scoop, carry, pour; lower,
        wipe, lift) are shaded; None for no shading.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from dgmp.world import robot

    fig = Figure(figsize=(12.5, 6.2), layout="constrained")
    axes = fig.subplots(2, 3, sharex=True).ravel()
    for j, ax in enumerate(axes):
        for i, d in enumerate(demos):
            ax.plot(d.t, np.degrees(d.q[:, j]), lw=1.0, color=f"C{i % 10}", label=d.name)
        ax.set_title(robot.JOINT_NAMES[j], fontsize=10)
        ax.axhline(np.degrees(robot.LOWER[j]), color="0.6", lw=0.7, ls=":")
        ax.axhline(np.degrees(robot.UPPER[j]), color="0.6", lw=0.7, ls=":")
        if shade is not None and demos[shade].phases:
            _phase_spans(ax, demos[shade].phases, ("dip", "scoop", "carry", "pour", "lower",
                                                   "wipe", "lift"))
        if j % 3 == 0:
            ax.set_ylabel("angle (deg)")
        if j >= 3:
            ax.set_xlabel("time (s)")
    axes[0].legend(fontsize=7, ncol=2, loc="best")
    return fig


def demo_paths_figure(demos, scene=None, point: int = -1) -> Figure:
    """The tool paths of the demonstrations in 3-D and from above.

    Parameters
    ----------
    demos : sequence of dgmp.learning.demos.Demonstration
    scene : Scene, optional
        Drawn in the top view (table, bowl, cup); default the nominal scene of the
        demonstrations' task.  Every demonstration's own bowl (sugar) is outlined.
    point : int
        Which tracked point to draw (default the last: the spoon tip or the towel point).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.patches import Circle

    from dgmp.world import robot, tasks
    from dgmp.world.scene import BOWL

    if scene is None:
        scene = tasks.nominal_scene(demos[0].task)
    fig = Figure(figsize=(12.5, 5.4), layout="constrained")
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    xy = _draw_scene_top(ax2, scene, None, demos[0].tool)
    for i, d in enumerate(demos):
        p = robot.tool_points(d.q, d.tool)[:, point]
        color = f"C{i % 10}"
        ax3.plot(p[:, 0], p[:, 1], p[:, 2], lw=1.0, color=color, label=d.name)
        w = xy(p)
        ax2.plot(w[:, 0], w[:, 1], lw=1.0, color=color, zorder=8)
        if "bowl" in d.landmarks:
            b = xy(d.landmarks["bowl"].position)[0]
            ax2.add_patch(Circle(b, BOWL.radius, fill=False, ec=color, lw=0.8, ls="--", zorder=7))
    h = scene.table.height
    (x0, x1), (y0, y1) = scene.table.x_range, scene.table.y_range
    X, Y = np.meshgrid([x0, x1], [y0, y1])
    ax3.plot_surface(X, Y, np.full_like(X, h), color="#c9a47a", alpha=0.25)
    for vessel, pose in scene.vessels():
        a = np.linspace(0, 2 * np.pi, 60)
        c = pose.position
        for z in (0.0, vessel.height):
            ax3.plot(c[0] + vessel.radius * np.cos(a), c[1] + vessel.radius * np.sin(a),
                     np.full_like(a, c[2] + z), color="0.35", lw=0.8)
    allp = np.vstack([robot.tool_points(d.q, d.tool)[:, point] for d in demos])
    lo = np.minimum(allp.min(axis=0), [0.0, y0 + 0.15, 0.0]) - 0.02
    hi = np.maximum(allp.max(axis=0), [x1, 0.15, h + 0.1]) + 0.02
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)")
    ax3.view_init(elev=28, azim=-135)
    ax3.set_xlim(lo[0], hi[0])
    ax3.set_ylim(lo[1], hi[1])
    ax3.set_zlim(lo[2], hi[2])
    ax3.set_box_aspect(tuple(hi - lo))
    page = xy(allp)                                                  # top view: show every path
    ax2.set_xlim(min(ax2.get_xlim()[0], page[:, 0].min() - 0.02),
                 max(ax2.get_xlim()[1], page[:, 0].max() + 0.02))
    ax3.legend(fontsize=7, loc="upper left")
    name = robot.TOOLS[demos[0].tool].point_names[point]
    ax3.set_title(f"{name} paths, 3-D", fontsize=10)
    bowls = " (dashed: each demonstration's bowl)" if "bowl" in demos[0].landmarks else ""
    ax2.set_title(f"{name} paths from above{bowls}", fontsize=10)
    return fig


def demo_constraints_figure(demos) -> Figure:
    """What the demonstrations keep and what they vary, per demonstration over time.

    Sugar: (a) the spoon tilt (hand-to-tip from horizontal) and (b) the tip height above the
    table, each demonstration's carry drawn bold.  Cleaning: (a) the towel point's height above
    the table and (b) the distance travelled along the S-shaped wipe, each wipe drawn bold.

    Parameters
    ----------
    demos : sequence of dgmp.learning.demos.Demonstration
        With ``phases`` (generated by :func:`dgmp.learning.demos.demonstrate`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from dgmp.learning import demos as demos_mod
    from dgmp.world import robot, tasks

    table = tasks.TABLE.height
    fig = Figure(figsize=(12.5, 3.8), layout="constrained")
    a, b = fig.subplots(1, 2)
    spoon = demos[0].tool == "spoon"
    key = "carry" if spoon else "wipe"
    for i, d in enumerate(demos):
        color = f"C{i % 10}"
        p = robot.tool_points(d.q, d.tool)
        if spoon:
            ya, yb = np.degrees(demos_mod.spoon_tilt(d.q)), p[:, 1, 2] - table
        else:
            ya = 1e3 * (p[:, 0, 2] - table)
            yb = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p[:, 0, :2], axis=0), axis=1))]
        m = np.zeros(len(d.t), bool)
        if key in d.phases:
            s, e = d.phases[key]
            m = (d.t >= s) & (d.t <= e)
            if not spoon:
                yb = np.clip(yb - yb[np.argmax(m)], 0.0, None) * (d.t >= s)
                yb = np.where(d.t > e, yb[np.flatnonzero(m)[-1]], yb)
        for ax, y in ((a, ya), (b, yb)):
            ax.plot(d.t, y, lw=0.7, color=color, alpha=0.5)
            ax.plot(np.where(m, d.t, np.nan), np.where(m, y, np.nan), lw=2.0, color=color,
                    label=d.name if ax is a else None)
    if spoon:
        a.axhline(np.degrees(demos_mod.MAX_TILT), color="k", lw=0.8, ls="--")
        a.set_ylabel("spoon tilt (deg)")
        a.set_title("(a) tilt: below 10 deg in every carry (bold)", fontsize=10)
        b.set_ylabel("tip height above the table (m)")
        b.set_title("(b) tip height: the carrying height varies", fontsize=10)
    else:
        a.set_ylabel("towel point above the table (mm)")
        a.set_ylim(-5, 100)
        a.set_title("(a) towel height: on the table in every wipe (bold)", fontsize=10)
        b.set_ylabel("distance wiped along the S (m)")
        b.set_title("(b) progress along the S: each demonstration has its own speed", fontsize=10)
    for ax in (a, b):
        ax.set_xlabel("time (s)")
    a.legend(fontsize=7, ncol=2)
    return fig


def grain_figure(result, title: str = "") -> Figure:
    """The sugar-grain simulation of one trajectory: where the grains are over time and at the end.

    Parameters
    ----------
    result : dgmp.world.sim.SugarResult
        From :func:`dgmp.world.sim.simulate_sugar` with ``record=True``.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = Figure(figsize=(12.5, 3.8), layout="constrained")
    a, b = fig.subplots(1, 2, width_ratios=(1.6, 1.0))
    h = result.history
    if h is not None:
        for key, color in (("spoon", "#7f7f7f"), ("cup", "#d62728"), ("bowl", "#1f77b4"),
                           ("spilled", "#ff7f0e")):
            a.plot(h["t"], h[key], lw=1.4, color=color, label=f"in the {key}" if key != "spilled"
                   else "elsewhere (falling or spilled)")
        a.axvline(result.fill_time, color="k", lw=0.8, ls=":")
        a.annotate("spoon filled", (result.fill_time, result.n_grains), fontsize=8,
                   xytext=(4, -12), textcoords="offset points")
    a.set_xlabel("time (s)")
    a.set_ylabel("grains")
    a.legend(fontsize=8)
    a.set_title(f"(a) {result.n_grains} grains: {result.in_cup} in the cup, {result.spilled} "
                f"spilled, {result.in_spoon} left in the spoon", fontsize=10)
    P = result.final_positions
    if P is not None:
        colors = {"cup": "#d62728", "spoon": "#7f7f7f", "bowl": "#1f77b4", "spilled": "#ff7f0e"}
        for where in ("cup", "spoon", "bowl", "spilled"):
            m = np.asarray(result.where) == where
            if m.any():
                b.scatter(-P[m, 1], P[m, 0], s=12, color=colors[where], label=where, zorder=3)
        from matplotlib.patches import Circle

        for name, (c, r) in result.vessels.items():
            b.add_patch(Circle((-c[1], c[0]), r, fill=False, ec="0.3", lw=1.0))
            b.annotate(name, (-c[1], c[0] + r + 0.006), ha="center", fontsize=8)
        b.set_aspect("equal")
        b.set_xlabel("$-y$ (m)")
        b.set_ylabel("$x$ (m)")
        b.legend(fontsize=8)
    b.set_title("(b) grains at the end, from above", fontsize=10)
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def figure8(panels, tool: str = "spoon", point: int = -1, max_samples: int = 3000) -> Figure:
    """Figure 8: test cases from above, the demonstrated mean, the MC-RRM plan and its samples.

    Top row: the scene from above with the spoon tip of the guiding path (the demonstrations'
    time-aligned mean, red), of the MC-RRM plan (green) and of the planner's samples projected
    into the workspace by forward kinematics (blue dots). Bottom row: the tip's height against
    the aligned slot for both, with the obstacle's top, shaded where the plan is over the
    obstacle.

    Parameters
    ----------
    panels : sequence of dict
        One column each, keys ``scene``, ``guide`` (T, 6), ``plan_q`` (K, 6) and ``plan_slots``
        (K,) (the plan on the aligned axis), ``samples`` (M, 6) joint-space samples (may be
        empty), ``title`` (str).
    tool : str
    point : int
        Which tool point to draw (default the last: the spoon tip).
    max_samples : int
        At most this many samples drawn per panel (evenly spaced).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from dgmp.judging import evaluate
    from dgmp.world import robot

    n = len(panels)
    fig = Figure(figsize=(4.2 * n, 7.4), layout="constrained")
    axes = np.atleast_2d(fig.subplots(2, n, height_ratios=[1.6, 1.0], squeeze=False))
    for i, p in enumerate(panels):
        scene = p["scene"]
        ax, bx = axes[0, i], axes[1, i]
        xy = _draw_scene_top(ax, scene, None, tool)
        g = robot.tool_points(p["guide"], tool)[:, point]
        c = robot.tool_points(p["plan_q"], tool)[:, point]
        s = np.asarray(p.get("samples", np.zeros((0, 6))))
        if len(s) > max_samples:
            s = s[np.linspace(0, len(s) - 1, max_samples).astype(int)]
        if len(s):
            sp = xy(robot.tool_points(s, tool)[:, point])
            ax.plot(sp[:, 0], sp[:, 1], ".", color="#1f4fd6", ms=1.2, alpha=0.35, zorder=6,
                    label="MC-RRM samples")
        gp, cp = xy(g), xy(c)
        ax.plot(gp[:, 0], gp[:, 1], "-", color="#d62728", lw=1.6, zorder=7,
                label="demonstrations' mean (guiding path)")
        ax.plot(cp[:, 0], cp[:, 1], "-", color="#2ca02c", lw=1.8, zorder=8, label="MC-RRM plan")
        ax.set_title(p.get("title", ""), fontsize=10)
        if i:
            ax.set_ylabel("")
        slots = np.asarray(p["plan_slots"])
        bx.plot(np.arange(len(g)), g[:, 2], color="#d62728", lw=1.4, label="guiding path")
        bx.plot(slots, c[:, 2], color="#2ca02c", lw=1.6, label="MC-RRM plan")
        for ob, info in zip(scene.obstacles, evaluate.obstacle_passage(scene, p["plan_q"], tool)):
            bx.axhline(evaluate.obstacle_top(ob), color="#2e9d3a", ls="--", lw=1.0,
                       label=f"top of the {ob.name}")
            _shade_slots(bx, np.isin(np.arange(len(g)), slots[info["over"]]), color="#2e9d3a",
                         label=f"plan over the {ob.name}" if info["over"].any() else None)
        bx.axhline(scene.table.height, color="#7a5a3a", lw=1.0, label="table")
        bx.set_xlabel("aligned time slot")
        bx.set_ylabel("spoon tip height (m)" if not i else "")
        if not i:
            ax.legend(fontsize=7, loc="lower left")
            bx.legend(fontsize=7, loc="upper right")
    return fig


def figure9_top(scene, paths: dict, lifted=None, tolerance=None, towel_radius=None) -> Figure:
    """Figure 9 from above: the wiped path of the towel point around a novel obstacle.

    Parameters
    ----------
    scene : dgmp.world.scene.Scene
        The cleaning scene with its obstacle (drawn with its footprint and, dotted, the
        footprint grown by ``towel_radius``, where the towel's centre cannot go low).
    paths : dict of str to ndarray, shape (K, 3)
        Towel-point paths during the wipe, world frame, metres, in drawing order; the labels
        ``"demonstration mean"``, ``"guiding path"`` and ``"MC-RRM plan"`` get the paper's
        colours (red, dashed grey, green), others the default cycle.
    lifted : ndarray of bool, shape (K,), optional
        For the path labelled ``"MC-RRM plan"`` (else the last one): points where the towel is
        off the table (drawn as open circles).
    tolerance : float, optional
        The on-table tolerance, metres (for the legend).
    towel_radius : float, optional
        Radius of the towel clump, metres.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.patches import Circle

    def xy(p):                      # world (x, y) -> page (-y, x): the robot faces up
        p = np.atleast_2d(p)
        return np.column_stack([-p[:, 1], p[:, 0]])

    style = {"demonstration mean": dict(color="#d62728", lw=2.4, ls="-"),
             "guiding path": dict(color="#555555", lw=1.4, ls="--"),
             "MC-RRM plan": dict(color="#2ca02c", lw=1.8, ls="-")}
    fig = Figure(figsize=(5.6, 4.6), layout="constrained")
    ax = fig.subplots()
    t = scene.table
    allp = np.vstack([xy(p) for p in paths.values()])
    for ob in scene.obstacles:
        c = xy(ob.pose.position)[0]
        if ob.shape in ("cylinder", "sphere"):
            r = float(ob.size["radius"])
            ax.add_patch(Circle(c, r, facecolor="#2e9d3a", alpha=0.6, zorder=2,
                                label=f"{ob.name} footprint"))
            if towel_radius:
                ax.add_patch(Circle(c, r + towel_radius, fill=False, ls=":", color="#2e9d3a",
                                    zorder=2, label=f"{ob.name} + towel radius"))
        allp = np.vstack([allp, c[None]])
    for k, (label, p) in enumerate(paths.items()):
        q = xy(p)
        ax.plot(q[:, 0], q[:, 1], zorder=4 + k, label=label, **style.get(label, {}))
    if lifted is not None and np.any(lifted):
        q = xy(paths.get("MC-RRM plan", list(paths.values())[-1]))[np.asarray(lifted, bool)]
        tol = "" if tolerance is None else f" (> {1e3 * tolerance:g} mm)"
        ax.plot(q[:, 0], q[:, 1], "o", mfc="none", mec="#1a6e1a", ms=3.5, zorder=9,
                label=f"plan: towel lifted{tol}")
    first = xy(list(paths.values())[0][0])[0]
    ax.annotate("start", first, xytext=(6, 6), textcoords="offset points", fontsize=8)
    lo, hi = allp.min(axis=0) - 0.03, allp.max(axis=0) + 0.03
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(max(lo[1], t.x_range[0] - 0.01), hi[1])
    ax.set_aspect("equal")
    ax.set_facecolor("#e9dcc9")
    ax.set_xlabel("$-y$ (m): robot's right is to the right")
    ax.set_ylabel("$x$ (m): forward, away from the robot")
    ax.legend(fontsize=7, loc="best")
    return fig


def towel_height_figure(curves: dict, wipe=None, tolerance=None, dt=None, blocked=None) -> Figure:
    """The towel point's height above the table top over the aligned time.

    Parameters
    ----------
    curves : dict of str to (ndarray (K,), ndarray (K,))
        Per label: aligned slots and heights above the table top, metres (e.g. the guiding path
        and the MC-RRM plan); ``"guiding path"`` is drawn dashed grey, ``"MC-RRM plan"`` green.
    wipe : slice, optional
        The wiping section, shaded.
    tolerance : float, optional
        The on-table tolerance, metres, drawn as a band around the table surface.
    dt : float, optional
        Seconds per slot (adds a top axis in seconds).
    blocked : ndarray of bool, shape (T,), optional
        Slots where the guiding path collides, shaded red.

    Returns
    -------
    matplotlib.figure.Figure
    """
    style = {"guiding path": dict(color="#222222", lw=1.2, ls="--", zorder=6),
             "MC-RRM plan": dict(color="#2ca02c", lw=2.2, ls="-", zorder=4)}
    fig = Figure(figsize=(8.0, 3.8), layout="constrained")
    axes = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.3, 1.0]})
    for j, ax in enumerate(axes):
        if wipe is not None:
            ax.axvspan(wipe.start - 0.5, wipe.stop - 0.5, color="#999999", alpha=0.15, lw=0,
                       label="wiping section")
        if tolerance is not None:
            ax.axhspan(-1e3 * tolerance, 1e3 * tolerance, color="#7a5a3a", alpha=0.18, lw=0,
                       label=f"on the table (±{1e3 * tolerance:g} mm)")
        if blocked is not None:
            _shade_slots(ax, blocked, label="guiding path in collision")
        ax.axhline(0.0, color="#7a5a3a", lw=1.0, label="table surface")
        for label, (s, h) in curves.items():
            ax.plot(np.asarray(s), 1e3 * np.asarray(h), label=label,
                    **style.get(label, dict(lw=1.3, zorder=5)))
        ax.set_xlabel("aligned time slot")
    axes[0].set_ylabel("towel point above the table top (mm)")
    axes[0].set_title("whole motion", fontsize=10)
    if wipe is not None:
        pad = max(5, (wipe.stop - wipe.start) // 20)
        axes[1].set_xlim(wipe.start - pad, wipe.stop + pad)
        hs = [1e3 * np.asarray(h)[(np.asarray(s) >= wipe.start) & (np.asarray(s) < wipe.stop)]
              for s, h in curves.values()]
        top = max([float(x.max()) for x in hs if x.size] + [5.0])
        axes[1].set_ylim(-max(10.0, 1e3 * (tolerance or 0) * 2), top * 1.1 + 2)
    axes[1].set_title("the wiping section", fontsize=10)
    if dt is not None:
        sec = axes[0].secondary_xaxis("top", functions=(lambda s: s * dt, lambda x: x / dt))
        sec.set_xlabel("aligned time (s)", fontsize=8)
    axes[0].legend(fontsize=7, loc="lower center")
    return fig


def loop_plans_figure(problem, plans: dict, obstacles, titles=None) -> Figure:
    """The looping 2-D problem: each plan drawn over the guiding path, both coloured by slot.

    A plan whose slots agree with the guide shows the same colour as the guide where it runs
    beside it; a plan that jumps in time shows late colours on the early part of the path.

    Parameters
    ----------
    problem : dgmp.problem.PlanningProblem
        A 2-D problem (e.g. ``dgmp.world.planar.hairpin_problem()``).
    plans : dict of str -> dgmp.problem.Plan
        Solved plans, one panel each, in order.
    obstacles : sequence of ndarray, shape (V_i, 2)
        Polygons, for drawing.
    titles : sequence of str, optional
        Panel titles; default the dictionary keys.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize
    from matplotlib.patches import Polygon

    if problem.dim != 2:
        raise ValueError(f"problem: loop_plans_figure needs a 2-D problem, got D={problem.dim}")
    titles = list(plans) if titles is None else list(titles)
    n = len(plans)
    fig = Figure(figsize=(3.6 * n + 0.8, 3.9), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, n))
    norm = Normalize(0, problem.T - 1)
    cmap = "viridis"
    g = problem.guide
    for ax, (key, plan), title in zip(axes, plans.items(), titles):
        for P in obstacles:
            ax.add_patch(Polygon(np.asarray(P), closed=True, facecolor="#2e9d3a", alpha=0.45,
                                 edgecolor="#2e9d3a", zorder=1))
        ax.scatter(g[:, 0], g[:, 1], c=np.arange(problem.T), cmap=cmap, norm=norm, s=9,
                   alpha=0.35, zorder=2, label="guiding path")
        if plan.solved:
            seg = np.stack([plan.q[:-1], plan.q[1:]], axis=1)
            lc = LineCollection(seg, cmap=cmap, norm=norm, linewidths=2.6, zorder=4)
            lc.set_array(plan.t[1:])
            ax.add_collection(lc)
            if len(plan.path_nodes) and len(plan.node_times):
                X = plan.nodes[plan.path_nodes]
                ax.scatter(X[:, 0], X[:, 1], c=plan.node_times[plan.path_nodes], cmap=cmap,
                           norm=norm, s=14, edgecolors="k", linewidths=0.4, zorder=5)
        ax.plot(*g[0], "ko", ms=5, zorder=6)
        ax.plot(*g[-1], "k*", ms=9, zorder=6)
        ax.set_xlim(problem.lower[0], problem.upper[0])
        ax.set_ylim(problem.lower[1], problem.upper[1])
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("$x_1$")
    axes[0].set_ylabel("$x_2$")
    from matplotlib.cm import ScalarMappable
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=list(axes), shrink=0.8,
                 label="time slot t")
    return fig


def time_index_figure(problem, plans: dict, colors: dict | None = None) -> Figure:
    """Time alignment along each plan: slot against distance travelled, and the lag per slot.

    Left: the slot of every executed configuration against the C-space distance travelled so
    far; the guiding path itself is the dashed reference. A time jump (one edge spanning many
    slots while the configuration barely moves) is a near-vertical rise. Right: the distance
    from each executed configuration to the guide point of its own slot.

    Parameters
    ----------
    problem : dgmp.problem.PlanningProblem
    plans : dict of str -> dgmp.problem.Plan
        Solved plans (any dimension).
    colors : dict of str -> colour, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = Figure(figsize=(10.0, 3.8), layout="constrained")
    ax, bx = fig.subplots(1, 2)
    g = problem.guide
    sg = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(g, axis=0), axis=1))])
    ax.plot(sg, np.arange(problem.T), "k--", lw=1.0, label="guiding path")
    for i, (name, plan) in enumerate(plans.items()):
        if not plan.solved:
            continue
        c = None if colors is None else colors.get(name)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(plan.q, axis=0), axis=1))])
        line, = ax.plot(s, plan.t, lw=1.8, color=c, label=name)
        lag = np.linalg.norm(plan.q - g[plan.t], axis=1)
        bx.plot(plan.t, lag, lw=1.4, color=line.get_color(), label=name)
    ax.set_xlabel("distance travelled in C-space (joint units)")
    ax.set_ylabel("time slot t")
    ax.legend(fontsize=8)
    bx.set_xlabel("time slot t")
    bx.set_ylabel(r"$|q(t) - \mathrm{guide}[t]|$ (joint units)")
    bx.legend(fontsize=8)
    return fig


def convergence_seconds(plans: dict, budget: float | None = None, floor: float | None = None,
                        colors: dict | None = None, title: str | None = None) -> Figure:
    """Best path cost against wall-clock seconds for several anytime planners on one case.

    Each plan's ``history`` (samples or iterations, best cost, seconds) is drawn as a step
    function from its first solution to its end; a planner that never found a path is listed
    in the legend as "no path".

    Parameters
    ----------
    plans : dict of str to dgmp.problem.Plan
        Label -> plan (MC-RRM, the OMPL planners of ``dgmp.planning.peers``, ...).
    budget : float, optional
        The wall-clock budget, seconds (a vertical line).
    floor : float, optional
        A lower bound of every path's cost (e.g. the guiding path's cost; a dashed line).
    colors : dict of str to colour, optional
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    if not plans:
        raise ValueError("plans: expected at least one plan")
    fig = Figure(figsize=(6.8, 4.2), layout="constrained")
    ax = fig.subplots()
    for k, (label, plan) in enumerate(plans.items()):
        color = (colors or {}).get(label, f"C{k}")
        hist = [h for h in plan.history if np.isfinite(h[1])]
        if not plan.solved or not hist:
            ax.plot([], [], color=color, lw=2.0, label=f"{label}: no path")
            continue
        s = np.array([max(h[2], 1e-3) for h in hist] + [max(plan.seconds, 1e-3)])
        c = np.array([h[1] for h in hist] + [hist[-1][1]])
        ax.step(s, c, where="post", color=color, lw=2.0,
                label=f"{label}: {plan.cost:.4g} at {plan.seconds:.1f} s")
        ax.plot(s[:1], c[:1], "o", color=color, ms=5)
    if budget is not None:
        ax.axvline(budget, color="0.4", lw=1.0, ls=":", label=f"budget {budget:g} s")
    if floor is not None:
        ax.axhline(floor, color="k", lw=1.0, ls="--", label="guiding path (lower bound)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wall-clock seconds")
    ax.set_ylabel("best path cost")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    return fig


def repose_figure(pile, target: float, tolerance: float) -> Figure:
    """The calibration pile: its grains from the side and its surface profile with the fitted flank.

    Parameters
    ----------
    pile : dgmp.world.sim.Pile
        From :func:`dgmp.world.sim.pour_pile`.
    target, tolerance : float
        The published angle of repose and the calibration's tolerance, degrees.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from dgmp.world.sim import GRAIN_RADIUS as GRAIN_R

    fig = Figure(figsize=(11.5, 3.6), layout="constrained")
    a, b = fig.subplots(1, 2, width_ratios=(1.3, 1.0))
    P = pile.positions
    c = np.median(P[:, :2], axis=0)
    near = np.abs(P[:, 1] - c[1]) < 0.004
    a.scatter(1000 * (P[~near, 0] - c[0]), 1000 * P[~near, 2], s=6, color="0.8")
    a.scatter(1000 * (P[near, 0] - c[0]), 1000 * P[near, 2], s=10, color="#c98b2b",
              label="grains within 4 mm of the axis plane")
    a.set_aspect("equal")
    a.set_xlabel("x (mm)")
    a.set_ylabel("z (mm)")
    a.legend(fontsize=8, loc="upper right")
    a.set_title(f"(a) {len(P)} grains poured onto the table", fontsize=10)
    rad = 1000 * np.hypot(*(P[:, :2] - c).T)
    b.scatter(rad, 1000 * (P[:, 2] + GRAIN_R), s=5, color="0.8", label="all grains (top)")
    r = 1000 * pile.radius
    b.scatter(r, 1000 * pile.height, s=10, color="#c98b2b", label="surface grains on the flank")
    slope, icpt = pile.fit
    rr = np.linspace(0, rad.max(), 50)
    fit = slope * rr + 1000 * icpt
    b.plot(rr, np.where(fit > 0, fit, np.nan), "k--", lw=1.2, label=f"flank fit: {pile.angle:.1f} deg")
    mid = np.median(r)
    hm = slope * mid + 1000 * icpt
    for ang, ls in ((target, "-"), (target - tolerance, ":"), (target + tolerance, ":")):
        line = hm - np.tan(np.radians(ang)) * (rr - mid)
        b.plot(rr, np.where(line > 0, line, np.nan), color="#1f77b4", ls=ls, lw=1.0,
               label=f"published {target:g} deg (+-{tolerance:g})" if ls == "-" else None)
    b.set_ylim(0, 1.25 * 1000 * (P[:, 2].max() + GRAIN_R))
    b.set_xlabel("distance from the pile's axis (mm)")
    b.set_ylabel("grain top height (mm)")
    b.legend(fontsize=8)
    b.set_title(f"(b) angle of repose {pile.angle:.1f} deg", fontsize=10)
    return fig


def tilt_spill_figure(curves, measured=None) -> Figure:
    """Fraction of a level teaspoonful spilled against the spoon's static tilt.

    Parameters
    ----------
    curves : dict of str to dgmp.judging.sugar.TiltSpill
        The committed curves by axis (``roll``, ``pitch``).
    measured : list of dgmp.judging.sugar.TiltSpill, optional
        Points measured afresh, drawn on top.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = Figure(figsize=(6.8, 4.0), layout="constrained")
    ax = fig.subplots()
    labels = {"roll": "roll about the long axis (over the side)",
              "pitch": "pitch about the cross axis (over the tip)"}
    colors = {"roll": "#1f77b4", "pitch": "#d62728"}
    for axis, c in curves.items():
        ax.plot(c.tilts, c.spilled, "o-", color=colors.get(axis), ms=4,
                label=f"{labels.get(axis, axis)}: first spill at {c.threshold:g} deg")
    for c in measured or ():
        ax.plot(c.tilts, c.spilled, "x", color="k", ms=8, mew=1.5)
    if measured:
        ax.plot([], [], "x", color="k", label="measured again in this run")
    ax.set_xlabel("static tilt of the spoon (deg)")
    ax.set_ylabel("fraction of the teaspoonful spilled")
    ax.set_xlim(0, 90)
    ax.set_ylim(-0.02, 1.02)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    return fig


def judge_agreement_figure(table) -> Figure:
    """Grains spilled per trajectory under the reference and the fast judge.

    Parameters
    ----------
    table : pandas.DataFrame
        From :func:`dgmp.judging.sugar.agreement`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = Figure(figsize=(8.0, 0.45 * len(table) + 1.2), layout="constrained")
    ax = fig.subplots()
    y = np.arange(len(table))
    ax.barh(y - 0.2, table["reference_spilled"], height=0.4, color="#1f77b4", label="reference")
    ax.barh(y + 0.2, table["fast_spilled"], height=0.4, color="#ff7f0e", label="fast")
    ax.set_yticks(y)
    ax.set_yticklabels(table.index, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("grains spilled")
    ax.legend(fontsize=8)
    ax.grid(True, axis="x", alpha=0.3)
    return fig


def rate_budget_figure(rates, labels: dict | None = None) -> Figure:
    """Success rate against the sample budget, one line per method, with 95% intervals.

    Parameters
    ----------
    rates : pandas.DataFrame
        From :func:`dgmp.study.uncertainty.rates` grouped by ``("method", "budget")``; a method
        without a budget (``"default"``, e.g. the mean trajectory) is drawn as a level band.
    labels : dict, optional
        Method name to legend label.

    Returns
    -------
    matplotlib.figure.Figure
    """
    labels = labels or {}
    fig = Figure(figsize=(7.0, 4.0), layout="constrained")
    ax = fig.subplots()
    numeric = rates[rates["budget"] != "default"]
    budgets = sorted({float(b) for b in numeric["budget"]}) or [1.0]
    for i, (method, g) in enumerate(rates.groupby("method", sort=False)):
        label, color = labels.get(method, method), f"C{i}"
        if (g["budget"] == "default").all():
            r = g.iloc[0]
            ax.axhline(r["rate"], ls="--", lw=1.2, color=color, label=f"{label} (no budget)")
            ax.axhspan(r["rate_low"], r["rate_high"], color=color, alpha=0.12, lw=0)
            continue
        g = g.assign(budget=g["budget"].astype(float)).sort_values("budget")
        yerr = np.vstack([g["rate"] - g["rate_low"], g["rate_high"] - g["rate"]])
        ax.errorbar(g["budget"], g["rate"], yerr=yerr, marker="o", capsize=3, color=color,
                    label=label)
    ax.set_xscale("log")
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xticks(budgets)
    ax.set_xticklabels([f"{b / 1000:g}k" for b in budgets])
    ax.set_xlabel("sample budget")
    ax.set_ylabel("success rate (95% Wilson interval)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig
