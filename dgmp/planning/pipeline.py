"""The execution phase for the robot: planning problem, methods, timed trajectory, plan files.

This module glues the learned task model (:mod:`dgmp.learning.model`), its guiding path
(:mod:`dgmp.planning.guide`) and the fast collision checker (:mod:`dgmp.world.collision`) to the
planners, which work on an abstract :class:`~dgmp.problem.PlanningProblem` (:mod:`dgmp.fast.mcrrm`,
:mod:`dgmp.planning.baselines`), and turns a plan into a joint trajectory the simulator can execute.

Data flow (Sec. 3.2)::

    TaskModel, Scene --build_problem--> PlanningProblem --plan_problem--> Plan
    (plan = build_problem + plan_problem)                  Plan --timed_trajectory--> (t, q)
                                                           (t, q) --write_plan_csv--> PLAN.csv

:func:`anytime_figures` summarises an anytime run (time to the first solution, cost at 1k,
10k and 100k samples, samples per second) for the benchmark and the book.

Choices the paper leaves open
-----------------------------
* **Cost floor.** The learned H(θ, t) is a sum of squared Mahalanobis distances and is 0 where
  a configuration matches every learned mean at once (a model whose means are mutually
  consistent, e.g. one built by hand from a single path, has H = 0 all along its guiding path;
  a learned one is > 0 but can come arbitrarily close). MC-RRM needs strictly positive edge
  costs (Sec. 3.2.1: no motion may be free, or level edges and detours would cost nothing),
  so the planners see ``H + cost_floor`` with ``cost_floor = 0.01`` by default. That is
  1/2400 of the mean of H at a demonstrated configuration of a sugar model (E[χ²] = 24 for
  its 24 feature dimensions), so it changes a path's cost by 0.01 per executed step; a plan's
  cost includes it ((K - 1) · cost_floor for K executed configurations).
* **Edge-check resolution.** ``edge_free`` checks every straight C-space segment at points no
  more than ``edge_step = 0.02`` rad apart in any joint (``Checker.edge_free``), each with
  the checker's 1 mm margin. The executed trajectory stays on exactly those segments
  (:func:`timed_trajectory` only inserts points on them), but its configurations generally
  lie between the checked ones: the margin and the checker's conservative sphere cover make
  that safe in practice (``tests/test_planning.py`` checks every executed configuration with
  PyBullet), not by proof.
* **Timing.** A plan's ``t`` are aligned slot indices (``dgmp.problem.Plan``). Executing it, each
  step from q_k to q_{k+1} takes n_k · dt seconds with
  n_k = max(t_{k+1} - t_k, 1, ceil(max_j |Δq_j| / (v_max dt))): the demonstrated pace (one slot
  per dt, ``model.dt``), at least one dt for a step that stays in its slot (a level edge), and
  stretched where a joint would exceed ``v_max`` (default 2 rad/s, our assumption of a
  moderate arm speed; the paper gives none). The n_k - 1 configurations inside a step are linear interpolations
  on the planned segment, so the timed trajectory is sampled at exactly dt and never leaves the
  checked segments.
* **Acceleration.** A roadmap path is piecewise linear, and at the demonstrated pace its
  velocity can jump at a node: on a canister case the spoon tip went from 0.07 to 0.73 m/s
  within 0.07 s (about 10 m/s², a g), enough to throw grains off a level spoon.
  No robot controller executes such steps, and the paper does not say how its plans were
  timed. With ``tool=`` (as the experiments run), :func:`timed_trajectory` therefore stretches
  its steps until the tool points' velocity changes by at most :data:`MAX_TOOL_ACCEL` =
  3 m/s², from rest to rest (:func:`limit_tool_acceleration`): just above the demonstrator's
  own peak (1.7-2.9 m/s² in the committed demonstrations, smoothed over 0.2 s; 0.4-0.6 m/s²
  while carrying; tested) and below the 3.9 m/s² at which a grain slides on a level spoon
  (μ g, μ = 0.4, ``dgmp.world.sim.SPOON_FRICTION`` times ``GRAIN_FRICTION``). It only slows the
  execution down; the path and the order of events are the plan's.
* **Stopping rule.** The paper budgets 100,000 samples per plan. That stays the maximum
  (``samples=``, ``dgmp plan --samples``), but MC-RRM and PRM stop as soon as the best cost
  fell by at most :data:`CONVERGE_RTOL` = 1% over the last :data:`CONVERGE_WINDOW` = 10,000
  samples (``dgmp.problem.has_converged``, tested at the Dijkstra runs: every 100 samples up to
  1,000, then ten times per decade). A plan is therefore never cut short within 10,000
  samples of its first solution. ``converge_window=None`` restores the paper's fixed
  budget. Its effect (cost at the stop against at 100,000 samples) is measured by
  ``python -m dgmp.study.bench plan`` (``stop_cost``, ``stop_samples``): the cost can still fall
  late, when the roadmap finds a better way around the obstacle, and no window rule can
  foresee that.
* **Stopping only a plausible plan.** A window rule alone stops on a plateau, and the worst
  plateau is a roadmap whose only connection skips a part of the task (one edge from the carry
  to after the pour, on a canister case): its cost is orders of magnitude above a converged
  plan's, and a window rule alone can stop there. So the rule may only stop a plan whose cost is
  at most :func:`stop_threshold`: the guiding path's cost (a lower bound of every plan's cost:
  each slot's term is at least the guide's minimum) plus T · D, with D the dimension of the
  model's features (30 for the sugar model: 6 joint angles and 6 coordinates per landmark). D is
  the expected value of H at a configuration drawn from the learned Gaussians, so the threshold
  admits any plan that is, on average over its slots, as likely under the model as a typical
  demonstration; a plan above it runs on to the sample budget. ``converge_below=None`` drops the
  condition.
* **Method ``"mcrrm-repair"`` (ours, beyond the paper).** MC-RRM with the time-monotone alignment
  ``time_rule="parent"`` (``dgmp.fast.mcrrm``, chapter 9) from the guiding path repaired around the
  obstacles (:func:`repaired_problem`, ``dgmp.planning.repair``). The paper's ``"mcrrm"`` is
  unchanged; chapter 6 runs it, chapter 9 runs both on the 27 sugar cases.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from time import perf_counter

import numpy as np

from dgmp import check_engine
from dgmp.fast import cost as fastcost
from dgmp.fast.mcrrm import plan_mcrrm
from dgmp.files import atomic_path, atomic_write_text
from dgmp.learning import features
from dgmp.learning.model import TaskModel
from dgmp.planning import methods as registry
from dgmp.planning.guide import guiding_path
from dgmp.planning.repair import RepairOptions, repair_guide
from dgmp.problem import (TIME_RULES, MCRRMOptions, Plan, PlanningProblem, convergence_stop,
                          guide_arclength, trajectory_cost)
from dgmp.world import robot, tasks
from dgmp.world.collision import Checker
from dgmp.world.joints_csv import joints_csv_text, read_joints_csv

__all__ = ["COST_FLOOR", "EDGE_STEP", "MAX_JOINT_SPEED", "METHODS", "CONVERGE_WINDOW",
           "CONVERGE_RTOL", "MAX_TOOL_ACCEL", "limit_tool_acceleration", "stop_threshold", "FlooredCost", "JointTermBound", "CheckerCollision", "CheckerEdges", "contacts",
           "build_problem", "repaired_problem", "plan_mcrrm_repaired", "ROADMAP_METHODS",
           "VIA_METHODS", "plan",
           "plan_problem", "time_rules", "timed_trajectory", "anytime_figures",
           "anytime_benchmark", "write_plan_csv", "read_plan_csv", "SAVED_SAMPLES", "plan_path",
           "save_plan", "load_plan", "CARRY_LANDMARKS",
           "CARRY_KEYFRAMES", "carry_path", "hand_model"]

COST_FLOOR = 0.01
"""Constant added to H(θ, t): every edge cost strictly positive (see the module docstring)."""
EDGE_STEP = 0.02
"""Largest joint change between checked configurations of an edge, radians."""
MAX_JOINT_SPEED = 2.0
"""Joint speed limit of an executed trajectory, rad/s."""
MAX_TOOL_ACCEL = 3.0
"""Acceleration limit of the tool points in an executed trajectory, m/s² (module docstring)."""
METHODS = registry.names("problem", "ompl")
"""Planning methods of :func:`plan_problem` and :func:`plan`: those of :data:`dgmp.planning.methods.REGISTRY`
that plan a built problem (all but the DMP peer, which plans from the demonstrations)."""
ROADMAP_METHODS = tuple(n for n in METHODS if registry.get(n).stopping_rule)
"""The methods that take the stopping rule (``converge_window``, ...)."""
VIA_METHODS = tuple(n for n in METHODS if registry.get(n).via)
"""The methods told the task's key poses (``via``, :mod:`dgmp.planning.baselines`)."""
CONVERGE_WINDOW = 10_000
"""Default stopping rule of the roadmap planners on the robot: the window, samples."""
CONVERGE_RTOL = 0.01
"""Default stopping rule: stop when the best cost fell by at most this fraction over the window."""


class FlooredCost:
    """``H(Q, t) + floor``: the learned cost metric with a strictly positive floor.

    A small callable class (not a lambda) so that a :class:`PlanningProblem` pickles.

    Parameters
    ----------
    H : callable
        ``H(Q (N, 6), t (N,)) -> (N,)``, >= 0 (a :class:`dgmp.learning.model.CostMetric`).
    floor : float
        Added constant, > 0.
    """

    def __init__(self, H, floor: float = COST_FLOOR):
        if not floor > 0:
            raise ValueError(f"cost_floor: must be > 0, got {floor}")
        self.H = H
        self.floor = float(floor)

    def __call__(self, Q: np.ndarray, t: np.ndarray) -> np.ndarray:
        """H(Q, t) + floor, shape (N,)."""
        return self.H(Q, t) + self.floor

    def edge_sums(self, X1, X2, t1, t2, src=None, dst=None, last=None,
                  last_slots=None) -> np.ndarray | None:
        """Edge costs Σ (H + floor) over each edge's terms (E,), or None when ``H`` has no
        ``edge_sums`` (then :func:`dgmp.problem.edge_cost` sums the terms itself); ``src``,
        ``dst``, ``last`` (values of this cost, floor included) and ``last_slots`` as for
        :meth:`dgmp.learning.model.CostMetric.edge_sums`."""
        sums = getattr(self.H, "edge_sums", None)
        if sums is None:
            return None
        extra = {k: v for k, v in (("src", src), ("dst", dst), ("last", last),
                                   ("last_slots", last_slots)) if v is not None}
        return sums(X1, X2, t1, t2, add=self.floor, **extra)


class JointTermBound:
    """A cheap lower bound of ``H(Q, t) + floor``: the joint-angle term of H plus the floor.

    H is the joint term ``(θ - θ̂_t)ᵀ W_t^θ (θ - θ̂_t)`` plus one non-negative Mahalanobis term
    per landmark (Eq. (H)), so the joint term alone bounds it from below; it needs no forward
    kinematics, about a fifth of the work of H. The planners use it to skip the cost of edges
    that cannot beat the best path so far (``mcrrm`` module docstring, "Pruning").

    It also bounds H plus any user terms (:meth:`dgmp.learning.model.CostMetric.with_term`, >= 0).

    Parameters
    ----------
    model : dgmp.learning.model.TaskModel
    floor : float
        The floor of the :class:`FlooredCost` it bounds.
    engine : str
        ``"fast"``: :meth:`edge_sum` compiled; ``"reference"``: :meth:`edge_sum_numpy`.
    """

    def __init__(self, model, floor: float = COST_FLOOR, engine: str = "fast"):
        self.engine = check_engine(engine)
        self.mean = np.ascontiguousarray(model.joint_mean)       # θ̂_t, (T, 6)
        self.W = np.ascontiguousarray(model.weight[0])           # W_t^θ, (T, 6, 6)
        self.floor = float(floor)
        # prefix sums over the slots for edge_sum, in the centred slot τ (smaller moments)
        T = len(self.mean)
        self._tau = np.arange(T) - (T - 1) / 2.0
        Wmu = np.einsum("tij,tj->ti", self.W, self.mean)
        tau2, tau1 = self._tau[:, None, None], self._tau[:, None]

        def prefix(a):
            return np.concatenate([np.zeros((1,) + a.shape[1:]), np.cumsum(a, axis=0)])

        self._sums = tuple(prefix(a) for a in (self.W, tau2 * self.W, tau2 ** 2 * self.W, Wmu,
                                               tau1 * Wmu, np.einsum("ti,ti->t", Wmu, self.mean)))

    def __call__(self, Q: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Joint term + floor <= H(Q, t) + floor, shape (N,)."""
        r = Q - self.mean[t]
        return np.einsum("ni,ni->n", np.einsum("nij,nj->ni", self.W[t], r), r) + self.floor

    def edge_sum(self, X1: np.ndarray, X2: np.ndarray, t1: np.ndarray, t2: np.ndarray
                 ) -> np.ndarray:
        """The bound summed over the terms of forward edges, in O(1) per edge.

        Σ_{t=t1+1}^{t2} of ``self(x_t, t)`` at the edge's interpolation points x_t = X1 + f (X2 -
        X1), f = (t - t1)/(t2 - t1) (``dgmp.problem.edge_cost``'s terms): with r_t = (X1 - θ̂_t) + f
        Δ, the sum of r_tᵀ W_t r_t expands into prefix sums over t of W_t, τ W_t, τ² W_t, W_t θ̂_t,
        τ W_t θ̂_t and θ̂_tᵀ W_t θ̂_t (τ the slot), so a roadmap edge spanning hundreds of slots
        costs one 6 × 6 product instead of hundreds. Rounding of the differences of prefix sums
        leaves a relative error below 1e-8 on edges of more than 16 slots (4e-7 on single-slot
        edges; tests/test_planning.py), which ``dgmp.fast.mcrrm.Roadmap.prune`` allows for. Compiled
        (:func:`dgmp.fast.cost.joint_bound_sums`); :meth:`edge_sum_numpy` is the same in NumPy
        steps, and what the reference engine runs.

        Parameters
        ----------
        X1, X2 : ndarray, shape (M, 6)
            Edge sources and targets, radians.
        t1, t2 : ndarray of int, shape (M,)
            Their slots, t2 > t1.

        Returns
        -------
        ndarray, shape (M,)
        """
        if self.engine == "reference":
            return self.edge_sum_numpy(X1, X2, t1, t2)
        return fastcost.joint_bound_sums(
            np.ascontiguousarray(X1, dtype=float), np.ascontiguousarray(X2, dtype=float),
            np.asarray(t1).astype(np.int64), np.asarray(t2).astype(np.int64), self._tau,
            *self._sums, self.floor)

    def edge_sum_numpy(self, X1: np.ndarray, X2: np.ndarray, t1: np.ndarray, t2: np.ndarray
                       ) -> np.ndarray:
        """:meth:`edge_sum` in NumPy steps (the reference of the compiled loop)."""
        t1 = np.asarray(t1, dtype=np.int64)
        t2 = np.asarray(t2, dtype=np.int64)
        lo, hi = t1 + 1, t2 + 1
        S0, S1, S2, B0, B1, C0 = (c[hi] - c[lo] for c in self._sums)
        dt = (t2 - t1).astype(float)
        c = self._tau[t1]
        F1 = (S1 - c[:, None, None] * S0) / dt[:, None, None]                      # Σ f W_t
        F2 = ((S2 - 2 * c[:, None, None] * S1 + (c * c)[:, None, None] * S0)
              / (dt * dt)[:, None, None])                                          # Σ f² W_t
        G1 = (B1 - c[:, None] * B0) / dt[:, None]                                  # Σ f W_t θ̂_t
        D = X2 - X1
        quad = lambda A, M, B: np.einsum("ni,nij,nj->n", A, M, B)
        val = (quad(X1, S0, X1) - 2 * np.einsum("ni,ni->n", X1, B0) + C0
               + 2 * quad(D, F1, X1) - 2 * np.einsum("ni,ni->n", D, G1) + quad(D, F2, D))
        return np.maximum(val, 0.0) + self.floor * dt


class CheckerCollision:
    """``in_collision(Q) -> (N,) bool`` of a :class:`dgmp.world.collision.Checker` (picklable)."""

    def __init__(self, checker: Checker):
        self.checker = checker

    def __call__(self, Q: np.ndarray) -> np.ndarray:
        """True where a configuration of Q (N, 6) may be in contact."""
        return self.checker.in_collision(Q)

    def explain(self, q: np.ndarray) -> str:
        """What configuration q (6,) touches, in words (:func:`contacts`), for error messages."""
        found = contacts(self.checker, q)
        at_rest = np.max(np.abs(np.asarray(q, float) - robot.REST_Q)) < 0.01
        where = "at the rest pose (within 0.01 rad), " if at_rest else ""
        if not found:
            return where + "nothing within the checker's margin"
        return where + ", ".join(f"the {link} against {obj} (distance bound {1000 * d:+.1f} mm)"
                                 for link, obj, d in found[:3])


def contacts(checker: Checker, q) -> list[tuple[str, str, float]]:
    """The pairs the checker counts that are within its margin at one configuration.

    Brute force over every counted sphere-primitive pair (as
    :meth:`dgmp.world.collision.Checker.reference_clearance`), for error messages, not speed.

    Parameters
    ----------
    checker : Checker
    q : array_like, shape (6,)
        Joint angles, radians.

    Returns
    -------
    list of (str, str, float)
        (robot link, what it touches, lower bound of the distance in metres), closest first.
        Scene obstacles are named with their index, e.g. ``"obstacle 'jar' (obstacles[0])"``;
        the rest by name (``"table"``, ``"bowl"``, ``"floor"``, ``"chair"``, or a link of
        the robot's own body, ``"torso"``, ...).
    """
    from dgmp.world.collision import Primitive

    Q = robot.as_batch(q)[:1]
    spheres = robot.collision_spheres(checker.tool, checker.overshoot)
    shapes = robot.link_shapes(checker.tool)
    env = robot.env_links(checker.tool)
    kin = robot.fk(Q, checker.tool).frames[0]
    frame_of = {"torso": "torso", "head": "torso", "LArm": "torso", "RBicep": "RBicep",
                "RForeArm": "RForeArm", "r_wrist": "r_wrist", "tool": "tool"}
    n_vessels = len(checker.scene.vessels())
    named = [(p, p.name) for p in checker.static_prims]
    for j, p in enumerate(checker.compact_prims):
        k = j - n_vessels
        named.append((p, p.name if k < 0 else
                      f"obstacle {checker.scene.obstacles[k].name!r} (obstacles[{k}])"))
    body = [(Primitive.from_shape(s, "world", "base_link"), "base_link")
            for s in shapes["base_link"]]
    body += [(Primitive.from_shape(s, "torso", link), link) for link in ("torso", "head", "LArm")
             for s in shapes[link]]
    body += [(Primitive.from_shape(s, "RBicep", "RBicep"), "RBicep") for s in shapes["RBicep"]]
    best: dict[tuple[str, str], float] = {}
    for link, (centers, radii) in spheres.items():
        T = kin[robot.LINK_NAMES.index(frame_of[link])]
        P = (centers @ T[:3, :3].T + T[:3, 3])[None]
        pairs = [(p, name) for p, name in named
                 if link in (env["table"] if p.name == "table" else env["other"])]
        if link == "tool":
            pairs += [(p, "table (towel pressed in too deep)") for p in checker.towel_prims]
        pairs += [(p, name) for p, name in body if (link, name) in robot.SELF_PAIRS]
        for prim, name in pairs:
            L = P
            if prim.frame != "world":
                F = kin[robot.LINK_NAMES.index(prim.frame)]
                L = (P[0] - F[:3, 3]) @ F[:3, :3]
                L = L[None]
            d = float((prim.sd(L) - radii).min())
            if d < checker.margin:
                key = (link, name)
                best[key] = min(best.get(key, np.inf), d)
    return sorted(((link, name, d) for (link, name), d in best.items()), key=lambda x: x[2])


class CheckerEdges:
    """``edge_free(A, B) -> (M,) bool`` of a :class:`dgmp.world.collision.Checker` at a fixed step.

    Parameters
    ----------
    checker : Checker
    step : float
        Largest joint change between checked configurations, radians.
    """

    def __init__(self, checker: Checker, step: float = EDGE_STEP):
        if not step > 0:
            raise ValueError(f"edge_step: must be > 0, got {step}")
        self.checker = checker
        self.step = float(step)

    def __call__(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """True where the segment A[i]-B[i] (both (M, 6)) is free at resolution ``step``."""
        return self.checker.edge_free(A, B, self.step)

    def interior(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """:meth:`__call__` for end points known to be free: only the samples between them are
        checked (the planners' edges between roadmap nodes, ``dgmp.problem.checked_edge_free``)."""
        return self.checker.edge_free(A, B, self.step, ends=False)


def build_problem(model, scene, checker: Checker | None = None, *, engine: str = "fast",
                  terms=None, cost_floor: float = COST_FLOOR, edge_step: float = EDGE_STEP,
                  guide: np.ndarray | None = None) -> PlanningProblem:
    """The robot's planning problem for a learned model in an execution scene (Sec. 3.2).

    Parameters
    ----------
    model : dgmp.learning.model.TaskModel
        The learned task model (T slots).
    scene : dgmp.world.scene.Scene
        The execution scene; must hold every landmark of the model.
    checker : Checker, optional
        A collision checker of ``scene`` for the model's tool, built with ``engine`` (built
        when omitted; it must be of this very scene, which is not checked).
    engine : str
        ``"fast"`` (compiled kernels) or ``"reference"`` (NumPy only) for H, its guiding path,
        the checker and the cost bound (:data:`dgmp.ENGINES`).
    terms : mapping of str to callable, optional
        Cost terms of one's own added to H, ``{name: fn}`` with ``fn(Q (N, 6) radians,
        t (N,) int) -> (N,)`` >= 0 (:meth:`dgmp.learning.model.CostMetric.with_term`, in order); the
        guiding path is then the argmin of the sum.
    cost_floor : float
        Constant added to H (see the module docstring), > 0.
    edge_step : float
        Edge-check resolution, radians.
    guide : ndarray, shape (T, 6), optional
        A precomputed guiding path (default ``guide.guiding_path(H)``).

    Returns
    -------
    PlanningProblem
        Joint limits ``robot.LOWER/UPPER``; guide = argmin_θ H(θ, t) per slot (Sec. 3.2.2);
        guide_cov = ``model.joint_cov`` (T, 6, 6), the regularised joint covariances;
        cost = H (with ``terms``) + cost_floor; collision callables from the checker;
        cost_bound = the joint term of H + cost_floor (:class:`JointTermBound`).

    Raises
    ------
    ValueError
        If the scene lacks a landmark of the model (naming it), the checker's tool or engine
        differs from the model's and ``engine``, or an argument is invalid.
    """
    H = model.cost(scene, engine=engine)  # raises ValueError naming a missing landmark
    for name, fn in dict(terms or {}).items():
        H = H.with_term(fn, name)
    if checker is None:
        checker = Checker(scene, model.tool, engine=engine)
    elif checker.tool.name != robot.get_tool(model.tool).name:
        raise ValueError(f"checker: built for tool {checker.tool.name!r}, the model uses "
                         f"{model.tool!r}")
    elif checker.engine != engine:
        raise ValueError(f"checker: built with engine {checker.engine!r}, the problem's engine "
                         f"is {engine!r}")
    path = guiding_path(H) if guide is None else np.asarray(guide, dtype=float)
    if path.shape != (model.T, len(robot.JOINT_NAMES)):
        raise ValueError(f"guide: expected shape ({model.T}, 6), got {path.shape}")
    cov = model.joint_cov
    cov = 0.5 * (cov + cov.transpose(0, 2, 1))
    return PlanningProblem(lower=robot.LOWER, upper=robot.UPPER, guide=path, guide_cov=cov,
                           cost=FlooredCost(H, cost_floor), in_collision=CheckerCollision(checker),
                           edge_free=CheckerEdges(checker, edge_step),
                           cost_bound=JointTermBound(model, cost_floor, engine), engine=engine)


def stop_threshold(problem: PlanningProblem, excess: float | None = None) -> float | None:
    """The largest cost at which the stopping rule may stop a plan (module docstring).

    Parameters
    ----------
    problem : PlanningProblem
        A problem of :func:`build_problem` (its cost is a :class:`FlooredCost` of a
        :class:`dgmp.learning.model.CostMetric`).
    excess : float, optional
        Allowed mean excess of H per slot over the guiding path's; default the dimension D
        of the model's features.

    Returns
    -------
    float or None
        Σ_{t>=1} H(guide_t, t) + (T - 1) · excess; None when ``excess`` is omitted and the
        problem's cost is not a learned model's (no D to take).
    """
    if excess is None:
        model = getattr(getattr(problem.cost, "H", None), "model", None)
        if model is None:
            return None
        excess = float(model.mean.shape[1])
    if not excess > 0:
        raise ValueError(f"excess: must be > 0, got {excess}")
    T = len(problem.guide)
    floor = trajectory_cost(problem, problem.guide, np.arange(T))
    return floor + (T - 1) * float(excess)


def plan_problem(problem: PlanningProblem, method: str = "mcrrm", samples: int = 100_000,
                 seed: int | np.random.Generator | None = 0, seconds: float | None = None,
                 **options) -> Plan:
    """Run one planning method on a built problem.

    Parameters
    ----------
    problem : PlanningProblem
    method : str
        A method of :data:`METHODS` (declared in :data:`dgmp.planning.methods.REGISTRY`):
        ``"mcrrm"`` (:func:`dgmp.fast.mcrrm.plan_mcrrm`), ``"mcrrm-repair"`` (ours, not the paper's:
        MC-RRM from the guiding path repaired around the obstacles, :func:`repaired_problem`, with
        the time-monotone alignment ``time_rule="parent"`` of ``dgmp.fast.mcrrm`` unless
        ``time_rule`` is given; its time includes the repair), ``"prm"``, ``"rrt"`` (goal-biased
        RRT), ``"rrt-connect"`` or ``"mean"`` (:mod:`dgmp.planning.baselines`), or an OMPL planner
        ``"ompl-rrtstar"``, ... (:func:`dgmp.planning.peers.plan_method`: ``samples`` caps its
        iterations, ``seconds`` is its wall-clock budget, default ``peers.OMPLOptions.seconds``).
    samples : int
        Largest sample budget (ignored by ``"mean"``). MC-RRM and PRM stop earlier by the
        default stopping rule (:data:`CONVERGE_WINDOW`, :data:`CONVERGE_RTOL`; module
        docstring); ``converge_window=None`` runs the whole budget (the paper's protocol).
    seed : int or numpy.random.Generator or None
        Random source of the sampling planners.
    seconds : float, optional
        Wall-clock cap (makes the result machine-dependent).
    **options
        Further fields of the method's options (``MCRRMOptions``, ``PRMOptions``,
        ``RRTOptions``, ``RRTConnectOptions``), e.g. ``converge_window=5000``,
        ``converge_rtol=0.001``, ``lazy=False`` or ``goal_bias=0.1``.

    Returns
    -------
    Plan
        Status "no_solution" (not an exception) when the budget ran out.

    Raises
    ------
    ValueError
        An unknown method or option, a start or goal in collision (sampling planners), or an
        option the reference MC-RRM does not have.

    Notes
    -----
    The problem's engine picks the planner
    (:meth:`dgmp.planning.methods.Method.resolve_planner_for`): on ``engine="reference"``
    ``"mcrrm"`` is the reference MC-RRM (:func:`dgmp.planning.mcrrm.plan_mcrrm`, Sec. 3.2.1 one
    sample at a time); ``"mcrrm-repair"`` has no reference planner (its time rule is the fast
    planner's); the other methods run their own code on the problem's reference cost and checker.
    """
    if method not in METHODS:
        raise ValueError(f"method: expected one of {list(METHODS)}, got {method!r}")
    entry = registry.get(method)
    run, kind = entry.resolve_planner_for(problem.engine), entry.resolve_options()
    if entry.kind == "ompl":          # OMPL's planners (dgmp.planning.peers, chapter 8), imported lazily
        return run(problem, method, samples, seed, seconds, **options)
    if kind is None:                  # the mean trajectory
        if options:
            raise ValueError(f"options: method {method!r} takes none, got {sorted(options)}")
        return run(problem)
    known = set(kind.__dataclass_fields__)
    unknown = sorted(set(options) - known)
    if unknown:
        raise ValueError(f"options: {unknown} are not options of method {method!r} "
                         f"(known: {sorted(known)})")
    if method in ROADMAP_METHODS:  # the default stopping rule (module docstring)
        options = {"converge_window": CONVERGE_WINDOW, "converge_rtol": CONVERGE_RTOL,
                   "converge_below": stop_threshold(problem), **options}
    if method == "mcrrm-repair":
        options.setdefault("time_rule", "parent")  # nodes aligned near their parent's slot
    return run(problem, kind(max_samples=samples, max_seconds=seconds, **options), rng=seed)


def time_rules(engine: str = "fast") -> tuple[str, ...]:
    """The MC-RRM time rules (``MCRRMOptions.time_rule``) the planner of ``engine`` has:
    ``("nearest", "parent")`` on the fast engine, ``("nearest",)`` (the paper's k(x)) on the
    reference."""
    if check_engine(engine) == "reference":
        from dgmp.planning import mcrrm as reference

        return reference.TIME_RULES
    return TIME_RULES


def plan_mcrrm_repaired(problem: PlanningProblem, options: MCRRMOptions = MCRRMOptions(),
                        rng: np.random.Generator | int | None = None) -> Plan:
    """MC-RRM from the guiding path repaired around the obstacles (method ``"mcrrm-repair"``).

    The repair (:func:`repaired_problem`) and the planner draw from one random stream; the
    repair's time counts in the plan's ``seconds`` and in the ``max_seconds`` budget.

    Parameters
    ----------
    problem : PlanningProblem
        A problem of :func:`build_problem`.
    options : MCRRMOptions
        As for :func:`dgmp.fast.mcrrm.plan_mcrrm` (``plan_problem`` sets ``time_rule="parent"``).
    rng : numpy.random.Generator or int or None

    Returns
    -------
    Plan
        ``method == "mcrrm-repair"``; its roadmap and path refer to the repaired problem (same
        cost metric, so its cost compares with every other method's).
    """
    rng = np.random.default_rng(rng)
    start = perf_counter()
    repaired = repaired_problem(problem, rng)
    spent = perf_counter() - start
    if options.max_seconds is not None:  # what the repair left, at least a first Dijkstra run
        options = dataclasses.replace(options, max_seconds=max(options.max_seconds - spent, 1e-9))
    result = plan_mcrrm(repaired, options, rng=rng)
    return dataclasses.replace(result, seconds=result.seconds + spent, method="mcrrm-repair")


def repaired_problem(problem: PlanningProblem, rng=0, options: RepairOptions = RepairOptions()
                     ) -> PlanningProblem:
    """The same problem with its guiding path repaired around the obstacles (:mod:`dgmp.planning.repair`).

    Parameters
    ----------
    problem : PlanningProblem
        A problem of :func:`build_problem` (its cost holds the learned H, its collision
        callable the scene's checker).
    rng : numpy.random.Generator or int or None
        Random source of the repair's seeds.
    options : dgmp.planning.repair.RepairOptions

    Returns
    -------
    PlanningProblem
        Cost, covariances, limits and collision callables unchanged; ``guide`` the repaired
        path (free where a free configuration was found); ``arclength`` that of the unrepaired
        guide, the progress the time rule ``"parent"`` measures (a repaired guide jumps where
        it detours).
    """
    H = getattr(problem.cost, "H", None)
    checker = getattr(problem.in_collision, "checker", None)
    if H is None or checker is None:
        raise ValueError("problem: guide repair needs a problem of build_problem (a learned "
                         "cost and a Checker)")
    guide, _ = repair_guide(H, checker, problem.guide, problem.cov_sqrt, rng, options)
    return dataclasses.replace(problem, guide=guide, arclength=guide_arclength(problem))


def plan(model, scene, method: str = "mcrrm", samples: int = 100_000,
         seed: int | np.random.Generator | None = 0, seconds: float | None = None,
         checker: Checker | None = None, *, engine: str = "fast", terms=None,
         **options) -> Plan:
    """Plan the task of ``model`` in ``scene`` with one method (the execution phase, Sec. 3.2).

    Parameters
    ----------
    model : dgmp.learning.model.TaskModel
    scene : dgmp.world.scene.Scene
    method : str
        One of :data:`METHODS`.
    samples : int
        Largest sample budget (the paper's 100,000 by default); MC-RRM and PRM stop earlier
        by the default stopping rule (see :func:`plan_problem`).
    seed : int or numpy.random.Generator or None
    seconds : float, optional
        Wall-clock cap.
    checker : Checker, optional
        A collision checker of ``scene`` (built when omitted).
    engine : str
        ``"fast"`` or ``"reference"``: the engine of H, the guiding path and the checker
        (:func:`build_problem`).
    terms : mapping of str to callable, optional
        Cost terms of one's own added to H (:func:`build_problem`).
    **options
        Passed to the method's options (see :func:`plan_problem`).

    Returns
    -------
    Plan
        On the aligned time axis; :func:`timed_trajectory` makes it executable.

    Raises
    ------
    ValueError
        Scene lacking a model landmark, start or goal in collision, unknown method or option.
    """
    problem = build_problem(model, scene, checker, engine=engine, terms=terms)
    return plan_problem(problem, method, samples, seed, seconds, **options)


def timed_trajectory(plan: Plan, dt: float, max_speed: float = MAX_JOINT_SPEED,
                     tool: str | None = None, max_accel: float = MAX_TOOL_ACCEL
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The executable joint trajectory of a plan.

    Step k, from ``plan.q[k]`` to ``plan.q[k+1]``, takes n_k = max(Δslot_k, 1,
    ceil(max_j |Δq_kj| / (max_speed · dt))) periods of dt (see the module docstring): the
    demonstrated pace, at least one period per step, no joint faster than ``max_speed``.
    The configurations inside a step are evenly spaced on its straight segment. With a
    ``tool``, the samples are then retimed (never sped up) so that the tool points' velocity
    changes by at most ``max_accel`` per second, starting and ending at rest
    (:func:`limit_tool_acceleration`; module docstring).

    Parameters
    ----------
    plan : Plan
        A solved plan (``plan.t`` non-decreasing slot indices).
    dt : float
        Seconds per aligned slot (``model.dt``), > 0.
    max_speed : float
        Joint speed limit, rad/s, > 0.
    tool : str, optional
        The robot's tool (the first 6 columns of ``plan.q`` are its joints); None: no
        acceleration limit (then ``t = dt * arange(K)``).
    max_accel : float
        Largest acceleration of the tool points, m/s², > 0.

    Returns
    -------
    t : ndarray, shape (K,)
        Seconds, strictly increasing from 0 (``dt * arange(K)`` without a tool; else spaced
        at least dt apart).
    q : ndarray, shape (K, D)
        Radians; passes through every ``plan.q[k]``; consecutive rows differ by at most
        ``max_speed * dt`` in every joint.

    Raises
    ------
    ValueError
        For an unsolved plan, a non-positive dt or speed, or slots that decrease.
    """
    if not plan.solved or len(plan.q) == 0:
        raise ValueError(f"plan: status {plan.status!r}, there is no trajectory to time")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: must be a finite number > 0, got {dt!r}")
    if not (math.isfinite(max_speed) and max_speed > 0):
        raise ValueError(f"max_speed: must be a finite number > 0, got {max_speed!r}")
    q = np.asarray(plan.q, dtype=float)
    slots = np.asarray(plan.t, dtype=np.int64)
    if slots.shape != (len(q),):
        raise ValueError(f"plan.t: expected shape ({len(q)},), got {slots.shape}")
    dslot = np.diff(slots)
    if np.any(dslot < 0):
        k = int(np.flatnonzero(dslot < 0)[0])
        raise ValueError(f"plan.t: slots decrease at step {k} ({slots[k]} -> {slots[k + 1]})")
    if len(q) == 1:
        return np.zeros(1), q.copy()
    dq = np.abs(np.diff(q, axis=0)).max(axis=1)
    speed_steps = np.ceil(dq / (max_speed * dt) * (1 - 1e-12)).astype(np.int64)
    n = np.maximum(np.maximum(dslot, 1), speed_steps)        # periods of dt per step
    step = np.repeat(np.arange(len(n)), n)
    first = np.cumsum(n) - n
    frac = (np.arange(step.size) - first[step] + 1) / n[step]  # 1/n_k .. 1 within step k
    out = np.vstack([q[:1], q[step] + frac[:, None] * (q[step + 1] - q[step])])
    out[1:][frac == 1.0] = q[step[frac == 1.0] + 1]             # the plan's points exactly
    if tool is None:
        return dt * np.arange(len(out)), out
    tau = limit_tool_acceleration(out, np.full(len(out) - 1, dt), tool, max_accel)
    return np.concatenate([[0.0], np.cumsum(tau)]), out


def limit_tool_acceleration(q: np.ndarray, tau: np.ndarray, tool: str,
                            max_accel: float = MAX_TOOL_ACCEL, max_rounds: int = 20_000
                            ) -> np.ndarray:
    """Stretch step durations until the tool points accelerate by at most ``max_accel``.

    The tool points (:func:`dgmp.world.robot.tool_points`) move at constant velocity
    u_k = (p_{k+1} - p_k) / τ_k over step k; at sample k the velocity changes by
    |u_k - u_{k-1}| over about (τ_{k-1} + τ_k) / 2 seconds, with u = 0 before the first and
    after the last step (the robot starts and ends at rest). Every violated sample stretches
    its two steps by the square root of its excess ratio (stretching both by s divides the
    ratio by s²), and the rounds repeat until none is violated: durations only grow, so the
    path, the order of events and the speed limits are kept.

    Parameters
    ----------
    q : ndarray, shape (K, D)
        Joint samples (the first 6 columns are the robot's joints), radians.
    tau : ndarray, shape (K - 1,)
        Step durations, seconds, > 0.
    tool : str
    max_accel : float
        m/s², > 0.
    max_rounds : int

    Returns
    -------
    ndarray, shape (K - 1,)
        Durations >= ``tau``, seconds.

    Raises
    ------
    ValueError
        For a non-positive ``max_accel`` or a limit not met within ``max_rounds``.
    """
    if not (math.isfinite(max_accel) and max_accel > 0):
        raise ValueError(f"max_accel: must be a finite number > 0, got {max_accel!r}")
    tau = np.asarray(tau, dtype=float).copy()
    if len(tau) == 0:
        return tau
    P = robot.tool_points(np.asarray(q, float)[:, :len(robot.JOINT_NAMES)], tool)
    d = np.diff(P.reshape(len(P), -1), axis=0).reshape(len(tau), -1, 3)   # (K-1, points, 3)
    zero = np.zeros((1,) + d.shape[1:])
    for _ in range(max_rounds):
        u = d / tau[:, None, None]
        du = np.linalg.norm(np.diff(np.concatenate([zero, u, zero]), axis=0), axis=2).max(axis=1)
        span = 0.5 * (np.concatenate([[0.0], tau]) + np.concatenate([tau, [0.0]]))  # (K,)
        ratio = du / (max_accel * span)
        if ratio.max() <= 1.0 + 1e-9:
            return tau
        s = np.sqrt(np.maximum(ratio, 1.0)) * (1.0 + 1e-6)
        tau *= np.maximum(s[:-1], s[1:])                     # each step: its worse end
    raise ValueError(f"max_accel: {max_accel} m/s² not met within {max_rounds} rounds")


def anytime_figures(plan: Plan, marks=(1_000, 10_000, 100_000), rtol: float = 0.01) -> dict:
    """Figures of an anytime run, for benchmarks and the book: speed and cost at sample counts.

    Parameters
    ----------
    plan : Plan
        A plan with a history of (samples, best cost, seconds).
    marks : sequence of int
        Sample counts to report (each a Dijkstra checkpoint of the default schedule).
    rtol : float
        ``converged_s`` is the first time the cost was within ``rtol`` of the final cost.

    Returns
    -------
    dict
        ``method``, ``status``, ``samples``, ``seconds``, ``samples_per_s``,
        ``first_solution_s`` and ``first_solution_samples`` (None when unsolved),
        ``converged_s``, ``cost``, and per mark m (written 1k, 10k, 100k): ``cost_<m>`` (the
        best cost with at most m samples; None when the run stopped earlier; inf when no
        solution yet) and ``seconds_<m>`` (the planning time when m samples were reached, None
        when no solution existed then: the history starts at the first solution). A plan
        solved with 0 samples (MC-RRM's free guiding path, returned whatever the budget) has
        its cost and seconds at every mark.
    """
    hist = list(plan.history)
    out = {"method": plan.method, "status": plan.status, "samples": int(plan.samples),
           "seconds": float(plan.seconds),
           "samples_per_s": plan.samples / plan.seconds if plan.seconds > 0 else None,
           "first_solution_s": hist[0][2] if hist else None,
           "first_solution_samples": int(hist[0][0]) if hist else None,
           "cost": float(plan.cost), "converged_s": None}
    if hist:
        final = hist[-1][1]
        out["converged_s"] = next(sec for s, c, sec in hist if c <= (1 + rtol) * final)
    for m in marks:
        name = f"{m // 1000}k" if m % 1000 == 0 else str(m)
        if plan.solved and plan.samples == 0:  # any budget returns this plan
            out[f"cost_{name}"], out[f"seconds_{name}"] = float(plan.cost), float(plan.seconds)
            continue
        if plan.samples < m:
            out[f"cost_{name}"] = out[f"seconds_{name}"] = None
            continue
        before = [(c, sec) for s, c, sec in hist if s <= m]
        out[f"cost_{name}"] = float(before[-1][0]) if before else float("inf")
        at = [sec for s, _, sec in hist if s == m]  # recorded once a solution exists
        out[f"seconds_{name}"] = at[0] if at else None
    return out


# --------------------------------------------------------------------------------------------
# Plan files
# --------------------------------------------------------------------------------------------

SAVED_SAMPLES = 4000
"""At most this many of a plan's samples are kept by :func:`save_plan` (evenly spaced)."""


def plan_path(plans_dir, case_id: str, method: str) -> Path:
    """Where :func:`dgmp.study.experiment.run` saves the plan of ``method`` in case ``case_id``: ``<case>-<method>.npz``."""
    return Path(plans_dir) / f"{case_id}-{method}.npz"


def save_plan(path, plan, t, q, fill_time: float | None) -> Path:
    """Save a plan for figures: its timed trajectory, aligned path and (some of) its samples.

    Parameters
    ----------
    path : str or Path
        ``.npz`` file, written atomically.
    plan : dgmp.problem.Plan
    t : ndarray, shape (K,)
        Seconds of the executed trajectory (:func:`timed_trajectory`).
    q : ndarray, shape (K, 6)
        Its joint angles, radians.
    fill_time : float or None
        When the plan's scoop filled the spoon (:func:`dgmp.judging.evaluate.scoop_exit_index`),
        seconds; None when it never scooped (saved as NaN).

    Returns
    -------
    Path
        Arrays ``t``, ``q`` (timed), ``slots``, ``path_q`` (the plan on the aligned axis),
        ``samples`` (M, 6) (at most :data:`SAVED_SAMPLES` of the planner's samples; empty when
        it keeps none), scalars ``cost``, ``seconds``, ``n_samples``, ``fill_time``.
    """
    path = Path(path)
    pts = getattr(plan, "sample_points", None)
    pts = np.zeros((0, np.shape(q)[1])) if pts is None or len(pts) == 0 else np.asarray(pts)
    if len(pts) > SAVED_SAMPLES:
        pts = pts[np.linspace(0, len(pts) - 1, SAVED_SAMPLES).astype(int)]
    with atomic_path(path, ".npz") as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, t=np.asarray(t, float), q=np.asarray(q, float),
                            slots=np.asarray(plan.t), path_q=np.asarray(plan.q, float),
                            samples=pts.astype(float), cost=float(plan.cost),
                            seconds=float(plan.seconds), n_samples=int(plan.samples),
                            fill_time=math.nan if fill_time is None else float(fill_time))
    return path


def load_plan(path) -> dict:
    """A plan saved by :func:`save_plan`, as a dict of arrays and floats."""
    with np.load(path) as z:
        return {k: (z[k].item() if z[k].ndim == 0 else z[k]) for k in z.files}


def write_plan_csv(path, t: np.ndarray, q: np.ndarray) -> Path:
    """Write a timed joint trajectory as ``PLAN.csv``, atomically.

    Header ``t,<joint names>`` (``robot.JOINT_NAMES``), one row per configuration; t in
    seconds with 6 decimals, joint angles in radians with 9 (every joint limit has fewer, so
    a value within the limits stays within them).

    Parameters
    ----------
    path : str or Path
    t : ndarray, shape (K,)
        Seconds, strictly increasing.
    q : ndarray, shape (K, 6)
        Radians.

    Returns
    -------
    Path
    """
    path = Path(path)
    atomic_write_text(path, joints_csv_text(t, q), newline="")
    return path


def read_plan_csv(path) -> tuple[np.ndarray, np.ndarray]:
    """Read and validate a ``PLAN.csv`` written by :func:`write_plan_csv` (or by hand).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    t : ndarray, shape (K,)
        Seconds, strictly increasing.
    q : ndarray, shape (K, 6)
        Radians, in the order of ``robot.JOINT_NAMES`` (the columns may come in any order).

    Raises
    ------
    ValueError
        Naming the file and the row (1-based, the header is row 1) or column: a missing file,
        a header that is not ``t`` plus each joint name once, a row with the wrong number of
        fields, a value that is not a finite number, times that do not increase, an angle
        outside the joint limits (1e-9 rad tolerance), fewer than 2 rows.
    """
    return read_joints_csv(path, "plan file (CSV)")


# --------------------------------------------------------------------------------------------
# Benchmark figures of several scenes and methods
# --------------------------------------------------------------------------------------------

def anytime_benchmark(model, scenes: dict, methods=("mcrrm", "prm"), samples: int = 100_000,
                      seed: int = 0, window: int = CONVERGE_WINDOW,
                      rtol: float = CONVERGE_RTOL) -> dict:
    """Run each method on each scene for the whole budget and collect its anytime figures.

    Every run uses the whole budget (no early stop), so that the cost at 1k, 10k and 100k
    samples is known; where the default stopping rule would have stopped is read off the same
    run's history (``dgmp.problem.convergence_stop``: a run with the rule repeats the full run up to
    its stop). Untimed before them: the first scene's problem is built and each method runs
    500 samples on the last scene's, so that no timed run pays for a cache fill or numba's
    compilation.

    Parameters
    ----------
    model : TaskModel
    scenes : dict of str to Scene
        Named execution scenes.
    methods : sequence of str
        Planning methods (:data:`METHODS`).
    samples : int
        Sample budget of every run.
    seed : int
        Seed of every run.
    window, rtol : int, float
        The stopping rule to emulate.

    Returns
    -------
    dict
        ``{scene: {method: figures}}`` with the keys of :func:`anytime_figures` plus
        ``build_s`` (seconds to build the collision checker and the guiding path, once per
        scene), ``plan_s`` (build_s + the run's seconds), ``guide_components`` (pieces of the
        guiding path left by the obstacles, 1 when it is free), and the emulated stop:
        ``stop_samples``, ``stop_cost``, ``stop_s`` (None when the rule never held: the run
        would have used its whole budget), ``stop_plan_s`` (build_s + stop_s).
    """
    from dgmp.problem import guide_components

    out = {}
    if scenes:  # warm-up, not timed: the caches of the robot's collision geometry, and numba's
        # kernels (read from its disk cache, or compiled when the code changed) by short runs
        first, last = next(iter(scenes.values())), list(scenes.values())[-1]
        build_problem(model, first, Checker(first, model.tool))
        warm = build_problem(model, last, Checker(last, model.tool))
        for method in methods:
            plan_problem(warm, method, samples=min(samples, 500), seed=seed)
    for name, scene in scenes.items():
        t0 = perf_counter()
        problem = build_problem(model, scene, Checker(scene, model.tool))
        build_s = perf_counter() - t0
        n_comp = int(guide_components(problem).max()) + 1
        out[name] = {}
        for method in methods:
            options = {"converge_window": None} if method in ROADMAP_METHODS else {}
            p = plan_problem(problem, method, samples=samples, seed=seed, **options)
            fig = anytime_figures(p, marks=(1_000, 10_000, 100_000))
            stop = convergence_stop(p.history, window, rtol)
            if stop is None and p.solved and p.samples == 0:
                stop = (0, p.cost, p.seconds)  # returned at once (free guiding path)
            fig.update(build_s=build_s, plan_s=build_s + p.seconds, guide_components=n_comp,
                       stop_samples=None if stop is None else int(stop[0]),
                       stop_cost=None if stop is None else float(stop[1]),
                       stop_s=None if stop is None else float(stop[2]),
                       stop_plan_s=None if stop is None else build_s + float(stop[2]))
            out[name][method] = fig
    return out


# --------------------------------------------------------------------------------------------
# A hand-built stand-in model (tests, benchmarks, notebooks without demonstrations)
# --------------------------------------------------------------------------------------------

CARRY_LANDMARKS = ("chair", "bowl", "cup")
"""Landmark frames of :func:`hand_model`."""

CARRY_KEYFRAMES = np.array([[-0.144002, 0.92745, -0.200159, 1.517157, 1.312434, -0.578269],
                            [-0.168256, 0.902103, -0.043427, 1.399339, 1.274827, -0.605039],
                            [-0.130086, 0.861999, 0.121695, 1.29308, 1.260663, -0.639471],
                            [-0.081636, 0.714043, 0.309502, 1.211286, 1.130067, -0.651922],
                            [0.132229, 0.373769, 0.293691, 0.897364, 1.130561, -0.25802]])
"""Five level spoon poses (radians) from 7 cm above the nominal bowl to 9 cm above the nominal
cup, collision-free in the nominal sugar scene (``tests/planning_fixtures.carry_keyframes``
computes them by IK in about 10 s; stored)."""


def carry_path(T: int = 200) -> np.ndarray:
    """The stand-in carry from bowl to cup, (T, 6) radians: PCHIP through CARRY_KEYFRAMES."""
    from scipy.interpolate import PchipInterpolator

    keys = CARRY_KEYFRAMES
    return PchipInterpolator(np.linspace(0.0, 1.0, len(keys)), keys, axis=0)(
        np.linspace(0.0, 1.0, T))


def hand_model(path: np.ndarray | None = None, scene=None, joint_std: float = 0.1,
               point_std: float = 0.02, dt: float = 0.05,
               landmarks=CARRY_LANDMARKS) -> TaskModel:
    """A hand-built TaskModel whose means are ``path``: a stand-in for a learned sugar model.

    Not learned from demonstrations: the means are exactly ``path`` (joint angles) and its
    tool points expressed in the landmark frames of ``scene``, with constant isotropic
    covariances, so ``H(path[t], t) = 0`` in ``scene`` and the guiding path is ``path``.
    Used by the tests and, until ``data/demos/sugar`` exists, by the benchmark (labelled so).

    Parameters
    ----------
    path : ndarray, shape (T, 6), optional
        Mean joint angles, radians (default ``carry_path(200)``).
    scene : Scene, optional
        Where the landmark frames are taken (default the nominal sugar scene).
    joint_std, point_std : float
        Standard deviation of every joint (radians) and tool-point coordinate (metres).
    dt : float
        Seconds per slot.
    landmarks : tuple of str

    Returns
    -------
    TaskModel
    """
    path = carry_path() if path is None else np.asarray(path, dtype=float)
    scene = tasks.nominal_scene("sugar") if scene is None else scene
    T = len(path)
    R, o = features.landmark_frames(scene.landmarks, landmarks)
    local = features.to_local(robot.tool_points(path, "spoon"), R, o)        # (T, M, P, 3)
    mean = np.hstack([path, local.reshape(T, -1)])
    P = len(robot.TOOLS["spoon"].points)
    cov = [np.tile(np.eye(6) * joint_std ** 2, (T, 1, 1))]
    cov += [np.tile(np.eye(3 * P) * point_std ** 2, (T, 1, 1)) for _ in landmarks]
    return TaskModel(tool="spoon", landmarks=tuple(landmarks), mean=mean, cov=cov,
                     weight=[np.linalg.inv(c) for c in cov], dt=dt,
                     floors=(joint_std,) + (point_std,) * len(landmarks))
