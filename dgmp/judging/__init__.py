"""Judging an executed plan: contacts, the plan's own scoop, the sugar grains, the wipe.

Chapters 2 (the grain judge), 6 (the sugar experiment) and 7 (table cleaning) walk through it.

* :mod:`~dgmp.judging.evaluate`: a sugar plan executed and judged (feasibility, contacts,
  scoop, grains);
* :mod:`~dgmp.judging.sugar`: the grain judges (reference physics and the fast judge) and
  their agreement;
* :mod:`~dgmp.judging.wiping`: a cleaning plan judged (the towel on the table, the S covered).
"""
