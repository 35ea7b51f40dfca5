"""Tests for dgmp.learning.align: DTW, resampling, statistics, regularisation, the alignment loop."""

import dtw as dtwpy  # dtw-python, the independent reference implementation (test-only)
import numpy as np
import pytest

from dgmp.learning.align import (align, dtw, euclidean_distance, mahalanobis_distance, regularize,
                                 statistics, warp_to_reference, weights)

# ---------------------------------------------------------------------------
# synthetic demonstrations with known time warps
# ---------------------------------------------------------------------------


def base_motion(u):
    """A smooth 3-D motion over phase u in [0, 1]; shape (len(u), 3)."""
    return np.stack(
        [np.sin(2 * np.pi * u) + 0.5 * np.sin(6 * np.pi * u), np.cos(3 * np.pi * u),
         u**2 - 0.3 * np.sin(4 * np.pi * u)],
        axis=-1,
    )


def random_warp(rng, n_knots=6, strength=0.5):
    """A random monotone piecewise-linear phase map phi: [0, 1] -> [0, 1] as (knots_in, knots_out)."""
    inc = rng.uniform(1 - strength, 1 + strength, n_knots)
    out = np.r_[0.0, np.cumsum(inc)]
    return np.linspace(0, 1, n_knots + 1), out / out[-1]


def phase(warp, T):
    """Phase of each of T samples under a warp."""
    return np.interp(np.linspace(0, 1, T), *warp)


def true_map(warps, lens, i, j):
    """Fractional sample of sequence j that corresponds to each sample of sequence i."""
    xj, kj = warps[j]
    return (lens[j] - 1) * np.interp(phase(warps[i], lens[i]), kj, xj)


def pairwise_error(al, warps, lens):
    """Mean |error| in samples of the demo-to-demo correspondences an alignment implies.

    Maps sample s of demo i to slot g_i(s) and then to demo j by tau_j; this does
    not depend on where the common time axis sits.
    """
    T = al.taus.shape[1]
    errs = [
        np.abs(np.interp(al.warps[i], np.arange(T), al.taus[j]) - true_map(warps, lens, i, j)).mean()
        for i in range(len(lens))
        for j in range(len(lens))
        if i != j
    ]
    return float(np.mean(errs))


def smooth_noise(rng, T, modes=8):
    """A random smooth signal of T samples (sum of sines)."""
    s = np.linspace(0, 1, T)[:, None]
    k = np.arange(1, modes + 1)[None, :]
    return (rng.normal(size=modes) * np.sin(np.pi * k * s + rng.uniform(0, 2 * np.pi, modes))).sum(1)


def warped_demos(rng, n=7, T0=200, noise=0.01):
    """n noisy copies of base_motion under random warps and lengths 0.8-1.2 T0."""
    seqs, warps = [], []
    for _ in range(n):
        T = int(rng.integers(int(0.8 * T0), int(1.2 * T0)))
        w = random_warp(rng)
        seqs.append(base_motion(phase(w, T)) + noise * rng.normal(size=(T, 3)))
        warps.append(w)
    return seqs, warps


def misleading_demos(rng, n=7, T0=200, noise=0.01):
    """Column 0 carries the timing (consistent); column 1 is irrelevant and high-variance.

    Column 1 is a per-demonstration offset (std 5) plus an independent smooth
    wiggle, as a feature measured relative to a landmark that moves between
    demonstrations. Standardised Euclidean DTW gives it the same weight as
    column 0; the inverse-covariance weights do not.
    """
    seqs, warps = [], []
    for _ in range(n):
        T = int(rng.integers(int(0.8 * T0), int(1.2 * T0)))
        w = random_warp(rng)
        timing = base_motion(phase(w, T))[:, :1] + noise * rng.normal(size=(T, 1))
        junk = 5.0 * rng.normal() + smooth_noise(rng, T)[:, None]
        seqs.append(np.hstack([timing, junk]))
        warps.append(w)
    return seqs, warps


# ---------------------------------------------------------------------------
# DTW
# ---------------------------------------------------------------------------


def test_dtw_identical_sequences_diagonal_zero_cost():
    """A sequence against itself: zero cost and the diagonal path."""
    x = np.random.default_rng(0).normal(size=(50, 4))
    r = dtw(x, x)
    assert r.cost == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_array_equal(r.path, np.c_[np.arange(50), np.arange(50)])
    assert r.accumulated.shape == (50, 50)


def test_dtw_recovers_sample_repetition():
    """Against a copy with every sample repeated twice, sample k pairs with slots 2k and 2k+1."""
    x = base_motion(np.linspace(0, 1, 80))
    y = np.repeat(x, 2, axis=0)
    r = dtw(x, y)
    assert r.cost == pytest.approx(0.0, abs=1e-12)
    s, t = r.path.T
    assert np.all(np.abs(t - (2 * s + 0.5)) <= 0.5)
    w = warp_to_reference(x, r.path, len(y))
    np.testing.assert_allclose(w.g, 2 * np.arange(80) + 0.5)


def test_dtw_recovers_smooth_time_stretch():
    """Against a smoothly re-timed copy, the path follows the known time map within one slot."""
    rng = np.random.default_rng(3)
    f = lambda u: np.c_[u, np.sin(3 * np.pi * u)]  # first column makes the timing unambiguous
    Ta, Tb = 150, 230
    warp = random_warp(rng)
    x = f(np.linspace(0, 1, Ta))
    y = f(phase(warp, Tb))
    r = dtw(x, y)
    s, t = r.path.T
    s_true = (Ta - 1) * phase(warp, Tb)[t]  # the sample of x that slot t of y shows
    assert np.max(np.abs(s - s_true)) <= 1.0


@pytest.mark.parametrize("Ta, Tb, D, seed", [(30, 45, 1, 0), (61, 40, 3, 1), (120, 97, 24, 2), (1, 7, 2, 3)])
def test_dtw_cost_and_path_match_dtw_python(Ta, Tb, D, seed):
    """Cost and path equal dtw-python's (euclidean, symmetric1); the path's local costs sum to the cost."""
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(Ta, D)), rng.normal(size=(Tb, D))
    r = dtw(a, b)
    ref = dtwpy.dtw(a, b, dist_method="euclidean", step_pattern="symmetric1")
    np.testing.assert_allclose(r.cost, ref.distance, rtol=1e-9)
    np.testing.assert_array_equal(r.path, np.c_[ref.index1, ref.index2])
    c = euclidean_distance(a, b)
    np.testing.assert_allclose(c[r.path[:, 0], r.path[:, 1]].sum(), r.cost, rtol=1e-9)
    assert r.accumulated[-1, -1] == r.cost


@pytest.mark.parametrize("window", [0, 2, 7])
def test_dtw_window_matches_dtw_python_sakoechiba(window):
    """With equal lengths the band equals dtw-python's Sakoe-Chiba window."""
    rng = np.random.default_rng(window)
    a, b = rng.normal(size=(60, 2)), rng.normal(size=(60, 2))
    r = dtw(a, b, window=window)
    ref = dtwpy.dtw(a, b, dist_method="euclidean", step_pattern="symmetric1",
                    window_type="sakoechiba", window_args={"window_size": window})
    np.testing.assert_allclose(r.cost, ref.distance, rtol=1e-9)
    np.testing.assert_array_equal(r.path, np.c_[ref.index1, ref.index2])


def test_dtw_window_unequal_lengths_path_in_band_and_not_cheaper():
    """With unequal lengths a path exists for any band, stays near the diagonal, and costs at least the free one."""
    rng = np.random.default_rng(5)
    a, b = rng.normal(size=(40, 2)), rng.normal(size=(130, 2))
    free = dtw(a, b).cost
    for w in (0, 3, 10):
        r = dtw(a, b, window=w)
        assert np.isfinite(r.cost) and r.cost >= free - 1e-9
        s, t = r.path.T
        assert np.all(np.abs(t - s * (129 / 39)) <= w + 129 / 39 + 1)


def test_mahalanobis_identity_is_euclidean_and_matches_direct_formula():
    """W_t = I gives the Euclidean distance; general W_t matches the explicit quadratic form."""
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(13, 5)) + 3.0, rng.normal(size=(17, 5)) + 3.0
    eye = np.broadcast_to(np.eye(5), (17, 5, 5))
    np.testing.assert_allclose(mahalanobis_distance(eye)(a, b), euclidean_distance(a, b), rtol=1e-9, atol=1e-7)
    L = rng.normal(size=(17, 5, 5))
    W = L @ L.transpose(0, 2, 1)
    diff = a[:, None, :] - b[None, :, :]  # (Ta, Tb, D)
    direct = np.sqrt(np.einsum("std,tde,ste->st", diff, W, diff))
    np.testing.assert_allclose(mahalanobis_distance(W)(a, b), direct, rtol=1e-9)


def test_mahalanobis_blocks_equal_full_for_block_diagonal_weights():
    """The block shortcut equals the full computation when W_t is block diagonal."""
    rng = np.random.default_rng(6)
    blocks = [slice(0, 2), slice(2, 5)]
    covs = [np.einsum("ntd,nte->tde", *(2 * [rng.normal(size=(4, 9, blk.stop - blk.start))])) for blk in blocks]
    W = weights(covs, blocks)
    assert np.all(W[:, 0:2, 2:5] == 0)
    a, b = rng.normal(size=(11, 5)), rng.normal(size=(9, 5))
    np.testing.assert_allclose(mahalanobis_distance(W, blocks)(a, b), mahalanobis_distance(W)(a, b), rtol=1e-9)


# ---------------------------------------------------------------------------
# resampling
# ---------------------------------------------------------------------------


def test_warp_identity_path_returns_sequence():
    """The diagonal path leaves the sequence and the time map unchanged."""
    x = np.random.default_rng(0).normal(size=(20, 3))
    w = warp_to_reference(x, np.c_[np.arange(20), np.arange(20)], 20)
    np.testing.assert_array_equal(w.resampled, x)
    np.testing.assert_array_equal(w.g, np.arange(20))
    np.testing.assert_array_equal(w.tau, np.arange(20))


def test_warp_one_sample_on_several_slots_interpolates_in_demo_time():
    """A demo sample held over three slots is replaced by interpolation between its neighbours."""
    x = np.array([[0.0], [1.0], [2.0]])
    path = [(0, 0), (1, 1), (1, 2), (1, 3), (2, 4)]
    w = warp_to_reference(x, path, 5)
    np.testing.assert_allclose(w.tau, [0, 0.5, 1.0, 1.5, 2.0])
    np.testing.assert_allclose(w.resampled[:, 0], [0, 0.5, 1.0, 1.5, 2.0])
    np.testing.assert_allclose(w.g, [0, 2, 4])


def test_warp_several_samples_on_one_slot_average():
    """Three demo samples on one slot give their mean; g spreads them between the neighbours."""
    x = np.array([[0.0], [1.0], [5.0], [3.0], [4.0]])
    path = [(0, 0), (1, 1), (2, 1), (3, 1), (4, 2)]
    w = warp_to_reference(x, path, 3)
    np.testing.assert_allclose(w.resampled[:, 0], [0.0, 5.0, 4.0])  # slot 1 reads demo time 2 = mean(1, 2, 3)
    np.testing.assert_allclose(w.g, [0, 0.5, 1.0, 1.5, 2.0])
    lin = np.arange(5.0)[:, None]  # on a linear signal that is exactly the average of the three
    np.testing.assert_allclose(warp_to_reference(lin, path, 3).resampled[1], lin[1:4].mean(axis=0))


def test_warp_resamples_by_linear_interpolation():
    """On a DTW path of real data, resampled values are the linear interpolation of seq at tau."""
    rng = np.random.default_rng(1)
    seqs, _ = warped_demos(rng, n=2)
    r = dtw(seqs[0], seqs[1])
    w = warp_to_reference(seqs[0], r.path, len(seqs[1]))
    assert w.resampled.shape == seqs[1].shape
    expect = np.stack([np.interp(w.tau, np.arange(len(seqs[0])), seqs[0][:, d]) for d in range(3)], -1)
    np.testing.assert_allclose(w.resampled, expect, rtol=1e-12, atol=1e-12)
    assert np.all(np.diff(w.g) >= 0) and np.all(np.diff(w.tau) >= 0)
    assert w.g[0] >= 0 and w.g[-1] <= len(seqs[1]) - 1


# ---------------------------------------------------------------------------
# statistics and regularisation
# ---------------------------------------------------------------------------


def test_statistics_equal_numpy():
    """Mean and per-block covariances equal np.mean and np.cov(ddof=1) slot by slot."""
    rng = np.random.default_rng(2)
    X = rng.normal(size=(7, 15, 9))
    blocks = [slice(0, 6), slice(6, 9)]
    mean, covs = statistics(X, blocks)
    np.testing.assert_allclose(mean, np.mean(X, axis=0), rtol=1e-12)
    assert [c.shape for c in covs] == [(15, 6, 6), (15, 3, 3)]
    for t in range(15):
        for b, c in zip(blocks, covs):
            np.testing.assert_allclose(c[t], np.cov(X[:, t, b], rowvar=False, ddof=1), rtol=1e-10, atol=1e-14)


def test_regularize_singular_gives_spd_inverse():
    """Rank-deficient and all-zero covariances get symmetric positive-definite inverses of Σ + ridge·I."""
    rng = np.random.default_rng(3)
    X = rng.normal(size=(3, 10, 6))  # 3 observations in 6-D: rank <= 2
    S = np.einsum("ntd,nte->tde", X, X) / 2
    S[4] = 0.0  # all demonstrations agree at slot 4
    assert np.linalg.matrix_rank(S[0]) < 6
    W = regularize(S, ridge=1e-2, floor=1e-3)
    np.testing.assert_allclose(W, W.transpose(0, 2, 1), rtol=1e-12, atol=0)
    assert np.all(np.linalg.eigvalsh(W) > 0)
    np.linalg.cholesky(W)  # raises LinAlgError unless positive definite
    lift = 1e-2 * np.trace(S, axis1=1, axis2=2) / 6 + 1e-3**2
    np.testing.assert_allclose(W, np.linalg.inv(S + lift[:, None, None] * np.eye(6)), rtol=1e-7)
    np.testing.assert_allclose(W[4], np.eye(6) / 1e-3**2, rtol=1e-12)


def test_regularize_scale_aware():
    """Changing units (Σ by s², the floor by s) scales the weights by 1/s² (ridge is unit-free)."""
    rng = np.random.default_rng(4)
    A = rng.normal(size=(5, 4, 4))
    S = A @ A.transpose(0, 2, 1)
    np.testing.assert_allclose(regularize(1e-4 * S, ridge=0.05, floor=1e-5), regularize(S, ridge=0.05, floor=1e-3) / 1e-4,
                               rtol=1e-9)


@pytest.mark.parametrize("cov", [np.zeros((3, 4)), np.zeros(5), np.zeros((2, 3, 3, 2))])
def test_regularize_bad_shape(cov):
    """Non-square covariance arrays raise ValueError naming cov."""
    with pytest.raises(ValueError, match="cov"):
        regularize(cov)


def test_regularize_bad_parameters():
    """Negative ridge, non-positive floor, NaN and asymmetric input raise ValueError naming the argument."""
    S = np.eye(3)[None]
    with pytest.raises(ValueError, match="ridge"):
        regularize(S, ridge=-1)
    with pytest.raises(ValueError, match="floor"):
        regularize(S, floor=0)
    with pytest.raises(ValueError, match="cov"):
        regularize(np.full((1, 3, 3), np.nan))
    with pytest.raises(ValueError, match="cov must be symmetric"):
        regularize(np.triu(np.ones((3, 3))))


# ---------------------------------------------------------------------------
# the alignment loop
# ---------------------------------------------------------------------------


def test_align_recovers_known_warps():
    """Seven warped noisy copies of one motion (T about 200): warps recovered within 1 slot on average."""
    rng = np.random.default_rng(1)
    seqs, warps = warped_demos(rng)
    lens = [len(s) for s in seqs]
    al = align(seqs, [slice(0, 3)])
    r = al.reference
    T = lens[r]
    assert al.aligned.shape == (7, T, 3) and al.mean.shape == (T, 3) and al.covs[0].shape == (T, 3, 3)
    assert al.converged and 1 < al.rounds < 10 and len(al.history) == al.rounds
    errors = [np.abs(al.warps[i] - true_map(warps, lens, i, r)).mean() for i in range(7)]
    assert max(errors) < 1.0  # slots of the reference axis
    assert pairwise_error(al, warps, lens) < 1.0
    mean, covs = statistics(al.aligned, al.blocks)
    np.testing.assert_allclose(al.mean, mean)
    np.testing.assert_allclose(al.covs[0], covs[0])


def test_align_weighting_beats_euclidean_on_misleading_dimension():
    """Negative control: Euclidean round 1 is misled by an irrelevant high-variance column; refinement fixes it."""
    rng = np.random.default_rng(3)
    seqs, warps = misleading_demos(rng)
    lens = [len(s) for s in seqs]
    blocks = [slice(0, 1), slice(1, 2)]
    e1 = pairwise_error(align(seqs, blocks, max_rounds=1), warps, lens)
    e2 = pairwise_error(align(seqs, blocks, max_rounds=2), warps, lens)
    conv = align(seqs, blocks)
    ec = pairwise_error(conv, warps, lens)
    assert conv.converged
    assert ec < 1.0
    assert e1 > 3.0 and e1 > 5 * ec  # round 1 is measurably worse
    assert e2 > 2 * ec  # and so is stopping after two rounds
    # the weights learned for the irrelevant column are far below those of the timing column
    W = weights(conv.covs, blocks)
    assert np.median(W[:, 0, 0] / W[:, 1, 1]) > 100


def test_align_history_records_rounds():
    """The history has one record per round, with the warp change in slots and wall time."""
    rng = np.random.default_rng(2)
    seqs, _ = warped_demos(rng, n=4, T0=80)
    al = align(seqs, [(0, 3)], max_rounds=3, tol=0.0)
    assert [h.round for h in al.history] == list(range(1, al.rounds + 1))
    assert al.history[0].metric == "euclidean-standardized" and np.isnan(al.history[0].mean_change)
    assert all(h.metric == "mahalanobis" and h.mean_change >= 0 and h.max_change >= h.mean_change
               for h in al.history[1:])
    assert all(h.seconds > 0 for h in al.history) and al.seconds >= sum(h.seconds for h in al.history)
    one = align(seqs, [(0, 3)], max_rounds=1)
    assert one.rounds == 1 and not one.converged


def test_align_medoid_reference():
    """The reference is the demonstration in the middle of a family of offset copies, unless given."""
    x = base_motion(np.linspace(0, 1, 60))
    offsets = [2.0, -1.0, 0.0, 1.0, -2.0]
    seqs = [x + o for o in offsets]
    seqs[3] = np.repeat(seqs[3], 2, axis=0)[:100]  # different lengths too
    assert align(seqs, [slice(0, 3)], max_rounds=1).reference == 2
    al = align(seqs, [slice(0, 3)], reference=3, max_rounds=1)
    assert al.reference == 3 and al.aligned.shape[1] == 100


# ---------------------------------------------------------------------------
# bad inputs
# ---------------------------------------------------------------------------


def test_dtw_bad_inputs():
    """Empty, 1-D, mismatched-D, NaN sequences, bad window and bad dist output raise ValueError."""
    x = np.zeros((5, 2))
    with pytest.raises(ValueError, match="a must have at least"):
        dtw(np.zeros((0, 2)), x)
    with pytest.raises(ValueError, match="b must have shape"):
        dtw(x, np.zeros(5))
    with pytest.raises(ValueError, match="same dimension D"):
        dtw(x, np.zeros((5, 3)))
    y = x.copy()
    y[2, 1] = np.nan
    with pytest.raises(ValueError, match="b contains NaN"):
        dtw(x, y)
    with pytest.raises(ValueError, match="window"):
        dtw(x, x, window=-1)
    with pytest.raises(ValueError, match="dist must return shape"):
        dtw(x, x, dist=lambda a, b: np.zeros((2, 2)))
    with pytest.raises(ValueError, match="weights must have shape"):
        mahalanobis_distance(np.zeros((5, 2)))


def test_align_bad_inputs():
    """Too few or empty sequences, mismatched D, NaN and bad blocks raise ValueError naming the argument."""
    good = [np.zeros((10, 3)), np.ones((12, 3))]
    with pytest.raises(ValueError, match="sequences"):
        align([], [slice(0, 3)])
    with pytest.raises(ValueError, match=r"sequences\[1\]"):
        align([good[0], np.zeros((0, 3))], [slice(0, 3)])
    with pytest.raises(ValueError, match=r"sequences\[1\] has D=2"):
        align([good[0], np.zeros((10, 2))], [slice(0, 3)])
    bad = good[1].copy()
    bad[4, 0] = np.nan
    with pytest.raises(ValueError, match=r"sequences\[1\] contains NaN"):
        align([good[0], bad], [slice(0, 3)])
    with pytest.raises(ValueError, match="blocks"):
        align(good, [slice(0, 2)])
    with pytest.raises(ValueError, match="blocks"):
        align(good, [slice(0, 2), slice(1, 3)])
    with pytest.raises(ValueError, match="reference"):
        align(good, [slice(0, 3)], reference=5)
    with pytest.raises(ValueError, match="max_rounds"):
        align(good, [slice(0, 3)], max_rounds=0)
    with pytest.raises(ValueError, match="floors"):
        align(good, [slice(0, 1), slice(1, 3)], floors=[1e-3, 1e-3, 1e-3])
    with pytest.raises(ValueError, match="ridge"):
        align(good, [slice(0, 3)], ridge=np.nan)


def test_statistics_and_warp_bad_inputs():
    """statistics and warp_to_reference reject bad shapes, N < 2, NaN and broken paths."""
    with pytest.raises(ValueError, match="aligned must have shape"):
        statistics(np.zeros((4, 5)), [slice(0, 5)])
    with pytest.raises(ValueError, match="N >= 2"):
        statistics(np.zeros((1, 4, 2)), [slice(0, 2)])
    with pytest.raises(ValueError, match="aligned contains NaN"):
        statistics(np.full((3, 4, 2), np.nan), [slice(0, 2)])
    x = np.zeros((4, 2))
    with pytest.raises(ValueError, match="path must run from"):
        warp_to_reference(x, [(0, 0), (1, 1), (2, 2)], 4)
    with pytest.raises(ValueError, match="path step 1"):
        warp_to_reference(x, [(0, 0), (1, 1), (3, 2), (3, 3)], 4)
    with pytest.raises(ValueError, match="path must have shape"):
        warp_to_reference(x, np.zeros((4, 3), dtype=int), 4)
    with pytest.raises(ValueError, match="seq must have shape"):
        warp_to_reference(np.zeros(4), [(0, 0), (3, 3)], 4)
