"""Learning from demonstrations (Sec. 3.1): from recorded motions to the cost metric H(θ, t).

Chapters 2 (demonstrations) and 3 (learning) walk through it.

* :mod:`~dgmp.learning.demos`: the demonstrations (recorded, or from the synthetic demonstrator);
* :mod:`~dgmp.learning.features`: motion features: joint angles and tool points per landmark;
* :mod:`~dgmp.learning.align`: dynamic time warping, re-weighted by the learned covariances;
* :mod:`~dgmp.learning.model`: time-dependent means and covariances, and H
  (:meth:`~dgmp.learning.model.CostMetric.terms` is its definition).
"""
