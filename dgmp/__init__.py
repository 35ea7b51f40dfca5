"""dgmp: Demonstration-Guided Motion Planning (Ye & Alterovitz), replicated.

The package is laid out by the method's phases, each a subpackage with one job; a layer imports
only from the layers before it (``tests/test_layers.py``)::

    dgmp                the engine switch (ENGINES), dgmp.files (atomic writes) and
                        dgmp.problem (the planning problem both engines implement)
    dgmp.fast           the fast engine: compiled kernels and the batched MC-RRM
    dgmp.world          robot, scene, tasks, collision, sim (PyBullet), planar (2-D problem)
    dgmp.learning       demos -> features -> align -> model (H)            chapters 2, 3
    dgmp.planning       guide -> mcrrm, repair, baselines, peers, dmp,     chapters 4, 5, 8, 9
                        methods (the registry), pipeline (model + scene -> timed plan)
    dgmp.judging        evaluate (sugar plans), sugar (the grain judges), wiping   chapters 2, 6, 7
    dgmp.study          executor -> experiment, sweep; uncertainty, report,    chapters 6, 10,
                        plots, render, bench, book, cli                        results

Chapter 1 walks through :mod:`dgmp.world`. Where to read (and edit) the method as the paper
states it: H is :meth:`dgmp.learning.model.CostMetric.terms`; the guiding path
:func:`dgmp.planning.guide.guiding_path`; MC-RRM's loop :func:`dgmp.planning.mcrrm.plan_mcrrm`;
the edge cost and the time index :func:`dgmp.problem.edge_cost`, :func:`dgmp.problem.time_index`.

Public names
------------
``from dgmp.learning import model``: :func:`~dgmp.learning.model.learn`,
:class:`~dgmp.learning.model.TaskModel`, :class:`~dgmp.learning.model.CostMetric`;
``from dgmp import planning``: :func:`~dgmp.planning.pipeline.plan`,
:func:`~dgmp.planning.pipeline.build_problem`, :func:`~dgmp.planning.pipeline.plan_problem`,
:func:`~dgmp.planning.pipeline.timed_trajectory`; ``from dgmp.planning import methods``:
:data:`~dgmp.planning.methods.REGISTRY`; ``from dgmp.judging import evaluate``:
:func:`~dgmp.judging.evaluate.evaluate`; ``from dgmp.study import experiment``:
:func:`~dgmp.study.experiment.run`; every module lists its own in ``__all__``.

Notation (paper symbol -> name in the code)
-------------------------------------------
==============  ==============================================================
paper           code
==============  ==============================================================
θ               ``q``: joint angles, shape (..., 6), radians
t               ``t``: integer index into the aligned time axis
X_i^θ           ``Demonstration.q``: one demonstration's joint angles, (T_i, 6)
x̂_t^(k)         ``TaskModel.means[k][t]``: mean of motion feature k at slot t
Σ̂_t^(k)         ``TaskModel.covs[k][t]``: covariance of feature k at slot t
W               ``learning.align.weights``: inverse-covariance weights used by DTW
H(θ, t)         ``TaskModel.cost(scene)(Q, t)``: the learned cost metric
H_e(x1, x2)     ``problem.edge_cost``: cost of a straight C-space edge
k(x)            ``problem.time_index``: time index of the nearest guide point
C_i             ``problem.guide_components``: connected pieces of the guiding path
d_max           ``MCRRMOptions.d_max``: the extension step, radians
==============  ==============================================================

Conventions: positions in metres, angles in radians, quaternions (x, y, z, w)
as PyBullet uses them, frames named ``a2b`` / ``p_in_b``.

Engines
-------
Each step that has a compiled implementation also has a readable NumPy/SciPy one, and one
switch, ``engine``, selects between them (:data:`ENGINES`):

* ``"fast"`` (default): :mod:`dgmp.fast`, the compiled kernels (numba) of
  :mod:`dgmp.fast.cost` (H and its edge sums), :mod:`dgmp.fast.guide` (the guiding path's
  iterations) and :mod:`dgmp.fast.collide` (the collision checker's bounds), and
  :func:`dgmp.fast.mcrrm.plan_mcrrm` (batches, shared nodes, lazy checks, pruning);
* ``"reference"``: the NumPy/SciPy definitions only
  (:meth:`dgmp.learning.model.CostMetric.terms`, :func:`dgmp.planning.guide.lm_iterations_numpy`,
  ``Checker._bounds_numpy``), no compiled kernel called; MC-RRM is
  :func:`dgmp.planning.mcrrm.plan_mcrrm`, the paper's Sec. 3.2.1 one sample at a time (scipy's
  Dijkstra, brute-force nearest nodes).

The problem carries its engine (``PlanningProblem.engine``), so ``planning.plan_problem``
picks the planner by it. ``TaskModel.cost(scene, engine=...)``,
``collision.Checker(scene, engine=...)``, ``planning.build_problem(..., engine=...)``,
``planning.plan(..., engine=...)``, ``experiment.run(..., engine=...)`` and
``dgmp plan/experiment --engine`` take it; the tests hold the two engines equal
(``tests/test_engines.py``).
"""

__version__ = "0.1.0"

ENGINES = ("fast", "reference")
"""The engines of the cost metric, the guiding path and the collision checker (see above)."""


def check_engine(engine) -> str:
    """``engine`` if it is one of :data:`ENGINES`, else ValueError naming the allowed ones."""
    if not isinstance(engine, str) or engine not in ENGINES:
        raise ValueError(f"engine: expected one of {list(ENGINES)}, got {engine!r}")
    return engine
