"""The joint-trajectory CSV of demonstrations and plans: ``t,<joint names>``, one row per
configuration, seconds and radians.

:func:`read_joints_csv` is the one reader of both formats
(:func:`dgmp.learning.demos.read_demonstration`, :func:`dgmp.planning.read_plan_csv`) and
:func:`joints_csv_text` the one writer. The columns after ``t`` may come in any order; a file
from a spreadsheet (a UTF-8 byte-order mark, CRLF line ends, trailing blank lines) is read as
it is.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from dgmp.world import robot
from dgmp.world.scene import read_text_file

__all__ = ["LIMIT_TOLERANCE", "joints_csv_text", "read_joints_csv"]

LIMIT_TOLERANCE = 1e-9
"""Radians: rounding in a CSV must not turn a joint-limit value into an error."""


def joints_csv_text(t, q, t_decimals: int = 6, q_decimals: int = 9) -> str:
    """The CSV text of a timed joint trajectory.

    Parameters
    ----------
    t : array_like, shape (K,)
        Seconds, finite and strictly increasing.
    q : array_like, shape (K, 6)
        Radians, finite, in the order of ``robot.JOINT_NAMES``.
    t_decimals, q_decimals : int
        Decimals written for the times and the angles.

    Raises
    ------
    ValueError
        For misshaped arrays, NaN or infinite values, times that do not increase.
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    n = len(robot.JOINT_NAMES)
    if q.ndim != 2 or q.shape[1] != n or len(q) == 0:
        raise ValueError(f"q: expected shape (K, {n}) with K >= 1, got {q.shape}")
    if t.shape != (len(q),):
        raise ValueError(f"t: expected shape ({len(q)},), got {t.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        raise ValueError("t/q: contain NaN or infinite values")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t: times must increase strictly")
    lines = [",".join(("t", *robot.JOINT_NAMES))]
    lines += [f"{ti:.{t_decimals}f}," + ",".join(f"{v:.{q_decimals}f}" for v in qi)
              for ti, qi in zip(t, q)]
    return "\n".join(lines) + "\n"


def read_joints_csv(path, what: str = "joint trajectory (CSV)") -> tuple[np.ndarray, np.ndarray]:
    """Read and validate a ``t,<joint names>`` CSV.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file is, for the error messages (``"demonstration CSV"``).

    Returns
    -------
    t : ndarray, shape (K,)
        Seconds, strictly increasing, K >= 2.
    q : ndarray, shape (K, 6)
        Radians in the order of ``robot.JOINT_NAMES``, clipped to the joint limits (values
        within :data:`LIMIT_TOLERANCE` outside them are accepted).

    Raises
    ------
    ValueError
        Naming the file and the row (1-based, the header is row 1) or column: a missing file
        or one that is not UTF-8 text, a header that is not ``t`` plus each joint name once, a
        row with the wrong number of fields, a value that is not a finite number, times that
        do not increase, an angle outside the joint limits, fewer than 2 rows.
    """
    path = Path(path)
    text = read_text_file(path, what)
    rows = list(csv.reader(io.StringIO(text, newline="")))        # \n or \r\n line ends
    while rows and not "".join(rows[-1]).strip():                  # trailing blank lines
        rows.pop()
    if not rows:
        raise ValueError(f"{path}: empty file, expected a header 't,{','.join(robot.JOINT_NAMES)}'")
    header = [h.strip() for h in rows[0]]
    if header[0] != "t":
        raise ValueError(f"{path}: row 1, column 1: expected 't' (seconds), got {header[0]!r}")
    unknown = [h for h in header[1:] if h not in robot.JOINT_NAMES]
    if unknown:
        raise ValueError(f"{path}: unknown joint column(s) {unknown}; "
                         f"expected {list(robot.JOINT_NAMES)}")
    missing = [j for j in robot.JOINT_NAMES if j not in header]
    if missing:
        raise ValueError(f"{path}: missing joint column(s) {missing}")
    if len(set(header)) != len(header):
        raise ValueError(f"{path}: repeated column names in header {header}")
    data = np.empty((len(rows) - 1, len(header)))
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ValueError(f"{path}: row {i} has {len(row)} fields, expected {len(header)}")
        for k, value in enumerate(row):
            try:
                data[i - 2, k] = float(value)
            except ValueError:
                raise ValueError(f"{path}: row {i}, column '{header[k]}': "
                                 f"not a number ({value.strip()!r})") from None
            if not math.isfinite(data[i - 2, k]):
                raise ValueError(f"{path}: row {i}, column '{header[k]}': "
                                 f"{value.strip()} is not a finite number")
    if len(data) < 2:
        raise ValueError(f"{path}: {len(data)} row(s) of joint angles; need at least 2")
    t = data[:, 0]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        raise ValueError(f"{path}: row {bad[0] + 3}, column 't': {t[bad[0] + 1]} does not "
                         f"increase (previous {t[bad[0]]})")
    q = data[:, [header.index(j) for j in robot.JOINT_NAMES]]
    for k, name in enumerate(robot.JOINT_NAMES):
        out = np.flatnonzero((q[:, k] < robot.LOWER[k] - LIMIT_TOLERANCE)
                             | (q[:, k] > robot.UPPER[k] + LIMIT_TOLERANCE))
        if out.size:
            raise ValueError(f"{path}: row {out[0] + 2}, column '{name}': {q[out[0], k]} "
                             f"outside the joint limits [{robot.LOWER[k]}, {robot.UPPER[k]}]")
    return t, np.clip(q, robot.LOWER, robot.UPPER)
