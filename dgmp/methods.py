"""The planning methods, each declared once: name, label, options, planner, and how it is run.

``dgmp plan --method``, ``dgmp experiment --methods``, :func:`dgmp.planning.plan_problem`,
:func:`dgmp.experiment.run_case`, the chapters and the results page read their lists and labels
from :data:`REGISTRY`; a method added here is offered everywhere.

Kinds of method:

* ``"problem"``: plans a built :class:`dgmp.mcrrm.PlanningProblem` (MC-RRM, our variant, PRM,
  RRT, RRT-Connect, the mean trajectory);
* ``"ompl"``: an OMPL planner on the same problem (:mod:`dgmp.peers`, chapter 8; needs OMPL);
* ``"demos"``: plans from the model, the scene and the demonstrations themselves (the DMP peer,
  :mod:`dgmp.dmp`).

Planners and options classes are named as ``"module:attribute"`` and imported when first used,
so that reading the registry loads neither the planners nor OMPL (and no import cycle arises).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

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
        The key of ``dgmp.report.PAPER_SUCCESS`` it is compared with: the paper ran it.
    beside : str or None
        For a variant of ours: the paper's method it is shown beside (never as a replication).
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

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"kind: expected one of {list(KINDS)}, got {self.kind!r}")

    def resolve_planner(self):
        """The planner function (imported on first use)."""
        return _resolve(self.planner)

    def resolve_options(self):
        """The options class, or None."""
        return None if self.options is None else _resolve(self.options)


def _resolve(spec: str):
    module, attribute = spec.split(":")
    return getattr(importlib.import_module(module), attribute)


_OMPL = (("rrtstar", "RRT* (OMPL)"), ("informedrrtstar", "Informed RRT* (OMPL)"),
         ("sorrtstar", "SORRT* (OMPL)"), ("bitstar", "BIT* (OMPL)"), ("prmstar", "PRM* (OMPL)"))

REGISTRY: dict[str, Method] = {m.name: m for m in (
    Method("mcrrm", "DGMP (MC-RRM)", "problem", "dgmp.mcrrm:plan_mcrrm", "dgmp.mcrrm:MCRRMOptions",
           stopping_rule=True, paper="mcrrm"),
    Method("mcrrm-repair", "DGMP, repaired guide (ours)", "problem",
           "dgmp.planning:plan_mcrrm_repaired", "dgmp.mcrrm:MCRRMOptions", stopping_rule=True,
           beside="mcrrm"),
    Method("prm", "PRM", "problem", "dgmp.baselines:plan_prm", "dgmp.baselines:PRMOptions",
           stopping_rule=True),
    Method("rrt", "RRT", "problem", "dgmp.baselines:plan_rrt", "dgmp.baselines:RRTOptions",
           via=True, paper="rrt"),
    Method("rrt-connect", "RRT-Connect", "problem", "dgmp.baselines:plan_rrt_connect",
           "dgmp.baselines:RRTConnectOptions", via=True),
    Method("mean", "mean trajectory", "problem", "dgmp.baselines:plan_mean", paper="mean"),
    *(Method(f"ompl-{key}", label, "ompl", "dgmp.peers:plan_method") for key, label in _OMPL),
    Method("dmp", "DMP (Pastor et al. 2009)", "demos", "dgmp.dmp:plan_dmp"),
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
