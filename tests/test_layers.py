"""The package is layered by the method's phases: no module imports a layer above its own, and
the modules' top-level imports form no cycle."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "dgmp"

LAYERS = ("base", "fast", "world", "learning", "planning", "judging", "study")
"""Lowest first; ``base`` is ``dgmp`` itself, :mod:`dgmp.files` and :mod:`dgmp.problem`."""

ENTRY_POINTS = {"dgmp.__main__"}
"""Modules that only start the command (they may import from any layer)."""


def module_name(path: Path, package: Path = PACKAGE) -> str:
    parts = path.relative_to(package.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in LAYERS) else "base"


def imports(path: Path, top_level_only: bool = False, package: Path = PACKAGE):
    """(line, imported dgmp module) of every import in the file (in functions too, unless
    ``top_level_only``), relative imports resolved."""
    tree = ast.parse(path.read_text())
    here = module_name(path, package)
    parent = here if path.name == "__init__.py" else here.rpartition(".")[0]
    root = package.parent
    nodes = tree.body if top_level_only else ast.walk(tree)
    for node in nodes:
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "dgmp":
                    yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = parent.split(".")[: len(parent.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            if base.split(".")[0] != "dgmp":
                continue
            for a in node.names:            # `from dgmp.x import y`: y may be a module
                sub = f"{base}.{a.name}"
                yield node.lineno, sub if (root / (sub.replace(".", "/") + ".py")).exists() \
                    or (root / sub.replace(".", "/")).is_dir() else base


MODULES = sorted(PACKAGE.rglob("*.py"))


def test_every_module_is_in_a_layer():
    assert {layer(module_name(p)) for p in MODULES} == set(LAYERS)
    stray = [module_name(p) for p in MODULES
             if layer(module_name(p)) == "base" and module_name(p) not in
             {"dgmp", "dgmp.files", "dgmp.problem"} | ENTRY_POINTS]
    assert stray == [], "modules outside the layers' subpackages"


@pytest.mark.parametrize("path", MODULES, ids=module_name)
def test_no_module_imports_a_layer_above_its_own(path):
    here = module_name(path)
    if here in ENTRY_POINTS:
        return
    assert upward(path) == [], f"{here} ({layer(here)}) imports from a layer above its own"


def upward(path: Path, package: Path = PACKAGE) -> list:
    mine = LAYERS.index(layer(module_name(path, package)))
    return [m for _, m in imports(path, package=package) if LAYERS.index(layer(m)) > mine]


def test_the_layer_check_sees_upward_imports_in_functions_and_relative_ones(tmp_path):
    """Negative control: a world module importing the study inside a function, and the
    judging layer by a relative import, is flagged; importing its own layer and below is not."""
    package = tmp_path / "dgmp"
    for sub in ("world", "study", "judging"):
        (package / sub).mkdir(parents=True)
        (package / sub / "__init__.py").write_text("")
    (package / "__init__.py").write_text("")
    (package / "study" / "experiment.py").write_text("")
    (package / "judging" / "evaluate.py").write_text("")
    probe = package / "world" / "probe.py"
    probe.write_text("from dgmp import files\nfrom . import robot\n\n\ndef f():\n"
                     "    from dgmp.study import experiment\n    from ..judging import evaluate\n")
    assert upward(probe, package) == ["dgmp.study.experiment", "dgmp.judging.evaluate"]
    probe.write_text("from dgmp import files\nfrom . import robot\n")
    assert upward(probe, package) == []


def cycles(graph: dict) -> list:
    """The import cycles a depth-first search meets (a package's ``__init__`` importing its own
    modules is not one)."""
    state, found = {}, []

    def visit(node, stack):
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if nxt.startswith(node + "."):
                continue
            if state.get(nxt) == "open":
                found.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return found


def test_the_cycle_check_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c", "a"]]
    assert cycles({"p": {"p.x"}, "p.x": {"q"}, "q": set()}) == []


def test_top_level_imports_form_no_cycle():
    graph = {module_name(p): {m for _, m in imports(p, top_level_only=True)
                              if m != module_name(p)} for p in MODULES}
    assert cycles(graph) == []


def test_the_paper_s_mcrrm_needs_nothing_of_the_fast_engine():
    """dgmp.planning.mcrrm, the loop to read beside the paper, imports no dgmp.fast module."""
    path = PACKAGE / "planning" / "mcrrm.py"
    assert [m for _, m in imports(path) if m.startswith("dgmp.fast")] == []
