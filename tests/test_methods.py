"""The one registry of planning methods (dgmp.planning.methods): every list of methods reads it."""

import dataclasses

import pytest

from dgmp import planning
from dgmp.planning import methods, peers
from dgmp.study import cli, experiment, report


def test_every_method_resolves_to_its_planner_and_options():
    """Each entry's planner imports and is callable; its options, if any, are a dataclass with
    the budget fields plan_problem sets."""
    for name, m in methods.REGISTRY.items():
        assert callable(m.resolve_planner()), name
        kind = m.resolve_options()
        if kind is not None:
            fields = {f.name for f in dataclasses.fields(kind)}
            assert {"max_samples", "max_seconds"} <= fields, name
        assert m.label and m.kind in methods.KINDS


def test_the_command_line_offers_the_registry_to_plan_and_experiment():
    """dgmp plan --method and dgmp experiment --methods list the same methods, the registry's."""
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices
    plan = next(a for a in sub["plan"]._actions if a.dest == "method").choices
    exp = next(a for a in sub["experiment"]._actions if a.dest == "methods").choices
    assert tuple(plan) == tuple(exp) == methods.NAMES
    assert any(n.startswith("ompl-") for n in exp) and "dmp" in exp


def test_the_module_lists_are_views_of_the_registry():
    """planning's, peers' and experiment's lists and labels come from the registry."""
    assert planning.METHODS == methods.names("problem", "ompl")
    assert set(planning.ROADMAP_METHODS) == {n for n, m in methods.REGISTRY.items()
                                             if m.stopping_rule}
    assert set(planning.VIA_METHODS) == {"rrt", "rrt-connect"}
    assert peers.METHODS == methods.names("ompl")
    assert all(n.removeprefix("ompl-") in peers.PLANNERS for n in peers.METHODS)
    assert experiment.METHOD_LABELS == methods.labels()
    assert experiment.BESIDE_PAPER == {"mcrrm-repair": "mcrrm"}
    assert {m.paper for m in methods.REGISTRY.values() if m.paper} == set(report.PAPER_SUCCESS)
    assert [r[1] for r in report.SUGAR_METHODS] == [methods.get(r[0]).label
                                                    for r in report.SUGAR_METHODS]


def test_unknown_names_and_kinds_are_refused():
    with pytest.raises(ValueError, match="expected one of .*'mcrrm'"):
        methods.get("rrt*")
    with pytest.raises(ValueError, match="kinds"):
        methods.names("sampling")
    with pytest.raises(ValueError, match="kind"):
        methods.Method("x", "X", "magic", "dgmp.planning.baselines:plan_mean")
    with pytest.raises(ValueError, match="method"):
        planning.plan_problem(None, "dmp")          # plans from demonstrations, not a problem


def test_each_engine_resolves_to_the_method_s_planner_for_it():
    """MC-RRM on a reference problem is the paper's loop (dgmp.planning.mcrrm), on a fast one the
    batched planner; mcrrm-repair plans on the fast engine only; the others on both, by their
    one planner."""
    from dgmp.fast import mcrrm as fast_mcrrm
    from dgmp.planning import mcrrm as reference_mcrrm

    mc = methods.get("mcrrm")
    assert mc.resolve_planner_for("fast") is fast_mcrrm.plan_mcrrm
    assert mc.resolve_planner_for("reference") is reference_mcrrm.plan_mcrrm
    with pytest.raises(ValueError, match="only on engine"):
        methods.get("mcrrm-repair").resolve_planner_for("reference")
    for name in ("prm", "rrt", "rrt-connect", "mean"):
        m = methods.get(name)
        assert m.resolve_planner_for("reference") is m.resolve_planner_for("fast"), name
    with pytest.raises(ValueError, match="engine"):
        mc.resolve_planner_for("slow")
    with pytest.raises(ValueError, match="engines"):
        methods.Method("x", "X", "problem", "dgmp.planning.baselines:plan_mean", engines=("gpu",))
    assert methods.get("mcrrm").plans_on("reference")
    assert not methods.get("mcrrm-repair").plans_on("reference")
