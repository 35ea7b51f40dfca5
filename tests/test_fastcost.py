"""The compiled cost metric (dgmp.fast.cost) against the block-by-block NumPy evaluation."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dgmp import planning
from dgmp.fast import cost as fastcost
from dgmp.learning import model
from dgmp.problem import PlanningProblem, edge_cost, edge_terms
from dgmp.world import robot
from learning_demos import Pose, sugar_demos


@pytest.fixture(scope="module")
def sugar_metric():
    """A model of sugar-like demonstrations and its H in a randomly placed scene."""
    m = model.learn(sugar_demos(np.random.default_rng(0)))
    rng = np.random.default_rng(3)
    scene = {n: Pose(rng.uniform(-0.3, 0.3, 3), Rotation.random(random_state=rng).as_quat())
             for n in m.landmarks}
    return m.cost(scene)


def test_compiled_cost_equals_the_sum_of_the_block_terms(sugar_metric):
    """Over the whole joint range and every slot: H equals terms(Q, t).sum(1) to rounding."""
    H = sugar_metric
    rng = np.random.default_rng(0)
    Q = rng.uniform(robot.LOWER, robot.UPPER, (2000, 6))
    t = rng.integers(0, H.T, 2000)
    ref = H.terms(Q, t).sum(axis=1)
    got = H(Q, t)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * ref.max())
    assert H(Q[:1], t[0]).shape == (1,)                                  # scalar slot broadcasts


def edge_reference(H, X1, X2, t1, t2, add):
    """The edge sums the generic planner path computes: H at every interpolated term."""
    P, tt, offsets = edge_terms(X1, X2, t1, t2)
    return np.add.reduceat(H(P, tt) + add, offsets)


def random_edges(T, rng, E, max_span, step_sd):
    """E edges of 0 to max_span slots between joint-limit configurations and nearby ones."""
    t1 = rng.integers(0, T - max_span - 1, E)
    t2 = t1 + rng.integers(0, max_span + 1, E)
    X1 = rng.uniform(robot.LOWER, robot.UPPER, (E, 6))
    X2 = np.clip(X1 + rng.normal(0, step_sd, (E, 6)), robot.LOWER, robot.UPPER)
    return X1, X2, t1, t2


def test_edge_sums_equal_the_cost_summed_over_the_interpolated_terms(sugar_metric):
    """Forward edges of 1 to 300 slots and level edges (one term at x2), with a floor added."""
    H = sugar_metric
    X1, X2, t1, t2 = random_edges(H.T, np.random.default_rng(1), 400, 300, 0.3)
    t2[:50] = t1[:50]                                                    # level edges
    got = H.edge_sums(X1, X2, t1, t2, add=0.5)
    ref = edge_reference(H, X1, X2, t1, t2, 0.5)
    np.testing.assert_allclose(got, ref, rtol=1e-12)
    level = H.edge_sums(X1[:50], X2[:50], t1[:50], t1[:50])
    np.testing.assert_allclose(level, H(X1[:50] + 1.0 * (X2[:50] - X1[:50]), t1[:50]), rtol=1e-14)
    assert H.edge_sums(X1[:0], X2[:0], t1[:0], t2[:0]).shape == (0,)


def test_planner_edge_costs_are_the_same_with_and_without_the_compiled_sums(sugar_metric):
    """mcrrm.edge_cost takes FlooredCost.edge_sums; a cost without it gives the same values."""
    H = sugar_metric
    floored = planning.FlooredCost(H, 1e-3)
    X1, X2, t1, t2 = random_edges(H.T, np.random.default_rng(2), 200, 59, 0.2)
    T = H.T
    guide = H.model.joint_mean
    cov = np.broadcast_to(0.01 * np.eye(6), (T, 6, 6))
    free = lambda Q: np.zeros(len(Q), bool)                              # noqa: E731
    edge = lambda A, B: np.ones(len(A), bool)                            # noqa: E731
    fast = PlanningProblem(robot.LOWER, robot.UPPER, guide, cov, floored, free, edge)
    slow = PlanningProblem(robot.LOWER, robot.UPPER, guide, cov,
                                 lambda Q, t: floored(Q, t), free, edge)
    np.testing.assert_allclose(edge_cost(fast, X1, X2, t1, t2),
                               edge_cost(slow, X1, X2, t1, t2), rtol=1e-12)
    # edges between the rows of one node array: read in place, or gathered without edge_sums
    X = np.vstack([X1, X2])
    rng = np.random.default_rng(5)
    src, dst = rng.integers(0, len(X), 300), rng.integers(0, len(X), 300)
    s1 = rng.integers(0, T - 60, 300)
    s2 = s1 + rng.integers(0, 60, 300)
    at = edge_cost(fast, X, X, s1, s2, src, dst)
    assert np.array_equal(at, edge_cost(fast, X[src], X[dst], s1, s2))   # bitwise
    np.testing.assert_allclose(edge_cost(slow, X, X, s1, s2, src, dst), at, rtol=1e-12)


def test_indexed_edge_sums_equal_the_sums_of_the_gathered_rows(sugar_metric):
    """edge_sums(X, X, ..., src, dst) is bitwise edge_sums(X[src], X[dst], ...); indices out of
    range, one of the two missing, or lengths that differ are refused."""
    H = sugar_metric
    X1, X2, t1, t2 = random_edges(H.T, np.random.default_rng(4), 300, 40, 0.2)
    X = np.vstack([X1, X2])
    src, dst = np.arange(300), np.arange(300, 600)[::-1]
    got = H.edge_sums(X, X, t1, t2, add=0.25, src=src, dst=dst)
    assert np.array_equal(got, H.edge_sums(X[src], X[dst], t1, t2, add=0.25))
    with pytest.raises(ValueError, match="index"):
        H.edge_sums(X, X, t1, t2, src=src, dst=dst + 1)
    with pytest.raises(ValueError, match="both"):
        H.edge_sums(X, X, t1, t2, src=src)
    with pytest.raises(ValueError, match="expected"):
        H.edge_sums(X, X, t1, t2, src=src[:-1], dst=dst)


def test_given_last_terms_replace_the_term_at_x2_where_the_slot_matches(sugar_metric):
    """With ``last`` (H at each row of X2 at its slot) an edge's last term is taken from it when
    the edge ends at that slot: equal to the computed sums to rounding; a last value moved by 1
    moves exactly those edges' sums by 1; edges ending at another slot ignore it."""
    H = sugar_metric
    rng = np.random.default_rng(8)
    X1, X2, t1, t2 = random_edges(H.T, rng, 400, 30, 0.2)
    t2[:100] = t1[:100]                                                 # level edges
    X = np.vstack([X1, X2])
    src, dst = np.arange(400), np.arange(400, 800)
    slots = np.concatenate([t1, t2])
    last = H(X, slots) + 0.5
    ref = H.edge_sums(X, X, t1, t2, add=0.5, src=src, dst=dst)
    got = H.edge_sums(X, X, t1, t2, add=0.5, src=src, dst=dst, last=last, last_slots=slots)
    np.testing.assert_allclose(got, ref, rtol=1e-13)
    moved = H.edge_sums(X, X, t1, t2, add=0.5, src=src, dst=dst, last=last + 1.0,
                        last_slots=slots)
    np.testing.assert_allclose(moved - got, 1.0, rtol=0, atol=1e-9 * ref.max())
    other = H.edge_sums(X, X, t1, t2, add=0.5, src=src, dst=dst, last=last + 1.0,
                        last_slots=slots + 1)                           # no edge ends there
    assert np.array_equal(other, ref)
    with pytest.raises(ValueError, match="both"):
        H.edge_sums(X, X, t1, t2, src=src, dst=dst, last=last)
    with pytest.raises(ValueError, match="one per row"):
        H.edge_sums(X, X, t1, t2, src=src, dst=dst, last=last[:5], last_slots=slots[:5])


def test_edge_sums_reject_slots_outside_the_model_and_mismatched_shapes(sugar_metric):
    H = sugar_metric
    X = np.zeros((2, 6))
    with pytest.raises(ValueError, match="slots"):
        H.edge_sums(X, X, [0, 1], [1, H.T])
    with pytest.raises(ValueError, match="slots"):
        H.edge_sums(X, X, [2, 1], [1, 1])
    with pytest.raises(ValueError, match="expected"):
        H.edge_sums(X, X[:1], [0, 1], [1, 2])


def test_landmark_quadratic_equals_the_sum_of_the_landmark_forms(sugar_metric):
    """c + 2 gᵀΔ + ΔᵀAΔ, Δ = [K(θ) - K̂, K_torso(θ) - x̂_torso], equals the landmark terms of
    CostMetric.terms (scene landmarks and the torso) at random configurations."""
    from dgmp.fast import cost as fastcost
    H = sugar_metric
    assert "torso" in H.model.landmarks and len(H.scene_landmarks) == len(H.model.landmarks) - 1
    hand, joint, plane, origin, torso_step, mean_j, W_j, A, K_hat, g, c = H._kernel_args()
    assert torso_step == robot.walk_steps("torso") - 1
    rng = np.random.default_rng(4)
    Q = rng.uniform(robot.LOWER, robot.UPPER, (300, 6))
    t = rng.integers(0, H.T, 300)
    d = np.concatenate([robot.tool_points(Q, "spoon").reshape(300, -1),
                        robot.tool_points(Q, "spoon", frame="torso").reshape(300, -1)], 1) - K_hat[t]
    got = c[t] + 2 * np.einsum("ni,ni->n", g[t], d) + np.einsum("ni,nik,nk->n", d, A[t], d)
    np.testing.assert_allclose(got, H.terms(Q, t)[:, 1:].sum(1), rtol=1e-12)
    assert np.all(c >= 0) and np.abs(g).max() < 1e-6 * np.abs(A).max()  # K_hat: the minimiser
    # no landmarks: empty arrays, the kernels skip the term
    A0, K0, g0, c0 = fastcost.landmark_quadratic(np.zeros((3, 0)), np.zeros(0),
                                                 np.zeros((5, 0, 6)), np.zeros((5, 0, 6, 6)))
    assert A0.shape == (5, 0, 0) and K0.shape == g0.shape == (5, 0) and not c0.any()


def test_edge_sums_do_not_depend_on_the_thread_count(sugar_metric):
    """Blocks of edges on numba's threads: bitwise the same sums with one thread."""
    import numba
    H = sugar_metric
    X1, X2, t1, t2 = random_edges(H.T, np.random.default_rng(5), 5000, 39, 0.2)
    many = H.edge_sums(X1, X2, t1, t2)
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        one = H.edge_sums(X1, X2, t1, t2)
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(one, many)


def test_gauss_newton_equals_the_sum_over_the_linearised_blocks(sugar_metric):
    """dgmp.fast.cost.gauss_newton (one quadratic for all landmarks, Jacobian carried along the
    chain) gives Σ JᵀWJ, Σ JᵀWr and H of CostMetric.linearize's blocks over the joint range."""
    from dgmp.planning import guide
    H = sugar_metric
    rng = np.random.default_rng(4)
    Q = rng.uniform(robot.LOWER, robot.UPPER, (2000, 6))
    t = rng.integers(0, H.T, 2000)
    A_ref, g_ref = guide._gauss_newton_numpy(H, Q, t)
    A, g, h = fastcost.gauss_newton(Q, t, *H._kernel_args())
    np.testing.assert_allclose(A, A_ref, rtol=1e-12, atol=1e-12 * np.abs(A_ref).max())
    np.testing.assert_allclose(g, g_ref, rtol=1e-12, atol=1e-12 * np.abs(g_ref).max())
    np.testing.assert_allclose(np.maximum(h, 0.0), H(Q, t), rtol=1e-12, atol=1e-12 * h.max())
    np.testing.assert_allclose(A, A.transpose(0, 2, 1), rtol=0, atol=1e-12 * np.abs(A).max())


@pytest.mark.parametrize("landmarks", [("chair", "bowl", "cup"), ("torso",), ("bowl", "torso")])
def test_compiled_cost_and_gauss_newton_hold_for_any_landmark_set(landmarks):
    """Scene landmarks only, the torso only, the torso after a scene landmark: h_sum and
    gauss_newton equal CostMetric.terms and the linearised blocks (the torso term's Δ and
    Jacobian are read off the chain walk at the torso frame)."""
    from dgmp.planning import guide
    m = model.learn(sugar_demos(np.random.default_rng(0)), model.LearnOptions(landmarks=landmarks))
    assert m.landmarks == landmarks
    rng = np.random.default_rng(3)
    H = m.cost({n: Pose(rng.uniform(-0.3, 0.3, 3), Rotation.random(random_state=rng).as_quat())
                for n in ("chair", "bowl", "cup")})
    Q = rng.uniform(robot.LOWER, robot.UPPER, (500, 6))
    t = rng.integers(0, H.T, 500)
    ref = H.terms(Q, t).sum(axis=1)
    np.testing.assert_allclose(H(Q, t), ref, rtol=1e-12, atol=1e-12 * ref.max())
    A_ref, g_ref = guide._gauss_newton_numpy(H, Q, t)
    A, g, h = fastcost.gauss_newton(Q, t, *H._kernel_args())
    np.testing.assert_allclose(A, A_ref, rtol=1e-12, atol=1e-12 * np.abs(A_ref).max())
    np.testing.assert_allclose(g, g_ref, rtol=1e-12, atol=1e-12 * np.abs(g_ref).max())
    np.testing.assert_allclose(np.maximum(h, 0.0), ref, rtol=1e-12, atol=1e-12 * ref.max())


def test_the_torso_term_ignores_the_hip_and_follows_the_arm(sugar_metric):
    """The torso landmark moves with HipPitch: leaning the hip alone leaves the torso term as it
    is (the tool points do not move in the torso frame), an arm joint changes it."""
    H = sugar_metric
    k = 1 + H.model.landmarks.index("torso")
    rng = np.random.default_rng(8)
    Q = rng.uniform(robot.LOWER, robot.UPPER, (50, 6))
    t = rng.integers(0, H.T, 50)
    lean, arm = Q.copy(), Q.copy()
    lean[:, 0] = rng.uniform(robot.LOWER[0], robot.UPPER[0], 50)
    arm[:, 3] = np.where(Q[:, 3] + 0.3 <= robot.UPPER[3], Q[:, 3] + 0.3, Q[:, 3] - 0.3)
    before, leaned = H.terms(Q, t), H.terms(lean, t)
    np.testing.assert_allclose(leaned[:, k], before[:, k], rtol=1e-12)
    assert np.all(np.delete(leaned - before, [0, k], axis=1).any(axis=1))   # the scene's move
    assert np.all(H.terms(arm, t)[:, k] != before[:, k])
