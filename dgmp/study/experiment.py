"""Running case sets: every case for each method, results as a pandas DataFrame, atomic CSV.

The paper's sugar experiment (Sec. 4): 27 test cases, each planned by DGMP (MC-RRM), by the
mean time-aligned trajectory and by RRT, every plan executed and judged; success rates are
reported over the feasible cases.  :func:`run` does that for any case set
(:func:`dgmp.world.tasks.read_cases`) and any learned model, as the small case of a sweep: the
tasks of :mod:`dgmp.study.executor` of one seed and one sample budget,

* per case: :func:`dgmp.judging.evaluate.feasibility` (planner-independent), one task;
* per (case, method): build the planning problem (:func:`dgmp.planning.build_problem`: the
  guiding path of that scene), plan (:func:`dgmp.planning.plan_problem`), time it
  (:func:`dgmp.planning.timed_trajectory`), execute and judge it
  (:func:`dgmp.judging.evaluate.evaluate`: contacts, the plan's own scoop, the sugar grains).

Every random choice is seeded from the base seed and the (case id, method) pair
(:func:`case_seed`), so the table is the same for any ``jobs`` (up to the wall-clock column
``plan_seconds``) and equals the rows of ``dgmp sweep`` of that seed.  With ``jobs`` > 1 the
tasks run on an embedded Dask ``LocalCluster`` of single-threaded worker processes; any
exception inside a task becomes its row's ``status``; an interruption stops the run and closes
the cluster.

With a ``journal`` (:func:`journal_path`, e.g. ``RESULTS.csv.journal``: a folder of the executor)
every finished task's row is written to it as it arrives; ``resume=True`` runs only the tasks
without one, so an interrupted run resumed gives the table of an uninterrupted one (the settings,
the cases and the model are recorded in its ``SWEEP.json`` and must match).

Columns (``RESULTS.csv``, DESIGN.md): :data:`COLUMNS`, ``case, method, feasible, success,
spilled_fraction, delivered_fraction, min_clearance_m, collided, cost, plan_seconds, samples,
status`` (:mod:`dgmp.study.executor` lists the statuses).
"""

from __future__ import annotations

import hashlib
import math
import time
from pathlib import Path

import numpy as np
import pandas as pd

from dgmp.files import atomic_write_text
from dgmp.judging import evaluate as ev
from dgmp.learning import model as model_mod
from dgmp.planning import methods as registry
from dgmp.planning import load_plan, plan_path
from dgmp.study import executor
from dgmp.study.executor import (COLUMNS, CONVERGE_WINDOW, METHODS, case_feasibility, case_seed,
                                 run_case)
from dgmp.study.report import PAPER_SUCCESS, format_rate, intervals_overlap, wilson_interval

__all__ = ["COLUMNS", "METHODS", "CONVERGE_WINDOW", "blocking_spots", "case_seed", "run_case",
           "case_feasibility",
           "with_feasibility", "journal_path", "read_journal", "remove_journal",
           "run", "write_results", "read_results", "summarize", "wilson_interval", "format_rate",
           "PAPER_SUCCESS", "METHOD_LABELS", "VARIANT_NOTE", "paper_table", "side_by_side",
           "run_with_variant", "method_figures"]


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


# ---------------------------------------------------------------------------
# Running a case set.

def run(cases, model, methods=METHODS, samples: int = 100_000, seed: int = 0, jobs: int = 2,
        progress: bool = True, judge: str = "fast",
        feasibility_samples: int = ev.FEASIBILITY_SAMPLES,
        converge_window: int | None = CONVERGE_WINDOW,
        plans_dir=None, demos=None,
        seconds: float | None = None, rrt_via=None, journal=None,
        resume: bool = False, engine: str = "fast") -> pd.DataFrame:
    """Run every case for each method; one row per (case, method).

    The tasks of :mod:`dgmp.study.executor` (one per case and method, and one feasibility search
    per case) of one seed and one sample budget, run by :func:`dgmp.study.executor.execute`: a
    sweep of one setting, given a model.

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
        Worker processes of an embedded Dask ``LocalCluster`` (1 runs in this process).
    progress : bool
        Show a tqdm progress bar, one step per task.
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
        A folder (:func:`journal_path`) that receives every finished task's row as it arrives
        (the executor's ``SWEEP.json`` and ``tasks/``). It is kept after the run: delete it once
        the table is saved.
    resume : bool
        Take the finished tasks from an existing ``journal`` and run only the others. Without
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
        When interrupted; the workers are stopped, the journal keeps the finished tasks.
    """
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
    if len(set(methods)) != len(methods):
        raise ValueError(f"methods: each method once, got {list(methods)}")
    needs = [m for m in methods if registry.get(m).kind == "demos"]
    if needs and demos is None:
        raise ValueError(f"demos: method {needs[0]!r} needs the demonstrations the model was "
                         f"learned from")
    if int(jobs) != jobs or jobs < 1:
        raise ValueError(f"jobs: expected a positive integer, got {jobs!r}")
    if int(samples) != samples or samples < 1:
        raise ValueError(f"samples: expected a positive integer, got {samples!r}")
    settings = executor.task_settings(
        judge, feasibility_samples, converge_window, engine,
        seconds=None if seconds is None else float(seconds),
        rrt_via=None if rrt_via is None else [int(v) for v in rrt_via])
    case_sets = {CASE_SET: cases}
    tasks = executor.grid(case_sets, methods, [int(seed)], [int(samples)],
                          feasibility=bool(feasibility_samples))
    if journal is not None:
        journal = Path(journal)
        if journal.exists() and not resume:
            raise ValueError(f"journal: {journal} exists (an interrupted run); pass --resume "
                             f"(resume=True) to continue it, or delete it")
        grid = {"methods": list(methods), "samples": int(samples), "seed": int(seed),
                "demos": None if demos is None else len(demos)}
        header = executor.folder_header(case_sets, {**settings, **grid},
                                        {"model": _model_digest(model)})
        executor.check_header(journal, header, name="journal", remedy="delete it")
    if plans_dir is not None:
        Path(plans_dir).mkdir(parents=True, exist_ok=True)
    bundle = (model, None if demos is None else list(demos))
    done = executor.execute(tasks, case_sets, lambda _key: bundle,
                            dict(settings, plans_dir=None if plans_dir is None else str(plans_dir)),
                            journal, workers=int(jobs), progress=progress, desc="experiment")
    rows = executor.merge([done[t.key] for t in tasks])
    return rows[list(COLUMNS)].reset_index(drop=True)


CASE_SET = "cases"
"""The case-set name of an experiment's tasks (it runs one set)."""


def _model_digest(model) -> str:
    digest = hashlib.sha256()
    for a in (model.mean, *model.cov, *model.weight):
        digest.update(np.ascontiguousarray(a, float).tobytes())
    digest.update(repr((model.tool, tuple(model.landmarks), float(model.dt))).encode())
    return digest.hexdigest()[:16]


def journal_path(out) -> Path:
    """The journal folder of a results file: ``RESULTS.csv`` -> ``RESULTS.csv.journal`` beside
    it."""
    out = Path(out)
    return out.with_name(out.name + ".journal")


def remove_journal(path) -> None:
    """Delete a journal folder of :func:`run` (nothing if there is none).

    Raises
    ------
    ValueError
        When ``path`` is there but is not a journal (it is left alone).
    """
    import shutil

    path = Path(path)
    if not path.exists():
        return
    read_journal(path)
    shutil.rmtree(path)


def read_journal(path) -> tuple[dict, dict[str, list[dict]]]:
    """The header and the finished cases of a journal written by :func:`run`.

    A case counts as finished when the rows of all its methods (and its feasibility search, if
    the run had one) are there.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    header : dict
        ``settings``, ``inputs`` (a digest of the model), ``cases`` (id to a checksum of its
        scene): :func:`dgmp.study.executor.folder_header`.
    cases : dict of str to list of dict
        Rows (keys :data:`COLUMNS`) by case id, in method order.

    Raises
    ------
    ValueError
        Naming the folder when it is not a journal.
    """
    header = executor.read_header(path)
    settings = header["settings"]
    if "methods" not in settings:
        raise ValueError(f"{path}: a sweep's folder, not a journal of dgmp experiment")
    by_case: dict[str, dict[str, dict]] = {}
    for r in executor.finished_rows(path).values():
        by_case.setdefault(r["case"], {})[r["method"]] = r
    wanted = settings["methods"] + ([executor.FEASIBILITY] if settings["feasibility_samples"]
                                    else [])
    cases = {}
    for cid in header["cases"].get(CASE_SET, {}):
        got = by_case.get(cid, {})
        if all(m in got for m in wanted):
            frame = executor.merge([got[m] for m in wanted])
            cases[cid] = frame[list(COLUMNS)].to_dict("records")
    return header, cases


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
