"""Tests for dgmp.planning.guide: the guiding path, argmin of H(θ, t) under the joint limits (Sec. 3.2.2)."""

import dataclasses
import time

import numpy as np
import pytest
from scipy.optimize import minimize

from dgmp.learning import features, model
from dgmp.planning import guide
from dgmp.world import robot
from learning_demos import joint_demos, sugar_demos

BOUNDS = list(zip(robot.LOWER, robot.UPPER))


@pytest.fixture(scope="module")
def sugar_case():
    """Sugar-like model, its cost metric in demonstration 0's scene, and the guiding path."""
    demos = sugar_demos(np.random.default_rng(0))
    m = model.learn(demos)
    H = m.cost(demos[0].landmarks)
    start = time.perf_counter()
    path = guide.guiding_path(H)
    print(f"\nguiding path: T = {m.T} slots in {time.perf_counter() - start:.3f} s")
    return m, H, path


@pytest.fixture(scope="module")
def consistent_case():
    """Demonstrations equal up to timing, their model, cost metric and guiding path."""
    demos = joint_demos(np.random.default_rng(1), consistent=True)
    m = model.learn(demos)
    H = m.cost(demos[0].landmarks)
    return demos, m, H, guide.guiding_path(H)


@pytest.fixture(scope="module")
def limit_case(consistent_case):
    """A model whose optimum leaves the joint limits: RElbowRoll's mean pushed 0.15 rad above its limit.

    The landmark means are the features of the pushed (unreachable) configurations, so the
    unconstrained minimum (H = 0) lies outside the limits in the middle third of the slots.
    """
    demos, m, _, _ = consistent_case
    q = m.joint_mean.copy()
    mid = np.arange(m.T // 3, 2 * m.T // 3)
    q[mid, 4] = robot.UPPER[4] + 0.15
    mean = features.motion_features(q, demos[0].landmarks, m.landmarks, m.tool)
    pushed = dataclasses.replace(m, mean=mean)
    H = pushed.cost(demos[0].landmarks)
    return H, mid, guide.guiding_path(H)


def slot_minimum(H, t, q0):
    """Independent per-slot minimiser: scipy's bounded Powell search on H alone (no gradients)."""
    res = minimize(lambda v: H(v[None], t)[0], q0, method="Powell", bounds=BOUNDS,
                   options={"xtol": 1e-10, "ftol": 1e-15, "maxfev": 50000})
    return res.x, res.fun


# ---------------------------------------------------------------------------


def test_guide_is_within_limits_and_no_worse_than_the_mean(sugar_case):
    """Every guide point is within the joint limits and H(guide_t) <= H(θ̂_t) at every slot."""
    m, H, path = sugar_case
    assert path.shape == (m.T, 6)
    assert np.all(robot.within_limits(path, tol=0.0))
    t = np.arange(m.T)
    hg, hm = H(path, t), H(m.joint_mean, t)
    assert np.all(hg <= hm)
    assert np.median(hg) < 0.8 * np.median(hm)                     # it did improve


def test_guide_is_a_local_minimum(sugar_case):
    """Small random perturbations (kept within the limits) never lower H beyond round-off."""
    m, H, path = sugar_case
    t = np.arange(m.T)
    h0 = H(path, t)
    rng = np.random.default_rng(4)
    for scale in (1e-5, 1e-4, 1e-3, 1e-2):
        for _ in range(5):
            P = np.clip(path + scale * rng.normal(size=path.shape), robot.LOWER, robot.UPPER)
            assert np.all(H(P, t) >= h0 - 1e-9 * (1 + h0)), f"scale {scale}"


def test_guide_satisfies_first_order_conditions(sugar_case):
    """The projected gradient of H vanishes at every guide point (relative to the gradient's scale at θ̂)."""
    m, H, path = sugar_case
    t = np.arange(m.T)
    pg = guide.projected_gradient(H, path, t)
    g0 = np.linalg.norm(H.value_and_gradient(m.joint_mean, t)[1], axis=1)
    assert np.all(np.linalg.norm(pg, axis=1) <= 1e-3 * g0 + 1e-6)


def test_guide_matches_an_independent_minimiser(sugar_case):
    """At sampled slots a gradient-free bounded Powell search started from θ̂_t finds no lower H."""
    m, H, path = sugar_case
    for t in np.random.default_rng(6).choice(m.T, 6, replace=False):
        _, best = slot_minimum(H, t, m.joint_mean[t])
        assert H(path[t][None], t)[0] <= best * (1 + 1e-7) + 1e-12


def test_guide_is_as_smooth_as_the_mean(sugar_case):
    """Adjacent guide points are about as close as adjacent mean configurations (no jumps between minima)."""
    m, _, path = sugar_case
    step = np.abs(np.diff(path, axis=0)).max()
    assert step <= 2 * np.abs(np.diff(m.joint_mean, axis=0)).max() + 1e-2


def test_consistent_demonstrations_are_reproduced(consistent_case):
    """Demonstrations equal up to timing: the guide is their (aligned) joint angles."""
    demos, m, H, path = consistent_case
    shown = m.aligned[:, :, :6]                                    # demo i's q at its aligned slots
    np.testing.assert_allclose(path, m.joint_mean, atol=1e-4)
    err = np.abs(path[None] - shown)
    assert err.max() < 1e-2 and err.mean() < 1e-3
    assert H(path, np.arange(m.T)).max() < 1e-3


def test_guide_at_a_joint_limit(limit_case):
    """When the optimum lies beyond RElbowRoll's limit the guide sits on the limit, at a KKT point."""
    H, mid, path = limit_case
    assert np.all(robot.within_limits(path, tol=0.0))
    np.testing.assert_allclose(path[mid, 4], robot.UPPER[4], atol=1e-9)
    t = np.arange(H.T)
    _, grad = H.value_and_gradient(path, t)
    assert np.all(grad[mid, 4] < 0)                                # H would fall beyond the limit
    pg = guide.projected_gradient(H, path, t)
    assert np.all(np.linalg.norm(pg, axis=1) <= 1e-3 * np.abs(grad[:, 4]).max() + 1e-6)
    for k in mid[:: len(mid) // 4]:
        _, best = slot_minimum(H, k, np.clip(H.model.joint_mean[k], robot.LOWER, robot.UPPER))
        assert H(path[k][None], k)[0] <= best * (1 + 1e-7) + 1e-12


def test_start_is_validated(consistent_case):
    """A start of the wrong shape or with NaN raises ValueError naming 'start'."""
    _, m, H, _ = consistent_case
    with pytest.raises(ValueError, match="start"):
        guide.guiding_path(H, start=np.zeros((m.T - 1, 6)))
    bad = m.joint_mean.copy()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match="start"):
        guide.guiding_path(H, start=bad)


def test_other_start_reaches_the_same_path(sugar_case):
    """Started from the mean shifted by 0.05 rad, the solver returns to the same guiding path."""
    m, H, path = sugar_case
    other = guide.guiding_path(H, start=m.joint_mean + 0.05)
    t = np.arange(m.T)
    np.testing.assert_allclose(H(other, t), H(path, t), rtol=1e-6)
    np.testing.assert_allclose(other, path, atol=1e-3)


@pytest.mark.parametrize("max_iter", [100, 3])
def test_compiled_iterations_equal_the_numpy_batch(sugar_case, limit_case, max_iter):
    """dgmp.fast.guide.lm_iterations (one compiled loop per slot) ends where the batched NumPy
    iteration does: same stalled slots (none converge in 3 iterations), iterates within 1e-7 rad
    and costs within 1e-10 relative, also with slots held on a joint limit."""
    from dgmp.fast import guide as fastguide
    for H in (sugar_case[1], limit_case[0]):
        x0 = np.clip(H.model.joint_mean, robot.LOWER, robot.UPPER)
        x_ref, c_ref, s_ref = guide.lm_iterations_numpy(H, x0, max_iter)
        x, c, s = fastguide.lm_iterations(x0, np.arange(H.T), robot.LOWER, robot.UPPER,
                                          max_iter, 1e-9, guide._MU0, guide._MU_MIN,
                                          guide._MU_MAX, guide._EPS, *H._kernel_args())
        np.testing.assert_array_equal(s, s_ref)
        np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-7)
        np.testing.assert_allclose(c, c_ref, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(c, H(x, np.arange(H.T)), rtol=1e-12, atol=1e-14)
        assert s.any() == (max_iter == 3)
