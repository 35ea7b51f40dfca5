"""Sweeps: the grid of (case set, case, method, seed, setting) plans on ``dask.distributed``.

A sweep answers how sure a success rate is: the same cases planned with several seeds, sample
budgets, demonstration subsets, covariance ridges and extension steps. Its tasks are those of
:mod:`dgmp.study.executor` (one plan and its judgement each, or one case's feasibility search,
shared by the methods of that case and seed), run on a Dask cluster: an embedded
``LocalCluster`` (one single-threaded worker process per core) or a running one (``dask
scheduler`` and ``dask worker ADDRESS`` on each machine, the environment installed from
``environment.lock``). ``dgmp experiment`` is the small case: one seed, one setting, given a
model.

Output folder ``DIR``::

    DIR/SWEEP.json       what every row depends on beyond its own key (judge, engine, cases, demos)
    DIR/tasks/*.json     one row per finished task, each written atomically as it arrives
    DIR/RESULTS.csv      the merged table (:data:`SWEEP_COLUMNS`), written at the end

Rerunning the same command (or one with more seeds, settings or cases) runs only the tasks that
have no row in ``DIR/tasks``, so a killed client or a lost worker loses only the tasks that were
running. A worker that dies mid-task has its task retried on another worker by the scheduler.

The learned models are computed once per (demonstration subset, ridge) on the client and
scattered to the workers with their demonstrations, not pickled into every task.
"""

from __future__ import annotations

import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pandas as pd

from dgmp.files import atomic_write_text
from dgmp.judging import evaluate as ev
from dgmp.study import executor
from dgmp.study.executor import (FEASIBILITY, SETTING_COLUMNS, SWEEP_COLUMNS, Task, close_client,
                                 grid, open_client, run_task)

__all__ = ["SWEEP_COLUMNS", "SETTING_COLUMNS", "FEASIBILITY", "Task", "grid", "demo_subset",
           "run_task", "sweep", "read_sweep", "open_client", "close_client", "cluster_command"]


def demo_subset(demos, k: int | None, seed: int = 0) -> list:
    """``k`` of ``demos`` drawn without replacement by ``seed`` (in their order); all for None.

    Raises
    ------
    ValueError
        When ``k`` exceeds the number of demonstrations.
    """
    demos = list(demos)
    if k is None or k == len(demos):
        return demos
    if k > len(demos):
        raise ValueError(f"demo_counts: {k} demonstrations asked for, {len(demos)} given")
    key = [int(seed), int(k), zlib.crc32(b"demos")]
    pick = np.random.default_rng(np.random.SeedSequence(key)).choice(len(demos), k, replace=False)
    return [demos[i] for i in sorted(pick)]


def _learn(demos, k, ridge, subset_seed):
    from dgmp.learning import model

    subset = demo_subset(demos, k, subset_seed)
    options = model.LearnOptions() if ridge is None else model.LearnOptions(ridge=float(ridge))
    return model.learn(subset, options), subset


def read_sweep(out) -> pd.DataFrame:
    """Every finished row in a sweep folder (``DIR/tasks``), feasibility merged
    (:func:`dgmp.study.executor.merge`), sorted by case set, case, method, seed and settings.

    Raises
    ------
    ValueError
        When ``out`` holds no sweep.
    """
    executor.read_header(out)
    return executor.sorted_table(executor.merge(list(executor.finished_rows(out).values())))


def sweep(case_sets: dict, demos, methods, seeds, out, budgets=(100_000,), demo_counts=(None,),
          ridges=(None,), d_maxes=(None,), judge: str = "fast",
          feasibility_samples: int = ev.FEASIBILITY_SAMPLES,
          converge_window: int | None = executor.CONVERGE_WINDOW,
          engine: str = "fast", subset_seed: int = 0, client=None, scheduler: str | None = None,
          workers: int | None = None, progress: bool = True, log=sys.stderr) -> pd.DataFrame:
    """Run a sweep's grid (:func:`grid`) on a Dask cluster into ``out``; the rows of this grid.

    Parameters
    ----------
    case_sets : dict of str to sequence of (str, Scene)
        Case sets by name (e.g. the file's stem) to their cases.
    demos : sequence of Demonstration
        The demonstrations; each model is learned from a subset of them (:func:`demo_subset`).
    methods, seeds, budgets, demo_counts, ridges, d_maxes
        The grid (:func:`grid`).
    out : str or Path
        The sweep folder (created; an existing one is continued).
    judge : str
        The grain simulation (:data:`dgmp.judging.evaluate.JUDGES`).
    feasibility_samples : int
        Budget of each feasibility search segment (default ``dgmp experiment``'s); 0 runs no
        feasibility task (``feasible`` is then unknown).
    converge_window : int or None
        Early stop of MC-RRM and PRM (:data:`dgmp.study.executor.CONVERGE_WINDOW`).
    engine : str
        ``"fast"`` or ``"reference"``.
    subset_seed : int
        Seed of the demonstration subsets.
    client : distributed.Client, optional
        Run on this client; else on the scheduler at ``scheduler``, else on an embedded
        ``LocalCluster`` of ``workers`` processes (default one per core; 1 runs the tasks in
        this process) opened and closed here (:func:`dgmp.study.executor.execute`).
    progress : bool
        A progress bar (tasks done, rate, time left) on stderr.
    log : file
        Where the dashboard's address and the learning steps are printed (None: nowhere).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`SWEEP_COLUMNS`, one row per method task of the grid, in grid order.

    Raises
    ------
    ValueError
        For a bad grid (:func:`grid`), judge or engine, or an ``out`` holding another sweep.
    KeyboardInterrupt
        When interrupted: running tasks are cancelled; finished rows stay in ``out``.
    """
    def say(text):
        if log is not None:
            print(text, file=log, flush=True)

    settings = executor.task_settings(judge, feasibility_samples, converge_window, engine,
                                      subset_seed=int(subset_seed))
    demos = list(demos)
    if not demos:
        raise ValueError("demos: expected at least one demonstration")
    tasks = grid(case_sets, methods, seeds, budgets, demo_counts, ridges, d_maxes,
                 feasibility=bool(feasibility_samples))
    for k in {t.demos for t in tasks if t.demos is not None}:
        if k > len(demos):
            raise ValueError(f"demo_counts: {k} demonstrations asked for, {len(demos)} given")
    out = Path(out)
    fingerprint = executor.fingerprint([[d.name, np.round(np.asarray(d.q), 9).tolist()]
                                         for d in demos])
    executor.check_header(out, executor.folder_header(case_sets, settings,
                                                      {"demonstrations": fingerprint}))

    def bundle(model_key):
        t0 = time.perf_counter()
        learned = _learn(demos, model_key[0], model_key[1], subset_seed)
        say(f"sweep: learned the model of {len(learned[1])} demonstrations, ridge "
            f"{model_key[1] or 'default'} in {time.perf_counter() - t0:.1f} s")
        return learned

    done = executor.execute(tasks, case_sets, bundle, settings, out, client=client,
                            scheduler=scheduler, workers=workers, progress=progress,
                            desc="sweep", log=say)
    df = executor.merge([done[t.key] for t in tasks])
    whole = executor.sorted_table(executor.merge(list(done.values())))   # every row in DIR/tasks
    atomic_write_text(out / "RESULTS.csv", whole.to_csv(index=False, float_format="%.6g",
                                                        lineterminator="\n"))
    return df


def cluster_command(n_cases: int = 270, case_seed: int = 2026, seeds: str = "0-9",
                    methods=("mcrrm", "mean", "rrt"), budgets=(100_000,), demo_counts=(),
                    scheduler: str = "tcp://HOST:8786", out: str = "sweep-full") -> str:
    """The shell commands of a full-size sweep on a running cluster: draw ``n_cases`` cases with
    ``dgmp cases`` (seed ``case_seed``, not a seed of a committed case set), then ``dgmp sweep``
    them with the held-out set against ``scheduler``."""
    cases = f"cases-{n_cases}.json"
    sweep_args = [f"--cases {cases} data/cases/sugar-heldout.json",
                  f"--methods {' '.join(methods)}", f"--seeds {seeds}",
                  f"--samples {' '.join(str(b) for b in budgets)}"]
    if demo_counts:
        sweep_args.append(f"--demos-subsets {' '.join(str(k) for k in demo_counts)}")
    sweep_args += [f"--scheduler {scheduler}", f"--out {out}"]
    return (f"dgmp cases --task sugar --n {n_cases} --seed {case_seed} --prefix big --out {cases}\n"
            "dgmp sweep " + " \\\n    ".join(sweep_args))
