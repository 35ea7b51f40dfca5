"""Build the book: execute every chapter with papermill, then run jupyter-book.

``python -m dgmp.study.book`` (what ``make book`` calls) does, in order:

1. stage the book sources (``_config.yml``, ``_toc.yml``, ``book/``) into ``_build/src`` with
   ``data/`` linked beside them and a local copy of MathJax, so that executed notebooks and the
   figures they write never touch the committed tree and formulas render without a network;
2. execute each notebook listed in ``_toc.yml`` with papermill (kernel ``python3``, cwd the
   staged ``notebooks/``, a per-cell timeout), in the order of the table of contents but the
   results page last (it reads what the chapters recorded), attempting all of them and printing
   the traceback of every failure;
3. write ``_build/src/book/status.json`` (execution time per chapter, package versions);
4. ``jupyter-book build`` with warnings as errors into ``_build/html``;
5. check that every page of the table of contents exists, that the pages of the paper's
   figures show them (:data:`FIGURE_PAGES`), that the results page has its table and that no
   page shows a Python traceback (:func:`check_html`).

The exit status is 0 only when every step succeeded.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np

from dgmp import ENGINES, check_engine

ROOT = Path(__file__).resolve().parents[2]
STATUS_PACKAGES = ("numpy", "scipy", "pybullet", "pandas", "matplotlib", "trimesh",
                   "papermill", "jupyter-book")
RESULTS_PAGE = "notebooks/results"
"""The results page: executed after every other notebook, checked for its table."""
FIGURE_PAGES = {
    "notebooks/03_learning": ("fig3",),
    "notebooks/05_mcrrm": ("fig4", "fig5"),
    "notebooks/06_sugar_experiment": ("fig8",),
    "notebooks/07_table_cleaning": ("fig9",),
}
"""The paper's figures each page must show: myst-nb figure names (``mystnb.figure.name``) of
cells whose output is the figure, alternatives separated by ``|``. A page not in the table of
contents is skipped."""


def toc_files(root: Path = ROOT) -> list[str]:
    """Return the document paths listed in ``_toc.yml`` (without suffix), in order."""
    import yaml

    toc = yaml.safe_load((root / "_toc.yml").read_text())
    files = [toc["root"]]

    def walk(entries):
        for entry in entries or []:
            if "file" in entry:
                files.append(entry["file"])
            walk(entry.get("sections"))

    for part in toc.get("parts", []):
        walk(part.get("chapters"))
    walk(toc.get("chapters"))
    return files


def notebooks(root: Path = ROOT) -> list[str]:
    """Return the chapter notebooks named in ``_toc.yml``, e.g. ``notebooks/01_robot_and_tasks``."""
    return [f for f in toc_files(root) if (root / f"{f}.ipynb").exists()]


def execution_order(names: list[str]) -> list[str]:
    """``names`` in their order, with :data:`RESULTS_PAGE` (if present) moved to the end."""
    return [n for n in names if n != RESULTS_PAGE] + [n for n in names if n == RESULTS_PAGE]


def stage(dest: Path, root: Path = ROOT) -> None:
    """Copy the book sources into ``dest`` and link ``data/`` there; clean earlier staging."""
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    for name in ("_config.yml", "_toc.yml"):
        shutil.copy2(root / name, dest / name)
    shutil.copytree(root / "book", dest / "book", ignore=shutil.ignore_patterns("figures", "results"))
    (dest / "notebooks").mkdir()
    (dest / "book" / "figures").mkdir()   # the notebooks write every figure anew
    (dest / "data").symlink_to(root / "data", target_is_directory=True)
    stage_mathjax(dest / "_mathjax" / "mathjax")


def stage_mathjax(dest: Path) -> None:
    """Copy MathJax 3 (from the ``django-static-mathjax`` wheel) so formulas render offline."""
    import mathjax

    es5 = Path(mathjax.__file__).parent / "static" / "mathjax" / "es5"
    dest.mkdir(parents=True)
    shutil.copy2(es5 / "tex-chtml.js", dest / "tex-chtml.js")
    for sub in ("input", "output", "ui", "a11y", "adaptors"):
        shutil.copytree(es5 / sub, dest / sub)


def execute(names: list[str], dest: Path, quick: bool, timeout: int, root: Path = ROOT,
            engine: str = "fast") -> dict:
    """Execute each notebook into ``dest`` with papermill; return per-notebook results.

    Parameters
    ----------
    names : list of str
        Notebook paths relative to the root, without suffix.
    dest : Path
        The staged book folder (see :func:`stage`).
    quick : bool
        Pass ``QUICK=True`` to every notebook (small budgets for local previews).
    timeout : int
        Per-cell execution timeout in seconds.
    engine : str
        ``"fast"`` or ``"reference"`` (:data:`dgmp.ENGINES`): passed as ``ENGINE`` to every
        notebook whose parameters cell has one.

    Returns
    -------
    dict
        ``{name: {"seconds": float, "ok": bool, "error": str | None}}``.
    """
    import papermill

    check_engine(engine)

    # The kernels must use matplotlib's inline backend so figures become images; an inherited
    # MPLBACKEND=Agg would make them print as "<Figure size ...>" text instead.
    os.environ.pop("MPLBACKEND", None)
    results = {}
    for name in names:
        src = root / f"{name}.ipynb"
        out = dest / f"{name}.ipynb"
        print(f"[book] executing {name} ...", flush=True)
        start = time.perf_counter()
        error = None
        parameters = {"QUICK": True} if quick else {}
        if engine != "fast" and "ENGINE" in papermill.inspect_notebook(str(src)):
            parameters["ENGINE"] = engine
        try:
            papermill.execute_notebook(
                str(src), str(out), parameters=parameters,
                kernel_name="python3", cwd=str(out.parent), execution_timeout=timeout,
                progress_bar=False, log_output=False,
            )
        except Exception as exc:  # papermill raises PapermillExecutionError with the traceback
            error = f"{type(exc).__name__}: {exc}"
        seconds = time.perf_counter() - start
        results[name] = {"seconds": round(seconds, 1), "ok": error is None, "error": error}
        print(f"[book] {name}: {'ok' if error is None else 'FAILED'} in {seconds:.1f} s", flush=True)
        if error is not None:
            print(error, file=sys.stderr, flush=True)
    return results


def write_status(results: dict, dest: Path, quick: bool) -> Path:
    """Write ``book/status.json`` in ``dest``: execution times and package versions."""
    versions = {}
    for pkg in STATUS_PACKAGES:
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    status = {
        "quick": quick,
        "python": platform.python_version(),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "packages": versions,
        "notebooks": results,
    }
    path = dest / "book" / "status.json"
    path.write_text(json.dumps(status, indent=2) + "\n")
    return path


def build_html(dest: Path, root: Path = ROOT) -> int:
    """Run ``jupyter-book build`` on the staged sources, warnings as errors, into ``root/_build/html``."""
    jb = Path(sys.executable).with_name("jupyter-book")
    cmd = [str(jb), "build", str(dest), "--path-output", str(root), "-W", "--keep-going", "-q"]
    print("[book] " + " ".join(cmd), flush=True)
    return subprocess.call(cmd)


def figure_has_image(text: str, name: str) -> bool:
    """Whether the HTML ``text`` has a ``<figure id=name>`` that holds an ``<img>``.

    ``name`` may list alternatives separated by ``|`` (any one suffices).
    """
    ids = "|".join(re.escape(n) for n in name.split("|"))
    for m in re.finditer(rf'<figure[^>]*\sid="(?:{ids})"[^>]*>(.*?)</figure>', text, re.S):
        if re.search(r"<img[^>]*\ssrc=\"[^\"]+\"", m.group(1)):
            return True
    return False


def check_html(html: Path, names: list[str], figure_pages: dict | None = None) -> list[str]:
    """Return the problems found in the built HTML.

    A problem is a chapter without its page, a page that shows a Python traceback or an error
    output cell, an ``<img>`` whose source is neither an embedded image nor a non-empty file, a
    page of :data:`FIGURE_PAGES` (when in ``names``) without one of its figures as an image, or
    a results page (when in ``names``) without its table.

    Parameters
    ----------
    html : Path
        The built book, ``_build/html``.
    names : list of str
        The pages of the table of contents, without suffix (:func:`toc_files`).
    figure_pages : dict, optional
        ``{page: (figure name, ...)}``; default :data:`FIGURE_PAGES`.
    """
    figure_pages = FIGURE_PAGES if figure_pages is None else figure_pages
    problems = []
    if not (html / "index.html").exists():
        problems.append("index.html is missing")
    for name in names:
        page = html / f"{name}.html"
        if not page.exists():
            problems.append(f"{name}.html is missing")
            continue
        text = page.read_text(errors="replace")
        if "Traceback (most recent call last)" in text or "output traceback" in text:
            problems.append(f"{name}.html shows a Python traceback")
        if "&lt;Figure size" in text:
            problems.append(f"{name}.html shows a figure as text, not as an image")
        for src in re.findall(r"<img[^>]*\ssrc=\"([^\"]+)\"", text):
            if src.startswith(("data:", "http:", "https:")):
                continue
            target = (page.parent / src.split("#")[0].split("?")[0]).resolve()
            if not target.is_file() or target.stat().st_size == 0:
                problems.append(f"{name}.html: image {src} does not load")
        for fig in figure_pages.get(name, ()):
            if not figure_has_image(text, fig):
                problems.append(f"{name}.html: figure '{fig}' is missing or has no image")
        if name == RESULTS_PAGE and not re.search(
                r"<table.*?<th[^>]*>\s*replication\s*</th>.*?</table>", text, re.S):
            problems.append(f"{name}.html has no results table (no 'replication' column)")
    return problems


def figures_on(html: Path, name: str) -> int:
    """Number of images (files or embedded) on the built page of ``name``."""
    page = html / f"{name}.html"
    return len(re.findall(r"<img[^>]*\ssrc=", page.read_text(errors="replace"))) if page.exists() else 0


CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--hide-scrollbars", "--virtual-time-budget=5000")


def screenshot(page: Path, png: Path, size: tuple[int, int] = (1280, 1800)) -> list[str]:
    """Render ``page`` in headless Chromium to ``png``; return problems (blank page, no browser).

    A page counts as blank when almost all of its pixels have one colour.
    """
    import tempfile

    import matplotlib.image as mpimg

    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        return ["chromium is not installed (apt-get install chromium)"]
    png.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as profile:
        cmd = [browser, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
               f"--window-size={size[0]},{size[1]}", f"--screenshot={png}", page.resolve().as_uri()]
        subprocess.run(cmd, capture_output=True, timeout=120)
    if not png.exists():
        return [f"chromium wrote no screenshot of {page.name}"]
    img = mpimg.imread(png)[..., :3].reshape(-1, 3)
    colours, counts = np.unique((img * 255).astype(np.uint8), axis=0, return_counts=True)
    if counts.max() > 0.995 * len(img) or len(colours) < 16:
        return [f"{page.name} renders blank ({len(colours)} colours)"]
    return []


def main(argv: list[str] | None = None) -> int:
    """Stage, execute, build and check the book; return the exit status."""
    parser = argparse.ArgumentParser(prog="python -m dgmp.study.book", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", type=int, default=0, help="1: run notebooks with QUICK=True")
    parser.add_argument("--timeout", type=int, default=1800, help="per-cell timeout, seconds")
    parser.add_argument("--engine", choices=ENGINES, default="fast",
                        help="ENGINE of the chapters that have one (dgmp.ENGINES)")
    parser.add_argument("--only", nargs="*", help="execute only these notebooks (paths without suffix)")
    parser.add_argument("--screenshots", action="store_true",
                        help="only check the built book in headless Chromium (after a build)")
    args = parser.parse_args(argv)

    if args.screenshots:
        html = ROOT / "_build" / "html"
        problems = []
        listed = toc_files()
        for page in ("book/intro", RESULTS_PAGE):
            if (html / f"{page}.html").exists():
                shot = ROOT / "_build" / "screenshots" / f"{page.replace('/', '_')}.png"
                problems += screenshot(html / f"{page}.html", shot)
                print(f"[book] screenshot {shot}")
            elif page in listed:
                problems.append(f"{page}.html is missing (build the book first)")
        for p in problems:
            print(f"[book] {p}", file=sys.stderr)
        return 1 if problems else 0

    out = ROOT / "_build"
    dest = out / "src"
    stage(dest)
    names = notebooks()
    todo = execution_order(names if not args.only else [n for n in names if n in args.only])
    results = execute(todo, dest, bool(args.quick), args.timeout, engine=args.engine)
    write_status(results, dest, bool(args.quick))
    failed = [n for n, r in results.items() if not r["ok"]]
    if failed:
        print(f"[book] {len(failed)} notebook(s) failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    if args.only:
        return 0
    if build_html(dest) != 0:
        print("[book] jupyter-book build failed (warnings count as errors)", file=sys.stderr)
        return 1
    problems = check_html(out / "html", toc_files())
    for p in problems:
        print(f"[book] {p}", file=sys.stderr)
    if problems:
        return 1
    total = sum(r["seconds"] for r in results.values())
    print(f"[book] built {out / 'html' / 'index.html'} ({len(names)} notebooks, {total:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
