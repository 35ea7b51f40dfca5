"""Sweeps: the grid of (case set, case, method, seed, setting) plans on ``dask.distributed``.

A sweep answers how sure a success rate is: the same cases planned with several seeds, sample
budgets, demonstration subsets, covariance ridges and extension steps, each plan judged as
:func:`dgmp.study.experiment.run_case` judges it. Every task is one plan and its judgement (or one
case's feasibility search, shared by the methods of that case and seed), run on a Dask cluster:
an embedded ``LocalCluster`` (one single-threaded worker process per core) or a running one
(``dask scheduler`` and ``dask worker ADDRESS`` on each machine, the environment installed from
``environment.lock``).

Output folder ``DIR``::

    DIR/SWEEP.json       what every row depends on beyond its own key (judge, engine, cases, demos)
    DIR/tasks/*.json     one row per finished task, each written atomically as it arrives
    DIR/RESULTS.csv      the merged table (:data:`SWEEP_COLUMNS`), written at the end

Rerunning the same command (or one with more seeds or settings) runs only the tasks that have no
row in ``DIR/tasks``, so a killed client or a lost worker loses only the tasks that were running.
A worker that dies mid-task has its task retried on another worker by the scheduler (Dask's
``distributed.scheduler.allowed-failures``).

The learned models are computed once per (demonstration subset, ridge) on the client and
scattered to the workers with their demonstrations, not pickled into every task.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
import zlib
import dataclasses
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from dgmp.files import atomic_write_text
from dgmp.judging import evaluate as ev
from dgmp.planning import methods as registry
from dgmp.study import experiment

__all__ = ["SWEEP_COLUMNS", "SETTING_COLUMNS", "Task", "grid", "demo_subset", "run_task",
           "sweep", "read_sweep", "open_client", "close_client", "cluster_command"]

SETTING_COLUMNS = ("case_set", "seed", "budget", "demos", "ridge", "d_max")
"""The columns that, with ``case`` and ``method``, identify a task: the case set's name, the base
seed (:func:`dgmp.study.experiment.case_seed`), the sample budget, the number of demonstrations
learned from, the model's covariance ridge (``LearnOptions.ridge``) and MC-RRM's extension step
(NaN: the method's default)."""
SWEEP_COLUMNS = (experiment.COLUMNS + SETTING_COLUMNS + ("worker", "task_seconds"))
"""The columns of a sweep's ``RESULTS.csv``: ``RESULTS.csv``'s, the settings, the worker that ran
the plan and its seconds (planning, judging and the feasibility search it waited for)."""
FEASIBILITY = "feasibility"
"""The method name of a case's feasibility task (:func:`dgmp.judging.evaluate.feasibility`)."""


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
                    sampled = registry.get(method).options is not None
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
        ``judge``, ``feasibility_samples``, ``converge_window``, ``engine``.
    """
    start = time.perf_counter()
    if task.method == FEASIBILITY:
        row = experiment._row(task.case, FEASIBILITY, None)
        try:
            row["feasible"] = experiment.case_feasibility(
                task.case, scene, task.seed, settings["feasibility_samples"], settings["engine"])
        except Exception as exc:
            row["status"] = experiment._error(exc)
    else:
        model, demos = bundle
        options = {} if task.d_max is None else {"d_max": task.d_max}
        (row,) = experiment.run_case(
            task.case, scene, model, methods=(task.method,), samples=task.budget or 1,
            seed=task.seed, judge=settings["judge"], feasibility_samples=0,
            converge_window=settings["converge_window"], demos=demos,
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
# The output folder.

def _fingerprint(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:16]


def _header(case_sets, demos, settings) -> dict:
    from dgmp.world.scene import to_json

    return {"dgmp_sweep": 1, "settings": dict(settings),
            "cases": {name: _fingerprint([[cid, to_json(sc)] for cid, sc in cases])
                      for name, cases in case_sets.items()},
            "demos": _fingerprint([[d.name, np.round(np.asarray(d.q), 9).tolist()]
                                   for d in demos])}


def _check_header(out: Path, header: dict) -> None:
    """Write ``DIR/SWEEP.json``, or check that the one there belongs to this sweep."""
    path = out / "SWEEP.json"
    if not path.exists():
        atomic_write_text(path, json.dumps(header, indent=1, sort_keys=True) + "\n")
        return
    try:
        old = json.loads(path.read_text())
        assert old.get("dgmp_sweep") == 1
    except (ValueError, AssertionError, OSError):
        raise ValueError(f"out: {path} is not a dgmp sweep's; choose another --out") from None
    if old["settings"] != header["settings"]:
        diff = "; ".join(f"{k}: {old['settings'].get(k)!r} there, {header['settings'].get(k)!r} now"
                         for k in sorted(set(old["settings"]) | set(header["settings"]))
                         if old["settings"].get(k) != header["settings"].get(k))
        raise ValueError(f"out: {out} holds a sweep with other settings ({diff}); rerun with "
                         f"those, or choose another --out")
    if old["demos"] != header["demos"]:
        raise ValueError(f"out: {out} holds a sweep of other demonstrations; choose another --out")
    changed = [n for n, f in header["cases"].items() if old["cases"].get(n, f) != f]
    if changed:
        raise ValueError(f"out: {out} holds a sweep whose case sets {changed} had other cases; "
                         f"choose another --out")
    if set(header["cases"]) - set(old["cases"]):
        old["cases"].update(header["cases"])
        atomic_write_text(path, json.dumps(old, indent=1, sort_keys=True) + "\n")


def _finished(out: Path) -> dict[str, dict]:
    """The rows in ``DIR/tasks`` by task key (a file that does not parse is not finished)."""
    rows = {}
    for path in sorted((out / "tasks").glob("*.json")):
        try:
            rows[path.stem] = json.loads(path.read_text())
        except (ValueError, OSError):
            continue
    return rows


def _write_row(out: Path, key: str, row: dict) -> None:
    atomic_write_text(out / "tasks" / f"{key}.json", experiment._json_line(row))


def _table(rows) -> pd.DataFrame:
    """Rows as a sweep table: :data:`SWEEP_COLUMNS`, the RESULTS.csv dtypes and the settings'."""
    rows = list(rows)
    base = experiment._frame([{c: r.get(c) for c in experiment.COLUMNS} for r in rows])
    extra = pd.DataFrame([{c: r.get(c) for c in SWEEP_COLUMNS[len(experiment.COLUMNS):]}
                          for r in rows], columns=list(SWEEP_COLUMNS[len(experiment.COLUMNS):]))
    for col in ("budget", "demos", "ridge", "d_max", "task_seconds"):
        extra[col] = extra[col].astype(float)
    extra["seed"] = extra["seed"].astype(np.int64)
    return pd.concat([base, extra], axis=1)


def _merge(rows: list[dict]) -> pd.DataFrame:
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


def read_sweep(out) -> pd.DataFrame:
    """Every finished row in a sweep folder (``DIR/tasks``), feasibility merged (:func:`_merge`),
    sorted by case set, case, method, seed and settings.

    Raises
    ------
    ValueError
        When ``out`` holds no sweep.
    """
    out = Path(out)
    if not (out / "SWEEP.json").exists():
        raise ValueError(f"{out}: not a dgmp sweep folder (no SWEEP.json)")
    return _sorted(_merge(list(_finished(out).values())))


def _sorted(df: pd.DataFrame) -> pd.DataFrame:
    """A sweep table in the order of :func:`read_sweep`."""
    return df.sort_values(["case_set", "case", "method", "seed", "budget", "demos", "ridge",
                           "d_max"], kind="stable").reset_index(drop=True)


# ---------------------------------------------------------------------------
# Running.

def open_client(scheduler: str | None = None, workers: int | None = None):
    """A Dask client: of the scheduler at ``scheduler`` (e.g. ``tcp://host:8786``), or of a new
    embedded ``LocalCluster`` of ``workers`` single-threaded worker processes (default: one per
    core) whose BLAS and numba use one thread each. Close it when done (it closes its cluster).
    """
    from distributed import Client, LocalCluster

    if scheduler is not None:
        return Client(scheduler)
    n = int(workers) if workers else (os.cpu_count() or 1)
    with experiment._single_threaded_workers():
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0" if _has_bokeh() else None)
    client = Client(cluster)
    client._dgmp_owns_cluster = cluster
    return client


def _has_bokeh() -> bool:
    import importlib.util

    return importlib.util.find_spec("bokeh") is not None


def close_client(client) -> None:
    """Close a client of :func:`open_client`, and the embedded cluster it started."""
    cluster = getattr(client, "_dgmp_owns_cluster", None)
    client.close()
    if cluster is not None:
        cluster.close()


def sweep(case_sets: dict, demos, methods, seeds, out, budgets=(100_000,), demo_counts=(None,),
          ridges=(None,), d_maxes=(None,), judge: str = "fast",
          feasibility_samples: int = ev.FEASIBILITY_SAMPLES,
          converge_window: int | None = experiment.CONVERGE_WINDOW,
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
        Early stop of MC-RRM and PRM (:data:`dgmp.study.experiment.CONVERGE_WINDOW`).
    engine : str
        ``"fast"`` or ``"reference"``.
    subset_seed : int
        Seed of the demonstration subsets.
    client : distributed.Client, optional
        Run on this client; else one is opened (:func:`open_client` of ``scheduler`` and
        ``workers``) and closed at the end.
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
    from distributed import as_completed
    from tqdm import tqdm

    from dgmp import check_engine

    def say(text):
        if log is not None:
            print(text, file=log, flush=True)

    if judge not in ev.JUDGES:
        raise ValueError(f"judge: expected one of {list(ev.JUDGES)}, got {judge!r}")
    check_engine(engine)
    demos = list(demos)
    if not demos:
        raise ValueError("demos: expected at least one demonstration")
    tasks = grid(case_sets, methods, seeds, budgets, demo_counts, ridges, d_maxes,
                 feasibility=bool(feasibility_samples))
    for k in {t.demos for t in tasks if t.demos is not None}:
        if k > len(demos):
            raise ValueError(f"demo_counts: {k} demonstrations asked for, {len(demos)} given")
    settings = {"judge": judge, "feasibility_samples": int(feasibility_samples),
                "converge_window": None if not converge_window else int(converge_window),
                "engine": engine, "subset_seed": int(subset_seed)}
    out = Path(out)
    (out / "tasks").mkdir(parents=True, exist_ok=True)
    _check_header(out, _header(case_sets, demos, settings))
    done = _finished(out)
    todo = [t for t in tasks if t.key not in done]
    scenes = {(name, cid): sc for name, cases in case_sets.items() for cid, sc in cases}
    say(f"sweep: {len(tasks)} tasks, {len(tasks) - len(todo)} already in {out / 'tasks'}")
    if todo:
        own = client is None
        client = open_client(scheduler, workers) if own else client
        futures = []
        try:
            if getattr(client, "dashboard_link", None) and _has_bokeh():
                say(f"sweep: Dask dashboard at {client.dashboard_link}")
            say(f"sweep: scheduler {client.scheduler.address}, "
                f"{len(client.scheduler_info()['workers'])} workers")
            bundles = {}
            for mk in sorted({t.model_key for t in todo if t.method != FEASIBILITY}, key=repr):
                t0 = time.perf_counter()
                bundle = _learn(demos, mk[0], mk[1], subset_seed)
                say(f"sweep: learned the model of {len(bundle[1])} demonstrations, ridge "
                    f"{mk[1] or 'default'} in {time.perf_counter() - t0:.1f} s")
                bundles[mk] = client.scatter(bundle, broadcast=True, hash=False)
            for t in todo:
                bundle = bundles.get(t.model_key) if t.method != FEASIBILITY else None
                futures.append(client.submit(run_task, t, scenes[(t.case_set, t.case)],
                                             bundle, settings, key=f"dgmp-{t.key}",
                                             pure=False))
            by_key = {f.key: t for f, t in zip(futures, todo)}
            with tqdm(total=len(tasks), initial=len(tasks) - len(todo), unit="task",
                      desc="sweep", disable=not progress, file=sys.stderr) as bar:
                for fut in as_completed(futures):
                    t = by_key[fut.key]
                    try:
                        row = fut.result()
                    except Exception as exc:   # e.g. KilledWorker after repeated worker deaths
                        row = experiment._row(t.case, t.method, None)
                        row.update(_settings_of(t), worker="", task_seconds=float("nan"),
                                   status=experiment._error(exc))
                    _write_row(out, t.key, row)
                    done[t.key] = row
                    bar.update()
        except BaseException:
            for f in futures:
                f.cancel()
            raise
        finally:
            if own:
                close_client(client)
    df = _merge([done[t.key] for t in tasks])
    whole = _sorted(_merge(list(done.values())))      # every row in DIR/tasks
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
