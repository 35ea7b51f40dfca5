"""Animations of executed plans: PyBullet's renderer (headless), written by imageio.

A plan (``PLAN.csv``: seconds and joint angles, :func:`dgmp.planning.read_plan_csv`) is shown at
evenly spaced moments of its execution (:func:`execution_frames`): the robot is posed at the joint
angles interpolated linearly in time and rendered with :meth:`dgmp.world.sim.World.render`. With the
sugar, the frames from the moment the plan's scoop fills the spoon
(:func:`dgmp.judging.evaluate.scoop_exit_index`) on come from the reference grain simulation itself
(:func:`dgmp.judging.sugar.simulate_sugar` with ``render_at``), so the grains are where the physics
put them.  :func:`write_animation` writes the frames as a GIF (pillow) or an MP4 (the ffmpeg binary
of the ``imageio-ffmpeg`` wheel), atomically.  This is ``dgmp render``; the chapters use
:func:`plan_animations` and :func:`animation_html`.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np

from dgmp.files import atomic_path
from dgmp.world import robot
from dgmp.world.scene import Scene

__all__ = ["FORMATS", "camera", "frame_times", "execution_frames", "write_animation",
           "render_plan", "plan_animations", "case_animations", "case_snapshots",
           "animation_html"]

FORMATS = (".gif", ".mp4")
"""File types :func:`write_animation` writes."""


def camera(name="front", size=None):
    """A camera of :data:`dgmp.world.sim.CAMERAS` (or a :class:`dgmp.world.sim.Camera`), resized.

    Parameters
    ----------
    name : str or dgmp.world.sim.Camera
    size : (int, int), optional
        (width, height) in pixels; default the camera's.

    Returns
    -------
    dgmp.world.sim.Camera

    Raises
    ------
    ValueError
        For an unknown camera name or a size that is not two positive integers.
    """
    from dgmp.world import sim

    if isinstance(name, str):
        if name not in sim.CAMERAS:
            raise ValueError(f"camera: expected one of {sorted(sim.CAMERAS)}, got {name!r}")
        cam = sim.CAMERAS[name]
    else:
        cam = name
    if size is None:
        return cam
    w, h = size
    if int(w) != w or int(h) != h or w < 16 or h < 16:
        raise ValueError(f"size: expected (width, height) of at least 16 pixels, got {size!r}")
    return dataclasses.replace(cam, width=int(w), height=int(h))


def frame_times(t, fps: float = 10.0, speed: float = 1.0) -> np.ndarray:
    """The moments of the execution shown by an animation.

    Parameters
    ----------
    t : array_like, shape (K,)
        Seconds of the plan, increasing.
    fps : float
        Frames per second of the animation, > 0.
    speed : float
        Seconds of execution per second of animation, > 0.

    Returns
    -------
    ndarray, shape (F,)
        Seconds from ``t[0]`` every ``speed / fps`` s; the last is ``t[-1]``.
    """
    t = np.asarray(t, float)
    if not fps > 0:
        raise ValueError(f"fps: expected a positive number, got {fps!r}")
    if not speed > 0:
        raise ValueError(f"speed: expected a positive number, got {speed!r}")
    step = speed / fps
    times = np.arange(t[0], t[-1], step)
    return np.append(times, t[-1])


def _interpolate(t: np.ndarray, q: np.ndarray, times: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(times, t, q[:, j]) for j in range(q.shape[1])], axis=1)


def execution_frames(scene: Scene, t, q, tool: str | None = None, times=None,
                     cam="front", sugar: bool = False) -> tuple[np.ndarray, list[np.ndarray]]:
    """Rendered images of a plan's execution.

    Parameters
    ----------
    scene : Scene
    t : array_like, shape (K,)
        Seconds, strictly increasing.
    q : array_like, shape (K, 6)
        Joint angles, radians.
    tool : str, optional
        Default the task's tool.
    times : array_like, shape (F,), optional
        Moments to show, seconds (default :func:`frame_times` of ``t``).
    cam : str or dgmp.world.sim.Camera
        Camera (:func:`camera`).
    sugar : bool
        Show the grains (sugar scenes): the reference grain simulation from the moment the
        plan's scoop fills the spoon.

    Returns
    -------
    times : ndarray, shape (F,)
        Seconds shown.
    images : list of ndarray of uint8, shape (H, W, 3)
        One RGB image per moment.

    Raises
    ------
    ValueError
        For malformed ``t``/``q``, or ``sugar`` with a plan that never scoops or in a scene
        without sugar.
    """
    from dgmp.judging import evaluate
    from dgmp.judging.sugar import simulate_sugar
    from dgmp.world import sim

    t = np.asarray(t, float)
    q = robot.as_batch(q)
    if t.shape != (len(q),) or len(t) < 2 or not np.all(np.diff(t) > 0):
        raise ValueError(f"t: expected {len(q)} strictly increasing times, got shape {t.shape}")
    times = frame_times(t) if times is None else np.asarray(times, float)
    cam = camera(cam)
    with sim.World(scene, tool) as world:
        if sugar and scene.task != "sugar":
            raise ValueError(f"sugar: only the sugar task has sugar, the scene is "
                             f"{scene.task!r}")
        fill = None
        if sugar:
            T, Q = evaluate.densified(t, q)
            k = evaluate.scoop_exit_index(scene, Q, world.tool.name)
            if k is None:
                raise ValueError("sugar: the plan never scoops (its spoon never leaves the "
                                 "sugar bed opening upward), so the spoon holds no sugar")
            fill = float(T[k])
        later = (times >= fill) if sugar else np.zeros(len(times), bool)
        images = [world.render(qk, cam) for qk in _interpolate(t, q, times[~later])]
        if later.any():
            res = simulate_sugar(world, t, q, fill, judge="reference",
                                     render_at=times[later], camera=cam)
            images += list(res.images)
    if len(images) != len(times):
        raise RuntimeError(f"rendered {len(images)} of {len(times)} frames")
    return times, images


def write_animation(path, images, fps: float = 10.0) -> Path:
    """Write frames as an animated GIF or an MP4, atomically (temporary file, then rename).

    Parameters
    ----------
    path : str or Path
        Ends in ``.gif`` (pillow; loops) or ``.mp4`` (H.264 by ffmpeg; even width and height).
    images : sequence of ndarray of uint8, shape (H, W, 3)
        Frames of one size.
    fps : float
        Frames per second.

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        For another file type, no frames, frames of different sizes, or odd sizes for MP4.
    """
    import imageio.v3 as iio

    path = Path(path)
    kind = path.suffix.lower()
    if kind not in FORMATS:
        raise ValueError(f"out: expected a file ending in {' or '.join(FORMATS)}, got {path}")
    frames = [np.asarray(im, dtype=np.uint8) for im in images]
    if not frames:
        raise ValueError("images: no frames")
    if len({f.shape for f in frames}) != 1 or frames[0].ndim != 3:
        raise ValueError(f"images: expected frames of one (H, W, 3) shape, got "
                         f"{sorted({f.shape for f in frames})}")
    h, w = frames[0].shape[:2]
    if kind == ".mp4" and (h % 2 or w % 2):
        raise ValueError(f"size: MP4 needs an even width and height, got {w}x{h}")
    if not fps > 0:
        raise ValueError(f"fps: expected a positive number, got {fps!r}")
    with atomic_path(path, kind) as tmp:
        if kind == ".gif":
            iio.imwrite(tmp, np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)
        else:
            iio.imwrite(tmp, np.stack(frames), plugin="FFMPEG", extension=".mp4", fps=fps,
                        codec="libx264", macro_block_size=2, quality=7)
    return path


def render_plan(scene: Scene, t, q, out, tool: str | None = None, cam="front", size=None,
                fps: float = 10.0, speed: float = 1.0, sugar: bool = False) -> Path:
    """Render a plan's execution into an animation file (``dgmp render``).

    Parameters
    ----------
    scene : Scene
    t : array_like, shape (K,)
        Seconds.
    q : array_like, shape (K, 6)
        Radians.
    out : str or Path
        ``.gif`` or ``.mp4``.
    tool : str, optional
    cam : str or dgmp.world.sim.Camera
    size : (int, int), optional
        (width, height), pixels.
    fps : float
        Frames per second.
    speed : float
        Seconds of execution per second of animation.
    sugar : bool
        As :func:`execution_frames`.

    Returns
    -------
    Path
    """
    if Path(out).suffix.lower() not in FORMATS:      # before the rendering, not after
        raise ValueError(f"out: expected a file ending in {' or '.join(FORMATS)}, got {out}")
    times = frame_times(t, fps, speed)
    _, images = execution_frames(scene, t, q, tool, times, camera(cam, size), sugar)
    return write_animation(out, images, fps)


def plan_animations(scene: Scene, plans: dict, folder, stem: str, cam="front", size=(320, 240),
                    fps: float = 8.0, speed: float = 2.0, sugar: bool = False,
                    tool: str | None = None) -> dict[str, Path]:
    """One GIF per plan of a scene, e.g. chapter 6's case executed by DGMP, the mean trajectory
    and RRT, or chapter 7's wipe.

    Parameters
    ----------
    scene : Scene
    plans : dict of str to dict
        By name: ``t`` (K,) seconds and ``q`` (K, 6) radians (e.g.
        :func:`dgmp.planning.load_plan` of a saved plan).
    folder : str or Path
        Where to write ``<stem>-<name>.gif``.
    stem : str
    cam, size, fps, speed, sugar, tool
        As :func:`render_plan`.

    Returns
    -------
    dict of str to Path
        The files, by plan name, in the order of ``plans``.
    """
    out = {}
    for name, p in plans.items():
        safe = re.sub(r"[^A-Za-z0-9_]+", "-", str(name)).strip("-")
        out[name] = render_plan(scene, p["t"], p["q"], Path(folder) / f"{stem}-{safe}.gif",
                                tool=tool, cam=cam, size=size, fps=fps, speed=speed,
                                sugar=sugar)
    return out


def _method_title(method: str, status=None) -> str:
    """``"<method label>: <status>"`` (the label alone without a status for ``method``)."""
    from dgmp.study import experiment

    label = experiment.METHOD_LABELS.get(method, method)
    return f"{label}: {status[method]}" if status and method in status else label


def case_animations(scene: Scene, plans_dir, case_id: str, methods, folder, status=None,
                    sugar: bool = False, **options) -> dict[str, Path]:
    """GIFs of one case of an experiment, one per method, from the plans it saved.

    Parameters
    ----------
    scene : Scene
        The case's scene.
    plans_dir : str or Path
        Where :func:`dgmp.study.experiment.run` saved the plans (``<case>-<method>.npz``).
    case_id : str
    methods : sequence of str
        Methods to show, in order; those without a saved plan (unsolved) are left out.
    folder : str or Path
        Where to write ``<case>-<method>.gif``.
    status : dict of str to str, optional
        Each method's row status (e.g. ``"collision: jar"``), added to its title.
    sugar : bool
        Show the grains (:func:`execution_frames`).
    **options
        Of :func:`plan_animations` (``cam``, ``size``, ``fps``, ``speed``).

    Returns
    -------
    dict of str to Path
        By title (``"DGMP (MC-RRM): success"``), for :func:`animation_html`.
    """
    from dgmp import planning

    out = {}
    for method in methods:
        path = planning.plan_path(plans_dir, case_id, method)
        if not path.exists():
            continue
        files = plan_animations(scene, {method: planning.load_plan(path)}, folder, case_id,
                                sugar=sugar, **options)
        out[_method_title(method, status)] = files[method]
    return out


def case_snapshots(scene: Scene, plans_dir, case_id: str, methods, status=None,
                   moments=(0.25, 0.5, 0.75, 1.0), cam="front", tool: str | None = None):
    """Snapshots of one case's executions, a row per method, after each plan's scoop.

    Parameters
    ----------
    scene : Scene
    plans_dir : str or Path
        Where :func:`dgmp.study.experiment.run` saved the plans (``<case>-<method>.npz``).
    case_id : str
    methods : sequence of str
        In row order; methods without a saved plan, or whose plan never scooped (no
        ``fill_time``), are left out.
    status : dict of str to str, optional
        Each method's row status, added to its row title.
    moments : sequence of float
        Fractions of the time from the scoop to the end of the execution.
    cam : str or dgmp.world.sim.Camera
    tool : str, optional

    Returns
    -------
    images : list of ndarray
        ``len(moments)`` per shown method, row by row.
    titles : list of str
        ``"t = ... s"`` per image.
    rows : list of str
        ``"<method label>: <status>"`` per shown method (for ``plots.robot_renders``).
    """
    from dgmp import planning

    images, titles, rows = [], [], []
    for method in methods:
        path = planning.plan_path(plans_dir, case_id, method)
        if not path.exists():
            continue
        p = planning.load_plan(path)
        fill = float(p.get("fill_time", np.nan))
        if not np.isfinite(fill):
            continue
        times = fill + np.asarray(moments, float) * (p["t"][-1] - fill)
        _, shots = execution_frames(scene, p["t"], p["q"], tool, times, cam)
        images += shots
        titles += [f"t = {s:.1f} s" for s in times]
        rows.append(_method_title(method, status))
    return images, titles, rows


def animation_html(paths: dict, width: int = 320):
    """Animations side by side with their titles, for a notebook (and the built book).

    Parameters
    ----------
    paths : dict of str to Path
        GIF files by title (:func:`plan_animations`).
    width : int
        Width of each, pixels.

    Returns
    -------
    IPython.display.HTML
        The GIFs embedded (base64), so the page needs no other file.
    """
    import base64
    import html

    from IPython.display import HTML

    cells = []
    for title, path in paths.items():
        data = base64.b64encode(Path(path).read_bytes()).decode()
        cells.append(f'<figure style="display:inline-block;margin:0 8px 8px 0;width:{width}px">'
                     f'<img src="data:image/gif;base64,{data}" width="{width}" '
                     f'alt="{html.escape(str(title))}"/>'
                     f'<figcaption style="font-size:90%;text-align:center">'
                     f'{html.escape(str(title))}</figcaption></figure>')
    return HTML("<div>" + "".join(cells) + "</div>")
