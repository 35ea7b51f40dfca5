"""Committed chapters are clean, parameterised notebooks listed in the table of contents."""

import json
from pathlib import Path

import pytest

from dgmp import book

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def load(path):
    return json.loads(path.read_text())


def test_there_are_notebooks():
    """The book has at least one executable chapter."""
    assert NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_committed_without_outputs(path):
    """No committed code cell carries outputs or an execution count."""
    dirty = [i for i, c in enumerate(load(path)["cells"])
             if c["cell_type"] == "code" and (c.get("outputs") or c.get("execution_count"))]
    assert not dirty, f"{path.name}: cells {dirty} have outputs; clear them before committing"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_has_parameters_cell(path):
    """Exactly one code cell is tagged `parameters`, and it sets QUICK."""
    cells = [c for c in load(path)["cells"]
             if c["cell_type"] == "code" and "parameters" in c.get("metadata", {}).get("tags", [])]
    assert len(cells) == 1, f"{path.name}: {len(cells)} cells tagged 'parameters'"
    assert "QUICK" in "".join(cells[0]["source"])


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_names_python3_kernel_and_one_title(path):
    """The kernelspec is `python3` and the chapter has exactly one H1 title."""
    nb = load(path)
    assert nb["metadata"]["kernelspec"]["name"] == "python3"
    h1 = [line for c in nb["cells"] if c["cell_type"] == "markdown"
          for line in "".join(c["source"]).splitlines() if line.startswith("# ")]
    assert len(h1) == 1, f"{path.name}: H1 titles {h1}"


def test_every_notebook_is_in_the_toc():
    """Each notebook in notebooks/ is a chapter of the book, and each listed file exists."""
    listed = book.toc_files(ROOT)
    for path in NOTEBOOKS:
        assert f"notebooks/{path.stem}" in listed, f"{path.name} is not in _toc.yml"
    for name in listed:
        assert (ROOT / f"{name}.ipynb").exists() or (ROOT / f"{name}.md").exists(), name
