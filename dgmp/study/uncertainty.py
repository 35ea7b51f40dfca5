"""How sure a success rate is: rates with intervals, the spread across seeds, paired tests.

Reads a sweep's table (:func:`dgmp.study.sweep.read_sweep`, columns
:data:`dgmp.study.sweep.SWEEP_COLUMNS`). A plan counts when its case is not known to be infeasible
(``feasible`` True, or unknown when the sweep ran no feasibility search) and it did not end in an
error; a success is ``success`` True. Chapter 10 walks through these functions.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from dgmp.study.report import format_rate, wilson_interval

__all__ = ["counted", "rates", "seed_spread", "per_seed_rates", "paired_test"]

PAIR_KEYS = ("case_set", "case", "seed")
"""What pairs two methods' plans in :func:`paired_test`: the same case, the same seed."""


def counted(df: pd.DataFrame) -> pd.DataFrame:
    """The rows that count towards a rate: feasible (or not known infeasible), no error."""
    feasible = df["feasible"].astype("boolean").fillna(True).astype(bool)
    return df[feasible & ~df["status"].astype(str).str.startswith("error")]


def _label(values: pd.Series, default: str = "default") -> pd.Series:
    """Settings as labels: NaN (the method's default) as ``default``, whole numbers as ints."""
    def one(v):
        if isinstance(v, float):
            return default if np.isnan(v) else int(v) if v.is_integer() else v
        return v
    return values.astype(object).map(one)


def _groups(df: pd.DataFrame, by, default: str = "default"):
    """The counted rows (:func:`counted`) grouped by ``by`` with labelled settings; yields
    ``(dict of by -> label, rows)`` in order of appearance."""
    d = counted(df).copy()
    for col in by:
        d[col] = _label(d[col], default)
    for key, g in d.groupby(list(by), sort=False):
        yield dict(zip(by, key if isinstance(key, tuple) else (key,))), g


def rates(df: pd.DataFrame, by=("method", "budget"), default: str = "default") -> pd.DataFrame:
    """Success rate of each group with its 95% Wilson interval (:func:`report.wilson_interval`).

    The plans of a group (all its cases and seeds) are counted as independent trials; plans of
    the same case under other seeds are not, so the interval is narrower than one over cases
    alone would be (:func:`seed_spread` shows by how much a case's outcome depends on the seed).

    Parameters
    ----------
    df : pandas.DataFrame
        A sweep table.
    by : sequence of str
        Grouping columns; a NaN setting (the method's default) is labelled ``default``, a
        whole-number setting (a budget) shown as an int.
    default : str

    Returns
    -------
    pandas.DataFrame
        Columns ``*by``, ``plans``, ``successes``, ``rate``, ``rate_low``, ``rate_high``,
        ``text`` (e.g. ``"20/27 (74%, 55-87%)"``).
    """
    rows = []
    for key, g in _groups(df, by, default):
        n, s = len(g), int(g["success"].sum())
        low, high = wilson_interval(s, n)
        rows.append(dict(key, plans=n, successes=s, rate=s / n if n else np.nan,
                         rate_low=low, rate_high=high, text=format_rate(s, n)))
    return pd.DataFrame(rows, columns=[*by, "plans", "successes", "rate", "rate_low",
                                       "rate_high", "text"])


def seed_spread(df: pd.DataFrame, by=("method", "budget")) -> pd.DataFrame:
    """How much of a rate is luck: per group, the cases that succeed under every seed, under
    none, and under some (their outcome depends on the seed alone).

    Returns
    -------
    pandas.DataFrame
        Columns ``*by``, ``cases``, ``seeds`` (per case, the most), ``always``, ``never``,
        ``sometimes``, ``sometimes_fraction``.
    """
    rows = []
    for key, g in _groups(df, by):
        per_case = g.groupby(["case_set", "case"])["success"].agg(["sum", "count"])
        always = int((per_case["sum"] == per_case["count"]).sum())
        never = int((per_case["sum"] == 0).sum())
        n = len(per_case)
        rows.append(dict(key, cases=n, seeds=int(per_case["count"].max()),
                         always=always, never=never, sometimes=n - always - never,
                         sometimes_fraction=(n - always - never) / n if n else np.nan))
    return pd.DataFrame(rows)


def per_seed_rates(df: pd.DataFrame, by=("method", "budget")) -> pd.DataFrame:
    """The rate each seed alone gives (over the cases), per group: what one run per case, the
    paper's protocol, could have reported. Columns ``*by``, ``seed``, ``rate``."""
    return pd.DataFrame([dict(key, seed=seed, rate=float(g["success"].mean()))
                         for key, group in _groups(df, by)
                         for seed, g in group.groupby("seed", sort=False)])


def paired_test(df: pd.DataFrame, a: str, b: str, where: dict | None = None) -> dict:
    """McNemar's exact test of method ``a`` against ``b`` on the same cases and seeds.

    Plans are paired by :data:`PAIR_KEYS`; only pairs where both plans count
    (:func:`counted`) enter. The test uses the discordant pairs alone: under the null hypothesis
    (equal success probabilities) ``a``'s wins among them are Binomial(n, 1/2)
    (``scipy.stats.binomtest``, two-sided).

    Parameters
    ----------
    df : pandas.DataFrame
        A sweep table.
    a, b : str
        Method names.
    where : dict, optional
        Column values each side must have, e.g. ``{"budget": 20000}``; a key ``"a"`` or ``"b"``
        holding a dict applies to that side only.

    Returns
    -------
    dict
        ``pairs``, ``both``, ``neither``, ``a_only``, ``b_only``, ``p_value`` (NaN with no
        discordant pair), ``a_rate``, ``b_rate``.
    """
    where = dict(where or {})
    sides = {}
    for name, method in (("a", a), ("b", b)):
        d = counted(df)
        d = d[d["method"] == method]
        for col, value in {**{k: v for k, v in where.items() if k not in ("a", "b")},
                           **where.get(name, {})}.items():
            d = d[d[col] == value]
        if d.duplicated(list(PAIR_KEYS)).any():
            raise ValueError(f"{method}: several plans per case and seed; narrow them with "
                             f"where= (e.g. a budget)")
        sides[name] = d.set_index(list(PAIR_KEYS))["success"].astype(bool)
    joined = pd.concat(sides, axis=1, join="inner")
    sa, sb = joined["a"], joined["b"]
    a_only, b_only = int((sa & ~sb).sum()), int((~sa & sb).sum())
    n = a_only + b_only
    p = stats.binomtest(a_only, n, 0.5).pvalue if n else float("nan")
    return {"pairs": len(joined), "both": int((sa & sb).sum()), "neither": int((~sa & ~sb).sum()),
            "a_only": a_only, "b_only": b_only, "p_value": float(p),
            "a_rate": float(sa.mean()) if len(joined) else float("nan"),
            "b_rate": float(sb.mean()) if len(joined) else float("nan")}
