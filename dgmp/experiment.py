"""Running case sets: every case for each method, results as a pandas DataFrame, atomic CSV.

The paper's sugar experiment (Sec. 4): 27 test cases, each planned by DGMP (MC-RRM), by the
mean time-aligned trajectory and by RRT, every plan executed and judged; success rates are
reported over the feasible cases.  :func:`run` does that for any case set
(:func:`dgmp.tasks.read_cases`) and any learned model:

* per case, once: :func:`dgmp.evaluate.feasibility` (planner-independent), the fast checker,
  the PyBullet world and the planning problem (:func:`dgmp.planning.build_problem`: the
  guiding path of that scene);
* per (case, method): plan (:func:`dgmp.planning.plan_problem`), time it
  (:func:`dgmp.planning.timed_trajectory`), find when the scoop ends
  (:func:`dgmp.evaluate.plan_load_time`), execute and judge it
  (:func:`dgmp.evaluate.evaluate`).

Every random choice is seeded from the base seed and the (case id, method) pair
(:func:`case_seed`), so a row does not depend on which worker ran it or in what order: the
table is the same for any ``jobs`` (up to the wall-clock column ``plan_seconds``).  Cases run
in parallel in worker processes started with ``forkserver`` (``spawn`` where that is not
available), never ``fork`` (PyBullet and BLAS threads do not survive it), each with
single-threaded BLAS.  Any exception inside a case becomes that row's ``status``
(``"error: ..."``), never a crash of the run.

Columns (``RESULTS.csv``, DESIGN.md): ``case, method, feasible, success, spilled_fraction,
min_clearance_m, collided, cost, plan_seconds, samples, status``; ``status`` is ``"success"``,
the reason of a failure (``"collision: jar"``, ``"spilled"``, ``"not delivered"``,
``"no scoop"``), ``"no_solution"`` (the planner ran out of samples) or ``"error: <what>"``.
"""

from __future__ import annotations

import math
import os
import zlib
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager

import numpy as np
import pandas as pd

from dgmp import evaluate as ev
from dgmp import planning
from dgmp.collision import Checker
from dgmp.scene import atomic_write_text

__all__ = ["COLUMNS", "METHODS", "CONVERGE_WINDOW", "blocking_spots", "case_seed", "run_case",
           "run", "write_results", "read_results", "summarize"]

COLUMNS = ("case", "method", "feasible", "success", "spilled_fraction", "min_clearance_m",
           "collided", "cost", "plan_seconds", "samples", "status")
"""The columns of ``RESULTS.csv``, in order (DESIGN.md)."""
METHODS = ("mcrrm", "mean", "rrt")
"""Methods compared by default: DGMP, the mean time-aligned trajectory, RRT (Sec. 4)."""
CONVERGE_WINDOW = planning.CONVERGE_WINDOW
"""Default early stop of the anytime roadmap planners (MC-RRM, PRM) in an experiment: the
stopping rule of :mod:`dgmp.planning` (stop when the best cost fell by at most
``planning.CONVERGE_RTOL`` over this many samples); the budget stays the paper's 100,000
samples.  ``None`` runs every plan to the full budget (the paper's protocol)."""
_BLAS_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                 "BLIS_NUM_THREADS", "NUMEXPR_NUM_THREADS")


def case_seed(seed: int, case_id: str, method: str) -> int:
    """The seed of one (case, method): a function of the base seed and the names only.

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


def blocking_spots(model, demos, presets=("jar", "canister")) -> dict[str, tuple[float, float]]:
    """Where each preset obstacle blocks the demonstrated carry (``tasks.SUGAR_BLOCKING_SPOTS``).

    The route is the mean of the demonstrations, ``model.joint_mean``; the part to block is
    the ``carry`` phase and the parts that must stay free are ``dip``, ``scoop``, ``pour`` and
    ``unroll`` (:func:`dgmp.evaluate.phase_slots`), in the nominal sugar scene
    (:func:`dgmp.tasks.blocking_spot`).

    Parameters
    ----------
    model : dgmp.model.TaskModel
    demos : sequence of Demonstration
        The demonstrations the model was learned from (with phases).
    presets : sequence of str

    Returns
    -------
    dict of str to (float, float)
        (x, y) per preset, metres, rounded to the millimetre.
    """
    from dgmp import tasks

    ph = ev.phase_slots(model, demos)
    missing = [p for p in ("dip", "scoop", "carry", "pour", "unroll") if p not in ph]
    if missing:
        raise ValueError(f"demos: phases {missing} not recorded; cannot find the carry")
    span = lambda *names: np.concatenate([np.arange(ph[n][0], ph[n][1] + 1) for n in names])
    out = {}
    for preset in presets:
        xy = tasks.blocking_spot(model.joint_mean, preset, block=span("carry"),
                                 keep_free=span("dip", "scoop", "pour", "unroll"))
        out[preset] = (round(xy[0], 3), round(xy[1], 3))
    return out


def _row(case_id: str, method: str, feasible) -> dict:
    return {"case": case_id, "method": method, "feasible": feasible, "success": False,
            "spilled_fraction": math.nan, "min_clearance_m": math.nan, "collided": None,
            "cost": math.nan, "plan_seconds": math.nan, "samples": 0, "status": ""}


def _error(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"error: {type(exc).__name__}: {text}"[:300]


def run_case(case_id: str, scene, model, methods=METHODS, samples: int = 100_000,
             seed: int = 0, grains: int = ev.GRAINS,
             feasibility_samples: int = ev.FEASIBILITY_SAMPLES,
             converge_window: int | None = CONVERGE_WINDOW,
             scoop_slot: int | None = None) -> list[dict]:
    """All methods on one case; exceptions become the rows' status.

    Parameters
    ----------
    case_id : str
    scene : Scene
    model : dgmp.model.TaskModel
    methods : sequence of str
        Methods of :data:`dgmp.planning.METHODS`.
    samples : int
        Sample budget of the sampling planners.
    seed : int
        Base seed (see :func:`case_seed`).
    grains : int
        Sugar grains per execution.
    feasibility_samples : int
        Budget of each feasibility search segment (0 skips the check: ``feasible`` is then
        unknown).
    converge_window : int or None
        Early stop of MC-RRM and PRM (:data:`CONVERGE_WINDOW`).
    scoop_slot : int, optional
        Aligned slot at which the scoop ends (:func:`dgmp.evaluate.scoop_end_slot`); default
        from the guiding path (:func:`dgmp.evaluate.scoop_end_index`).

    Returns
    -------
    list of dict
        One row per method, keys :data:`COLUMNS`.
    """
    feasible = None
    try:
        if feasibility_samples:
            feasible, _ = ev.feasibility(scene, samples=feasibility_samples,
                                         seed=case_seed(seed, case_id, "feasibility"))
    except Exception as exc:  # the rows say so; the run goes on
        rows = [_row(case_id, m, None) for m in methods]
        for r in rows:
            r["status"] = _error(exc)
        return rows
    rows = [_row(case_id, m, feasible) for m in methods]
    world = None
    try:
        from dgmp import sim

        checker = Checker(scene, model.tool)
        problem = planning.build_problem(model, scene, checker)
        world = sim.World(scene, model.tool)
        if scoop_slot is None:
            scoop_slot = ev.scoop_end_index(scene, problem.guide, model.tool)
    except Exception as exc:
        for r in rows:
            r["status"] = _error(exc)
        if world is not None:
            world.close()
        return rows
    try:
        for row, method in zip(rows, methods):
            s = case_seed(seed, case_id, method)
            try:
                options = ({"converge_window": converge_window}
                           if method in ("mcrrm", "prm") else {})
                plan = planning.plan_problem(problem, method, samples=samples, seed=s, **options)
                row.update(cost=float(plan.cost), plan_seconds=float(plan.seconds),
                           samples=int(plan.samples))
                if not plan.solved:
                    row["status"] = "no_solution"
                    continue
                t, q = planning.timed_trajectory(plan, model.dt)
                load = ev.plan_load_time(plan, model.dt, scoop_slot)
                result = ev.evaluate(scene, t, q, tool=model.tool, load_time=load, grains=grains,
                                     seed=s, world=world)
                row.update(success=bool(result["success"]),
                           spilled_fraction=result["spilled_fraction"],
                           min_clearance_m=result["min_clearance_m"],
                           collided=bool(result["collided"]),
                           status="success" if result["success"] else result["failure"])
            except Exception as exc:
                row["status"] = _error(exc)
    finally:
        world.close()
    return rows


# ---------------------------------------------------------------------------
# Parallel runs.

_WORKER_MODEL = None


def _init_worker(model) -> None:
    global _WORKER_MODEL
    _WORKER_MODEL = model


def _worker(case_id, scene, *args):
    return run_case(case_id, scene, _WORKER_MODEL, *args)


@contextmanager
def _single_threaded_blas():
    """Set the BLAS thread variables to 1 while worker processes start (they inherit them)."""
    saved = {k: os.environ.get(k) for k in _BLAS_THREADS}
    os.environ.update({k: "1" for k in _BLAS_THREADS})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _context():
    import multiprocessing as mp

    methods = mp.get_all_start_methods()
    return mp.get_context("forkserver" if "forkserver" in methods else "spawn")


def run(cases, model, methods=METHODS, samples: int = 100_000, seed: int = 0, jobs: int = 2,
        progress: bool = True, grains: int = ev.GRAINS,
        feasibility_samples: int = ev.FEASIBILITY_SAMPLES,
        converge_window: int | None = CONVERGE_WINDOW,
        scoop_slot: int | None = None) -> pd.DataFrame:
    """Run every case for each method; one row per (case, method).

    Parameters
    ----------
    cases : sequence of (str, Scene)
        E.g. :func:`dgmp.tasks.read_cases`.
    model : dgmp.model.TaskModel
        The learned model (sent once to every worker).
    methods : sequence of str
        Methods of :data:`dgmp.planning.METHODS`.
    samples : int
        Sample budget of the sampling planners (the paper's 100,000).
    seed : int
        Base seed; rows are seeded per (case, method) by :func:`case_seed`.
    jobs : int
        Worker processes (1 runs in this process).
    progress : bool
        Show a tqdm progress bar (on stderr), one step per case.
    grains : int
        Sugar grains per execution.
    feasibility_samples : int
        Budget of each feasibility search segment (0 skips feasibility).
    converge_window : int or None
        Early stop of MC-RRM and PRM (:data:`CONVERGE_WINDOW`; None: the full budget).
    scoop_slot : int, optional
        Aligned slot at which the scoop ends, e.g. ``evaluate.scoop_end_slot(model, demos)``;
        default per case from its guiding path.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`COLUMNS`; rows in case order, then method order.

    Raises
    ------
    ValueError
        For an unknown method, a non-positive ``jobs`` or ``samples``, repeated case ids or an
        empty case list (problems inside a case are rows, not exceptions).
    """
    from tqdm.auto import tqdm

    methods = tuple(methods)
    cases = list(cases)
    if not cases:
        raise ValueError("cases: expected at least one case")
    ids = [cid for cid, _ in cases]
    if len(set(ids)) != len(ids):
        raise ValueError("cases: case ids must be unique")
    if not methods:
        raise ValueError("methods: expected at least one method")
    bad = [m for m in methods if m not in planning.METHODS]
    if bad:
        raise ValueError(f"methods: expected names from {list(planning.METHODS)}, got {bad}")
    if int(jobs) != jobs or jobs < 1:
        raise ValueError(f"jobs: expected a positive integer, got {jobs!r}")
    if int(samples) != samples or samples < 1:
        raise ValueError(f"samples: expected a positive integer, got {samples!r}")
    args = (methods, int(samples), int(seed), int(grains), int(feasibility_samples),
            None if not converge_window else int(converge_window),
            None if scoop_slot is None else int(scoop_slot))
    done: dict[str, list[dict]] = {}
    bar = tqdm(total=len(cases), unit="case", desc="experiment", disable=not progress)
    try:
        if jobs == 1 or len(cases) == 1:
            for cid, sc in cases:
                done[cid] = run_case(cid, sc, model, *args)
                bar.update()
        else:
            with _single_threaded_blas():
                pool = ProcessPoolExecutor(max_workers=min(int(jobs), len(cases)),
                                           mp_context=_context(), initializer=_init_worker,
                                           initargs=(model,))
            with pool:
                futures = {pool.submit(_worker, cid, sc, *args): cid for cid, sc in cases}
                for fut in as_completed(futures):
                    cid = futures[fut]
                    try:
                        done[cid] = fut.result()
                    except Exception as exc:       # a worker died: that case's rows say so
                        rows = [_row(cid, m, None) for m in methods]
                        for r in rows:
                            r["status"] = _error(exc)
                        done[cid] = rows
                    bar.update()
    finally:
        bar.close()
    return _frame([r for cid in ids for r in done[cid]])


def _frame(rows: list[dict]) -> pd.DataFrame:
    """Rows as a DataFrame with the RESULTS.csv columns and dtypes."""
    df = pd.DataFrame(rows, columns=list(COLUMNS))
    for col in ("feasible", "collided"):
        df[col] = df[col].astype("boolean")            # unknown (an error) stays <NA>
    df["success"] = df["success"].astype(bool)
    df["samples"] = df["samples"].astype(np.int64)
    for col in ("spilled_fraction", "min_clearance_m", "cost", "plan_seconds"):
        df[col] = df[col].astype(float)
    df["status"] = df["status"].astype(str)
    return df


def write_results(df: pd.DataFrame, path):
    """Write a results table as ``RESULTS.csv``, atomically (temporary file, then rename).

    Parameters
    ----------
    df : pandas.DataFrame
        With exactly the columns :data:`COLUMNS`, in that order.
    path : str or Path

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        If the columns differ from :data:`COLUMNS`.
    """
    if tuple(df.columns) != COLUMNS:
        raise ValueError(f"df: expected columns {list(COLUMNS)}, got {list(df.columns)}")
    return atomic_write_text(path, df.to_csv(index=False, float_format="%.6g",
                                             lineterminator="\n"))


def read_results(path) -> pd.DataFrame:
    """Read a ``RESULTS.csv`` written by :func:`write_results`.

    Raises
    ------
    ValueError
        Naming the file when it cannot be read or its header is not :data:`COLUMNS`.
    """
    try:
        df = pd.read_csv(path, keep_default_na=False, na_values={
            c: [""] for c in COLUMNS if c not in ("case", "method", "status")})
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise ValueError(f"{path}: cannot read the results file ({exc})") from None
    if tuple(df.columns) != COLUMNS:
        raise ValueError(f"{path}: header: expected {list(COLUMNS)}, got {list(df.columns)}")
    for col in ("feasible", "collided"):
        df[col] = df[col].map({True: True, False: False, "True": True, "False": False}
                              ).astype("boolean")
    df["success"] = df["success"].map({True: True, False: False, "True": True,
                                       "False": False}).astype(bool)
    df["case"] = df["case"].astype(str)
    return df


def summarize(df: pd.DataFrame) -> pd.DataFrame:
    """The success-rate table: per method, successes over feasible cases (Sec. 4's figures).

    Parameters
    ----------
    df : pandas.DataFrame
        A results table (:func:`run` or :func:`read_results`).

    Returns
    -------
    pandas.DataFrame
        Indexed by method (in order of appearance): ``cases``, ``feasible``, ``successes``
        (among the feasible cases), ``rate`` (successes / feasible; NaN with none feasible),
        ``collided``, ``spilled`` (rows whose status is that failure, feasible cases),
        ``no_solution``, ``errors``, ``mean_plan_seconds``.
    """
    out = []
    for method, g in df.groupby("method", sort=False):
        f = g[g["feasible"].fillna(False).astype(bool)]
        status = f["status"].astype(str)
        n = len(f)
        out.append({"method": method, "cases": len(g), "feasible": n,
                    "successes": int(f["success"].sum()),
                    "rate": f["success"].sum() / n if n else math.nan,
                    "collided": int(status.str.startswith("collision").sum()),
                    "spilled": int((status == "spilled").sum()),
                    "no_solution": int((status == "no_solution").sum()),
                    "errors": int(g["status"].astype(str).str.startswith("error").sum()),
                    "mean_plan_seconds": float(g["plan_seconds"].mean())})
    return pd.DataFrame(out).set_index("method")
