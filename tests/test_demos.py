"""Tests of dgmp.learning.demos: the demonstration files, the synthetic demonstrator and its committed data
(issue 4), and the sugar-grain simulation of dgmp.world.sim that judges spills."""

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from dgmp.judging.sugar import simulate_sugar
from dgmp.learning import demos
from dgmp.study import cli
from dgmp.world import robot, sim, tasks
from dgmp.world.scene import Pose

REPO = Path(__file__).resolve().parent.parent
DATA = REPO / "data" / "demos"


def _scene_of(d):
    """The scene a demonstration was recorded in (its task's nominal scene, its landmarks)."""
    sc = tasks.nominal_scene(d.task)
    for name, pose in d.landmarks.items():
        sc = sc.with_landmark(name, pose)
    return sc


def _phase(d, name):
    """Boolean mask of the samples of a named phase."""
    a, b = d.phases[name]
    return (d.t >= a - 1e-9) & (d.t <= b + 1e-9)


@pytest.fixture(scope="module")
def sugar():
    return demos.load_demonstrations(DATA / "sugar")


@pytest.fixture(scope="module")
def cleaning():
    return demos.load_demonstrations(DATA / "cleaning")


# --- files: round trip, real recordings, malformed input ------------------------------------

def _tiny(name="rec", n=5, rate=100.0):
    t = np.arange(n) / rate
    q = np.tile(robot.REST_Q, (n, 1)) + np.linspace(0, 0.01, n)[:, None]
    return demos.Demonstration(t=t, q=q, landmarks={"bowl": Pose([0.25, -0.12, 0.24])},
                               task="sugar", tool="spoon", name=name,
                               phases={"carry": (0.01, 0.03)})


def test_write_read_round_trip(tmp_path):
    """A written demonstration reads back with the same times, angles, landmarks and phases."""
    d = _tiny()
    demos.write_demonstration(d, tmp_path)
    r = demos.read_demonstration(tmp_path / "rec.csv")
    np.testing.assert_allclose(r.t, d.t, atol=5e-5)
    np.testing.assert_allclose(r.q, d.q, atol=5e-7)
    assert r.landmarks["bowl"] == d.landmarks["bowl"]
    assert r.phases == {"carry": (0.01, 0.03)} and r.tool == "spoon" and r.name == "rec"


def test_real_recording_loads_without_change(tmp_path):
    """A recording at another rate and length, columns reordered, sidecar with landmarks only, loads."""
    for i, rate in enumerate((30.0, 125.0)):
        n = 7 + 40 * i
        t = 0.3 + np.arange(n) / rate
        q = robot.REST_Q + 0.05 * np.sin(np.arange(n))[:, None] * np.ones(6) * 0.2
        cols = list(reversed(robot.JOINT_NAMES))
        lines = ["t," + ",".join(cols)]
        for ti, qi in zip(t, q):
            lines.append(f"{ti:.5f}," + ",".join(f"{qi[robot.JOINT_NAMES.index(c)]:.7f}" for c in cols))
        (tmp_path / f"rec{i}.csv").write_text("\n".join(lines) + "\n")
        (tmp_path / f"rec{i}.json").write_text(json.dumps(
            {"landmarks": {"bowl": {"position": [0.25, -0.1, 0.24], "quaternion": [0, 0, 0, 1]}}}))
    ds = demos.load_demonstrations(tmp_path)
    assert [len(d.t) for d in ds] == [7, 47]
    np.testing.assert_allclose(ds[1].q[3], robot.REST_Q + 0.01 * np.sin(3), atol=1e-6)
    assert ds[0].phases == {} and ds[0].tool == "spoon"


def _write_pair(folder, name="a", header=None, rows=None, sidecar=True):
    header = header or ["t", *robot.JOINT_NAMES]
    rows = rows if rows is not None else [[0.0, *robot.REST_Q], [0.02, *robot.REST_Q]]
    text = ",".join(header) + "\n" + "".join(",".join(str(v) for v in r) + "\n" for r in rows)
    (folder / f"{name}.csv").write_text(text)
    if sidecar:
        (folder / f"{name}.json").write_text(json.dumps(
            {"task": "sugar", "landmarks": {"bowl": {"position": [0.25, -0.1, 0.24],
                                                      "quaternion": [0, 0, 0, 1]}}}))


def _rest_row(t, **changes):
    q = dict(zip(robot.JOINT_NAMES, robot.REST_Q))
    q.update(changes)
    return [t, *q.values()]


@pytest.mark.parametrize("label, kwargs, message", [
    ("unknown joint column", {"header": ["t", *robot.JOINT_NAMES[:5], "LWristYaw"]},
     r"a\.csv: unknown joint column\(s\) \['LWristYaw'\]"),
    ("missing joint column", {"header": ["t", *robot.JOINT_NAMES[:5]],
                              "rows": [[0.0, *robot.REST_Q[:5]], [0.1, *robot.REST_Q[:5]]]},
     r"a\.csv: missing joint column\(s\) \['RWristYaw'\]"),
    ("non-increasing time", {"rows": [_rest_row(0.0), _rest_row(0.1), _rest_row(0.1)]},
     r"a\.csv: row 4, column 't': 0\.1 does not increase"),
    ("NaN", {"rows": [_rest_row(0.0), _rest_row(0.1, RElbowRoll="nan")]},
     r"a\.csv: row 3, column 'RElbowRoll': nan is not a finite number"),
    ("inf", {"rows": [_rest_row(0.0), _rest_row(0.1, HipPitch="inf")]},
     r"a\.csv: row 3, column 'HipPitch': inf is not a finite number"),
    ("out of limits", {"rows": [_rest_row(0.0), _rest_row(0.1, RElbowRoll=1.7)]},
     r"a\.csv: row 3, column 'RElbowRoll': 1\.7 outside the joint limits"),
    ("missing sidecar", {"sidecar": False}, r"a\.csv: missing landmark sidecar a\.json"),
])
def test_malformed_input_is_rejected_with_a_message(tmp_path, label, kwargs, message):
    """Each malformed file raises ValueError naming the file and the row, column or field."""
    _write_pair(tmp_path, "a", **kwargs)
    _write_pair(tmp_path, "b")
    with pytest.raises(ValueError, match=message):
        demos.load_demonstrations(tmp_path)


def test_fewer_than_two_demonstrations_and_bad_sidecars(tmp_path):
    """One demonstration is not a set; a sidecar without landmarks or with bad phases is rejected."""
    _write_pair(tmp_path, "a")
    with pytest.raises(ValueError, match=r"found 1 demonstration\(s\); need at least 2"):
        demos.load_demonstrations(tmp_path)
    with pytest.raises(ValueError, match="not a directory"):
        demos.load_demonstrations(tmp_path / "nowhere")
    (tmp_path / "a.json").write_text(json.dumps({"task": "sugar"}))
    with pytest.raises(ValueError, match=r"a\.json: field 'landmarks' missing"):
        demos.read_demonstration(tmp_path / "a.csv")
    (tmp_path / "a.json").write_text(json.dumps(
        {"landmarks": {"cup": {"position": [0, 0, 0], "quaternion": [0, 0, 0, 1]}},
         "phases": {"carry": [2.0, 1.0]}}))
    with pytest.raises(ValueError, match=r"a\.json: field 'phases\.carry'"):
        demos.read_demonstration(tmp_path / "a.csv")


def _moving_rows(n=6, amplitude=0.2):
    """Rows of a demonstration that moves every joint (amplitude radians about the rest pose)."""
    return [[0.02 * i, *(robot.REST_Q + amplitude * np.sin(0.7 * i + np.arange(6)))]
            for i in range(n)]


def test_spreadsheet_csv_with_bom_crlf_and_blank_lines_loads(tmp_path):
    """A CSV saved by a spreadsheet (UTF-8 BOM, CRLF, trailing blank rows) reads as the plain one."""
    _write_pair(tmp_path, "a", rows=_moving_rows())
    plain = demos.read_demonstration(tmp_path / "a.csv")
    text = (tmp_path / "a.csv").read_text()
    sheet = ("\ufeff" + text.replace("\n", "\r\n") + "\r\n,,,,,,\r\n\r\n").encode("utf-8")
    (tmp_path / "a.csv").write_bytes(sheet)
    back = demos.read_demonstration(tmp_path / "a.csv")
    np.testing.assert_array_equal(back.t, plain.t)
    np.testing.assert_array_equal(back.q, plain.q)


def test_binary_files_and_folders_are_named(tmp_path):
    """A binary CSV or sidecar, and a folder named like a CSV, are refused naming the file."""
    _write_pair(tmp_path, "a", rows=_moving_rows())
    _write_pair(tmp_path, "b", rows=_moving_rows(amplitude=0.3))
    (tmp_path / "a.csv").write_bytes(b"PK\x03\x04\x14\x00\x06\x00\xa0\xff")   # an .xlsx
    with pytest.raises(ValueError, match=r"a\.csv: not a UTF-8 text file \(byte 0xa0 at offset 8\)"):
        demos.load_demonstrations(tmp_path)
    _write_pair(tmp_path, "a", rows=_moving_rows())
    (tmp_path / "b.json").write_bytes("{\"task\": \"sugar\"}".encode("utf-16"))
    with pytest.raises(ValueError, match=r"b\.json: not a UTF-8 text file"):
        demos.load_demonstrations(tmp_path)
    _write_pair(tmp_path, "b", rows=_moving_rows(amplitude=0.3))
    (tmp_path / "demo_01.csv").mkdir()
    with pytest.raises(ValueError, match=r"demo_01\.csv: is a folder"):
        demos.load_demonstrations(tmp_path)


def test_suspicious_sets_load_with_a_warning(tmp_path):
    """Repeated demonstrations, one that never moves and an unknown task warn; a good set does not."""
    _write_pair(tmp_path, "a", rows=_moving_rows())
    _write_pair(tmp_path, "b", rows=_moving_rows(amplitude=0.3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        demos.load_demonstrations(tmp_path)
    for name in ("c", "d"):
        shutil.copy(tmp_path / "a.csv", tmp_path / f"{name}.csv")
        shutil.copy(tmp_path / "a.json", tmp_path / f"{name}.json")
    with pytest.warns(UserWarning, match=r"the same joint angles as a") as record:
        demos.load_demonstrations(tmp_path)
    assert sorted(Path(str(w.message).split(":")[0]).name for w in record) == ["c.csv", "d.csv"]
    for name in ("c", "d"):
        (tmp_path / f"{name}.csv").unlink()
        (tmp_path / f"{name}.json").unlink()
    still = [[0.02 * i, *(robot.REST_Q + 0.002 * np.cos(3.0 * i))] for i in range(50)]
    _write_pair(tmp_path, "c", rows=still)
    with pytest.warns(UserWarning, match=r"c\.csv: never moves"):
        demos.load_demonstrations(tmp_path)
    (tmp_path / "c.json").write_text(json.dumps(
        {"task": "baking", "tool": "spoon", "landmarks": {"bowl": {"position": [0.25, -0.1, 0.24],
                                                                   "quaternion": [0, 0, 0, 1]}}}))
    with pytest.warns(UserWarning, match=r"c\.json: task 'baking' is not one of"):
        demos.read_demonstration(tmp_path / "c.csv")


def test_committed_sets_load_without_a_warning():
    """The committed demonstration sets raise none of the loading warnings (a negative control)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for task in ("sugar", "cleaning"):
            demos.load_demonstrations(DATA / task)


# --- the committed demonstrations --------------------------------------------------------------

def test_committed_sets_have_the_papers_counts_and_landmarks(sugar, cleaning):
    """7 sugar demonstrations (chair, bowl, cup; the bowl moved, the cup fixed), 6 cleaning ones, 50 Hz."""
    assert len(sugar) == 7 and len(cleaning) == 6
    for d in sugar:
        assert set(d.landmarks) == {"chair", "bowl", "cup"} and d.tool == "spoon"
        assert d.landmarks["cup"] == tasks.NOMINAL_CUP
        offset = np.hypot(*(d.landmarks["bowl"].position - tasks.NOMINAL_BOWL.position)[:2])
        assert offset <= tasks.SUGAR_BOWL_RADIUS + 1e-4
    bowls = np.array([d.landmarks["bowl"].position[:2] for d in sugar])
    assert np.ptp(bowls, axis=0).max() > 0.02                      # the bowl really moves
    for d in cleaning:
        assert set(d.landmarks) == {"chair", "table"} and d.tool == "towel"
    for d in sugar + cleaning:
        np.testing.assert_allclose(np.diff(d.t), 1.0 / demos.RATE, atol=1e-6)


def test_carry_keeps_the_spoon_level_while_its_height_varies(sugar):
    """During every carry the tilt stays below 10 deg (spoon bowl upright) while carrying heights spread by > 4 cm."""
    heights = []
    for d in sugar:
        m = _phase(d, "carry")
        assert m.sum() > 1.5 * demos.RATE                          # a real carry, not a few samples
        tip = robot.tool_points(d.q[m], "spoon")[:, 1]
        bowl, cup = d.landmarks["bowl"].position, d.landmarks["cup"].position
        assert np.hypot(*(tip[0, :2] - bowl[:2])) < 0.03           # starts above the bowl
        assert np.hypot(*(tip[-1, :2] - cup[:2])) < 0.04           # ends above the cup
        assert np.degrees(demos.spoon_tilt(d.q[m]).max()) < 10.0
        assert np.degrees(demos.bowl_normal_tilt(d.q[m]).max()) < 12.0
        heights.append(demos.carry_height(d))
        assert tip[:, 2].min() - tasks.TABLE.height < heights[-1] < tip[:, 2].max() - tasks.TABLE.height
    assert np.ptp(heights) > 0.04


def test_spoon_dips_into_the_bowl_and_tips_over_the_cup(sugar):
    """Each sugar demonstration dips the tip below the bowl's rim and rolls the spoon bowl past 90 deg over the cup."""
    for d in sugar:
        tip = robot.tool_points(d.q, "spoon")[:, 1]
        bowl = d.landmarks["bowl"].position
        inside = np.hypot(*(tip[:, :2] - bowl[:2]).T) < 0.04
        assert np.any(inside & (tip[:, 2] < bowl[2] + 0.03))
        m = _phase(d, "pour")
        assert np.degrees(demos.bowl_normal_tilt(d.q[m]).max()) > 90.0
        cup = d.landmarks["cup"].position
        assert np.hypot(*(tip[m][-1, :2] - cup[:2])) < 0.045


def test_wipe_keeps_the_towel_on_the_table(cleaning):
    """During every wipe the towel point is within 1 cm of the table top and follows the whole S."""
    curve = tasks.wipe_curve(tasks.nominal_scene("cleaning"), 400)
    for d in cleaning:
        p = robot.tool_points(d.q[_phase(d, "wipe")], "towel")[:, 0]
        assert np.abs(p[:, 2] - tasks.TABLE.height).max() < 0.01
        off = np.min(np.linalg.norm(p[:, None, :2] - curve[None, :, :2], axis=2), axis=1)
        assert off.max() < 0.005                                    # on the S
        assert np.linalg.norm(p[0, :2] - curve[0, :2]) < 0.005
        assert np.linalg.norm(p[-1, :2] - curve[-1, :2]) < 0.005
    assert not np.abs(robot.tool_points(cleaning[0].q, "towel")[:, 0, 2]
                      - tasks.TABLE.height).max() < 0.01            # it is lifted outside the wipe


def test_postures_timing_and_noise_vary(sugar, cleaning):
    """Demonstrations differ in length, stage timing and hip posture; each has a pause; readings are noisy."""
    for ds, key in ((sugar, "carry"), (cleaning, "wipe")):
        assert np.std([d.t[-1] for d in ds]) > 0.3                  # durations differ
        spans = [np.diff(d.phases[key])[0] for d in ds]
        assert np.std(spans) > 0.2
        hips = [d.q[_phase(d, key), 0].mean() for d in ds]
        assert np.ptp(hips) > 0.05
        for d in ds:
            speed = np.abs(np.diff(d.q, axis=0)).max(axis=1) * demos.RATE
            still = speed < 0.6                                     # noise only (0.002 rad at 50 Hz)
            after_rest = np.flatnonzero(d.t[1:] > d.phases["rest"][1] + 0.1)
            inner = still[after_rest[0]:np.flatnonzero(d.t[1:] < d.phases["return"][0])[-1]]
            runs = np.diff(np.r_[0, inner.astype(int), 0])
            longest = (np.flatnonzero(runs < 0) - np.flatnonzero(runs > 0)).max()
            assert longest >= 0.25 * demos.RATE, d.name             # a pause or a hold
            rest = d.q[_phase(d, "rest")]
            assert 0.0005 < np.std(rest - robot.REST_Q) < 0.005     # encoder noise


def test_no_demonstration_collides_and_all_are_within_limits(sugar, cleaning):
    """PyBullet finds no contact at any sample of any demonstration; every value is within the limits."""
    for ds in (sugar, cleaning):
        for d in ds:
            assert robot.within_limits(d.q).all()
            with sim.World(_scene_of(d), d.tool) as world:
                assert not world.in_collision(d.q).any(), d.name


# --- generation: determinism and the committed data ----------------------------------------

def test_cli_regenerates_the_committed_files_byte_for_byte(tmp_path, capsys):
    """`dgmp demos --n 1` with the default seed rewrites demo_00 of the committed sets exactly."""
    for task in ("cleaning", "sugar"):
        out = tmp_path / task
        assert cli.main(["demos", "--task", task, "--out", str(out), "--n", "1"]) == 0
        assert sorted(p.name for p in out.iterdir()) == ["demo_00.csv", "demo_00.json"]
        for name in ("demo_00.csv", "demo_00.json"):
            assert (out / name).read_bytes() == (DATA / task / name).read_bytes(), (task, name)
        assert "  demo_00: " in capsys.readouterr().err            # a progress line per demo


@pytest.mark.slow
def test_generation_is_deterministic_per_seed():
    """The same seed and index give identical demonstrations; another seed gives another one."""
    a = demos.generate_one("cleaning", 5, 1)
    b = demos.generate_one("cleaning", 5, 1)
    c = demos.generate_one("cleaning", 6, 1)
    np.testing.assert_array_equal(a.q, b.q)
    assert a.phases == b.phases
    assert len(a.t) != len(c.t) or not np.array_equal(a.q, c.q)


@pytest.mark.slow
def test_whole_committed_sets_regenerate(tmp_path):
    """generate() with the default seeds reproduces every committed file (about a minute and a half)."""
    for task in ("sugar", "cleaning"):
        demos.write_demonstrations(demos.generate(task), tmp_path / task)
        committed = sorted(p.name for p in (DATA / task).iterdir())
        assert sorted(p.name for p in (tmp_path / task).iterdir()) == committed
        for name in committed:
            assert (tmp_path / task / name).read_bytes() == (DATA / task / name).read_bytes()


def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, monkeypatch):
    """Bad --n/--seed/--out exit 2 naming the option; a failed generation exits 1; --out stays untouched."""
    out = tmp_path / "out"
    assert cli.main(["demos", "--task", "sugar", "--out", str(out), "--n", "0"]) == 2
    assert "--n" in capsys.readouterr().err
    assert cli.main(["demos", "--task", "sugar", "--out", str(out), "--seed", "-3"]) == 2
    assert "--seed" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    assert cli.main(["demos", "--task", "sugar", "--out", str(tmp_path / "file")]) == 2
    assert "not a directory" in capsys.readouterr().err
    keep = tmp_path / "keep"
    keep.mkdir()
    (keep / "notes.txt").write_text("mine")
    monkeypatch.setattr(demos, "generate", lambda task, n, seed, progress=None: [_tiny("demo_00")])
    assert cli.main(["demos", "--task", "sugar", "--out", str(keep)]) == 2
    assert "other than demonstrations" in capsys.readouterr().err
    assert sorted(p.name for p in keep.iterdir()) == ["notes.txt"]

    def fail(task, n, seed, progress=None):
        raise RuntimeError("sugar demonstration 0: no valid demonstration")
    monkeypatch.setattr(demos, "generate", fail)
    assert cli.main(["demos", "--task", "sugar", "--out", str(out)]) == 1
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []   # no leftovers


def test_write_demonstrations_replaces_a_set_as_a_whole(tmp_path):
    """Writing a set over an older one leaves exactly the new files (no stale demonstrations)."""
    out = tmp_path / "set"
    demos.write_demonstrations([_tiny("demo_00"), _tiny("demo_01"), _tiny("demo_02")], out)
    demos.write_demonstrations([_tiny("demo_00"), _tiny("demo_01")], out)
    assert sorted(p.name for p in out.iterdir()) == [
        "demo_00.csv", "demo_00.json", "demo_01.csv", "demo_01.json"]
    assert [p.name for p in tmp_path.iterdir()] == ["set"]


def test_demonstrate_validates_its_arguments():
    """An unknown task or a scene of the other task is a ValueError naming the field."""
    with pytest.raises(ValueError, match="task"):
        demos.demonstrate("baking", tasks.nominal_scene("sugar"), np.random.default_rng(0))
    with pytest.raises(ValueError, match="scene.task"):
        demos.demonstrate("sugar", tasks.nominal_scene("cleaning"), np.random.default_rng(0))
    with pytest.raises(ValueError, match="n:"):
        demos.generate("sugar", n=0)


def test_bowl_placements_are_uniform_in_the_disc():
    """Sampled bowl positions stay in the disc, fill it (mean squared radius R^2/2) and keep the cup."""
    rng = np.random.default_rng(3)
    xy = np.array([tasks.sample_sugar_scene(rng).landmarks["bowl"].position[:2]
                   for _ in range(400)]) - tasks.NOMINAL_BOWL.position[:2]
    r2 = (xy ** 2).sum(axis=1)
    R = tasks.SUGAR_BOWL_RADIUS
    assert r2.max() <= (R + 1e-4) ** 2
    assert abs(r2.mean() / (R * R / 2) - 1) < 0.15


# --- sugar grains ---------------------------------------------------------------------------

def test_a_demonstration_delivers_the_sugar(sugar):
    """Judged with the fast grain judge, a demonstration puts >= 80% of the grains in the cup, spills none."""
    d = sugar[0]
    r = simulate_sugar(_scene_of(d), d.t, d.q, d.phases["scoop"][1], judge="fast")
    assert r.n_grains == len(sim.spoon_fill()) == r.in_cup + r.in_spoon + r.in_bowl + r.spilled
    assert r.cup_fraction >= 0.8 and r.spilled == 0


def test_grains_stay_in_a_level_spoon_and_spill_from_a_tipped_one(sugar):
    """Held level, or rolled 5 deg mid-carry, the spoon keeps the sugar; rolled past 60 deg it spills."""
    d = sugar[1]
    m = _phase(d, "carry")
    k = np.flatnonzero(m)[len(np.flatnonzero(m)) // 2]
    t = np.arange(100) / 50.0
    a, b = d.phases["carry"]
    bump = np.sin(np.pi * np.clip((d.t - (a + 0.3 * (b - a))) / (0.4 * (b - a)), 0.0, 1.0)) ** 2
    with sim.World(_scene_of(d)) as world:
        hold = simulate_sugar(world, t, np.repeat(d.q[k][None], 100, axis=0), 0.0, settle=0.5)
        assert hold.in_spoon == hold.n_grains == len(sim.spoon_fill())
        # The wrist (about the forearm axis) rolls the spoon bowl in the middle of the carry.
        out = {}
        for amp in (5.0, 75.0, 120.0):
            q = d.q.copy()
            q[:, 5] = np.clip(q[:, 5] + np.radians(amp) * bump, robot.LOWER[5], robot.UPPER[5])
            out[amp] = (np.degrees(demos.bowl_normal_tilt(q[m]).max()),
                        simulate_sugar(world, d.t, q, d.phases["scoop"][1]))
    tilt, r = out[5.0]
    assert tilt < 10 and r.spilled == 0 and r.cup_fraction >= 0.8
    tilt, r = out[75.0]
    assert tilt > 60 and r.spilled_fraction > 0.05                 # judged a spill
    tilt, r = out[120.0]                                            # the wrist at its limit
    assert tilt > 80 and r.spilled_fraction > 0.5 and r.cup_fraction < 0.5


# --- keyframes and reach ---------------------------------------------------------------------

def test_vectorised_spoon_targets_match_the_single_pose_version():
    """tasks.spoon_pose_targets on N poses equals tasks.spoon_targets pose by pose."""
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(0.1, 0.4, (20, 3)), rng.uniform(-np.pi, np.pi, (20, 3))])
    pts, up = tasks.spoon_pose_targets(P)
    for i, p in enumerate(P):
        one_pts, one_up = tasks.spoon_targets(p[:3], *p[3:])
        assert np.allclose(pts[i], one_pts, atol=1e-12) and np.allclose(up[i], one_up, atol=1e-12)
    d = pts[:, 1] - pts[:, 0]
    assert np.allclose(np.linalg.norm(d, axis=1), robot.SPOON_LENGTH)   # rigid handle
    assert np.allclose(np.linalg.norm(up, axis=1), 1.0)
    assert np.allclose((d * up).sum(axis=1), 0.0, atol=1e-12)             # normal ⟂ handle


def test_sugar_keyframes_sit_where_the_task_says():
    """Dip below the bowl's rim, lift level above it, carry via between bowl and cup, pour at the cup."""
    scene = tasks.nominal_scene("sugar")
    k = tasks.sugar_keyframes(scene, np.radians(5.0), np.radians(55.0), np.radians(55.0),
                              carry_height=0.12)
    bowl, cup = scene.landmarks["bowl"].position, scene.landmarks["cup"].position
    vessels = {v.name: (v, pose) for v, pose in scene.vessels()}
    bowl_v, cup_v = vessels["bowl"][0], vessels["cup"][0]
    rim = bowl[2] + bowl_v.height
    assert k["dip"][2] < rim and np.hypot(*(k["dip"][:2] - bowl[:2])) < bowl_v.radius
    assert k["lift"][2] > rim and k["lift"][4] == pytest.approx(0.0) and k["lift"][5] == 0.0
    mid = 0.5 * (bowl + cup)
    assert np.allclose(k["carry"][:2], mid[:2]) and k["carry"][2] == pytest.approx(
        scene.table.height + 0.12)
    # pouring, the tip reaches over the cup's rim (within 1 cm of it) and stays above it
    assert np.hypot(*(k["pour"][:2] - cup[:2])) < cup_v.radius + 0.01
    assert k["pour"][2] > cup[2] + cup_v.height
    assert abs(k["pour"][5]) > np.radians(60)                                # the spoon bowl rolled over
    assert k["above_cup"][4] == 0.0 and k["above_cup"][5] == 0.0              # level above the cup


def test_the_bowl_is_reachable_all_over_its_placement_disc():
    """Bowl placements at the rim of the demonstrations' disc still have feasible scoop headings."""
    rng = np.random.default_rng(1)
    base = tasks.nominal_scene("sugar")
    nominal = tasks.NOMINAL_BOWL.position
    for a in np.radians([0.0, 90.0, 180.0, 270.0]):
        xy = nominal[:2] + tasks.SUGAR_BOWL_RADIUS * np.array([np.cos(a), np.sin(a)])
        scene = base.with_landmark("bowl", Pose([*xy, nominal[2]]))
        assert len(demos.bowl_headings(scene, rng)) > 0, np.degrees(a)


def test_demonstrations_accelerate_the_spoon_less_than_the_execution_limit(sugar):
    """The executed plans' tool-acceleration cap (planning.MAX_TOOL_ACCEL) is above what the
    demonstrator did (smoothed over 0.2 s), so it never asks for gentler motion than taught."""
    from scipy.signal import savgol_filter

    from dgmp import planning

    for d in sugar:
        P = robot.tool_points(d.q, "spoon").reshape(len(d.q), -1)
        a = savgol_filter(P, 11, 3, deriv=2, delta=d.t[1] - d.t[0], axis=0).reshape(len(P), -1, 3)
        assert np.linalg.norm(a, axis=2).max() < planning.MAX_TOOL_ACCEL, d.name
