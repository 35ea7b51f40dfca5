"""One function per figure; each returns a matplotlib Figure and never calls show()."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure


def figure4(problem, plan, obstacles, snapshot_samples=None) -> Figure:
    """Figure 4: MC-RRM in a 2-D C-space whose guiding path crosses a polygonal obstacle.

    (a) the guiding path and its collision-free components C_i (blue) around the obstacle
    (green); (b, c) mixture samples (yellow) and the growing roadmap (purple) at two sample
    counts; (d) the lowest-cost path (green) on the final roadmap.

    Parameters
    ----------
    problem : dgmp.mcrrm.PlanningProblem
        A 2-D problem (e.g. ``dgmp.planar.planar_problem()``).
    plan : dgmp.mcrrm.Plan
        An MC-RRM plan made with ``MCRRMOptions(snapshots=(s1, s2, ...))``.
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

    from dgmp.mcrrm import guide_components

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

    def roadmap(ax, nodes, edges, component, alpha=0.35, lw=0.4, dots=True):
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
        roadmap(ax, snap.nodes, snap.edges, snap.component)
    frame(axes[3], f"(d) lowest-cost path ({plan.samples} samples, cost {plan.cost:.3g})")
    roadmap(axes[3], plan.nodes, plan.edges, plan.component, alpha=0.05, lw=0.3, dots=False)
    if plan.solved:
        axes[3].plot(plan.q[:, 0], plan.q[:, 1], "-", color=green, lw=2.5, zorder=7)
    return fig
