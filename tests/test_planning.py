"""Tests of the execution-phase glue (dgmp.planning): the robot's planning problem, planning in
the sugar scene with and without the jar, timed trajectories and plan files (Sec. 3.2)."""

import pickle

import numpy as np
import pytest

import planning_fixtures as pf
from dgmp import planning
from dgmp.problem import Plan, convergence_stop, guide_components, has_converged, trajectory_cost
from dgmp.world import robot, tasks
from dgmp.world.collision import Checker
from dgmp.world.scene import Obstacle, Pose
from dgmp.world.sim import World

T = 200


@pytest.fixture(scope="module")
def model():
    return pf.hand_model(pf.carry_path(T))


@pytest.fixture(scope="module")
def jar_problem(model):
    return planning.build_problem(model, pf.jar_scene())


@pytest.fixture(scope="module")
def jar_plan(jar_problem):
    return planning.plan_problem(jar_problem, "mcrrm", samples=600, seed=0)


def slot_plan(q, t):
    """A bare solved Plan with executed configurations q and slots t."""
    q = np.asarray(q, dtype=float)
    return Plan(q=q, t=np.asarray(t), cost=1.0, status="solved", history=[], samples=0,
                seconds=0.0, method="test", nodes=q, edges=np.zeros((0, 2), int),
                component=np.full(len(q), -1), sample_points=np.zeros((0, q.shape[1])))


# --- the planning problem ------------------------------------------------------------------

def test_fixture_path_is_free_and_the_jar_blocks_its_middle(model):
    """The hand-built carry is free in the nominal scene; the jar cuts it, start and goal free."""
    path = pf.carry_path(T)
    assert not Checker(tasks.nominal_scene("sugar"), "spoon").in_collision(path).any()
    hit = Checker(pf.jar_scene(), "spoon").in_collision(path)
    assert hit[T // 2] and not hit[0] and not hit[-1]
    H = model.cost(tasks.nominal_scene("sugar"))
    assert np.allclose(H(path, np.arange(T)), 0.0, atol=1e-9)


def test_build_problem_fields(model, jar_problem):
    """Guide = argmin H per slot, guide_cov = the model's joint covariances, cost = H + floor."""
    p = jar_problem
    assert np.allclose(p.guide, pf.carry_path(T), atol=1e-6)  # H = 0 there: the minimiser
    assert np.allclose(p.guide_cov, model.joint_cov)
    assert np.array_equal(p.lower, robot.LOWER) and np.array_equal(p.upper, robot.UPPER)
    rng = np.random.default_rng(0)
    Q = p.guide[rng.integers(0, T, 50)] + rng.normal(0, 0.05, (50, 6))
    t = rng.integers(0, T, 50)
    H = model.cost(pf.jar_scene())
    assert np.allclose(p.cost(Q, t), H(Q, t) + planning.COST_FLOOR)
    assert np.all(p.cost(p.guide, np.arange(T)) >= planning.COST_FLOOR)
    assert len(set(guide_components(p)) - {-1}) == 2


def test_problem_pickles(jar_problem):
    """The robot's planning problem survives pickle (no lambdas) and answers the same."""
    again = pickle.loads(pickle.dumps(jar_problem))
    rng = np.random.default_rng(1)
    Q = jar_problem.guide[rng.integers(0, T, 200)] + rng.normal(0, 0.1, (200, 6))
    t = rng.integers(0, T, 200)
    assert np.array_equal(again.in_collision(Q), jar_problem.in_collision(Q))
    assert np.array_equal(again.cost(Q, t), jar_problem.cost(Q, t))
    A, B = Q[:100], Q[100:]
    assert np.array_equal(again.edge_free(A, B), jar_problem.edge_free(A, B))


def test_scene_lacking_a_model_landmark_is_refused(model):
    """A scene without the cup (a landmark of the model) raises ValueError naming it."""
    sc = tasks.nominal_scene("sugar")
    lacking = type(sc)(sc.task, {k: v for k, v in sc.landmarks.items() if k != "cup"},
                       sc.obstacles, sc.table)
    with pytest.raises(ValueError, match="cup"):
        planning.build_problem(model, lacking)
    with pytest.raises(ValueError, match="cup"):
        planning.plan(model, lacking, samples=10)


def test_checker_for_another_tool_is_refused(model):
    """A checker built for the towel cannot plan the spoon model."""
    sc = tasks.nominal_scene("sugar")
    with pytest.raises(ValueError, match="checker"):
        planning.build_problem(model, sc, Checker(sc, "towel"))


def test_start_or_goal_in_collision_is_refused(model):
    """A ball at the spoon tip of the start (or goal) raises ValueError naming which."""
    path = pf.carry_path(T)
    tips = robot.tool_points(path[[0, -1]], "spoon")[:, 1]
    for tip, which in zip(tips, ("start", "goal")):
        ball = Obstacle("sphere", Pose(tip), {"radius": 0.015}, "ball")
        scene = tasks.nominal_scene("sugar").with_obstacles(ball)
        for method in ("mcrrm", "prm", "rrt", "rrt-connect"):
            with pytest.raises(ValueError, match=which):
                planning.plan(model, scene, method, samples=10)


def test_unknown_method_and_option_are_refused(jar_problem):
    """plan_problem names an unknown method or an option the method does not have."""
    with pytest.raises(ValueError, match="method"):
        planning.plan_problem(jar_problem, "rrt*")
    with pytest.raises(ValueError, match="cov_scale"):
        planning.plan_problem(jar_problem, "prm", samples=10, cov_scale=2.0)


# --- planning ------------------------------------------------------------------------------

def test_no_obstacle_returns_the_guiding_path_at_once(model):
    """In the nominal scene MC-RRM returns the guiding path after 0 samples, cost (T-1)·floor."""
    plan = planning.plan(model, tasks.nominal_scene("sugar"), samples=100_000)
    assert plan.status == "solved" and plan.samples == 0
    assert np.allclose(plan.q, pf.carry_path(T), atol=1e-6)
    assert plan.cost == pytest.approx((T - 1) * planning.COST_FLOOR, rel=1e-6)
    assert plan.seconds < 60  # "almost at once": no sampling happened (the time is reported)


def test_jar_plan_is_collision_free_under_pybullet(model, jar_problem, jar_plan):
    """Around the jar the executed trajectory never touches anything in PyBullet; the guide does."""
    assert jar_plan.status == "solved"
    t, q = planning.timed_trajectory(jar_plan, model.dt)
    assert np.allclose(q[0], jar_problem.guide[0]) and np.allclose(q[-1], jar_problem.guide[-1])
    assert np.abs(np.diff(q, axis=0)).max() <= planning.MAX_JOINT_SPEED * model.dt + 1e-12
    with World(pf.jar_scene(), "spoon") as world:
        assert world.in_collision(jar_problem.guide).any()  # negative control
        assert not world.in_collision(q).any()


def test_jar_plan_anytime_cost_never_increases(jar_problem, jar_plan):
    """The anytime history never increases and ends at the plan's cost, its trajectory cost."""
    s, c, sec = map(np.array, zip(*jar_plan.history))
    assert len(s) >= 2 and np.all(np.diff(s) > 0) and np.all(np.diff(c) <= 0)
    assert c[-1] == jar_plan.cost and np.all(np.diff(sec) >= 0)
    assert jar_plan.cost == pytest.approx(trajectory_cost(jar_problem, jar_plan.q, jar_plan.t),
                                          rel=1e-9)
    assert jar_plan.cost > (T - 1) * planning.COST_FLOOR  # the detour costs more than the guide


def test_lazy_and_eager_agree_on_the_robot(jar_problem, jar_plan):
    """Lazy and eager edge validation give the same anytime costs on the robot (seed 0)."""
    eager = planning.plan_problem(jar_problem, "mcrrm", samples=600, seed=0, lazy=False)
    assert [h[:2] for h in eager.history] == [h[:2] for h in jar_plan.history]
    assert jar_plan.stats.segments_checked < eager.stats.segments_checked / 3


@pytest.mark.parametrize("method", ["prm", "rrt", "rrt-connect"])
def test_baseline_plans_are_collision_free_under_pybullet(model, jar_problem, method):
    """PRM (lazy), RRT and RRT-Connect plans around the jar are free in PyBullet when executed."""
    plan = planning.plan_problem(jar_problem, method, samples=600, seed=0)
    assert plan.status == "solved"
    t, q = planning.timed_trajectory(plan, model.dt)
    with World(pf.jar_scene(), "spoon") as world:
        assert not world.in_collision(q).any()


def test_figure5_mcrrm_below_prm_on_the_robot(jar_problem, jar_plan):
    """At equal samples (600, seed 0) MC-RRM's cost is far below PRM's around the jar."""
    prm = planning.plan_problem(jar_problem, "prm", samples=600, seed=0)
    assert prm.status == "solved" and jar_plan.cost < prm.cost / 5


def test_no_solution_within_budget(model):
    """With a budget too small to get around the jar every sampling method reports no_solution."""
    for method, samples in (("mcrrm", 0), ("prm", 0), ("rrt", 0), ("rrt-connect", 0)):
        plan = planning.plan(model, pf.jar_scene(), method, samples=samples, seed=0)
        assert plan.status == "no_solution" and plan.cost == np.inf and len(plan.q) == 0
        with pytest.raises(ValueError, match="no_solution"):
            planning.timed_trajectory(plan, model.dt)


def test_mean_method_is_the_guide(model):
    """method='mean' executes the guiding path as it is, even through the jar."""
    plan = planning.plan(model, pf.jar_scene(), "mean")
    assert plan.status == "solved" and np.allclose(plan.q, pf.carry_path(T), atol=1e-6)
    assert np.array_equal(plan.t, np.arange(T))


def test_anytime_figures(jar_plan):
    """anytime_figures reads first solution, costs at sample marks and speed off the history."""
    f = planning.anytime_figures(jar_plan, marks=(100, 600, 1000))
    s, c, sec = map(np.array, zip(*jar_plan.history))
    assert f["first_solution_samples"] == s[0] and f["first_solution_s"] == sec[0]
    assert f["cost_100"] == c[s <= 100][-1] and f["cost_600"] == jar_plan.cost
    assert f["seconds_600"] == sec[-1] and f["cost_1k"] is None  # the run stopped at 600
    assert f["samples_per_s"] == pytest.approx(600 / jar_plan.seconds)
    assert f["converged_s"] <= sec[-1] and c[sec == f["converged_s"]][0] <= 1.01 * c[-1]


# --- timed trajectories --------------------------------------------------------------------

def test_timed_trajectory_known_answer():
    """Slots set the pace, a level step takes one dt, a fast step is stretched to the limit."""
    q = np.zeros((4, 6))
    q[1, 0] = 0.01   # slot 0 -> 2: two periods
    q[2, 0] = 0.02   # level step (slot 2 -> 2): one period
    q[3, 0] = 0.32   # slot 2 -> 3 but 0.3 rad: at 2 rad/s and dt 0.05, three periods
    t, out = planning.timed_trajectory(slot_plan(q, [0, 2, 2, 3]), dt=0.05, max_speed=2.0)
    assert np.allclose(t, 0.05 * np.arange(7))
    assert np.allclose(out[:, 0], [0.0, 0.005, 0.01, 0.02, 0.12, 0.22, 0.32])
    assert np.all(out[:, 1:] == 0)


def test_timed_trajectory_properties(jar_plan):
    """The timed trajectory passes through every planned configuration, at most v_max·dt apart."""
    dt = 0.02
    t, q = planning.timed_trajectory(jar_plan, dt, max_speed=1.0)
    assert np.allclose(np.diff(t), dt)
    assert np.abs(np.diff(q, axis=0)).max() <= 1.0 * dt + 1e-12
    d = np.abs(q[:, None, :] - jar_plan.q[None, :, :]).max(axis=2)
    assert np.all(d.min(axis=0) == 0)  # every plan point appears exactly
    assert len(q) >= jar_plan.t[-1] + 1  # no faster than the demonstrated pace


def test_timed_trajectory_refuses_bad_input(jar_plan):
    """Bad dt, bad speed or decreasing slots raise ValueError naming them."""
    with pytest.raises(ValueError, match="dt"):
        planning.timed_trajectory(jar_plan, 0.0)
    with pytest.raises(ValueError, match="max_speed"):
        planning.timed_trajectory(jar_plan, 0.02, max_speed=-1.0)
    with pytest.raises(ValueError, match="slots decrease"):
        planning.timed_trajectory(slot_plan(np.zeros((3, 6)), [0, 2, 1]), 0.02)


# --- plan files ----------------------------------------------------------------------------

def test_plan_csv_round_trip(tmp_path, model, jar_plan):
    """write_plan_csv then read_plan_csv gives the trajectory back (9 decimals), no temp files."""
    t, q = planning.timed_trajectory(jar_plan, model.dt)
    path = planning.write_plan_csv(tmp_path / "sub" / "plan.csv", t, q)
    assert path.read_text().splitlines()[0] == "t," + ",".join(robot.JOINT_NAMES)
    t2, q2 = planning.read_plan_csv(path)
    assert np.allclose(t2, t, atol=5e-7) and np.allclose(q2, q, atol=5e-10)
    assert [p.name for p in path.parent.iterdir()] == ["plan.csv"]


def _csv(rows):
    return "\n".join(",".join(str(v) for v in r) for r in rows) + "\n"


HEADER = ["t", *robot.JOINT_NAMES]
GOOD = [[0.0, 0.1, 0.2, 0.0, 0.3, 0.5, 0.0], [0.05, 0.1, 0.2, 0.0, 0.3, 0.5, 0.1]]


@pytest.mark.parametrize("rows, message", [
    ([], "empty file"),
    ([["time", *robot.JOINT_NAMES], *GOOD], "row 1, column 1"),
    ([["t", *robot.JOINT_NAMES[:-1]], *[r[:-1] for r in GOOD]], "missing"),
    ([[*HEADER, "LWristYaw"], *[r + [0.0] for r in GOOD]], "unknown"),
    ([HEADER, GOOD[0], GOOD[1][:-1]], "row 3 has 6 fields"),
    ([HEADER, GOOD[0], [0.05, "x", 0.2, 0.0, 0.3, 0.5, 0.1]], "row 3, column .*not a number"),
    ([HEADER, GOOD[0], [0.05, 0.1, "nan", 0.0, 0.3, 0.5, 0.1]], "row 3, column .* not a finite"),
    ([HEADER, GOOD[0], [0.0, *GOOD[1][1:]]], "row 3, column 't'.*does not increase"),
    ([HEADER, GOOD[0], [0.05, 0.1, 0.2, 0.0, 0.3, 3.0, 0.1]], "row 3, column .* joint limits"),
    ([HEADER, GOOD[0]], "at least 2"),
])
def test_read_plan_csv_refuses_bad_files(tmp_path, rows, message):
    """Malformed plan files raise ValueError naming the file, the row and the column."""
    path = tmp_path / "bad.csv"
    path.write_text(_csv(rows) if rows else "")
    with pytest.raises(ValueError, match=message) as err:
        planning.read_plan_csv(path)
    assert "bad.csv" in str(err.value)


def test_read_plan_csv_missing_file(tmp_path):
    """A missing plan file raises ValueError naming it."""
    with pytest.raises(ValueError, match="nothere.csv"):
        planning.read_plan_csv(tmp_path / "nothere.csv")


def test_write_plan_csv_refuses_bad_arrays(tmp_path):
    """Mis-shaped or non-increasing arrays are refused and nothing is written."""
    with pytest.raises(ValueError, match="q: expected shape"):
        planning.write_plan_csv(tmp_path / "p.csv", np.zeros(2), np.zeros((2, 5)))
    with pytest.raises(ValueError, match="increase"):
        planning.write_plan_csv(tmp_path / "p.csv", np.zeros(2), np.zeros((2, 6)))
    assert not any(tmp_path.iterdir())


# --- the default stopping rule -------------------------------------------------------------

@pytest.fixture(scope="module")
def full_2k(jar_problem):
    """MC-RRM around the jar for 2000 samples without early stop (seed 1: converges at 1250
    with a 400-sample window)."""
    return planning.plan_problem(jar_problem, "mcrrm", samples=2000, seed=1, converge_window=None)


def test_stopping_rule_stops_where_the_full_run_says(jar_problem, full_2k):
    """An early-stopped run ends exactly where convergence_stop reads it off the full run's history."""
    stopped = planning.plan_problem(jar_problem, "mcrrm", samples=2000, seed=1,
                                    converge_window=400, converge_rtol=0.01)
    stop = convergence_stop(full_2k.history, 400, 0.01)
    assert full_2k.samples == 2000 and stop is not None and stop[0] < 2000  # it converges here
    assert stopped.samples == stop[0] and stopped.cost == stop[1]
    n = len(stopped.history)
    assert [h[:2] for h in stopped.history] == [h[:2] for h in full_2k.history[:n]]
    old = [c for s, c, _ in full_2k.history if s <= stop[0] - 400][-1]
    assert old - stop[1] <= 0.01 * stop[1]  # the rule held at the stop ...
    assert not any(has_converged(full_2k.history[:i + 1], 400, 0.01) for i in range(n - 1))


def test_plan_problem_applies_the_default_rule(jar_problem, full_2k, monkeypatch):
    """plan_problem uses CONVERGE_WINDOW/RTOL for MC-RRM unless told otherwise (None: whole budget)."""
    monkeypatch.setattr(planning.pipeline, "CONVERGE_WINDOW", 400)   # read by plan_problem
    default = planning.plan_problem(jar_problem, "mcrrm", samples=2000, seed=1)
    stop = convergence_stop(full_2k.history, 400, planning.CONVERGE_RTOL)
    assert (default.samples, default.cost) == stop[:2] and default.samples < 2000
    whole = planning.plan_problem(jar_problem, "mcrrm", samples=1300, seed=1, converge_window=None)
    assert whole.samples == 1300


def test_has_converged_known_answers():
    """has_converged compares the best cost one window back with the current best, relative to it."""
    h = [(100, 10.0, 0.1), (200, 9.0, 0.2), (1200, 8.95, 1.0)]
    assert has_converged(h, 1000, 0.01)            # 9.0 - 8.95 <= 0.0895
    assert not has_converged(h, 1000, 0.001)
    assert not has_converged(h, 1101, 0.5)          # nothing a window back yet
    assert not has_converged([], 10, 1.0)
    assert convergence_stop(h, 1000, 0.01) == (1200, 8.95, 1.0)
    assert convergence_stop(h, 1000, 0.001) is None


# --- benchmark figures ---------------------------------------------------------------------

def test_anytime_benchmark_figures(model):
    """anytime_benchmark runs each method on each scene for the whole budget and reports the issue's keys."""
    scenes = {"none": tasks.nominal_scene("sugar"), "jar": pf.jar_scene()}
    out = planning.anytime_benchmark(model, scenes, ("mcrrm", "prm"), samples=1000, seed=0,
                                     window=300, rtol=0.05)
    keys = {"first_solution_s", "converged_s", "samples_per_s", "cost_1k", "cost_10k",
            "cost_100k", "stop_samples", "stop_cost", "build_s", "guide_components"}
    for scene in scenes:
        for method in ("mcrrm", "prm"):
            assert keys <= set(out[scene][method])
    free, jar = out["none"]["mcrrm"], out["jar"]["mcrrm"]
    assert free["samples"] == 0 and free["cost_1k"] == free["cost_100k"] == free["cost"]
    assert free["stop_samples"] == 0 and free["guide_components"] == 1
    assert jar["samples"] == 1000 and jar["cost_1k"] == jar["cost"] and jar["cost_10k"] is None
    assert jar["guide_components"] == 2
    assert out["jar"]["prm"]["samples"] == 1000  # PRM also ran the whole budget
    if jar["stop_samples"] is not None:
        assert jar["stop_cost"] >= jar["cost"] and jar["stop_samples"] <= 1000


def test_bench_plan_json(capsys, tmp_path, monkeypatch):
    """python -m dgmp.study.bench plan --samples N --json prints one JSON object with the issue's keys
    (here without demonstrations: the stand-in model, labelled so)."""
    import json

    from dgmp.study import bench

    monkeypatch.setattr(bench, "SUGAR_DEMOS", tmp_path)  # empty: no demonstrations
    assert bench.main(["plan", "--samples", "200", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["benchmark"] == "plan" and result["samples"] == 200
    assert result["model"].startswith("STAND-IN")
    for scene in ("none", "jar", "canister"):
        for method in ("mcrrm", "mcrrm-repair", "prm"):
            fig = result["results"][scene][method]
            for key in ("first_solution_s", "converged_s", "samples_per_s", "cost_1k",
                        "cost_10k", "cost_100k"):
                assert key in fig


def test_bench_judge_reads_an_experiments_plans_and_compares_the_contact_checks(tmp_path, capsys):
    """bench judge --plans DIR --cases FILE judges the plans an experiment saved (a validation
    plan saved as <case>-<method>.npz of a one-case file): both contact checks agree; a plan of
    no case, --plans without --cases, or --plans with another benchmark is refused."""
    import json

    from dgmp.judging import sugar
    from dgmp.study import bench
    from dgmp.world import tasks

    run = sugar.validation_plans()[0]
    cases = tmp_path / "cases.json"
    tasks.write_cases(cases, [("c", run["scene"])])
    (tmp_path / "plans").mkdir()
    np.savez_compressed(tmp_path / "plans" / "c-mean.npz", t=run["t"], q=run["q"])
    assert bench.main(["judge", "--plans", str(tmp_path / "plans"), "--cases", str(cases),
                       "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["plans"] == 1 and result["reports_equal"] == 1
    assert list(result["per_plan"]) == ["c-mean"]
    assert bench.main(["judge", "--plans", str(tmp_path / "plans")]) == 2
    (tmp_path / "plans" / "elsewhere-mean.npz").write_bytes(b"")
    assert bench.main(["judge", "--plans", str(tmp_path / "plans"), "--cases", str(cases)]) == 2
    assert "elsewhere-mean.npz" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        bench.main(["plan", "--plans", str(tmp_path / "plans")])


# --- Figure 5 and the chapter-4 figures ----------------------------------------------------

def test_best_cost_curve_known_answer():
    """best_cost_curve is the step function of the history: nan before the first solution and after the end."""
    from dgmp.study.plots import best_cost_curve

    h = [(100, 5.0, 0.1), (300, 4.0, 0.3)]
    got = best_cost_curve(h, np.array([50, 100, 200, 300, 400]))
    assert np.isnan(got[0]) and np.isnan(got[-1]) and list(got[1:4]) == [5.0, 5.0, 4.0]


def test_figure5_draws_every_method_on_log_axes(jar_plan):
    """figure5 draws one labelled curve per method on log-log axes and refuses an empty method."""
    from matplotlib.figure import Figure

    from dgmp.study.plots import figure5

    other = [(s, 3 * c, sec) for s, c, sec in jar_plan.history]
    fig = figure5({"MC-RRM": [jar_plan.history, jar_plan.history], "PRM": [other]})
    ax = fig.axes[0]
    assert isinstance(fig, Figure) and ax.get_xscale() == ax.get_yscale() == "log"
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert len(labels) == 2 and labels[0].startswith("MC-RRM") and labels[1].startswith("PRM")
    with pytest.raises(ValueError, match="histories"):
        figure5({"PRM": []})


def test_guide_figures(model):
    """The chapter-4 figures draw the guide against the mean; a guide of the wrong shape is refused."""
    from dgmp.study import plots

    guide = pf.carry_path(T)
    hit = Checker(pf.jar_scene(), "spoon").in_collision(guide)
    assert len(plots.guide_joints_figure(model, guide, hit).axes) == 6
    assert len(plots.guide_task_figure(model, pf.jar_scene(), guide, hit).axes) == 2
    with pytest.raises(ValueError, match="guide"):
        plots.guide_joints_figure(model, guide[:10])


# --- the cost bound used for pruning -------------------------------------------------------

def test_joint_term_bound_is_the_joint_term_of_h(model, jar_problem):
    """cost_bound = joint term of H + floor (model.terms column 0), never above the cost."""
    rng = np.random.default_rng(5)
    Q = jar_problem.guide[rng.integers(0, T, 300)] + rng.normal(0, 0.2, (300, 6))
    t = rng.integers(0, T, 300)
    terms = model.cost(pf.jar_scene()).terms(Q, t)
    bound = jar_problem.cost_bound(Q, t)
    assert np.allclose(bound, terms[:, 0] + planning.COST_FLOOR, rtol=1e-12)
    assert np.all(bound <= jar_problem.cost(Q, t)) and np.any(terms[:, 1:].sum(1) > 1)


def test_pruning_keeps_the_robot_history(jar_problem, jar_plan):
    """Without the cost bound (no pruning) MC-RRM around the jar has the same anytime costs."""
    from dataclasses import replace

    unbounded = planning.plan_problem(replace(jar_problem, cost_bound=None), "mcrrm",
                                      samples=600, seed=0)
    assert [h[:2] for h in unbounded.history] == [h[:2] for h in jar_plan.history]
    assert unbounded.stats.edges_pruned == 0
    assert unbounded.stats.edges_added == jar_plan.stats.edges_added + jar_plan.stats.edges_pruned


def test_joint_term_bound_edge_sum_is_the_sum_over_the_edge_terms(jar_problem):
    """The closed-form edge sum equals the bound summed over mcrrm's interpolation points."""
    from dgmp.problem import edge_terms as _edge_terms

    rng = np.random.default_rng(6)
    n = 4000
    t1 = rng.integers(0, T - 1, n)
    t2 = np.minimum(t1 + rng.integers(1, T, n), T - 1)
    X1 = jar_problem.guide[t1] + rng.normal(0, 0.05, (n, 6))
    X2 = jar_problem.guide[t2] + rng.normal(0, 0.05, (n, 6))
    P, tt, offsets = _edge_terms(X1, X2, t1, t2)
    pointwise = np.add.reduceat(jar_problem.cost_bound(P, tt), offsets)
    closed = jar_problem.cost_bound.edge_sum(X1, X2, t1, t2)
    long = t2 - t1 > 16
    assert long.sum() > 1000
    np.testing.assert_allclose(closed[long], pointwise[long], rtol=1e-8)
    np.testing.assert_allclose(closed, pointwise, rtol=1e-6)
    numpy_steps = jar_problem.cost_bound.edge_sum_numpy(X1, X2, t1, t2)
    np.testing.assert_allclose(closed, numpy_steps, rtol=1e-10)   # compiled = NumPy steps


def test_closed_form_pruning_prunes_what_the_pointwise_bound_prunes(jar_problem, jar_plan):
    """MC-RRM with the bound summed term by term (no edge_sum) prunes the same edges."""
    from dataclasses import replace

    bound = jar_problem.cost_bound
    pointwise = planning.plan_problem(replace(jar_problem, cost_bound=lambda Q, t: bound(Q, t)),
                                      "mcrrm", samples=600, seed=0)
    assert [h[:2] for h in pointwise.history] == [h[:2] for h in jar_plan.history]
    assert jar_plan.stats.edges_pruned > 0
    assert pointwise.stats.edges_pruned == jar_plan.stats.edges_pruned


def test_stop_threshold_is_the_guide_cost_plus_D_per_slot(model, jar_problem):
    """stop_threshold = Σ_{t>=1} H(guide_t, t) + (T - 1) · D, D the model's feature dimension."""
    from dgmp.problem import trajectory_cost

    guide_cost = trajectory_cost(jar_problem, jar_problem.guide, np.arange(T))
    D = model.mean.shape[1]
    assert planning.stop_threshold(jar_problem) == pytest.approx(guide_cost + (T - 1) * D)
    assert planning.stop_threshold(jar_problem, excess=2.0) == pytest.approx(guide_cost + (T - 1) * 2)
    with pytest.raises(ValueError, match="excess"):
        planning.stop_threshold(jar_problem, excess=0.0)


def test_stopping_rule_never_stops_a_plan_above_the_threshold(jar_problem, full_2k):
    """With converge_below under every cost reached, the window rule never stops: whole budget."""
    assert convergence_stop(full_2k.history, 400, 0.01) is not None          # it would stop ...
    below = 0.5 * min(c for _, c, _ in full_2k.history)
    assert convergence_stop(full_2k.history, 400, 0.01, below=below) is None  # ... but not here
    run = planning.plan_problem(jar_problem, "mcrrm", samples=2000, seed=1, converge_window=400,
                                converge_rtol=0.01, converge_below=below)
    assert run.samples == 2000 and run.cost == full_2k.cost


def test_convergence_stop_with_a_threshold_known_answer():
    """Only entries at or under the threshold may stop; the window is still required."""
    h = [(4000, 3e6, 1.0), (14000, 3e6, 2.0), (16000, 45e3, 3.0), (31000, 20e3, 4.0),
         (42000, 19.9e3, 5.0)]
    assert convergence_stop(h, 10_000, 0.01) == (14000, 3e6, 2.0)           # the plateau
    assert convergence_stop(h, 10_000, 0.01, below=25e3) == (42000, 19.9e3, 5.0)
    assert convergence_stop(h, 10_000, 0.01, below=19e3) is None


def test_tool_acceleration_limit_holds_and_only_slows_down(jar_plan, model):
    """With a tool the timing keeps every sample, is never faster, and caps the tool's acceleration."""
    dt = model.dt
    t0, q0 = planning.timed_trajectory(jar_plan, dt)
    t, q = planning.timed_trajectory(jar_plan, dt, tool="spoon", max_accel=0.5)
    assert np.array_equal(q, q0) and t[0] == 0.0
    assert np.all(np.diff(t) >= dt * (1 - 1e-12))                      # never faster
    P = robot.tool_points(q, "spoon").reshape(len(q), -1)
    u = np.diff(P, axis=0) / np.diff(t)[:, None]
    u = np.vstack([np.zeros((1, u.shape[1])), u, np.zeros((1, u.shape[1]))]).reshape(-1, 2, 3)
    tau = np.diff(t)
    span = 0.5 * (np.concatenate([[0.0], tau]) + np.concatenate([tau, [0.0]]))
    accel = np.linalg.norm(np.diff(u, axis=0), axis=2).max(axis=1) / span
    assert accel.max() <= 0.5 * (1 + 1e-6)
    loose_t, _ = planning.timed_trajectory(jar_plan, dt, tool="spoon", max_accel=50.0)
    assert t[-1] > loose_t[-1] >= t0[-1]                                # a lower limit is slower


def test_limit_tool_acceleration_known_answer():
    """A tool point crossing d in two equal steps from rest to rest needs 2 sqrt(d / a) seconds."""
    q = np.tile(robot.REST_Q, (3, 1))
    q[:, 0] += [0.0, 0.05, 0.1]                      # hip pitch: the points move on an arc
    P = robot.tool_points(q, "spoon")
    tau = planning.limit_tool_acceleration(q, np.full(2, 1e-3), "spoon", max_accel=1.0)
    step = np.linalg.norm(np.diff(P, axis=0), axis=2).max(axis=1)    # per step, the faster point
    # rest -> u over tau/2, u -> u' at the middle sample, u' -> rest: the binding ends give
    # |u| = a tau / 2, i.e. tau = sqrt(2 d / a) for each step of length d
    assert np.allclose(tau, np.sqrt(2 * step / 1.0), rtol=1e-3)
    with pytest.raises(ValueError, match="max_accel"):
        planning.limit_tool_acceleration(q, np.full(2, 0.1), "spoon", max_accel=0.0)


@pytest.mark.parametrize("method, lazy", [("mcrrm", True), ("mcrrm", False), ("prm", True)])
def test_edges_between_nodes_skip_their_known_free_ends_with_the_same_plan(jar_problem, method, lazy):
    """The planners check edges between roadmap nodes with CheckerEdges.interior (end points
    known free); a problem whose edge_free has no such method (every end point checked again)
    gives the same roadmap, history and path."""
    import dataclasses
    full = jar_problem.edge_free
    plain = dataclasses.replace(jar_problem, edge_free=lambda A, B: full(A, B))
    assert hasattr(full, "interior") and not hasattr(plain.edge_free, "interior")
    a, b = (planning.plan_problem(p, method, samples=1500, seed=3, lazy=lazy) for p in (jar_problem, plain))
    assert a.solved and a.cost == b.cost and np.array_equal(a.q, b.q)
    assert np.array_equal(a.nodes, b.nodes) and np.array_equal(a.edges, b.edges)
    assert [h[:2] for h in a.history] == [h[:2] for h in b.history]
