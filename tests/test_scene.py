"""Tests of dgmp.world.scene and dgmp.world.tasks: JSON IO and validation, vessel geometry, reachable nominal layouts."""

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from dgmp.world import robot, scene, tasks
from dgmp.world.collision import Checker, Primitive
from dgmp.world.scene import BOWL, CUP, Obstacle, Pose, Scene
from dgmp.world.sim import World


def _full_scene(tmp_path) -> Scene:
    """The sugar scene with one obstacle of every shape (the mesh written to tmp_path)."""
    mesh_path = tmp_path / "block.obj"
    trimesh.creation.box(extents=[0.03, 0.04, 0.05]).export(mesh_path)
    q = np.array([0.0, 0.0, np.sin(0.2), np.cos(0.2)])
    return tasks.nominal_scene("sugar").with_obstacles(
        tasks.obstacle("jar", (0.24, -0.02)),
        Obstacle("box", Pose([0.3, 0.1, 0.27], q), {"extents": np.array([0.05, 0.04, 0.06])}, "box"),
        Obstacle("sphere", Pose([0.32, -0.2, 0.27]), {"radius": 0.03}),
        Obstacle("mesh", Pose([0.35, 0.0, 0.265], q), {"file": str(mesh_path), "scale": 1.0}, "block"),
    )


def test_json_round_trip(tmp_path):
    """write_scene then read_scene gives back the same scene, for both tasks and every obstacle shape."""
    for sc in (_full_scene(tmp_path), tasks.nominal_scene("cleaning")):
        path = scene.write_scene(sc, tmp_path / f"{sc.task}.json")
        back = scene.read_scene(path)
        assert back.task == sc.task
        assert back.landmarks == sc.landmarks
        assert back.table == sc.table
        assert [o.shape for o in back.obstacles] == [o.shape for o in sc.obstacles]
        for a, b in zip(back.obstacles, sc.obstacles):
            assert a.pose == b.pose and a.name == b.name
            for key in b.size:
                if key == "file":
                    assert a.size[key] == b.size[key]
                else:
                    np.testing.assert_array_equal(a.size[key], b.size[key])
        assert scene.to_json(back) == scene.to_json(sc)


def test_table_defaults_when_absent(tmp_path):
    """A scene file without "table" and "obstacles" gets the default table and no obstacles."""
    data = scene.to_json(tasks.nominal_scene("sugar"))
    del data["table"], data["obstacles"]
    path = tmp_path / "s.json"
    path.write_text(json.dumps(data))
    sc = scene.read_scene(path)
    assert sc.table == scene.Table() and sc.obstacles == ()


def test_write_scene_is_atomic(tmp_path):
    """Writing over an existing file replaces it and leaves no temporary files behind."""
    path = tmp_path / "s.json"
    path.write_text("old")
    scene.write_scene(tasks.nominal_scene("cleaning"), path)
    assert json.loads(path.read_text())["task"] == "cleaning"
    assert [p.name for p in tmp_path.iterdir()] == ["s.json"]


def _bad(data: dict, edit) -> dict:
    data = json.loads(json.dumps(data))
    edit(data)
    return data


BAD_CASES = [
    ("missing task", lambda d: d.pop("task"), r"task: missing field"),
    ("unknown task", lambda d: d.update(task="baking"), r"task: expected one of"),
    ("missing landmark", lambda d: d["landmarks"].pop("cup"), r"landmarks\.cup: missing landmark"),
    ("missing position", lambda d: d["landmarks"]["bowl"].pop("position"),
     r"landmarks\.bowl\.position: missing field"),
    ("wrong type", lambda d: d["landmarks"]["bowl"].update(position="here"),
     r"landmarks\.bowl\.position: expected a list of 3 numbers"),
    ("string number", lambda d: d["landmarks"]["bowl"].update(position=[0.2, "x", 0.24]),
     r"landmarks\.bowl\.position\[1\]: expected a number"),
    ("non-unit quaternion", lambda d: d["landmarks"]["cup"].update(quaternion=[0, 0, 0, 2]),
     r"landmarks\.cup\.quaternion: expected a unit quaternion"),
    ("negative size", lambda d: d["obstacles"][0]["size"].update(radius=-0.01),
     r"obstacles\[0\]\.size\.radius: expected a positive size"),
    ("unknown shape", lambda d: d["obstacles"][0].update(shape="cone"),
     r"obstacles\[0\]\.shape: expected one of"),
    ("missing size", lambda d: d["obstacles"][0].pop("size"), r"obstacles\[0\]\.size: missing field"),
    ("box extents", lambda d: d["obstacles"][0].update(shape="box", size={}),
     r"obstacles\[0\]\.size\.extents: missing field"),
    ("cylinder size on a box", lambda d: d["obstacles"][0].update(shape="box"),
     r"obstacles\[0\]\.size\.radius: unknown field; expected keys \['extents'\]"),
    ("misspelt obstacles", lambda d: d.update(obstacle=d.pop("obstacles")),
     r"obstacle: unknown field \(did you mean 'obstacles'\?\)"),
    ("misspelt task", lambda d: d.update(taks=d.pop("task")),
     r"taks: unknown field \(did you mean 'task'\?\)"),
    ("unknown pose key", lambda d: d["landmarks"]["bowl"].update(orientation=[0, 0, 0, 1]),
     r"landmarks\.bowl\.orientation: unknown field"),
    ("unknown obstacle key", lambda d: d["obstacles"][0].update(colour="red"),
     r"obstacles\[0\]\.colour: unknown field"),
    ("misspelt size key", lambda d: d["obstacles"][0]["size"].update(hieght=0.1),
     r"obstacles\[0\]\.size\.hieght: unknown field \(did you mean 'height'\?\)"),
    ("unknown table key", lambda d: d.update(table={"heigth": 0.3}),
     r"table\.heigth: unknown field \(did you mean 'height'\?\)"),
    ("misspelt landmark", lambda d: d["landmarks"].update(bowel=d["landmarks"].pop("bowl")),
     r"landmarks\.bowl: missing landmark .*is 'bowel' misspelt"),
    ("mesh file", lambda d: d["obstacles"][0].update(shape="mesh", size={"file": "nowhere.obj"}),
     r"obstacles\[0\]\.size\.file: mesh file not found"),
    ("obstacles type", lambda d: d.update(obstacles={}), r"obstacles: expected list"),
    ("table height", lambda d: d.update(table={"height": 0}), r"table\.height: expected a positive size"),
    ("table range", lambda d: d.update(table={"x_range": [0.5, 0.1]}),
     r"table\.x_range: expected near < far"),
]


@pytest.mark.parametrize("label,edit,message", BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_bad_scene_json_names_file_and_field(tmp_path, label, edit, message):
    """Each malformed scene file raises ValueError naming the file and the offending field."""
    good = scene.to_json(tasks.nominal_scene("sugar").with_obstacles(tasks.obstacle("jar", (0.24, 0.0))))
    path = tmp_path / "bad_scene.json"
    path.write_text(json.dumps(_bad(good, edit)))
    with pytest.raises(ValueError, match=message) as info:
        scene.read_scene(path)
    assert str(path) in str(info.value)


def test_unreadable_scene_files(tmp_path):
    """A missing file and a file that is not JSON raise ValueError naming the file."""
    with pytest.raises(ValueError, match="cannot read scene file"):
        scene.read_scene(tmp_path / "absent.json")
    path = tmp_path / "broken.json"
    path.write_text("{not json")
    with pytest.raises(ValueError, match=r"broken\.json: not valid JSON"):
        scene.read_scene(path)
    path.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    with pytest.raises(ValueError, match=r"broken\.json: not a UTF-8 text file \(byte 0x89 at offset 0\)"):
        scene.read_scene(path)
    with pytest.raises(ValueError, match=r"cannot read scene file: Is a directory"):
        scene.read_scene(tmp_path)


def test_scene_saved_with_a_byte_order_mark_reads(tmp_path):
    """A scene file starting with a UTF-8 byte-order mark (as some editors save) reads as without."""
    sc = tasks.nominal_scene("sugar")
    path = tmp_path / "bom.json"
    path.write_bytes(b"\xef\xbb\xbf" + json.dumps(scene.to_json(sc)).encode())
    assert scene.read_scene(path).landmarks == sc.landmarks


@pytest.mark.parametrize("content, message", [
    (b"hello\x00\x01 garbage\nv 1 2\n", "cannot be read as a mesh"),
    (b"", "fewer than 4 vertices"),
    (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n", "flat"),
], ids=["garbage", "empty", "flat"])
def test_unusable_mesh_file_is_named(tmp_path, content, message):
    """A mesh obstacle whose file is garbage, empty or flat is refused naming the field and the file."""
    (tmp_path / "thing.obj").write_bytes(content)
    data = scene.to_json(tasks.nominal_scene("sugar"))
    data["obstacles"] = [{"shape": "mesh", "position": [0.3, 0.0, 0.3],
                          "quaternion": [0, 0, 0, 1], "size": {"file": "thing.obj"}}]
    path = tmp_path / "s.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=rf"obstacles\[0\]\.size\.file: .*thing\.obj.*{message}"):
        scene.read_scene(path)


# --- the published JSON Schemas (data/schema) agree with the readers -------------------------

SCHEMA = Path(__file__).resolve().parent.parent / "data" / "schema"
READER_ONLY = {"non-unit quaternion", "mesh file", "table range"}
"""BAD_CASES that only the reader can refuse (a schema cannot state a norm, a file's existence or
an order between two numbers); scene.schema.json's description lists them."""


@pytest.fixture(scope="module")
def validators():
    """Draft 2020-12 validators of the scene and case-set schemas (cases refer to the scene's)."""
    jsonschema = pytest.importorskip("jsonschema")
    from referencing import Registry, Resource

    scene_schema = json.loads((SCHEMA / "scene.schema.json").read_text())
    cases_schema = json.loads((SCHEMA / "cases.schema.json").read_text())
    for sch in (scene_schema, cases_schema):
        jsonschema.Draft202012Validator.check_schema(sch)
    registry = Registry().with_resource("scene.schema.json", Resource.from_contents(scene_schema))
    return (jsonschema.Draft202012Validator(scene_schema),
            jsonschema.Draft202012Validator(cases_schema, registry=registry))


def test_committed_case_files_and_written_scenes_are_valid(validators, tmp_path):
    """Every committed case file, and every scene write_scene writes, passes its schema and its reader."""
    scene_v, cases_v = validators
    files = sorted((SCHEMA.parent / "cases").glob("*.json"))
    assert files
    for path in files:
        assert list(cases_v.iter_errors(json.loads(path.read_text()))) == [], path
        assert tasks.read_cases(path)
    for sc in (_full_scene(tmp_path), tasks.nominal_scene("cleaning")):
        assert list(scene_v.iter_errors(scene.to_json(sc))) == []


@pytest.mark.parametrize("label,edit,message", BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_schema_refuses_what_the_reader_refuses(validators, tmp_path, label, edit, message):
    """Each bad scene the reader refuses, the schema refuses too, except the listed reader-only checks."""
    good = scene.to_json(tasks.nominal_scene("sugar").with_obstacles(tasks.obstacle("jar", (0.24, 0.0))))
    assert list(validators[0].iter_errors(good)) == []
    bad = _bad(good, edit)
    with pytest.raises(ValueError):
        scene.from_json(bad, base_dir=tmp_path)
    refused = bool(list(validators[0].iter_errors(bad)))
    assert refused == (label not in READER_ONLY)


def _one_case(**changes):
    case = {"id": "a", "scene": scene.to_json(tasks.nominal_scene("sugar"))}
    case.update(changes)
    return case


BAD_CASE_SETS = [
    ("not an object", [], True),
    ("misspelt cases", {"case": [_one_case()]}, True),
    ("extra top-level key", {"cases": [_one_case()], "comment": "x"}, True),
    ("empty list", {"cases": []}, True),
    ("case not an object", {"cases": [3]}, True),
    ("empty id", {"cases": [_one_case(id="")]}, True),
    ("missing scene", {"cases": [{"id": "a"}]}, True),
    ("misspelt scene", {"cases": [{"id": "a", "scenes": _one_case()["scene"]}]}, True),
    ("bad scene", {"cases": [_one_case(scene={"task": "sugar", "landmarks": {}})]}, True),
    ("repeated id", {"cases": [_one_case(), _one_case()]}, False),
]


@pytest.mark.parametrize("label,data,schema_refuses", BAD_CASE_SETS, ids=[c[0] for c in BAD_CASE_SETS])
def test_case_schema_and_read_cases_agree(validators, tmp_path, label, data, schema_refuses):
    """read_cases refuses every bad case set; the schema refuses all but repeated ids (reader only)."""
    path = tmp_path / "cases.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"cases\.json: "):
        tasks.read_cases(path)
    assert bool(list(validators[1].iter_errors(data))) == schema_refuses


def test_misspelt_case_key_names_the_closest_known_one(tmp_path):
    """read_cases names an unknown key of a case and suggests the known one it resembles."""
    path = tmp_path / "cases.json"
    path.write_text(json.dumps({"cases": [{"id": "a", "scenes": {}}]}))
    with pytest.raises(ValueError, match=r"cases\[0\]\.scenes: unknown field \(did you mean 'scene'\?\)"):
        tasks.read_cases(path)
    path.write_bytes(b"\xff\xd8\xff\xe0 a JPEG")
    with pytest.raises(ValueError, match=r"cases\.json: not a UTF-8 text file"):
        tasks.read_cases(path)


@pytest.mark.parametrize("vessel", [BOWL, CUP], ids=["bowl", "cup"])
def test_vessel_mesh_is_hollow_and_inside_the_exact_solid(vessel):
    """The trimesh vessel is watertight, lies inside the exact solid of revolution and has its volume."""
    mesh = scene.vessel_mesh(vessel, sections=96)
    assert mesh.is_watertight and mesh.volume > 0
    exact = Primitive("revolved", "world", vessel.name, origin=np.zeros(3), rot=np.eye(3),
                      profile=vessel.profile)
    assert exact.sd(mesh.vertices).max() < 1e-9            # vertices on or inside the exact surface
    assert exact.sd(mesh.triangles_center).max() < 1e-9    # and so are the faces
    # Pappus: volume = 2 pi * area * centroid radius of the profile polygon.
    r, z = vessel.profile[:, 0], vessel.profile[:, 1]
    cross = r * np.roll(z, -1) - np.roll(r, -1) * z
    area = cross.sum() / 2
    r_c = ((r + np.roll(r, -1)) * cross).sum() / (6 * area)
    assert mesh.volume == pytest.approx(2 * np.pi * area * r_c, rel=0.01)
    # Hollow: the point half-way up the axis is outside the material.
    assert exact.sd(np.array([0.0, 0.0, vessel.height / 2])) > 0.015


def test_bowl_is_wide_enough_for_the_spoon_bowl():
    """The bowl's opening is wider than the spoon bowl and deep enough to dip into."""
    rim_inner = BOWL.profile[3, 0]
    bowl_half_diagonal = np.hypot(robot.SPOON_LENGTH - 0.064, 2 * 0.016) / 2
    assert rim_inner > bowl_half_diagonal + 0.025
    assert BOWL.height > 0.03


def test_obstacle_presets_jar_and_canister():
    """The jar is lower and wider than the canister; presets stand on the table top."""
    jar, can = tasks.OBSTACLE_PRESETS["jar"]["size"], tasks.OBSTACLE_PRESETS["canister"]["size"]
    assert jar["height"] < can["height"] and jar["radius"] > can["radius"]
    ob = tasks.obstacle("canister", (0.25, 0.0))
    assert ob.pose.position[2] - can["height"] / 2 == pytest.approx(tasks.TABLE.height)
    with pytest.raises(ValueError, match="obstacle: expected one of"):
        tasks.obstacle("vase", (0.2, 0.0))


def test_nominal_layout():
    """Bowl on the right front, cup to its left, both on the table; table edge just in front of the torso."""
    sc = tasks.nominal_scene("sugar")
    bowl, cup = sc.landmarks["bowl"].position, sc.landmarks["cup"].position
    t = sc.table
    assert bowl[1] < -0.05 and cup[1] > bowl[1] + 0.15
    for p, v in ((bowl, BOWL), (cup, CUP)):
        assert p[2] == t.height
        assert t.x_range[0] + v.radius < p[0] < t.x_range[1] - v.radius
    torso_front = -0.008 + 0.048
    knee_front = robot.THIGH_LENGTH + 0.037
    assert torso_front + 0.05 < t.x_range[0] < knee_front            # over the thighs
    assert t.height - t.thickness > robot.HIP_HEIGHT + 0.037 + 0.02   # knees fit under the table
    with pytest.raises(ValueError, match="task"):
        tasks.nominal_scene("baking")


@pytest.fixture(scope="module")
def sugar():
    sc = tasks.nominal_scene("sugar")
    return sc, Checker(sc, "spoon")


def _reach(checker, poses, rng):
    """Collision-free IK for a list of (tip, heading, pitch, roll); returns Q, ok."""
    targets, ups = zip(*(tasks.spoon_targets(*p) for p in poses))
    Q, ok, _ = tasks.solve_free_ik(checker, np.array(targets), np.array(ups), rng=rng, starts=8,
                                   iters=150)
    return Q, ok


def _confirm_with_pybullet(sc, tool, Q):
    with World(sc, tool) as world:
        assert not np.any(world.in_collision(Q))


def test_spoon_dips_into_the_bowl(sugar):
    """The spoon tip reaches 2.2 cm above the bowl's base, pitched 35 deg down, without touching the bowl."""
    sc, checker = sugar
    bowl = sc.landmarks["bowl"].position
    rng = np.random.default_rng(10)
    found = []
    for offset in ([0.0, 0.0], [0.01, 0.0], [0.0, 0.01], [0.0, -0.01]):
        poses = []
        for heading in np.radians([0, 10, 20]):
            tip = bowl + [offset[0] + 0.012 * np.cos(heading), offset[1] + 0.012 * np.sin(heading), 0.022]
            poses.append((tip, heading, np.radians(35), 0.0))
        Q, ok = _reach(checker, poses, rng)
        assert ok.any(), offset
        found.append(Q[np.argmax(ok)])
    _confirm_with_pybullet(sc, "spoon", np.array(found))
    tip = robot.tool_points(np.array(found), "spoon")[:, 1]
    assert np.all(np.hypot(*(tip[:, :2] - bowl[:2]).T) < BOWL.profile[4, 0])   # inside the bowl
    assert np.all(tip[:, 2] < bowl[2] + BOWL.height)


def test_spoon_carried_level_from_bowl_to_cup(sugar):
    """Level spoon poses (hand and tip at equal height) are reachable all along the way from bowl to cup."""
    sc, checker = sugar
    bowl, cup = sc.landmarks["bowl"].position, sc.landmarks["cup"].position
    rng = np.random.default_rng(11)
    found = []
    for s in np.linspace(0.0, 1.0, 5):
        for height in (0.09, 0.12):
            tip = bowl + s * (cup - bowl) + [0.0, 0.0, height]
            poses = [(tip, h, 0.0, 0.0) for h in np.radians(np.arange(-10, 70, 10))]
            Q, ok = _reach(checker, poses, rng)
            assert ok.any(), (s, height)
            found.append(Q[np.argmax(ok)])
    found = np.array(found)
    pts = robot.tool_points(found, "spoon")
    np.testing.assert_allclose(pts[:, 0, 2], pts[:, 1, 2], atol=2e-3)
    _confirm_with_pybullet(sc, "spoon", found)


def test_spoon_tipped_over_the_cup(sugar):
    """With the tip above the cup's opening the spoon bowl rolls 70 deg to pour, within limits, collision-free."""
    sc, checker = sugar
    cup = sc.landmarks["cup"].position
    rng = np.random.default_rng(12)
    found = []
    for roll in np.radians([70, -70]):
        poses = [(cup + [0.0, 0.0, 0.085], h, 0.0, roll) for h in np.radians(np.arange(30, 90, 10))]
        Q, ok = _reach(checker, poses, rng)
        assert ok.any(), roll
        found.append(Q[np.argmax(ok)])
    found = np.array(found)
    normal = robot.fk(found, "spoon").frame("tool")[:, :3, 2]
    assert np.all(np.degrees(np.arccos(normal[:, 2])) > 60)
    _confirm_with_pybullet(sc, "spoon", found)


def test_hip_and_elbow_give_redundancy(sugar):
    """One level carry pose is reached with the hip at -0.2 and at +0.1 rad, with different arm postures."""
    sc, checker = sugar
    bowl, cup = sc.landmarks["bowl"].position, sc.landmarks["cup"].position
    points, _ = tasks.spoon_targets((bowl + cup) / 2 + [0.0, 0.0, 0.10], np.radians(40))
    solutions = []
    for hip in (-0.2, 0.1):
        q_rest = robot.REST_Q.copy()
        q_rest[0] = hip
        Q, ok, _ = tasks.solve_free_ik(checker, points, rng=np.random.default_rng(13), starts=6,
                                       rest_weight=[1.0, 0, 0, 0, 0, 0], q_rest=q_rest, iters=150,
                                       polish=0)
        assert ok[0], hip
        solutions.append(Q[0])
    a, b = solutions
    assert abs(a[0] - b[0]) > 0.25
    assert np.abs(a[1:] - b[1:]).max() > 0.1
    np.testing.assert_allclose(robot.tool_points(a), robot.tool_points(b), atol=4e-3)


def test_wipe_curve_is_on_the_table_and_in_reach():
    """The S-shaped wipe lies on the table top and the towel can follow it, hand above, collision-free."""
    sc = tasks.nominal_scene("cleaning")
    pts = tasks.wipe_curve(sc, 40)
    t = sc.table
    assert np.all(pts[:, 2] == t.height)
    assert np.all((pts[:, 0] > t.x_range[0] + 0.01) & (pts[:, 1] > t.y_range[0]))
    sign_changes = np.count_nonzero(np.diff(np.sign(np.diff(pts[:, 1]))))
    assert sign_changes == 2                                      # an S: two turns
    checker = Checker(sc, "towel")
    Q, ok, _ = tasks.solve_free_ik(checker, pts[:, None, :], up=[0.0, 0.0, 1.0],
                                   rng=np.random.default_rng(14), up_tol=np.radians(30), starts=6,
                                   up_weight=0.02, iters=150)
    assert ok.all()
    _confirm_with_pybullet(sc, "towel", Q)


def test_spoon_targets_geometry():
    """spoon_targets puts the hand a spoon length behind the tip and the spoon-bowl normal at the given angles."""
    tip = np.array([0.2, 0.0, 0.3])
    for heading, pitch, roll in ((0.3, 0.0, 0.0), (1.0, 0.5, 0.0), (-0.2, 0.2, 0.9)):
        points, up = tasks.spoon_targets(tip, heading, pitch, roll)
        d = points[1] - points[0]
        assert np.linalg.norm(d) == pytest.approx(robot.SPOON_LENGTH)
        assert np.degrees(np.arcsin(-d[2] / robot.SPOON_LENGTH)) == pytest.approx(np.degrees(pitch))
        assert np.dot(d, up) == pytest.approx(0.0, abs=1e-12)
        if pitch == 0.0:
            assert np.degrees(np.arccos(up[2])) == pytest.approx(np.degrees(abs(roll)))


def test_pose_helpers_validate_and_write_atomically(tmp_path):
    """pose_from_json validates like a scene file; atomic_write_text replaces files without leftovers."""
    pose = scene.pose_from_json({"position": [0.1, 0.2, 0.3], "quaternion": [0, 0, 0, 1]},
                                "d.json: landmarks.bowl")
    assert scene.pose_to_json(pose) == {"position": [0.1, 0.2, 0.3], "quaternion": [0.0, 0.0, 0.0, 1.0]}
    with pytest.raises(ValueError, match=r"^d\.json: landmarks\.bowl\.quaternion: expected a unit"):
        scene.pose_from_json({"position": [0, 0, 0], "quaternion": [0, 0, 0, 3]}, "d.json: landmarks.bowl")
    with pytest.raises(ValueError, match=r"landmarks\.cup\.position: missing field"):
        scene.pose_from_json({"quaternion": [0, 0, 0, 1]}, "d.json: landmarks.cup")
    path = scene.atomic_write_text(tmp_path / "sub" / "a.txt", "one")
    scene.atomic_write_text(path, "two")
    assert path.read_text() == "two" and [p.name for p in path.parent.iterdir()] == ["a.txt"]
