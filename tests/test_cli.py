"""The command line: --version, usage, every planning method, and every bad input refused with a
named file or flag."""

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import planning_fixtures as pf
import pytest

import dgmp
from dgmp import planning
from dgmp.learning import demos, model
from dgmp.study import cli, executor, experiment
from dgmp.study import experiment as ex
from dgmp.world import robot, scene, tasks
from dgmp.world.scene import Obstacle, Pose

REPO = Path(__file__).resolve().parent.parent
SUGAR_DEMOS = REPO / "data" / "demos" / "sugar"
CLEANING_DEMOS = REPO / "data" / "demos" / "cleaning"
CASES = REPO / "data" / "cases"


def test_version_flag_prints_package_version(capsys):
    """`dgmp --version` prints the package version and exits 0."""
    assert cli.main(["--version"]) == 0
    assert dgmp.__version__ in capsys.readouterr().out


def test_python_dash_m_without_command_exits_2():
    """`python -m dgmp` with no command prints usage and exits with status 2."""
    proc = subprocess.run([sys.executable, "-m", "dgmp"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "usage" in proc.stderr.lower()


def test_every_planning_method_is_a_choice_of_plan_and_experiment():
    """`dgmp plan --method` and `dgmp experiment --methods` take every planning method."""
    from dgmp import planning

    parser = cli.build_parser()
    plan = ["plan", "--model", "m.npz", "--scene", "s.json", "--out", "p.csv", "--method"]
    for method in (*planning.METHODS, "dmp"):
        assert parser.parse_args(plan + [method]).method == method
    four = ["mcrrm", "mean", "rrt", "rrt-connect"]
    args = parser.parse_args(["experiment", "--cases", "c.json", "--out", "r.csv",
                              "--methods", *four])
    assert args.methods == four
    with pytest.raises(SystemExit) as exc:  # negative control: a name outside the table
        parser.parse_args(plan + ["rrt*"])
    assert exc.value.code == 2


def test_plan_and_experiment_run_rrt_connect_beside_rrt(tmp_path, capsys):
    """`dgmp plan --method rrt-connect` writes a plan; `dgmp experiment` runs all four methods."""
    from dgmp.study import experiment
    from dgmp import planning
    from dgmp.world import tasks
    from dgmp.world.scene import write_scene

    model = planning.hand_model().save(tmp_path / "model.npz")
    scene = write_scene(tasks.nominal_scene("sugar"), tmp_path / "scene.json")
    out = tmp_path / "plan.csv"
    assert cli.main(["plan", "--model", str(model), "--scene", str(scene), "--out", str(out),
                     "--method", "rrt-connect", "--samples", "300"]) == 0
    assert "rrt-connect cost" in capsys.readouterr().err
    t, q = planning.read_plan_csv(out)
    assert len(t) > 1 and np.allclose(q[[0, -1]], planning.carry_path()[[0, -1]], atol=1e-6)
    cases = tasks.write_cases(tmp_path / "cases.json", [("nominal", tasks.nominal_scene("sugar"))])
    results = tmp_path / "results.csv"
    four = ["mcrrm", "mean", "rrt", "rrt-connect"]
    assert cli.main(["experiment", "--cases", str(cases), "--out", str(results), "--model",
                     str(model), "--methods", *four, "--samples", "300", "--jobs", "1",
                     "--judge", "contact", "--feasibility-samples", "0", "--quiet"]) == 0
    df = experiment.read_results(results)
    assert list(df["method"]) == four
    assert not df["status"].str.startswith("error").any(), df["status"].tolist()


# --- the inputs of the table ------------------------------------------------------------------

@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Good and bad input files in one folder: models, scenes, demonstration sets, case sets."""
    d = tmp_path_factory.mktemp("inputs")
    sugar = model.learn(demos.load_demonstrations(SUGAR_DEMOS))
    sugar.save(d / "model.npz")
    model.learn(demos.load_demonstrations(CLEANING_DEMOS)).save(d / "towel.npz")
    (d / "notes.npz").write_text("a text file, not a model\n")
    whole = (d / "model.npz").read_bytes()
    (d / "damaged.npz").write_bytes(whole[: len(whole) // 2])            # a cut-off download
    cases = json.loads((CASES / "sugar.json").read_text())["cases"]
    jar = cases[0]["scene"]
    (d / "jar.json").write_text(json.dumps(jar))
    typo = dict(jar)
    typo["obstacle"] = typo.pop("obstacles")
    (d / "typo.json").write_text(json.dumps(typo))
    (d / "binary.json").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00")
    (d / "thing.obj").write_bytes(b"hello\x00\x01 garbage\nv 1 2\n")
    (d / "mesh.json").write_text(json.dumps(dict(jar, obstacles=[
        {"shape": "mesh", "position": [0.3, 0.0, 0.3], "quaternion": [0, 0, 0, 1],
         "size": {"file": "thing.obj"}}])))
    scene.write_scene(tasks.nominal_scene("cleaning"), d / "cleaning.json")
    scene.write_scene(tasks.nominal_scene("sugar"), d / "nominal.json")
    start = planning.build_problem(sugar, tasks.nominal_scene("sugar")).guide[0]
    tip = robot.tool_points(start, "spoon")[0, 1]
    scene.write_scene(tasks.nominal_scene("sugar").with_obstacles(
        Obstacle("sphere", Pose(tip), {"radius": 0.02}, "ball")), d / "blocked.json")
    (d / "cases.json").write_text(json.dumps({"cases": [{"id": "a", "scenes": jar}]}))
    for name, edit in (("bincsv", "csv"), ("binjson", "json"), ("folder", "dir"),
                       ("listtask", "task")):
        folder = d / name
        shutil.copytree(SUGAR_DEMOS, folder)
        if edit == "dir":
            (folder / "demo_07.csv").mkdir()
        elif edit == "task":
            side = json.loads((folder / "demo_01.json").read_text())
            (folder / "demo_01.json").write_text(json.dumps(dict(side, task=["sugar"])))
        else:
            (folder / f"demo_01.{edit}").write_bytes("é".encode("latin-1") * 3)
    (d / "plan.csv").write_bytes(b"\xff\xfe\x00t,")
    (d / "afile").write_text("a file, not a folder\n")
    (d / "outdir").mkdir()
    return d


# (label, argv ({d}: the inputs folder), exit status, substrings of stderr)
BAD_INPUTS = [
    ("plan --samples -5", "plan --model {d}/model.npz --scene {d}/jar.json --out {d}/o.csv "
     "--samples -5", 2, ["argument --samples", "-5"]),
    ("plan --samples 0", "plan --model {d}/model.npz --scene {d}/jar.json --out {d}/o.csv "
     "--samples 0", 2, ["argument --samples", "integer >= 1"]),
    ("experiment --samples 0", "experiment --cases {d}/cases.json --out {d}/o.csv --samples 0",
     2, ["argument --samples", "integer >= 1"]),
    ("plan --seed -1", "plan --model {d}/model.npz --scene {d}/jar.json --out {d}/o.csv "
     "--seed -1", 2, ["argument --seed"]),
    ("plan --seconds 0", "plan --model {d}/model.npz --scene {d}/jar.json --out {d}/o.csv "
     "--seconds 0", 2, ["argument --seconds"]),
    ("experiment --judge none", "experiment --cases {d}/cases.json --out {d}/o.csv --judge none",
     2, ["argument --judge", "'none'"]),
    ("plan --engine bogus", "plan --model {d}/model.npz --scene {d}/jar.json --out {d}/o.csv "
     "--engine bogus", 2, ["argument --engine", "'bogus'", "'fast', 'reference'"]),
    ("experiment --engine bogus", "experiment --cases {d}/cases.json --out {d}/o.csv "
     "--engine bogus", 2, ["argument --engine", "'bogus'", "'fast', 'reference'"]),
    ("experiment --jobs 0", "experiment --cases {d}/cases.json --out {d}/o.csv --jobs 0",
     2, ["argument --jobs"]),
    ("experiment --converge-window x", "experiment --cases {d}/cases.json --out {d}/o.csv "
     "--converge-window x", 2, ["argument --converge-window", "'x'"]),
    ("evaluate --seed -1", "evaluate --scene {d}/jar.json --plan {d}/plan.csv "
     "--seed -1", 2, ["argument --seed"]),
    ("demos --n 0", "demos --task sugar --out {d}/o --n 0", 2, ["argument --n"]),
    ("misspelt scene key", "plan --model {d}/model.npz --scene {d}/typo.json --out {d}/o.csv",
     2, ["typo.json: obstacle: unknown field (did you mean 'obstacles'?)"]),
    ("binary scene", "plan --model {d}/model.npz --scene {d}/binary.json --out {d}/o.csv",
     2, ["binary.json: not a UTF-8 text file"]),
    ("garbage mesh", "plan --model {d}/model.npz --scene {d}/mesh.json --out {d}/o.csv",
     2, ["mesh.json: obstacles[0].size.file", "thing.obj", "not a usable mesh"]),
    ("text model", "plan --model {d}/notes.npz --scene {d}/jar.json --out {d}/o.csv",
     2, ["notes.npz: not a dgmp model file (not an .npz archive"]),
    ("damaged model", "plan --model {d}/damaged.npz --scene {d}/jar.json --out {d}/o.csv",
     2, ["damaged.npz: not a readable model file"]),
    ("missing model", "plan --model {d}/absent.npz --scene {d}/jar.json --out {d}/o.csv",
     2, ["absent.npz: cannot read model file: No such file"]),
    ("model of another task", "plan --model {d}/towel.npz --scene {d}/jar.json --out {d}/o.csv",
     2, ["--model", "towel.npz: a model of the 'cleaning' task", "task 'sugar'"]),
    ("scene of another task", "plan --model {d}/model.npz --scene {d}/cleaning.json "
     "--out {d}/o.csv", 2, ["--model", "model.npz", "task 'cleaning'"]),
    ("binary demonstration CSV", "learn --demos {d}/bincsv --out {d}/o.npz",
     2, ["demo_01.csv: not a UTF-8 text file"]),
    ("binary sidecar", "learn --demos {d}/binjson --out {d}/o.npz",
     2, ["demo_01.json: not a UTF-8 text file"]),
    ("sidecar task not a string", "learn --demos {d}/listtask --out {d}/o.npz",
     2, ["demo_01.json: field 'task': expected a string"]),
    ("folder among the demonstrations", "learn --demos {d}/folder --out {d}/o.npz",
     2, ["demo_07.csv: is a folder"]),
    ("misspelt case key", "experiment --cases {d}/cases.json --out {d}/o.csv",
     2, ["cases.json: cases[0].scenes: unknown field (did you mean 'scene'?)"]),
    ("binary plan", "evaluate --scene {d}/jar.json --plan {d}/plan.csv", 2,
     ["plan.csv: not a UTF-8 text file"]),
    ("--out a folder", "plan --model {d}/model.npz --scene {d}/jar.json --out {d}/outdir",
     2, ["--out", "outdir is a folder"]),
    ("--out under a file", "plan --model {d}/model.npz --scene {d}/jar.json "
     "--out {d}/afile/o.csv", 2, ["--out", "which is a file"]),
    ("learn --out a folder", "learn --demos " + str(SUGAR_DEMOS) + " --out {d}/outdir",
     2, ["--out", "outdir is a folder"]),
    ("demos --out a file", "demos --task sugar --out {d}/afile", 2, ["--out", "not a directory"]),
    ("experiment --out under a file", "experiment --cases " + str(CASES / "shapes.json")
     + " --model {d}/model.npz --out {d}/afile/o.csv", 2, ["--out", "which is a file"]),
    ("experiment dmp with --model", "experiment --cases " + str(CASES / "shapes.json")
     + " --model {d}/model.npz --methods dmp --out {d}/o.csv", 2, ["--methods dmp", "--demos"]),
    ("experiment model of another task", "experiment --cases " + str(CASES / "shapes.json")
     + " --model {d}/towel.npz --out {d}/o.csv", 2, ["--model", "towel.npz"]),
    ("start in collision", "plan --model {d}/model.npz --scene {d}/blocked.json "
     "--out {d}/o.csv --samples 100", 2,
     ["start: the guiding path's start (slot 0) is in collision", "rest pose",
      "obstacle 'ball' (obstacles[0])"]),
    ("mean through the jar", "plan --model {d}/model.npz --scene {d}/jar.json --out {d}/o.csv "
     "--method mean", 1, ["mean: the plan is not collision-free", ", slots ",
                          "obstacle 'jar'",
                          "o.csv not written"]),
]


@pytest.mark.parametrize("label,argv,code,needles", BAD_INPUTS, ids=[b[0] for b in BAD_INPUTS])
def test_bad_input_is_refused_naming_the_file_or_flag(files, capsys, monkeypatch, label, argv,
                                                      code, needles):
    """Each bad input: its exit status, a message naming the file, field or flag, nothing written,
    no traceback, and no case run."""
    def no_run(*args, **kwargs):
        raise AssertionError("experiment.run called for bad input")

    monkeypatch.setattr(experiment, "run", no_run)
    before = sorted(p.name for p in files.rglob("*"))
    assert cli.main(argv.format(d=files).split()) == code
    err = capsys.readouterr().err
    for needle in needles:
        assert needle in err, err
    assert "Traceback" not in err
    assert sorted(p.name for p in files.rglob("*")) == before          # nothing written


@pytest.mark.parametrize("label", ["misspelt scene key", "text model", "plan --samples -5",
                                   "--out a folder"])
def test_bad_input_through_python_dash_m(files, label):
    """The same refusals from a real process: exit 2, the message, no traceback."""
    _, argv, code, needles = next(b for b in BAD_INPUTS if b[0] == label)
    proc = subprocess.run([sys.executable, "-m", "dgmp", *argv.format(d=files).split()],
                          capture_output=True, text=True)
    assert proc.returncode == code
    assert all(n in proc.stderr for n in needles), proc.stderr
    assert "Traceback" not in proc.stderr


def test_unexpected_error_is_one_line_unless_debugging(files, capsys, monkeypatch):
    """An unexpected exception exits 1 with one line pointing to DGMP_DEBUG; with it set, it raises."""
    def boom(*args, **kwargs):
        raise RuntimeError("simulated\nbug")

    monkeypatch.setattr(demos, "load_demonstrations", boom)
    monkeypatch.delenv("DGMP_DEBUG", raising=False)
    argv = ["learn", "--demos", str(SUGAR_DEMOS), "--out", str(files / "o.npz")]
    assert cli.main(argv) == 1
    err = capsys.readouterr().err
    assert err == ("dgmp learn: internal error: RuntimeError: simulated bug "
                   "(run with DGMP_DEBUG=1 for the traceback)\n")
    monkeypatch.setenv("DGMP_DEBUG", "1")
    with pytest.raises(RuntimeError, match="simulated"):
        cli.main(argv)


def test_learn_warns_on_a_repeated_demonstration(tmp_path, capsys):
    """`dgmp learn` on a set holding a copy learns it and prints one warning line naming the copy."""
    folder = tmp_path / "set"
    folder.mkdir()
    for src, dst in (("demo_00", "demo_00"), ("demo_01", "demo_01"), ("demo_00", "demo_02")):
        for ext in (".csv", ".json"):
            shutil.copy(SUGAR_DEMOS / f"{src}{ext}", folder / f"{dst}{ext}")
    assert cli.main(["learn", "--demos", str(folder), "--out", str(tmp_path / "m.npz")]) == 0
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "warning" in ln]
    assert len(lines) == 1
    assert lines[0].startswith("dgmp learn: warning: ") and "demo_02.csv: the same joint" in lines[0]
    assert (tmp_path / "m.npz").is_file()


def test_plan_checks_itself_and_warns_on_a_far_costlier_plan(files, capsys, monkeypatch, tmp_path):
    """A collision-free plan is written and says so; its cost is compared with the demonstrations'."""
    m = model.TaskModel.load(files / "model.npz")
    costs = cli.demonstration_costs(m)
    assert costs.shape == (7,) and (costs > 0).all()
    out = tmp_path / "plan.csv"
    argv = ["plan", "--model", str(files / "model.npz"), "--scene", str(files / "nominal.json"),
            "--out", str(out), "--method", "mean"]
    assert cli.main(argv) == 0
    err = capsys.readouterr().err
    assert "collision-free" in err and "warning" not in err     # the mean costs less than any demo
    planning.read_plan_csv(out)
    out.unlink()
    monkeypatch.setattr(cli, "COST_WARN_FACTOR", 0.01)
    assert cli.main(argv) == 0
    err = capsys.readouterr().err
    assert "dgmp plan: warning: mean: the plan's cost" in err and "0.01 times" in err
    assert out.is_file()


def test_contacts_of_a_message_agree_with_the_reference_clearance(files):
    """planning.contacts names the obstacle hit, and its closest bound is the brute-force clearance."""
    from dgmp.world.collision import Checker

    sc = scene.read_scene(files / "blocked.json")
    checker = Checker(sc, "spoon")
    q = planning.build_problem(model.TaskModel.load(files / "model.npz"), sc, checker).guide[0]
    found = planning.contacts(checker, q)
    assert found and found[0][:2] == ("tool", "obstacle 'ball' (obstacles[0])")
    assert found[0][2] == pytest.approx(float(checker.reference_clearance(q)[0]), abs=1e-12)
    free = Checker(tasks.nominal_scene("sugar"), "spoon")          # the same pose, no ball
    assert not free.in_collision(q)[0] and planning.contacts(free, q) == []


# --- interruptions: SIGINT/SIGTERM, the journal and --resume ------------------------------------



def _proc_table() -> dict[int, tuple[int, str, str]]:
    """Every process of /proc: pid -> (parent pid, state, start time in clock ticks)."""
    table = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        table[int(entry.name)] = (int(fields[1]), fields[0], fields[19])
    return table


def _descendants(pid: int) -> dict[int, str]:
    """The processes below ``pid`` (children, grandchildren, ...): pid -> start time."""
    table = _proc_table()
    out, todo = {}, [pid]
    while todo:
        parent = todo.pop()
        for p, (ppid, _, start) in table.items():
            if ppid == parent and p not in out:
                out[p] = start
                todo.append(p)
    return out


def _alive(procs: dict[int, str], deadline: float = 10.0) -> list[int]:
    """Those of ``procs`` (pid -> start time) still running (not zombies) after waiting up to
    ``deadline`` seconds for them to end."""
    end = time.monotonic() + deadline
    while True:
        table = _proc_table()
        alive = [p for p, start in procs.items()
                 if p in table and table[p][2] == start and table[p][1] != "Z"]
        if not alive or time.monotonic() > end:
            return alive
        time.sleep(0.2)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A hand-built model and four cases: one without obstacle (planned at once), then three
    with a jar (MC-RRM uses its whole budget there)."""
    folder = tmp_path_factory.mktemp("tiny")
    model = pf.hand_model(pf.carry_path(200))
    cases = [("free", tasks.nominal_scene("sugar"))] + [
        (f"jar{i}", pf.jar_scene((0.29, -0.02 + 0.01 * i))) for i in range(3)]
    return {"model": model.save(folder / "model.npz"),
            "cases": tasks.write_cases(folder / "cases.json", cases)}


def _experiment(tiny_run, out, samples, jobs, *extra):
    return [sys.executable, "-m", "dgmp", "experiment", "--cases", str(tiny_run["cases"]),
            "--out", str(out), "--model", str(tiny_run["model"]), "--methods", "mcrrm", "mean",
            "--samples", str(samples), "--converge-window", "0", "--jobs", str(jobs),
            "--judge", "contact", "--feasibility-samples", "0", "--quiet", *extra]


def _interrupt_after_first_case(cmd, out, signum):
    """Start ``cmd``, send ``signum`` once the journal holds a finished case; return the exit
    status, stderr and the processes it had started by then (pid -> start time)."""
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, cwd=REPO)
    journal = ex.journal_path(out)
    while proc.poll() is None and not (journal.is_dir() and _finished_cases(journal)):
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before the first case was journalled"
    children = _descendants(proc.pid)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err, children


def _finished_cases(journal):
    try:
        return ex.read_journal(journal)[1]
    except ValueError:                   # its SWEEP.json not written yet
        return {}


def _no_results_file(out):
    return [p.name for p in out.parent.iterdir() if p.name.startswith(out.name)
            and p.name != ex.journal_path(out).name]


def test_sigterm_stops_every_worker_and_writes_no_results(tiny_run, tmp_path):
    """SIGTERM to `dgmp experiment --jobs 2`: exit 143, one line, no traceback, no worker,
    forkserver or resource tracker left, no (partial) RESULTS.csv, the finished case kept."""
    out = tmp_path / "RESULTS.csv"
    status, err, children = _interrupt_after_first_case(
        _experiment(tiny_run, out, 40_000, 2), out, signal.SIGTERM)
    assert status == 143, err
    assert "Traceback" not in err and "leaked" not in err, err
    lines = [line for line in err.splitlines() if not line.startswith("pybullet build time")]
    assert len(lines) == 1 and "interrupted by SIGTERM" in lines[0], err
    assert len(children) >= 2            # the cluster's worker processes
    assert _alive(children) == []
    assert _no_results_file(out) == []
    _, done = ex.read_journal(ex.journal_path(out))
    assert "free" in done and len(done) < 4


def test_sigint_then_resume_gives_the_table_of_an_uninterrupted_run(tiny_run, tmp_path):
    """Ctrl-C after the first case (exit 130, nothing written), then --resume: the same rows as
    a run never interrupted (up to the wall-clock column); the journal is gone after it."""
    out = tmp_path / "RESULTS.csv"
    status, err, children = _interrupt_after_first_case(
        _experiment(tiny_run, out, 8_000, 1), out, signal.SIGINT)
    assert status == 130 and "interrupted by SIGINT" in err and "Traceback" not in err, err
    assert _alive(children) == [] and _no_results_file(out) == []
    proc = subprocess.run(_experiment(tiny_run, out, 8_000, 1), capture_output=True, text=True,
                          cwd=REPO)
    assert proc.returncode == 2 and "--resume" in proc.stderr     # the journal is not ignored
    proc = subprocess.run(_experiment(tiny_run, out, 8_000, 1, "--resume"), capture_output=True,
                          text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert not ex.journal_path(out).exists()
    whole = tmp_path / "whole.csv"
    proc = subprocess.run(_experiment(tiny_run, whole, 8_000, 1), capture_output=True, text=True,
                          cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    resumed, uninterrupted = ex.read_results(out), ex.read_results(whole)
    assert not resumed["status"].str.startswith("error").any(), resumed["status"].tolist()
    cols = [c for c in ex.COLUMNS if c != "plan_seconds"]
    pd.testing.assert_frame_equal(resumed[cols], uninterrupted[cols])


def test_journal_belongs_to_its_run(tmp_path):
    """An existing journal needs resume=True; resuming with other settings or a changed case is
    refused; a row file cut short by a kill is not a finished task."""
    model = pf.hand_model(pf.carry_path(200))
    cases = [("a", pf.jar_scene()), ("b", pf.jar_scene((0.29, 0.0)))]
    kw = dict(methods=("mean",), samples=300, jobs=1, progress=False, judge="contact",
              feasibility_samples=0)
    journal = tmp_path / "r.csv.journal"
    df = ex.run(cases, model, journal=journal, **kw)
    with pytest.raises(ValueError, match="exists.*--resume"):
        ex.run(cases, model, journal=journal, **kw)
    with pytest.raises(ValueError, match="other settings.*seed: 0 there, 1 now"):
        ex.run(cases, model, journal=journal, resume=True, **dict(kw, seed=1))
    with pytest.raises(ValueError, match="other settings.*engine: 'fast' there, 'reference' now"):
        ex.run(cases, model, journal=journal, resume=True, **dict(kw, engine="reference"))
    with pytest.raises(ValueError, match="planned from other model"):
        ex.run(cases, pf.hand_model(pf.carry_path(180)), journal=journal, resume=True, **kw)
    older = tmp_path / "old.csv.journal"                 # a journal without the engine setting
    shutil.copytree(journal, older)
    header = json.loads((older / "SWEEP.json").read_text())
    del header["settings"]["engine"]
    (older / "SWEEP.json").write_text(json.dumps(header))
    with pytest.raises(ValueError, match="other settings.*engine: 'not recorded' there"):
        ex.run(cases, model, journal=older, resume=True, **kw)
    moved = [("a", pf.jar_scene((0.3, -0.02))), cases[1]]
    with pytest.raises(ValueError, match=r"cases \['a'\] differ"):
        ex.run(moved, model, journal=journal, resume=True, **kw)
    (tmp_path / "file.journal").write_text('{"dgmp_journal": 1}\n')    # an older dgmp's file
    with pytest.raises(ValueError, match="is a file, not a folder"):
        ex.run(cases, model, journal=tmp_path / "file.journal", resume=True, **kw)
    (journal / "tasks" / "mean-cut.json").write_text('{"case": "c", "meth')   # killed mid-write
    header, done = ex.read_journal(journal)
    assert list(done) == ["a", "b"] and header["settings"]["samples"] == 300
    again = ex.run(cases, model, journal=journal, resume=True, **kw)   # nothing left to run
    pd.testing.assert_frame_equal(again, df)
    ex.remove_journal(journal)
    assert not journal.exists()
    with pytest.raises(ValueError, match="not a dgmp"):
        ex.remove_journal(tmp_path)                       # not a journal: left alone
    assert older.exists()


def test_an_interruption_inside_compiled_code_stops_the_run(tmp_path, monkeypatch):
    """A KeyboardInterrupt that surfaces as a SystemError (numba) stops the run instead of
    becoming a row's status; the cases finished before it stay in the journal."""
    model = pf.hand_model(pf.carry_path(200))
    cases = [("a", pf.jar_scene()), ("b", pf.jar_scene((0.29, 0.0)))]
    real = executor.planning.plan_problem

    def plan_problem(problem, method, *args, **kwargs):
        if list((ex.journal_path(tmp_path / "r.csv") / "tasks").glob("*.json")):
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as exc:
                raise SystemError("<built-in function> returned a result with an exception "
                                  "set") from exc
        return real(problem, method, *args, **kwargs)

    monkeypatch.setattr(executor.planning, "plan_problem", plan_problem)
    with pytest.raises(KeyboardInterrupt):
        ex.run(cases, model, methods=("rrt",), samples=300, jobs=1, progress=False, judge="contact",
               feasibility_samples=0, journal=ex.journal_path(tmp_path / "r.csv"))
    _, done = ex.read_journal(ex.journal_path(tmp_path / "r.csv"))
    assert list(done) == ["a"]


def test_help_documents_the_per_case_seed():
    """`dgmp experiment --help` says how a case's seed is made and that renaming changes it."""
    proc = subprocess.run([sys.executable, "-m", "dgmp", "experiment", "--help"],
                          capture_output=True, text=True, cwd=REPO)
    text = " ".join(proc.stdout.split())
    assert proc.returncode == 0
    assert "case_seed" in text and "renaming a case changes its plan" in text


# --- seeing a plan: one case of a set, progress and the summary line ----------------------------

def test_plan_one_case_of_a_set_seeded_as_the_experiment_seeds_it(tiny_run, tmp_path, capsys):
    """`dgmp plan --cases FILE --case ID` plans that case with the seed experiment.case_seed
    gives it: the same trajectory as planning.plan with that seed, and a different one from
    the bare --seed."""
    from dgmp.learning import model as model_mod
    from dgmp import planning

    out = tmp_path / "plan.csv"
    argv = ["plan", "--model", str(tiny_run["model"]), "--cases", str(tiny_run["cases"]),
            "--case", "jar1", "--method", "rrt", "--samples", "400", "--out", str(out)]
    assert cli.main(argv) == 0
    err = capsys.readouterr().err
    assert "case jar1 of" in err and "collision-free" in err.splitlines()[-1]
    m = model_mod.TaskModel.load(tiny_run["model"])
    scene = dict(tasks.read_cases(tiny_run["cases"]))["jar1"]
    t, q = planning.read_plan_csv(out)
    for seed, same in ((ex.case_seed(0, "jar1", "rrt"), True), (0, False)):
        p = planning.plan(m, scene, method="rrt", samples=400, seed=seed)
        t2, q2 = planning.timed_trajectory(p, m.dt, tool=m.tool)
        assert (t.shape == t2.shape and np.allclose(q, q2, atol=1e-6)) == same


@pytest.mark.parametrize("extra, message", [
    (["--case", "nope"], r"--case: .*cases.json has no case 'nope'; its cases are \['free'"),
    ([], r"--case: which case of .*cases.json"),
])
def test_plan_names_a_missing_or_unknown_case(tiny_run, tmp_path, capsys, extra, message):
    """An unknown --case, or --cases without --case, exits 2 naming the flag; no plan written."""
    import re

    out = tmp_path / "plan.csv"
    assert cli.main(["plan", "--model", str(tiny_run["model"]), "--cases", str(tiny_run["cases"]),
                     "--out", str(out), *extra]) == 2
    assert re.search(message, capsys.readouterr().err)
    assert not out.exists()


def test_evaluate_and_render_take_a_case_of_a_set_like_the_scene_file(tiny_run, tmp_path, capsys):
    """`dgmp evaluate` and `dgmp render` accept --cases FILE --case ID in place of --scene: the
    same verdict as with that case written as a scene file; an unknown case exits 2."""
    import json

    from dgmp.world import scene as scene_mod

    plan = tmp_path / "plan.csv"
    assert cli.main(["plan", "--model", str(tiny_run["model"]), "--cases", str(tiny_run["cases"]),
                     "--case", "jar1", "--method", "rrt", "--samples", "400",
                     "--out", str(plan)]) == 0
    one = scene_mod.write_scene(dict(tasks.read_cases(tiny_run["cases"]))["jar1"],
                                tmp_path / "jar1.json")
    capsys.readouterr()
    verdicts = []
    for where in (["--cases", str(tiny_run["cases"]), "--case", "jar1"], ["--scene", str(one)]):
        code = cli.main(["evaluate", *where, "--plan", str(plan), "--judge", "contact"])
        out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        verdicts.append((code, out["status"], out["min_clearance_m"]))
    assert verdicts[0] == verdicts[1]
    assert cli.main(["render", "--cases", str(tiny_run["cases"]), "--case", "nope", "--plan",
                     str(plan), "--out", str(tmp_path / "run.gif")]) == 2
    assert "has no case 'nope'" in capsys.readouterr().err
    assert not (tmp_path / "run.gif").exists()


def test_plan_prints_samples_and_best_cost_as_it_goes(tiny_run, tmp_path, capsys):
    """`dgmp plan` (MC-RRM) prints progress lines with the samples and best cost, then one
    summary line: status, cost, seconds, collision-free or not."""
    out = tmp_path / "plan.csv"
    assert cli.main(["plan", "--model", str(tiny_run["model"]), "--cases", str(tiny_run["cases"]),
                     "--case", "jar0", "--samples", "1500", "--out", str(out)]) == 0
    lines = capsys.readouterr().err.splitlines()
    assert any(line.strip().startswith("mcrrm: 0 samples, no solution yet") for line in lines)
    last = lines[-1]
    assert last.startswith(f"wrote {out}: mcrrm cost ") and "(solved)" in last
    assert " s, " in last and last.endswith("collision-free (fast checker)")


def test_plan_summary_says_when_a_plan_collides(tiny_run, tmp_path, capsys):
    """The mean trajectory through the jar: exit 1, the last line says it is not collision-free,
    and no plan is written."""
    out = tmp_path / "plan.csv"
    assert cli.main(["plan", "--model", str(tiny_run["model"]), "--cases", str(tiny_run["cases"]),
                     "--case", "jar0", "--method", "mean", "--out", str(out)]) == 1
    last = capsys.readouterr().err.splitlines()[-1]
    assert "the plan is not collision-free" in last and "not written" in last
    assert not out.exists()


def test_progress_callback_reports_the_history_and_changes_nothing(tiny_run):
    """MCRRMOptions.progress sees every shortest-path search (its finite reports are the plan's
    history) and the plan is the same as without it."""
    from dgmp.learning import model as model_mod
    from dgmp import planning

    m = model_mod.TaskModel.load(tiny_run["model"])
    scene = dict(tasks.read_cases(tiny_run["cases"]))["jar0"]
    seen = []
    with_cb = planning.plan(m, scene, samples=1500, seed=3,
                            progress=lambda s, c, sec: seen.append((s, c)))
    plain = planning.plan(m, scene, samples=1500, seed=3)
    assert with_cb.cost == plain.cost and np.array_equal(with_cb.q, plain.q)
    assert [(s, c) for s, c in seen if np.isfinite(c)] == [(s, c) for s, c, _ in plain.history]
    assert seen[0][0] == 0 and seen[-1][0] == plain.samples


@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_during_planning_exits_cleanly(tiny_run, tmp_path, signum, status):
    """SIGINT or SIGTERM while MC-RRM runs its compiled kernels: exit 130/143 with one line
    (no traceback, no numba SystemError) and no plan file."""
    out = tmp_path / "plan.csv"
    proc = subprocess.Popen([sys.executable, "-m", "dgmp", "plan", "--model", str(tiny_run["model"]),
                             "--cases", str(tiny_run["cases"]), "--case", "jar0", "--samples",
                             "100000", "--out", str(out)], stderr=subprocess.PIPE, text=True,
                            cwd=REPO)
    seen = []
    for line in proc.stderr:                  # the planner's first progress line: it is running
        seen.append(line)
        if line.strip().startswith("mcrrm:"):
            break
    time.sleep(0.5)                           # inside the batches of compiled kernels
    assert proc.poll() is None, "".join(seen)
    proc.send_signal(signum)
    err = "".join(seen) + proc.stderr.read()
    assert proc.wait(60) == status, err
    assert "Traceback" not in err and "SystemError" not in err, err
    assert err.splitlines()[-1] == (f"dgmp plan: interrupted by {signal.Signals(signum).name}; "
                                    "nothing written")
    assert list(tmp_path.iterdir()) == []


def test_plan_and_experiment_run_with_the_reference_engine(tmp_path, capsys):
    """`dgmp plan --engine reference` writes the plan the fast engine writes (mean in the
    nominal scene, rrt around the jar with 300 samples: the same CSV to 1e-8 rad) and refuses
    the mean through the jar as the fast one does; `dgmp experiment --engine reference` gives
    the fast engine's rows (costs to 1e-9); both --help texts say what the flag does."""
    from dgmp.world.scene import write_scene

    model = planning.hand_model().save(tmp_path / "model.npz")
    nominal = write_scene(tasks.nominal_scene("sugar"), tmp_path / "nominal.json")
    jar = write_scene(pf.jar_scene(), tmp_path / "jar.json")
    for method, scene, code in (("mean", nominal, 0), ("rrt", jar, 0), ("mean", jar, 1)):
        plans = []
        for engine in ("fast", "reference"):
            out = tmp_path / f"{method}-{scene.stem}-{engine}.csv"
            assert cli.main(["plan", "--model", str(model), "--scene", str(scene), "--out",
                             str(out), "--method", method, "--samples", "300",
                             "--engine", engine]) == code
            err = capsys.readouterr().err
            assert ("reference engine" in err) == (engine == "reference"), err
            assert out.exists() == (code == 0), err
            if code == 0:
                plans.append(planning.read_plan_csv(out))
            else:                          # through the jar: refused by either engine's checker
                assert "not collision-free" in err and "obstacle 'jar'" in err, err
        for a, b in zip(*plans):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-8)
    cases = tasks.write_cases(tmp_path / "cases.json", [("nominal", tasks.nominal_scene("sugar"))])
    rows = {}
    for engine in ("fast", "reference"):
        out = tmp_path / f"results-{engine}.csv"
        assert cli.main(["experiment", "--cases", str(cases), "--out", str(out), "--model",
                         str(model), "--methods", "mean", "rrt", "--samples", "300",
                         "--jobs", "1", "--judge", "contact", "--feasibility-samples", "0",
                         "--quiet", "--engine", engine]) == 0
        rows[engine] = experiment.read_results(out)
    cols = ["case", "method", "feasible", "success", "collided", "samples", "status"]
    pd.testing.assert_frame_equal(rows["fast"][cols], rows["reference"][cols])
    np.testing.assert_allclose(rows["reference"]["cost"], rows["fast"]["cost"], rtol=1e-9)
    helps = []
    for command in ("plan", "experiment"):
        with pytest.raises(SystemExit):
            cli.build_parser().parse_args([command, "--help"])
        helps.append(" ".join(capsys.readouterr().out.split()))
    assert all("--engine {fast,reference}" in h and "NumPy/SciPy definitions" in h for h in helps)


def test_judge_choices_of_the_cli_are_the_evaluators():
    """The --judge values `dgmp evaluate` and `dgmp experiment` offer are dgmp.judging.evaluate.JUDGES."""
    from dgmp.judging import evaluate

    assert cli.JUDGE_CHOICES == evaluate.JUDGES
