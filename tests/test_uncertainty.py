"""dgmp.study.uncertainty on hand-made sweep tables with known answers."""

import numpy as np
import pandas as pd
import pytest

from dgmp.study import report, uncertainty


def table(outcomes, feasible=True, status="success"):
    """A sweep table from ``{(method, case, seed): success}``."""
    rows = [{"case_set": "s", "case": c, "method": m, "seed": s, "success": bool(v),
             "feasible": feasible, "status": status if v else "spilled", "budget": 1000.0}
            for (m, c, s), v in outcomes.items()]
    return pd.DataFrame(rows)


def test_rates_count_every_plan_with_its_wilson_interval():
    df = table({("a", f"c{i}", s): i < 3 for i in range(5) for s in (0, 1)})
    r = uncertainty.rates(df).iloc[0]
    assert (r.plans, r.successes, r.rate) == (10, 6, 0.6)
    assert (r.rate_low, r.rate_high) == pytest.approx(report.wilson_interval(6, 10))
    assert r.text == report.format_rate(6, 10)


def test_infeasible_cases_and_errors_do_not_count():
    df = table({("a", "c0", 0): True, ("a", "c1", 0): False, ("a", "c2", 0): False})
    df.loc[1, "feasible"] = False
    df.loc[2, "status"] = "error: RuntimeError: x"
    assert uncertainty.rates(df).iloc[0][["plans", "successes"]].tolist() == [1, 1]
    unknown = table({("a", "c0", 0): True}, feasible=None)
    assert uncertainty.rates(unknown).iloc[0].plans == 1, "unknown feasibility counts"


def test_seed_spread_separates_luck_from_the_case():
    df = table({("a", "always", s): True for s in range(3)}
               | {("a", "never", s): False for s in range(3)}
               | {("a", "luck", s): s == 1 for s in range(3)})
    r = uncertainty.seed_spread(df).iloc[0]
    assert (r.cases, r.seeds, r.always, r.never, r.sometimes) == (3, 3, 1, 1, 1)
    seeds = uncertainty.per_seed_rates(df)
    assert seeds.set_index("seed").rate.to_dict() == pytest.approx({0: 1 / 3, 1: 2 / 3, 2: 1 / 3})


def test_mcnemar_uses_the_discordant_pairs_only():
    """a wins 5 discordant pairs, b none: p = 2 * 0.5**5; concordant pairs do not change it."""
    outcomes = {}
    for i in range(5):
        outcomes |= {("a", f"w{i}", 0): True, ("b", f"w{i}", 0): False}
    for i in range(7):
        outcomes |= {("a", f"t{i}", 0): True, ("b", f"t{i}", 0): True}
    r = uncertainty.paired_test(table(outcomes), "a", "b")
    assert (r["pairs"], r["a_only"], r["b_only"], r["both"]) == (12, 5, 0, 7)
    assert r["p_value"] == pytest.approx(2 * 0.5 ** 5)
    swapped = uncertainty.paired_test(table(outcomes), "b", "a")
    assert swapped["p_value"] == pytest.approx(r["p_value"]) and swapped["b_only"] == 5


def test_mcnemar_without_discordant_pairs_has_no_p_value():
    df = table({("a", "c", 0): True, ("b", "c", 0): True})
    assert np.isnan(uncertainty.paired_test(df, "a", "b")["p_value"])


def test_paired_test_refuses_several_plans_per_pair():
    df = table({("a", "c", 0): True, ("b", "c", 0): True})
    df = pd.concat([df, df.assign(budget=2000.0)])
    with pytest.raises(ValueError, match="several plans per case and seed"):
        uncertainty.paired_test(df, "a", "b")
    assert uncertainty.paired_test(df, "a", "b", where={"budget": 2000.0})["pairs"] == 1


def test_rate_budget_figure_draws_a_line_per_budgeted_method_and_a_level_for_the_rest():
    from dgmp.study import plots

    outcomes = {(m, f"c{i}", 0): i % 2 == 0 for m in ("a", "b") for i in range(4)}
    df = table(outcomes)
    df.loc[df.method == "b", "budget"] = np.nan
    df = pd.concat([df, table({("a", f"c{i}", 0): True for i in range(4)}).assign(budget=2000.0)])
    ax = plots.rate_budget_figure(uncertainty.rates(df), labels={"a": "A"}).axes[0]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["b (no budget)", "A"]
    assert len(ax.containers) == 1 and list(ax.containers[0].lines[0].get_ydata()) == [0.5, 1.0]
