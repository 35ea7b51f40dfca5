"""Benchmarks: ``python -m dgmp.bench NAME [--json] [--n N] [--seed S]``.

Speed is shown by these benchmarks, never by timed assertions in tests.  Each
benchmark is a function ``(n, seed) -> dict`` in :data:`BENCHMARKS`; the
command prints the figures as text, or with ``--json`` one JSON object as its
last line.

collision
    Configurations per second of PyBullet's one-configuration-at-a-time
    contact check (:meth:`dgmp.sim.World.in_collision`) and of the batched
    checker (:meth:`dgmp.collision.Checker.in_collision`) on the same uniformly
    random configurations in the sugar scene with the jar, their ratio, and
    their agreement (the checker must never miss a PyBullet contact).

learn
    Wall time of the learning phase (:func:`dgmp.model.learn`: motion features, iterative
    weighted DTW, statistics, regularised inverse covariances) on the sugar demonstrations
    committed in ``data/demos/sugar`` (the paper reports 42 s for its 7 demonstrations), the
    median of :data:`LEARN_REPEATS` runs, with the alignment rounds and the number of time
    slots T.  Exits with status 2 if the demonstrations have not been generated.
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
    from dgmp import robot, tasks
    from dgmp.collision import Checker
    from dgmp.sim import World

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

SUGAR_DEMOS = Path(__file__).resolve().parents[1] / "data" / "demos" / "sugar"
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
        ``learn_seconds`` (median of :data:`LEARN_REPEATS` runs of :func:`dgmp.model.learn`,
        file reading excluded), ``learn_seconds_runs``, ``load_seconds`` (reading the files),
        ``alignment_rounds``, ``converged``, ``T`` (aligned time slots), ``n_demos``,
        ``samples_per_demo``, ``align_round_seconds`` (per round, median run), ``paper_seconds``
        (42).

    Raises
    ------
    ValueError
        If the folder does not exist or holds invalid demonstrations.
    """
    from dgmp import demos as demos_mod
    from dgmp import model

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


BENCHMARKS = {"collision": bench_collision, "learn": bench_learn}
"""Benchmark name -> function ``(n, seed) -> dict``."""


def main(argv: list[str] | None = None) -> int:
    """Run one benchmark; return the exit status."""
    parser = argparse.ArgumentParser(prog="python -m dgmp.bench", description=__doc__.splitlines()[0])
    parser.add_argument("name", choices=sorted(BENCHMARKS))
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--n", type=int, default=None, help="problem size (benchmark-specific)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        result = BENCHMARKS[args.name](n=args.n, seed=args.seed)
    except ValueError as exc:
        print(f"{parser.prog} {args.name}: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:>30}: {value:.4g}" if isinstance(value, float) else f"{key:>30}: {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
