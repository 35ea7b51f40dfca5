"""The chapters' recorded figures and the results page's table built from them."""

import json
import math

import numpy as np
import pytest

from dgmp.study import report


def full_results():
    """Hand-made results of every chapter the table expects (values are arbitrary)."""
    return {
        "03_learning": {"learn_seconds": 0.84, "rounds": 4, "T": 320, "n_demos": 7,
                        "cleaning_learn_seconds": 0.5},
        "05_mcrrm": {"no_obstacle_plan_seconds": 0.3, "obstacle_plan_seconds": 12.5,
                     "obstacle_plan_samples": 9000, "fig5_ratio_median": 250.0,
                     "fig5_samples": 10_000, "fig5_seeds": [0, 1, 2]},
        "06_sugar_experiment": {
            "cases": 27, "samples": 100_000, "obstacle_plan_seconds_mean": 41.0,
            "experiment_seconds": 900.0, "jobs": 2,
            "methods": {"mcrrm": {"successes": 21, "feasible": 24, "rate": 21 / 24},
                        "mcrrm-repair": {"successes": 24, "feasible": 24, "rate": 1.0},
                        "mean": {"successes": 9, "feasible": 24, "rate": 9 / 24},
                        "rrt": {"successes": 0, "feasible": 24, "rate": 0.0},
                        "rrt-connect": {"successes": 11, "feasible": 24, "rate": 11 / 24}},
            "heldout": {"cases": 27, "methods": {
                "mcrrm": {"successes": 19, "feasible": 27}, "mcrrm-repair": {"successes": 25, "feasible": 27},
                "mean": {"successes": 1, "feasible": 27}, "rrt": {"successes": 10, "feasible": 27},
                "rrt-connect": {"successes": 4, "feasible": 27}}}},
        "07_table_cleaning": {"plan_seconds": 3.0, "cost": 10.0, "towel_on_table_fraction": 0.95,
                              "lifted_slots": 1, "min_clearance_m": 0.011, "collided": False,
                              "tolerance_m": 0.01},
        "08_beyond": {"budget_seconds": 30.0, "cases": 27,
                      "methods": {"mcrrm": {"successes": 20, "feasible": 24, "rate": 20 / 24,
                                            "median_cost": 12.0, "median_plan_seconds": 3.3},
                                  "dmp": {"successes": 2, "feasible": 24, "rate": 2 / 24,
                                          "median_cost": None, "median_plan_seconds": 0.1}}},
        "09_time_monotone": {"original": {"misalignment_slots": 3.5},
                             "variant": {"misalignment_slots": 1.25}},
        "10_how_sure": {"cases": 27, "plans": 900,
                        "methods": {"mcrrm, 16000 samples, 3 seeds": {"successes": 50, "feasible": 81,
                                                                    "rate": 50 / 81}},
                        "headline": {"mcrrm vs mean: McNemar p": 0.001}},
    }


def row(table, quantity):
    """The table row whose quantity is ``quantity``."""
    match = table[table.quantity == quantity]
    assert len(match) == 1, f"{quantity!r}: {len(match)} rows"
    return match.iloc[0]


def test_record_then_load_round_trips_numpy_values(tmp_path):
    """record() writes numpy scalars/arrays as JSON and NaN as null; load() reads them back by name."""
    report.record("05_mcrrm", {"a": np.float64(1.5), "b": np.arange(3), "c": float("nan"),
                               "d": {"e": np.int64(2)}}, tmp_path)
    assert report.load(tmp_path) == {"05_mcrrm": {"a": 1.5, "b": [0, 1, 2], "c": None,
                                                  "d": {"e": 2}}}
    assert not list(tmp_path.glob(".*.tmp")), "a temporary file was left behind"
    assert (tmp_path / "05_mcrrm.json").stat().st_mode & 0o044 == 0o044, "not readable by others"


def test_record_rejects_bad_names_and_values(tmp_path):
    """A name with a path separator and a non-JSON value are refused."""
    with pytest.raises(ValueError, match="name"):
        report.record("../x", {}, tmp_path)
    with pytest.raises(TypeError, match="not JSON-serialisable"):
        report.record("x", {"f": object()}, tmp_path)


def test_load_names_an_invalid_file(tmp_path):
    """A corrupt results file raises ValueError naming it."""
    (tmp_path / "03_learning.json").write_text("{not json")
    with pytest.raises(ValueError, match="03_learning.json"):
        report.load(tmp_path)


def test_table_reads_every_value_from_the_results():
    """Each paper row shows the recorded value, the paper's value and the file it came from."""
    results = full_results()
    table = report.results_table(results)
    assert list(table.columns) == ["quantity", "paper", "replication", "comparison", "source"]
    r = row(table, "learning time (7 sugar demos)")
    assert r.paper == "42 s (Sec. 4)" and r.replication == "0.840 s"
    assert r.source == "03_learning.json"
    r = row(table, "DGMP (MC-RRM) successes, committed")
    assert r.replication == "21/24 (88%, 69-96%)" and r.paper == "22/24 (92%, 74-98%) (Sec. 4)"
    r = row(table, "DGMP (MC-RRM) successes, held-out")
    assert r.replication == "19/27 (70%, 52-84%)" and r.paper == "22/24 (92%, 74-98%) (Sec. 4)"
    assert row(table, "feasible test cases, held-out").replication == "27"
    # change a recorded value: the table follows it (nothing is typed)
    results["06_sugar_experiment"]["methods"]["mcrrm"]["successes"] = 12
    assert row(report.results_table(results),
               "DGMP (MC-RRM) successes, committed").replication == "12/24 (50%, 31-69%)"
    assert not (table.replication == report.NOT_RUN).any()


def test_comparisons_are_computed_from_the_values():
    """Verdicts follow the recorded numbers: rates by interval overlap, Fig. 5 by factor."""
    results = full_results()
    table = report.results_table(results)
    assert row(table, "DGMP (MC-RRM) successes, committed").comparison == \
        "overlap: 95% intervals share 74-96%"
    assert row(table, "mean trajectory successes, committed").comparison == \
        "overlap: 95% intervals share 21-31%"                      # 9/24 beside 3/24
    assert row(table, "RRT successes, held-out").comparison == \
        "apart: 95% intervals do not overlap (ours above the paper's)"   # 10/27 beside 0/24
    assert row(table, "feasible test cases, committed").comparison == "meets: equal"
    assert row(table, "feasible test cases, held-out").comparison == "differs: +3"
    fig5 = row(table, "Fig. 5: PRM / MC-RRM path cost (median)")
    assert fig5.replication == "250× at 10,000 samples"
    assert fig5.comparison.startswith(f"meets: {math.log10(250):.1f} orders")
    results["05_mcrrm"]["fig5_ratio_median"] = 3.0
    fig5 = row(report.results_table(results),
               "Fig. 5: PRM / MC-RRM path cost (median)")
    assert fig5.comparison.startswith("differs: 0.5 orders")
    assert row(table, "cleaning: the plan avoids the bowl").comparison == "meets: no contact"
    results["07_table_cleaning"]["collided"] = True
    assert row(report.results_table(results),
               "cleaning: the plan avoids the bowl").comparison.startswith("differs")


def test_times_compare_by_ratio():
    """A time below the paper's meets it with the ratio paper/ours; above it differs."""
    assert report.compare("seconds", (0.5,), 42.0) == ("0.500 s", "meets: 84.0× faster")
    text, verdict = report.compare("seconds", (820.0,), 410.0)
    assert text == "820 s" and verdict == "differs: 2.00× slower"
    assert report.compare("seconds", (3.0,), None) == ("3.00 s", report.BEYOND)


def test_rates_compare_by_interval_overlap():
    """Rates compare by their 95% Wilson intervals: 4/27 (6-32%) overlaps the paper's RRT 0/24
    (0-14%), 10/27 (22-56%) does not; the boundary count is found from the intervals."""
    paper = report.PAPER_SUCCESS["rrt"]
    assert report.compare("rate", (4, 27), paper) == ("4/27 (15%, 6-32%)",
                                                     "overlap: 95% intervals share 6-14%")
    assert report.compare("rate", (10, 27), paper)[1] == \
        "apart: 95% intervals do not overlap (ours above the paper's)"
    # the boundary: the largest count whose interval still reaches the paper's
    high = report.wilson_interval(*paper)[1]
    k = max(k for k in range(28) if report.wilson_interval(k, 27)[0] <= high)
    assert report.compare("rate", (k, 27), paper)[1].startswith(report.OVERLAP)
    assert report.compare("rate", (k + 1, 27), paper)[1].startswith(report.APART)
    assert report.compare("rate", (0, 24), (22, 24))[1].endswith("(ours below the paper's)")
    assert report.compare("rate", (0, 0), paper)[1] == "differs: no feasible case"
    assert report.compare("rate", (3, 24), None) == ("3/24 (12%, 4-31%)", report.BEYOND)


def test_the_variant_is_shown_beside_the_papers_dgmp_never_as_a_replication():
    """Our repaired-guide rows are 'ours beside the paper's DGMP', whatever the numbers."""
    table = report.results_table(full_results())
    for name in report.CASE_SETS:
        r = row(table, f"DGMP, repaired guide (ours) successes, {name}")
        assert r.comparison.startswith(report.BESIDE)
        assert r.paper == "22/24 (92%, 74-98%), the paper's DGMP (Sec. 4)"
        assert report.verdict(r.comparison) == report.BESIDE
    assert report.verdict("overlap: x") == report.OVERLAP and report.verdict("—") == "not run"


def test_paper_rates_are_the_experiments():
    """The results page and the experiment tables use one record of the paper's counts."""
    from dgmp.study import experiment

    assert experiment.PAPER_SUCCESS is report.PAPER_SUCCESS
    assert report.PAPER_SUCCESS == {"mcrrm": (22, 24), "mean": (3, 24), "rrt": (0, 24)}
    rates = [r for r in report.PAPER_ROWS if r.kind in ("rate", "beside")]
    assert {(r.keys[0].split(".")[-2], r.paper) for r in rates} == {
        ("mcrrm", (22, 24)), ("mcrrm-repair", (22, 24)), ("mean", (3, 24)), ("rrt", (0, 24)),
        ("rrt-connect", None)}
    assert len(rates) == 2 * 5


def test_strict_raises_naming_the_missing_entry():
    """With strict, a chapter that stopped recording an entry raises an error naming file and key."""
    results = full_results()
    del results["05_mcrrm"]["no_obstacle_plan_seconds"]
    with pytest.raises(report.MissingResultError, match="05_mcrrm.json.*no_obstacle_plan_seconds"):
        report.results_table(results)
    del results["06_sugar_experiment"]
    with pytest.raises(report.MissingResultError, match="05_mcrrm.json"):
        report.results_table(results, strict=True)


def test_strict_raises_for_a_chapter_that_recorded_nothing():
    """With strict, a chapter of the build without a results file raises, naming the notebook."""
    results = full_results()
    del results["07_table_cleaning"]
    with pytest.raises(report.MissingResultError, match="notebooks/07_table_cleaning"):
        report.results_table(results)


def test_not_strict_shows_not_run():
    """Without strict, missing entries read 'not run in this build' and the others still show."""
    results = full_results()
    del results["06_sugar_experiment"]
    del results["05_mcrrm"]["fig5_ratio_median"]
    table = report.results_table(results, strict=False)
    r = row(table, "RRT successes, committed")
    assert (r.replication, r.comparison) == (report.NOT_RUN, "—")
    assert row(table, "Fig. 5: PRM / MC-RRM path cost (median)"
               ).replication == report.NOT_RUN
    assert row(table, "planning time, no obstacle").replication == "0.300 s"


def test_a_skipped_variant_is_not_required():
    """A chapter that recorded ``variant: None`` (it did not run its variant, e.g. on the reference
    engine) leaves the variant's rows 'not run' under strict; without that record they raise."""
    results = full_results()
    for part in (results["06_sugar_experiment"], results["06_sugar_experiment"]["heldout"]):
        del part["methods"]["mcrrm-repair"]
    results["06_sugar_experiment"].pop("variant", None)
    with pytest.raises(report.MissingResultError, match="mcrrm-repair"):
        report.results_table(results)
    results["06_sugar_experiment"]["variant"] = None
    table = report.results_table(results)
    r = row(table, "DGMP, repaired guide (ours) successes, committed")
    assert (r.replication, r.comparison) == (report.NOT_RUN, "—")
    assert row(table, "RRT successes, committed").replication != report.NOT_RUN


def test_chapters_outside_the_build_are_not_required():
    """Strict checks only the chapters of this build; rows of the others read 'not run'."""
    results = {k: v for k, v in full_results().items() if k in ("03_learning", "05_mcrrm")}
    table = report.results_table(results, chapters=["03_learning", "05_mcrrm", "results"])
    assert row(table, "DGMP (MC-RRM) successes, held-out").replication == report.NOT_RUN
    assert row(table, "planning time, no obstacle").replication == "0.300 s"
    with pytest.raises(report.MissingResultError, match="06_sugar_experiment"):
        report.results_table(results, chapters=["03_learning", "05_mcrrm", "06_sugar_experiment"])


def test_beyond_rows_list_methods_headlines_and_scalars():
    """Chapter 8 gives a rate row per method and one per other figure; chapter 9's headline dict
    gives one row per entry; none has a paper value."""
    results = full_results()
    results["09_time_monotone"]["headline"] = {"misalignment, original (slots)": 3.5,
                                               "misalignment, variant (slots)": 1.25}
    table = report.results_table(results)
    beyond = table[table.source.isin(["08_beyond.json", "09_time_monotone.json"])]
    assert set(beyond.paper) == {"—"}
    assert row(table, "mcrrm: successes").replication == "20/24 (83%, 64-93%)"
    assert row(table, "dmp: median cost").replication == "null (not finite)"
    assert row(table, "budget seconds").replication == "30.0"
    assert row(table, "misalignment, original (slots)").replication == "3.50"
    assert row(table, "misalignment, variant (slots)").replication == "1.25"
    assert (table.source == "09_time_monotone.json").sum() == 2, "nested figures are not rows"
    assert set(beyond.comparison) <= {report.BEYOND, "—"}


def test_chapter_without_headline_figures_gets_one_counting_row():
    """A beyond chapter that recorded only nested figures shows one row counting them all."""
    results = full_results()
    table = report.results_table(results)
    r = row(table, "09_time_monotone: all recorded figures")
    assert r.replication == f"{len(report.leaves(results['09_time_monotone']))} figures (listed in full below)"
    del results["09_time_monotone"]
    assert row(report.results_table(results, strict=False),
               "09_time_monotone: all recorded figures").replication == report.NOT_RUN
    with pytest.raises(report.MissingResultError, match="09_time_monotone"):
        report.results_table(results)


def test_null_paper_value_is_flagged():
    """A non-finite (null) value of a row with a paper value is shown and counted as differing."""
    results = full_results()
    results["03_learning"]["learn_seconds"] = None
    r = row(report.results_table(results), "learning time (7 sugar demos)")
    assert r.replication == "null (not finite)" and r.comparison.startswith("differs")


def test_number_formatting():
    """Numbers print with about three significant figures, integers with thousands separators."""
    assert report.compare("value", (123456,))[0] == "123,456"
    assert report.compare("value", (0.012345,))[0] == "0.0123"
    assert report.compare("value", (2.5e7,))[0] == "2.5e+07"
    assert report.compare("fraction", (0.974,), 0.9) == ("97%", "meets: 97% ≥ 90%")
    assert report.compare("no_contact", (False, 0.0123), True)[0] == "no contact, clearance 12.3 mm"
    with pytest.raises(ValueError, match="kind"):
        report.compare("speed", (1.0,))


def test_table_survives_a_json_round_trip(tmp_path):
    """The table built from files written by record() equals the one built from the dicts."""
    results = full_results()
    for name, values in results.items():
        report.record(name, values, tmp_path)
    assert report.results_table(report.load(tmp_path)).equals(report.results_table(results))
    assert json.loads((tmp_path / "03_learning.json").read_text())["rounds"] == 4
