"""The fast engine: compiled kernels and the batched planner behind the readable definitions.

Selected by ``engine="fast"`` (the default, :data:`dgmp.ENGINES`); every module here has a
readable NumPy/SciPy counterpart that defines what it computes, and ``tests/test_engines.py``
holds the two equal.

* :mod:`~dgmp.fast.cost`: H(θ, t) and its edge sums, compiled
  (defined by :meth:`dgmp.learning.model.CostMetric.terms`);
* :mod:`~dgmp.fast.guide`: the guiding path's Gauss-Newton iterations
  (defined by :func:`dgmp.planning.guide.lm_iterations_numpy`);
* :mod:`~dgmp.fast.collide`: the collision checker's bounds
  (defined by ``dgmp.world.collision.Checker._bounds_numpy``);
* :mod:`~dgmp.fast.knn`, :mod:`~dgmp.fast.path`: a growing k-d tree and repaired shortest paths
  (scipy's ``cKDTree`` and ``csgraph.dijkstra`` in the reference);
* :mod:`~dgmp.fast.mcrrm`: MC-RRM batched, with shared nodes, lazy checks and pruning
  (defined by :func:`dgmp.planning.mcrrm.plan_mcrrm`, the paper's loop).

The kernels import no other part of dgmp (their callers pass every table as arrays); the
batched planner reads :mod:`dgmp.problem`, the interface both engines implement.
"""
