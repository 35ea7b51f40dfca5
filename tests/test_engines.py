"""The one switch between engines (dgmp.ENGINES): the compiled kernels and the NumPy/SciPy
definitions give the same H, edge costs, guiding paths and collision answers; and a cost term of
one's own (CostMetric.with_term) in both."""

from pathlib import Path

import numpy as np
import planning_fixtures as pf
import pytest
from numba.core.dispatcher import Dispatcher

import dgmp
from dgmp import planning
from dgmp.fast import collide as fastcollide, cost as fastcost, guide as fastguide
from dgmp.learning import demos, model
from dgmp.planning import guide
from dgmp.problem import PlanningProblem, edge_cost, edge_terms, trajectory_cost
from dgmp.study import cli, experiment
from dgmp.world import collision, robot, tasks
from dgmp.world.collision import Checker

SUGAR_DEMOS = Path(__file__).resolve().parent.parent / "data" / "demos" / "sugar"
TABLE_HEIGHT = tasks.nominal_scene("sugar").table.height
ELBOW_WEIGHT = 1000.0
"""Weight of :func:`elbow_height`, 1/m²: 0.7 per slot at the carry's 2.6 cm above the table."""


def elbow_height(Q, t):
    """A user term: ELBOW_WEIGHT (z_elbow - table height)², z_elbow the height of the RElbow
    frame (0 below the table top)."""
    z = robot.fk(Q).frame("RElbow")[:, 2, 3]
    return ELBOW_WEIGHT * np.maximum(z - TABLE_HEIGHT, 0.0) ** 2


def _elbow_z(Q):
    return robot.fk(Q).frame("RElbow")[:, 2, 3]


@pytest.fixture(scope="module")
def sugar():
    """The model of the committed sugar demonstrations and the nominal scene with the jar."""
    m = model.learn(demos.load_demonstrations(SUGAR_DEMOS))
    scene = tasks.nominal_scene("sugar").with_obstacles(
        tasks.obstacle("jar", tasks.SUGAR_BLOCKING_SPOTS["jar"]))
    return m, scene


@pytest.fixture(scope="module")
def problems(sugar):
    """The sugar model's planning problem in the jar scene, built with each engine."""
    m, scene = sugar
    return {e: planning.build_problem(m, scene, engine=e) for e in dgmp.ENGINES}


def _random_edges(T, rng, E, max_span, step_sd):
    """E edges of 0 to max_span slots from uniform configurations to nearby ones; a fifth level."""
    t1 = rng.integers(0, T - max_span - 1, E)
    t2 = t1 + rng.integers(1, max_span + 1, E)
    t2[: E // 5] = t1[: E // 5]
    X1 = rng.uniform(robot.LOWER, robot.UPPER, (E, 6))
    X2 = np.clip(X1 + rng.normal(0, step_sd, (E, 6)), robot.LOWER, robot.UPPER)
    return X1, X2, t1, t2


# --- the switch ----------------------------------------------------------------------------

def test_engine_names_are_checked_everywhere(sugar):
    """Every entry point takes "fast" and "reference" and refuses another name with a ValueError
    naming the allowed ones; the CLI offers the same two."""
    m, scene = sugar
    assert dgmp.ENGINES == model.ENGINES == ("fast", "reference")
    assert cli.ENGINE_CHOICES == dgmp.ENGINES
    assert m.cost(scene).engine == "fast" and m.cost(scene, "reference").engine == "reference"
    assert Checker(scene).engine == "fast"
    match = r"engine: expected one of \['fast', 'reference'\], got 'numba'"
    for call in (lambda: m.cost(scene, engine="numba"),
                 lambda: model.CostMetric(m, scene.landmarks, engine="numba"),
                 lambda: Checker(scene, engine="numba"),
                 lambda: planning.JointTermBound(m, engine="numba"),
                 lambda: planning.build_problem(m, scene, engine="numba"),
                 lambda: experiment.run([("a", scene)], m, engine="numba")):
        with pytest.raises(ValueError, match=match):
            call()
    fast_checker = Checker(scene)
    with pytest.raises(ValueError, match="checker: built with engine 'fast'.*'reference'"):
        planning.build_problem(m, scene, fast_checker, engine="reference")
    assert fast_checker.with_obstacle_pad(0.01).engine == "fast"
    assert Checker(scene, engine="reference").with_obstacle_pad(0.01).engine == "reference"


def test_reference_cost_equals_the_compiled_cost_over_the_joint_range_and_every_slot(sugar):
    """H of the reference engine is terms(Q, t).sum(1) exactly and equals the compiled H to
    1e-12 relative on 20,000 uniform configurations covering every slot of the sugar model."""
    m, scene = sugar
    fast, ref = m.cost(scene), m.cost(scene, engine="reference")
    rng = np.random.default_rng(0)
    t = np.concatenate([np.arange(m.T), rng.integers(0, m.T, 20_000 - m.T)])
    Q = rng.uniform(robot.LOWER, robot.UPPER, (len(t), 6))
    h = ref(Q, t)
    np.testing.assert_array_equal(h, ref.terms(Q, t).sum(axis=1))
    np.testing.assert_allclose(fast(Q, t), h, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(fast.terms(Q, t), ref.terms(Q, t))   # one definition


def test_edge_costs_of_the_built_problems_agree(sugar, problems):
    """mcrrm.edge_cost on the two engines' problems (H + floor summed over every edge's
    interpolated terms): equal to 1e-12 for forward and level edges, also read in place with
    the nodes' own values as the edges' last terms; the joint-term bounds too (1e-12)."""
    m, _ = sugar
    fast, ref = problems["fast"], problems["reference"]
    X1, X2, t1, t2 = _random_edges(m.T, np.random.default_rng(1), 600, 120, 0.3)
    a, b = edge_cost(fast, X1, X2, t1, t2), edge_cost(ref, X1, X2, t1, t2)
    np.testing.assert_allclose(a, b, rtol=1e-12)
    X = np.vstack([X1, X2])
    src, dst = np.arange(600), np.arange(600, 1200)
    slots = np.concatenate([t1, t2])
    for p in (fast, ref):
        last = p.cost(X, slots)
        got = edge_cost(p, X, X, t1, t2, src=src, dst=dst, last=last, last_slots=slots)
        np.testing.assert_allclose(got, b, rtol=1e-12)
    fwd = t2 > t1
    np.testing.assert_allclose(fast.cost_bound.edge_sum(X1[fwd], X2[fwd], t1[fwd], t2[fwd]),
                               ref.cost_bound.edge_sum(X1[fwd], X2[fwd], t1[fwd], t2[fwd]),
                               rtol=1e-12)


def test_guiding_paths_of_both_engines_agree_on_the_committed_model(sugar, problems):
    """The compiled Levenberg-Marquardt loop and the NumPy batch end within 1e-8 rad of each
    other on the committed sugar model (measured: 4.9e-10 rad), their costs within 1e-10."""
    m, _ = sugar
    fast, ref = problems["fast"].guide, problems["reference"].guide
    assert np.abs(fast - ref).max() < 1e-8
    H, t = problems["fast"].cost.H, np.arange(m.T)
    np.testing.assert_allclose(H(ref, t), H(fast, t), rtol=1e-10)


@pytest.mark.parametrize("name,tool", [("sugar+jar", "spoon"), ("cleaning+bowl", "towel")])
def test_collision_answers_of_both_engines_are_identical(name, tool):
    """On 5,000 uniform configurations and 5,000 short edges (0.1 rad per joint) in a scene with
    an obstacle: the same in_collision and edge_free answers, clearances equal to 1e-12 m, the
    hip tables to 1e-15 m."""
    base = tasks.nominal_scene(name.split("+")[0])
    ob = (tasks.obstacle("jar", (0.25, -0.02)) if tool == "spoon"
          else tasks.obstacle("bowl", (0.24, -0.06)))
    scene = base.with_obstacles(ob)
    fast, ref = Checker(scene, tool), Checker(scene, tool, engine="reference")
    np.testing.assert_allclose(fast._hip_table, ref._hip_table, rtol=0, atol=1e-15)
    rng = np.random.default_rng(7)
    Q = rng.uniform(robot.LOWER, robot.UPPER, (5000, 6))
    hit = fast.in_collision(Q)
    np.testing.assert_array_equal(ref.in_collision(Q), hit)
    assert 0.05 < hit.mean() < 0.95
    np.testing.assert_allclose(ref.clearance(Q), fast.clearance(Q), rtol=0, atol=1e-12)
    B = np.clip(Q + rng.normal(0, 0.1, Q.shape), robot.LOWER, robot.UPPER)
    free = fast.edge_free(Q, B)
    np.testing.assert_array_equal(ref.edge_free(Q, B), free)
    assert 0.05 < free.mean() < 0.95


def _compiled(module) -> list[str]:
    return [n for n, v in vars(module).items() if isinstance(v, Dispatcher)]


def test_reference_engine_calls_no_compiled_kernel(sugar, monkeypatch):
    """With every numba kernel of fastcost, fastguide, fastcollide and collision replaced by one
    that fails, a reference problem is built (H, guiding path, checker, cost bound) and its
    costs, edge costs, collision checks and the mean plan are computed; the fast engine fails
    (negative control)."""
    m, scene = sugar
    scene = scene.with_obstacles(tasks.obstacle("canister", (0.26, 0.01)))  # not cached
    patched = []
    for module in (fastcost, fastguide, fastcollide, collision):
        for name in _compiled(module):
            def fail(*args, _name=f"{module.__name__}.{name}", **kwargs):
                raise AssertionError(f"compiled {_name} called")
            monkeypatch.setattr(module, name, fail)
            patched.append(name)
    assert {"h_sum", "edge_sums", "gauss_newton", "lm_iterations", "bounds",
            "sphere_clearance", "_sd_polygon_flat"} <= set(patched)
    p = planning.build_problem(m, scene, engine="reference")
    X1, X2, t1, t2 = _random_edges(m.T, np.random.default_rng(2), 50, 30, 0.2)
    assert np.all(edge_cost(p, X1, X2, t1, t2) > 0)
    fwd = t2 > t1
    assert np.all(p.cost_bound.edge_sum(X1[fwd], X2[fwd], t1[fwd], t2[fwd]) > 0)
    p.in_collision(X1), p.edge_free(X1, X2), p.in_collision.checker.clearance(X1)
    plan = planning.plan_problem(p, "mean")
    assert plan.solved and plan.cost > 0
    guide.projected_gradient(p.cost.H, p.guide, np.arange(m.T))
    with pytest.raises(AssertionError, match="compiled dgmp.fast.cost"):
        m.cost(scene)(X1, t1)
    with pytest.raises(AssertionError, match="compiled"):
        Checker(scene)


def test_a_reference_problem_is_planned_by_the_reference_mcrrm(monkeypatch):
    """plan_problem runs dgmp.planning.mcrrm for "mcrrm" on a problem built with the reference
    engine (and dgmp.fast.mcrrm on a fast one); "mcrrm-repair" has no reference planner."""
    from dgmp.planning import mcrrm as mcrrm_reference

    calls = []
    real = mcrrm_reference.plan_mcrrm

    def spy(problem, options, rng):
        calls.append(problem.engine)
        return real(problem, options, rng)

    monkeypatch.setattr(mcrrm_reference, "plan_mcrrm", spy)
    hand, scene = pf.hand_model(), pf.jar_scene()
    ref = planning.build_problem(hand, scene, engine="reference")
    assert ref.engine == "reference"
    plan = planning.plan_problem(ref, "mcrrm", samples=300, seed=0)
    assert calls == ["reference"] and plan.method == "mcrrm"
    if plan.solved:
        assert plan.cost == pytest.approx(trajectory_cost(ref, plan.q, plan.t), rel=1e-9)
    planning.plan_problem(planning.build_problem(hand, scene), "mcrrm", samples=300, seed=0)
    assert calls == ["reference"]                                    # the fast one: not called
    with pytest.raises(ValueError, match="mcrrm-repair"):
        planning.plan_problem(ref, "mcrrm-repair", samples=300, seed=0)
    with pytest.raises(ValueError, match="engine"):
        PlanningProblem(ref.lower, ref.upper, ref.guide, ref.guide_cov, ref.cost,
                              ref.in_collision, ref.edge_free, engine="slow")


# --- a cost term of one's own ----------------------------------------------------------------

def test_a_user_term_adds_exactly_its_value_in_both_engines(sugar, problems):
    """H + term: the value rises by the term (1e-12 of H), terms() gains its column after the
    landmarks', and edge costs rise by the term summed over each edge's interpolated terms
    (both engines, also with the nodes' values as last terms)."""
    m, scene = sugar
    rng = np.random.default_rng(3)
    Q = rng.uniform(robot.LOWER, robot.UPPER, (3000, 6))
    t = rng.integers(0, m.T, 3000)
    f = elbow_height(Q, t)
    assert f.min() == 0 and f.max() > 10
    X1, X2, t1, t2 = _random_edges(m.T, np.random.default_rng(4), 300, 60, 0.2)
    P, tt, offsets = edge_terms(X1, X2, t1, t2)
    along = np.add.reduceat(elbow_height(P, tt), offsets)
    for engine in dgmp.ENGINES:
        H = m.cost(scene, engine=engine)
        Hu = H.with_term(elbow_height, "elbow")
        assert H.user_terms == () and Hu.term_names == ("joints", *m.landmarks, "elbow")
        h, hu = H(Q, t), Hu(Q, t)
        np.testing.assert_allclose(hu - h, f, rtol=0, atol=1e-12 * h.max())
        terms = Hu.terms(Q, t)
        assert terms.shape == (3000, len(m.landmarks) + 2)
        np.testing.assert_array_equal(terms[:, -1], f)
        np.testing.assert_array_equal(terms[:, :-1], H.terms(Q, t))
        base = problems[engine]
        p = planning.build_problem(m, scene, base.in_collision.checker, engine=engine,
                                   terms={"elbow": elbow_height}, guide=base.guide)
        w0, w = edge_cost(base, X1, X2, t1, t2), edge_cost(p, X1, X2, t1, t2)
        np.testing.assert_allclose(w - w0, along, rtol=0, atol=1e-12 * w0.max())
        X, slots = np.vstack([X1, X2]), np.concatenate([t1, t2])
        src, dst = np.arange(300), np.arange(300, 600)
        got = edge_cost(p, X, X, t1, t2, src=src, dst=dst, last=p.cost(X, slots),
                              last_slots=slots)
        np.testing.assert_allclose(got, w, rtol=1e-12)


def test_a_user_term_gradient_is_the_finite_difference_of_the_sum(sugar):
    """value_and_gradient of H + term: H(Q, t) + f and the central-difference gradient of the
    sum (1e-6 relative); linearize's last block is √f with weight 1."""
    m, scene = sugar
    Hu = m.cost(scene, engine="reference").with_term(elbow_height, "elbow")
    rng = np.random.default_rng(5)
    t = rng.integers(0, m.T, 40)
    Q = np.clip(m.joint_mean[t] + rng.normal(0, 0.2, (40, 6)), robot.LOWER, robot.UPPER)
    value, grad = Hu.value_and_gradient(Q, t)
    np.testing.assert_allclose(value, Hu(Q, t), rtol=1e-12)
    h = 1e-6
    fd = np.stack([(Hu(Q + h * e, t) - Hu(Q - h * e, t)) / (2 * h) for e in np.eye(6)], axis=1)
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())
    r, J = Hu.linearize(Q, t)[-1]
    np.testing.assert_allclose(r[:, 0] ** 2, elbow_height(Q, t), rtol=1e-12)
    assert J.shape == (40, 1, 6) and Hu.block_weights[-1].shape == (m.T, 1, 1)


def test_a_user_term_pulls_the_guiding_path(sugar, problems):
    """With the elbow term the guiding path's elbow is lower at every slot where it was above
    the table, its H + term lower than the old path's, and both engines' paths agree (1e-8 rad)."""
    m, scene = sugar
    old = problems["fast"].guide
    paths = {e: guide.guiding_path(m.cost(scene, engine=e).with_term(elbow_height, "elbow"))
             for e in dgmp.ENGINES}
    assert np.abs(paths["fast"] - paths["reference"]).max() < 1e-8
    new = paths["fast"]
    up = _elbow_z(old) > TABLE_HEIGHT + 1e-3
    assert up.mean() > 0.5
    assert np.all(_elbow_z(new)[up] < _elbow_z(old)[up])
    Hu, t = m.cost(scene).with_term(elbow_height, "elbow"), np.arange(m.T)
    assert np.all(Hu(new, t) <= Hu(old, t)) and Hu(new, t).sum() < Hu(old, t).sum()


def test_a_user_term_changes_an_mcrrm_plan():
    """MC-RRM (fast engine, 3,000 samples, seed 0) around the jar with the elbow term: another
    plan, along which the term's total is lower than along the plan without it."""
    hand, scene = pf.hand_model(), pf.jar_scene()
    plain = planning.plan(hand, scene, "mcrrm", samples=3000, seed=0)
    pulled = planning.plan(hand, scene, "mcrrm", samples=3000, seed=0,
                           terms={"elbow": elbow_height})
    assert plain.solved and pulled.solved
    assert plain.q.shape != pulled.q.shape or np.abs(plain.q - pulled.q).max() > 1e-3
    total = lambda p: elbow_height(p.q[1:], p.t[1:]).sum()            # noqa: E731
    assert total(pulled) < total(plain)


def test_with_term_refuses_bad_terms(sugar):
    """A term must be callable with a new name and return (N,) finite values >= 0."""
    m, scene = sugar
    H = m.cost(scene)
    with pytest.raises(ValueError, match="fn: expected a callable"):
        H.with_term(3.0, "three")
    for taken in ("joints", m.landmarks[-1]):
        with pytest.raises(ValueError, match=f"name: '{taken}' is already a term"):
            H.with_term(elbow_height, taken)
    with pytest.raises(ValueError, match="already a term"):
        H.with_term(elbow_height, "elbow").with_term(elbow_height, "elbow")
    Q, t = m.joint_mean[:5], np.arange(5)
    for engine in dgmp.ENGINES:
        bad = m.cost(scene, engine=engine).with_term(lambda Q, t: -np.ones(len(Q)), "minus")
        with pytest.raises(ValueError, match="term 'minus': expected finite values >= 0"):
            bad(Q, t)
        short = m.cost(scene, engine=engine).with_term(lambda Q, t: np.ones(2), "short")
        with pytest.raises(ValueError, match=r"term 'short': expected shape \(5,\)"):
            short(Q, t)
        inplace = m.cost(scene, engine=engine).with_term(lambda Q, t: Q.fill(0.0), "writes")
        with pytest.raises(ValueError, match="read-only"):
            inplace(Q, t)


def test_link_height_term_is_the_elbow_term_and_checks_its_arguments(sugar):
    """model.LinkHeightTerm("RElbow", table height, 1000) is the tests' elbow term; bad links and
    weights are refused."""
    m, _ = sugar
    Q = np.random.default_rng(3).uniform(robot.LOWER, robot.UPPER, (200, 6))
    term = model.LinkHeightTerm("RElbow", TABLE_HEIGHT, ELBOW_WEIGHT)
    np.testing.assert_allclose(term(Q, np.zeros(200, int)), elbow_height(Q, None), rtol=1e-14)
    with pytest.raises(ValueError, match="link"):
        model.LinkHeightTerm("elbow")
    with pytest.raises(ValueError, match="weight"):
        model.LinkHeightTerm("RElbow", 0.0, -1.0)


def test_an_edit_of_h_s_definition_changes_what_dgmp_plan_engine_reference_plans(tmp_path,
                                                                                 monkeypatch):
    """The reference engine plans with CostMetric.terms itself: an edit there (here, a wrapper
    that makes the elbow above the table dear) changes `dgmp plan --engine reference`'s plan,
    and the fast engine, whose compiled kernels it does not touch, plans as before."""
    from dgmp.world.scene import write_scene

    m = pf.hand_model().save(tmp_path / "model.npz")
    scene = write_scene(pf.jar_scene(), tmp_path / "jar.json")
    top = pf.jar_scene().table.height

    def plan(engine, name):
        out = tmp_path / f"{name}.csv"
        assert cli.main(["plan", "--model", str(m), "--scene", str(scene), "--out", str(out),
                         "--samples", "400", "--seed", "0", "--engine", engine]) == 0
        return planning.read_plan_csv(out)

    before = plan("reference", "before")
    fast_before = plan("fast", "fast-before")
    terms = model.CostMetric.terms

    def edited(self, Q, t):
        out = terms(self, Q, t)
        z = robot.fk(np.atleast_2d(Q)).frame("RElbow")[:, 2, 3]
        out[:, 0] += 1e4 * np.maximum(z - top, 0.0) ** 2
        return out

    monkeypatch.setattr(model.CostMetric, "terms", edited)
    after = plan("reference", "after")
    fast_after = plan("fast", "fast-after")
    assert before[1].shape != after[1].shape or not np.allclose(before[1], after[1])
    assert np.array_equal(fast_before[1], fast_after[1])
