"""dgmp.study.sweep: the grid, its rows against dgmp experiment's, resuming, a lost worker."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from dgmp.learning import demos as demos_mod
from dgmp.study import experiment, sweep
from dgmp.world import scene as scene_mod
from dgmp.world import tasks

REPO = Path(__file__).resolve().parents[1]
DEMOS = REPO / "data" / "demos" / "sugar"
CASES = REPO / "data" / "cases" / "sugar.json"
SMALL = dict(methods=["mean", "rrt"], budgets=(800,), feasibility_samples=800)
"""A sweep small enough for a test: the mean trajectory and RRT with 800 samples."""


@pytest.fixture(scope="module")
def sugar_demos():
    return demos_mod.load_demonstrations(DEMOS)


@pytest.fixture(scope="module")
def two_cases():
    return tasks.read_cases(CASES)[:2]


@pytest.fixture(scope="module")
def client():
    c = sweep.open_client(workers=2)
    yield c
    sweep.close_client(c)


def test_grid_drops_the_settings_a_method_does_not_take(two_cases):
    """The mean trajectory has no budget and no d_max: one task per case, seed and model; MC-RRM
    gets every budget x d_max; one feasibility task per case and seed."""
    g = sweep.grid({"s": two_cases}, ["mean", "mcrrm"], [0, 1], budgets=(100, 200),
                   d_maxes=(None, 0.1))
    by = pd.Series([t.method for t in g]).value_counts()
    assert by["mean"] == 2 * 2 and by["mcrrm"] == 2 * 2 * 2 * 2 and by["feasibility"] == 2 * 2
    assert all(t.budget is None and t.d_max is None for t in g if t.method == "mean")
    assert len({t.key for t in g}) == len(g)
    assert sweep.grid({"s": two_cases}, ["mean"], [0], feasibility=False)[0].method == "mean"
    peers = sweep.grid({"s": two_cases}, ["ompl-rrtstar", "dmp"], [0], budgets=(300,),
                       feasibility=False)
    assert {t.method: t.budget for t in peers} == {"ompl-rrtstar": 300, "dmp": None}


@pytest.mark.parametrize("bad, match", [
    (dict(methods=["nope"]), "methods"), (dict(seeds=[]), "seeds"), (dict(budgets=(0,)), "budgets"),
    (dict(demo_counts=(1,)), "demo_counts"), (dict(d_maxes=(-1.0,)), "d_maxes")])
def test_grid_refuses_bad_settings(two_cases, bad, match):
    args = dict(methods=["mean"], seeds=[0]) | bad
    with pytest.raises(ValueError, match=match):
        sweep.grid({"s": two_cases}, **args)


def test_demo_subsets_are_seeded_and_keep_their_order(sugar_demos):
    a = sweep.demo_subset(sugar_demos, 4, seed=3)
    assert [d.name for d in a] == [d.name for d in sweep.demo_subset(sugar_demos, 4, seed=3)]
    names = [d.name for d in sugar_demos]
    assert len(a) == 4 and [names.index(d.name) for d in a] == sorted(names.index(d.name) for d in a)
    others = {tuple(d.name for d in sweep.demo_subset(sugar_demos, 4, seed=s)) for s in range(6)}
    assert len(others) > 1, "the seed draws the subset"
    assert sweep.demo_subset(sugar_demos, None) == list(sugar_demos)
    with pytest.raises(ValueError, match="8 demonstrations asked for"):
        sweep.demo_subset(sugar_demos, 8)


def test_sweep_rows_equal_the_experiment_rows(tmp_path, client, sugar_demos, two_cases):
    """On a 2-worker LocalCluster, each sweep row equals dgmp experiment's row of the same case,
    method and seed (plan seconds aside), feasibility included."""
    from dgmp.learning import model

    df = sweep.sweep({"sugar": two_cases}, sugar_demos, SMALL["methods"], [5], tmp_path / "sw",
                     budgets=SMALL["budgets"], feasibility_samples=SMALL["feasibility_samples"],
                     client=client, progress=False, log=None)
    ref = experiment.run(two_cases, model.learn(sugar_demos), methods=SMALL["methods"],
                         samples=SMALL["budgets"][0], seed=5, jobs=1, progress=False,
                         feasibility_samples=SMALL["feasibility_samples"], demos=sugar_demos)
    cols = [c for c in experiment.COLUMNS if c != "plan_seconds"]
    got = df[cols].sort_values(["case", "method"]).reset_index(drop=True)
    want = ref[cols].sort_values(["case", "method"]).reset_index(drop=True)
    pd.testing.assert_frame_equal(got, want, check_exact=False, rtol=1e-9)
    assert len(set(df.worker)) >= 1 and (df.seed == 5).all() and df.task_seconds.gt(0).all()
    merged = pd.read_csv(tmp_path / "sw" / "RESULTS.csv")
    assert tuple(merged.columns) == sweep.SWEEP_COLUMNS and len(merged) == len(df)


def test_a_sweep_of_other_settings_is_refused(tmp_path, sugar_demos, two_cases, client):
    out = tmp_path / "sw"
    sweep.sweep({"sugar": two_cases[:1]}, sugar_demos, ["mean"], [0], out, feasibility_samples=0,
                client=client, progress=False, log=None)
    with pytest.raises(ValueError, match="judge: 'fast' there, 'contact' now"):
        sweep.sweep({"sugar": two_cases[:1]}, sugar_demos, ["mean"], [0], out, judge="contact",
                    feasibility_samples=0, client=client, progress=False, log=None)
    moved = [(two_cases[0][0], two_cases[1][1])]   # the same id, another scene
    with pytest.raises(ValueError, match=f"the cases \\['{two_cases[0][0]}'\\] differ"):
        sweep.sweep({"sugar": moved}, sugar_demos, ["mean"], [0], out, feasibility_samples=0,
                    client=client, progress=False, log=None)


def _sweep_command(cases: Path, out: Path, seeds: str) -> list[str]:
    return [sys.executable, "-m", "dgmp", "sweep", "--cases", str(cases), "--methods", "mean",
            "rrt", "--seeds", seeds, "--samples", "800", "--feasibility-samples", "800",
            "--workers", "2", "--quiet", "--out", str(out)]


@pytest.mark.slow
def test_a_killed_sweep_rerun_finishes_every_task_once(tmp_path, two_cases):
    """SIGKILL to the sweep's whole process group (client, scheduler, workers) mid-run; the same
    command then runs only the unfinished tasks: the rows written before the kill are kept as
    they were, and RESULTS.csv holds every task exactly once."""
    cases = tmp_path / "cases.json"
    tasks.write_cases(cases, two_cases)
    out = tmp_path / "sw"
    total = len(sweep.grid({"cases": two_cases}, ["mean", "rrt"], [0, 1, 2], budgets=(800,)))
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(_sweep_command(cases, out, "0-2"), env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 300
    while time.time() < deadline and len(list((out / "tasks").glob("*.json"))) < 3:
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = {p.name: p.read_text() for p in (out / "tasks").glob("*.json")}
    assert 3 <= len(before) < total, "killed mid-run"
    rerun = subprocess.run(_sweep_command(cases, out, "0-2"), env=env, capture_output=True,
                           text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert f"{len(before)} already in" in rerun.stderr
    after = {p.name: p.read_text() for p in (out / "tasks").glob("*.json")}
    assert len(after) == total and all(after[k] == v for k, v in before.items())
    df = pd.read_csv(out / "RESULTS.csv")
    keys = df[["case", "method", "seed"]].apply(tuple, axis=1)
    assert len(df) == 2 * 2 * 3 and keys.is_unique
    assert not df.status.str.startswith("error").any()


@pytest.mark.slow
def test_a_worker_killed_mid_task_has_its_task_retried(tmp_path, client, sugar_demos, two_cases):
    """A worker process killed while it runs a task: the nanny restarts it, the scheduler runs
    the task again, and every row of the sweep is a result, none an error."""
    killed = {}

    def kill_a_busy_worker():
        deadline = time.time() + 120
        while time.time() < deadline and not killed:
            busy = [w for w, keys in client.processing().items() if keys]
            if busy and list((tmp_path / "sw" / "tasks").glob("*.json")):
                pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                killed["task"] = client.processing()[busy[0]]
                os.kill(pid, signal.SIGKILL)
                killed["pid"] = pid
            time.sleep(0.05)

    killer = threading.Thread(target=kill_a_busy_worker, daemon=True)
    killer.start()
    df = sweep.sweep({"sugar": two_cases}, sugar_demos, ["mean", "rrt"], [0, 1], tmp_path / "sw",
                     budgets=(800,), feasibility_samples=0, client=client, progress=False,
                     log=None)
    killer.join()
    assert killed.get("pid") and killed["task"], "a worker was killed while running a task"
    assert len(df) == 2 * 2 * 2 and not df.status.str.startswith("error").any()
    client.wait_for_workers(2, timeout=60)


def test_cli_cases_writes_a_generated_case_set(tmp_path):
    from dgmp.study import cli

    out = tmp_path / "c.json"
    assert cli.main(["cases", "--n", "5", "--seed", "3", "--prefix", "big", "--out", str(out)]) == 0
    got = tasks.read_cases(out)
    want = tasks.sugar_cases(n=5, seed=3, prefix="big")
    assert [c for c, _ in got] == [f"big-{i}" for i in range(5)]
    assert json.dumps([scene_mod.to_json(s) for _, s in got]) == json.dumps(
        [scene_mod.to_json(s) for _, s in want])


@pytest.mark.parametrize("argv, match", [
    (["--seeds", "3-1"], "--seeds"), (["--demos-subsets", "1"], "--demos-subsets"),
    (["--demos-subsets", "9"], "9 demonstrations asked for"),
    (["--workers", "2", "--scheduler", "tcp://x:1"], "not allowed with")])
def test_cli_sweep_refuses_bad_input_before_any_work(tmp_path, capsys, argv, match):
    from dgmp.study import cli

    status = cli.main(["sweep", "--cases", str(CASES), "--methods", "mean", "--out",
                       str(tmp_path / "sw"), *argv])
    assert status == 2 and match in capsys.readouterr().err
    assert not (tmp_path / "sw" / "tasks").exists()
