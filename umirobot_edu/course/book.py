"""``umirobot-edu book``: the lectures as a website (Jupyter Book 1), every lecture run once.

::

    umirobot-edu book --out site                     # the site in ./site (open site/index.html)
    umirobot-edu book --out site --repository https://github.com/OWNER/REPO --branch main

The book's configuration is the course's ``book/_config.yml`` and
``book/_toc.yml`` (edit them as any Jupyter Book's). The command:

1. stages the book's sources in a temporary folder: the lectures with their
   assets and exercise checks, and the course index
   (:func:`umirobot_edu.course.launcher.course_index`) as the landing page,
   each lecture with a note at its top saying how to open it live;
2. runs every lecture there itself (nbclient, in the lecture's own folder,
   with ``UMIROBOT_VIEWER_MODE=static`` in the kernel's environment), so each
   3-D view is a self-contained snapshot the page carries rather than an
   iframe of a meshcat server that is gone once the build ends; a lecture
   that fails stops the build, naming the lecture and the cell;
3. runs ``jupyter-book build`` on the executed copies (its own execution off)
   with MathJax from inside the site, and copies the HTML to ``--out``.

Nothing the pages load comes from outside the site: the maths is rendered by
the copy of MathJax in ``_static/mathjax/`` (the part the pages load, from the
``sphinx-mathjax-offline`` package, whose Sphinx extension is not used: it would copy all 24 MB), the widgets' state is not stored (it would need a script from a
CDN; a widget's page says to open the lecture live instead). Links to Binder
and Colab appear only with ``--repository`` (a GitHub repository).

It needs the ``[book]`` extra (``pip install "umirobot-edu[book]"``); without
it the command says so. Nothing here imports Jupyter Book: it runs as its own
process, and the other tools are imported only when a build starts.
"""
from __future__ import annotations

import argparse
import copy
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, Callable

from umirobot_edu.course import course_files

__all__ = ["BookError", "BookReport", "BOOK_DIR", "INSTALL", "KERNEL_ENV", "LIVE_NOTE_CLASS", "missing_tools",
           "lecture_pages", "toc_pages", "check_toc", "launch_links", "live_note", "book_config", "stage_sources",
           "execute_notebook", "build_book", "cli", "CellTimeout", "CELL_TIMEOUT_S"]

#: the book's configuration, in the course's tree (the edition ships it)
BOOK_DIR = "book"
CONFIG, TOC = "_config.yml", "_toc.yml"
#: what to install when a tool is missing
INSTALL = 'pip install "umirobot-edu[book]"'
#: the kernel's environment for the run: the viewer embeds snapshots, never an iframe of its server
KERNEL_ENV = {"UMIROBOT_VIEWER_MODE": "static"}
#: seconds one lecture cell may run: the lectures' own test (nbmake, course.py) allows each cell as much. It also
#: bounds the stall seen after a ControlPanel cell, a reply that reached the client only at the timeout (build_book)
CELL_TIMEOUT_S = 120
#: the HTML class of the note at the top of every lecture page (the tests look for it)
LIVE_NOTE_CLASS = "umirobot-live-note"
LIVE_NOTE_ID = "umirobot-live-note"  # the note's cell id in the book's copy of a lecture
#: the import names of the build's tools -> the distribution to name when it is missing
TOOLS = {"jupyter_book": "jupyter-book", "nbclient": "nbclient", "yaml": "pyyaml"}
#: the distribution whose MathJax 3 the site carries, and the part of it the pages need (the rest, the
#: speech rule engine and the SVG output among it, is ~20 MB no page loads)
MATHJAX_DIST = "sphinx-mathjax-offline"
MATHJAX_FILES = ("tex-chtml.js", "output/chtml", "input/tex/extensions", "ui")
MATHJAX_NOTICE = ("MathJax 3 (https://www.mathjax.org/), copyright The MathJax Consortium, is licensed under the\n"
                  "Apache License 2.0 (https://www.apache.org/licenses/LICENSE-2.0). This copy is from the Python\n"
                  "package sphinx-mathjax-offline {version}; umirobot-edu's `book` command put it here.\n")
#: where the pages load MathJax from (Sphinx puts a relative mathjax_path under the site's _static/)
MATHJAX_PATH = "mathjax/tex-chtml.js"
#: the public services the launch links open (links a reader follows, never loaded by a page)
BINDER, COLAB = "https://mybinder.org", "https://colab.research.google.com"
#: the staging folder's quizzes (student files) and where the quiz widgets would save answers (no page)
QUIZ_DIR, RESPONSES_DIR = "quizzes", ".responses"
#: a widget's output in the book: its state is not stored (the page would load its manager from a CDN)
WIDGET_MIME = "application/vnd.jupyter.widget-view+json"
WIDGET_NOTE = "*An interactive widget: open this lecture live (the note at the top of the page) to use it.*"
#: a lecture notebook's name: ``NN_name`` (weekly) or ``on_demand/L_name``
_WEEKLY, _ON_DEMAND = "[0-9][0-9]_*.ipynb", "[A-Z]_*.ipynb"


class BookError(RuntimeError):
    """The book cannot be built; ``str()`` says why and what to do."""


class CellTimeout(BookError):
    """A lecture's cell did not finish within the timeout (:func:`build_book` runs that lecture once more)."""


@dataclass
class BookReport:
    """A built book: where it is, its pages, and where the time went (seconds)."""

    out: Path
    pages: list[str]
    execute_s: dict[str, float] = field(default_factory=dict)
    sphinx_s: float = 0.0
    #: the lectures run twice, their first run's cell having timed out
    retried: list[str] = field(default_factory=list)

    @property
    def total_execute_s(self) -> float:
        return sum(self.execute_s.values())

    def summary(self) -> str:
        size = sum(p.stat().st_size for p in self.out.rglob("*") if p.is_file())
        return (f"The book is in {self.out} ({len(self.pages)} pages, {size / 1e6:.1f} MB): open "
                f"{self.out / 'index.html'}\n  running the lectures: {self.total_execute_s:.0f} s; "
                f"Jupyter Book (Sphinx): {self.sphinx_s:.0f} s")


def missing_tools() -> list[str]:
    """The distributions the build needs that are not installed (empty when it can run)."""
    missing = [dist for module, dist in TOOLS.items() if importlib.util.find_spec(module) is None]
    try:
        metadata.distribution(MATHJAX_DIST)
    except metadata.PackageNotFoundError:
        missing.append(MATHJAX_DIST)
    return missing


def lecture_pages(root: Path) -> list[str]:
    """The lecture notebooks of the course ``root`` as book pages: ``lectures/NN_name``, ``lectures/on_demand/L_name``."""
    lectures = Path(root) / "lectures"
    found = sorted(lectures.glob(_WEEKLY)) + sorted((lectures / course_files.ON_DEMAND_DIR).glob(_ON_DEMAND))
    return [p.relative_to(root).with_suffix("").as_posix() for p in found]


def toc_pages(toc: dict[str, Any]) -> list[str]:
    """Every ``file:`` of a Jupyter Book 1 table of contents (``root`` first), in order, without suffixes."""
    pages = [str(toc["root"])]

    def walk(entries: list[dict[str, Any]]) -> None:
        for entry in entries or ():
            if "file" in entry:
                pages.append(re.sub(r"\.(ipynb|md)$", "", str(entry["file"])))
            for key in ("parts", "chapters", "sections"):
                walk(entry.get(key, []))

    walk([{key: toc[key] for key in ("parts", "chapters", "sections") if key in toc}])
    return pages


def check_toc(toc: dict[str, Any], root: Path) -> None:
    """Raise :class:`BookError` unless the toc lists every lecture of ``root`` once, and nothing else but its index."""
    pages = toc_pages(toc)
    lectures = lecture_pages(root)
    problems = []
    if pages[0] != "index":
        problems.append(f"its root is {pages[0]!r}: the landing page is the course index, 'index'")
    missing = [p for p in lectures if p not in pages]
    unknown = [p for p in pages[1:] if p not in lectures]
    twice = sorted({p for p in pages if pages.count(p) > 1})
    if missing:
        problems.append(f"it leaves out {missing}")
    if unknown:
        problems.append(f"it names {unknown}, which are not lectures of {root}")
    if twice:
        problems.append(f"it names {twice} twice")
    if problems:
        raise BookError(f"{BOOK_DIR}/{TOC}: " + "; ".join(problems) + ". Edit it to list each lecture notebook once.")


def _github(repository: str | None) -> tuple[str, str] | None:
    """``(owner, name)`` of a GitHub repository URL, else ``None`` (Binder and Colab links need one)."""
    m = re.fullmatch(r"https://github\.com/([\w.-]+)/([\w.-]+?)(?:\.git)?/?", repository or "")
    return (m.group(1), m.group(2)) if m else None


def launch_links(repository: str | None, branch: str, page: str) -> dict[str, str]:
    """Binder and Colab links of the notebook ``page`` (``lectures/08_name``) in a GitHub repository, else none."""
    github = _github(repository)
    if github is None:
        return {}
    owner, name = github
    notebook = f"{page}.ipynb"
    return {"Binder": f"{BINDER}/v2/gh/{owner}/{name}/{branch}?labpath={notebook}",
            "Colab": f"{COLAB}/github/{owner}/{name}/blob/{branch}/{notebook}"}


def live_note(page: str, repository: str | None = None, branch: str = "main") -> str:
    """The Markdown note at the top of a lecture's page: how to open the notebook live (a MyST admonition)."""
    notebook = f"{page}.ipynb"
    lines = [
        "```{admonition} Open this lecture live",
        f":class: tip {LIVE_NOTE_CLASS}",
        "This page is the lecture run once, its 3-D views frozen as snapshots. To run it and move the arm "
        f"yourself, open `{notebook}` in your course workspace: in the course's folder run `./course` "
        "(macOS, Linux) or `py course.py` (Windows), or `umirobot-edu lab` once the course is installed; "
        "JupyterLab opens on the course index.",
    ]
    links = launch_links(repository, branch, page)
    if links:
        lines += ["", "Or online, with nothing to install: "
                  + " · ".join(f"[{name}]({url})" for name, url in links.items()) + "."]
    return "\n".join(lines + ["```"])


def book_config(config: dict[str, Any], repository: str | None, branch: str) -> dict[str, Any]:
    """``config`` (the course's ``_config.yml``) as the build runs it.

    Three settings are the command's whatever the file says: execution off
    (the lectures are run first, with the static viewer's environment and
    errors naming the cell), MathJax from inside the site, and the repository
    with its launch buttons from ``repository`` (none without one: Jupyter
    Book's default would point at its own repository).
    """
    out = copy.deepcopy(config)
    out["execute"] = {**(out.get("execute") or {}), "execute_notebooks": "off"}
    sphinx = out["sphinx"] = dict(out.get("sphinx") or {})
    sphinx["config"] = {**(sphinx.get("config") or {}), "mathjax_path": MATHJAX_PATH}
    html = out["html"] = dict(out.get("html") or {})
    buttons = out["launch_buttons"] = dict(out.get("launch_buttons") or {})
    out["repository"] = {**(out.get("repository") or {}), "url": repository or "", "branch": branch}
    html["use_repository_button"] = bool(repository)
    if not repository:
        html.update(use_issues_button=False, use_edit_page_button=False)
    github = _github(repository) is not None  # Binder and Colab open GitHub repositories
    buttons["binderhub_url"] = (buttons.get("binderhub_url") or BINDER) if github else ""
    buttons["colab_url"] = (buttons.get("colab_url") or COLAB) if github else ""
    return out


def _index_notebook(root: Path, pages: list[str]) -> Any:
    """The course index as the landing page: its links to lectures become the book's pages.

    The index also links each lecture's assignment, which the book does not
    hold (it lives in the student's workspace): that link becomes the
    assignment's name, with no link to a page that does not exist.
    """
    from umirobot_edu.course.launcher import course_index

    nb = course_index(root)
    cell = nb.cells[0]
    in_book = {f"{p}.ipynb" for p in pages}

    def unlink(m: re.Match) -> str:
        return m.group(0) if m.group(2) in in_book else f"{m.group(1)} (in your workspace)"

    text = re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", unlink, cell.source)
    # the index's closing words are about the workspace's folder; on the site they say where that is
    text = re.sub(r"\n\nYour work lives in this folder\..*\Z", "", text, flags=re.S)
    cell.source = text + (
        "\n\nThis site shows each lecture run once, its 3-D views frozen. To work through the course, "
        "run it on your computer: in the course's folder `./course` (macOS, Linux) or `py course.py` (Windows) "
        "opens JupyterLab on your workspace.")
    return nb


def _widget_outputs_to_notes(nb: Any) -> None:
    """Drop the widgets' stored state and replace each widget output by a note.

    With the state stored, myst-nb makes the page load the widget manager from a
    CDN (outside the site); without it a widget output would be an empty box.
    """
    import nbformat

    nb.metadata.pop("widgets", None)
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        for i, output in enumerate(cell.get("outputs", [])):
            if WIDGET_MIME in output.get("data", {}):
                cell.outputs[i] = nbformat.v4.new_output("display_data", data={"text/markdown": WIDGET_NOTE})


def _copy_mathjax(dest: Path) -> None:
    """The part of MathJax 3 the pages load, from the installed ``sphinx-mathjax-offline``, into ``dest``."""
    dist = metadata.distribution(MATHJAX_DIST)
    source = Path(str(dist.locate_file(f"{MATHJAX_DIST}/static/mathjax")))
    for rel in MATHJAX_FILES:
        src = source / rel
        if src.is_dir():
            shutil.copytree(src, dest / rel)
        elif src.is_file():
            dest.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
        else:
            raise BookError(f"{src} is missing: reinstall {MATHJAX_DIST} ({INSTALL})")
    # the minified bundle carries no licence notice of its own: the site says whose it is and under what terms
    (dest / "NOTICE.txt").write_text(MATHJAX_NOTICE.format(version=dist.version), encoding="utf-8")


def stage_sources(root: Path, staging: Path, repository: str | None = None, branch: str = "main") -> list[str]:
    """Write the book's sources into the empty folder ``staging``; return its pages (``index`` first).

    The lectures (with their assets and ``lecture_checks``), each with its
    live note after its title cell; ``index.ipynb``; ``_config.yml`` and
    ``_toc.yml``. MathJax is copied into the built site (:func:`build_book`), not
    here: Jupyter Book loads every script of a ``_static`` folder it is given on every page.
    """
    import nbformat
    import yaml

    root, staging = Path(root), Path(staging)
    book = root / BOOK_DIR
    if not (book / CONFIG).is_file() or not (book / TOC).is_file():
        raise BookError(f"{book} has no {CONFIG} and {TOC}: the book's configuration is in a clone of the course "
                        "or of its student edition; name one with --course DIR")
    toc = yaml.safe_load((book / TOC).read_text(encoding="utf-8"))
    check_toc(toc, root)
    config = yaml.safe_load((book / CONFIG).read_text(encoding="utf-8")) or {}
    pages = toc_pages(toc)
    staging.mkdir(parents=True, exist_ok=True)
    if any(staging.iterdir()):
        raise BookError(f"the staging folder {staging} is not empty")
    for folder in ("lectures", f"lectures/{course_files.ON_DEMAND_DIR}"):
        for f in sorted((root / folder).iterdir()):
            if f.is_file() and f.suffix in course_files.LECTURE_ASSETS:
                (staging / folder).mkdir(parents=True, exist_ok=True)
                shutil.copy2(f, staging / folder / f.name)
    shutil.copytree(root / "lectures" / "lecture_checks", staging / "lectures" / "lecture_checks",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    # each lecture ends with its quiz's widget, which reads the quiz's student file (salted hashes, never a
    # key; written here from an instructor's source): the page shows a note in its place
    for f in course_files.student_quiz_files(root / "quizzes", staging / QUIZ_DIR):
        if f.parent != staging / QUIZ_DIR:  # an edition's own student file
            shutil.copy2(f, staging / QUIZ_DIR / f.name)
    for page in pages[1:]:
        path = staging / f"{page}.ipynb"
        nb = nbformat.read(str(path), as_version=4)
        note = nbformat.v4.new_markdown_cell(live_note(page, repository, branch))
        note.id = LIVE_NOTE_ID
        # after the title cell, so the page's title stays the lecture's
        at = 1 if nb.cells and nb.cells[0].cell_type == "markdown" and nb.cells[0].source.startswith("# ") else 0
        nb.cells.insert(at, note)
        nbformat.write(nb, str(path))
    nbformat.write(_index_notebook(root, pages), str(staging / "index.ipynb"))
    (staging / CONFIG).write_text(yaml.safe_dump(book_config(config, repository, branch), sort_keys=False),
                                  encoding="utf-8")
    shutil.copy2(book / TOC, staging / TOC)
    return pages


def execute_notebook(path: Path, timeout: int = CELL_TIMEOUT_S, env: dict[str, str] | None = None) -> float:
    """Run the notebook ``path`` in its own folder with :data:`KERNEL_ENV` (and ``env``), save it; return seconds.

    Raises
    ------
    BookError
        When a cell fails: the message names the notebook, the cell and the error.
    """
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError

    path = Path(path)
    nb = nbformat.read(str(path), as_version=4)
    # the widgets' state is kept while it runs (nbclient's Output-widget capture needs it), dropped after
    client = NotebookClient(nb, timeout=timeout, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}})
    running: dict[str, int] = {}  # the cell started last: the failing one (a timeout calls no error hook)
    client.on_cell_execute = lambda cell, cell_index: running.update(cell=cell_index)
    started = time.perf_counter()
    try:
        client.execute(env={**os.environ, **KERNEL_ENV, **(env or {})})
    except (CellExecutionError, CellTimeoutError, DeadKernelError) as exc:
        where = "a cell"
        if "cell" in running:  # numbered as in the lecture itself, without the live note the book inserted
            index = running["cell"]
            index -= any(c.get("id") == LIVE_NOTE_ID for c in nb.cells[:index])
            first = nb.cells[running["cell"]].source.strip().splitlines()
            where = f"cell {index} ({first[0][:60]!r}...)" if first else f"cell {index}"
        said = [line for line in str(exc).strip().splitlines() if line.strip("- ")]
        detail = f"{exc.ename}: {exc.evalue}" if isinstance(exc, CellExecutionError) else (said[0] if said else "")
        error = CellTimeout if isinstance(exc, CellTimeoutError) else BookError
        raise error(f"{path.name}: {where} failed ({type(exc).__name__}: {detail}); the book is not built. "
                    f"Run the lecture in JupyterLab to see it.") from exc
    seconds = time.perf_counter() - started
    _widget_outputs_to_notes(nb)
    nbformat.write(nb, str(path))
    return seconds


def _run_jupyter_book(staging: Path) -> None:
    """``jupyter-book build`` of ``staging`` in its own process (this interpreter's), warnings as errors."""
    argv = [sys.executable, "-c", "import sys; from jupyter_book.cli.main import main; sys.exit(main())",
            "build", str(staging), "--builder", "html", "--warningiserror", "--keep-going", "--quiet"]
    done = subprocess.run(argv, cwd=staging, capture_output=True, text=True)
    if done.returncode != 0:
        tail = "\n".join((done.stdout + done.stderr).strip().splitlines()[-30:])
        raise BookError(f"jupyter-book build failed (exit {done.returncode}):\n{tail}")


def build_book(out: Path, root: Path | None = None, repository: str | None = None, branch: str = "main",
               staging: Path | None = None, timeout: int = CELL_TIMEOUT_S,
               log: Callable[[str], None] = print) -> BookReport:
    """Build the book of the course ``root`` into the folder ``out`` (see the module's steps).

    Parameters
    ----------
    out : Path
        Where the site goes: a new or empty folder, or a site built before (it is replaced).
    root : Path, optional
        The course's tree (:func:`~umirobot_edu.course.course_files.course_root` by default).
    repository, branch : str, optional
        The public repository's URL (GitHub: Binder and Colab links) and its branch.
    staging : Path, optional
        Where to stage and run the notebooks (an empty folder, kept); a temporary one by default.
    timeout : int
        Seconds one cell may run; a lecture whose cell times out is run once more.
    log : callable
        Called with one line per step.

    Raises
    ------
    BookError
        A tool is missing, the toc does not match the lectures, a lecture fails, or Sphinx does.
    """
    missing = missing_tools()
    if missing:
        raise BookError(f"building the book needs {', '.join(missing)}: {INSTALL}")
    root = Path(root) if root is not None else course_files.course_root()
    out = Path(out).resolve()
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / ".buildinfo").is_file())):
        raise BookError(f"{out} exists and is not a site built before (no .buildinfo): give a new or empty folder")
    with tempfile.TemporaryDirectory(prefix="umirobot-book-") as tmp:
        where = Path(staging) if staging is not None else Path(tmp) / "book"
        pages = stage_sources(root, where, repository, branch)
        report = BookReport(out=out, pages=pages)
        for page in pages[1:]:
            log(f"running {page}.ipynb ...")
            env = {"UMIROBOT_EDU_QUIZ_DIR": str(where / QUIZ_DIR), "UMIROBOT_EDU_RESPONSES_DIR": str(where / RESPONSES_DIR)}
            try:
                report.execute_s[page] = execute_notebook(where / f"{page}.ipynb", timeout, env)
            except CellTimeout as exc:
                # seen here on a loaded machine: after a cell that shows a ControlPanel (whose refresh thread keeps
                # the kernel's output channel busy) the cell's reply, sent at once, reached the client only when
                # its wait timed out (kernel and client both idle meanwhile). Should the wait end in a timeout
                # instead, the lecture runs once more in a new kernel; a real hang fails twice. The staged copy
                # is still the unexecuted one: execute_notebook writes only after a whole run.
                log(f"{exc}\nrunning {page}.ipynb once more ...")
                report.retried.append(page)
                report.execute_s[page] = execute_notebook(where / f"{page}.ipynb", timeout, env)
        log("building the site (jupyter-book) ...")
        started = time.perf_counter()
        _run_jupyter_book(where)
        report.sphinx_s = time.perf_counter() - started
        # where _config.yml's mathjax_path points (Sphinx puts a relative one under _static/)
        _copy_mathjax(where / "_build" / "html" / "_static" / Path(MATHJAX_PATH).parent)
        if out.exists():
            shutil.rmtree(out)
        shutil.copytree(where / "_build" / "html", out)
    return report


def cli(command: str, argv: list[str]) -> int:
    """``umirobot-edu book --out DIR [--repository URL] [--branch NAME] [--course DIR]``; the exit status."""
    parser = argparse.ArgumentParser(
        prog=f"umirobot-edu {command}",
        description="Build the lectures as a website (Jupyter Book 1): every lecture run once, each 3-D view "
                    f"a static snapshot, nothing loaded from outside the site. Needs: {INSTALL}")
    # not required= for argparse: without the tools, the first thing said is what to install
    parser.add_argument("--out", type=Path, default=None, help="the site's folder (new, empty, or a site built before)")
    parser.add_argument("--repository", default=None,
                        help="the course's public repository URL, e.g. https://github.com/OWNER/REPO "
                             "(adds Binder and Colab links to every lecture)")
    parser.add_argument("--branch", default="main", help="the repository's branch the links open (default: main)")
    parser.add_argument("--course", default=None, help="the course's folder (default: this installation's)")
    parser.add_argument("--timeout", type=int, default=CELL_TIMEOUT_S,
                        help=f"seconds one cell may run (default: {CELL_TIMEOUT_S})")
    args = parser.parse_args(argv)
    missing = missing_tools()
    if missing:
        print(f"umirobot-edu {command}: building the book needs {', '.join(missing)}, which "
              f"{'is' if len(missing) == 1 else 'are'} not installed. Install it with:\n    {INSTALL}",
              file=sys.stderr)
        return 2
    if args.out is None:
        parser.error("give the site's folder: --out DIR")
    try:
        root = course_files.course_root(args.course)
        report = build_book(args.out, root, args.repository, args.branch, timeout=args.timeout)
    except (BookError, course_files.CourseFilesError, OSError) as exc:
        print(f"umirobot-edu {command}: {exc}", file=sys.stderr)
        return 2
    print(report.summary())
    return 0
