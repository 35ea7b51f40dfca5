"""dgmp: Demonstration-Guided Motion Planning (Ye & Alterovitz), replicated.

The package follows the paper's data flow, one module per step::

    robot, scene -> demos -> features -> align -> model -> guide -> mcrrm
    -> evaluate -> experiment -> plots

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
W               ``align.weights``: inverse-covariance weights used by DTW
H(θ, t)         ``TaskModel.cost(scene)(Q, t)``: the learned cost metric
H_e(x1, x2)     ``mcrrm.edge_cost``: cost of a straight C-space edge
k(x)            ``mcrrm.time_index``: time index of the nearest guide point
C_i             ``mcrrm`` components: connected pieces of the guiding path
d_max           ``MCRRMOptions.d_max``: the extension step, radians
==============  ==============================================================

Conventions: positions in metres, angles in radians, quaternions (x, y, z, w)
as PyBullet uses them, frames named ``a2b`` / ``p_in_b``.

Engines
-------
Each step that has a compiled implementation also has a readable NumPy/SciPy one, and one
switch, ``engine``, selects between them (:data:`ENGINES`):

* ``"fast"`` (default): the compiled kernels (numba) of :mod:`dgmp.fastcost` (H and its edge
  sums), :mod:`dgmp.fastguide` (the guiding path's iterations) and :mod:`dgmp.fastcollide`
  (the collision checker's bounds);
* ``"reference"``: the NumPy/SciPy definitions only (:meth:`dgmp.model.CostMetric.terms`,
  :func:`dgmp.guide.lm_iterations_numpy`, ``Checker._bounds_numpy``), no compiled kernel
  called; MC-RRM is then :func:`dgmp.mcrrm_reference.plan_mcrrm_reference`, the paper's
  Sec. 3.2.1 one sample at a time (scipy's Dijkstra, brute-force nearest nodes), where the fast
  engine runs :func:`dgmp.mcrrm.plan_mcrrm` (batches, shared nodes, lazy checks, pruning).

The problem carries its engine (``PlanningProblem.engine``), so ``planning.plan_problem``
picks the planner by it.

``TaskModel.cost(scene, engine=...)``, ``collision.Checker(scene, engine=...)``,
``planning.build_problem(..., engine=...)``, ``planning.plan(..., engine=...)``,
``experiment.run(..., engine=...)`` and ``dgmp plan/experiment --engine`` take it; the tests
hold the two engines equal (``tests/test_engines.py``).
"""

__version__ = "0.1.0"

ENGINES = ("fast", "reference")
"""The engines of the cost metric, the guiding path and the collision checker (see above)."""


def check_engine(engine) -> str:
    """``engine`` if it is one of :data:`ENGINES`, else ValueError naming the allowed ones."""
    if not isinstance(engine, str) or engine not in ENGINES:
        raise ValueError(f"engine: expected one of {list(ENGINES)}, got {engine!r}")
    return engine
