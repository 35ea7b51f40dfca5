"""The executor of plans: one task is one plan and its judgement, run here or on Dask.

Both ``dgmp experiment`` (:func:`dgmp.study.experiment.run`: one seed, one setting) and
``dgmp sweep`` (:func:`dgmp.study.sweep.sweep`: the grid of seeds and settings) are a list of
:class:`Task` run by :func:`execute`:

* a task is a plan of one method on one case (:func:`run_task`, through :func:`run_case`: plan,
  time, execute and judge it), or one case's feasibility search (:data:`FEASIBILITY`), shared by
  the methods of that case and seed;
* every random choice is seeded from the base seed and the (case id, method) pair
  (:func:`case_seed`), so a row does not depend on which worker ran it or in what order;
* tasks run in this process (one worker), or on a Dask cluster: an embedded ``LocalCluster`` of
  single-threaded worker processes (:func:`open_client`), or a running one (``dask scheduler``
  and ``dask worker ADDRESS`` on each machine, the environment installed from
  ``environment.lock``); a worker that dies mid-task has its task retried on another worker by
  the scheduler (Dask's ``distributed.scheduler.allowed-failures``);
* any exception inside a task becomes its row's ``status`` (``"error: ..."``; ``"infeasible:
  ..."`` for a start or goal in collision), never a crash of the run; an interruption
  (``KeyboardInterrupt``, also when it surfaces as another exception chained to it) stops it.

The output folder ``DIR``::

    DIR/SWEEP.json       what every row depends on beyond its own key (settings, case
                         checksums, the demonstrations or the model): :func:`check_header`
    DIR/tasks/*.json     one row per finished task, each written atomically as it arrives

Running the same tasks into the same folder again runs only those without a row, so a killed
client or a lost worker loses only the tasks that were running.

Columns of a row (:data:`SWEEP_COLUMNS`): ``RESULTS.csv``'s (:data:`COLUMNS`, DESIGN.md:
``case, method, feasible, success, spilled_fraction, delivered_fraction, min_clearance_m,
collided, cost, plan_seconds, samples, status``), then the task's settings and the worker that
ran it with its seconds. ``status`` is ``"success"``, the reason of a failure (``"collision:
jar"``, ``"no_scoop"``, ``"spilled"``, ``"not_delivered"``: :data:`dgmp.judging.evaluate.STATUSES`),
``"no_solution"`` (the planner ran out of samples), ``"infeasible: <what>"`` (the start or the
goal is in collision, naming what it touches) or ``"error: <what>"``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
import zlib
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from dgmp import planning
from dgmp.files import atomic_write_text
from dgmp.judging import evaluate as ev
from dgmp.planning import methods as registry
from dgmp.planning import plan_path, save_plan
from dgmp.problem import EndpointCollision
from dgmp.world.collision import Checker

__all__ = ["COLUMNS", "METHODS", "CONVERGE_WINDOW", "FEASIBILITY", "SETTING_COLUMNS",
           "SWEEP_COLUMNS", "Task", "case_seed", "run_case", "case_feasibility", "empty_row",
           "error_status", "results_frame", "grid", "task_settings", "run_task", "folder_header", "check_header",
           "finished_rows", "merge", "sorted_table", "fingerprint", "execute", "open_client",
           "close_client"]

COLUMNS = ("case", "method", "feasible", "success", "spilled_fraction", "delivered_fraction",
           "min_clearance_m", "collided", "cost", "plan_seconds", "samples", "status")
"""The columns of ``RESULTS.csv``, in order (DESIGN.md)."""


METHODS = ("mcrrm", "mean", "rrt")
"""Methods compared by default: DGMP, the mean time-aligned trajectory, RRT (Sec. 4)."""


CONVERGE_WINDOW = planning.CONVERGE_WINDOW
"""Default early stop of the anytime roadmap planners (MC-RRM, PRM) in an experiment: the
stopping rule of :mod:`dgmp.planning` (stop when the best cost fell by at most
``planning.CONVERGE_RTOL`` over this many samples); the budget stays the paper's 100,000
samples.  ``None`` runs every plan to the full budget (the paper's protocol)."""


_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                "BLIS_NUM_THREADS", "NUMEXPR_NUM_THREADS", "NUMBA_NUM_THREADS")
"""Thread counts set to 1 in worker processes: BLAS, and numba's (the compiled edge costs)."""


def case_seed(seed: int, case_id: str, method: str) -> int:
    """The seed of one (case, method): a function of the base seed and the names only.

    The seed is ``SeedSequence([seed, crc32(case_id), crc32(method)])``'s first word: the
    same row gets the same seed whichever worker runs it and in whatever order, and renaming
    a case (or a method) changes its seed, hence its plan.

    Parameters
    ----------
    seed : int
        Base seed of the run.
    case_id : str
    method : str
        A method name, or ``"feasibility"`` for the case's feasibility search.

    Returns
    -------
    int
        In [0, 2**32).
    """
    key = [int(seed), zlib.crc32(str(case_id).encode()), zlib.crc32(method.encode())]
    return int(np.random.SeedSequence(key).generate_state(1)[0])


def empty_row(case_id: str, method: str, feasible) -> dict:
    """A row (keys :data:`COLUMNS`) of a plan not made yet: no success, NaN figures."""
    return {"case": case_id, "method": method, "feasible": feasible, "success": False,
            "spilled_fraction": math.nan, "delivered_fraction": math.nan,
            "min_clearance_m": math.nan, "collided": None,
            "cost": math.nan, "plan_seconds": math.nan, "samples": 0, "status": ""}


def error_status(exc: BaseException) -> str:
    """The ``status`` of a row whose task raised ``exc`` (``"infeasible: ..."`` for a start or
    goal in collision, else ``"error: <type>: <message>"``, at most 300 characters); an
    interruption behind ``exc`` is raised instead."""
    _reraise_interruption(exc)
    text = " ".join(str(exc).split())
    if isinstance(exc, EndpointCollision):     # the case, not the method, is at fault
        return f"infeasible: {text}"[:300]
    return f"error: {type(exc).__name__}: {text}"[:300]


def _reraise_interruption(exc: BaseException) -> None:
    """Raise the ``KeyboardInterrupt`` behind ``exc``, if any: an interruption that arrived
    inside compiled code can surface as another exception (numba's ``SystemError ... returned a
    result with an exception set``) chained to it, and must stop the run, not become a row."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, KeyboardInterrupt):
            raise exc
        exc = exc.__cause__ or exc.__context__


def run_case(case_id: str, scene, model, methods=METHODS, samples: int = 100_000,
             seed: int = 0, judge: str = "fast",
             converge_window: int | None = CONVERGE_WINDOW,
             plans_dir=None, demos=None,
             seconds: float | None = None, rrt_via=None, engine: str = "fast",
             options: dict | None = None) -> list[dict]:
    """All methods on one case; exceptions become the rows' status.

    The case's feasibility is a task of its own (:func:`case_feasibility`): ``feasible`` is
    unknown (None) in these rows.

    Parameters
    ----------
    case_id : str
    scene : Scene
    model : dgmp.learning.model.TaskModel
    methods : sequence of str
        Methods of :data:`dgmp.planning.METHODS`.
    samples : int
        Sample budget of the sampling planners.
    seed : int
        Base seed (see :func:`case_seed`).
    judge : str
        The grain simulation of every execution (:data:`dgmp.judging.evaluate.JUDGES`).
    converge_window : int or None
        Early stop of MC-RRM and PRM (:data:`CONVERGE_WINDOW`).
    plans_dir : str or Path, optional
        Save every solved plan there as ``<case>-<method>.npz`` (:func:`dgmp.planning.save_plan`).
    rrt_via : tuple of int, optional
        Key slots RRT and RRT-Connect (``planning.VIA_METHODS``) pass through (``via``);
        default :func:`dgmp.judging.evaluate.key_slots` of ``demos`` when they are given, else none
        (start to goal).
    demos : sequence of Demonstration, optional
        The demonstrations the model was learned from; method ``"dmp"``
        (:func:`dgmp.planning.dmp.plan_dmp`) needs them.
    seconds : float, optional
        Wall-clock budget of each sampling planner per case (MC-RRM, PRM, RRT and the
        ``ompl-*`` planners of :mod:`dgmp.planning.peers`: ``planning.plan_problem``'s ``seconds``);
        default none, and ``peers.OMPLOptions.seconds`` for the ``ompl-*`` planners.
    engine : str
        ``"fast"`` or ``"reference"``: the engine of the cost metric, the guiding path and the
        collision checkers of the planning problem and of the feasibility search
        (:func:`dgmp.planning.build_problem`).
    options : dict, optional
        Further options of every sampling planner (``planning.plan_problem``'s ``**options``,
        e.g. ``{"d_max": 0.1}`` for MC-RRM), after the ones above.

    Returns
    -------
    list of dict
        One row per method, keys :data:`COLUMNS`.
    """
    rows = [empty_row(case_id, m, None) for m in methods]
    world = None
    try:
        from dgmp.world import sim

        checker = Checker(scene, model.tool, engine=engine)
        problem = planning.build_problem(model, scene, checker, engine=engine)
        world = sim.World(scene, model.tool)
    except Exception as exc:
        for r in rows:
            r["status"] = error_status(exc)
        if world is not None:
            world.close()
        return rows
    try:
        for row, method in zip(rows, methods):
            s = case_seed(seed, case_id, method)
            try:
                planner = ({"converge_window": converge_window}
                           if method in planning.ROADMAP_METHODS else {})
                entry = registry.get(method)
                if entry.kind == "demos":  # a peer LfD method (DMP), not a sampling planner
                    plan = entry.resolve_planner()(model, scene, demos, problem=problem)
                else:
                    if seconds is not None:  # a wall-clock budget (chapter 8)
                        planner["seconds"] = seconds
                    if method in planning.VIA_METHODS:
                        via = (ev.key_slots(model, demos) if rrt_via is None and demos
                               else tuple(rrt_via or ()))
                        if via:
                            planner["via"] = via
                    planner.update(options or {})
                    plan = planning.plan_problem(problem, method, samples=samples, seed=s,
                                                 **planner)
                row.update(cost=float(plan.cost), plan_seconds=float(plan.seconds),
                           samples=int(plan.samples))
                if not plan.solved:
                    row["status"] = "no_solution"
                    continue
                t, q = planning.timed_trajectory(plan, model.dt, tool=model.tool)
                result = ev.evaluate(scene, t, q, tool=model.tool, judge=judge, world=world)
                if plans_dir is not None:
                    save_plan(plan_path(plans_dir, case_id, method), plan, t, q,
                              result["fill_time"])
                row.update(success=bool(result["success"]),
                           spilled_fraction=result["spilled_fraction"],
                           delivered_fraction=result["delivered_fraction"],
                           min_clearance_m=result["min_clearance_m"],
                           collided=bool(result["collided"]), status=result["status"])
            except Exception as exc:
                row["status"] = error_status(exc)
    finally:
        world.close()
    return rows


def case_feasibility(case_id: str, scene, seed: int, samples: int = ev.FEASIBILITY_SAMPLES,
                     engine: str = "fast") -> bool:
    """Whether a case is feasible (:func:`dgmp.judging.evaluate.feasibility`), searched with the
    case's seed (``case_seed(seed, case_id, "feasibility")``) and the engine's spoon checker."""
    checker = None if engine == "fast" else Checker(scene, "spoon", engine=engine)
    feasible, _ = ev.feasibility(scene, samples=samples,
                                 seed=case_seed(seed, case_id, "feasibility"), checker=checker)
    return feasible


def json_line(row: dict) -> str:
    """A row as one JSON line (numpy scalars as Python ones; NaN as JSON's NaN)."""
    return json.dumps(row, default=lambda v: v.item() if hasattr(v, "item") else str(v)) + "\n"


def results_frame(rows: list[dict]) -> pd.DataFrame:
    """Rows as a DataFrame with the RESULTS.csv columns and dtypes."""
    df = pd.DataFrame(rows, columns=list(COLUMNS))
    for col in ("feasible", "collided"):
        df[col] = df[col].astype("boolean")            # unknown (an error) stays <NA>
    df["success"] = df["success"].astype(bool)
    df["samples"] = df["samples"].astype(np.int64)
    for col in ("spilled_fraction", "delivered_fraction", "min_clearance_m", "cost",
                "plan_seconds"):
        df[col] = df[col].astype(float)
    df["status"] = df["status"].astype(str)
    return df


@contextmanager
def _single_threaded_workers():
    """Set the BLAS and numba thread variables to 1 while worker processes start (they inherit
    them): the workers already share the cores."""
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


# ---------------------------------------------------------------------------
# Tasks.

FEASIBILITY = "feasibility"
"""The method name of a case's feasibility task (:func:`dgmp.judging.evaluate.feasibility`)."""


SETTING_COLUMNS = ("case_set", "seed", "budget", "demos", "ridge", "d_max")
"""The columns that, with ``case`` and ``method``, identify a task: the case set's name, the base
seed (:func:`case_seed`), the sample budget, the number of demonstrations
learned from, the model's covariance ridge (``LearnOptions.ridge``) and MC-RRM's extension step
(NaN: the method's default)."""


SWEEP_COLUMNS = (COLUMNS + SETTING_COLUMNS + ("worker", "task_seconds"))
"""The columns of a sweep's ``RESULTS.csv``: ``RESULTS.csv``'s, the settings, the worker that ran
the plan and its seconds (planning, judging and the feasibility search it waited for)."""


@dataclass(frozen=True)
class Task:
    """One cell of the grid: a plan of ``method`` on case ``case`` of ``case_set``.

    ``budget``, ``d_max`` and ``ridge`` are None where they do not apply (the mean trajectory
    has no budget, only MC-RRM has an extension step) or are the default; ``demos`` is None for
    every demonstration.  ``method`` is :data:`FEASIBILITY` for a case's feasibility search."""

    case_set: str
    case: str
    method: str
    seed: int
    budget: int | None = None
    demos: int | None = None
    ridge: float | None = None
    d_max: float | None = None

    @property
    def key(self) -> str:
        """A name of the task, stable across runs (its row's file name)."""
        text = json.dumps(asdict(self), sort_keys=True)
        return f"{self.method}-{hashlib.sha256(text.encode()).hexdigest()[:20]}"

    @property
    def model_key(self) -> tuple:
        """The model the task plans with: (number of demonstrations, ridge)."""
        return (self.demos, self.ridge)


def _takes(method: str, field: str) -> bool:
    """Whether ``method``'s options have ``field`` (e.g. ``d_max``)."""
    entry = registry.get(method)
    if entry.options is None:
        return False
    return field in {f.name for f in dataclasses.fields(entry.resolve_options())}


def grid(case_sets: dict, methods, seeds, budgets=(100_000,), demo_counts=(None,),
         ridges=(None,), d_maxes=(None,), feasibility: bool = True) -> list[Task]:
    """The tasks of a sweep, in a fixed order, without repeats.

    A setting a method does not take is dropped from its tasks (the mean trajectory is planned
    once per case, seed, demonstration subset and ridge, whatever the budgets; only methods
    whose options have ``d_max`` vary it). With ``feasibility`` each (case set, case, seed)
    also gets one :data:`FEASIBILITY` task.

    Parameters
    ----------
    case_sets : dict of str to sequence of (str, Scene)
    methods : sequence of str
        Names of :data:`dgmp.planning.methods.NAMES`.
    seeds : sequence of int
    budgets : sequence of int
    demo_counts : sequence of (int or None)
    ridges : sequence of (float or None)
    d_maxes : sequence of (float or None)
    feasibility : bool

    Returns
    -------
    list of Task

    Raises
    ------
    ValueError
        For an unknown method, an empty list, a repeated case id within a set, a non-positive
        budget, fewer than 2 demonstrations, or a non-positive ridge or extension step.
    """
    methods = list(methods)
    bad = [m for m in methods if m not in registry.NAMES]
    if bad:
        raise ValueError(f"methods: expected names from {list(registry.NAMES)}, got {bad}")
    for name, values in (("case_sets", case_sets), ("methods", methods), ("seeds", seeds),
                         ("budgets", budgets), ("demo_counts", demo_counts), ("ridges", ridges),
                         ("d_maxes", d_maxes)):
        if len(values) == 0:
            raise ValueError(f"{name}: expected at least one value")
    for v in seeds:
        if int(v) != v or v < 0:
            raise ValueError(f"seeds: expected integers >= 0, got {v!r}")
    for v in budgets:
        if v is None or int(v) != v or v < 1:
            raise ValueError(f"budgets: expected positive integers, got {v!r}")
    for v in demo_counts:
        if v is not None and (int(v) != v or v < 2):
            raise ValueError(f"demo_counts: expected integers >= 2, got {v!r}")
    for name, values in (("ridges", ridges), ("d_maxes", d_maxes)):
        for v in values:
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected numbers > 0, got {v!r}")
    tasks: dict[str, Task] = {}
    for set_name, cases in case_sets.items():
        ids = [cid for cid, _ in cases]
        if len(set(ids)) != len(ids):
            raise ValueError(f"case_sets: {set_name}: case ids must be unique")
        for cid in ids:
            for seed in seeds:
                if feasibility:
                    t = Task(set_name, cid, FEASIBILITY, int(seed))
                    tasks.setdefault(t.key, t)
                for method in methods:
                    sampled = registry.get(method).sampled
                    takes_d = _takes(method, "d_max")
                    for k in demo_counts:
                        for r in ridges:
                            for b in budgets:
                                for d in d_maxes:
                                    t = Task(set_name, cid, method, int(seed),
                                             int(b) if sampled else None,
                                             None if k is None else int(k),
                                             None if r is None else float(r),
                                             None if (d is None or not takes_d) else float(d))
                                    tasks.setdefault(t.key, t)
    return list(tasks.values())


def task_settings(judge: str = "fast", feasibility_samples: int = ev.FEASIBILITY_SAMPLES,
                  converge_window: int | None = CONVERGE_WINDOW, engine: str = "fast",
                  **more) -> dict:
    """The settings every task of a run shares (:func:`run_task`), as JSON values.

    Parameters
    ----------
    judge : str
        The grain simulation (:data:`dgmp.judging.evaluate.JUDGES`).
    feasibility_samples : int
        Budget of each feasibility search segment (0: no feasibility tasks).
    converge_window : int or None
        Early stop of MC-RRM and PRM (0 or None: the whole budget).
    engine : str
        ``"fast"`` or ``"reference"``.
    **more
        Further settings (``seconds``, ``rrt_via``, ``subset_seed``), JSON values.

    Raises
    ------
    ValueError
        For an unknown judge or engine.
    """
    from dgmp import check_engine

    if judge not in ev.JUDGES:
        raise ValueError(f"judge: expected one of {list(ev.JUDGES)}, got {judge!r}")
    check_engine(engine)
    return {"judge": str(judge), "feasibility_samples": int(feasibility_samples),
            "converge_window": None if not converge_window else int(converge_window),
            "engine": engine, **more}


def run_task(task: Task, scene, bundle, settings: dict) -> dict:
    """Plan and judge one task (a worker's job); the row, keys :data:`SWEEP_COLUMNS`.

    Parameters
    ----------
    task : Task
    scene : Scene
    bundle : (TaskModel, list of Demonstration) or None
        The model of the task's (demonstrations, ridge) and the demonstrations it was learned
        from; None for a feasibility task, which needs no model.
    settings : dict
        Of :func:`task_settings`: ``judge``, ``feasibility_samples``, ``converge_window``,
        ``engine``; optional ``seconds``, ``rrt_via`` and ``plans_dir`` (:func:`run_case`).
    """
    start = time.perf_counter()
    if task.method == FEASIBILITY:
        row = empty_row(task.case, FEASIBILITY, None)
        try:
            row["feasible"] = case_feasibility(
                task.case, scene, task.seed, settings["feasibility_samples"], settings["engine"])
        except Exception as exc:
            row["status"] = error_status(exc)
    else:
        model, demos = bundle
        options = {} if task.d_max is None else {"d_max": task.d_max}
        (row,) = run_case(
            task.case, scene, model, methods=(task.method,), samples=task.budget or 1,
            seed=task.seed, judge=settings["judge"], converge_window=settings["converge_window"], plans_dir=settings.get("plans_dir"),
            demos=demos, seconds=settings.get("seconds"), rrt_via=settings.get("rrt_via"),
            engine=settings["engine"], options=options)
    row.update(_settings_of(task))
    row.update(worker=_worker_name(), task_seconds=time.perf_counter() - start)
    return row


def _settings_of(task: Task) -> dict:
    nan = float("nan")
    return {"case_set": task.case_set, "seed": task.seed,
            "budget": nan if task.budget is None else task.budget,
            "demos": nan if task.demos is None else task.demos,
            "ridge": nan if task.ridge is None else task.ridge,
            "d_max": nan if task.d_max is None else task.d_max}


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"pid-{os.getpid()}"


# ---------------------------------------------------------------------------
# Rows.

def fingerprint(obj) -> str:
    """A short digest of a JSON value (16 hex digits)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:16]


def finished_rows(out) -> dict[str, dict]:
    """The rows in ``DIR/tasks`` by task key (a file that does not parse is not finished)."""
    out = Path(out)
    rows = {}
    for path in sorted((out / "tasks").glob("*.json")):
        try:
            rows[path.stem] = json.loads(path.read_text())
        except (ValueError, OSError):
            continue
    return rows


def _write_row(out: Path, key: str, row: dict) -> None:
    atomic_write_text(out / "tasks" / f"{key}.json", json_line(row))


def _table(rows) -> pd.DataFrame:
    """Rows as a sweep table: :data:`SWEEP_COLUMNS`, the RESULTS.csv dtypes and the settings'."""
    rows = list(rows)
    base = results_frame([{c: r.get(c) for c in COLUMNS} for r in rows])
    extra = pd.DataFrame([{c: r.get(c) for c in SWEEP_COLUMNS[len(COLUMNS):]}
                          for r in rows], columns=list(SWEEP_COLUMNS[len(COLUMNS):]))
    for col in ("budget", "demos", "ridge", "d_max", "task_seconds"):
        extra[col] = extra[col].astype(float)
    extra["seed"] = extra["seed"].astype(np.int64)
    return pd.concat([base, extra], axis=1)


def merge(rows: list[dict]) -> pd.DataFrame:
    """Method rows with ``feasible`` taken from their case's feasibility row (same case set,
    case and seed); the feasibility rows themselves are dropped."""
    feas = {(r["case_set"], r["case"], r["seed"]): r["feasible"] for r in rows
            if r["method"] == FEASIBILITY}
    merged = []
    for r in rows:
        if r["method"] != FEASIBILITY:
            merged.append(dict(r, feasible=feas.get((r["case_set"], r["case"], r["seed"]),
                                                    r["feasible"])))
    return _table(merged)


def sorted_table(df: pd.DataFrame) -> pd.DataFrame:
    """A table of :func:`merge` sorted by case set, case, method, seed and settings."""
    return df.sort_values(["case_set", "case", "method", "seed", "budget", "demos", "ridge",
                           "d_max"], kind="stable").reset_index(drop=True)


# ---------------------------------------------------------------------------
# Running.

WORKER_CONFIG = {"distributed.worker.profile.enabled": False}
"""Dask settings of the embedded cluster's workers (on a cluster of your own, the environment
variable ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False`` of each ``dask worker``)."""


def open_client(scheduler: str | None = None, workers: int | None = None):
    """A Dask client: of the scheduler at ``scheduler`` (e.g. ``tcp://host:8786``), or of a new
    embedded ``LocalCluster`` of ``workers`` single-threaded worker processes (default: one per
    core) whose BLAS and numba use one thread each. Close it when done (it closes its cluster).
    """
    from distributed import Client, LocalCluster

    if scheduler is not None:
        return Client(scheduler)
    import dask

    n = int(workers) if workers else (os.cpu_count() or 1)
    # Dask's statistical profiler samples a running task's stack every 10 ms; on a numba
    # compilation's deep stacks that costs the workers most of their time.
    with _single_threaded_workers(), dask.config.set(WORKER_CONFIG):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0")      # any free port
    client = Client(cluster)
    client._dgmp_owns_cluster = cluster
    client.register_plugin(_quiet_cancellation_plugin()(), name="dgmp-quiet-cancellation")
    return client


def _quiet_cancellation_plugin():
    from distributed import WorkerPlugin

    class QuietCancellation(WorkerPlugin):
        """Workers of an embedded cluster do not warn of the tasks an interruption cancels
        (``distributed.worker.state_machine``'s "ended with CancelledError"): the command says
        it was interrupted, once; errors are still logged."""

        def setup(self, worker):
            import logging

            logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)

    return QuietCancellation


def _has_bokeh() -> bool:
    import importlib.util

    return importlib.util.find_spec("bokeh") is not None


def close_client(client, quiet: bool = False) -> None:
    """Close a client of :func:`open_client`, and the embedded cluster it started.

    With ``quiet`` (an interrupted run) Dask's warnings while the cluster closes (a worker still
    busy with a cancelled task is killed after a few seconds) are not printed: the command says
    once that it was interrupted.
    """
    import logging

    cluster = getattr(client, "_dgmp_owns_cluster", None)
    loggers = [logging.getLogger(name) for name in ("distributed", "distributed.client")]
    levels = [logger.level for logger in loggers]
    if quiet:
        for logger in loggers:
            logger.setLevel(logging.ERROR)
    try:
        client.close()
        if cluster is not None:
            cluster.close()
    finally:
        for logger, level in zip(loggers, levels):
            logger.setLevel(level)


# ---------------------------------------------------------------------------
# The output folder.

FOLDER_VERSION = 2
"""The version of ``SWEEP.json`` this executor writes and reads."""


def folder_header(case_sets: dict, settings: dict, inputs: dict) -> dict:
    """What the rows of a folder depend on beyond their task keys.

    Parameters
    ----------
    case_sets : dict of str to sequence of (str, Scene)
    settings : dict
        JSON values: the settings every task of the folder shares (judge, engine, ...).
    inputs : dict
        Fingerprints of what the models come from: ``{"demos": ...}`` (a sweep learns its
        models) or ``{"model": ...}`` (an experiment is given one).

    Returns
    -------
    dict
        ``dgmp_sweep`` (the version), ``settings``, ``cases`` (set name to case id to a
        checksum of its scene) and ``inputs``.
    """
    from dgmp.world.scene import to_json

    return {"dgmp_sweep": FOLDER_VERSION, "settings": dict(settings),
            "cases": {name: {cid: zlib.crc32(json.dumps(to_json(sc), sort_keys=True).encode())
                             for cid, sc in cases} for name, cases in case_sets.items()},
            "inputs": dict(inputs)}


def read_header(out) -> dict:
    """The ``SWEEP.json`` of a folder.

    Raises
    ------
    ValueError
        When ``out`` holds none, or one this executor does not read.
    """
    path = Path(out) / "SWEEP.json"
    try:
        header = json.loads(path.read_text())
    except (OSError, ValueError):
        raise ValueError(f"{out}: not a dgmp sweep or journal folder (no readable "
                         f"SWEEP.json)") from None
    if not isinstance(header, dict) or header.get("dgmp_sweep") != FOLDER_VERSION:
        raise ValueError(f"{out}: written by another version of dgmp (SWEEP.json "
                         f"version {header.get('dgmp_sweep') if isinstance(header, dict) else '?'},"
                         f" expected {FOLDER_VERSION})")
    return header


def check_header(out, header: dict, name: str = "out", remedy: str = "choose another --out"
                 ) -> None:
    """Write ``out/SWEEP.json``, or check that the one there belongs to these tasks.

    The settings and the inputs must be equal; a case id already there must have the same
    scene. New case sets and cases are added to the header.

    Parameters
    ----------
    out : str or Path
        The folder (created if missing).
    header : dict
        Of :func:`folder_header`.
    name, remedy : str
        How error messages name the folder and what they advise.

    Raises
    ------
    ValueError
        Naming the differences, when the folder holds rows of other settings, inputs or scenes,
        or is not a folder of this executor.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{name}: {out} is a file, not a folder of dgmp (an older dgmp's "
                         f"journal?); {remedy}")
    path = out / "SWEEP.json"
    if not path.exists():
        (out / "tasks").mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(header, indent=1, sort_keys=True) + "\n")
        return
    try:
        old = read_header(out)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}; {remedy}") from None
    if old["settings"] != header["settings"]:
        missing = "not recorded"
        diff = "; ".join(f"{k}: {old['settings'].get(k, missing)!r} there, "
                         f"{header['settings'].get(k, missing)!r} now"
                         for k in sorted(set(old["settings"]) | set(header["settings"]))
                         if old["settings"].get(k, missing) != header["settings"].get(k, missing))
        raise ValueError(f"{name}: {out} holds rows of other settings ({diff}); rerun with "
                         f"those, or {remedy}")
    if old["inputs"] != header["inputs"]:
        what = " and ".join(sorted(set(old["inputs"]) | set(header["inputs"])))
        raise ValueError(f"{name}: {out} holds rows planned from other {what}; {remedy}")
    changed = sorted(f"{s}: {cid}" if len(header["cases"]) > 1 else cid
                     for s, cases in header["cases"].items()
                     for cid, crc in cases.items() if old["cases"].get(s, {}).get(cid, crc) != crc)
    if changed:
        raise ValueError(f"{name}: {out}: the cases {changed} differ from those of its rows; "
                         f"{remedy}")
    grown = {s: {**old["cases"].get(s, {}), **cases} for s, cases in header["cases"].items()}
    if any(grown[s] != old["cases"].get(s) for s in grown):
        old["cases"].update(grown)
        atomic_write_text(path, json.dumps(old, indent=1, sort_keys=True) + "\n")
    (out / "tasks").mkdir(exist_ok=True)


def execute(tasks, case_sets: dict, bundles, settings: dict, out=None, *, client=None,
            scheduler: str | None = None, workers: int | None = 1, progress: bool = True,
            desc: str = "tasks", log=None) -> dict[str, dict]:
    """Run the tasks that have no row in ``out``; every row of ``out`` (and of this run) by key.

    Parameters
    ----------
    tasks : sequence of Task
    case_sets : dict of str to sequence of (str, Scene)
        The scenes of the tasks' (case set, case).
    bundles : callable
        ``model_key -> (TaskModel, list of Demonstration)``: the model a task plans with
        (:attr:`Task.model_key`), called once per model key the remaining tasks need.
    settings : dict
        Passed to every :func:`run_task`.
    out : str or Path, optional
        The folder whose ``tasks/`` receives each row as it finishes (after :func:`check_header`
        has written its header); None keeps the rows in memory only.
    client : distributed.Client, optional
        Run on this client's cluster.
    scheduler : str, optional
        Else run on the scheduler at this address (``tcp://host:8786``).
    workers : int or None
        Else: 1 runs the tasks one after another in this process; more start an embedded
        ``LocalCluster`` of that many single-threaded worker processes (None: one per core),
        closed at the end.
    progress : bool
        A progress bar (tasks done, rate, time left; on stderr outside notebooks).
    desc : str
        The progress bar's and the log lines' name.
    log : callable, optional
        Called with each line of news (the cluster, the rows already there).

    Returns
    -------
    dict of str to dict
        Rows (keys :data:`SWEEP_COLUMNS`) by :attr:`Task.key`.

    Raises
    ------
    KeyboardInterrupt
        When interrupted: unfinished tasks are cancelled (an embedded cluster is closed);
        finished rows stay in ``out``.
    """
    from tqdm.auto import tqdm

    say = log or (lambda text: None)
    tasks = list(tasks)
    done = finished_rows(out) if out is not None else {}
    todo = [t for t in tasks if t.key not in done]
    scenes = {(name, cid): sc for name, cases in case_sets.items() for cid, sc in cases}
    if out is not None:
        say(f"{desc}: {len(tasks)} tasks, {len(tasks) - len(todo)} already in "
            f"{Path(out) / 'tasks'}")
    if not todo:
        return done
    n_workers = int(workers) if workers else (os.cpu_count() or 1)
    local = client is None and scheduler is None and (n_workers == 1 or len(todo) == 1)
    needed = {}
    for t in todo:
        if t.method != FEASIBILITY and t.model_key not in needed:
            needed[t.model_key] = None
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), unit="task", desc=desc,
               disable=not progress)

    def finish(t: Task, row: dict) -> None:
        if out is not None:
            _write_row(Path(out), t.key, row)
        done[t.key] = row
        bar.update()

    try:
        if local:
            for mk in needed:
                needed[mk] = bundles(mk)
            for t in todo:
                bundle = needed[t.model_key] if t.method != FEASIBILITY else None
                finish(t, run_task(t, scenes[(t.case_set, t.case)], bundle, settings))
        else:
            _on_cluster(todo, scenes, bundles, needed, settings, finish, client, scheduler,
                        min(n_workers, len(todo)), say, desc)
    finally:
        bar.close()
    return done


def _on_cluster(todo, scenes, bundles, needed, settings, finish, client, scheduler, workers,
                say, desc) -> None:
    """:func:`execute`'s tasks on a Dask client: models scattered once, rows as they finish."""
    from distributed import as_completed

    own = client is None
    client = open_client(scheduler, workers) if own else client
    futures, stopped = [], False
    try:
        if getattr(client, "dashboard_link", None) and _has_bokeh():
            say(f"{desc}: Dask dashboard at {client.dashboard_link}")
        say(f"{desc}: scheduler {client.scheduler.address}, "
            f"{len(client.scheduler_info()['workers'])} workers")
        for mk in needed:
            needed[mk] = client.scatter(bundles(mk), broadcast=True, hash=False)
        for t in todo:
            bundle = needed[t.model_key] if t.method != FEASIBILITY else None
            futures.append(client.submit(run_task, t, scenes[(t.case_set, t.case)], bundle,
                                         settings, key=f"dgmp-{t.key}", pure=False))
        by_key = {f.key: t for f, t in zip(futures, todo)}
        for fut in as_completed(futures):
            t = by_key[fut.key]
            try:
                row = fut.result()
            except Exception as exc:       # e.g. KilledWorker after repeated worker deaths
                row = empty_row(t.case, t.method, None)
                row.update(_settings_of(t), worker="", task_seconds=float("nan"),
                           status=error_status(exc))
            finish(t, row)
    except BaseException:
        stopped = True
        if not own:                # a cluster of others: stop its work on our tasks
            for f in futures:
                f.cancel()
        raise                      # an embedded one is closed below, its tasks with it
    finally:
        if own:
            close_client(client, quiet=stopped)
