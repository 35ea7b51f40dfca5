"""Committed chapters are clean, parameterised notebooks listed in the table of contents."""

import json
import re
import time
from pathlib import Path

import pytest

from dgmp.study import book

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


# --- Every chapter of the table of contents runs in quick mode and leaves its artefacts ----------

EXECUTION = book.execution_order(book.notebooks(ROOT))
FIGURE_SAVE = re.compile(r"""savefig\(\s*FIGURES\s*/\s*["']([^"']+)["']""")
RECORD_CALL = re.compile(r"""report\.record\(\s*["']([^"']+)["']""")


def expected_artefacts(nb):
    """Figure files (names saved under FIGURES) and result files (record() names) a notebook's code names."""
    source = "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")
    return FIGURE_SAVE.findall(source), RECORD_CALL.findall(source)


def test_expected_artefacts_are_read_from_the_source():
    """The artefact scan finds figure saves and record() calls (negative control: none in plain code)."""
    nb = {"cells": [{"cell_type": "code", "source": ['fig.savefig(FIGURES / "fig3.png", dpi=150)\n',
                                                      "report.record('03_learning', {})"]},
                    {"cell_type": "markdown", "source": ['savefig(FIGURES / "no.png")']}]}
    assert expected_artefacts(nb) == (["fig3.png"], ["03_learning"])
    assert expected_artefacts({"cells": [{"cell_type": "code", "source": ["x = 1"]}]}) == ([], [])


@pytest.fixture(scope="module")
def staged_book(tmp_path_factory):
    """A staged copy of the book (as `make book` stages it) and the notebooks run in it so far."""
    dest = tmp_path_factory.mktemp("book")
    book.stage(dest, ROOT)
    return {"dest": dest, "ran": set()}


@pytest.mark.slow
@pytest.mark.parametrize("name", EXECUTION, ids=lambda n: n.split("/")[-1])
def test_notebook_runs_in_quick_mode(name, staged_book, monkeypatch):
    """The chapter runs through papermill with QUICK=True without an error output, and writes every
    figure file it saves, every results file it records, and an image for each captioned figure."""
    import papermill

    monkeypatch.delenv("MPLBACKEND", raising=False)   # the kernel must use the inline backend
    dest = staged_book["dest"]
    src = load(ROOT / f"{name}.ipynb")
    figures, records = expected_artefacts(src)
    params = {"QUICK": True}
    if name == book.RESULTS_PAGE:   # strict only when every chapter ran before it in this session
        params["STRICT"] = set(EXECUTION) - {name} <= staged_book["ran"]
    start = time.time()
    out = dest / f"{name}.ipynb"
    papermill.execute_notebook(str(ROOT / f"{name}.ipynb"), str(out), parameters=params,
                               kernel_name="python3", cwd=str(out.parent), execution_timeout=1800,
                               progress_bar=False)
    staged_book["ran"].add(name)
    nb = load(out)
    errors = [i for i, c in enumerate(nb["cells"]) for o in c.get("outputs", [])
              if o["output_type"] == "error"
              or (o.get("name") == "stderr" and "Traceback" in "".join(o.get("text", "")))]
    assert not errors, f"{name}: error output in cells {errors}"
    for fig in figures:
        path = dest / "book" / "figures" / fig
        assert path.is_file() and path.stat().st_size > 0, f"{name}: figure {fig} was not written"
        assert path.stat().st_mtime >= start - 1, f"{name}: figure {fig} is stale"
    for rec in records:
        path = dest / "book" / "results" / f"{rec}.json"
        assert path.is_file() and path.stat().st_mtime >= start - 1, f"{name}: {rec}.json not written"
        assert json.loads(path.read_text()), f"{name}: {rec}.json is empty"
    captioned = [i for i, c in enumerate(nb["cells"])
                 if c["cell_type"] == "code" and "figure" in c.get("metadata", {}).get("mystnb", {})]
    no_image = [i for i in captioned
                if not any("image/png" in o.get("data", {}) for o in nb["cells"][i].get("outputs", []))]
    assert not no_image, f"{name}: captioned cells {no_image} show no image"


# --- The checks of the built HTML ---------------------------------------------------------------

FIGURE_HTML = ('<figure class="align-default" id="{name}">\n<img alt="x" src="{src}" />\n'
               '<figcaption><p>caption</p></figcaption>\n</figure>')


def write_page(html, name, body):
    page = html / f"{name}.html"
    page.parent.mkdir(parents=True, exist_ok=True)
    page.write_text(f"<html><body>{body}</body></html>")


def test_check_html_finds_missing_figures_tables_and_tracebacks(tmp_path):
    """check_html passes a good book and names each broken page: no figure image, no results
    table, a traceback, a missing page; a figure page that is not in the toc is not required."""
    (tmp_path / "_images").mkdir()
    (tmp_path / "_images" / "a.png").write_bytes(b"png")
    write_page(tmp_path, "index", "intro")
    write_page(tmp_path, "notebooks/03_learning",
               FIGURE_HTML.format(name="fig3", src="../_images/a.png"))
    write_page(tmp_path, "notebooks/results",
               "<table><thead><tr><th>quantity</th><th>replication</th></tr></thead></table>")
    names = ["book/intro", "notebooks/03_learning", book.RESULTS_PAGE]
    write_page(tmp_path, "book/intro", "intro")
    figure_pages = {"notebooks/03_learning": ("fig3",), "notebooks/06_sugar_experiment": ("fig8",)}
    assert book.check_html(tmp_path, names, figure_pages) == []

    write_page(tmp_path, "notebooks/03_learning",   # the figure's cell shows no image
               '<figure id="fig3"><figcaption>caption</figcaption></figure>' +
               FIGURE_HTML.format(name="other", src="../_images/a.png"))
    write_page(tmp_path, "notebooks/results", "<p>replication</p>")
    problems = book.check_html(tmp_path, names + ["notebooks/04_guiding_path"], figure_pages)
    assert any("03_learning" in p and "fig3" in p for p in problems), problems
    assert any("results" in p and "table" in p for p in problems), problems
    assert any("04_guiding_path.html is missing" in p for p in problems), problems

    write_page(tmp_path, "notebooks/03_learning",
               FIGURE_HTML.format(name="fig3", src="../_images/missing.png")
               + "<pre>Traceback (most recent call last):</pre>")
    problems = book.check_html(tmp_path, ["notebooks/03_learning"], figure_pages)
    assert any("traceback" in p for p in problems) and any("does not load" in p for p in problems)
    # Figure 8's page is checked once the chapter is in the table of contents
    write_page(tmp_path, "notebooks/06_sugar_experiment", "<p>no figure</p>")
    problems = book.check_html(tmp_path, ["notebooks/06_sugar_experiment"], figure_pages)
    assert problems == ["notebooks/06_sugar_experiment.html: figure 'fig8' is missing or has no image"]
    assert book.figure_has_image(FIGURE_HTML.format(name="fig-figure8", src="a.png"), "fig8|fig-figure8")
    assert not book.figure_has_image(FIGURE_HTML.format(name="fig9", src="a.png"), "fig8|fig-figure8")


def test_results_page_runs_last():
    """The results page is executed after every chapter, wherever the toc lists it."""
    order = book.execution_order(["a", book.RESULTS_PAGE, "b"])
    assert order == ["a", "b", book.RESULTS_PAGE]
    assert book.execution_order(["a", "b"]) == ["a", "b"]
    assert EXECUTION[-1] == book.RESULTS_PAGE, "the results page is not in _toc.yml"
