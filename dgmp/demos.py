"""Kinesthetic demonstrations: the data type, its files, and the synthetic demonstrator.

A demonstration is what the robot records while a person moves its passive joints through the
task (Sec. 3): the joint angles over time, ``X_i^θ`` (T_i, 6), and the landmark poses sensed in
that demonstration, ``(R_ji, o_ji)``.

Files (the format of ``DESIGN.md``)
-----------------------------------
One CSV per demonstration with the header ``t,<joint names>`` (seconds, radians), and a JSON
sidecar of the same stem: ``{"task": ..., "tool": ..., "landmarks": {"bowl": {"position": [x, y,
z], "quaternion": [x, y, z, w]}, ...}}``. ``task`` and ``tool`` are optional (a real recording
may carry only the landmarks); the tool defaults to the task's. Any sample rate and length load.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dgmp import robot, scene

TASK_TOOLS = {"sugar": "spoon", "cleaning": "towel"}
LIMIT_TOLERANCE = 1e-9   # radians: rounding in a CSV must not turn a limit value into an error


@dataclass(frozen=True)
class Demonstration:
    """One recorded demonstration.

    Attributes
    ----------
    t : ndarray, shape (T,)
        Sample times, seconds, strictly increasing.
    q : ndarray, shape (T, 6)
        Joint angles in the order of ``robot.JOINT_NAMES``, radians.
    landmarks : dict of str to scene.Pose
        Landmark poses sensed in this demonstration.
    task : str
        ``"sugar"`` or ``"cleaning"`` (or another task name for real recordings).
    tool : str
        Tool held in the hand, a key of ``robot.TOOLS``.
    name : str
        File stem, e.g. ``"demo_00"``.
    """

    t: np.ndarray
    q: np.ndarray
    landmarks: dict = field(default_factory=dict)
    task: str = "sugar"
    tool: str = "spoon"
    name: str = "demo"


def write_demonstration(demo: Demonstration, directory: str | Path) -> Path:
    """Write ``<name>.csv`` and ``<name>.json`` into ``directory`` (atomically); return the CSV path."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["t", *robot.JOINT_NAMES])
    for ti, qi in zip(demo.t, demo.q):
        writer.writerow([f"{ti:.4f}", *(f"{v:.6f}" for v in qi)])
    sidecar = {"task": demo.task, "tool": demo.tool,
               "landmarks": {k: scene.pose_to_json(p) for k, p in demo.landmarks.items()}}
    csv_path = directory / f"{demo.name}.csv"
    scene.atomic_write_text(directory / f"{demo.name}.json", json.dumps(sidecar, indent=2) + "\n")
    scene.atomic_write_text(csv_path, buf.getvalue())
    return csv_path


def read_demonstration(csv_path: str | Path) -> Demonstration:
    """Read and validate one demonstration (the CSV and its JSON sidecar).

    Raises
    ------
    ValueError
        Naming the file and the row or field: missing sidecar, unknown or missing joint
        columns, non-numeric, NaN or infinite values, non-increasing time, joint values outside
        the robot's limits, fewer than 2 samples.
    """
    csv_path = Path(csv_path)
    sidecar_path = csv_path.with_suffix(".json")
    if not sidecar_path.exists():
        raise ValueError(f"{csv_path}: missing landmark sidecar {sidecar_path.name}")
    with open(csv_path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise ValueError(f"{csv_path}: empty file, expected a header 't,{','.join(robot.JOINT_NAMES)}'")
    header = [h.strip() for h in rows[0]]
    if not header or header[0] != "t":
        raise ValueError(f"{csv_path}: first column must be 't' (seconds), got {header[:1]}")
    unknown = [h for h in header[1:] if h not in robot.JOINT_NAMES]
    if unknown:
        raise ValueError(f"{csv_path}: unknown joint column(s) {unknown}; "
                         f"expected {list(robot.JOINT_NAMES)}")
    missing = [j for j in robot.JOINT_NAMES if j not in header]
    if missing:
        raise ValueError(f"{csv_path}: missing joint column(s) {missing}")
    if len(set(header)) != len(header):
        raise ValueError(f"{csv_path}: repeated column names in header {header}")
    data = np.empty((len(rows) - 1, len(header)))
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ValueError(f"{csv_path}: row {i} has {len(row)} fields, expected {len(header)}")
        for k, value in enumerate(row):
            try:
                data[i - 2, k] = float(value)
            except ValueError:
                raise ValueError(f"{csv_path}: row {i}, column '{header[k]}': "
                                 f"not a number ({value!r})") from None
            if not math.isfinite(data[i - 2, k]):
                raise ValueError(f"{csv_path}: row {i}, column '{header[k]}': "
                                 f"{value} is not a finite number")
    if len(data) < 2:
        raise ValueError(f"{csv_path}: {len(data)} samples; need at least 2")
    t = data[:, 0]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        raise ValueError(f"{csv_path}: row {bad[0] + 3}: time {t[bad[0] + 1]} does not increase "
                         f"(previous {t[bad[0]]})")
    q = data[:, [header.index(j) for j in robot.JOINT_NAMES]]
    for k, name in enumerate(robot.JOINT_NAMES):
        out = np.flatnonzero((q[:, k] < robot.LOWER[k] - LIMIT_TOLERANCE)
                             | (q[:, k] > robot.UPPER[k] + LIMIT_TOLERANCE))
        if out.size:
            raise ValueError(f"{csv_path}: row {out[0] + 2}, column '{name}': {q[out[0], k]} "
                             f"outside the joint limits [{robot.LOWER[k]}, {robot.UPPER[k]}]")
    try:
        side = json.loads(sidecar_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{sidecar_path}: not valid JSON ({exc})") from None
    if not isinstance(side, dict) or not isinstance(side.get("landmarks"), dict):
        raise ValueError(f"{sidecar_path}: field 'landmarks' missing or not an object")
    if not side["landmarks"]:
        raise ValueError(f"{sidecar_path}: field 'landmarks' is empty")
    landmarks = {name: scene.pose_from_json(p, f"{sidecar_path}: landmarks.{name}")
                 for name, p in side["landmarks"].items()}
    task = side.get("task", "sugar")
    tool = side.get("tool", TASK_TOOLS.get(task))
    if tool not in robot.TOOLS:
        raise ValueError(f"{sidecar_path}: field 'tool': {tool!r} is not one of {sorted(robot.TOOLS)}")
    return Demonstration(t=t, q=np.clip(q, robot.LOWER, robot.UPPER), landmarks=landmarks,
                         task=task, tool=tool, name=csv_path.stem)


def load_demonstrations(directory: str | Path) -> list[Demonstration]:
    """Read every ``*.csv`` demonstration in ``directory`` (sorted by name) and validate the set.

    Raises
    ------
    ValueError
        If the folder does not exist, holds fewer than 2 demonstrations, or a file is invalid
        (see :func:`read_demonstration`), or the demonstrations disagree on landmarks or tool.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise ValueError(f"{directory}: not a directory of demonstrations")
    demos = [read_demonstration(p) for p in sorted(directory.glob("*.csv"))]
    if len(demos) < 2:
        raise ValueError(f"{directory}: found {len(demos)} demonstration(s); need at least 2")
    first = demos[0]
    for d in demos[1:]:
        if set(d.landmarks) != set(first.landmarks):
            raise ValueError(f"{directory / d.name}.json: landmarks {sorted(d.landmarks)} differ from "
                             f"{first.name}'s {sorted(first.landmarks)}")
        if d.tool != first.tool:
            raise ValueError(f"{directory / d.name}.json: tool {d.tool!r} differs from "
                             f"{first.name}'s {first.tool!r}")
    return demos
