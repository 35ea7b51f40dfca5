"""Tests of the experiment machinery: test-case sets (dgmp.world.tasks), the runner and its results
table (dgmp.study.experiment), and the `dgmp evaluate` / `dgmp experiment` commands."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import planning_fixtures as pf
from dgmp import planning
from dgmp.judging import evaluate as ev
from dgmp.study import executor
from dgmp.study import experiment as ex
from dgmp.world import robot, tasks
from dgmp.world.scene import BOWL, CUP, Obstacle, Pose, to_json

REPO = Path(__file__).resolve().parent.parent
CASES = REPO / "data" / "cases"
DEMOS = REPO / "data" / "demos" / "sugar"
T = 200


@pytest.fixture(scope="module")
def model():
    """The hand-built carry model of the planning tests (no demonstrations needed)."""
    return pf.hand_model(pf.carry_path(T))


def start_blocked_scene(model):
    """The nominal scene with a ball where the guiding path's spoon starts."""
    start = planning.build_problem(model, tasks.nominal_scene("sugar")).guide[0]
    tip = robot.tool_points(start, "spoon")[0, 1]
    return tasks.nominal_scene("sugar").with_obstacles(
        Obstacle("sphere", Pose(tip), {"radius": 0.02}, "ball"))


def dgmp_cli(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "dgmp", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd)


# --- test cases ------------------------------------------------------------------------------

def test_sugar_cases_follow_the_papers_protocol():
    """27 cases: bowl within 2 in of nominal, obstacle within 1.25 in of its spot, presets alternate."""
    cases = tasks.sugar_cases()
    assert len(cases) == 27 and len({cid for cid, _ in cases}) == 27
    bowl_off, ob_off = [], []
    for i, (cid, sc) in enumerate(cases):
        (ob,) = sc.obstacles
        assert ob.name == ("jar", "canister")[i % 2]
        assert ob.size == tasks.OBSTACLE_PRESETS[ob.name]["size"]
        assert ob.pose.position[2] == pytest.approx(sc.table.height + ob.size["height"] / 2)
        assert sc.landmarks["cup"] == tasks.NOMINAL_CUP
        bowl_off.append(np.hypot(*(sc.landmarks["bowl"].position - tasks.NOMINAL_BOWL.position)[:2]))
        ob_off.append(np.hypot(*(ob.pose.position[:2] - tasks.SUGAR_BLOCKING_SPOTS[ob.name])))
        assert tasks.layout_problem(sc) == ""
    assert max(bowl_off) <= 0.1016 / 2 + 1e-4 and max(ob_off) <= 0.0635 / 2 + 1e-4
    assert max(bowl_off) > 0.5 * 0.1016 / 2                     # the range is actually used
    again = tasks.sugar_cases()
    assert [to_json(s) for _, s in again] == [to_json(s) for _, s in cases]   # seeded
    other = tasks.sugar_cases(seed=tasks.SUGAR_CASE_SEED + 1)
    assert [to_json(s) for _, s in other] != [to_json(s) for _, s in cases]


def test_case_generator_is_a_function_of_its_parameters():
    """Counts, ranges and presets are parameters; zero ranges put everything at its spot."""
    cases = tasks.sugar_cases(n=4, bowl_range=0.0, obstacle_range=0.0, presets=("canister",))
    assert [cid for cid, _ in cases] == ["sugar-0", "sugar-1", "sugar-2", "sugar-3"]
    for _, sc in cases:
        assert sc.landmarks["bowl"] == tasks.NOMINAL_BOWL
        assert np.allclose(sc.obstacles[0].pose.position[:2], tasks.SUGAR_BLOCKING_SPOTS["canister"])
    with pytest.raises(ValueError, match="presets"):
        tasks.sugar_cases(presets=("teapot",))
    with pytest.raises(ValueError, match="no valid layout"):   # a jar cannot sit in the bowl
        tasks.sugar_cases(n=1, spots={"jar": tuple(tasks.NOMINAL_BOWL.position[:2])},
                          presets=("jar",), obstacle_range=0.0)


def test_layout_problem_finds_overlaps_and_objects_off_the_table():
    """Overlapping bowl/cup/obstacle discs and objects past the table's edge are named."""
    sc = tasks.nominal_scene("sugar")
    assert tasks.layout_problem(sc) == ""
    bowl = sc.landmarks["bowl"].position
    touching = bowl[:2] + [BOWL.radius + 0.045 + 0.005, 0.0]     # jar 5 mm from the rim < gap
    assert tasks.layout_problem(sc.with_obstacles(tasks.obstacle("jar", touching))) == "bowl overlaps jar"
    clear = bowl[:2] + [BOWL.radius + 0.045 + 0.015, 0.0]
    assert tasks.layout_problem(sc.with_obstacles(tasks.obstacle("jar", clear))) == ""
    edge = sc.with_landmark("cup", Pose([sc.table.x_range[1] - CUP.radius, 0.1, 0.24]))
    assert tasks.layout_problem(edge) == "cup is not on the table"
    lamp = Obstacle("sphere", Pose(bowl + [0, 0, 0.2]), {"radius": 0.03}, "lamp")
    assert tasks.layout_problem(sc.with_obstacles(lamp)) == ""  # above the table: not a footprint


def test_committed_case_set_regenerates_byte_for_byte(tmp_path):
    """data/cases/sugar.json is exactly what sugar_cases() with the default seed writes."""
    out = tasks.write_cases(tmp_path / "sugar.json", tasks.sugar_cases())
    assert out.read_bytes() == (CASES / "sugar.json").read_bytes()


def test_heldout_case_set_regenerates_byte_for_byte(tmp_path):
    """data/cases/sugar-heldout.json is sugar_cases() with SUGAR_HELDOUT_SEED and ids 'heldout-NN'."""
    cases = tasks.sugar_cases(seed=tasks.SUGAR_HELDOUT_SEED, prefix="heldout")
    out = tasks.write_cases(tmp_path / "sugar-heldout.json", cases)
    assert out.read_bytes() == (CASES / "sugar-heldout.json").read_bytes()
    assert [cid for cid, _ in cases] == [f"heldout-{i:02d}" for i in range(27)]
    committed = tasks.read_cases(CASES / "sugar.json")
    bowls = lambda cs: {tuple(s.landmarks["bowl"].position) for _, s in cs}
    assert not bowls(cases) & bowls(committed)                      # other draws
    with pytest.raises(ValueError, match="prefix"):
        tasks.sugar_cases(n=1, prefix="")


def test_generator_cannot_put_an_obstacle_near_the_rest_pose():
    """Anywhere on its placement disc's rim a preset obstacle grown by 0.13 m misses the rest
    pose (so no case is infeasible for that reason); a negative control at the hand collides."""
    from dgmp.world.collision import Checker

    base = tasks.nominal_scene("sugar")
    r = 0.0635 / 2
    for preset, spot in tasks.SUGAR_BLOCKING_SPOTS.items():
        for a in np.linspace(0, 2 * np.pi, 8, endpoint=False):
            xy = np.asarray(spot) + r * np.array([np.cos(a), np.sin(a)])
            checker = Checker(base.with_obstacles(tasks.obstacle(preset, xy, base.table)), "spoon")
            assert not checker.with_obstacle_pad(0.13).in_collision(robot.REST_Q)[0], (preset, xy)
    hand = robot.tool_points(robot.REST_Q, "spoon")[0, 0]
    near = Checker(base.with_obstacles(tasks.obstacle("canister", hand[:2] + [0.05, 0.0])), "spoon")
    assert near.with_obstacle_pad(0.13).in_collision(robot.REST_Q)[0]


def test_case_files_round_trip_and_any_valid_file_reads(tmp_path):
    """write_cases/read_cases round-trip; the hand-written shapes file (box, sphere, two) reads."""
    cases = tasks.sugar_cases(n=3)
    back = tasks.read_cases(tasks.write_cases(tmp_path / "c.json", cases), task="sugar")
    assert [(c, to_json(s)) for c, s in back] == [(c, to_json(s)) for c, s in cases]
    shapes = tasks.read_cases(CASES / "shapes.json", task="sugar")
    kinds = [[ob.shape for ob in sc.obstacles] for _, sc in shapes]
    assert kinds == [["box"], ["sphere"], ["cylinder", "box"]]


def _case_text(**changes):
    case = {"id": "a", "scene": to_json(tasks.nominal_scene("sugar"))}
    case.update(changes)
    return {"cases": [case]}


@pytest.mark.parametrize("data, field", [
    ([], r"cases: missing field"),
    ({"case": []}, r"case: unknown field \(did you mean 'cases'\?\)"),
    ({"cases": []}, r"cases: expected a non-empty list"),
    ({"cases": [3]}, r"cases\[0\]: expected an object"),
    (_case_text(id=""), r"cases\[0\]\.id: expected a non-empty string"),
    ({"cases": [_case_text()["cases"][0]] * 2}, r"cases\[1\]\.id: 'a' repeats"),
    ({"cases": [{"id": "a"}]}, r"cases\[0\]\.scene: missing field"),
    (_case_text(scene={"task": "sugar", "landmarks": {}}), r"cases\[0\]\.scene: landmarks\.chair"),
    (_case_text(scene=dict(to_json(tasks.nominal_scene("sugar")), obstacles=[
        {"shape": "sphere", "position": [0.3, 0, 0.3], "quaternion": [0, 0, 0, 1],
         "size": {"radius": -1}}])), r"cases\[0\]\.scene: obstacles\[0\]\.size\.radius"),
    (_case_text(scene=to_json(tasks.nominal_scene("cleaning"))), r"cases\[0\]\.scene\.task"),
])
def test_malformed_case_files_name_the_file_and_field(tmp_path, data, field):
    """Every malformed case file raises ValueError naming the file and the offending field."""
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=rf"bad\.json: {field}"):
        tasks.read_cases(path, task="sugar")
    path.write_text("{not json")
    with pytest.raises(ValueError, match=r"bad\.json: not valid JSON"):
        tasks.read_cases(path)
    with pytest.raises(ValueError, match=r"missing\.json: cannot read"):
        tasks.read_cases(tmp_path / "missing.json")


def test_cli_malformed_case_file_exits_2_and_writes_nothing(tmp_path):
    """`dgmp experiment` on a malformed case file: exit 2, the file and field on stderr, no output."""
    bad = tmp_path / "cases.json"
    bad.write_text(json.dumps({"cases": [{"id": "x", "scene": {"task": "sugar"}}]}))
    out = tmp_path / "results.csv"
    proc = dgmp_cli("experiment", "--task", "sugar", "--cases", bad, "--out", out, "--model",
                    tmp_path / "unused.npz")
    assert proc.returncode == 2, proc.stderr
    assert "cases.json" in proc.stderr and "cases[0].scene: landmarks" in proc.stderr
    assert not out.exists()


# --- the runner ------------------------------------------------------------------------------

def test_case_seeds_depend_on_names_only():
    """case_seed is fixed by (seed, case, method) and differs between cases, methods and seeds."""
    s = ex.case_seed(0, "sugar-00", "mcrrm")
    assert s == ex.case_seed(0, "sugar-00", "mcrrm")
    assert len({s, ex.case_seed(0, "sugar-01", "mcrrm"), ex.case_seed(0, "sugar-00", "rrt"),
                ex.case_seed(1, "sugar-00", "mcrrm")}) == 4


def test_crashing_cases_become_statuses_and_the_csv_is_well_formed(model, tmp_path, monkeypatch):
    """A planner error and an evaluation crash are rows' statuses; the CSV has the DESIGN columns."""
    cases = [("jar", pf.jar_scene()), ("start-blocked", start_blocked_scene(model))]
    df = ex.run(cases, model, methods=("mean", "rrt"), samples=300, seed=0, jobs=1,
                progress=False, judge="contact", feasibility_samples=0)
    assert tuple(df.columns) == ex.COLUMNS and len(df) == 4
    assert list(df["case"]) == ["jar", "jar", "start-blocked", "start-blocked"]
    row = df.set_index(["case", "method"])
    assert row.loc[("jar", "mean"), "status"] == "collision: jar"     # the mean goes through it
    assert row.loc[("jar", "mean"), "collided"]
    assert row.loc[("start-blocked", "rrt"), "status"].startswith(
        "infeasible: start: the guiding path's start (slot 0) is in collision")
    assert "obstacle 'ball' (obstacles[0])" in row.loc[("start-blocked", "rrt"), "status"]
    assert pd.isna(row.loc[("start-blocked", "rrt"), "collided"])
    assert row.loc[("start-blocked", "mean"), "status"] == "collision: ball"

    def boom(*args, **kwargs):
        raise RuntimeError("simulator exploded")

    monkeypatch.setattr(ev, "evaluate", boom)
    crashed = ex.run(cases[:1], model, methods=("mean",), jobs=1, progress=False, judge="contact",
                     feasibility_samples=0)
    assert crashed["status"].iloc[0] == "error: RuntimeError: simulator exploded"
    monkeypatch.undo()

    path = ex.write_results(pd.concat([df, crashed], ignore_index=True), tmp_path / "r.csv")
    lines = path.read_text().splitlines()
    assert lines[0] == ",".join(ex.COLUMNS) and len(lines) == 6
    assert not list(tmp_path.glob("*.tmp"))
    back = ex.read_results(path)
    assert list(back["status"]) == list(df["status"]) + list(crashed["status"])
    assert back["collided"].isna().sum() == df["collided"].isna().sum() + 1
    np.testing.assert_allclose(back["cost"].iloc[:4], df["cost"], rtol=1e-5)
    with pytest.raises(ValueError, match="columns"):
        ex.write_results(df[list(ex.COLUMNS)[::-1]], tmp_path / "x.csv")


def test_infeasible_case_is_reported_infeasible_not_as_a_planner_failure(model):
    """A case with the rest pose blocked is infeasible; the rates leave it out."""
    rest_tip = robot.tool_points(robot.REST_Q, "spoon")[0, 1]
    blocked = tasks.nominal_scene("sugar").with_obstacles(
        Obstacle("sphere", Pose(rest_tip), {"radius": 0.02}, "ball"))
    cases = [("jar", pf.jar_scene()), ("rest-blocked", blocked)]
    df = ex.run(cases, model, methods=("mean", "mcrrm"), samples=600, jobs=1, progress=False,
                judge="contact")
    assert list(df["feasible"]) == [True, True, False, False]
    table = ex.summarize(df)
    assert table.loc["mcrrm", "feasible"] == 1 and table.loc["mcrrm", "cases"] == 2
    assert table.loc["mean", "successes"] == 0 and table.loc["mean", "collided"] == 1
    assert table.loc["mcrrm", "rate"] == float(df.iloc[1]["success"])


def test_variant_is_rated_over_the_methods_feasible_cases(model):
    """run_with_variant: the variant's rows take the feasibility verdicts of the methods' run."""
    rest_tip = robot.tool_points(robot.REST_Q, "spoon")[0, 1]
    blocked = tasks.nominal_scene("sugar").with_obstacles(
        Obstacle("sphere", Pose(rest_tip), {"radius": 0.02}, "ball"))
    cases = [("jar", pf.jar_scene()), ("rest-blocked", blocked)]
    df, seconds = ex.run_with_variant(cases, model, methods=("mean",), variant="mcrrm",
                                      samples=600, jobs=1, progress=False, judge="contact")
    assert list(df["method"]) == ["mean", "mean", "mcrrm", "mcrrm"]
    assert list(df["feasible"]) == [True, False, True, False]
    assert seconds["methods"] > 0 and seconds["variant"] > 0
    alone, seconds = ex.run_with_variant(cases[:1], model, methods=("mean",), samples=600,
                                         jobs=1, progress=False, judge="contact")
    assert list(alone["method"]) == ["mean"] and seconds["variant"] is None


def test_two_jobs_give_the_same_table_as_one(model):
    """jobs=2 (worker processes) gives the same rows as jobs=1, up to the wall-clock column."""
    cases = [("jar", pf.jar_scene()),
             ("canister", tasks.nominal_scene("sugar").with_obstacles(
                 tasks.obstacle("canister", (0.28, -0.02))))]
    kw = dict(methods=("mcrrm", "rrt"), samples=400, seed=5, progress=False, judge="contact",
              feasibility_samples=0)
    one = ex.run(cases, model, jobs=1, **kw)
    two = ex.run(cases, model, jobs=2, **kw)
    assert not one["status"].str.startswith("error").any(), one["status"].tolist()
    cols = [c for c in ex.COLUMNS if c != "plan_seconds"]
    pd.testing.assert_frame_equal(one[cols], two[cols])


# --- commands --------------------------------------------------------------------------------

def _thread_settings(_):
    import os

    import dask
    import numba
    return (os.environ.get("OPENBLAS_NUM_THREADS"), numba.get_num_threads(),
            dask.config.get("distributed.worker.profile.enabled"))


def test_worker_processes_run_one_blas_and_one_numba_thread():
    """The embedded cluster of experiment.run and dgmp sweep: every worker process has one thread
    of each (the workers already share the machine's cores) and no statistical profiler; the
    parent's environment is restored."""
    import os

    before = os.environ.get("OPENBLAS_NUM_THREADS")
    client = executor.open_client(workers=2)
    try:
        seen = list(client.run(_thread_settings, None).values())
    finally:
        executor.close_client(client)
    assert seen == [("1", 1, False)] * 2
    assert os.environ.get("OPENBLAS_NUM_THREADS") == before


def test_cli_evaluate_prints_json_and_exits_by_verdict(tmp_path):
    """`dgmp evaluate`: a plan through the jar exits 1 with JSON saying so; a bad plan exits 2."""
    from dgmp.world.scene import write_scene

    scene = write_scene(pf.jar_scene(), tmp_path / "scene.json")
    plan = planning.write_plan_csv(tmp_path / "plan.csv", 0.05 * np.arange(T), pf.carry_path(T))
    proc = dgmp_cli("evaluate", "--scene", scene, "--plan", plan, "--judge", "contact")
    assert proc.returncode == 1, proc.stderr
    result = json.loads(proc.stdout)
    assert result["collided"] is True and result["contacts"] == ["jar"]
    assert result["success"] is False and result["spilled_fraction"] is None
    plan.write_text("t,HipPitch\n0,0\n")
    proc = dgmp_cli("evaluate", "--scene", scene, "--plan", plan)
    assert proc.returncode == 2 and "plan.csv" in proc.stderr and proc.stdout == ""


def test_cli_experiment_runs_a_case_file_it_has_never_seen(model, tmp_path):
    """`dgmp experiment` on the hand-written shapes file writes one row per (case, method)."""
    model_path = model.save(tmp_path / "model.npz")
    out = tmp_path / "results.csv"
    proc = dgmp_cli("experiment", "--task", "sugar", "--cases", CASES / "shapes.json", "--out",
                    out, "--model", model_path, "--methods", "mean", "rrt", "--samples", 300,
                    "--jobs", 1, "--judge", "contact", "--feasibility-samples", 0, "--quiet")
    assert proc.returncode == 0, proc.stderr
    df = ex.read_results(out)
    assert list(df["case"]) == ["box", "box", "sphere", "sphere", "two-obstacles", "two-obstacles"]
    assert not df["status"].str.startswith("error").any(), df["status"].tolist()


@pytest.mark.slow
@pytest.mark.skipif(not DEMOS.is_dir(), reason="data/demos/sugar (the demonstrations) not there yet")
def test_committed_blocking_spots_come_from_the_demonstrations():
    """SUGAR_BLOCKING_SPOTS is what blocking_spots() finds on the committed demonstrations
    (learned on the sensed landmarks, as when the case sets were drawn)."""
    from dgmp.learning import demos
    from dgmp.learning import model as model_mod

    ds = demos.load_demonstrations(DEMOS)
    sensed = model_mod.LearnOptions(landmarks=("chair", "bowl", "cup"))
    spots = ex.blocking_spots(model_mod.learn(ds, sensed), ds)
    for preset, xy in tasks.SUGAR_BLOCKING_SPOTS.items():
        assert spots[preset] == pytest.approx(xy, abs=1e-3)


def test_saved_plan_round_trips(tmp_path):
    """save_plan writes the timed and aligned trajectories and a subsample of the samples."""
    from dgmp.problem import Plan

    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, (5, 6))
    samples = rng.uniform(-1, 1, (planning.SAVED_SAMPLES + 10, 6))
    plan = Plan(q=q, t=np.arange(5), cost=12.5, status="solved", history=[], samples=123,
                seconds=1.5, method="test", nodes=q, edges=np.zeros((0, 2), int),
                component=np.full(5, -1), sample_points=samples)
    t_exec = 0.02 * np.arange(9)
    q_exec = rng.uniform(-1, 1, (9, 6))
    path = planning.save_plan(tmp_path / "c-mcrrm.npz", plan, t_exec, q_exec, 0.1)
    got = planning.load_plan(path)
    assert np.array_equal(got["t"], t_exec) and np.array_equal(got["q"], q_exec)
    assert np.array_equal(got["path_q"], q) and np.array_equal(got["slots"], np.arange(5))
    assert got["samples"].shape == (planning.SAVED_SAMPLES, 6)
    assert np.array_equal(got["samples"][[0, -1]], samples[[0, -1]])
    assert (got["cost"], got["seconds"], got["n_samples"], got["fill_time"]) == (12.5, 1.5, 123, 0.1)
    assert [p.name for p in tmp_path.iterdir()] == ["c-mcrrm.npz"]      # no temporary left


def test_with_feasibility_takes_the_reference_verdicts():
    ref = pd.DataFrame({"case": ["a", "a", "b"], "method": ["mcrrm", "mean", "mcrrm"],
                        "feasible": [True, True, False]})
    df = pd.DataFrame({"case": ["b", "a"], "method": ["x", "x"], "feasible": [None, None]})
    out = ex.with_feasibility(df, ref)
    assert list(out["feasible"]) == [False, True] and df["feasible"].isna().all()
    with pytest.raises(ValueError, match="lacks the cases"):
        ex.with_feasibility(pd.DataFrame({"case": ["c"], "feasible": [None]}), ref)


# --- success rates with their uncertainty ----------------------------------------------------

Z95 = 1.959963984540054   # the standard normal's 97.5% quantile


def wilson_by_hand(k, n, z=Z95):
    """Wilson's score interval from its formula (Wilson 1927)."""
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


@pytest.mark.parametrize("k, n", [(20, 27), (0, 24), (22, 24), (3, 24), (27, 27)])
def test_wilson_interval_matches_the_formula(k, n):
    """wilson_interval (scipy) equals Wilson's formula to 1e-9, and contains the point rate."""
    low, high = ex.wilson_interval(k, n)
    assert (low, high) == pytest.approx(wilson_by_hand(k, n), abs=1e-9)
    assert low <= k / n <= high


def test_wilson_interval_edge_cases_and_errors():
    """0 trials give NaN bounds; 0/24 starts at 0, 24/24 ends at 1; bad counts are refused."""
    assert all(np.isnan(ex.wilson_interval(0, 0)))
    assert ex.wilson_interval(0, 24)[0] == 0.0 and ex.wilson_interval(24, 24)[1] == 1.0
    wide, narrow = ex.wilson_interval(5, 10), ex.wilson_interval(50, 100)
    assert wide[1] - wide[0] > narrow[1] - narrow[0]          # more trials, narrower
    with pytest.raises(ValueError, match="successes"):
        ex.wilson_interval(5, 4)
    with pytest.raises(ValueError, match="n: expected a whole number"):
        ex.wilson_interval(1, 2.5)
    with pytest.raises(ValueError, match="successes"):
        ex.wilson_interval(-1, 4)
    with pytest.raises(ValueError, match="confidence"):
        ex.wilson_interval(1, 4, confidence=1.0)


def test_format_rate_prints_count_percent_and_interval():
    """20/27 prints as '20/27 (74%, 55-87%)'; the paper's 0/24 and 22/24 with theirs; 0/0 bare."""
    assert ex.format_rate(20, 27) == "20/27 (74%, 55-87%)"
    assert ex.format_rate(0, 24) == "0/24 (0%, 0-14%)"
    assert ex.format_rate(22, 24) == "22/24 (92%, 74-98%)"
    assert ex.format_rate(3, 24) == "3/24 (12%, 4-31%)"
    assert ex.format_rate(0, 0) == "0/0"


def results_frame(rows):
    """A results table from (case, method, feasible, status) tuples."""
    return executor.results_frame([{**executor.empty_row(c, m, f), "success": st == "success",
                                    "status": st, "plan_seconds": 1.0} for c, m, f, st in rows])


def test_summarize_gives_each_rate_its_interval():
    """Rates are over the feasible cases, with the Wilson interval of successes/feasible."""
    rows = [(f"c{i}", m, i < 4, "success" if (m == "mcrrm" and i < 3) else "spilled")
            for i in range(5) for m in ("mcrrm", "mean")]
    table = ex.summarize(results_frame(rows))
    r = table.loc["mcrrm"]
    assert (r["cases"], r["feasible"], r["successes"]) == (5, 4, 3)
    assert (r["rate_low"], r["rate_high"]) == pytest.approx(wilson_by_hand(3, 4), abs=1e-9)
    assert table.loc["mean", "spilled"] == 4 and table.loc["mean", "rate_low"] == 0.0
    none = ex.summarize(results_frame([("a", "rrt", False, "spilled")])).loc["rrt"]
    assert np.isnan(none["rate"]) and np.isnan(none["rate_low"]) and np.isnan(none["rate_high"])


def test_method_figures_are_the_summary_per_method():
    """The recorded figures of each method are its summary's counts, rates and interval."""
    rows = [(f"c{i}", m, True, "success" if (m == "mcrrm" and i) else "collision: jar")
            for i in range(3) for m in ("mcrrm", "mean")]
    figures = ex.method_figures(results_frame(rows))
    assert list(figures) == ["mcrrm", "mean"]
    assert figures["mcrrm"]["successes"] == 2 and figures["mcrrm"]["feasible"] == 3
    assert (figures["mcrrm"]["rate_low"], figures["mcrrm"]["rate_high"]) == pytest.approx(
        wilson_by_hand(2, 3), abs=1e-9)
    assert figures["mean"]["collided"] == 3 and figures["mean"]["median_plan_seconds"] == 1.0


def test_paper_table_shows_both_intervals_and_labels_the_variant():
    """The paper's counts with intervals beside ours; the variant sits beside the paper's DGMP,
    labelled as ours; a method the paper did not run has no paper columns."""
    summary = pd.DataFrame([{"method": "mcrrm", "successes": 20, "feasible": 27},
                            {"method": "mcrrm-repair", "successes": 26, "feasible": 27},
                            {"method": "rrt", "successes": 11, "feasible": 27},
                            {"method": "rrt-connect", "successes": 5, "feasible": 27}]
                           ).set_index("method")
    t = ex.paper_table(summary, case_set="held-out").set_index("method")
    assert set(t["case_set"]) == {"held-out"}
    dgmp = t.loc["DGMP (MC-RRM)"]
    assert dgmp["paper"] == "22/24 (92%, 74-98%)" and dgmp["ours"] == "20/27 (74%, 55-87%)"
    assert (dgmp["paper_low"], dgmp["paper_high"]) == pytest.approx(wilson_by_hand(22, 24))
    assert (dgmp["low"], dgmp["high"]) == pytest.approx(wilson_by_hand(20, 27))
    assert bool(dgmp["overlap"]) and dgmp["note"] == ""
    variant = t.loc["DGMP, repaired guide (ours)"]
    assert variant["note"] == ex.VARIANT_NOTE == "ours beside the paper's DGMP"
    assert variant["paper"] == "22/24 (92%, 74-98%), the paper's DGMP (MC-RRM)"
    assert not bool(t.loc["RRT", "overlap"])       # 11/27 (24-59%) vs 0/24 (0-14%)
    other = t.loc[ex.METHOD_LABELS.get("rrt-connect", "rrt-connect")]
    assert pd.isna(other["overlap"]) and other["paper"] == ""
    with pytest.raises(ValueError, match="case_set"):
        ex.paper_table(summary, case_set="")


def test_side_by_side_puts_case_sets_in_columns():
    """Two case sets' tables become one row per method with a column per set."""
    a = pd.DataFrame([{"method": "mcrrm", "successes": 20, "feasible": 27},
                      {"method": "rrt", "successes": 0, "feasible": 27}]).set_index("method")
    b = pd.DataFrame([{"method": "mcrrm", "successes": 9, "feasible": 26}]).set_index("method")
    both = ex.side_by_side([ex.paper_table(a, "committed"), ex.paper_table(b, "held-out")])
    assert list(both.index) == ["DGMP (MC-RRM)", "RRT"]
    assert list(both.columns) == ["paper", "committed", "committed: overlaps the paper's",
                                  "held-out", "held-out: overlaps the paper's", "note"]
    assert both.loc["DGMP (MC-RRM)", "held-out"] == "9/26 (35%, 19-54%)"
    assert both.loc["DGMP (MC-RRM)", "held-out: overlaps the paper's"] == "no"
    assert both.loc["RRT", "committed: overlaps the paper's"] == "yes"
    assert both.loc["RRT", "held-out"] == ""
    with pytest.raises(ValueError, match="distinct case sets"):
        ex.side_by_side([ex.paper_table(a), ex.paper_table(b)])
