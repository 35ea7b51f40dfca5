"""Command-line interface: ``dgmp <command> ...`` (also ``python -m dgmp``).

Commands follow the method's data flow::

    dgmp demos  --task {sugar,cleaning} --out DIR [--n N] [--seed S]
    dgmp learn  --demos DIR --out MODEL.npz
    dgmp plan   --model MODEL.npz --scene SCENE.json --out PLAN.csv
                [--method {mcrrm,prm,rrt,rrt-connect,mean,...}] [--samples N] [--seconds S]
                [--seed S] [--engine {fast,reference}]
    dgmp plan   --model MODEL.npz --cases CASES.json --case ID --out PLAN.csv [...]
    dgmp evaluate --scene SCENE.json --plan PLAN.csv     # prints one JSON object
    dgmp render --scene SCENE.json --plan PLAN.csv --out RUN.gif|RUN.mp4 [--camera NAME]
    (evaluate and render also take --cases CASES.json --case ID instead of --scene)
                [--sugar] [--fps N] [--size WxH] [--speed X]
    dgmp experiment --task sugar --cases CASES.json --out RESULTS.csv [--methods ...]
                [--samples N] [--jobs J] [--model MODEL.npz | --demos DIR] [--resume]
                [--engine {fast,reference}]
    dgmp cases  --task sugar --n N --seed S --out CASES.json [--prefix ID]
    dgmp sweep  --cases CASES.json [...] --methods M [...] --seeds 0-9 --out DIR
                [--samples N ...] [--demos-subsets K ...] [--ridges R ...] [--d-max D ...]
                [--scheduler tcp://HOST:8786 | --workers N]

Exit status: 0 success; 1 the method ran but found no plan or the plan failed (``plan``: also a
plan its own collision check refuses), or an unexpected internal error (one line; set
``DGMP_DEBUG=1`` for the traceback); 2 bad input (the message on stderr names the file, the
field or the flag and what was expected; every argument and input file is checked before any
work starts). Nothing is written to ``--out`` unless the command succeeded, and outputs are
written atomically. Warnings (e.g. a repeated demonstration) are stderr lines
``dgmp COMMAND: warning: ...``. After SIGINT (Ctrl-C) or SIGTERM a command stops its worker
processes, writes nothing to ``--out`` and exits 130 or 143 with one line on stderr
(``experiment`` keeps its finished plans in the journal folder ``--out``.journal, which
``--resume`` continues; ``sweep`` keeps them in ``--out``/tasks, which the same command
continues).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

from dgmp import ENGINES, __version__

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
COST_WARN_FACTOR = 10.0
"""``dgmp plan`` warns when the plan's cost exceeds this many times the largest cost of a
demonstration under the model (:func:`demonstration_costs`): the demonstrations' own costs are
the scale of a plausible plan, a converged plan around an obstacle costs somewhat more, and a
first solution that skips part of the task orders of magnitude more (``dgmp.planning``,
"Stopping only a plausible plan")."""

JUDGE_CHOICES = ("fast", "reference", "contact")
"""``--judge`` of ``evaluate`` and ``experiment`` (``dgmp.judging.evaluate.JUDGES``; named here so that
parsing the command line does not load PyBullet)."""

ENGINE_CHOICES = ENGINES
"""``--engine`` of ``plan`` and ``experiment`` (:data:`dgmp.ENGINES`: the compiled kernels or the
NumPy/SciPy definitions of H, the guiding path, the collision checker and MC-RRM)."""
ENGINE_HELP = ("the engine of the cost metric H, the guiding path, the collision checker and "
               "MC-RRM: fast (default, the compiled kernels and dgmp.fast.mcrrm) or reference (the "
               "NumPy/SciPy definitions only, equal to the compiled ones to rounding, and the "
               "sequential MC-RRM of dgmp.planning.mcrrm; much slower)")

RENDER_CAMERAS = ("front", "side", "top", "behind", "close")
"""The camera presets of ``dgmp render`` (``dgmp.world.sim.CAMERAS``; named here so that parsing the
command line does not load PyBullet)."""

# ---------------------------------------------------------------------------
# Argument checks: argparse types (exit 2 naming the flag) and checks of the paths.

def _integer(low: int):
    """An argparse type: an integer >= ``low``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {value}")
        return value
    parse.__name__ = f"integer >= {low}"
    return parse


def _positive_number(text: str) -> float:
    """An argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return value


_positive_number.__name__ = "positive number"
COUNT, NATURAL = _integer(1), _integer(0)
POSITIVE = _positive_number


def _seeds(text: str) -> list[int]:
    """An argparse type: a seed ``3`` or an inclusive range ``0-9`` (a list of seeds)."""
    first, dash, last = text.partition("-")
    try:
        low, high = int(first), int(last if dash else first)
    except ValueError:
        low = high = -1
    if low < 0 or high < low:
        raise argparse.ArgumentTypeError(f"expected a seed >= 0 or a range like 0-9, got {text!r}")
    return list(range(low, high + 1))


_seeds.__name__ = "seed or range"


def check_out(path: Path, flag: str = "--out", folder: bool = False) -> None:
    """Refuse an output path that cannot be written, before any work starts.

    Parameters
    ----------
    path : Path
    flag : str
        The option, for the message.
    folder : bool
        The output is a folder (``dgmp demos``), else a file.

    Raises
    ------
    ValueError
        ``"--out: ..."``: a file path that is an existing folder, a folder path that is an
        existing file, a path under a file, or a folder that cannot be written in.
    """
    if path.exists():
        if folder and not path.is_dir():
            raise ValueError(f"{flag}: {path} exists and is not a directory")
        if not folder and path.is_dir():
            raise ValueError(f"{flag}: {path} is a folder; expected a file name")
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"{flag}: {path} is under {parent}, which is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{flag}: cannot write in {parent} (permission denied)")


def check_model_fits(m, model_path, task: str, scenes) -> None:
    """Refuse a model of another task's tool, or scenes lacking one of its landmarks.

    Parameters
    ----------
    m : dgmp.learning.model.TaskModel
    model_path : path of the model (for the message)
    task : str
        The task of the scenes.
    scenes : sequence of (str, Scene)
        (name for the message, scene).

    Raises
    ------
    ValueError
    """
    from dgmp.learning import features
    from dgmp.world.scene import TASK_TOOL

    if m.tool != TASK_TOOL[task]:
        its = [k for k, v in TASK_TOOL.items() if v == m.tool]
        raise ValueError(f"--model: {model_path}: a model of the {its[0] if its else m.tool!r} "
                         f"task (tool {m.tool}); the scenes are of task {task!r} (tool "
                         f"{TASK_TOOL[task]})")
    for name, sc in scenes:
        missing = [k for k in features.scene_landmarks(m.landmarks) if k not in sc.landmarks]
        if missing:
            raise ValueError(f"{name}: landmarks: lacks {missing}, which the model "
                             f"{model_path} was learned with")


def demonstration_costs(m):
    """Costs of the model's own aligned demonstrations under the model, like a plan's cost.

    Σ_{t>=1} (H + ``planning.COST_FLOOR``) along each aligned demonstration (``m.aligned``; the
    features are landmark-relative, so no scene is needed).

    Returns
    -------
    ndarray, shape (N,), or None
        None for a model without aligned demonstrations.
    """
    import numpy as np

    from dgmp.planning import COST_FLOOR

    if m.aligned is None or len(m.aligned) == 0:
        return None
    out = []
    for x in m.aligned:
        h = sum(np.einsum("ti,tij,tj->t", x[:, b] - m.mean[:, b], W, x[:, b] - m.mean[:, b])
                for b, W in zip(m.blocks, m.weight))
        out.append(float(h[1:].sum() + (m.T - 1) * COST_FLOOR))
    return np.array(out)


def plan_collision(p, problem) -> str:
    """Why a solved plan is not collision-free, or "" when it is.

    The plan's path (its roadmap or tree nodes, else its configurations) is checked edge by
    edge as the planners check edges (``problem.edge_free``: every ``planning.EDGE_STEP`` rad,
    the checker's 1 mm margin), so a plan a sampling planner found passes by construction and
    one that was not checked (``mean``, ``dmp``) is judged by the same rule.
    """
    import numpy as np

    use_nodes = len(p.path_nodes) >= 2 and len(p.nodes)
    pts = p.nodes[p.path_nodes] if use_nodes else p.q
    slots = (p.node_times[p.path_nodes] if use_nodes and len(p.node_times) == len(p.nodes)
             else None if use_nodes else p.t)
    free = problem.edge_free(pts[:-1], pts[1:])
    if free.all():
        return ""
    k = int(np.flatnonzero(~free)[0])
    a, b = pts[k], pts[k + 1]
    n = max(int(np.ceil(np.abs(b - a).max() / 0.005)), 1)
    segment = a + np.linspace(0.0, 1.0, n + 1)[:, None] * (b - a)
    hit = np.flatnonzero(problem.in_collision(segment))
    q = segment[hit[0]] if hit.size else a
    explain = getattr(problem.in_collision, "explain", None)
    what = explain(q) if explain is not None else "in collision"
    span = f", slots {slots[k]} to {slots[k + 1]}" if slots is not None else ""
    return f"edge {k + 1} of {len(pts) - 1} of its path{span} collides: {what}"


@contextlib.contextmanager
def _warnings_to_stderr(command: str):
    """Show every warning once as a line ``dgmp COMMAND: warning: ...`` on stderr."""
    def show(message, category, filename, lineno, file=None, line=None):
        print(f"dgmp {command}: warning: {' '.join(str(message).split())}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = show
        yield


def _demos(args) -> int:
    from dgmp.learning import demos

    n = demos.DEFAULT_N[args.task] if args.n is None else args.n
    seed = demos.DEFAULT_SEED[args.task] if args.seed is None else args.seed
    check_out(args.out, folder=True)
    start = time.perf_counter()
    print(f"generating {n} {args.task} demonstrations (seed {seed}) ...", file=sys.stderr)
    try:
        ds = demos.generate(args.task, n, seed, progress=lambda k, total, d: print(
            f"  {d.name}: {d.t[-1]:.1f} s, {len(d.t)} samples ({k} of {total}, "
            f"{time.perf_counter() - start:.0f} s)", file=sys.stderr))
    except RuntimeError as exc:
        print(f"dgmp demos: {exc}; {args.out} not written", file=sys.stderr)
        return EXIT_FAILED
    demos.write_demonstrations(ds, args.out)
    print(f"wrote {args.out}: {n} demonstrations, {sum(len(d.t) for d in ds)} samples, "
          f"{time.perf_counter() - start:.1f} s", file=sys.stderr)
    return EXIT_OK


def _learn(args) -> int:
    from dgmp.learning import demos, model

    check_out(args.out)
    ds = demos.load_demonstrations(args.demos)
    print(f"learning from {len(ds)} demonstrations in {args.demos} ...", file=sys.stderr)
    m = model.learn(ds)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    m.save(args.out)
    print(f"wrote {args.out}: T={m.T} slots, {m.rounds} alignment rounds, "
          f"{m.learn_seconds:.2f} s", file=sys.stderr)
    return EXIT_OK


def _case_scene(args):
    """The scene of ``--scene``, or of case ``--case`` of ``--cases``; and the planner's seed
    (for a case, seeded as ``dgmp experiment`` seeds it: experiment.case_seed)."""
    from dgmp.study import experiment
    from dgmp.world import scene, tasks

    seed = getattr(args, "seed", 0)
    if args.scene is not None:
        if args.case is not None:
            raise ValueError("--case: goes with --cases, not with --scene")
        return scene.read_scene(args.scene), seed
    if args.case is None:
        raise ValueError(f"--case: which case of {args.cases} to plan (an id of its cases)")
    cases = dict(tasks.read_cases(args.cases))
    if args.case not in cases:
        raise ValueError(f"--case: {args.cases} has no case {args.case!r}; its cases are "
                         f"{sorted(cases)}")
    method = getattr(args, "method", None)
    return cases[args.case], (experiment.case_seed(seed, args.case, method)
                              if method is not None else seed)


def _add_scene_args(p, verb: str) -> None:
    """``--scene SCENE`` or ``--cases CASES --case ID``, one of them required."""
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--scene", type=Path, help="scene JSON file")
    where.add_argument("--cases", type=Path, help="case-set JSON file (with --case)")
    p.add_argument("--case", default=None, help=f"with --cases: the id of the case to {verb}")


def _where(args) -> str:
    return f"case {args.case} of {args.cases}" if args.scene is None else str(args.scene)


def _plan(args) -> int:
    from dgmp.learning import model
    from dgmp import planning

    check_out(args.out)
    m = model.TaskModel.load(args.model)
    sc, seed = _case_scene(args)
    where = _where(args)
    check_model_fits(m, args.model, sc.task, [(where, sc)])
    ds = None
    from dgmp.planning import methods as registry

    entry = registry.get(args.method)
    if entry.kind == "demos":          # DMPs with obstacle avoidance, learned from the demos
        from dgmp.learning import demos

        ds = demos.load_demonstrations(args.demos if args.demos is not None
                                       else _default_demos())
    start = time.perf_counter()
    engine = "" if args.engine == "fast" else f", {args.engine} engine"
    print(f"planning {where} with {args.method} (up to {args.samples} samples, seed {seed}"
          f"{engine}) ...", file=sys.stderr)
    problem = planning.build_problem(m, sc, engine=args.engine)
    if entry.kind == "demos":
        p = entry.resolve_planner()(m, sc, ds, problem=problem)
    else:
        kind = entry.resolve_options()
        options = ({"progress": _PlanProgress(args.method)}
                   if kind is not None and "progress" in kind.__dataclass_fields__ else {})
        p = planning.plan_problem(problem, method=args.method, samples=args.samples,
                                  seed=seed, seconds=args.seconds, **options)
    seconds = time.perf_counter() - start
    if not p.solved:
        print(f"dgmp plan: {args.method}: no plan found within {args.samples} samples "
              f"({p.status}), {p.samples} samples, {seconds:.1f} s; {args.out} not written",
              file=sys.stderr)
        return EXIT_FAILED
    collides = plan_collision(p, problem)
    if collides:
        print(f"dgmp plan: {args.method}: the plan is not collision-free ({collides}); "
              f"{args.out} not written", file=sys.stderr)
        return EXIT_FAILED
    demo_costs = demonstration_costs(m)
    if demo_costs is not None and p.cost > COST_WARN_FACTOR * demo_costs.max():
        warnings.warn(f"{args.method}: the plan's cost {p.cost:.4g} is more than "
                      f"{COST_WARN_FACTOR:g} times the largest demonstration's "
                      f"({demo_costs.max():.4g}): it may skip or distort part of the task",
                      UserWarning, stacklevel=1)
    t, q = planning.timed_trajectory(p, m.dt, tool=m.tool)
    planning.write_plan_csv(args.out, t, q)
    print(f"wrote {args.out}: {args.method} cost {p.cost:.4g} ({p.status}), {len(t)} steps, "
          f"{p.samples} samples, {seconds:.2f} s, collision-free (fast checker)", file=sys.stderr)
    return EXIT_OK


class _PlanProgress:
    """Progress lines of ``dgmp plan`` on stderr: samples and best cost, at most every
    ``every`` seconds (MCRRMOptions.progress)."""

    def __init__(self, method: str, every: float = 2.0):
        self.method, self.every, self.last = method, every, -float("inf")

    def __call__(self, samples: int, best: float, seconds: float) -> None:
        if seconds - self.last < self.every:
            return
        self.last = seconds
        cost = f"best cost {best:.4g}" if best < float("inf") else "no solution yet"
        print(f"  {self.method}: {samples} samples, {cost}, {seconds:.1f} s", file=sys.stderr)


def _evaluate(args) -> int:
    import json
    import math

    from dgmp.judging import evaluate
    from dgmp import planning

    sc, _ = _case_scene(args)
    t, q = planning.read_plan_csv(args.plan)
    print(f"executing {args.plan} ({t[-1] - t[0]:.1f} s) in {_where(args)}, {args.judge} "
          f"judge ...", file=sys.stderr)
    result = evaluate.evaluate(sc, t, q, judge=args.judge, seed=args.seed)
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
             for k, v in result.items()}
    print(json.dumps(clean, sort_keys=True))
    verdict = "success" if result["success"] else f"failed: {result['status']}"
    pct = lambda v: f"{v:.0%}" if math.isfinite(v) else "n/a"
    print(f"evaluate: {verdict}; spilled {pct(result['spilled_fraction'])}, delivered "
          f"{pct(result['delivered_fraction'])}, min clearance "
          f"{1e3 * result['min_clearance_m']:.1f} mm, "
          + ("collision-free" if not result["collided"] else
             f"contacts {', '.join(result['contacts'])}")
          + f", {result['seconds']:.1f} s", file=sys.stderr)
    return EXIT_OK if result["success"] else EXIT_FAILED


def _render(args) -> int:
    from dgmp import planning
    from dgmp.study import render

    check_out(args.out)
    sc, _ = _case_scene(args)
    t, q = planning.read_plan_csv(args.plan)
    if args.out.suffix.lower() not in render.FORMATS:
        raise ValueError(f"--out: expected a file ending in .gif or .mp4, got {args.out}")
    size = None
    if args.size is not None:
        try:
            size = tuple(int(v) for v in args.size.lower().split("x"))
            assert len(size) == 2
        except (ValueError, AssertionError):
            raise ValueError(f"--size: expected WIDTHxHEIGHT in pixels, e.g. 480x360, got "
                             f"{args.size!r}") from None
    if args.camera not in RENDER_CAMERAS:
        raise ValueError(f"--camera: expected one of {', '.join(RENDER_CAMERAS)}, got "
                         f"{args.camera!r}")
    try:
        cam = render.camera(args.camera, size)
    except ValueError as exc:
        raise ValueError(f"--{exc}") from None
    times = render.frame_times(t, args.fps, args.speed)
    start = time.perf_counter()
    print(f"rendering {len(times)} frames of {t[-1] - t[0]:.1f} s of execution"
          f"{' with the sugar' if args.sugar else ''} ...", file=sys.stderr)
    render.render_plan(sc, t, q, args.out, cam=cam, fps=args.fps, speed=args.speed,
                       sugar=args.sugar)
    print(f"wrote {args.out}: {len(times)} frames, {cam.width}x{cam.height}, {args.fps:g} fps, "
          f"{time.perf_counter() - start:.1f} s", file=sys.stderr)
    return EXIT_OK


def _default_demos() -> Path:
    """``data/demos/sugar`` of the repository holding this package (else of the working folder)."""
    repo = Path(__file__).resolve().parents[2] / "data" / "demos" / "sugar"
    return repo if repo.is_dir() else Path("data") / "demos" / "sugar"


def _experiment(args) -> int:
    from dgmp.learning import demos, model
    from dgmp.study import experiment
    from dgmp.world import tasks

    cases = tasks.read_cases(args.cases, task=args.task)
    check_out(args.out)
    if args.model is not None and "dmp" in args.methods:
        raise ValueError("--methods dmp: needs the demonstrations the model was learned from; "
                         "give --demos instead of --model")
    ds = None
    if args.model is not None:
        m = model.TaskModel.load(args.model)
    else:
        folder = args.demos if args.demos is not None else _default_demos()
        ds = demos.load_demonstrations(folder)
    named = [(f"{args.cases}: case {cid!r}", sc) for cid, sc in cases]
    if ds is not None:
        print(f"learning from {folder} ...", file=sys.stderr)
        m = model.learn(ds)
    check_model_fits(m, args.model if args.model is not None else folder, args.task, named)
    start = time.perf_counter()
    journal = experiment.journal_path(args.out)
    try:
        df = experiment.run(cases, m, methods=args.methods, samples=args.samples,
                            seed=args.seed, jobs=args.jobs, progress=not args.quiet,
                            judge=args.judge, feasibility_samples=args.feasibility_samples,
                            converge_window=args.converge_window or None, demos=ds,
                            journal=journal, resume=args.resume, engine=args.engine)
    except BaseException as exc:
        stop = _interruption(exc)
        if stop is not None and journal.is_dir():
            try:
                kept = len(experiment.read_journal(journal)[1])
            except ValueError:                 # stopped before its header was written
                kept = 0
            raise Interrupted(stop.signum, f"{args.out} not written; {kept} of {len(cases)} "
                              f"cases finished, their plans kept in {journal} (--resume "
                              f"continues)") from exc
        raise
    errors = df["status"].str.startswith("error")
    if errors.all():
        print(f"every run failed ({df['status'].iloc[0]}); {args.out} not written",
              file=sys.stderr)
        return EXIT_FAILED
    experiment.write_results(df, args.out)
    experiment.remove_journal(journal)
    summary = experiment.summarize(df)
    print(f"wrote {args.out}: {len(cases)} cases x {len(args.methods)} methods in "
          f"{time.perf_counter() - start:.1f} s ({int(errors.sum())} rows with errors)",
          file=sys.stderr)
    for method, r in summary.iterrows():
        print(f"  {method}: {int(r['successes'])} of {int(r['feasible'])} feasible cases "
              f"succeeded", file=sys.stderr)
    return EXIT_OK


def _add_run_args(p) -> None:
    """The options of how ``experiment`` and ``sweep`` run and judge each plan."""
    p.add_argument("--judge", choices=JUDGE_CHOICES, default="fast",
                   help="the sugar simulation of every execution: fast (default), reference "
                        "(every grain, slow) or contact (contacts and the scoop only)")
    p.add_argument("--feasibility-samples", type=NATURAL, default=20_000,
                   help="budget of each feasibility search segment (default 20000; 0 skips "
                        "the feasibility check)")
    p.add_argument("--converge-window", type=NATURAL, default=10_000,
                   help="stop MC-RRM/PRM when the best cost fell by at most 1%% over this many "
                        "samples (default 10000; 0: always use the whole --samples budget)")


def _cases(args) -> int:
    from dgmp.world import tasks

    check_out(args.out)
    seed = tasks.SUGAR_CASE_SEED if args.seed is None else args.seed
    cases = tasks.sugar_cases(n=args.n, seed=seed, prefix=args.prefix)
    tasks.write_cases(args.out, cases)
    print(f"wrote {args.out}: {len(cases)} {args.task} cases (seed {seed})", file=sys.stderr)
    return EXIT_OK


def _sweep(args) -> int:
    from dgmp.learning import demos
    from dgmp.study import sweep
    from dgmp.world import tasks

    check_out(args.out, folder=True)
    case_sets = {}
    for path in args.cases:
        if path.stem in case_sets:
            raise ValueError(f"--cases: two case sets named {path.stem!r}; rename one file")
        case_sets[path.stem] = tasks.read_cases(path, task=args.task)
    folder = args.demos if args.demos is not None else _default_demos()
    ds = demos.load_demonstrations(folder)
    for k in args.demos_subsets or ():
        if k > len(ds):
            raise ValueError(f"--demos-subsets: {k} demonstrations asked for, {folder} has "
                             f"{len(ds)}")
    seeds = sorted({s for group in args.seeds for s in group})
    start = time.perf_counter()
    try:
        df = sweep.sweep(case_sets, ds, args.methods, seeds, args.out, budgets=args.samples,
                         demo_counts=args.demos_subsets or (None,),
                         ridges=args.ridges or (None,), d_maxes=args.d_max or (None,),
                         judge=args.judge, feasibility_samples=args.feasibility_samples,
                         converge_window=args.converge_window or None, engine=args.engine,
                         subset_seed=args.subset_seed, scheduler=args.scheduler,
                         workers=args.workers, progress=not args.quiet)
    except BaseException as exc:
        stop = _interruption(exc)
        if stop is not None and (args.out / "tasks").is_dir():
            kept = len(list((args.out / "tasks").glob("*.json")))
            raise Interrupted(stop.signum, f"{kept} finished tasks kept in {args.out / 'tasks'} "
                                           f"(the same command continues)") from exc
        raise
    errors = df["status"].str.startswith("error")
    print(f"wrote {args.out / 'RESULTS.csv'}: {len(df)} plans in "
          f"{time.perf_counter() - start:.1f} s ({int(errors.sum())} with errors)",
          file=sys.stderr)
    return EXIT_FAILED if len(df) and errors.all() else EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser with one sub-command per pipeline step."""
    from dgmp.planning.methods import NAMES as methods  # every planning method (dgmp.planning.methods.REGISTRY)

    parser = argparse.ArgumentParser(
        prog="dgmp", description="Demonstration-guided motion planning.",
        epilog="Exit status: 0 success; 1 no plan, a failed plan or an internal error (one line; "
               "DGMP_DEBUG=1 shows the traceback); 2 bad input, named on stderr. Every argument "
               "and input file is checked before any work starts, and nothing is written to "
               "--out unless the command succeeded.")
    parser.add_argument("--version", action="version", version=f"dgmp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("demos", help="generate synthetic kinesthetic demonstrations of a task")
    p.add_argument("--task", choices=("sugar", "cleaning"), required=True)
    p.add_argument("--out", type=Path, required=True,
                   help="folder to write (one CSV + JSON per demonstration; replaced as a whole)")
    p.add_argument("--n", type=COUNT, default=None,
                   help="number of demonstrations (default 7 for sugar, 6 for cleaning)")
    p.add_argument("--seed", type=NATURAL, default=None, help="random seed (default 0)")
    p.set_defaults(func=_demos)

    p = sub.add_parser("learn", help="learn a task model from a folder of demonstrations")
    p.add_argument("--demos", type=Path, required=True, help="folder of demonstration CSV + JSON files")
    p.add_argument("--out", type=Path, required=True, help="model file to write (.npz)")
    p.set_defaults(func=_learn)

    p = sub.add_parser("plan", help="plan a task execution in a scene",
                       description="Plan the model's task in the scene and write the timed plan. "
                       "The plan is checked with the fast collision checker as the planners "
                       "check edges: exit 1, and nothing written, when it is not "
                       "collision-free (e.g. --method mean through an obstacle) or no plan was "
                       f"found; a warning when its cost exceeds {COST_WARN_FACTOR:g} times the "
                       "largest cost of a demonstration under the model. The scene is --scene, "
                       "or the case --case of a case set --cases (its planner is then seeded as "
                       "'dgmp experiment' seeds that case, from --seed, the case id and the "
                       "method: experiment.case_seed).")
    p.add_argument("--model", type=Path, required=True, help="model file from 'dgmp learn'")
    _add_scene_args(p, "plan")
    p.add_argument("--out", type=Path, required=True, help="plan CSV to write")
    p.add_argument("--method", choices=methods, default="mcrrm")
    p.add_argument("--demos", type=Path, default=None,
                   help="--method dmp: the demonstrations the model was learned from "
                        "(default data/demos/sugar of this repository)")
    p.add_argument("--samples", type=COUNT, default=100_000,
                   help="sample budget (default 100000)")
    p.add_argument("--seconds", type=POSITIVE, default=None,
                   help="wall-clock cap; the budget of the ompl-* planners (default 5)")
    p.add_argument("--seed", type=NATURAL, default=0)
    p.add_argument("--engine", choices=ENGINE_CHOICES, default="fast", help=ENGINE_HELP)
    p.set_defaults(func=_plan)

    p = sub.add_parser("evaluate", help="execute a plan in PyBullet and judge it (prints JSON)",
                       description="Execute PLAN.csv in the scene's PyBullet world with simulated "
                       "sugar and print one JSON object: success, spilled/delivered fractions, "
                       "minimum clearance, contacts. Exit 0 success, 1 the plan failed, 2 bad "
                       "input.")
    _add_scene_args(p, "judge the plan in")
    p.add_argument("--plan", type=Path, required=True, help="plan CSV (t, joint angles)")
    p.add_argument("--judge", choices=JUDGE_CHOICES, default="fast",
                   help="the sugar simulation: fast (default), reference (every grain, slow) "
                        "or contact (contacts and the scoop only)")
    p.add_argument("--seed", type=NATURAL, default=0)
    p.set_defaults(func=_evaluate)

    p = sub.add_parser("render", help="render a plan's execution into a GIF or MP4",
                       description="Render the execution of PLAN.csv in the scene with "
                       "PyBullet's renderer (no display needed) and write it as an animated GIF "
                       "or an MP4 (by the suffix of --out). With --sugar the grains of the reference "
                       "simulation are shown from the moment the plan's scoop fills the spoon.")
    _add_scene_args(p, "render the plan in")
    p.add_argument("--plan", type=Path, required=True, help="plan CSV (t, joint angles)")
    p.add_argument("--out", type=Path, required=True, help="animation to write: .gif or .mp4")
    p.add_argument("--camera", default="front",
                   help=f"camera preset: {', '.join(RENDER_CAMERAS)} (default front)")
    p.add_argument("--size", default=None, help="WIDTHxHEIGHT in pixels (default 480x360)")
    p.add_argument("--fps", type=POSITIVE, default=10.0, help="frames per second (default 10)")
    p.add_argument("--speed", type=POSITIVE, default=1.0,
                   help="seconds of execution per second of animation (default 1)")
    p.add_argument("--sugar", action="store_true",
                   help="show the sugar: every grain simulated (the reference judge, slow) from "
                        "the plan's scoop on")
    p.set_defaults(func=_render)

    p = sub.add_parser("experiment", help="run a case set for several methods into RESULTS.csv",
                       description="Plan every case of CASES.json with each method, execute and "
                       "judge the plans, and write one row per (case, method). The model is "
                       "--model, or learned from --demos (default: data/demos/sugar of this "
                       "repository). Each (case, method) is seeded from --seed and the "
                       "checksums of the case id and the method name (experiment.case_seed), so "
                       "a row does not depend on --jobs or the order of the cases, and renaming "
                       "a case changes its plan. It is the small case of 'dgmp sweep': one task per "
                       "(case, method) and one feasibility search per case, run in this process "
                       "(--jobs 1) or on an embedded Dask LocalCluster of --jobs processes. "
                       "Finished tasks are kept in the folder OUT.journal as the run goes; after "
                       "an interruption --resume runs only the others, giving the RESULTS.csv of "
                       "an uninterrupted run. The journal is removed when RESULTS.csv is "
                       "written.")
    p.add_argument("--task", choices=("sugar",), default="sugar")
    p.add_argument("--cases", type=Path, required=True, help="case-set JSON file")
    p.add_argument("--out", type=Path, required=True, help="results CSV to write")
    p.add_argument("--methods", nargs="+", choices=methods, default=["mcrrm", "mean", "rrt"])
    p.add_argument("--samples", type=COUNT, default=100_000,
                   help="sample budget (default 100000)")
    p.add_argument("--jobs", type=COUNT, default=2,
                   help="worker processes (default 2; 1 runs in this process)")
    p.add_argument("--seed", type=NATURAL, default=0)
    _add_run_args(p)
    p.add_argument("--engine", choices=ENGINE_CHOICES, default="fast",
                   help=ENGINE_HELP + "; recorded in the journal, so --resume never mixes them")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--resume", action="store_true",
                   help="continue the interrupted run recorded in OUT.journal (same settings, "
                        "cases and model)")
    source = p.add_mutually_exclusive_group()
    source.add_argument("--model", type=Path, help="model file from 'dgmp learn'")
    source.add_argument("--demos", type=Path,
                        help="learn from this folder of demonstrations (default data/demos/sugar "
                             "when no --model is given)")
    p.set_defaults(func=_experiment)

    p = sub.add_parser("cases", help="write a case set drawn by the test-case generator",
                       description="Draw N sugar test cases (the bowl moved, one novel obstacle "
                       "across the carry; dgmp.world.tasks.sugar_cases) and write them as a "
                       "case-set JSON file, e.g. ten times the paper's 27 for a sweep.")
    p.add_argument("--task", choices=("sugar",), default="sugar")
    p.add_argument("--n", type=COUNT, default=27, help="number of cases (default 27)")
    p.add_argument("--seed", type=NATURAL, default=None,
                   help="seed of the placements (default 2024, the committed case set's)")
    p.add_argument("--prefix", default="sugar", help="start of the case ids (default sugar)")
    p.add_argument("--out", type=Path, required=True, help="case-set JSON file to write")
    p.set_defaults(func=_cases)

    p = sub.add_parser("sweep", help="run a grid of cases x methods x seeds x settings on Dask",
                       description="Plan and judge every (case set, case, method, seed, setting) "
                       "of the grid on a dask.distributed cluster: an embedded LocalCluster of "
                       "--workers single-threaded processes (default one per core; 1 runs the tasks "
                       "in this process), or the "
                       "cluster whose scheduler is at --scheduler (start one with 'dask "
                       "scheduler', then 'dask worker ADDRESS' on each machine, in the "
                       "environment of environment.lock). Each finished task's row is written to "
                       "DIR/tasks as it arrives; DIR/RESULTS.csv is the merged table. Rerunning "
                       "the same command (or one with more seeds or settings) runs only the "
                       "tasks without a row. Seeds as in 'dgmp experiment' (experiment.case_seed).")
    p.add_argument("--task", choices=("sugar",), default="sugar")
    p.add_argument("--cases", type=Path, nargs="+", required=True,
                   help="case-set JSON files (each named by its file's stem)")
    p.add_argument("--methods", nargs="+", choices=methods, default=["mcrrm", "mean", "rrt"])
    p.add_argument("--seeds", type=_seeds, nargs="+", default=[[0]],
                   help="base seeds: numbers or ranges like 0-9 (default 0)")
    p.add_argument("--samples", type=COUNT, nargs="+", default=[100_000],
                   help="sample budgets (default 100000)")
    p.add_argument("--demos-subsets", type=_integer(2), nargs="+", default=None,
                   help="numbers of demonstrations to learn from, each subset drawn with "
                        "--subset-seed (default: all)")
    p.add_argument("--ridges", type=POSITIVE, nargs="+", default=None,
                   help="covariance ridges of the learned model (LearnOptions.ridge; default "
                        "its default)")
    p.add_argument("--d-max", type=POSITIVE, nargs="+", default=None,
                   help="MC-RRM extension steps, joint units (default MCRRMOptions' default)")
    p.add_argument("--subset-seed", type=NATURAL, default=0,
                   help="seed of the demonstration subsets (default 0)")
    p.add_argument("--demos", type=Path, default=None,
                   help="folder of demonstrations (default data/demos/sugar of this repository)")
    p.add_argument("--out", type=Path, required=True,
                   help="sweep folder (created; an existing one is continued)")
    cluster = p.add_mutually_exclusive_group()
    cluster.add_argument("--scheduler", default=None,
                         help="address of a running Dask scheduler, e.g. tcp://host:8786")
    cluster.add_argument("--workers", type=COUNT, default=None,
                         help="worker processes of the embedded cluster (default: one per core)")
    _add_run_args(p)
    p.add_argument("--engine", choices=ENGINE_CHOICES, default="fast", help=ENGINE_HELP)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_sweep)
    return parser


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped a command.

    Parameters
    ----------
    signum : int
        The signal's number.
    note : str
        What was kept or not written, for the one line on stderr.
    """

    def __init__(self, signum: int, note: str = ""):
        super().__init__(signum, note)
        self.signum, self.note = int(signum), note


def _interruption(exc: BaseException | None) -> Interrupted | None:
    """The interruption behind ``exc``: itself, or one it was raised from or during (an
    interruption that arrived inside numba's compiled code surfaces as a ``SystemError`` chained
    to it). A bare ``KeyboardInterrupt`` counts as SIGINT."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, Interrupted):
            return exc
        if isinstance(exc, KeyboardInterrupt):
            return Interrupted(signal.SIGINT)
        exc = exc.__cause__ or exc.__context__
    return None


@contextlib.contextmanager
def _signals_interrupt():
    """SIGINT and SIGTERM raise :class:`Interrupted` (once: a second signal during the clean-up
    is recorded, not raised). Yields the list of signals received; the previous handlers are
    restored on exit. Outside the main thread (no handlers can be set) it only yields."""
    received: list[int] = []

    def handler(signum, frame):
        received.append(signum)
        if len(received) == 1:
            raise Interrupted(signum)

    if threading.current_thread() is not threading.main_thread():
        yield received
        return
    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield received
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the process exit status (128 + the signal's number after
    SIGINT or SIGTERM, with one line on stderr and no traceback)."""
    command = next((a for a in (argv if argv is not None else sys.argv[1:])
                    if not a.startswith("-")), "")
    with _signals_interrupt() as received:
        try:
            status = _main(argv)
            if not received:
                return status
            stop = Interrupted(received[0])
        except BaseException as exc:
            stop = _interruption(exc)
            if stop is None and received:
                stop = Interrupted(received[0])
            if stop is None:
                raise
        signum, note = stop.signum, stop.note or "nothing written"
        del stop        # and with it the traceback: the stopped worker pool can be freed now,
        import gc       # releasing its semaphores (else the resource tracker warns of leaks)

        gc.collect()
        name = signal.Signals(signum).name
        print(f"dgmp {command}: interrupted by {name}; {note}".replace("dgmp :", "dgmp:"),
              file=sys.stderr)
        return 128 + signum


def _main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run its command; return the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:          # --help, --version, or a bad argument (exit 2, named)
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_BAD_INPUT
    with _warnings_to_stderr(args.command):
        try:
            return args.func(args)
        except ValueError as exc:
            print(f"dgmp {args.command}: error: {_one_line(exc)}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            print(f"dgmp {args.command}: error: {where}{exc.strerror or _one_line(exc)}",
                  file=sys.stderr)
            return EXIT_BAD_INPUT
        except Exception as exc:
            if _interruption(exc) is not None or os.environ.get("DGMP_DEBUG"):
                raise  # an interruption (numba's SystemError chained to it) is main's to report
            print(f"dgmp {args.command}: internal error: {type(exc).__name__}: {_one_line(exc)} "
                  "(run with DGMP_DEBUG=1 for the traceback)", file=sys.stderr)
            return EXIT_FAILED


def _one_line(exc: BaseException) -> str:
    """The message of an exception on one line, at most 500 characters."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 500 else text[:497] + "..."
