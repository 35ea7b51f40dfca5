"""Numbers the chapters computed, handed to the book's results page.

Each chapter notebook calls :func:`record` with the figures it measured; the results page
reads them back with :func:`load`, so every replication number on that page comes from a
notebook run of the same build (never typed). Files are JSON, one per chapter, written
atomically into ``book/results/`` (relative to the notebooks: ``../book/results``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dgmp import files
from dgmp.planning import methods as registry

DIRECTORY = Path("../book/results")
"""Default directory of the result files, relative to the notebooks' working directory."""


def _plain(value):
    """``value`` with numpy scalars/arrays turned into JSON types; NaN becomes None."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"values: {type(value).__name__} is not JSON-serialisable ({value!r})")


def record(name: str, values: dict, directory: str | Path = DIRECTORY) -> Path:
    """Write one chapter's measured figures to ``directory/name.json`` (atomically).

    Parameters
    ----------
    name : str
        The chapter's key, e.g. ``"03_learning"`` (letters, digits, ``_`` and ``-``).
    values : dict
        JSON-like values (numbers, strings, bools, None, lists, nested dicts); numpy scalars
        and arrays are converted, non-finite floats become ``null``.
    directory : str or Path
        Where the results live (created if missing).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        If ``name`` is empty or holds other characters.
    TypeError
        If a value cannot be written as JSON.
    """
    if not name or not all(c.isalnum() or c in "_-" for c in name):
        raise ValueError(f"name: expected letters, digits, '_' or '-', got {name!r}")
    if not isinstance(values, dict):
        raise TypeError(f"values: expected a dict, got {type(values).__name__}")
    text = json.dumps(_plain(values), indent=1, sort_keys=True) + "\n"
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{name}.json"
    return files.atomic_write_text(path, text)


def load(directory: str | Path = DIRECTORY) -> dict[str, dict]:
    """Every recorded chapter's figures, by name (empty when nothing was recorded).

    Parameters
    ----------
    directory : str or Path

    Returns
    -------
    dict
        ``{name: values}`` for each ``name.json`` in ``directory``.

    Raises
    ------
    ValueError
        If a file is not valid JSON (naming the file).
    """
    out = {}
    for path in sorted(Path(directory).glob("*.json")):
        try:
            out[path.stem] = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not valid JSON ({exc})") from None
    return out


# --------------------------------------------------------------------------------------------
# Success rates with their uncertainty
# --------------------------------------------------------------------------------------------

CONFIDENCE = 0.95
"""Confidence level of every success rate's interval (Wilson score interval)."""


def wilson_interval(successes: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson score interval of a success rate, by ``scipy.stats.binomtest``.

    Parameters
    ----------
    successes : int
        Successes, 0 <= successes <= n.
    n : int
        Trials (e.g. feasible cases), >= 0.
    confidence : float
        Confidence level in (0, 1).

    Returns
    -------
    (float, float)
        Lower and upper bound of the rate, fractions in [0, 1]; ``(nan, nan)`` when ``n`` is 0
        (no trial, no rate).

    Raises
    ------
    ValueError
        If ``successes`` or ``n`` is not a whole number, they are out of range, or
        ``confidence`` is not in (0, 1).
    """
    for name, value in (("successes", successes), ("n", n)):
        if isinstance(value, bool) or not float(value).is_integer() or value < 0:
            raise ValueError(f"{name}: expected a whole number >= 0, got {value!r}")
    if successes > n:
        raise ValueError(f"successes: expected at most n = {n}, got {successes!r}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence: expected a level in (0, 1), got {confidence!r}")
    if n == 0:
        return math.nan, math.nan
    from scipy.stats import binomtest

    ci = binomtest(int(successes), int(n)).proportion_ci(confidence_level=confidence,
                                                         method="wilson")
    return float(ci.low), float(ci.high)


def format_rate(successes: int, n: int, confidence: float = CONFIDENCE) -> str:
    """A success rate with its Wilson interval, e.g. ``"20/27 (74%, 55-87%)"``.

    Parameters
    ----------
    successes, n : int
        Successes and trials (see :func:`wilson_interval`).
    confidence : float

    Returns
    -------
    str
        ``"k/n (rate%, low-high%)"`` in whole percents; ``"0/0"`` when ``n`` is 0.
    """
    low, high = wilson_interval(successes, n, confidence)
    if n == 0:
        return "0/0"
    return (f"{int(successes)}/{int(n)} ({100 * successes / n:.0f}%, "
            f"{100 * low:.0f}-{100 * high:.0f}%)")


def intervals_overlap(a: tuple[float, float], b: tuple[float, float]) -> bool:
    """Whether two closed intervals ``(low, high)`` share a point (False if either has a NaN)."""
    if any(math.isnan(x) for x in (*a, *b)):
        return False
    return a[0] <= b[1] and b[0] <= a[1]


# --------------------------------------------------------------------------------------------
# The results page: the paper's numbers beside the replication's
# --------------------------------------------------------------------------------------------

PAPER_SUCCESS = {"mcrrm": (22, 24), "mean": (3, 24), "rrt": (0, 24)}
"""The paper's sugar results (Sec. 4): (successes, feasible cases) of DGMP, the mean
time-aligned trajectory and RRT; 3 of the 27 cases were infeasible. The paper gives RRT's
count as "none". (Also ``dgmp.study.experiment.PAPER_SUCCESS``.)"""

OVERLAP = "overlap"
"""Start of a success rate's comparison when its interval and the paper's share a point."""
APART = "apart"
"""Start of a success rate's comparison when its interval and the paper's do not overlap."""
BESIDE = "ours beside the paper's DGMP"
"""Start of the comparison of our DGMP variant's rate with the paper's DGMP (not a replication)."""

GAP_FACTOR = 10.0
"""Fig. 5's "orders of magnitude": the PRM / MC-RRM cost ratio must be at least this."""

ON_TABLE_FRACTION = 0.9
"""Table cleaning: the towel counts as kept on the table when at least this fraction of the
wiping slots are within tolerance of the table top (the paper: "successfully complete the
wiping task" in every execution, Sec. 4)."""

NOT_RUN = "not run in this build"
"""What the table shows for an expected entry that no chapter of this build recorded."""

BEYOND = "beyond the paper"
"""The comparison of a row that the paper has no number for."""


class MissingResultError(LookupError):
    """An entry the results page expects was not recorded by its chapter."""


@dataclass(frozen=True)
class Row:
    """One row of the results table.

    Attributes
    ----------
    quantity : str
        What is measured, as the table shows it.
    chapter : str
        The recording chapter's key (the notebook's stem), e.g. ``"05_mcrrm"``.
    keys : tuple of str
        Dotted paths into that chapter's JSON (``"methods.mcrrm.successes"``); what they mean
        depends on ``kind`` (see :func:`compare`).
    kind : str
        ``"seconds"`` (one value, s), ``"rate"`` (successes, feasible), ``"beside"`` (a rate
        shown beside the paper's rate of another method, our variant beside the paper's DGMP),
        ``"count"`` (one integer),
        ``"gap"`` (cost ratio, samples), ``"fraction"`` (a fraction in [0, 1]), ``"no_contact"``
        (a bool "collided", optionally a clearance in metres) or ``"value"`` (any one value).
    paper : float, tuple or None
        The paper's number: seconds, ``(successes, feasible)``, a count, the minimum ratio or
        fraction; ``None`` when the paper reports none.
    paper_text : str
        The paper's value as the table prints it; for a rate, what follows the rate and its
        interval (:func:`format_rate` of ``paper``, computed), ``"—"`` for nothing.
    section : str
        Where in the paper the value is reported.
    """

    quantity: str
    chapter: str
    keys: tuple
    kind: str
    paper: object = None
    paper_text: str = "—"
    section: str = "—"


KINDS = ("seconds", "rate", "beside", "count", "gap", "fraction", "no_contact", "value")

SUGAR = "06_sugar_experiment"
CASE_SETS = {"committed": "", "held-out": "heldout."}
"""Chapter 6's case sets, by the name the table shows, and where their figures are recorded
(``methods.<method>...`` for the committed cases, ``heldout.methods.<method>...`` for the
held-out ones)."""
SUGAR_METHODS = tuple((name, registry.get(name).label,
                       "beside" if registry.get(name).beside else "rate",
                       registry.get(name).beside or registry.get(name).paper)
                      for name in ("mcrrm", "mcrrm-repair", "mean", "rrt", "rrt-connect"))
"""Chapter 6's methods on the results page: (method, label, kind, method of
:data:`PAPER_SUCCESS` it is compared with, or None)."""


def _sugar_rows() -> list:
    """The feasible-case count and every method's success rate, for each of chapter 6's sets."""
    rows = []
    for name, at in CASE_SETS.items():
        rows.append(Row(f"feasible test cases, {name}", SUGAR, (f"{at}methods.mcrrm.feasible",),
                        "count", 24, "24 of 27", "Sec. 4"))
        for method, label, kind, paper in SUGAR_METHODS:
            keys = (f"{at}methods.{method}.successes", f"{at}methods.{method}.feasible")
            rows.append(Row(f"{label} successes, {name}", SUGAR, keys, kind,
                            PAPER_SUCCESS[paper] if paper else None,
                            "the paper's DGMP" if kind == "beside" else "—",
                            "Sec. 4" if paper else "—"))
    return rows

PAPER_ROWS = (
    Row("learning time (7 sugar demos)", "03_learning", ("learn_seconds",), "seconds",
        42.0, "42 s", "Sec. 4"),
    Row("planning time, no obstacle", "05_mcrrm", ("no_obstacle_plan_seconds",), "seconds",
        1.5, "1.5 s", "Sec. 4"),
    Row("planning time, obstacle (mean over cases)", SUGAR,
        ("obstacle_plan_seconds_mean",), "seconds", 410.0, "410 s (mean)", "Sec. 4"),
    Row("planning time, obstacle (chapter 5's case)", "05_mcrrm",
        ("obstacle_plan_seconds",), "seconds", 410.0, "410 s (mean)", "Sec. 4"),
    *_sugar_rows(),
    Row("Fig. 5: PRM / MC-RRM path cost (median)", "05_mcrrm",
        ("fig5_ratio_median", "fig5_samples"), "gap", GAP_FACTOR,
        "orders of magnitude", "Sec. 4, Fig. 5"),
    Row("cleaning: towel on the table (wiping slots)",
        "07_table_cleaning", ("towel_on_table_fraction",), "fraction", ON_TABLE_FRACTION,
        "on the table in every run", "Sec. 4, Figs. 3, 9"),
    Row("cleaning: the plan avoids the bowl", "07_table_cleaning",
        ("collided", "min_clearance_m"), "no_contact", True, "no contact", "Sec. 4, Fig. 9"),
    Row("cleaning: planning time", "07_table_cleaning", ("plan_seconds",), "seconds"),
    Row("learning time (6 cleaning demos)", "03_learning", ("cleaning_learn_seconds",),
        "seconds"),
)
"""The rows every build shows, in order; the paper's values are those of Sec. 4."""

BEYOND_CHAPTERS = ("08_beyond", "09_time_monotone", "10_how_sure")
"""Chapters whose recorded figures the table lists whole, as rows beyond the paper."""


def lookup(results: dict, chapter: str, key: str):
    """The value at the dotted path ``key`` of ``results[chapter]``.

    Raises
    ------
    MissingResultError
        If the chapter recorded nothing, or not that entry (the message names both).
    """
    if chapter not in results:
        raise MissingResultError(f"{chapter}.json: the chapter recorded no results "
                                 f"(expected '{key}'); did notebooks/{chapter} run and call "
                                 f"dgmp.study.report.record('{chapter}', ...)?")
    value = results[chapter]
    for part in key.split("."):
        if not isinstance(value, dict) or part not in value:
            raise MissingResultError(f"{chapter}.json: no entry '{key}' (the results page "
                                     f"expects it; did the chapter stop recording it?)")
        value = value[part]
    return value


def _fmt_number(x) -> str:
    """A number with about three significant figures, without scientific notation below 1e6."""
    if isinstance(x, bool) or x is None:
        return str(x)
    if isinstance(x, int):
        return f"{x:,}"
    x = float(x)
    if x == 0 or not math.isfinite(x):
        return f"{x:g}"
    if abs(x) >= 1e6 or abs(x) < 1e-3:
        return f"{x:.3g}"
    digits = max(0, 2 - int(math.floor(math.log10(abs(x)))))
    return f"{x:,.{digits}f}"


def _interval_text(a: tuple[float, float], b: tuple[float, float]) -> str:
    """How two rate intervals (fractions) relate, in whole percents."""
    if intervals_overlap(a, b):
        return (f"95% intervals share {100 * max(a[0], b[0]):.0f}-"
                f"{100 * min(a[1], b[1]):.0f}%")
    side = "above" if a[0] > b[1] else "below"
    return f"95% intervals do not overlap (ours {side} the paper's)"


def compare(kind: str, values: tuple, paper=None) -> tuple[str, str]:
    """Format a replication's value and compare it with the paper's.

    Parameters
    ----------
    kind : str
        One of :data:`KINDS` (see :class:`Row`).
    values : tuple
        The recorded values, in the order of the row's ``keys``.
    paper : optional
        The paper's value (see :class:`Row`); ``None``: no comparison.

    Returns
    -------
    replication : str
        The value as the table prints it.
    comparison : str
        Starts with a verdict of :data:`VERDICTS` followed by the computed figure it rests on:
        ``"meets"`` or ``"differs"`` (a time meets the paper's when it is no longer; the text
        gives the factor); for a success rate, :data:`OVERLAP` or :data:`APART` (its 95% Wilson
        interval and the paper's share a point, or not: intervals are compared, not points);
        for ``"beside"``, :data:`BESIDE` and how the intervals relate. :data:`BEYOND` without a
        paper value.
    """
    if kind not in KINDS:
        raise ValueError(f"kind: expected one of {KINDS}, got {kind!r}")
    if kind == "seconds":
        s = float(values[0])
        text = f"{_fmt_number(s)} s"
        if paper is None:
            return text, BEYOND
        ratio = paper / s if s > 0 else math.inf
        if ratio >= 1:
            return text, f"meets: {_fmt_number(ratio)}× faster"
        return text, f"differs: {_fmt_number(1 / ratio)}× slower"
    if kind in ("rate", "beside"):
        successes, feasible = int(values[0]), int(values[1])
        text = format_rate(successes, feasible)
        if paper is None:
            return text, BEYOND
        if feasible == 0:
            return text, ("differs" if kind == "rate" else BESIDE) + ": no feasible case"
        ours, theirs = wilson_interval(successes, feasible), wilson_interval(*paper)
        how = _interval_text(ours, theirs)
        if kind == "beside":
            return text, f"{BESIDE}: {how}"
        return text, f"{OVERLAP if intervals_overlap(ours, theirs) else APART}: {how}"
    if kind == "count":
        n = int(values[0])
        if paper is None:
            return f"{n:,}", BEYOND
        return f"{n:,}", ("meets: equal" if n == paper else f"differs: {n - paper:+d}")
    if kind == "gap":
        ratio = float(values[0])
        text = f"{_fmt_number(ratio)}×" + (f" at {int(values[1]):,} samples" if len(values) > 1 else "")
        if paper is None:
            return text, BEYOND
        orders = math.log10(ratio) if ratio > 0 else -math.inf
        verdict = "meets" if ratio >= paper else "differs"
        return text, f"{verdict}: {orders:.1f} orders of magnitude (≥ {math.log10(paper):g})"
    if kind == "fraction":
        f = float(values[0])
        text = f"{100 * f:.0f}%"
        if paper is None:
            return text, BEYOND
        verdict = "meets" if f >= paper else "differs"
        return text, f"{verdict}: {100 * f:.0f}% {'≥' if f >= paper else '<'} {100 * paper:.0f}%"
    if kind == "no_contact":
        collided = bool(values[0])
        text = "collided" if collided else "no contact"
        if len(values) > 1 and values[1] is not None:
            text += f", clearance {1e3 * float(values[1]):.1f} mm"
        if paper is None:
            return text, BEYOND
        return text, ("differs: the plan collides" if collided else "meets: no contact")
    value = values[0]
    text = _fmt_number(value) if isinstance(value, (int, float)) else str(value)
    return text, BEYOND


VERDICTS = ("meets", OVERLAP, BESIDE, APART, "differs", BEYOND)
"""The verdicts a comparison starts with (:func:`compare`)."""


def verdict(comparison: str) -> str:
    """The verdict a comparison of :func:`compare` starts with, or ``"not run"`` (e.g. "—")."""
    for v in VERDICTS:
        if comparison.startswith(v):
            return v
    return "not run"


def leaves(values: dict, prefix: str = "") -> list[tuple[str, object]]:
    """``(dotted key, value)`` for every scalar (not list) in a nested dict, in sorted key order.

    Parameters
    ----------
    values : dict
        One chapter's recorded figures (nested dicts allowed).
    prefix : str
        Prepended to every key.

    Returns
    -------
    list of (str, object)
    """
    out = []
    for k in sorted(values):
        v = values[k]
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out += leaves(v, key + ".")
        elif not isinstance(v, list):
            out.append((key, v))
    return out


HEADLINE = "headline"
"""Key of an optional flat dict ``{label: value}`` in a chapter's results: the figures of that
chapter the results page lists (the chapter's other figures are listed only in full)."""


def beyond_rows(results: dict, chapters=BEYOND_CHAPTERS) -> list[Row]:
    """Rows for the headline figures of the chapters beyond the paper.

    A method table (``methods: {name: {successes, feasible, ...}}``) gives a success-rate row
    per method and a row per other scalar of that method; a ``"headline"`` dict gives a row per
    entry; the chapter's other top-level scalars (``quick`` excepted) give a row each. A chapter
    that yields no such row, or recorded nothing, gives one row that counts all its figures
    (``keys == ()``).

    Parameters
    ----------
    results : dict
        ``{chapter: values}`` as returned by :func:`load`.
    chapters : sequence of str
        The chapters beyond the paper, in table order.

    Returns
    -------
    list of Row
    """
    rows = []
    for chapter in chapters:
        values = results.get(chapter, {})
        found = []
        methods = values.get("methods") if isinstance(values.get("methods"), dict) else {}
        for name, figures in sorted(methods.items()):   # record() writes keys sorted
            prefix = f"methods.{name}."
            if isinstance(figures, dict) and {"successes", "feasible"} <= set(figures):
                found.append(Row(f"{name}: successes", chapter,
                                 (prefix + "successes", prefix + "feasible"), "rate"))
            for key, _ in leaves(figures if isinstance(figures, dict) else {}, prefix):
                if key.rsplit(".", 1)[1] not in ("successes", "feasible", "rate"):
                    found.append(Row(f"{name}: {key.rsplit('.', 1)[1].replace('_', ' ')}",
                                     chapter, (key,), "value"))
        headline = values.get(HEADLINE) if isinstance(values.get(HEADLINE), dict) else {}
        for label, value in headline.items():
            if not isinstance(value, (dict, list)):
                found.append(Row(str(label), chapter, (f"{HEADLINE}.{label}",), "value"))
        for key, value in sorted(values.items()):
            if key not in ("quick", "methods", HEADLINE) and not isinstance(value, (dict, list)):
                found.append(Row(key.replace("_", " "), chapter, (key,), "value"))
        rows += found or [Row(f"{chapter}: all recorded figures", chapter, (), "value")]
    return rows


def results_table(results: dict, chapters=None, strict: bool = True,
                  rows=None) -> "pandas.DataFrame":
    """The results page's table: the paper's value beside the replication's, row by row.

    Parameters
    ----------
    results : dict
        ``{chapter: values}`` as returned by :func:`load`.
    chapters : collection of str, optional
        The chapters this build ran (notebook stems). A row of a chapter not among them shows
        :data:`NOT_RUN` whatever ``strict`` is; ``None``: every row's chapter is expected.
    strict : bool
        When True an expected entry that is missing raises; when False it shows :data:`NOT_RUN`.
    rows : sequence of Row, optional
        Default: :data:`PAPER_ROWS` followed by :func:`beyond_rows` of ``results``.

    Returns
    -------
    pandas.DataFrame
        One row per :class:`Row`, columns ``quantity``, ``paper`` (the value and, in brackets,
        the section of the paper that reports it), ``replication``, ``comparison``, ``source``
        (the file ``<chapter>.json``, written by the notebook ``notebooks/<chapter>``).

    Raises
    ------
    MissingResultError
        If ``strict`` and a chapter of this build did not record an entry the table needs (a
        variant's row, kind ``"beside"``, is not needed when its chapter recorded
        ``"variant": None``: it skipped the variant, e.g. on an engine it does not plan on).
    """
    import pandas as pd

    if rows is None:
        rows = list(PAPER_ROWS) + beyond_rows(results)
    table = []
    for row in rows:
        if row.kind not in KINDS:
            raise ValueError(f"rows: {row.quantity!r} has kind {row.kind!r}, expected one of {KINDS}")
        expected = chapters is None or row.chapter in chapters
        try:
            if not row.keys:   # a chapter without headline figures: count them all
                if row.chapter not in results:
                    raise MissingResultError(f"{row.chapter}.json: the chapter recorded no "
                                             f"results; did notebooks/{row.chapter} run and "
                                             f"call dgmp.study.report.record('{row.chapter}', ...)?")
                n = len(leaves(results[row.chapter]))
                replication, comparison = f"{n} figures (listed in full below)", BEYOND
            else:
                values = tuple(lookup(results, row.chapter, k) for k in row.keys)
                if values[0] is None:   # record() writes a non-finite number as null
                    replication = "null (not finite)"
                    comparison = "—" if row.paper is None else "differs: nothing finite recorded"
                else:
                    replication, comparison = compare(row.kind, values, row.paper)
        except MissingResultError:
            skipped = (row.kind == "beside"
                       and results.get(row.chapter, {}).get("variant", NOT_RUN) is None)
            if strict and expected and not skipped:
                raise
            replication, comparison = NOT_RUN, "—"
        paper = row.paper_text
        if row.kind in ("rate", "beside") and isinstance(row.paper, tuple):
            paper = format_rate(*row.paper) + ("" if paper == "—" else f", {paper}")
        paper = paper if row.section == "—" else f"{paper} ({row.section})"
        table.append({"quantity": row.quantity, "paper": paper, "replication": replication,
                      "comparison": comparison,
                      "source": f"{row.chapter}.json"})
    return pd.DataFrame(table)
