"""Tests for dgmp.learning.model: learned statistics, regularisation, the cost metric H, save/load (Sec. 3.1.2)."""

import re
import types

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from dgmp.learning import features, model
from dgmp.world import robot
from learning_demos import HIGH_DIRECTION, Pose, joint_demos, pose, sugar_demos

# ---------------------------------------------------------------------------
# fixtures: synthetic demonstrations with known structure (tests/learning_demos.py)


@pytest.fixture(scope="module")
def joint_set():
    """7 spoon demonstrations varying along HIGH_DIRECTION, fixed landmarks, and their model."""
    demos = joint_demos(np.random.default_rng(0))
    return demos, model.learn(demos)


@pytest.fixture(scope="module")
def consistent_set():
    """7 demonstrations equal up to timing, and their model."""
    demos = joint_demos(np.random.default_rng(1), consistent=True)
    return demos, model.learn(demos)


@pytest.fixture(scope="module")
def sugar_set():
    """7 sugar-like spoon demonstrations (level carry at heights +-3 cm, bowl moved +-2 cm), their model."""
    demos = sugar_demos(np.random.default_rng(0))
    return demos, model.learn(demos)


def carry_slots(m):
    """Aligned slots of the level carry: spoon level in the mean and carrying height varying > 1 cm."""
    chair = m.means[m.landmarks.index("chair") + 1]
    level = np.abs(chair[:, 5] - chair[:, 2]) < 1e-3
    height_sd = np.sqrt(m.cov[m.landmarks.index("chair") + 1][:, 2, 2])
    return np.flatnonzero(level & (height_sd > 0.01))


def min_cost_holding(H, t, target, q0, rho=1e10):
    """min H(θ, t) over θ within the limits with the tool points held at ``target`` (penalty rho / m²).

    The cheapest way, by the model, to hold the spoon at ``target``; solved independently of
    dgmp.planning.guide with scipy's bounded trust-region least squares.
    """
    chol = [np.linalg.cholesky(W[t]) for W in H.model.weight]

    def fun(q):
        r = [L.T @ ri[0] for L, ri in zip(chol, H.residuals(q[None], t))]
        r.append(np.sqrt(rho) * (robot.tool_points(q[None], H.model.tool)[0] - target).ravel())
        return np.concatenate(r)

    def jac(q):
        J = [L.T @ Ji[0] for L, (_, Ji) in zip(chol, H.linearize(q[None], t))]
        J.append(np.sqrt(rho) * robot.tool_points_jacobian(q[None], H.model.tool)[0])
        return np.concatenate(J)

    res = least_squares(fun, np.clip(q0, robot.LOWER, robot.UPPER), jac=jac,
                        bounds=(robot.LOWER, robot.UPPER), xtol=1e-14, ftol=1e-14, gtol=1e-14)
    err = np.abs(robot.tool_points(res.x[None], H.model.tool)[0] - target).max()
    assert err < 1e-4, f"could not hold the spoon at the target (error {err:.1e} m)"
    return res.x


# ---------------------------------------------------------------------------
# statistics


def test_means_and_covariances_equal_numpy(joint_set):
    """model.mean and model.cov are numpy's mean and unbiased covariance of the aligned data per slot."""
    _, m = joint_set
    A = m.aligned
    N, T, D = A.shape
    assert N == 7 and m.mean.shape == (T, D) and D == 6 + 3 * 2 * len(m.landmarks)
    np.testing.assert_allclose(m.mean, A.mean(axis=0), rtol=0, atol=1e-14)
    for k, b in enumerate(m.blocks):
        ref = np.stack([np.cov(A[:, t, b], rowvar=False, ddof=1) for t in range(T)])
        np.testing.assert_allclose(m.cov[k], ref, rtol=1e-10, atol=1e-18)
        np.testing.assert_array_equal(m.means[k], m.mean[:, b])
    assert m.covs is m.cov


def test_aligned_data_are_resampled_demonstration_features(joint_set):
    """Row i of model.aligned is demonstration i's motion features linearly interpolated at taus[i]."""
    demos, m = joint_set
    for i, d in enumerate(demos):
        X = features.motion_features(d.q, d.landmarks, m.landmarks, m.tool)
        tau = m.taus[i]
        assert 0 <= tau[0] and tau[-1] <= len(d.q) - 1 and np.all(np.diff(tau) >= 0)
        ref = np.stack([np.interp(tau, np.arange(len(X)), X[:, c]) for c in range(X.shape[1])], 1)
        np.testing.assert_allclose(m.aligned[i], ref, atol=1e-12)
    assert m.T in [len(d.q) for d in demos]                        # the reference's length
    duration = np.mean([d.t[-1] - d.t[0] for d in demos])
    assert m.dt * (m.T - 1) == pytest.approx(duration)


def test_weights_are_inverse_regularised_covariances(joint_set):
    """W_k = (Σ̂_k + (ridge tr(Σ̂_k)/d + floor_k²) I)⁻¹, computed independently with numpy."""
    _, m = joint_set
    opts = model.LearnOptions()
    assert m.floors == (opts.joint_floor,) + (opts.point_floor,) * len(m.landmarks)
    assert m.ridge == opts.ridge
    for k, (c, f) in enumerate(zip(m.cov, m.floors)):
        d = c.shape[-1]
        lift = m.ridge * np.trace(c, axis1=1, axis2=2) / d + f**2
        ref = np.linalg.inv(c + lift[:, None, None] * np.eye(d))
        np.testing.assert_allclose(m.weight[k], ref, rtol=1e-8, atol=0)
    np.testing.assert_allclose(m.joint_cov, np.linalg.inv(m.weight[0]))


def test_floors_cap_the_weights_where_demonstrations_agree(sugar_set):
    """No weight exceeds 1/floor²; the rigid hand-to-tip direction (never varies) sits at that cap."""
    _, m = sugar_set
    for k, (W, f) in enumerate(zip(m.weight, m.floors)):
        top = np.linalg.eigvalsh(W)[:, -1]
        assert np.all(top <= 1.0 / f**2 * (1 + 1e-9)), f"block {k}"
        if k > 0:   # tool points: the distance between hand and tip is the same in every demo
            assert top.min() > 0.5 / f**2, f"block {k}"


def test_floors_are_negligible_where_demonstrations_vary(sugar_set):
    """Where a direction's spread is >= 5 floors, regularising changes its variance by < 5 %."""
    _, m = sugar_set
    for k, (c, W, f) in enumerate(zip(m.cov, m.weight, m.floors)):
        lam, V = np.linalg.eigh(c)
        varied = lam[:, -1] >= (5 * f) ** 2
        assert varied.sum() > m.T // 4, f"block {k}: too few varied slots for the check"
        u = V[varied, :, -1]
        reg_var = np.einsum("ni,nij,nj->n", u, np.linalg.inv(W[varied]), u)
        assert np.all(reg_var / lam[varied, -1] < 1.05), f"block {k}"


def test_moving_landmark_feature_is_consistent_in_its_own_frame(sugar_set):
    """At the scoop the tool varies little in the bowl frame (it moved with the bowl), a lot in the chair frame."""
    _, m = sugar_set
    chair, bowl = m.landmarks.index("chair") + 1, m.landmarks.index("bowl") + 1
    tilt = m.means[chair][:, 5] - m.means[chair][:, 2]           # tip z - hand z
    scoop = np.argmin(tilt[: m.T // 2])                           # deepest dip of the tip
    spread = lambda k: np.sqrt(np.trace(m.cov[k][scoop]) / 6)     # noqa: E731
    assert spread(chair) > 0.005                                  # the bowl moved +-2 cm
    assert spread(bowl) < 0.2 * spread(chair)


# ---------------------------------------------------------------------------
# the cost metric H


def test_cost_is_zero_on_the_mean_of_consistent_demonstrations(consistent_set):
    """Demonstrations equal up to timing: H(θ̂_t, t) ~ 0 and any perturbation raises it."""
    demos, m = consistent_set
    H = m.cost(demos[0].landmarks)
    t = np.arange(m.T)
    h0 = H(m.joint_mean, t)
    assert h0.max() < 1e-3
    rng = np.random.default_rng(5)
    for scale in (1e-3, 1e-2, 1e-1):
        dq = scale * rng.normal(size=(m.T, 6))
        assert np.all(H(m.joint_mean + dq, t) > h0)


def test_cost_on_the_mean_is_below_the_cost_at_the_demonstrations(joint_set):
    """The demonstrations' mean H is (N-1)/N Σ_k tr(W_k Σ̂_k) (known answer); θ̂_t typically scores lower."""
    demos, m = joint_set
    N, t = len(demos), np.arange(m.T)
    terms = np.stack([m.cost(d.landmarks).terms(m.aligned[i, :, :6], t) for i, d in enumerate(demos)])
    expected = np.stack([np.einsum("tij,tji->t", W, c) for W, c in zip(m.weight, m.cov)], 1) * (N - 1) / N
    # the joint term is exactly quadratic in the aligned joint angles
    np.testing.assert_allclose(terms[:, :, 0].mean(axis=0), expected[:, 0], rtol=1e-9)
    # the landmark terms use FK of the interpolated angles, not interpolated features: ~equal
    np.testing.assert_allclose(terms.sum(2).mean(0), expected.sum(1), rtol=1e-2)
    # θ̂_t is not exactly the minimum (FK of the mean angles is not the mean tool position),
    # but it scores well below a typical demonstration
    ratio = m.cost(demos[0].landmarks)(m.joint_mean, t) / terms.sum(2).mean(0)
    assert np.median(ratio) < 0.5 and np.mean(ratio < 1) > 0.75


def test_cost_grows_faster_along_low_variance_directions(joint_set):
    """H's curvature along the least-varied joint direction is > 10 x that along the most varied one."""
    demos, m = joint_set
    H = m.cost(demos[0].landmarks)
    eps = 1e-2
    overlap = []
    for t in range(0, m.T, 5):
        lam, V = np.linalg.eigh(m.joint_cov[t])
        overlap.append(abs(V[:, -1] @ HIGH_DIRECTION))
        q = m.joint_mean[t]
        # second difference; along the varied direction it can even be slightly negative,
        # since θ̂_t need not be the minimum of H (the FK of the mean is not the mean of the FK)
        curv = [H(np.stack([q + eps * v, q - eps * v]), t).sum() - 2 * H(q, t)[0]
                for v in (V[:, 0], V[:, -1])]
        assert curv[0] > 0 and curv[0] > 10 * curv[1], f"slot {t}: {curv}"
    # the most varied direction is mostly the one built in (timing residue of the alignment
    # adds variance along the velocity where the base motion is fast)
    assert np.median(overlap) > 0.75


def test_cost_matches_the_world_frame_formula(sugar_set):
    """Each landmark term equals (K - (R x̂ + o))ᵀ (R Σ Rᵀ)⁻¹ (K - (R x̂ + o)) in the world frame,
    (R, o) the scene landmark's pose, or for the torso its pose at θ (forward kinematics)."""
    _, m = sugar_set
    assert m.landmarks[0] == "torso"
    rng = np.random.default_rng(7)
    scene = {n: Pose(rng.uniform(-0.3, 0.3, 3), Rotation.random(random_state=rng).as_quat())
             for n in m.landmarks if n != "torso"}
    H = m.cost(scene)
    t = rng.integers(0, m.T, 40)
    Q = m.joint_mean[t] + 0.1 * rng.normal(size=(40, 6))
    K = robot.tool_points(Q, "spoon").reshape(40, 6)
    got = H.terms(Q, t)
    dq = Q - m.joint_mean[t]
    np.testing.assert_allclose(got[:, 0], np.einsum("ni,nij,nj->n", dq, m.weight[0][t], dq), rtol=1e-12)
    torso = robot.fk(Q, "spoon").frame("torso")                     # (40, 4, 4)
    for j, name in enumerate(m.landmarks):
        if name == "torso":
            R, o = torso[:, :3, :3], torso[:, :3, 3]
        else:
            R = np.broadcast_to(Rotation.from_quat(scene[name].quaternion).as_matrix(), (40, 3, 3))
            o = np.broadcast_to(scene[name].position, (40, 3))
        R6 = np.einsum("ab,nij->naibj", np.eye(2), R).reshape(40, 6, 6)   # both points
        mean_world = np.einsum("nij,nj->ni", R6, m.means[j + 1][t]) + np.tile(o, 2)
        cov_world = R6 @ np.linalg.inv(m.weight[j + 1][t]) @ R6.transpose(0, 2, 1)  # R Σ_reg Rᵀ
        r = K - mean_world
        ref = np.einsum("ni,nij,nj->n", r, np.linalg.inv(cov_world), r)
        np.testing.assert_allclose(got[:, j + 1], ref, rtol=1e-7)
    np.testing.assert_allclose(H(Q, t), got.sum(1), rtol=1e-12)


def test_bowl_term_is_kept_when_the_bowl_and_the_tool_move_together(sugar_set):
    """Tool points fixed relative to the bowl keep their bowl term when the bowl moves and turns."""
    demos, m = sugar_set
    scene_a = dict(demos[0].landmarks)
    bowl_a = scene_a["bowl"]
    turn = Rotation.from_rotvec([0.02, -0.02, np.deg2rad(10.0)])
    bowl_b = Pose(bowl_a.position + np.array([0.01, -0.008, 0.003]),
                  (turn * Rotation.from_quat(bowl_a.quaternion)).as_quat())
    scene_b = dict(scene_a, bowl=bowl_b)
    Ha, Hb = m.cost(scene_a), m.cost(scene_b)
    j = m.landmarks.index("bowl") + 1
    slots = np.array([m.T // 8, m.T // 5, m.T // 3])
    qa = m.joint_mean[slots]
    # the same tool points in bowl b's frame as in bowl a's: x_b = R_b R_aᵀ (x_a - o_a) + o_b
    Ra, Rb = (Rotation.from_quat(p.quaternion).as_matrix() for p in (bowl_a, bowl_b))
    Ka = robot.tool_points(qa, "spoon")
    Kb = (Ka - bowl_a.position) @ (Rb @ Ra.T).T + bowl_b.position
    qb, err = robot.solve_ik(Kb, "spoon", q0=qa, iters=2000, tol=1e-12)
    assert err.max() < 1e-9
    ta, tb = Ha.terms(qa, slots), Hb.terms(qb, slots)
    np.testing.assert_allclose(tb[:, j], ta[:, j], rtol=1e-6)
    # negative controls: the chair term changes, and the old configuration in the new scene does too
    assert np.all(np.abs(tb[:, 1] - ta[:, 1]) > 0.01 * ta[:, 1])
    assert np.all(np.abs(Hb.terms(qa, slots)[:, j] - ta[:, j]) > 0.01 * ta[:, j])


def test_value_and_gradient_match_finite_differences(sugar_set):
    """value_and_gradient's H equals H(Q, t) and its gradient equals central finite differences."""
    demos, m = sugar_set
    H = m.cost(demos[3].landmarks)
    rng = np.random.default_rng(2)
    t = rng.integers(0, m.T, 25)
    Q = np.clip(m.joint_mean[t] + 0.05 * rng.normal(size=(25, 6)), robot.LOWER, robot.UPPER)
    value, grad = H.value_and_gradient(Q, t)
    np.testing.assert_allclose(value, H(Q, t), rtol=1e-12)
    h = 1e-6
    fd = np.stack([(H(Q + h * e, t) - H(Q - h * e, t)) / (2 * h) for e in np.eye(6)], axis=1)
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_linearize_jacobians_match_finite_differences(sugar_set):
    """linearize returns the residuals and, per block, J = d residual / dθ (central differences)."""
    demos, m = sugar_set
    H = m.cost(demos[1].landmarks)
    rng = np.random.default_rng(3)
    t = rng.integers(0, m.T, 10)
    Q = m.joint_mean[t] + 0.05 * rng.normal(size=(10, 6))
    lin = H.linearize(Q, t)
    res = H.residuals(Q, t)
    assert len(lin) == len(m.landmarks) + 1
    h = 1e-6
    plus = [H.residuals(Q + h * e, t) for e in np.eye(6)]
    minus = [H.residuals(Q - h * e, t) for e in np.eye(6)]
    for k, (r, J) in enumerate(lin):
        np.testing.assert_array_equal(r, res[k])
        fd = np.stack([(p[k] - mi[k]) / (2 * h) for p, mi in zip(plus, minus)], axis=2)
        assert J.shape == fd.shape == (10, r.shape[1], 6)
        np.testing.assert_allclose(J, fd, atol=1e-8)


def test_mean_points_world_places_the_local_means(sugar_set):
    """mean_points_world() is R_j x̂_t^(j) + o_j for every landmark and slot (the torso at the
    mean configuration θ̂_t)."""
    demos, m = sugar_set
    H = m.cost(demos[2].landmarks)
    W = H.mean_points_world()
    assert W.shape == (m.T, len(m.landmarks), 2, 3)
    torso = robot.fk(m.joint_mean, "spoon").frame("torso")
    for j, name in enumerate(m.landmarks):
        if name == "torso":
            R, o = torso[:, None, :3, :3], torso[:, None, :3, 3]
        else:
            p = demos[2].landmarks[name]
            R, o = Rotation.from_quat(p.quaternion).as_matrix(), p.position
        ref = np.einsum("...ab,...b->...a", R, m.means[j + 1].reshape(m.T, 2, 3)) + o
        np.testing.assert_allclose(W[:, j], ref, atol=1e-14)


def test_sugar_spoon_tilt_costs_far_more_than_raising_it(sugar_set):
    """While carrying, tilting the spoon 20 deg raises H more than 5 x as much as raising it 3 cm."""
    demos, m = sugar_set
    H = m.cost(demos[0].landmarks)
    carry = carry_slots(m)
    assert len(carry) > 0.2 * m.T                                  # the carry is found
    chair = m.landmarks.index("chair")
    for t in carry[:: max(len(carry) // 5, 1)]:
        level = H.mean_points_world()[t, chair]                    # the mean spoon, level
        q0 = min_cost_holding(H, t, level, m.joint_mean[t])
        hand, tip = robot.tool_points(q0[None], "spoon")[0]
        axis = np.cross(tip - hand, [0.0, 0.0, 1.0])
        tilt = Rotation.from_rotvec(np.deg2rad(20.0) * axis / np.linalg.norm(axis))
        tilted = np.stack([hand, hand + tilt.apply(tip - hand)])
        raised = np.stack([hand, tip]) + [0.0, 0.0, 0.03]
        base = H.terms(q0, t)[0]
        d_tilt = H.terms(min_cost_holding(H, t, tilted, q0), t)[0] - base
        d_raise = H.terms(min_cost_holding(H, t, raised, q0), t)[0] - base
        # (raising can even lower H a little: q0 is not the global minimum)
        assert d_tilt.sum() > 0 and d_tilt.sum() > 5 * d_raise.sum(), f"slot {t}: {d_tilt}, {d_raise}"
        assert d_tilt[1:].sum() > 5 * d_raise[1:].sum(), f"slot {t}: {d_tilt}, {d_raise}"


# ---------------------------------------------------------------------------
# files and errors


def test_save_load_round_trip_is_exact(sugar_set, tmp_path):
    """TaskModel.save then load gives back every field exactly, and the same H."""
    demos, m = sugar_set
    path = m.save(tmp_path / "sugar.npz")
    assert path.exists() and not list(tmp_path.glob("*.tmp*"))
    back = model.TaskModel.load(path)
    for name in ("tool", "landmarks", "dt", "rounds", "converged", "learn_seconds", "ridge",
                 "floors", "demo_names"):
        assert getattr(back, name) == getattr(m, name), name
    for name in ("mean", "aligned", "taus"):
        np.testing.assert_array_equal(getattr(back, name), getattr(m, name))
    assert len(back.cov) == len(m.cov) == len(back.weight)
    for a, b in zip(back.cov + back.weight, m.cov + m.weight):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    np.testing.assert_equal([tuple(vars(r).values()) for r in back.history],
                            [tuple(vars(r).values()) for r in m.history])
    t = np.arange(m.T)
    np.testing.assert_array_equal(back.cost(demos[0].landmarks)(m.joint_mean, t),
                                  m.cost(demos[0].landmarks)(m.joint_mean, t))


def test_load_rejects_files_that_are_not_models(tmp_path, sugar_set):
    """load raises ValueError naming the file for text, .npy, foreign .npz, missing and inconsistent files."""
    _, m = sugar_set
    text = tmp_path / "notes.npz"
    text.write_text("not a model\n")
    array = tmp_path / "array.npy"
    np.save(array, np.zeros(3))
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, x=np.zeros(3))
    missing = tmp_path / "missing.npz"
    for path in (text, array, foreign, missing):
        with pytest.raises(ValueError, match=re.escape(str(path))):
            model.TaskModel.load(path)
    # a model file with one array of the wrong shape
    good = m.save(tmp_path / "good.npz")
    with np.load(good) as z:
        arrays = dict(z)
    arrays["cov2"] = arrays["cov2"][:, :3, :3]
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    with pytest.raises(ValueError, match=re.escape(str(bad)) + ".*cov2"):
        model.TaskModel.load(bad)


def test_cost_metric_needs_every_model_landmark(sugar_set):
    """A scene lacking one of the model's landmarks raises ValueError naming it."""
    demos, m = sugar_set
    partial = {k: v for k, v in demos[0].landmarks.items() if k != "cup"}
    with pytest.raises(ValueError, match="cup"):
        m.cost(partial)
    with pytest.raises(ValueError, match="cup"):
        m.cost(types.SimpleNamespace(landmarks=partial))
    H = m.cost(types.SimpleNamespace(landmarks=dict(demos[0].landmarks, table=pose([0, 0, 0]))))
    with pytest.raises(ValueError, match="t: time indices"):
        H(m.joint_mean[:2], [0, m.T])
    with pytest.raises(ValueError, match="Q: expected shape"):
        H(np.zeros((2, 5)), 0)


def test_learn_rejects_bad_demonstrations(joint_set):
    """Too few demos, mixed tools, a missing landmark or a bad option raise ValueError naming them."""
    demos, _ = joint_set
    with pytest.raises(ValueError, match="at least 2"):
        model.learn(demos[:1])
    mixed = list(demos[:3]) + [types.SimpleNamespace(**{**vars(demos[3]), "tool": "towel"})]
    with pytest.raises(ValueError, match="demo_03.*towel"):
        model.learn(mixed)
    lm = {k: v for k, v in demos[2].landmarks.items() if k != "bowl"}
    holed = list(demos[:2]) + [types.SimpleNamespace(**{**vars(demos[2]), "landmarks": lm})]
    with pytest.raises(ValueError, match="demo_02.*bowl"):
        model.learn(holed)
    with pytest.raises(ValueError, match="point_floor"):
        model.LearnOptions(point_floor=0.0)
    with pytest.raises(ValueError, match="ridge"):
        model.LearnOptions(ridge=-1.0)


def test_phase_slots_maps_recorded_phases_onto_the_aligned_axis():
    """A slot is in a phase when every demonstration's sample read there is in its span (known answer)."""
    from dgmp.learning.demos import Demonstration
    q = lambda n: np.zeros((n, 6))                                  # noqa: E731
    a = Demonstration(t=np.arange(10.0), q=q(10), phases={"carry": (3.0, 6.0)}, name="a")
    b = Demonstration(t=0.5 * np.arange(20.0), q=q(20), phases={"carry": (3.9, 7.0)}, name="b")
    # slot s reads sample s of a (time s) and sample 2s of b (time s)
    fake = types.SimpleNamespace(T=10, taus=np.stack([np.arange(10.0), 2.0 * np.arange(10.0)]))
    assert model.phase_slots(fake, [a, b], "carry") == slice(4, 7)
    # fractional reads are timed by interpolation: b read half a sample later is 0.25 s later
    fake.taus[1] += 0.5
    assert model.phase_slots(fake, [a, b], "carry") == slice(4, 7)
    fake.taus[1] += 1.0                                             # now b is at s + 0.75 s
    assert model.phase_slots(fake, [a, b], "carry") == slice(4, 7)
    fake.taus[1] = 2.0 * np.arange(10.0) + 2.4                      # b at s + 1.2 s: slot 6 out
    assert model.phase_slots(fake, [a, b], "carry") == slice(3, 6)
    with pytest.raises(ValueError, match="b: no phase 'wipe'"):
        model.phase_slots(fake, [b, a], "wipe")
    with pytest.raises(ValueError, match="demos: 1 demonstrations"):
        model.phase_slots(fake, [a], "carry")


def test_committed_sugar_model_makes_tilt_far_dearer_than_height_mid_carry():
    """On the committed demonstrations, mid-carry, a 20 deg tilt costs > 4 x a 3 cm raise at
    every probed slot and > 10 x at the median one.

    The middle half of the recorded carry phase only: at the carry's start the demonstrations
    still differ in how the spoon leaves the bowl and the ratio falls to about 2 (chapter 3);
    at the first quarter of the carry it is about 5, where the joint term dominates the raise.
    """
    from pathlib import Path

    from dgmp.learning import demos as demos_mod

    folder = Path(__file__).resolve().parent.parent / "data" / "demos" / "sugar"
    ds = demos_mod.load_demonstrations(folder)
    m = model.learn(ds)
    a, b = model.phase_spans(m, ds)["carry"]
    H = m.cost(ds[0].landmarks)
    from dgmp.planning.guide import guiding_path

    path = guiding_path(H)                                         # argmin H per slot
    ratios = []
    for t in np.linspace(a + (b - a) // 4, b - (b - a) // 4, 5).astype(int):
        q0 = path[t]
        hand, tip = robot.tool_points(q0[None], "spoon")[0]
        axis = np.cross(tip - hand, [0.0, 0.0, 1.0])
        tilt = Rotation.from_rotvec(np.deg2rad(20.0) * axis / np.linalg.norm(axis))
        base = H(q0[None], t)[0]
        d_tilt = H(min_cost_holding(H, t, np.stack([hand, hand + tilt.apply(tip - hand)]), q0)[None], t)[0] - base
        d_raise = H(min_cost_holding(H, t, np.stack([hand, tip]) + [0, 0, 0.03], q0)[None], t)[0] - base
        assert d_tilt > 4 * max(d_raise, 0.0), f"slot {t}: tilt {d_tilt:.1f}, raise {d_raise:.1f}"
        ratios.append(d_tilt / max(d_raise, 1e-9))
    assert np.median(ratios) > 10, ratios
