"""The study: experiments over case sets, the results page, figures, benchmarks, the book.

Chapters 6 (the sugar experiment), 8, 10 (how sure we are) and the results page walk through it.

* :mod:`~dgmp.study.executor`: the tasks (one plan and its judgement each) and their runner, in
  this process or on Dask, that experiments and sweeps share;
* :mod:`~dgmp.study.experiment`: a case set planned by several methods and judged
  (``RESULTS.csv``): the small case of a sweep;
* :mod:`~dgmp.study.sweep`: ``dgmp sweep``, a grid of cases x methods x seeds x settings on
  ``dask.distributed``, resumable;
* :mod:`~dgmp.study.uncertainty`: rates with intervals over seeds, the spread across seeds,
  McNemar's paired test;
* :mod:`~dgmp.study.report`: success rates, intervals and the paper's numbers;
* :mod:`~dgmp.study.plots`, :mod:`~dgmp.study.render`: the figures and the rendered frames;
* :mod:`~dgmp.study.bench`: ``python -m dgmp.study.bench``, benchmarks that print figures;
* :mod:`~dgmp.study.book`: ``python -m dgmp.study.book``, runs every chapter and builds the book;
* :mod:`~dgmp.study.cli`: the ``dgmp`` command.
"""
