"""Running case sets: every case for each method, results as a pandas DataFrame, atomic CSV.

The paper's sugar experiment (Sec. 4): 27 test cases, each planned by DGMP (MC-RRM), by the
mean time-aligned trajectory and by RRT, every plan executed and judged; success rates are
reported over the feasible cases.  :func:`run` does that for any case set
(:func:`dgmp.world.tasks.read_cases`) and any learned model:

* per case, once: :func:`dgmp.judging.evaluate.feasibility` (planner-independent), the fast checker,
  the PyBullet world and the planning problem (:func:`dgmp.planning.build_problem`: the
  guiding path of that scene);
* per (case, method): plan (:func:`dgmp.planning.plan_problem`), time it
  (:func:`dgmp.planning.timed_trajectory`), execute and judge it
  (:func:`dgmp.judging.evaluate.evaluate`: contacts, the plan's own scoop, the sugar grains).

Every random choice is seeded from the base seed and the (case id, method) pair
(:func:`case_seed`), so a row does not depend on which worker ran it or in what order: the
table is the same for any ``jobs`` (up to the wall-clock column ``plan_seconds``).  Cases run
in parallel in worker processes started with ``forkserver`` (``spawn`` where that is not
available), never ``fork`` (PyBullet and BLAS threads do not survive it), each with
single-threaded BLAS and numba.  Any exception inside a case becomes that row's ``status``
(``"error: ..."``; ``"infeasible: ..."`` for a start or goal in collision), never a crash of the
run; an interruption (``KeyboardInterrupt``, also when it surfaces as another exception chained
to it) stops the run: the workers, which ignore SIGINT, are terminated, so no worker, forkserver
or resource tracker outlives it.

With a ``journal`` (:func:`journal_path`, e.g. ``RESULTS.csv.journal``) every finished case's
rows are appended to it as JSON lines, flushed, as they arrive; ``resume=True`` reads them back
and runs only the other cases, so an interrupted run resumed gives the table of an
uninterrupted one (the settings and the case set are recorded in the journal's first line and
must match).

Columns (``RESULTS.csv``, DESIGN.md): ``case, method, feasible, success, spilled_fraction,
delivered_fraction, min_clearance_m, collided, cost, plan_seconds, samples, status``;
``status`` is ``"success"``, the reason of a failure (``"collision: jar"``, ``"no_scoop"``,
``"spilled"``, ``"not_delivered"``: :data:`dgmp.judging.evaluate.STATUSES`), ``"no_solution"`` (the
planner ran out of samples), ``"infeasible: <what>"`` (the start or the goal is in collision,
naming what it touches) or ``"error: <what>"``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import time
import zlib
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pandas as pd

from dgmp import check_engine, planning
from dgmp.files import atomic_write_text
from dgmp.judging import evaluate as ev
from dgmp.learning import model as model_mod
from dgmp.planning import methods as registry
from dgmp.planning import load_plan, plan_path, save_plan
from dgmp.problem import EndpointCollision
from dgmp.study.report import PAPER_SUCCESS, format_rate, intervals_overlap, wilson_interval
from dgmp.world.collision import Checker

__all__ = ["COLUMNS", "METHODS", "CONVERGE_WINDOW", "blocking_spots", "case_seed", "run_case",
           "case_feasibility",
           "with_feasibility", "journal_path", "read_journal",
           "run", "write_results", "read_results", "summarize", "wilson_interval", "format_rate",
           "PAPER_SUCCESS", "METHOD_LABELS", "VARIANT_NOTE", "paper_table", "side_by_side",
           "run_with_variant", "method_figures"]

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


def blocking_spots(model, demos, presets=("jar", "canister")) -> dict[str, tuple[float, float]]:
    """Where each preset obstacle blocks the demonstrated carry (``tasks.SUGAR_BLOCKING_SPOTS``).

    The route is the mean of the demonstrations, ``model.joint_mean``; the part to block is
    the ``carry`` phase and the parts that must stay free are ``dip``, ``scoop``, ``pour`` and
    ``unroll`` (:func:`dgmp.learning.model.phase_spans`), in the nominal sugar scene
    (:func:`dgmp.world.tasks.blocking_spot`).

    Parameters
    ----------
    model : dgmp.learning.model.TaskModel
    demos : sequence of Demonstration
        The demonstrations the model was learned from (with phases).
    presets : sequence of str

    Returns
    -------
    dict of str to (float, float)
        (x, y) per preset, metres, rounded to the millimetre.
    """
    from dgmp.world import tasks

    ph = model_mod.phase_spans(model, demos)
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
            "spilled_fraction": math.nan, "delivered_fraction": math.nan,
            "min_clearance_m": math.nan, "collided": None,
            "cost": math.nan, "plan_seconds": math.nan, "samples": 0, "status": ""}


def _error(exc: BaseException) -> str:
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
             feasibility_samples: int = ev.FEASIBILITY_SAMPLES,
             converge_window: int | None = CONVERGE_WINDOW,
             plans_dir=None, demos=None,
             seconds: float | None = None, rrt_via=None, engine: str = "fast",
             options: dict | None = None) -> list[dict]:
    """All methods on one case; exceptions become the rows' status.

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
    feasibility_samples : int
        Budget of each feasibility search segment (0 skips the check: ``feasible`` is then
        unknown).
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
    feasible = None
    try:
        if feasibility_samples:
            feasible = case_feasibility(case_id, scene, seed, feasibility_samples, engine)
    except Exception as exc:  # the rows say so; the run goes on
        rows = [_row(case_id, m, None) for m in methods]
        for r in rows:
            r["status"] = _error(exc)
        return rows
    rows = [_row(case_id, m, feasible) for m in methods]
    world = None
    try:
        from dgmp.world import sim

        checker = Checker(scene, model.tool, engine=engine)
        problem = planning.build_problem(model, scene, checker, engine=engine)
        world = sim.World(scene, model.tool)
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
                row["status"] = _error(exc)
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


# ---------------------------------------------------------------------------
# Parallel runs.

_WORKER_MODEL = None


def _init_worker(model) -> None:
    global _WORKER_MODEL
    _WORKER_MODEL = model
    # Ctrl-C reaches the whole process group: the parent alone decides, and terminates us.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _worker_terminated)


def _worker_terminated(signum, frame):
    """SIGTERM from the parent (:func:`_stop_pool`): release the named semaphores this worker
    made (numba's threading layer makes one) as a normal exit would, then exit at once. Else
    the resource tracker has to unlink them, and warns of leaked semaphores."""
    from multiprocessing import util

    util._run_finalizers(0)
    os._exit(128 + signum)


def _worker(case_id, scene, *args):
    return run_case(case_id, scene, _WORKER_MODEL, *args)


@contextmanager
def _single_threaded_workers():
    """Set the BLAS and numba thread variables to 1 while a pool of worker processes runs (its
    workers, started on demand, inherit them): the workers already share the cores."""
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


@contextmanager
def _worker_pool(jobs: int, model):
    """A pool of ``jobs`` worker processes holding ``model``, each with one BLAS and one numba
    thread. Workers start at the first submissions (and a forkserver keeps the environment it
    started with), so the thread variables stay set while the pool runs.

    On an exception (an interruption) the queued cases are cancelled and the workers
    terminated instead of waited for (:func:`_stop_pool`)."""
    with _single_threaded_workers():
        pool = ProcessPoolExecutor(max_workers=jobs, mp_context=_context(),
                                   initializer=_init_worker, initargs=(model,))
        try:
            yield pool
        except BaseException:
            _stop_pool(pool)
            raise
        pool.shutdown(wait=True)


def _stop_pool(pool: ProcessPoolExecutor, grace: float = 5.0) -> None:
    """Cancel a pool's queued work and end its workers now: SIGTERM, then SIGKILL after
    ``grace`` seconds. The forkserver and the resource tracker end once no worker holds their
    pipes and this process has exited (or at the forkserver's next stop)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        if proc.is_alive():
            proc.terminate()
    for proc in procs:
        proc.join(grace)
        if proc.is_alive():
            proc.kill()
            proc.join()
    if manager is not None:     # it holds the queues; once it ends they can be freed
        manager.join(grace)


def _context():
    import multiprocessing as mp

    methods = mp.get_all_start_methods()
    return mp.get_context("forkserver" if "forkserver" in methods else "spawn")


def run(cases, model, methods=METHODS, samples: int = 100_000, seed: int = 0, jobs: int = 2,
        progress: bool = True, judge: str = "fast",
        feasibility_samples: int = ev.FEASIBILITY_SAMPLES,
        converge_window: int | None = CONVERGE_WINDOW,
        plans_dir=None, demos=None,
        seconds: float | None = None, rrt_via=None, journal=None,
        resume: bool = False, engine: str = "fast") -> pd.DataFrame:
    """Run every case for each method; one row per (case, method).

    Parameters
    ----------
    cases : sequence of (str, Scene)
        E.g. :func:`dgmp.world.tasks.read_cases`.
    model : dgmp.learning.model.TaskModel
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
    judge : str
        The grain simulation of every execution (:data:`dgmp.judging.evaluate.JUDGES`).
    feasibility_samples : int
        Budget of each feasibility search segment (0 skips feasibility).
    converge_window : int or None
        Early stop of MC-RRM and PRM (:data:`CONVERGE_WINDOW`; None: the full budget).
    plans_dir : str or Path, optional
        Save every solved plan there (:func:`dgmp.planning.save_plan`; created if missing).
    demos : sequence of Demonstration, optional
        The demonstrations the model was learned from; required by method ``"dmp"``.
    seconds : float, optional
        Wall-clock budget of each sampling planner per case (see :func:`run_case`).
    rrt_via : tuple of int, optional
        Key slots RRT and RRT-Connect pass through; default :func:`dgmp.judging.evaluate.key_slots`
        of ``demos`` when given (see :func:`run_case`).
    journal : str or Path, optional
        Append every finished case's rows to this file as they arrive (JSON lines, flushed;
        :func:`journal_path`). It is kept after the run: delete it once the table is saved.
    resume : bool
        Take the finished cases from an existing ``journal`` and run only the others. Without
        it an existing journal is an error.
    engine : str
        ``"fast"`` (default) or ``"reference"`` (:func:`run_case`); recorded in the journal's
        settings, so a run never resumes one made with the other engine.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`COLUMNS`; rows in case order, then method order.

    Raises
    ------
    ValueError
        For an unknown method or engine, a non-positive ``jobs`` or ``samples``, repeated case
        ids or an empty case list (problems inside a case are rows, not exceptions); for an existing
        ``journal`` without ``resume``, or one written by a run with other settings, cases or
        model.
    KeyboardInterrupt
        When interrupted; the workers are stopped, the journal keeps the finished cases.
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
    bad = [m for m in methods if m not in registry.NAMES]
    if bad:
        raise ValueError(f"methods: expected names from {list(registry.NAMES)}, got {bad}")
    needs = [m for m in methods if registry.get(m).kind == "demos"]
    if needs and demos is None:
        raise ValueError(f"demos: method {needs[0]!r} needs the demonstrations the model was "
                         f"learned from")
    if int(jobs) != jobs or jobs < 1:
        raise ValueError(f"jobs: expected a positive integer, got {jobs!r}")
    if int(samples) != samples or samples < 1:
        raise ValueError(f"samples: expected a positive integer, got {samples!r}")
    if judge not in ev.JUDGES:
        raise ValueError(f"judge: expected one of {list(ev.JUDGES)}, got {judge!r}")
    check_engine(engine)
    args = (methods, int(samples), int(seed), str(judge), int(feasibility_samples),
            None if not converge_window else int(converge_window),
            None if plans_dir is None else str(plans_dir),
            None if demos is None else list(demos),
            None if seconds is None else float(seconds),
            None if rrt_via is None else tuple(int(v) for v in rrt_via), engine)
    done: dict[str, list[dict]] = {}
    log = None
    if journal is not None:
        header = _journal_header(cases, model, args)
        journal = Path(journal)
        if journal.exists() and not resume:
            raise ValueError(f"journal: {journal} exists (an interrupted run); pass --resume "
                             f"(resume=True) to continue it, or delete it")
        if journal.exists():
            done = _resume_from(journal, header)
        # Written anew: the header of this run, then the finished cases (a line cut short by
        # a kill, or a case with only some of its rows, is dropped).
        atomic_write_text(journal, "".join(
            [json.dumps(header, sort_keys=True) + "\n"]
            + [_json_line(r) for rows in done.values() for r in rows]))
        log = open(journal, "a")
    if plans_dir is not None:
        Path(plans_dir).mkdir(parents=True, exist_ok=True)
    todo = [(cid, sc) for cid, sc in cases if cid not in done]

    def finished(cid, rows):
        done[cid] = rows
        if log is not None:
            log.write("".join(_json_line(r) for r in rows))
            log.flush()
            os.fsync(log.fileno())
        bar.update()

    bar = tqdm(total=len(cases), initial=len(cases) - len(todo), unit="case",
               desc="experiment", disable=not progress)
    try:
        if jobs == 1 or len(todo) <= 1:
            for cid, sc in todo:
                finished(cid, run_case(cid, sc, model, *args))
        else:
            with _worker_pool(min(int(jobs), len(todo)), model) as pool:
                futures = {pool.submit(_worker, cid, sc, *args): cid for cid, sc in todo}
                for fut in as_completed(futures):
                    cid = futures[fut]
                    try:
                        rows = fut.result()
                    except Exception as exc:       # a worker died: that case's rows say so
                        rows = [_row(cid, m, None) for m in methods]
                        for r in rows:
                            r["status"] = _error(exc)
                    finished(cid, rows)
    finally:
        bar.close()
        if log is not None:
            log.close()
    return _frame([r for cid in ids for r in done[cid]])


def journal_path(out) -> Path:
    """The journal of a results file: ``RESULTS.csv`` -> ``RESULTS.csv.journal`` beside it."""
    out = Path(out)
    return out.with_name(out.name + ".journal")


def _json_line(row: dict) -> str:
    """One journal line (numpy scalars as Python ones; NaN as JSON's NaN)."""
    return json.dumps(row, default=lambda v: v.item() if hasattr(v, "item") else str(v)) + "\n"


def _journal_header(cases, model, args) -> dict:
    """What a journal's rows depend on: the run's settings, each case's scene, the model."""
    from dgmp.world.scene import to_json

    methods, samples, seed, judge, feas, window, _plans, demos, seconds, via, engine = args
    digest = hashlib.sha256()
    for a in (model.mean, *model.cov, *model.weight):
        digest.update(np.ascontiguousarray(a, float).tobytes())
    digest.update(repr((model.tool, tuple(model.landmarks), float(model.dt))).encode())
    return {"dgmp_journal": 1,
            "settings": {"methods": list(methods), "samples": samples, "seed": seed,
                         "judge": judge, "feasibility_samples": feas,
                         "converge_window": window,
                         "demos": None if demos is None else len(demos), "seconds": seconds,
                         "rrt_via": None if via is None else list(via), "engine": engine},
            "model": digest.hexdigest()[:16],
            "cases": {cid: zlib.crc32(json.dumps(to_json(sc), sort_keys=True).encode())
                      for cid, sc in cases}}


def read_journal(path) -> tuple[dict, dict[str, list[dict]]]:
    """The header and the finished cases of a journal written by :func:`run`.

    A case counts as finished when all its methods' rows are there; a last line cut short
    (the run was killed while writing it) is ignored.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    header : dict
        ``settings``, ``model`` (a digest), ``cases`` (id to a checksum of its scene).
    cases : dict of str to list of dict
        Rows (keys :data:`COLUMNS`) by case id, in the journal's order.

    Raises
    ------
    ValueError
        Naming the file when it is not a journal.
    """
    path = Path(path)
    try:
        lines = path.read_text().split("\n")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the journal ({exc})") from None
    try:
        header = json.loads(lines[0])
        assert isinstance(header, dict) and header.get("dgmp_journal") == 1
    except (ValueError, AssertionError):
        raise ValueError(f"{path}: not a journal of dgmp experiment (first line)") from None
    methods = header["settings"]["methods"]
    rows: dict[str, list[dict]] = {}
    for i, line in enumerate(lines[1:-1], start=2):   # the part after the last newline: cut
        try:
            row = json.loads(line)
        except ValueError:
            raise ValueError(f"{path}: line {i}: not a JSON row") from None
        rows.setdefault(row["case"], []).append(row)
    cases = {cid: r for cid, r in rows.items() if [x["method"] for x in r] == methods}
    return header, cases


_MISSING = object()


def _resume_from(journal: Path, header: dict) -> dict[str, list[dict]]:
    """The finished cases of ``journal``, after checking it belongs to this run."""
    old, cases = read_journal(journal)
    for key in ("settings", "model"):
        if old[key] != header[key]:
            names = sorted(set(old[key]) | set(header[key])) if key == "settings" else ()
            diff = ({k: old[key].get(k, "not recorded") for k in names
                     if old[key].get(k, _MISSING) != header[key].get(k, _MISSING)}
                    if key == "settings" else "another model")
            raise ValueError(f"journal: {journal} was written by a run with other {key} "
                             f"({diff}); rerun with those, or delete it")
    changed = sorted(cid for cid in cases if header["cases"].get(cid) != old["cases"].get(cid))
    if changed:
        raise ValueError(f"journal: {journal}: the cases {changed} differ from those of the "
                         f"case set now; delete it")
    return {cid: rows for cid, rows in cases.items() if cid in header["cases"]}


def _frame(rows: list[dict]) -> pd.DataFrame:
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
        ``rate_low``, ``rate_high`` (its 95% Wilson interval, :func:`wilson_interval`; NaN with
        none feasible), ``collided``, ``no_scoop``, ``spilled``, ``not_delivered`` (rows whose
        status is that failure, feasible cases), ``no_solution``, ``errors``,
        ``mean_plan_seconds``.
    """
    out = []
    for method, g in df.groupby("method", sort=False):
        f = g[g["feasible"].fillna(False).astype(bool)]
        status = f["status"].astype(str)
        n = len(f)
        k = int(f["success"].sum())
        low, high = wilson_interval(k, n)
        out.append({"method": method, "cases": len(g), "feasible": n,
                    "successes": k, "rate": k / n if n else math.nan,
                    "rate_low": low, "rate_high": high,
                    "collided": int(status.str.startswith("collision").sum()),
                    "no_scoop": int((status == "no_scoop").sum()),
                    "spilled": int((status == "spilled").sum()),
                    "not_delivered": int((status == "not_delivered").sum()),
                    "no_solution": int((status == "no_solution").sum()),
                    "errors": int(g["status"].astype(str).str.startswith("error").sum()),
                    "mean_plan_seconds": float(g["plan_seconds"].mean())})
    return pd.DataFrame(out).set_index("method")


def method_figures(df: pd.DataFrame) -> dict[str, dict]:
    """Per method, the figures a chapter records for the results page (:func:`dgmp.study.report.record`).

    Parameters
    ----------
    df : pandas.DataFrame
        A results table.

    Returns
    -------
    dict
        ``{method: {"successes", "feasible", "rate", "rate_low", "rate_high", "collided",
        "spilled", "median_plan_seconds"}}`` from :func:`summarize` (rates as fractions, NaN
        with no feasible case; seconds per plan).
    """
    out = {}
    for method, r in summarize(df).iterrows():
        seconds = df.loc[df["method"] == method, "plan_seconds"]
        out[method] = {"successes": int(r["successes"]), "feasible": int(r["feasible"]),
                       "rate": float(r["rate"]), "rate_low": float(r["rate_low"]),
                       "rate_high": float(r["rate_high"]), "collided": int(r["collided"]),
                       "spilled": int(r["spilled"]),
                       "median_plan_seconds": float(seconds.median())}
    return out


def run_with_variant(cases, model, methods=METHODS, variant: str | None = None,
                     **options) -> tuple[pd.DataFrame, dict]:
    """:func:`run` of ``methods`` on a case set, then of a variant rated over the same cases.

    The variant (e.g. ``"mcrrm-repair"``) runs after the other methods with the same options
    but no feasibility search of its own: its rows take each case's ``feasible`` from the
    methods' run (:func:`with_feasibility`), so every method is rated over the same feasible
    cases.

    Parameters
    ----------
    cases : sequence of (str, Scene)
    model : dgmp.learning.model.TaskModel
    methods : sequence of str
    variant : str, optional
        A method of :data:`dgmp.planning.METHODS` run after ``methods``; None skips it.
    **options
        Passed to :func:`run` (``samples``, ``seed``, ``jobs``, ``plans_dir``, ...).

    Returns
    -------
    df : pandas.DataFrame
        The rows of ``methods``, then those of ``variant``.
    seconds : dict
        Wall seconds of the two runs: ``{"methods": float, "variant": float or None}``.
    """
    start = time.perf_counter()
    df = run(cases, model, methods=methods, **options)
    seconds = {"methods": time.perf_counter() - start, "variant": None}
    if variant:
        start = time.perf_counter()
        extra = run(cases, model, methods=(variant,), **{**options, "feasibility_samples": 0})
        seconds["variant"] = time.perf_counter() - start
        df = pd.concat([df, with_feasibility(extra, df)], ignore_index=True)
    return df, seconds


def with_feasibility(df: pd.DataFrame, reference: pd.DataFrame) -> pd.DataFrame:
    """``df`` with each case's ``feasible`` taken from another run of the same cases.

    For a run made with ``feasibility_samples=0`` (feasibility unknown) that is to be rated over
    the same feasible cases as ``reference`` (e.g. chapter 6's ``RESULTS.csv``).

    Raises
    ------
    ValueError
        If a case of ``df`` is not in ``reference``.
    """
    verdict = reference.groupby("case")["feasible"].first()
    missing = sorted(set(df["case"]) - set(verdict.index))
    if missing:
        raise ValueError(f"reference: lacks the cases {missing}")
    out = df.copy()
    out["feasible"] = out["case"].map(verdict).astype("boolean")
    return out


# ---------------------------------------------------------------------------
# The paper's figures beside ours (Sec. 4).

PAPER_PLAN_SECONDS = {"no_obstacle": 1.5, "obstacle": 410.0}
"""The paper's MC-RRM planning time (Sec. 4): 1.5 s without an obstacle, 410 s on average with
one (100,000 samples)."""
PAPER_LEARN_SECONDS = 42.0
"""The paper's learning time for the sugar task (Sec. 4)."""
METHOD_LABELS = registry.labels()
"""Display names of the methods (:data:`dgmp.planning.methods.REGISTRY`)."""
BESIDE_PAPER = {n: m.beside for n, m in registry.REGISTRY.items() if m.beside}
"""Our variants, each shown beside the paper's result of the method it varies (never as a
replication of that number)."""
VARIANT_NOTE = "ours beside the paper's DGMP"
"""The note of a variant's row in :func:`paper_table`."""


def paper_table(summary: pd.DataFrame, case_set: str = "committed") -> pd.DataFrame:
    """The success-rate table beside the paper's, with 95% Wilson intervals on both sides.

    Parameters
    ----------
    summary : pandas.DataFrame
        :func:`summarize` of a run.
    case_set : str
        Name of the case set the run planned (e.g. ``"committed"``, ``"held-out"``), so that
        tables of several sets can be shown side by side (:func:`side_by_side`).

    Returns
    -------
    pandas.DataFrame
        One row per method of ``summary``: ``method`` (display name), ``case_set``, ``paper``
        (:func:`format_rate` of the paper's count, "22/24 (92%, 74-98%)", followed for a
        variant by the method it is shown beside), ``paper_rate``,
        ``paper_low``, ``paper_high``, ``ours`` (:func:`format_rate` of ours), ``rate``,
        ``low``, ``high`` (fractions), ``overlap`` (whether the two intervals share a point;
        <NA> without a paper count) and ``note``: a variant of :data:`BESIDE_PAPER` is shown
        beside the paper's count of the method it varies, with the note
        :data:`VARIANT_NOTE`. The paper's columns are empty for a method it did not run.
    """
    if not isinstance(case_set, str) or not case_set:
        raise ValueError(f"case_set: expected a non-empty name, got {case_set!r}")
    rows = []
    for method, r in summary.iterrows():
        ps = PAPER_SUCCESS.get(BESIDE_PAPER.get(method, method))
        k, n = int(r["successes"]), int(r["feasible"])
        ours = wilson_interval(k, n)
        theirs = wilson_interval(*ps) if ps else (math.nan, math.nan)
        rows.append({"method": METHOD_LABELS.get(method, method), "case_set": case_set,
                     "paper": "" if not ps else format_rate(*ps) + (
                         f", the paper's {METHOD_LABELS.get(BESIDE_PAPER[method], '')}"
                         if method in BESIDE_PAPER else ""),
                     "paper_rate": ps[0] / ps[1] if ps else math.nan,
                     "paper_low": theirs[0], "paper_high": theirs[1],
                     "ours": format_rate(k, n), "rate": k / n if n else math.nan,
                     "low": ours[0], "high": ours[1],
                     "overlap": intervals_overlap(ours, theirs) if ps and n else pd.NA,
                     "note": VARIANT_NOTE if method in BESIDE_PAPER else ""})
    out = pd.DataFrame(rows)
    out["overlap"] = out["overlap"].astype("boolean")
    return out


def side_by_side(tables) -> pd.DataFrame:
    """Tables of :func:`paper_table` for several case sets, one row per method.

    Parameters
    ----------
    tables : sequence of pandas.DataFrame
        :func:`paper_table` of each case set (distinct ``case_set`` names).

    Returns
    -------
    pandas.DataFrame
        Indexed by method (display name, in order of first appearance): ``paper``, then per
        case set ``<set>`` (ours, :func:`format_rate`) and ``<set>: overlaps the paper's``
        ("yes", "no", or "" without a paper count), then ``note``.
    """
    tables = list(tables)
    if not tables:
        raise ValueError("tables: expected at least one paper_table")
    names = [t["case_set"].iloc[0] if len(t) else "" for t in tables]
    if len(set(names)) != len(names):
        raise ValueError(f"tables: expected distinct case sets, got {names}")
    both = pd.concat(tables, ignore_index=True)
    order = list(dict.fromkeys(both["method"]))
    first = both.drop_duplicates("method").set_index("method")
    out = first[["paper"]].reindex(order)
    for name, t in zip(names, tables):
        t = t.set_index("method").reindex(order)
        out[name] = t["ours"].fillna("")
        out[f"{name}: overlaps the paper's"] = [
            "" if pd.isna(v) else ("yes" if v else "no") for v in t["overlap"]]
    out["note"] = first["note"].reindex(order)
    return out


def passages(df: pd.DataFrame, cases, plans_dir, method: str = "mcrrm") -> pd.DataFrame:
    """How each successful plan of ``method`` passes its case's first obstacle.

    Parameters
    ----------
    df : pandas.DataFrame
        Results of :func:`run` with ``plans_dir``.
    cases : sequence of (str, Scene)
    plans_dir : str or Path
        Where :func:`run` saved the plans.
    method : str

    Returns
    -------
    pandas.DataFrame
        Columns ``case``, ``obstacle``, ``kind`` ("above" or "side"), ``height_above_m``,
        ``distance_m`` (see :func:`dgmp.judging.evaluate.obstacle_passage`), in case order.
    """
    scenes = dict(cases)
    ok = df[(df["method"] == method) & df["success"].fillna(False).astype(bool)]
    rows = []
    for cid in ok["case"]:
        path = plan_path(plans_dir, cid, method)
        if not path.exists() or not scenes[cid].obstacles:
            continue
        info = ev.obstacle_passage(scenes[cid], load_plan(path)["path_q"])[0]
        rows.append({"case": cid, "obstacle": info["name"], "kind": info["kind"],
                     "height_above_m": info["height_above_m"], "distance_m": info["distance_m"]})
    return pd.DataFrame(rows, columns=["case", "obstacle", "kind", "height_above_m",
                                       "distance_m"])


def figure8_cases(passage: pd.DataFrame) -> dict:
    """Figure 8's two cases: the plan that clears its obstacle from above by the most, and the
    one that passes beside it closest (None where there is no such plan).

    Parameters
    ----------
    passage : pandas.DataFrame
        :func:`passages`.

    Returns
    -------
    dict
        ``{"above": case id or None, "side": case id or None}``.
    """
    above = passage[passage["kind"] == "above"]
    side = passage[passage["kind"] == "side"]
    return {"above": above.loc[above["height_above_m"].idxmax(), "case"] if len(above) else None,
            "side": side.loc[side["distance_m"].idxmin(), "case"] if len(side) else None}


def contrast_case(df: pd.DataFrame) -> str | None:
    """A case where DGMP succeeds, the mean trajectory collides and RRT spills (the paper's
    Figures 1, 6 and 7); failing that, one where DGMP succeeds and the mean collides.

    Parameters
    ----------
    df : pandas.DataFrame
        Results with the methods ``mcrrm``, ``mean`` and ``rrt``.

    Returns
    -------
    str or None
        The first such case id in case order.
    """
    status = df.pivot(index="case", columns="method", values="status")
    order = list(dict.fromkeys(df["case"]))
    status = status.reindex(order)
    if not {"mcrrm", "mean"} <= set(status.columns):
        return None
    good = (status["mcrrm"] == "success") & status["mean"].astype(str).str.startswith("collision")
    best = good & (status["rrt"] == "spilled") if "rrt" in status else good
    for mask in (best, good):
        if mask.any():
            return str(mask[mask].index[0])
    return None


def case_summary(cases) -> pd.DataFrame:
    """Where each case puts the bowl and the obstacles (the protocol of Sec. 4, at a glance).

    Parameters
    ----------
    cases : sequence of (str, Scene)

    Returns
    -------
    pandas.DataFrame
        Indexed by case: ``bowl_offset_cm`` (from the nominal bowl), ``obstacle`` (names),
        ``obstacle_x_m``, ``obstacle_y_m`` (of the first obstacle; NaN without one).
    """
    from dgmp.world import tasks

    rows = []
    for cid, sc in cases:
        bowl = sc.landmarks.get("bowl")
        off = (np.hypot(*(bowl.position - tasks.NOMINAL_BOWL.position)[:2]) * 100
               if bowl is not None else math.nan)
        ob = sc.obstacles[0] if sc.obstacles else None
        rows.append({"case": cid, "bowl_offset_cm": off,
                     "obstacle": ", ".join(o.name for o in sc.obstacles),
                     "obstacle_x_m": ob.pose.position[0] if ob else math.nan,
                     "obstacle_y_m": ob.pose.position[1] if ob else math.nan})
    return pd.DataFrame(rows).set_index("case")
