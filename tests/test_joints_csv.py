"""One reader and one writer of the t,<joint names> CSV of demonstrations and plans."""

import json

import numpy as np
import pytest

from dgmp import planning
from dgmp.learning import demos
from dgmp.world import robot
from dgmp.world.joints_csv import joints_csv_text, read_joints_csv

REST = [f"{v}" for v in robot.REST_Q]
BAD = {
    "time": f"t,{','.join(robot.JOINT_NAMES)}\n0.0,{','.join(REST)}\n0.0,{','.join(REST)}\n",
    "limit": f"t,{','.join(robot.JOINT_NAMES)}\n0.0,{','.join(REST)}\n0.1,{','.join(REST[:5])},9.0\n",
    "field": f"t,{','.join(robot.JOINT_NAMES)}\n0.0,{','.join(REST)}\n0.1,{','.join(REST[:5])}\n",
}


def test_write_then_read_gives_the_trajectory_back_at_the_written_decimals(tmp_path):
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.01, 0.1, 20))
    q = rng.uniform(robot.LOWER, robot.UPPER, (20, 6))
    path = tmp_path / "x.csv"
    path.write_text(joints_csv_text(t, q, t_decimals=4, q_decimals=6))
    t2, q2 = read_joints_csv(path)
    assert np.abs(t2 - t).max() <= 5e-5 and np.abs(q2 - q).max() <= 5e-7


def test_columns_in_any_order_are_read_in_the_robot_s_order(tmp_path):
    order = list(reversed(robot.JOINT_NAMES))
    rows = [[0.0, *robot.REST_Q[::-1]], [0.1, *robot.REST_Q[::-1]]]
    path = tmp_path / "x.csv"
    path.write_text("\ufeff" + ",".join(["t", *order]) + "\r\n"
                    + "".join(",".join(map(str, r)) + "\r\n" for r in rows) + "\r\n")
    _, q = read_joints_csv(path)
    assert np.allclose(q, robot.REST_Q)


@pytest.mark.parametrize("kind", sorted(BAD))
def test_demonstrations_and_plans_refuse_a_bad_file_with_the_same_message(tmp_path, kind):
    """The demonstration reader and the plan reader are the one reader: same file, same error
    (apart from the file's name)."""
    (tmp_path / "a.csv").write_text(BAD[kind])
    (tmp_path / "a.json").write_text(json.dumps({"task": "sugar", "landmarks": {
        "bowl": {"position": [0.25, -0.1, 0.24], "quaternion": [0, 0, 0, 1]}}}))
    with pytest.raises(ValueError) as as_demo:
        demos.read_demonstration(tmp_path / "a.csv")
    with pytest.raises(ValueError) as as_plan:
        planning.read_plan_csv(tmp_path / "a.csv")
    assert str(as_demo.value) == str(as_plan.value) and "a.csv: row 3" in str(as_plan.value)


def test_the_writer_refuses_what_the_reader_would(tmp_path):
    with pytest.raises(ValueError, match="increase"):
        joints_csv_text([0.0, 0.0], np.zeros((2, 6)))
    with pytest.raises(ValueError, match="shape"):
        joints_csv_text([0.0], np.zeros((1, 5)))
