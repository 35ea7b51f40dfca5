"""Tests of MC-RRM's time rule for looping guiding paths (Sec. 3.2.2, the paper's future work)."""

import numpy as np
import pytest

from dgmp.fast.mcrrm import plan_mcrrm
from dgmp.problem import (MCRRMOptions, alignment_measures, default_d_max, guide_arclength,
                          time_index, time_index_window, trajectory_cost)
from dgmp.world.planar import (HAIRPIN_OBSTACLE, hairpin_curve, hairpin_problem, planar_problem,
                               points_in_polygons, time_grid_optimum)

SAMPLES = 2000


@pytest.fixture(scope="module")
def hairpin():
    return hairpin_problem()


@pytest.fixture(scope="module")
def plans(hairpin):
    return {rule: plan_mcrrm(hairpin, MCRRMOptions(max_samples=SAMPLES, time_rule=rule), rng=0)
            for rule in ("nearest", "parent")}


def test_hairpin_comes_back_along_itself():
    """The hairpin path runs at constant speed and its return pass lies near its outbound pass."""
    g = hairpin_curve(200)
    step = np.linalg.norm(np.diff(g, axis=0), axis=1)
    assert np.allclose(step, step[0], rtol=0.01)  # chords where straight meets circle
    assert np.allclose(g[0], [0.15, 0.3]) and np.allclose(g[-1], [0.15, 0.7])
    d = np.linalg.norm(g[:, None] - g[None], axis=2)
    far_in_time = np.abs(np.arange(200)[:, None] - np.arange(200)[None]) > 100
    assert d[far_in_time].min() < 0.45  # two slots 100+ apart are close in C-space


def test_time_index_window_is_the_nearest_within_the_window(hairpin):
    """k(x) near the parent equals a brute-force argmin over the slots within the window."""
    rng = np.random.default_rng(0)
    X = rng.uniform(0, 1, (300, 2))
    tp = rng.integers(0, hairpin.T, 300)
    s = guide_arclength(hairpin)
    w = 0.15
    got = time_index_window(hairpin, X, tp, w)
    d = np.linalg.norm(X[:, None] - hairpin.guide[None], axis=2)
    d[np.abs(s[None, :] - s[tp][:, None]) > w] = np.inf
    assert np.array_equal(got, np.argmin(d, axis=1))
    assert np.all(np.abs(s[got] - s[tp]) <= w)


def test_unbounded_window_is_the_papers_nearest_rule(hairpin):
    """With a window longer than the path the windowed rule is the paper's k(x)."""
    X = np.random.default_rng(1).uniform(0, 1, (400, 2))
    tp = np.zeros(400, dtype=int)
    assert np.array_equal(time_index_window(hairpin, X, tp, 10.0), time_index(hairpin, X))


def test_nearest_rule_jumps_over_the_loop_and_parent_rule_does_not(hairpin, plans):
    """On the hairpin the paper's k(x) plan jumps over most slots; the parent rule's does not."""
    T = hairpin.T
    orig = alignment_measures(hairpin, plans["nearest"])
    var = alignment_measures(hairpin, plans["parent"])
    assert plans["nearest"].solved and plans["parent"].solved
    assert orig["max_jump"] > T // 2 and orig["skipped_fraction"] > 0.5
    assert var["max_jump"] <= 10 and var["skipped_fraction"] < 0.1  # guide points by the box
    assert plans["parent"].cost < 0.1 * plans["nearest"].cost


def test_parent_rule_keeps_every_edge_forward_and_within_the_window(hairpin, plans):
    """Node slots never decrease along any edge and no edge spans more than the window."""
    p = plans["parent"]
    s = guide_arclength(hairpin)
    src, dst = p.edges[:, 0], p.edges[:, 1]
    ts, td = p.node_times[src], p.node_times[dst]
    assert len(p.edges) > 1000 and np.all(ts <= td)
    window = 2 * default_d_max(hairpin)
    assert np.all(s[td] - s[ts] <= window + 1e-12)
    assert np.all(np.diff(p.t) >= 0)
    # the negative control: the paper's rule does join the two passes
    q = plans["nearest"]
    assert np.max(s[q.node_times[q.edges[:, 1]]] - s[q.node_times[q.edges[:, 0]]]) > window


def test_default_time_rule_is_the_papers_nearest_guide_point(hairpin, plans):
    """By default every node not on the guide takes the slot of its nearest guide point."""
    assert MCRRMOptions().time_rule == "nearest"
    p = plans["nearest"]
    new = np.arange(hairpin.T, len(p.nodes))  # the free guide points come first ...
    free = np.count_nonzero(p.component[:hairpin.T] >= 0)
    new = np.arange(free, len(p.nodes))       # ... then the grown nodes
    assert new.size > 1000
    assert np.array_equal(p.node_times[new], time_index(hairpin, p.nodes[new]))
    again = plan_mcrrm(hairpin, MCRRMOptions(max_samples=SAMPLES), rng=0)
    assert again.cost == p.cost and np.array_equal(again.node_times, p.node_times)


def test_parent_rule_matches_the_original_where_the_path_does_not_loop():
    """On Figure 4's bump (no loop) the parent rule builds the same roadmap and plan."""
    bump = planar_problem()
    a = plan_mcrrm(bump, MCRRMOptions(max_samples=1500), rng=3)
    b = plan_mcrrm(bump, MCRRMOptions(max_samples=1500, time_rule="parent"), rng=3)
    assert a.cost == b.cost and np.array_equal(a.node_times, b.node_times)


def test_time_grid_optimum_is_a_consistent_reference(hairpin, plans):
    """The configuration x time optimum is free, moves at most radius per slot, and beats both."""
    g = time_grid_optimum(hairpin, n=101, radius=0.03)
    assert g.solved and len(g.q) == hairpin.T and np.array_equal(g.t, np.arange(hairpin.T))
    assert np.isclose(g.cost, trajectory_cost(hairpin, g.q, g.t), rtol=1e-12)
    assert np.all(np.linalg.norm(np.diff(g.q, axis=0), axis=1) <= 0.03 + 1e-12)
    f = np.linspace(0, 1, 50)
    dense = g.q[:-1, None] + f[None, :, None] * np.diff(g.q, axis=0)[:, None]
    assert not points_in_polygons(dense.reshape(-1, 2), [HAIRPIN_OBSTACLE]).any()
    assert (hairpin.T - 1) * 0.01 < g.cost < plans["parent"].cost < plans["nearest"].cost


def test_alignment_measures_of_the_guide_itself():
    """The guiding path of a free problem has unit steps, skips nothing and never lags."""
    free = hairpin_problem(obstacles=())
    g = time_grid_optimum(free, n=21, radius=0.12)
    m = alignment_measures(free, g)
    assert m["max_jump"] == 1 and m["skipped_fraction"] == 0.0
    guided = plan_mcrrm(free, MCRRMOptions(max_samples=10), rng=0)  # free guide: returned at once
    m = alignment_measures(free, guided)
    assert m["max_jump"] == 1 and m["skipped_fraction"] == 0.0 and m["max_lag"] == 0.0


@pytest.mark.parametrize("field, value, message", [
    ("time_rule", "monotone", "time_rule"), ("time_window", 0.0, "time_window"),
    ("time_window", -1.0, "time_window")])
def test_bad_time_options_are_refused(field, value, message):
    """Unknown time rules and non-positive windows raise ValueError naming the field."""
    with pytest.raises(ValueError, match=message):
        MCRRMOptions(**{field: value})


def test_unsolved_plan_has_no_alignment(hairpin):
    """alignment_measures refuses a plan without a solution."""
    p = plan_mcrrm(hairpin, MCRRMOptions(max_samples=0), rng=0)
    with pytest.raises(ValueError, match="plan"):
        alignment_measures(hairpin, p)
