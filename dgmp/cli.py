"""Command-line interface: ``dgmp <command> ...`` (also ``python -m dgmp``).

Commands follow the method's data flow::

    dgmp demos  --task {sugar,cleaning} --out DIR [--n N] [--seed S]
    dgmp learn  --demos DIR --out MODEL.npz
    dgmp plan   --model MODEL.npz --scene SCENE.json --out PLAN.csv
                [--method {mcrrm,prm,rrt,mean,ompl-rrtstar,...}] [--samples N] [--seconds S]
                [--seed S]
    dgmp evaluate --scene SCENE.json --plan PLAN.csv     # prints one JSON object
    dgmp experiment --task sugar --cases CASES.json --out RESULTS.csv [--methods ...]
                [--samples N] [--jobs J] [--model MODEL.npz | --demos DIR]

Exit status: 0 success; 1 the method ran but found no plan or the plan failed; 2 bad input
(the message on stderr names the file, the field and what was expected). Nothing is written to
``--out`` unless the command succeeded, and outputs are written atomically.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from dgmp import __version__

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _demos(args) -> int:
    from dgmp import demos

    n = demos.DEFAULT_N[args.task] if args.n is None else args.n
    seed = demos.DEFAULT_SEED[args.task] if args.seed is None else args.seed
    if n < 1:
        raise ValueError(f"--n: expected a positive number of demonstrations, got {n}")
    if seed < 0:
        raise ValueError(f"--seed: expected an integer >= 0, got {seed}")
    if args.out.exists() and not args.out.is_dir():
        raise ValueError(f"--out: {args.out} exists and is not a directory")
    start = time.perf_counter()
    print(f"generating {n} {args.task} demonstrations (seed {seed}) ...", file=sys.stderr)
    try:
        ds = demos.generate(args.task, n, seed)
    except RuntimeError as exc:
        print(f"dgmp demos: {exc}; {args.out} not written", file=sys.stderr)
        return EXIT_FAILED
    demos.write_demonstrations(ds, args.out)
    print(f"wrote {args.out}: {n} demonstrations, {sum(len(d.t) for d in ds)} samples, "
          f"{time.perf_counter() - start:.1f} s", file=sys.stderr)
    return EXIT_OK


def _learn(args) -> int:
    from dgmp import demos, model

    ds = demos.load_demonstrations(args.demos)
    print(f"learning from {len(ds)} demonstrations in {args.demos} ...", file=sys.stderr)
    m = model.learn(ds)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    m.save(args.out)
    print(f"wrote {args.out}: T={m.T} slots, {m.rounds} alignment rounds, "
          f"{m.learn_seconds:.2f} s", file=sys.stderr)
    return EXIT_OK


def _plan(args) -> int:
    from dgmp import model, planning, scene

    m = model.TaskModel.load(args.model)
    sc = scene.read_scene(args.scene)
    start = time.perf_counter()
    if args.method == "dmp":           # DMPs with obstacle avoidance, learned from the demos
        from dgmp import demos, dmp

        ds = demos.load_demonstrations(args.demos if args.demos is not None
                                       else _default_demos())
        p = dmp.plan_dmp(m, sc, ds)
    else:
        p = planning.plan(m, sc, method=args.method, samples=args.samples, seed=args.seed,
                          seconds=args.seconds)
    seconds = time.perf_counter() - start
    if not p.solved:
        print(f"{args.method}: no plan found within {args.samples} samples ({p.status}); "
              f"{args.out} not written", file=sys.stderr)
        return EXIT_FAILED
    t, q = planning.timed_trajectory(p, m.dt, tool=m.tool)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    planning.write_plan_csv(args.out, t, q)
    print(f"wrote {args.out}: {args.method} cost {p.cost:.4g}, {len(t)} steps, "
          f"{p.samples} samples, {seconds:.2f} s", file=sys.stderr)
    return EXIT_OK


def _evaluate(args) -> int:
    import json
    import math

    from dgmp import evaluate, planning, scene

    sc = scene.read_scene(args.scene)
    t, q = planning.read_plan_csv(args.plan)
    result = evaluate.evaluate(sc, t, q, load_time=args.load_time, grains=args.grains,
                               seed=args.seed)
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
             for k, v in result.items()}
    print(json.dumps(clean, sort_keys=True))
    return EXIT_OK if result["success"] else EXIT_FAILED


def _default_demos() -> Path:
    """``data/demos/sugar`` of the repository holding this package (else of the working folder)."""
    repo = Path(__file__).resolve().parent.parent / "data" / "demos" / "sugar"
    return repo if repo.is_dir() else Path("data") / "demos" / "sugar"


def _experiment(args) -> int:
    from dgmp import demos, evaluate, experiment, model, tasks

    cases = tasks.read_cases(args.cases, task=args.task)
    scoop_slot, ds = None, None
    if args.model is not None:
        m = model.TaskModel.load(args.model)
    else:
        folder = args.demos if args.demos is not None else _default_demos()
        print(f"learning from {folder} ...", file=sys.stderr)
        ds = demos.load_demonstrations(folder)
        m = model.learn(ds)
        scoop_slot = evaluate.scoop_end_slot(m, ds)
    start = time.perf_counter()
    df = experiment.run(cases, m, methods=args.methods, samples=args.samples, seed=args.seed,
                        jobs=args.jobs, progress=not args.quiet, grains=args.grains,
                        feasibility_samples=args.feasibility_samples,
                        converge_window=args.converge_window or None, scoop_slot=scoop_slot,
                        demos=ds)
    errors = df["status"].str.startswith("error")
    if errors.all():
        print(f"every run failed ({df['status'].iloc[0]}); {args.out} not written",
              file=sys.stderr)
        return EXIT_FAILED
    experiment.write_results(df, args.out)
    summary = experiment.summarize(df)
    print(f"wrote {args.out}: {len(cases)} cases x {len(args.methods)} methods in "
          f"{time.perf_counter() - start:.1f} s ({int(errors.sum())} rows with errors)",
          file=sys.stderr)
    for method, r in summary.iterrows():
        print(f"  {method}: {int(r['successes'])} of {int(r['feasible'])} feasible cases "
              f"succeeded", file=sys.stderr)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser with one sub-command per pipeline step."""
    parser = argparse.ArgumentParser(prog="dgmp", description="Demonstration-guided motion planning.")
    parser.add_argument("--version", action="version", version=f"dgmp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("demos", help="generate synthetic kinesthetic demonstrations of a task")
    p.add_argument("--task", choices=("sugar", "cleaning"), required=True)
    p.add_argument("--out", type=Path, required=True,
                   help="folder to write (one CSV + JSON per demonstration; replaced as a whole)")
    p.add_argument("--n", type=int, default=None,
                   help="number of demonstrations (default 7 for sugar, 6 for cleaning)")
    p.add_argument("--seed", type=int, default=None, help="random seed (default 0)")
    p.set_defaults(func=_demos)

    p = sub.add_parser("learn", help="learn a task model from a folder of demonstrations")
    p.add_argument("--demos", type=Path, required=True, help="folder of demonstration CSV + JSON files")
    p.add_argument("--out", type=Path, required=True, help="model file to write (.npz)")
    p.set_defaults(func=_learn)

    p = sub.add_parser("plan", help="plan a task execution in a scene")
    p.add_argument("--model", type=Path, required=True, help="model file from 'dgmp learn'")
    p.add_argument("--scene", type=Path, required=True, help="scene JSON file")
    p.add_argument("--out", type=Path, required=True, help="plan CSV to write")
    p.add_argument("--method", choices=("mcrrm", "mcrrm-repair", "prm", "rrt", "mean",
                                        "ompl-rrtstar",
                                        "ompl-informedrrtstar", "ompl-sorrtstar",
                                        "ompl-bitstar", "ompl-prmstar", "dmp"),
                   default="mcrrm")
    p.add_argument("--demos", type=Path, default=None,
                   help="--method dmp: the demonstrations the model was learned from "
                        "(default data/demos/sugar of this repository)")
    p.add_argument("--samples", type=int, default=100_000, help="sample budget (default 100000)")
    p.add_argument("--seconds", type=float, default=None,
                   help="wall-clock cap; the budget of the ompl-* planners (default 5)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_plan)

    p = sub.add_parser("evaluate", help="execute a plan in PyBullet and judge it (prints JSON)",
                       description="Execute PLAN.csv in the scene's PyBullet world with simulated "
                       "sugar and print one JSON object: success, spilled/delivered fractions, "
                       "minimum clearance, contacts. Exit 0 success, 1 the plan failed, 2 bad "
                       "input.")
    p.add_argument("--scene", type=Path, required=True, help="scene JSON file")
    p.add_argument("--plan", type=Path, required=True, help="plan CSV (t, joint angles)")
    p.add_argument("--load-time", type=float, default=None,
                   help="seconds at which the sugar is put into the spoon (default: when the "
                        "spoon comes out of the bowl level after dipping into it)")
    p.add_argument("--grains", type=int, default=30, help="sugar grains (default 30)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_evaluate)

    p = sub.add_parser("experiment", help="run a case set for several methods into RESULTS.csv",
                       description="Plan every case of CASES.json with each method, execute and "
                       "judge the plans, and write one row per (case, method). The model is "
                       "--model, or learned from --demos (default: data/demos/sugar of this "
                       "repository).")
    p.add_argument("--task", choices=("sugar",), default="sugar")
    p.add_argument("--cases", type=Path, required=True, help="case-set JSON file")
    p.add_argument("--out", type=Path, required=True, help="results CSV to write")
    p.add_argument("--methods", nargs="+",
                   choices=("mcrrm", "mcrrm-repair", "prm", "rrt", "mean", "dmp"),
                   default=["mcrrm", "mean", "rrt"])
    p.add_argument("--samples", type=int, default=100_000, help="sample budget (default 100000)")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--grains", type=int, default=30,
                   help="sugar grains per execution (default 30; 0: contacts only)")
    p.add_argument("--feasibility-samples", type=int, default=20_000,
                   help="budget of each feasibility search segment (default 20000; 0 skips "
                        "the feasibility check)")
    p.add_argument("--converge-window", type=int, default=10_000,
                   help="stop MC-RRM/PRM when the best cost fell by at most 1%% over this many "
                        "samples (default 10000; 0: always use the whole --samples budget)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    source = p.add_mutually_exclusive_group()
    source.add_argument("--model", type=Path, help="model file from 'dgmp learn'")
    source.add_argument("--demos", type=Path,
                        help="learn from this folder of demonstrations (default data/demos/sugar "
                             "when no --model is given)")
    p.set_defaults(func=_experiment)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return args.func(args)
    except ValueError as exc:
        print(f"dgmp {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except FileNotFoundError as exc:
        print(f"dgmp {args.command}: error: {exc.filename}: no such file", file=sys.stderr)
        return EXIT_BAD_INPUT
