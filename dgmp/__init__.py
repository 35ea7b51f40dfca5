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
"""

__version__ = "0.1.0"
