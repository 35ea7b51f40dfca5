"""Animations of executed plans (dgmp.study.render) and the `dgmp render` command."""

from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

import planning_fixtures as pf
from dgmp import planning
from dgmp.study import cli, render
from dgmp.world import tasks
from dgmp.world.scene import write_scene

T = 60
DT = 0.1
SIZE = (96, 72)
DEMOS = Path(__file__).resolve().parents[1] / "data" / "demos" / "sugar"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A jar scene and a 6 s carry plan (the planning tests' hand-built path), as files."""
    folder = tmp_path_factory.mktemp("render")
    scene = write_scene(pf.jar_scene(), folder / "scene.json")
    plan = planning.write_plan_csv(folder / "plan.csv", DT * np.arange(T), pf.carry_path(T))
    return scene, plan


def test_dgmp_render_writes_a_gif_whose_frames_differ(files, tmp_path):
    """`dgmp render` writes a GIF that imageio reads back: one frame per 1/fps s of the
    execution, of the asked size, and consecutive frames differ as the arm moves."""
    scene, plan = files
    out = tmp_path / "run.gif"
    status = cli.main(["render", "--scene", str(scene), "--plan", str(plan), "--out", str(out),
                       "--size", "96x72", "--fps", "4", "--speed", "2"])
    assert status == 0
    frames = iio.imread(out, index=None)
    assert frames.shape[0] == len(render.frame_times(DT * np.arange(T), 4, 2)) == 13
    assert frames.shape[1:3] == (72, 96)
    moved = [np.abs(a.astype(int) - b.astype(int)).max() for a, b in zip(frames, frames[1:])]
    assert min(moved) > 0
    assert not list(tmp_path.glob(".run*"))                   # no temporary file left


def test_a_plan_that_stands_still_gives_equal_frames(tmp_path):
    """Negative control of the test above: a plan holding one pose renders identical frames,
    which the GIF writer merges into one (so a frame count checks that frames differ)."""
    q = np.repeat(pf.carry_path(T)[:1], 5, axis=0)
    scene = tasks.nominal_scene("sugar")
    _, images = render.execution_frames(scene, np.arange(5.0), q, times=np.arange(5.0),
                                        cam=render.camera("front", SIZE))
    assert len(images) == 5 and all(np.array_equal(images[0], im) for im in images)
    out = render.render_plan(scene, np.arange(5.0), q, tmp_path / "still.gif", size=SIZE, fps=1)
    assert len(iio.imread(out, index=None)) == 1


def test_mp4_is_readable_with_one_frame_per_step(files, tmp_path):
    """An MP4 (ffmpeg of imageio-ffmpeg) reads back with the frame count and size written."""
    scene, plan = files
    t, q = planning.read_plan_csv(plan)
    out = render.render_plan(pf.jar_scene(), t, q, tmp_path / "run.mp4", size=SIZE, fps=4,
                             speed=2)
    frames = iio.imread(out, index=None, plugin="FFMPEG")
    assert frames.shape == (13, 72, 96, 3)
    assert np.abs(np.diff(frames.astype(int), axis=0)).max(axis=(1, 2, 3)).min() > 0


def test_sugar_appears_only_after_the_scoop_fills_the_spoon():
    """With the sugar, the frames from the moment the demonstration's scoop fills the spoon on
    show grains (differ from the robot alone); the frames before it are the same as without."""
    from dgmp.learning import demos
    from dgmp.judging import evaluate
    from dgmp.world.scene import Scene

    d = demos.load_demonstrations(DEMOS)[0]
    scene = Scene("sugar", dict(d.landmarks), (), tasks.nominal_scene("sugar").table)
    T_, Q = evaluate.densified(d.t, d.q)
    fill = float(T_[evaluate.scoop_exit_index(scene, Q)])
    times = np.array([fill - 0.5, fill + 0.05, fill + 0.3])
    cam = render.camera("close", SIZE)
    _, plain = render.execution_frames(scene, d.t, d.q, times=times, cam=cam)
    _, sugar = render.execution_frames(scene, d.t, d.q, times=times, cam=cam, sugar=True)
    assert np.array_equal(plain[0], sugar[0])                  # before the scoop
    assert not np.array_equal(plain[1], sugar[1])              # the grains, just scooped


@pytest.mark.parametrize("argv, message", [
    (["--out", "{tmp}/run.png"], r"--out: expected a file ending in \.gif or \.mp4"),
    (["--out", "{tmp}/run.gif", "--size", "96"], r"--size: expected WIDTHxHEIGHT"),
    (["--out", "{tmp}/run.gif", "--size", "8x8"], r"--size: expected \(width, height\)"),
    (["--out", "{tmp}/run.gif", "--camera", "drone"], r"--camera: expected one of front"),
    (["--out", "{tmp}/run.gif", "--fps", "0"], r"argument --fps: expected a finite number > 0"),
    (["--out", "{tmp}/run.mp4", "--size", "97x72"], r"size: MP4 needs an even width"),
    (["--out", "{tmp}/run.gif", "--sugar"], r"sugar: the plan never scoops"),
])
def test_bad_render_arguments_exit_2_and_write_nothing(files, tmp_path, capsys, argv, message):
    """Each bad argument of `dgmp render` exits 2 with a message naming it; no file appears."""
    import re

    scene, plan = files
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    status = cli.main(["render", "--scene", str(scene), "--plan", str(plan), *argv])
    assert status == 2
    assert re.search(message, capsys.readouterr().err)
    assert list(tmp_path.iterdir()) == []


def test_render_cameras_of_the_cli_are_the_simulators():
    """The camera names `dgmp render` offers are exactly dgmp.world.sim.CAMERAS."""
    from dgmp.world import sim

    assert sorted(cli.RENDER_CAMERAS) == sorted(sim.CAMERAS)


def _title_overlaps(fig) -> int:
    """Pairs of axes titles whose drawn boxes overlap."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = [ax.title.get_window_extent(renderer) for ax in fig.axes if ax.get_title()]
    return sum(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])


def test_snapshot_grid_titles_do_not_overlap():
    """Chapter 6's grid (method, status and time per panel, four per row) keeps its titles
    apart; the same titles unwrapped overlap (the check can fail)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from dgmp.study import plots

    images = [np.full((360, 480, 3), 200, np.uint8)] * 8
    titles = [f"{label}, t = {s:.1f} s" for label in ("mean trajectory (collision: bowl, jar)",
                                                    "DGMP (MC-RRM) (success)")
              for s in (12.3, 15.6, 18.9, 22.2)]
    fig = plots.robot_renders(images, titles, ncols=4, width=3.0)
    FigureCanvasAgg(fig)
    assert _title_overlaps(fig) == 0
    for ax, title in zip(fig.axes, titles):
        ax.set_title(title, fontsize=10)                      # as before: one line each
    assert _title_overlaps(fig) > 0
    rows = plots.robot_renders(images, [f"t = {s}" for s in range(8)], ncols=4, width=3.0,
                               row_titles=["mean trajectory: collision: bowl, jar", "DGMP"])
    FigureCanvasAgg(rows)
    assert _title_overlaps(rows) == 0
    with pytest.raises(ValueError, match="row_titles: expected 2"):
        plots.robot_renders(images, ncols=4, row_titles=["one"])


def test_case_animations_show_each_saved_plan_of_an_experiment(tmp_path):
    """case_animations: one readable GIF per method whose plan the experiment saved, titled
    with the method and its status; animation_html embeds them all."""
    from dgmp.study import experiment as ex

    model = pf.hand_model(pf.carry_path(T))
    scene = pf.jar_scene()
    df = ex.run([("jar", scene)], model, methods=("mean", "rrt"), samples=300, jobs=1,
                progress=False, judge="contact", feasibility_samples=0,
                plans_dir=tmp_path / "plans")
    status = dict(zip(df["method"], df["status"]))
    paths = render.case_animations(scene, tmp_path / "plans", "jar", ("mcrrm", "mean", "rrt"),
                                   tmp_path / "gifs", status=status, size=SIZE, fps=2, speed=4)
    assert list(paths) == ["mean trajectory: collision: jar", f"RRT: {status['rrt']}"]
    for path in paths.values():
        assert len(iio.imread(path, index=None)) > 2
    html = render.animation_html(paths).data
    assert html.count('<img src="data:image/gif;base64,') == 2 and "RRT: " in html
