"""Tests of the grain physics: calibration against sugar's angle of repose, the level
teaspoonful, the tilt-spill curves, and the fast judge against the reference."""

import numpy as np
import pytest

from dgmp import planning
from dgmp.judging import sugar
from dgmp.judging.sugar import simulate_sugar
from dgmp.world import robot, sim, tasks

DT = 0.05


def _cone(angle_deg, radius=0.03, n=4000, seed=0):
    """Grain centres on the surface of a cone of the given slope (a synthetic pile)."""
    rng = np.random.default_rng(seed)
    r = radius * np.sqrt(rng.uniform(0, 1, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    z = np.tan(np.radians(angle_deg)) * (radius - r) - sim.GRAIN_RADIUS
    z = np.maximum(z, 0.0) * rng.uniform(0.0, 1.0, n) ** 0.05
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def test_pile_angle_reads_a_known_cone():
    """pile_angle returns the slope of a synthetic cone, 25 and 40 degrees, within a degree."""
    for angle in (25.0, 40.0):
        got, radius, height, fit = sim.pile_angle(_cone(angle))
        assert got == pytest.approx(angle, abs=1.0)
        assert radius.shape == height.shape


def test_pile_angle_rejects_flat_and_tiny_inputs():
    """A single layer has no flank and fewer than 20 grains is no pile: ValueError."""
    rng = np.random.default_rng(1)
    flat = np.column_stack([rng.uniform(-0.02, 0.02, (400, 2)), np.zeros(400)])
    with pytest.raises(ValueError, match="no flank"):
        sim.pile_angle(flat)
    with pytest.raises(ValueError, match="positions"):
        sim.pile_angle(np.zeros((5, 3)))


def test_grains_are_sucrose_spheres():
    """A grain is a 3 mm sphere with the density of sucrose (22 mg)."""
    assert 2 * sim.GRAIN_RADIUS == pytest.approx(0.003)
    assert sim.GRAIN_MASS == pytest.approx(1587.0 * 4 / 3 * np.pi * 0.0015 ** 3)
    assert sim.GRAIN_MASS == pytest.approx(22.4e-6, rel=0.01)


@pytest.mark.slow
def test_calibrated_grains_pile_at_sugars_angle_of_repose():
    """Poured onto the table, the calibrated grains heap at the published angle (+- tolerance)."""
    pile = sim.pour_pile(300, seed=0)
    print(f"angle of repose {pile.angle:.1f} deg (published {sim.REPOSE_ANGLE})")
    assert abs(pile.angle - sim.REPOSE_ANGLE) <= sim.REPOSE_TOLERANCE


def test_level_teaspoonful_is_struck_level_and_cached():
    """The fill holds about 120 grains, all in the bowl with centres at or below the rim plane."""
    fill = sim.spoon_fill()
    assert 90 <= len(fill) <= 160
    assert sim.in_spoon(fill).all()
    assert fill[:, 2].max() <= robot.SPOON_BOWL.depth + 0.5 * sim.GRAIN_RADIUS
    depth = robot.spoon_bowl_depth_at(fill[:, :2])
    assert np.all(fill[:, 2] >= depth + 0.8 * sim.GRAIN_RADIUS)      # resting on the inner surface
    np.testing.assert_array_equal(sim.spoon_fill(), fill)


def test_committed_tilt_spill_curves_no_spill_level_all_by_ninety_monotone():
    """Both curves: nothing spilled at 0 degrees, at least 95% by 90, monotone within 5%; thresholds printed."""
    curves = sugar.spill_curves()
    for axis, c in curves.items():
        print(f"{axis}: first spill at {c.threshold:g} deg")
        assert c.spilled[0] == 0.0
        assert c.spilled[c.tilts == 90.0][0] >= 0.95
        assert np.all(c.spilled >= np.maximum.accumulate(c.spilled) - 0.05)
        assert c.n_grains == len(sim.spoon_fill())


@pytest.mark.slow
def test_tilt_spill_is_reproduced_by_a_fresh_measurement():
    """Measuring a roll of 45 degrees again gives the committed curve's value (same seed)."""
    c = sugar.spill_curves()["roll"]
    left, n = sugar.tilt_spill(45.0, "roll")
    assert n == c.n_grains
    assert left / n == pytest.approx(float(c.spilled[c.tilts == 45.0][0]), abs=0.03)


def test_spilled_by_tilt_interpolates_between_the_axes():
    """Downhill along x reads the pitch curve, along y the roll curve; past 90 degrees all spill."""
    curves = sugar.spill_curves()
    tilt = np.array([30.0, 30.0, 120.0])
    got = sugar.spilled_by_tilt(tilt, np.array([0.0, np.pi / 2, 0.0]), curves)
    assert got[0] == pytest.approx(np.interp(30.0, curves["pitch"].tilts, curves["pitch"].spilled))
    assert got[1] == pytest.approx(np.interp(30.0, curves["roll"].tilts, curves["roll"].spilled))
    assert got[2] == 1.0


@pytest.fixture(scope="module")
def short_carry():
    """A 5 s level carry from above the bowl toward the cup (100 slots of the fixtures' path)."""
    return DT * np.arange(100), planning.carry_path(100)


def test_tilted_carry_reaches_the_requested_tilt(short_carry):
    """The injected wrist roll tilts the rim normal by the requested angle, within half a degree."""
    t, q = short_carry
    qq = sugar.tilted_carry(t, q, 35.0, 1.0, 4.0, 0.5)
    up = robot.fk(qq).frame("tool")[:, :3, 2]
    assert np.degrees(np.arccos(up[:, 2])).max() == pytest.approx(35.0, abs=0.5)
    np.testing.assert_array_equal(qq[:, :5], q[:, :5])
    with pytest.raises(ValueError, match="ramp"):
        sugar.tilted_carry(t, q, 35.0, 1.0, 1.5, 0.5)


def test_simulate_sugar_rejects_bad_arguments(short_carry):
    """Unknown judge, a fill time off the trajectory and the towel are ValueErrors."""
    t, q = short_carry
    scene = tasks.nominal_scene("sugar")
    with pytest.raises(ValueError, match="judge"):
        simulate_sugar(scene, t, q, 0.0, judge="guess")
    with pytest.raises(ValueError, match="fill_time"):
        simulate_sugar(scene, t, q, t[-1] + 1.0)
    with sim.World(scene, "towel") as world:
        with pytest.raises(ValueError, match="spoon"):
            simulate_sugar(world, t, q, 0.0)


def test_fast_judge_level_carry_keeps_everything_and_is_deterministic(short_carry):
    """The fast judge: a level carry keeps every grain in the spoon; same input, same result."""
    t, q = short_carry
    with sim.World(tasks.nominal_scene("sugar")) as world:
        a = simulate_sugar(world, t, q, 0.0, judge="fast", record=True)
        b = simulate_sugar(world, t, q, 0.0, judge="fast")
    assert a.in_spoon == a.n_grains == len(sim.spoon_fill()) and a.spilled == 0
    assert a.where == b.where
    assert a.history["spoon"][-1] == a.n_grains


@pytest.mark.slow
def test_reference_and_fast_judge_agree_level_35_and_60_degrees(short_carry):
    """Both judges: nothing spilled level or rolled 35 degrees, grains spilled on the table at 60.

    35 degrees is below both measured spill thresholds (roll 45, pitch 40 degrees).  The
    agreement required: the same verdict (some grain spilled or none) on all three.
    """
    t, q = short_carry
    mild = sugar.tilted_carry(t, q, 35.0, 1.0, 4.0, 0.5)
    tilted = sugar.tilted_carry(t, q, 60.0, 1.0, 4.0, 0.5)
    with sim.World(tasks.nominal_scene("sugar")) as world:
        out = {(name, judge): simulate_sugar(world, t, qq, 0.0, judge=judge, settle=0.5)
               for name, qq in (("level", q), ("mild", mild), ("tilted", tilted))
               for judge in ("reference", "fast")}
    for judge in ("reference", "fast"):
        print(judge, {name: out[name, judge].spilled for name in ("level", "mild", "tilted")},
              f"{out['tilted', judge].seconds:.1f} s")
        assert out["level", judge].spilled == 0
        assert out["level", judge].in_spoon == out["level", judge].n_grains
        assert out["mild", judge].spilled == 0
        assert out["tilted", judge].spilled > 0
        assert out["tilted", judge].spilled_on.get("table", 0) > 0


def test_validation_plans_round_trip_their_scene_and_skip_plans_that_never_scooped(tmp_path):
    """save_validation_plans keeps scooping plans (per method, in case order) with their scene."""
    from types import SimpleNamespace


    from pathlib import Path

    cases = tasks.read_cases(Path(__file__).parent.parent / "data" / "cases" / "sugar.json")[:3]
    t = DT * np.arange(10)
    q = planning.carry_path(10)
    plan = SimpleNamespace(t=np.arange(10), q=q, cost=1.0, seconds=0.1, samples=10,
                           sample_points=None)
    src = tmp_path / "plans"
    src.mkdir()
    for k, (cid, _) in enumerate(cases):
        planning.save_plan(src / f"{cid}-rrt.npz", plan, t, q, None if k == 0 else 0.2)
    written = sugar.save_validation_plans(src, cases, ["rrt", "mean"], per_method=1,
                                          out=tmp_path / "kept")
    assert [p.name for p in written] == [f"{cases[1][0]}-rrt.npz"]
    import pandas as pd

    results = pd.DataFrame({"case": [cid for cid, _ in cases], "method": "rrt",
                            "success": [False, False, True]})
    both = sugar.save_validation_plans(src, cases, ["rrt"], per_method=1, results=results,
                                       out=tmp_path / "both")
    assert [p.name for p in both] == [f"{cases[1][0]}-rrt.npz", f"{cases[2][0]}-rrt.npz"]
    (back,) = sugar.validation_plans(tmp_path / "kept")
    assert back["name"] == f"{cases[1][0]}-rrt" and back["fill_time"] == pytest.approx(0.2)
    np.testing.assert_array_equal(back["q"], q)
    assert [o.name for o in back["scene"].obstacles] == [o.name for o in cases[1][1].obstacles]


def test_bench_sugar_times_both_judges_on_the_same_trajectory(capsys):
    """python -m dgmp.study.bench sugar --n 1 --json: both judges, counts that add up to the grains."""
    import json

    from dgmp.study import bench

    assert bench.main(["sugar", "--n", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["simulated_seconds"] == pytest.approx(1.0, abs=0.05)
    for judge in ("reference", "fast"):
        fig = out["judges"][judge]
        assert fig["cup"] + fig["spoon"] + fig["bowl"] + fig["spilled"] == out["grains"]
    assert out["judges"]["reference"]["ms_per_step"] > 0
    assert bench.main(["sugar", "--n", "0"]) == 2


def test_fast_judge_agrees_with_the_committed_reference_on_the_validation_set():
    """The fast judge, run now, against the committed reference rows (data/sugar/agreement.csv):
    the agreement required by sugar.AGREEMENT_MIN and AGREEMENT_MAX_MISSED on the collision-free
    demonstrations, tilted carries and planned trajectories."""
    from pathlib import Path

    import pandas as pd

    from dgmp.learning import demos

    root = Path(__file__).parent.parent
    committed = pd.read_csv(root / "data" / "sugar" / "agreement.csv", index_col="name")
    runs = (sugar.validation_set(demos.load_demonstrations(root / "data" / "demos" / "sugar"))
            + sugar.validation_plans())
    assert {r["name"] for r in runs} == set(committed.index)      # nothing re-simulated here
    assert any(r["name"].endswith("-rrt") for r in runs)          # plans of every method
    table = sugar.agreement(runs, reference=committed)
    print(sugar.confusion(table))
    assert sugar.agreement_problems(table) == []
    assert (table["grains"] == len(sim.spoon_fill())).all()


def test_agreement_problems_names_a_missed_spill_and_low_agreement():
    """Negative control: a fast judge that misses a large spill, and one that mostly disagrees."""
    import pandas as pd

    table = pd.DataFrame({"grains": [100, 100, 100], "reference_spilled": [40, 0, 0],
                          "fast_spilled": [0, 0, 0], "collides": [False, False, True]},
                         index=pd.Index(["a", "b", "c"], name="name"))
    table["reference_spills"] = table["reference_spilled"] > 0
    table["fast_spills"] = table["fast_spilled"] > 0
    problems = sugar.agreement_problems(table)
    assert any(p.startswith("a: the reference spills 40") for p in problems)
    assert any("1 of 2 collision-free" in p for p in problems)
    table.loc["a", "collides"] = True
    assert sugar.agreement_problems(table) == []


def test_bench_judge_times_the_committed_validation_plans(capsys):
    """python -m dgmp.study.bench judge --n 2 --json: two plans judged, a status and seconds each."""
    import json

    from dgmp.study import bench

    assert bench.main(["judge", "--n", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["plans"] == len(out["per_plan"]) == 2
    assert all(v["seconds"] > 0 and v["status"] for v in out["per_plan"].values())
    assert out["max_seconds"] >= out["median_seconds"] > 0
    assert bench.main(["judge", "--n", "0"]) == 2
