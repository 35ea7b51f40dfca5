"""Temporal alignment of demonstrations and time-dependent statistics (Sec. 3.1.2).

The demonstrations of a task are recorded at different speeds, so before the
mean and covariance of a motion feature can be taken "at time t" every
demonstration has to be mapped onto one common time axis. The paper does this
with dynamic time warping (DTW) and refines the alignment iteratively with the
learned covariances:

1. align every demonstration to a reference with Euclidean DTW;
2. resample each aligned demonstration to one observation per time slot by
   linear interpolation;
3. compute the time-dependent mean ``x̂_t^(k)`` and covariance ``Σ̂_t^(k)``
   of every motion feature ``k``;
4. weight each DOF by the inverse covariance ``W_t = Σ̂_t^-1`` (regularised),
   re-run DTW against the mean with that Mahalanobis local distance and go
   back to 2 until the alignment no longer changes.

Everything here works on plain feature arrays: a demonstration is an array of
shape ``(T_i, D)`` whose columns are the stacked motion features (joint
angles, then each landmark's tool-point vector), and the features are
described by ``blocks``, a list of column slices, one per motion feature.
The module imports nothing else from ``dgmp``.

Conventions chosen here (the paper leaves them open)
----------------------------------------------------
* Step pattern: ``symmetric1`` in the naming of dtw-python (Giorgino 2009):
  steps (1, 0), (0, 1), (1, 1), each adding the local cost of the cell it
  enters with weight 1, ``D[i, j] = c[i, j] + min(D[i-1, j-1], D[i-1, j],
  D[i, j-1])``. (Sakoe & Chiba's own "symmetric" pattern weights the diagonal
  step by 2; that is dtw-python's ``symmetric2``, not used here.)
* Local distances are distances, not squared distances: the Euclidean
  default is ``||a_s - b_t||`` and the Mahalanobis one is
  ``sqrt((a_s - b_t)^T W_t (a_s - b_t))``, so ``W_t = I`` gives back the
  Euclidean distance exactly.
* Round 1 runs on standardised features (each column minus its pooled mean,
  divided by its pooled standard deviation over all samples of all
  demonstrations) because radians and metres are not comparable; later rounds
  use the raw features with the inverse-covariance weights, which carry the
  units themselves.
* The reference is the medoid: the demonstration with the smallest sum of
  round-1 DTW costs to the others.

References
----------
Ye, G. and Alterovitz, R., "Demonstration-Guided Motion Planning", Sec. 3.1.2.
Sakoe, H. and Chiba, S. (1978), "Dynamic programming algorithm optimization
for spoken word recognition", IEEE Trans. ASSP 26(1).
Giorgino, T. (2009), "Computing and Visualizing Dynamic Time Warping
Alignments in R: The dtw Package", J. Stat. Softw. 31(7).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.distance import cdist

__all__ = [
    "DTWResult",
    "Warp",
    "RoundRecord",
    "Alignment",
    "dtw",
    "euclidean_distance",
    "mahalanobis_distance",
    "warp_to_reference",
    "statistics",
    "regularize",
    "weights",
    "align",
]

DistanceFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


# ---------------------------------------------------------------------------
# validation helpers
# ---------------------------------------------------------------------------


def _check_sequence(x, name: str, min_len: int = 1) -> np.ndarray:
    """Return ``x`` as a finite float array of shape (T, D) or raise ValueError."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 2:
        raise ValueError(f"{name} must have shape (T, D); got shape {x.shape}")
    if x.shape[0] < min_len or x.shape[1] == 0:
        raise ValueError(
            f"{name} must have at least {min_len} sample(s) and one dimension; got shape {x.shape}"
        )
    if not np.all(np.isfinite(x)):
        bad = np.argwhere(~np.isfinite(x))[0]
        raise ValueError(f"{name} contains NaN or inf (first at sample {bad[0]}, dimension {bad[1]})")
    return x


def _normalize_blocks(blocks, D: int) -> list[slice]:
    """Return ``blocks`` as a list of unit-step slices that partition ``range(D)``.

    Each block may be a ``slice`` or a ``(start, stop)`` pair.
    """
    if blocks is None or len(blocks) == 0:
        raise ValueError("blocks must be a non-empty list of column slices")
    out = []
    for k, b in enumerate(blocks):
        if isinstance(b, slice):
            start, stop, step = b.indices(D)
            if step != 1 or (b.stop is not None and b.stop > D):
                raise ValueError(f"blocks[{k}] = {b} must be a unit-step slice within 0..{D}")
        else:
            try:
                start, stop = (int(v) for v in b)
            except (TypeError, ValueError):
                raise ValueError(f"blocks[{k}] = {b!r} must be a slice or a (start, stop) pair") from None
            if not 0 <= start < stop <= D:
                raise ValueError(f"blocks[{k}] = {b!r} must satisfy 0 <= start < stop <= {D}")
        if stop <= start:
            raise ValueError(f"blocks[{k}] = {b} is empty")
        out.append(slice(start, stop))
    cover = np.zeros(D, dtype=int)
    for b in out:
        cover[b] += 1
    if np.any(cover != 1):
        raise ValueError(
            f"blocks must cover every one of the D={D} columns exactly once; "
            f"column counts are {cover.tolist()}"
        )
    return out


# ---------------------------------------------------------------------------
# local distances
# ---------------------------------------------------------------------------


def euclidean_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean local cost matrix.

    Parameters
    ----------
    a : ndarray, shape (Ta, D)
    b : ndarray, shape (Tb, D)

    Returns
    -------
    c : ndarray, shape (Ta, Tb)
        ``c[s, t] = ||a_s - b_t||`` (not squared), in the units of the features.
    """
    return cdist(a, b, metric="euclidean")


def mahalanobis_distance(weights: np.ndarray, blocks=None) -> DistanceFn:
    """Local distance weighted by time-dependent inverse covariances of the reference.

    Parameters
    ----------
    weights : ndarray, shape (Tb, D, D)
        Symmetric positive semi-definite weight matrices ``W_t``, one per
        sample of the reference sequence ``b`` (the inverse regularised
        covariances, see :func:`regularize` and :func:`weights`).
    blocks : list of slice or (start, stop) pairs, optional
        If given, ``W_t`` is taken as block diagonal with these blocks
        (entries outside the diagonal blocks are ignored), which makes the
        distance ``D^2 / sum_k d_k^2`` times cheaper. Default: use all of ``W_t``.

    Returns
    -------
    dist : callable ``(a, b) -> c``
        For ``a`` of shape (Ta, D) and ``b`` of shape (Tb, D), the matrix
        ``c[s, t] = sqrt((a_s - b_t)^T W_t (a_s - b_t))``, shape (Ta, Tb)
        (square root taken, so ``W_t = I`` is the Euclidean distance).

    Notes
    -----
    Computed with matrix products by expanding the quadratic form,
    ``a^T W a - 2 a^T W b + b^T W b``, after subtracting the mean of ``b``
    from both sequences (the distance is translation invariant; centring
    keeps the cancellation error small). Round-off may make tiny values
    negative; they are clipped to 0. Cost ``O(Ta Tb sum_k d_k^2)`` flops.
    """
    W = np.asarray(weights, dtype=float)
    if W.ndim != 3 or W.shape[1] != W.shape[2] or W.shape[0] == 0 or W.shape[1] == 0:
        raise ValueError(f"weights must have shape (Tb, D, D); got shape {W.shape}")
    if not np.all(np.isfinite(W)):
        raise ValueError("weights contains NaN or inf")
    Tb, D, _ = W.shape
    blocks = [slice(0, D)] if blocks is None else _normalize_blocks(blocks, D)
    Wk = [0.5 * (W[:, b, b] + W[:, b, b].transpose(0, 2, 1)) for b in blocks]

    def dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        if b.shape != (Tb, D) or a.ndim != 2 or a.shape[1] != D:
            raise ValueError(
                f"mahalanobis distance built for b of shape ({Tb}, {D}); "
                f"got a {a.shape}, b {b.shape}"
            )
        centre = b.mean(axis=0)
        sq = np.zeros((len(a), Tb))
        for blk, Wb_ in zip(blocks, Wk):
            a0 = a[:, blk] - centre[blk]
            b0 = b[:, blk] - centre[blk]
            d = a0.shape[1]
            Wb = np.einsum("tde,te->td", Wb_, b0)  # W_t b_t, (Tb, d)
            aa = (a0[:, :, None] * a0[:, None, :]).reshape(len(a0), d * d)
            sq += aa @ Wb_.reshape(Tb, d * d).T  # a_s^T W_t a_s
            sq -= 2.0 * (a0 @ Wb.T)  # a_s^T W_t b_t
            sq += np.einsum("td,td->t", b0, Wb)[None, :]  # b_t^T W_t b_t
        return np.sqrt(np.maximum(sq, 0.0))

    return dist


# ---------------------------------------------------------------------------
# DTW
# ---------------------------------------------------------------------------


@dataclass
class DTWResult:
    """The optimal DTW alignment of two sequences.

    Attributes
    ----------
    cost : float
        Accumulated local cost along the optimal path (``symmetric1``, no
        normalisation), in the units of the local distance.
    path : ndarray of int, shape (K, 2)
        Index pairs ``(s, t)`` from ``(0, 0)`` to ``(Ta-1, Tb-1)``; each step
        is (1, 0), (0, 1) or (1, 1).
    accumulated : ndarray, shape (Ta, Tb)
        Accumulated cost matrix ``D``; ``inf`` outside the window.
    """

    cost: float
    path: np.ndarray
    accumulated: np.ndarray


def _band(Ta: int, Tb: int, window: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Inclusive column range ``[lo_i, hi_i]`` of every row of the DTW matrix.

    The Sakoe-Chiba band is taken around the straight line from (0, 0) to
    (Ta-1, Tb-1): cells with ``|j - i (Tb-1)/(Ta-1)| <= window``. Rows are
    widened where needed so that a monotone path always exists; for equal
    lengths this is exactly ``|i - j| <= window``.
    """
    if window is None or Ta == 1:
        return np.zeros(Ta, dtype=int), np.full(Ta, Tb - 1, dtype=int)
    centre = np.arange(Ta) * ((Tb - 1) / (Ta - 1))
    lo = np.clip(np.floor(centre - window + 1e-9), 0, Tb - 1).astype(int)
    hi = np.clip(np.ceil(centre + window - 1e-9), 0, Tb - 1).astype(int)
    # row i must reach column lo_{i+1} - 1 so that row i+1 is entered
    hi[:-1] = np.maximum(hi[:-1], lo[1:] - 1)
    hi[-1] = Tb - 1
    lo[0] = 0
    return lo, hi


def dtw(a, b, dist: DistanceFn | None = None, window: int | None = None) -> DTWResult:
    """Dynamic time warping of two sequences (``symmetric1`` step pattern).

    Parameters
    ----------
    a : array_like, shape (Ta, D)
        First sequence (a demonstration), one row per sample.
    b : array_like, shape (Tb, D)
        Second sequence (the reference), same dimension ``D``.
    dist : callable ``(a, b) -> ndarray (Ta, Tb)``, optional
        Local cost matrix; default :func:`euclidean_distance`. Must return
        finite values.
    window : int, optional
        Sakoe-Chiba band half-width in samples of ``b``, around the straight
        line from (0, 0) to (Ta-1, Tb-1); default no band.

    Returns
    -------
    DTWResult
        ``cost``, ``path`` (K, 2) and the accumulated cost matrix (Ta, Tb).

    Notes
    -----
    Recurrence (Sec. 3.1.2 uses DTW without fixing the pattern; we use
    dtw-python's ``symmetric1``)::

        D[i, j] = c[i, j] + min(D[i-1, j-1], D[i-1, j], D[i, j-1])

    It is evaluated one row at a time, each row vectorised: first
    ``u[j] = c[i, j] + min(D[i-1, j-1], D[i-1, j])``, then the horizontal
    steps ``D[i, j] = min(u[j], D[i, j-1] + c[i, j])`` unroll to
    ``D[i, j] = S[j] + min_{k<=j} (u[k] - S[k])`` with the prefix sums
    ``S[j] = sum_{m<=j} c[i, m]``: a ``np.minimum.accumulate`` prefix scan.
    The path is recovered by backtracking from (Ta-1, Tb-1), preferring the
    diagonal, then the vertical step, on ties.
    """
    a = _check_sequence(a, "a")
    b = _check_sequence(b, "b")
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"a and b must have the same dimension D; got {a.shape[1]} and {b.shape[1]}")
    if window is not None:
        if int(window) != window or window < 0:
            raise ValueError(f"window must be a non-negative integer or None; got {window!r}")
        window = int(window)
    Ta, Tb = len(a), len(b)
    c = (dist or euclidean_distance)(a, b)
    c = np.asarray(c, dtype=float)
    if c.shape != (Ta, Tb):
        raise ValueError(f"dist must return shape ({Ta}, {Tb}); got {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError("dist returned NaN or inf local costs")

    lo, hi = _band(Ta, Tb, window)
    # Dp[i, j + 1] = D[i, j]; column 0 is the virtual j = -1 (always inf)
    Dp = np.full((Ta, Tb + 1), np.inf)
    Dp[0, 1 : hi[0] + 2] = np.cumsum(c[0, : hi[0] + 1])
    for i in range(1, Ta):
        l, h = lo[i], hi[i]
        ci = c[i, l : h + 1]
        u = np.minimum(Dp[i - 1, l : h + 1], Dp[i - 1, l + 1 : h + 2]) + ci  # diagonal, vertical
        S = np.cumsum(ci)
        Dp[i, l + 1 : h + 2] = S + np.minimum.accumulate(u - S)  # horizontal steps
    D = Dp[:, 1:]

    # backtrack (at most Ta + Tb - 1 steps)
    path = [(Ta - 1, Tb - 1)]
    i, j = Ta - 1, Tb - 1
    while i > 0 or j > 0:
        if i == 0:
            j -= 1
        elif j == 0:
            i -= 1
        else:
            dg, vt, hz = D[i - 1, j - 1], D[i - 1, j], D[i, j - 1]
            if dg <= vt and dg <= hz:
                i, j = i - 1, j - 1
            elif vt <= hz:
                i -= 1
            else:
                j -= 1
        path.append((i, j))
    return DTWResult(cost=float(D[-1, -1]), path=np.array(path[::-1], dtype=int), accumulated=D)


# ---------------------------------------------------------------------------
# resampling onto the reference time axis
# ---------------------------------------------------------------------------


@dataclass
class Warp:
    """A demonstration mapped onto the reference time axis.

    Attributes
    ----------
    g : ndarray, shape (Ti,)
        The paper's ``g_i``: aligned (fractional) time slot of each
        demonstration sample, in ``[0, T-1]``.
    tau : ndarray, shape (T,)
        The inverse map: fractional demonstration sample index read at each
        time slot, in ``[0, Ti-1]``.
    resampled : ndarray, shape (T, D)
        The demonstration at ``tau`` by linear interpolation: one observation
        per time slot.
    """

    g: np.ndarray
    tau: np.ndarray
    resampled: np.ndarray


def _check_path(path, Ti: int, T: int) -> np.ndarray:
    path = np.asarray(path)
    if path.ndim != 2 or path.shape[1] != 2 or len(path) == 0:
        raise ValueError(f"path must have shape (K, 2); got shape {path.shape}")
    if not np.issubdtype(path.dtype, np.integer):
        if not np.all(np.isfinite(path)) or np.any(path != np.round(path)):
            raise ValueError("path must hold integer index pairs")
        path = path.astype(int)
    if tuple(path[0]) != (0, 0) or tuple(path[-1]) != (Ti - 1, T - 1):
        raise ValueError(
            f"path must run from (0, 0) to ({Ti - 1}, {T - 1}); "
            f"got {tuple(path[0])} to {tuple(path[-1])}"
        )
    steps = np.diff(path, axis=0)
    ok = (steps >= 0).all(axis=1) & (steps <= 1).all(axis=1) & (steps.sum(axis=1) >= 1)
    if not ok.all():
        k = int(np.argmin(ok))
        raise ValueError(f"path step {k} is {tuple(steps[k])}; steps must be (1,0), (0,1) or (1,1)")
    return path


def warp_to_reference(seq, path, T: int) -> Warp:
    """Map a demonstration onto the reference time axis and resample it.

    Parameters
    ----------
    seq : array_like, shape (Ti, D)
        The demonstration's motion features.
    path : array_like of int, shape (K, 2)
        A DTW path of pairs (demonstration sample, reference slot) from
        ``(0, 0)`` to ``(Ti-1, T-1)``, e.g. ``dtw(seq, reference).path``.
    T : int
        Length of the reference (number of time slots).

    Returns
    -------
    Warp
        ``g`` (Ti,), ``tau`` (T,) and ``resampled`` (T, D).

    Notes
    -----
    The staircase path is turned into one monotone piecewise-linear map
    between demonstration time and slot time ("linear interpolation
    resampling to ensure one observation per time slot", Sec. 3.1.2):

    * several demonstration samples on one slot (a vertical run): the slot
      reads the demonstration at the mean of their indices, which for a
      locally linear signal is their average;
    * one demonstration sample on several slots (a horizontal run): the run
      is replaced by its midpoint, and the slots in between are interpolated
      in demonstration time between the neighbouring anchors, instead of all
      repeating one sample.

    ``tau`` interpolates these anchors (constant beyond the first and last
    anchor), ``g`` is its inverse, and ``resampled`` linearly interpolates
    ``seq`` at ``tau``.
    """
    seq = _check_sequence(seq, "seq")
    if int(T) != T or T < 1:
        raise ValueError(f"T must be a positive integer; got {T!r}")
    T = int(T)
    Ti = len(seq)
    path = _check_path(path, Ti, T)
    s, t = path[:, 0], path[:, 1]
    # mean demonstration index per slot (vertical runs averaged)
    tau_raw = np.bincount(t, weights=s, minlength=T) / np.bincount(t, minlength=T)
    # collapse horizontal runs (equal tau on consecutive slots) to their midpoint
    new = np.r_[True, np.diff(tau_raw) > 0]
    group = np.cumsum(new) - 1
    anchor_tau = tau_raw[new]
    slots = np.arange(T, dtype=float)
    anchor_t = np.bincount(group, weights=slots) / np.bincount(group)
    tau = np.interp(slots, anchor_t, anchor_tau)
    g = np.interp(np.arange(Ti, dtype=float), anchor_tau, anchor_t)
    # linear interpolation of the demonstration at the fractional indices tau
    i0 = np.clip(np.floor(tau).astype(int), 0, max(Ti - 2, 0))
    f = (tau - i0)[:, None]
    i1 = np.minimum(i0 + 1, Ti - 1)
    resampled = (1.0 - f) * seq[i0] + f * seq[i1]
    return Warp(g=g, tau=tau, resampled=resampled)


# ---------------------------------------------------------------------------
# statistics and weights
# ---------------------------------------------------------------------------


def statistics(aligned, blocks) -> tuple[np.ndarray, list[np.ndarray]]:
    """Time-dependent mean and per-feature covariance of aligned demonstrations.

    Parameters
    ----------
    aligned : array_like, shape (N, T, D)
        ``N >= 2`` demonstrations resampled to the common time axis.
    blocks : list of slice or (start, stop) pairs
        The motion features as column ranges partitioning ``range(D)``
        (joint angles, then each landmark's tool-point vector).

    Returns
    -------
    mean : ndarray, shape (T, D)
        ``x̂_t`` (Eq. for x̂, Sec. 3.1.2).
    covs : list of ndarray, shape (T, d_k, d_k)
        ``Σ̂_t^(k)`` for each block, unbiased (divisor ``N - 1``).
    """
    X = np.asarray(aligned, dtype=float)
    if X.ndim != 3:
        raise ValueError(f"aligned must have shape (N, T, D); got shape {X.shape}")
    N, T, D = X.shape
    if N < 2 or T < 1 or D < 1:
        raise ValueError(f"aligned needs N >= 2 demonstrations, T >= 1, D >= 1; got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError("aligned contains NaN or inf")
    blocks = _normalize_blocks(blocks, D)
    mean = X.mean(axis=0)  # x̂_t = 1/N sum_i x_{i,t}, Sec. 3.1.2
    Xc = X - mean
    covs = [
        np.einsum("ntd,nte->tde", Xc[:, :, b], Xc[:, :, b]) / (N - 1)  # Σ̂_t, 1/(N-1), Sec. 3.1.2
        for b in blocks
    ]
    return mean, covs


def regularize(cov, ridge: float = 1e-2, floor: float = 1e-3) -> np.ndarray:
    """Regularise covariance matrices and return their inverses (the DTW / H weights).

    With ``N`` = 6-7 demonstrations and 3-6 dimensional features the sample
    covariances are close to singular (exactly singular where all
    demonstrations agree), so before inverting we add a scale-aware ridge::

        Σ_reg = Σ + (ridge * trace(Σ) / d + floor**2) * I,      W = Σ_reg^-1

    ``ridge`` is relative: it lifts every eigenvalue by ``ridge`` times the
    mean variance of that feature at that slot, so it does not depend on the
    units and bounds the condition number by about ``1 + d / ridge``.
    ``floor`` is absolute, a standard deviation in the feature's units
    (radians or metres): no direction is trusted to better than ``floor``,
    which bounds every weight by ``1 / floor**2`` where the demonstrations
    coincide. The default 1e-3 is 1 mrad or 1 mm.

    Parameters
    ----------
    cov : array_like, shape (..., d, d)
        Symmetric positive semi-definite covariance matrices, e.g. (T, d, d).
    ridge : float, default 1e-2
        Relative ridge, ``>= 0``.
    floor : float, default 1e-3
        Absolute standard-deviation floor in feature units, ``> 0``.

    Returns
    -------
    W : ndarray, shape (..., d, d)
        Symmetric positive-definite inverses of the regularised covariances.
    """
    S = np.asarray(cov, dtype=float)
    if S.ndim < 2 or S.shape[-1] != S.shape[-2] or S.shape[-1] == 0:
        raise ValueError(f"cov must have shape (..., d, d) with square last axes; got shape {S.shape}")
    if not np.all(np.isfinite(S)):
        raise ValueError("cov contains NaN or inf")
    if not np.allclose(S, np.swapaxes(S, -1, -2), rtol=1e-8, atol=1e-12 * max(1.0, np.abs(S).max())):
        raise ValueError("cov must be symmetric")
    if not (np.isfinite(ridge) and ridge >= 0):
        raise ValueError(f"ridge must be a finite number >= 0; got {ridge!r}")
    if not (np.isfinite(floor) and floor > 0):
        raise ValueError(f"floor must be a finite number > 0; got {floor!r}")
    d = S.shape[-1]
    S = 0.5 * (S + np.swapaxes(S, -1, -2))
    lift = ridge * np.trace(S, axis1=-2, axis2=-1) / d + floor**2  # (...,)
    evals, evecs = np.linalg.eigh(S)
    evals = np.maximum(evals, 0.0) + lift[..., None]  # PSD round-off clipped, then ridge
    # W = V diag(1/λ) V^T: symmetric and positive definite by construction
    return np.einsum("...ik,...k,...jk->...ij", evecs, 1.0 / evals, evecs)


def weights(covs, blocks, ridge: float = 1e-2, floors: float | Sequence[float] = 1e-3) -> np.ndarray:
    """Block-diagonal inverse-covariance weights ``W_t`` for the weighted DTW.

    Parameters
    ----------
    covs : list of ndarray, shape (T, d_k, d_k)
        Per-feature covariances, as returned by :func:`statistics`.
    blocks : list of slice or (start, stop) pairs
        Column range of each feature; must partition ``range(D)``.
    ridge : float, default 1e-2
        Relative ridge, see :func:`regularize`.
    floors : float or sequence of float, default 1e-3
        Standard-deviation floor, one value for all features or one per
        feature (feature units: radians, metres).

    Returns
    -------
    W : ndarray, shape (T, D, D)
        ``W_t = blockdiag((Σ̂_t^(k) regularised)^-1)``: "weights for each DOF
        using the inverse of the covariance matrix" (Sec. 3.1.2); features
        are uncorrelated with each other by construction.
    """
    if len(covs) != len(blocks):
        raise ValueError(f"covs has {len(covs)} entries but blocks has {len(blocks)}")
    D = sum(np.asarray(c).shape[-1] for c in covs)
    blocks = _normalize_blocks(blocks, D)
    fl = np.asarray(floors, dtype=float)
    if fl.ndim > 1 or (fl.ndim == 1 and len(fl) != len(blocks)):
        raise ValueError(f"floors must be one number or one per block ({len(blocks)}); got {floors!r}")
    fl = np.broadcast_to(fl, (len(blocks),))
    T = np.asarray(covs[0]).shape[0]
    W = np.zeros((T, D, D))
    for k, (b, c) in enumerate(zip(blocks, covs)):
        c = np.asarray(c, dtype=float)
        if c.shape != (T, b.stop - b.start, b.stop - b.start):
            raise ValueError(
                f"covs[{k}] must have shape ({T}, {b.stop - b.start}, {b.stop - b.start}); got {c.shape}"
            )
        W[:, b, b] = regularize(c, ridge=ridge, floor=float(fl[k]))
    return W


# ---------------------------------------------------------------------------
# the iterative alignment loop
# ---------------------------------------------------------------------------


@dataclass
class RoundRecord:
    """What happened in one alignment round (one row of the convergence plot).

    Attributes
    ----------
    round : int
        1 for the Euclidean round, 2, 3, ... for the weighted ones.
    metric : str
        ``"euclidean-standardized"`` or ``"mahalanobis"``.
    total_cost : float
        Sum over demonstrations of the DTW cost in that round's metric
        (costs of different metrics are not comparable).
    mean_change : float
        Mean over all demonstration samples of ``|g_i - g_i(previous round)|``
        in slots (NaN in round 1).
    max_change : float
        Largest such change, slots (NaN in round 1).
    seconds : float
        Wall time of the round (DTW, resampling, statistics), seconds.
    """

    round: int
    metric: str
    total_cost: float
    mean_change: float
    max_change: float
    seconds: float


@dataclass
class Alignment:
    """Result of :func:`align`.

    Attributes
    ----------
    aligned : ndarray, shape (N, T, D)
        Every demonstration resampled to one observation per slot.
    mean : ndarray, shape (T, D)
        Time-dependent mean ``x̂_t``.
    covs : list of ndarray, shape (T, d_k, d_k)
        Unbiased covariance ``Σ̂_t^(k)`` of each block.
    blocks : list of slice
        The feature blocks (column ranges).
    paths : list of ndarray of int, shape (K_i, 2)
        Final DTW paths (demonstration sample, slot).
    warps : list of ndarray, shape (T_i,)
        Final ``g_i``: fractional slot of each demonstration sample.
    taus : ndarray, shape (N, T)
        Fractional demonstration sample read at each slot.
    reference : int
        Index of the reference demonstration (its length is ``T``).
    rounds : int
        Number of rounds run (1 = Euclidean only).
    converged : bool
        True if the loop stopped because the alignment stopped changing.
    history : list of RoundRecord
        One record per round (``pandas.DataFrame(history)`` tabulates it).
    reference_seconds : float
        Wall time spent choosing the medoid reference, seconds.
    seconds : float
        Total wall time of :func:`align`, seconds.
    """

    aligned: np.ndarray
    mean: np.ndarray
    covs: list[np.ndarray]
    blocks: list[slice]
    paths: list[np.ndarray]
    warps: list[np.ndarray]
    taus: np.ndarray
    reference: int
    rounds: int
    converged: bool
    history: list[RoundRecord] = field(default_factory=list)
    reference_seconds: float = 0.0
    seconds: float = 0.0


def _describe(rec: RoundRecord) -> str:
    """One printable line for a round."""
    return (f"align round {rec.round} ({rec.metric}): cost {rec.total_cost:.4g}, "
            f"warp change mean {rec.mean_change:.3f} / max {rec.max_change:.3f} slots, {rec.seconds:.3f} s")


def _standardize(seqs: list[np.ndarray]) -> list[np.ndarray]:
    """Each column minus its pooled mean over all samples, divided by its pooled std."""
    allx = np.concatenate(seqs, axis=0)
    mu = allx.mean(axis=0)
    sd = allx.std(axis=0)
    sd = np.where(sd > 1e-12 * max(1.0, np.abs(allx).max()), sd, 1.0)  # constant column: leave scale
    return [(x - mu) / sd for x in seqs]


def _medoid(seqs: list[np.ndarray], window: int | None) -> int:
    """Index of the sequence with the smallest sum of Euclidean DTW costs to the others."""
    n = len(seqs)
    C = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            C[i, j] = C[j, i] = dtw(seqs[i], seqs[j], window=window).cost  # symmetric1 is symmetric
    return int(np.argmin(C.sum(axis=1)))


def align(
    sequences,
    blocks,
    reference: int | None = None,
    max_rounds: int = 10,
    ridge: float = 1e-2,
    floors: float | Sequence[float] = 1e-3,
    tol: float = 0.1,
    window: int | None = None,
    verbose: bool = False,
) -> Alignment:
    """Iteratively align demonstrations with (weighted) DTW, Sec. 3.1.2.

    Parameters
    ----------
    sequences : list of array_like, shape (T_i, D)
        ``N >= 2`` demonstrations' stacked motion features.
    blocks : list of slice or (start, stop) pairs
        Column range of each motion feature; must partition ``range(D)``.
    reference : int, optional
        Index of the reference demonstration; default the DTW medoid.
    max_rounds : int, default 10
        Maximum number of rounds, the Euclidean one included (``1`` gives the
        plain Euclidean alignment).
    ridge : float, default 1e-2
        Relative ridge of the covariance regulariser, see :func:`regularize`.
    floors : float or sequence of float, default 1e-3
        Standard-deviation floor of the regulariser, one value or one per
        block, in feature units (radians, metres).
    tol : float, default 0.1
        Convergence threshold: stop when the mean change of the warps ``g_i``
        since the previous round is at most ``tol`` slots (or the paths are
        identical).
    window : int, optional
        Sakoe-Chiba band half-width passed to :func:`dtw`.
    verbose : bool, default False
        Print one line per round (cost, warp change, seconds).

    Returns
    -------
    Alignment

    Notes
    -----
    Round 1: Euclidean DTW of each standardised demonstration to the
    standardised reference, linear resampling onto the reference's ``T``
    slots, statistics. Rounds 2, 3, ...: DTW of each raw demonstration against
    the current mean with the Mahalanobis local distance built from the
    regularised inverse covariances (:func:`weights`) — "we generate weights for
    each DOF using the inverse of the covariance matrix ... re-execute DTW with
    the revised distance metric, re-evaluate the means and covariances, and
    loop until the result converges" (Sec. 3.1.2). The returned statistics are
    those of the last round.

    The time axis has ``T = len(sequences[reference])`` slots throughout. In
    round 1 it is the reference demonstration's own timing; from round 2 on
    every demonstration, the reference included, is warped onto the mean, so
    the axis may shift slightly away from the reference's timing (by a
    fraction of a slot when round 1 was already good, by a few slots when it
    was poor). Correspondences between demonstrations are what the loop
    improves; the placement of the common axis is not pinned.
    """
    t_start = time.perf_counter()
    if sequences is None or len(sequences) < 2:
        raise ValueError(f"sequences must hold at least 2 demonstrations; got {0 if sequences is None else len(sequences)}")
    seqs = [_check_sequence(x, f"sequences[{i}]", min_len=2) for i, x in enumerate(sequences)]
    D = seqs[0].shape[1]
    for i, x in enumerate(seqs):
        if x.shape[1] != D:
            raise ValueError(f"sequences[{i}] has D={x.shape[1]} columns; sequences[0] has {D}")
    blocks = _normalize_blocks(blocks, D)
    N = len(seqs)
    if int(max_rounds) != max_rounds or max_rounds < 1:
        raise ValueError(f"max_rounds must be a positive integer; got {max_rounds!r}")
    if not (np.isfinite(tol) and tol >= 0):
        raise ValueError(f"tol must be a finite number >= 0; got {tol!r}")
    if not (np.isfinite(ridge) and ridge >= 0):
        raise ValueError(f"ridge must be a finite number >= 0; got {ridge!r}")
    fl = np.asarray(floors, dtype=float)
    if fl.ndim > 1 or (fl.ndim == 1 and len(fl) != len(blocks)) or not np.all(np.isfinite(fl) & (fl > 0)):
        raise ValueError(f"floors must be one number > 0 or one per block ({len(blocks)}); got {floors!r}")

    z = _standardize(seqs)
    t0 = time.perf_counter()
    if reference is None:
        reference = _medoid(z, window)
    elif int(reference) != reference or not 0 <= reference < N:
        raise ValueError(f"reference must be an index in 0..{N - 1}; got {reference!r}")
    reference = int(reference)
    reference_seconds = time.perf_counter() - t0
    T = len(seqs[reference])

    def run_round(dtw_inputs, target, dist):
        results = [dtw(x, target, dist=dist, window=window) for x in dtw_inputs]
        wps = [warp_to_reference(x, r.path, T) for x, r in zip(seqs, results)]
        aligned = np.stack([w.resampled for w in wps])
        mean, covs = statistics(aligned, blocks)
        return results, wps, aligned, mean, covs

    history: list[RoundRecord] = []
    t0 = time.perf_counter()
    results, wps, aligned, mean, covs = run_round(z, z[reference], None)
    history.append(
        RoundRecord(1, "euclidean-standardized", float(sum(r.cost for r in results)), np.nan, np.nan,
                    time.perf_counter() - t0)
    )
    if verbose:
        print(_describe(history[-1]))
    converged = False
    for rnd in range(2, int(max_rounds) + 1):
        t0 = time.perf_counter()
        dist = mahalanobis_distance(weights(covs, blocks, ridge=ridge, floors=floors), blocks)  # W_t = Σ̂_t^-1, Sec. 3.1.2
        new = run_round(seqs, mean, dist)
        change = np.abs(np.concatenate([w.g for w in new[1]]) - np.concatenate([w.g for w in wps]))
        same_paths = all(
            r0.path.shape == r1.path.shape and np.array_equal(r0.path, r1.path)
            for r0, r1 in zip(results, new[0])
        )
        results, wps, aligned, mean, covs = new
        history.append(
            RoundRecord(rnd, "mahalanobis", float(sum(r.cost for r in results)), float(change.mean()),
                        float(change.max()), time.perf_counter() - t0)
        )
        if verbose:
            print(_describe(history[-1]))
        if same_paths or change.mean() <= tol:
            converged = True
            break

    return Alignment(
        aligned=aligned,
        mean=mean,
        covs=covs,
        blocks=blocks,
        paths=[r.path for r in results],
        warps=[w.g for w in wps],
        taus=np.stack([w.tau for w in wps]),
        reference=reference,
        rounds=len(history),
        converged=converged,
        history=history,
        reference_seconds=reference_seconds,
        seconds=time.perf_counter() - t_start,
    )
