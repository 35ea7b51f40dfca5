"""Planning (Sec. 3.2): the guiding path, MC-RRM, our repaired guide, baselines and peers.

Chapters 4 (the guiding path), 5 (MC-RRM), 8 (beyond the paper) and 9 (time) walk through it.

* :mod:`~dgmp.planning.guide`: the guiding path, argmin H per time step under joint limits;
* :mod:`~dgmp.planning.mcrrm`: MC-RRM as the paper states it, one sample at a time (the
  reference engine; the fast engine's is :mod:`dgmp.fast.mcrrm`);
* :mod:`~dgmp.planning.repair`: our repaired guiding path;
* :mod:`~dgmp.planning.baselines`: PRM, RRT, RRT-Connect and the mean trajectory;
* :mod:`~dgmp.planning.peers`, :mod:`~dgmp.planning.dmp`: OMPL's planners and the DMP peer;
* :mod:`~dgmp.planning.methods`: every method declared once (the registry);
* :mod:`~dgmp.planning.pipeline`: from a model and a scene to a timed plan (build the problem,
  run a method, time the path); its public names are this package's (``planning.plan``).
"""

from dgmp.planning.pipeline import *  # noqa: F401,F403
from dgmp.planning.pipeline import __all__  # noqa: F401
