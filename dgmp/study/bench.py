"""Benchmarks: ``python -m dgmp.study.bench NAME [--json] [--n N] [--seed S]``.

Speed is shown by these benchmarks, never by timed assertions in tests.  Each
benchmark is a function ``(n, seed) -> dict`` in :data:`BENCHMARKS`; the
command prints the figures as text, or with ``--json`` one JSON object as its
last line.

collision
    Configurations per second of PyBullet's one-configuration-at-a-time
    contact check (:meth:`dgmp.world.sim.World.in_collision`) and of the batched
    checker (:meth:`dgmp.world.collision.Checker.in_collision`) on the same uniformly
    random configurations in the sugar scene with the jar, their ratio, and
    their agreement (the checker must never miss a PyBullet contact).

learn
    Wall time of the learning phase (:func:`dgmp.learning.model.learn`: motion features, iterative
    weighted DTW, statistics, regularised inverse covariances) on the sugar demonstrations
    committed in ``data/demos/sugar`` (the paper reports 42 s for its 7 demonstrations), the
    median of :data:`LEARN_REPEATS` runs, with the alignment rounds and the number of time
    slots T.  Exits with status 2 if the demonstrations have not been generated.

plan
    MC-RRM and PRM in the same run on the nominal sugar scene without an obstacle and with the
    jar and the canister presets (at ``tasks.SUGAR_BLOCKING_SPOTS``), each for the whole sample
    budget (``--samples N``, default 100,000, the paper's): time to the first solution and to
    convergence (within 1% of the final cost), samples per second, cost at 1k, 10k and 100k
    samples, and where the default stopping rule of ``dgmp.planning`` would have stopped. The
    model is learned from ``data/demos/sugar``; without demonstrations a hand-built stand-in
    model is used and the output says so.  The paper: 1.5 s without and 410 s on average with
    an obstacle.

judge
    Seconds per judged plan: the whole judgement (contacts, scoop, the fast grain judge) of each
    committed validation plan of ``data/sugar/plans`` (``--n``: the first n); then the contact
    check as made beside the exhaustive one (every query at every configuration), and how many
    of their reports are equal. ``--plans DIR --cases FILE``: the plans an experiment saved in DIR
    (chapter 6: the ``plans`` folder beside its ``RESULTS.csv``, ``data/cases/sugar.json``)
    instead.

sweep
    Plans per second and overhead per plan of the executor of ``dgmp experiment`` and ``dgmp
    sweep`` in this process and on a Dask ``LocalCluster`` of two workers, on the same small
    grid, interleaved in one run (``--n``: cases, default 6).

sugar
    The reference grain judge (every grain simulated) and the fast judge on the first committed
    sugar demonstration (``--n`` simulated seconds after the fill; default up to the end of its
    unroll): wall seconds, milliseconds per physics step and wall seconds per simulated second.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np


def bench_collision(n: int | None = None, seed: int = 0) -> dict:
    """PyBullet loop versus the batched checker on the same random configurations.

    Parameters
    ----------
    n : int, optional
        Number of configurations (default 5000).
    seed : int
        Seed of the configuration sampler.

    Returns
    -------
    dict
        ``pybullet_configs_per_s``, ``batched_configs_per_s``, ``ratio``,
        ``n``, ``pybullet_collision_fraction``, ``missed`` (PyBullet contact,
        checker free), ``false_alarm_rate`` (among PyBullet-free), and the
        timings in seconds.
    """
    from dgmp.world import robot, tasks
    from dgmp.world.collision import Checker
    from dgmp.world.sim import World

    n = 5000 if n is None else int(n)
    rng = np.random.default_rng(seed)
    Q = rng.uniform(robot.LOWER, robot.UPPER, size=(n, 6))
    scene = tasks.nominal_scene("sugar").with_obstacles(tasks.obstacle("jar", (0.24, -0.02)))
    checker = Checker(scene, "spoon")
    checker.in_collision(Q[:100])                    # warm up (grids are built in __init__)
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        fast = checker.in_collision(Q)
        times.append(time.perf_counter() - t0)
    t_fast = min(times)
    with World(scene, "spoon") as world:
        world.in_collision(Q[:100])
        t0 = time.perf_counter()
        ref = np.array([world.in_collision(q) for q in Q])
        t_ref = time.perf_counter() - t0
    free = ~ref
    return {
        "benchmark": "collision",
        "n": n,
        "scene": "sugar + jar",
        "pybullet_seconds": t_ref,
        "batched_seconds": t_fast,
        "pybullet_configs_per_s": n / t_ref,
        "batched_configs_per_s": n / t_fast,
        "ratio": t_ref / t_fast,
        "pybullet_collision_fraction": float(ref.mean()),
        "missed": int(np.sum(ref & ~fast)),
        "false_alarm_rate": float(np.sum(fast & free) / max(int(free.sum()), 1)),
        "python": platform.python_version(),
    }


LEARN_REPEATS = 3
"""Learning runs of :func:`bench_learn`; it reports their median."""

SUGAR_DEMOS = Path(__file__).resolve().parents[2] / "data" / "demos" / "sugar"
"""The committed sugar demonstrations (``dgmp demos --task sugar --out data/demos/sugar``)."""


def bench_learn(n: int | None = None, seed: int = 0, demos: str | Path | None = None) -> dict:
    """Time the learning phase on the sugar demonstrations (the paper: 42 s for 7).

    Parameters
    ----------
    n : int, optional
        Learn from the first ``n`` demonstrations (default all of them, 7).
    seed : int
        Unused: learning is deterministic (kept for the common benchmark signature).
    demos : str or Path, optional
        Folder of demonstrations (default :data:`SUGAR_DEMOS`).

    Returns
    -------
    dict
        ``learn_seconds`` (median of :data:`LEARN_REPEATS` runs of
        :func:`dgmp.learning.model.learn`, file reading excluded), ``learn_seconds_runs``,
        ``load_seconds`` (reading the files), ``alignment_rounds``, ``converged``, ``T`` (aligned
        time slots), ``n_demos``, ``samples_per_demo``, ``align_round_seconds`` (per round, median
        run), ``paper_seconds`` (42).

    Raises
    ------
    ValueError
        If the folder does not exist or holds invalid demonstrations.
    """
    from dgmp.learning import demos as demos_mod
    from dgmp.learning import model

    folder = Path(demos) if demos is not None else SUGAR_DEMOS
    if not folder.is_dir() or not any(folder.glob("*.csv")):
        raise ValueError(f"{folder}: no demonstrations; run `dgmp demos --task sugar --out "
                         f"data/demos/sugar` first")
    t0 = time.perf_counter()
    ds = demos_mod.load_demonstrations(folder)
    load_seconds = time.perf_counter() - t0
    if n is not None:
        if not 2 <= n <= len(ds):
            raise ValueError(f"--n: expected 2..{len(ds)} demonstrations, got {n}")
        ds = ds[:n]
    runs = [model.learn(ds) for _ in range(LEARN_REPEATS)]
    seconds = [m.learn_seconds for m in runs]
    med = runs[int(np.argsort(seconds)[len(seconds) // 2])]
    return {
        "benchmark": "learn",
        "demos": str(folder),
        "n_demos": len(ds),
        "samples_per_demo": [len(d.t) for d in ds],
        "T": med.T,
        "landmarks": list(med.landmarks),
        "alignment_rounds": med.rounds,
        "converged": med.converged,
        "learn_seconds": float(np.median(seconds)),
        "learn_seconds_runs": seconds,
        "load_seconds": load_seconds,
        "align_round_seconds": [h.seconds for h in med.history],
        "paper_seconds": 42.0,
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "unset"),
        "python": platform.python_version(),
    }


# --- plan (helper C3) -------------------------------------------------------------------------

PLAN_SAMPLES = 100_000
"""Sample budget of :func:`bench_plan` (the paper's); ``--samples`` lowers it for quick runs."""


def bench_plan(n: int | None = None, seed: int = 0, demos: str | Path | None = None) -> dict:
    """MC-RRM and PRM in the nominal sugar scene: no obstacle, the jar, the canister.

    Parameters
    ----------
    n : int, optional
        Sample budget of every run (``--n`` or ``--samples``; default :data:`PLAN_SAMPLES`).
    seed : int
        Seed of every run.
    demos : str or Path, optional
        Folder of sugar demonstrations (default :data:`SUGAR_DEMOS`); when it holds none, the
        hand-built stand-in model ``dgmp.planning.hand_model()`` is used and ``model`` says so.

    Returns
    -------
    dict
        ``model`` (what H was learned from), ``samples``, ``seed``, ``obstacles`` (where each
        preset stands, ``tasks.SUGAR_BLOCKING_SPOTS``), ``stopping_rule``, ``paper_seconds``,
        and ``results``: ``{scene: {method: figures}}`` for scenes ``none``, ``jar``,
        ``canister`` and methods ``mcrrm``, ``mcrrm-repair`` (ours), ``prm``, with the figures of
        :func:`dgmp.planning.anytime_benchmark` (``first_solution_s``, ``converged_s``,
        ``samples_per_s``, ``cost_1k``, ``cost_10k``, ``cost_100k``, ``stop_cost``, ...).
    """
    from dgmp.learning import demos as demos_mod
    from dgmp.learning import model
    from dgmp import planning
    from dgmp.world import tasks

    samples = PLAN_SAMPLES if n is None else int(n)
    if samples < 1:
        raise ValueError(f"--samples: expected a positive budget, got {samples}")
    folder = Path(demos) if demos is not None else SUGAR_DEMOS
    if folder.is_dir() and any(folder.glob("*.csv")):
        ds = demos_mod.load_demonstrations(folder)
        m = model.learn(ds)
        label = f"learned from {folder} ({len(ds)} demonstrations, T={m.T})"
    else:
        m = planning.hand_model()
        label = (f"STAND-IN: hand-built dgmp.planning.hand_model() (T={m.T}), not learned: "
                 f"{folder} has no demonstrations")
    base = tasks.nominal_scene("sugar")
    spots = tasks.SUGAR_BLOCKING_SPOTS
    scenes = {"none": base}
    scenes.update({name: base.with_obstacles(tasks.obstacle(name, spots[name]))
                   for name in ("jar", "canister")})
    t0 = time.perf_counter()
    results = planning.anytime_benchmark(m, scenes, ("mcrrm", "mcrrm-repair", "prm"),
                                         samples=samples, seed=seed)
    mc = {k: results[k]["mcrrm"] for k in scenes}
    free_s = mc["none"]["stop_plan_s"]
    stops = [mc[k]["stop_plan_s"] for k in ("jar", "canister")]
    full = [mc[k]["plan_s"] for k in ("jar", "canister")]
    obst_s = None if None in stops else float(np.mean(stops))
    summary = {  # MC-RRM planning time (checker, guiding path and planner) against the paper's
        "mcrrm_plan_s_no_obstacle": free_s,
        "mcrrm_plan_s_obstacle_mean_at_stop": obst_s,
        f"mcrrm_plan_s_obstacle_mean_{samples}_samples": float(np.mean(full)),
        "speedup_vs_paper_no_obstacle": None if free_s is None else 1.5 / free_s,
        "speedup_vs_paper_obstacle_at_stop": None if obst_s is None else 410.0 / obst_s,
        f"speedup_vs_paper_obstacle_{samples}_samples": 410.0 / float(np.mean(full)),
    }
    return {
        "benchmark": "plan",
        "model": label,
        "samples": samples,
        "seed": seed,
        "obstacles": {k: list(v) for k, v in spots.items()},
        "stopping_rule": f"best cost fell by <= {planning.CONVERGE_RTOL:g} (relative) over "
                         f"{planning.CONVERGE_WINDOW} samples",
        "paper_seconds": {"no obstacle": 1.5, "obstacle (mean)": 410.0},
        "results": results,
        "summary": summary,
        "total_seconds": time.perf_counter() - t0,
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "unset"),
        "python": platform.python_version(),
    }


def bench_sugar(n: int | None = None, seed: int = 0) -> dict:
    """Time both grain judges on the first committed sugar demonstration, in one run.

    Parameters
    ----------
    n : int, optional
        Simulated seconds after the fill (default: up to the end of the demonstration's unroll,
        as in chapter 2).
    seed : int
        Seed of the teaspoonful (:func:`dgmp.world.sim.spoon_fill`).

    Returns
    -------
    dict
        ``grains``, ``simulated_seconds``, per judge its ``seconds`` (wall) and, for the
        reference, ``ms_per_step`` and ``wall_per_simulated_second``, and each judge's counts.
    """
    from dgmp.learning import demos as demos_mod
    from dgmp.judging.sugar import simulate_sugar
    from dgmp.world import sim
    from dgmp.judging import sugar

    if n is not None and n <= 0:
        raise ValueError(f"--n: expected a positive number of simulated seconds, got {n}")
    run = sugar.validation_set(demos_mod.load_demonstrations(SUGAR_DEMOS)[:1], tilts=())[0]
    t, q, fill = run["t"], run["q"], run["fill_time"]
    if n is not None:
        keep = t <= fill + n
        t, q = t[keep], q[keep]
    out = {"benchmark": "sugar", "demonstration": run["name"],
           "simulated_seconds": float(t[-1] - fill), "judges": {}}
    with sim.World(run["scene"], "spoon") as world:
        for judge in ("reference", "fast"):
            r = simulate_sugar(world, t, q, fill, judge=judge, seed=seed, settle=0.0)
            fig = {"seconds": r.seconds, "cup": r.in_cup, "spoon": r.in_spoon,
                   "bowl": r.in_bowl, "spilled": r.spilled}
            if judge == "reference":
                fig["wall_per_simulated_second"] = r.seconds / out["simulated_seconds"]
                fig["ms_per_step"] = 1e3 * r.seconds / (out["simulated_seconds"] * sim.SIM_RATE)
            out["judges"][judge] = fig
            out["grains"] = r.n_grains
    out["python"] = platform.python_version()
    return out


def _experiment_plans(plans, cases) -> list[dict]:
    """The plans ``dgmp experiment`` saved in ``plans`` (``<case>-<method>.npz``) with their
    scenes from the case-set file ``cases``, as :func:`dgmp.judging.sugar.validation_plans`."""
    from dgmp.planning import load_plan
    from dgmp.planning import methods as registry
    from dgmp.world import tasks

    scenes = dict(tasks.read_cases(cases))
    out = []
    for path in sorted(Path(plans).glob("*.npz")):
        case = next((c for c in scenes if path.stem[len(c) + 1:] in registry.NAMES
                     and path.stem.startswith(c + "-")), None)
        if case is None:
            raise ValueError(f"--plans: {path.name} is not a plan of a case of {cases}")
        z = load_plan(path)
        out.append({"name": path.stem, "scene": scenes[case], "t": z["t"], "q": z["q"]})
    return out


def bench_judge(n: int | None = None, seed: int = 0, plans=None, cases=None) -> dict:
    """Seconds per judged plan: :func:`dgmp.judging.evaluate.evaluate` (contacts, scoop, the fast grain
    judge) on the committed validation plans of ``data/sugar/plans``, one after another; then the
    contact check alone, as made (:func:`dgmp.judging.evaluate.contact_report`: only the queries its
    report depends on) beside every query at every configuration (the exhaustive loop), with
    whether their reports are equal.

    Parameters
    ----------
    n : int, optional
        Judge the first n plans only (default all).
    seed : int
        Seed of the teaspoonful.
    plans, cases : str or Path, optional
        Judge the plans an experiment saved in the folder ``plans`` (e.g. the ``plans`` folder
        beside chapter 6's ``RESULTS.csv``) in the scenes of the case-set file ``cases`` instead.

    Returns
    -------
    dict
        ``plans`` judged, ``median_seconds``, ``max_seconds``, ``total_seconds``,
        ``contact_seconds`` and ``contact_exhaustive_seconds`` (totals), ``reports_equal`` (plans
        whose two contact reports are equal) and, per plan, its status and seconds.
    """
    from dgmp.judging import evaluate, sugar
    from dgmp.world import sim

    if n is not None and n < 1:
        raise ValueError(f"--n: expected a positive number of plans, got {n}")
    if (plans is None) != (cases is None):
        raise ValueError("--plans and --cases: give both or neither")
    runs = (sugar.validation_plans() if plans is None else _experiment_plans(plans, cases))[:n]
    if not runs:
        raise ValueError(f"{plans or sugar.PLAN_DIR}: no plans"
                         + ("" if plans else " (python -m dgmp.judging.sugar plans)"))
    per_plan = {}
    for run in runs:
        start = time.perf_counter()
        res = evaluate.evaluate(run["scene"], run["t"], run["q"], seed=seed)
        per_plan[run["name"]] = {"status": res["status"], "seconds": time.perf_counter() - start}
    contact = {"made": 0.0, "exhaustive": 0.0}
    equal = 0
    for run in runs:
        world = sim.World(run["scene"])
        try:
            start = time.perf_counter()
            made = evaluate.contact_report(world, run["t"], run["q"])
            contact["made"] += time.perf_counter() - start
            start = time.perf_counter()
            every = evaluate._contact_report_exhaustive(world, run["t"], run["q"])
            contact["exhaustive"] += time.perf_counter() - start
        finally:
            world.close()
        equal += made == every
    seconds = [v["seconds"] for v in per_plan.values()]
    return {"benchmark": "judge", "judge": "fast", "plans": len(runs),
            "median_seconds": float(np.median(seconds)), "max_seconds": float(max(seconds)),
            "total_seconds": float(sum(seconds)), "contact_seconds": contact["made"],
            "contact_exhaustive_seconds": contact["exhaustive"], "reports_equal": int(equal),
            "per_plan": per_plan, "python": platform.python_version()}


def bench_sweep(n: int | None = None, seed: int = 0) -> dict:
    """The executor of ``dgmp experiment`` and ``dgmp sweep`` (:func:`dgmp.study.executor.execute`)
    on the same small grid: in this process (one worker), then on an embedded Dask
    ``LocalCluster`` of two workers, then both again.

    The grid: the first ``n`` committed sugar cases (default 6) x the mean trajectory and RRT with
    800 samples, seed ``seed``, no feasibility search, one model learned beforehand. Per run: wall
    seconds, plans per second, and the overhead per plan: wall time minus the plans' own seconds
    (planning and judging, from the rows) spread over the workers, divided by the plans. The
    cluster's start-up is timed apart.
    """
    from dgmp.learning import demos as demos_mod
    from dgmp.learning import model as model_mod
    from dgmp.study import executor
    from dgmp.world import tasks

    n = 6 if n is None else int(n)
    if n < 1:
        raise ValueError(f"--n: expected a positive number of cases, got {n}")
    folder = Path(__file__).resolve().parents[2] / "data" / "demos" / "sugar"
    ds = demos_mod.load_demonstrations(folder)
    case_sets = {"sugar": tasks.read_cases(folder.parents[1] / "cases" / "sugar.json")[:n]}
    m = model_mod.learn(ds)
    methods, budget, workers = ("mean", "rrt"), 800, 2
    grid = executor.grid(case_sets, methods, [seed], [budget], feasibility=False)
    settings = executor.task_settings(feasibility_samples=0)
    plans = len(grid)
    out = {"benchmark": "sweep", "cases": n, "plans": plans, "workers": workers, "rounds": {}}

    def timed(**where):
        start = time.perf_counter()
        rows = executor.execute(grid, case_sets, lambda _key: (m, ds), settings,
                                progress=False, **where)
        wall = time.perf_counter() - start
        work = sum(r["task_seconds"] for r in rows.values()) / where.get("workers", workers)
        return {"wall_seconds": wall, "plans_per_second": plans / wall,
                "plan_seconds_per_worker": work,
                "overhead_per_plan_seconds": max(wall - work, 0.0) / plans}

    for round_ in (1, 2):
        figures = {"this_process": timed(workers=1)}
        start = time.perf_counter()
        client = executor.open_client(workers=workers)
        started = time.perf_counter() - start
        try:
            figures["dask_local_cluster"] = timed(client=client)
        finally:
            executor.close_client(client)
        figures["dask_local_cluster"]["startup_seconds"] = started
        out["rounds"][str(round_)] = figures
    out["python"] = platform.python_version()
    return out


BENCHMARKS = {"collision": bench_collision, "judge": bench_judge, "learn": bench_learn,
              "plan": bench_plan, "sugar": bench_sugar, "sweep": bench_sweep}
"""Benchmark name -> function ``(n, seed) -> dict``."""


def main(argv: list[str] | None = None) -> int:
    """Run one benchmark; return the exit status."""
    parser = argparse.ArgumentParser(prog="python -m dgmp.study.bench", description=__doc__.splitlines()[0])
    parser.add_argument("name", choices=sorted(BENCHMARKS))
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--n", type=int, default=None, help="problem size (benchmark-specific)")
    parser.add_argument("--samples", type=int, dest="n", help="plan: sample budget (same as --n)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--plans", type=Path, default=None,
                        help="judge: a folder of plans saved by an experiment (with --cases)")
    parser.add_argument("--cases", type=Path, default=None,
                        help="judge: the case-set file of --plans")
    args = parser.parse_args(argv)
    extra = {}
    if args.plans is not None or args.cases is not None:
        if args.name != "judge":
            parser.error("--plans and --cases: only with the judge benchmark")
        extra = {"plans": args.plans, "cases": args.cases}
    try:
        result = BENCHMARKS[args.name](n=args.n, seed=args.seed, **extra)
    except ValueError as exc:
        print(f"{parser.prog} {args.name}: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result))
    else:
        def show(items, prefix=""):
            for key, value in items:
                if isinstance(value, dict):
                    show(value.items(), f"{prefix}{key}.")  # nested figures: dotted keys
                elif isinstance(value, float):
                    print(f"{prefix + key:>30}: {value:.4g}")
                else:
                    print(f"{prefix + key:>30}: {value}")
        show(result.items())
    return 0


if __name__ == "__main__":
    sys.exit(main())
