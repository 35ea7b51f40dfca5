"""The planning methods, each declared once: name, label, options, planner, and how it is run.

``dgmp plan --method``, ``dgmp experiment --methods``, :func:`dgmp.planning.plan_problem`,
:func:`dgmp.study.experiment.run_case`, the chapters and the results page read their lists and
labels from :data:`REGISTRY`; a method added here is offered everywhere.

Kinds of method:

* ``"problem"``: plans a built :class:`dgmp.problem.PlanningProblem` (MC-RRM, our variant, PRM,
  RRT, RRT-Connect, the mean trajectory);
* ``"ompl"``: an OMPL planner on the same problem (:mod:`dgmp.planning.peers`, chapter 8; needs
  OMPL);
* ``"demos"``: plans from the model, the scene and the demonstrations themselves (the DMP peer,
  :mod:`dgmp.planning.dmp`).

Planners and options classes are named as ``"module:attribute"`` and imported when first used,
so that reading the registry loads neither the planners nor OMPL (and no import cycle arises).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from dgmp import ENGINES, check_engine

__all__ = ["Method", "REGISTRY", "NAMES", "get", "names", "labels"]

KINDS = ("problem", "ompl", "demos")


@dataclass(frozen=True)
class Method:
    """One planning method.

    Attributes
    ----------
    name : str
        What the command line and the tables call it (``"mcrrm"``).
    label : str
        Its display name (``"DGMP (MC-RRM)"``).
    kind : str
        One of :data:`KINDS`.
    planner : str
        ``"module:function"`` of its planner: ``(problem, options, rng) -> Plan`` for the
        sampling planners, ``(problem) -> Plan`` for the mean trajectory,
        ``(problem, method, samples, seed, seconds, **options)`` for OMPL's,
        ``(model, scene, demos, problem=) -> Plan`` for the DMP peer.
    options : str or None
        ``"module:Class"`` of its options dataclass (fields ``max_samples``, ``max_seconds``);
        None if it takes none.
    stopping_rule : bool
        Takes :mod:`dgmp.planning`'s default stopping rule (the roadmap planners).
    via : bool
        Is told the task's key poses (``RRTOptions.via``).
    paper : str or None
        The key of ``dgmp.study.report.PAPER_SUCCESS`` it is compared with: the paper ran it.
    beside : str or None
        For a variant of ours: the paper's method it is shown beside (never as a replication).
    engines : tuple of str
        The engines (:data:`dgmp.ENGINES`) whose problems it plans.
    reference : str or None
        ``"module:function"`` of its planner on a problem of the reference engine, when that is
        another than ``planner`` (MC-RRM: the paper's loop, :func:`dgmp.planning.mcrrm.plan_mcrrm`);
        None: ``planner`` plans on either engine's problem (through the problem's own cost and
        checker).
    """

    name: str
    label: str
    kind: str
    planner: str
    options: str | None = None
    stopping_rule: bool = False
    via: bool = False
    paper: str | None = None
    beside: str | None = None
    engines: tuple = ENGINES
    reference: str | None = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"kind: expected one of {list(KINDS)}, got {self.kind!r}")
        if not self.engines or any(e not in ENGINES for e in self.engines):
            raise ValueError(f"engines: expected some of {list(ENGINES)}, got {self.engines!r}")

    def resolve_planner(self):
        """The planner function (imported on first use)."""
        return _resolve(self.planner)

    def plans_on(self, engine: str) -> bool:
        """Whether it plans problems built with ``engine``."""
        return check_engine(engine) in self.engines

    def resolve_planner_for(self, engine: str):
        """The planner of a problem built with ``engine``; ValueError if the method has none."""
        if not self.plans_on(engine):
            raise ValueError(f"engine: method {self.name!r} plans only on engine(s) "
                             f"{list(self.engines)}, got {engine!r}")
        if engine == "reference" and self.reference is not None:
            return _resolve(self.reference)
        return self.resolve_planner()

    @property
    def sampled(self) -> bool:
        """Whether a sample budget applies to it (the sampling planners and OMPL's; not the mean
        trajectory or the DMP peer)."""
        return self.options is not None or self.kind == "ompl"

    def resolve_options(self):
        """The options class, or None."""
        return None if self.options is None else _resolve(self.options)


def _resolve(spec: str):
    module, attribute = spec.split(":")
    return getattr(importlib.import_module(module), attribute)


_OMPL = (("rrtstar", "RRT* (OMPL)"), ("informedrrtstar", "Informed RRT* (OMPL)"),
         ("sorrtstar", "SORRT* (OMPL)"), ("bitstar", "BIT* (OMPL)"), ("prmstar", "PRM* (OMPL)"))

REGISTRY: dict[str, Method] = {m.name: m for m in (
    Method("mcrrm", "DGMP (MC-RRM)", "problem", "dgmp.fast.mcrrm:plan_mcrrm",
           "dgmp.problem:MCRRMOptions", stopping_rule=True, paper="mcrrm",
           reference="dgmp.planning.mcrrm:plan_mcrrm"),
    # its time rule "parent" is the fast planner's only
    Method("mcrrm-repair", "DGMP, repaired guide (ours)", "problem",
           "dgmp.planning:plan_mcrrm_repaired", "dgmp.problem:MCRRMOptions", stopping_rule=True,
           beside="mcrrm", engines=("fast",)),
    Method("prm", "PRM", "problem", "dgmp.planning.baselines:plan_prm", "dgmp.planning.baselines:PRMOptions",
           stopping_rule=True),
    Method("rrt", "RRT", "problem", "dgmp.planning.baselines:plan_rrt", "dgmp.planning.baselines:RRTOptions",
           via=True, paper="rrt"),
    Method("rrt-connect", "RRT-Connect", "problem", "dgmp.planning.baselines:plan_rrt_connect",
           "dgmp.planning.baselines:RRTConnectOptions", via=True),
    Method("mean", "mean trajectory", "problem", "dgmp.planning.baselines:plan_mean", paper="mean"),
    *(Method(f"ompl-{key}", label, "ompl", "dgmp.planning.peers:plan_method") for key, label in _OMPL),
    Method("dmp", "DMP (Pastor et al. 2009)", "demos", "dgmp.planning.dmp:plan_dmp"),
)}
"""Every planning method, by name, in the order the command line lists them."""

NAMES = tuple(REGISTRY)
"""The names of every method."""


def get(name: str) -> Method:
    """The method called ``name``; ValueError naming the known ones otherwise."""
    if name not in REGISTRY:
        raise ValueError(f"method: expected one of {list(NAMES)}, got {name!r}")
    return REGISTRY[name]


def names(*kinds: str) -> tuple[str, ...]:
    """The names of the methods of the given kinds (all of them without arguments)."""
    bad = [k for k in kinds if k not in KINDS]
    if bad:
        raise ValueError(f"kinds: expected some of {list(KINDS)}, got {bad}")
    return tuple(n for n, m in REGISTRY.items() if not kinds or m.kind in kinds)


def labels() -> dict[str, str]:
    """Display name of every method, by name."""
    return {n: m.label for n, m in REGISTRY.items()}
