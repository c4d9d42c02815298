"""The lectures as a website: ``umirobot-edu book`` (umirobot_edu/course/book.py).

The book is built once for the whole file (every lecture executed, then
Jupyter Book 1), into pytest's temporary folder; the tests read the site and
the executed notebooks. The build's time (running the lectures, then Sphinx)
is recorded as the tests' ``timing:`` properties, which conftest.py prints at
the end of the run. Like every test file it runs whole on one pytest-xdist
worker (conftest.py's ``xdist_group``), so the book is built once per run.

Needs the ``[book]`` extra (``pip install "umirobot-edu[book]"``); on a
laptop without it the build's tests skip saying so, in CI they fail.
"""
from __future__ import annotations

import html
import importlib.util
import json
import re
import time
from html.parser import HTMLParser
from pathlib import Path

import pytest

from conftest import require_chromium, require_tool
from umirobot_edu import cli
from umirobot_edu.course import book, course_files

ROOT = Path(__file__).resolve().parents[1]
#: a GitHub repository for the Binder and Colab links (never fetched: the links are only written)
REPOSITORY = "https://github.com/example-course/umirobot-course"
#: the lectures that show a 3-D view (a Viewer's display); each must be a snapshot the page carries
VIEWER_PAGES = {"lectures/01_welcome_and_the_kit", "lectures/05_cad_for_grippers", "lectures/07_quaternions",
                "lectures/08_dh_forward_kinematics", "lectures/09_differential_kinematics",
                "lectures/13_teleoperation_challenge"}
#: the elements and attributes through which a page loads something (a plain <a href> is a link, not a load)
LOADING = {"script": ("src",), "link": ("href",), "img": ("src", "srcset"), "iframe": ("src",),
           "source": ("src", "srcset"), "video": ("src", "poster"), "audio": ("src",), "embed": ("src",),
           "object": ("data",), "track": ("src",), "input": ("src",)}


class _Loads(HTMLParser):
    """What a page loads (URLs), and the snapshot pages inside its ``<iframe srcdoc>``, parsed as well."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.loads: list[str] = []
        self.srcdocs: list[str] = []
        self.iframe_srcs: list[str] = []
        self._style = False
        self.styles: list[str] = []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        for name in LOADING.get(tag, ()):
            if attrs.get(name):
                self.loads += [u.strip().split(" ")[0] for u in attrs[name].split(",")] if name == "srcset" \
                    else [attrs[name]]
        if tag == "iframe":
            if attrs.get("srcdoc") is not None:
                self.srcdocs.append(attrs["srcdoc"])
            if attrs.get("src"):
                self.iframe_srcs.append(attrs["src"])
        if attrs.get("style"):
            self.styles.append(attrs["style"])
        self._style = tag == "style"

    def handle_data(self, data):
        if self._style:
            self.styles.append(data)

    def handle_endtag(self, tag):
        self._style = False


def _parse(text: str) -> _Loads:
    parser = _Loads()
    parser.feed(text)
    return parser


def _pages(out: Path) -> list[Path]:
    """The site's pages (the theme's templates under ``_static/`` are not pages)."""
    return sorted(p for p in out.rglob("*.html") if "_static" not in p.relative_to(out).parts)


def _text(fragment: str) -> str:
    """An HTML fragment's text, without tags and with single spaces (Pygments splits code into spans)."""
    return re.sub(r"\s+", " ", html.unescape(re.sub(r"<[^>]+>", "", fragment)))


def _outside(url: str) -> bool:
    """Whether loading ``url`` leaves the site (any scheme with a host, or protocol-relative)."""
    return bool(re.match(r"^\s*([a-z][a-z0-9+.-]*:)?//", url, re.I))


def _css_outside(css: str) -> list[str]:
    return [u for u in re.findall(r"""(?:url\(\s*['"]?|@import\s+['"])([^'")\s]+)""", css) if _outside(u)]


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The book, built once: ``(report, the site's folder, the staging folder with the executed notebooks)``."""
    missing = book.missing_tools()
    require_tool(not missing, f"Jupyter Book 1 and its tools ({', '.join(missing)})", book.INSTALL)
    where = tmp_path_factory.mktemp("book")
    started = time.perf_counter()
    report = book.build_book(where / "site", ROOT, repository=REPOSITORY, branch="main", staging=where / "src",
                             log=lambda line: None)
    report.wall_s = time.perf_counter() - started
    return report, where / "site", where / "src"


def test_the_build_time_is_recorded(site, record_property):
    report, out, _ = site
    record_property("timing: book, running the lectures (s)", round(report.total_execute_s, 1))
    record_property("timing: book, jupyter-book/Sphinx (s)", round(report.sphinx_s, 1))
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    record_property("timing: book, the site's size (MB)", round(size / 1e6, 1))
    record_property("timing: book, the whole build (s)", round(report.wall_s, 1))
    record_property("timing: book, lectures run twice (a cell timed out)", ", ".join(report.retried) or "none")
    slowest = max(report.execute_s, key=report.execute_s.get)
    record_property("timing: book, slowest lecture", f"{slowest} {report.execute_s[slowest]:.1f} s")
    assert set(report.execute_s) == set(book.lecture_pages(ROOT)) and report.sphinx_s > 0


def test_the_toc_lists_every_lecture_and_the_index(tmp_path):
    require_tool(importlib.util.find_spec("yaml") is not None, "pyyaml (the [book] extra)", book.INSTALL)
    import yaml

    toc = yaml.safe_load((ROOT / book.BOOK_DIR / book.TOC).read_text())
    pages = book.toc_pages(toc)
    weekly = [p for p in pages if re.fullmatch(r"lectures/\d\d_\w+", p)]
    on_demand = [p for p in pages if p.startswith(f"lectures/{course_files.ON_DEMAND_DIR}/")]
    assert pages[0] == "index" and len(weekly) == course_files.N_LECTURES and len(on_demand) >= 2
    assert sorted(pages[1:]) == sorted(book.lecture_pages(ROOT))
    book.check_toc(toc, ROOT)  # the command's own check passes
    # ... and refuses a toc that leaves a lecture out, names one that is not there, or another landing page
    lacking = {**toc, "parts": [{**toc["parts"][0], "chapters": toc["parts"][0]["chapters"][1:]}, *toc["parts"][1:]]}
    with pytest.raises(book.BookError, match="leaves out .*01_welcome_and_the_kit"):
        book.check_toc(lacking, ROOT)
    extra = {**toc, "parts": [*toc["parts"], {"caption": "x", "chapters": [{"file": "lectures/99_nothing"}]}]}
    with pytest.raises(book.BookError, match="99_nothing"):
        book.check_toc(extra, ROOT)
    with pytest.raises(book.BookError, match="landing page"):
        book.check_toc({**toc, "root": "lectures/01_welcome_and_the_kit"}, ROOT)


def test_without_jupyter_book_the_command_says_what_to_install(monkeypatch, tmp_path, capsys):
    real = book.importlib.util.find_spec
    monkeypatch.setattr(book.importlib.util, "find_spec",
                        lambda name, *a: None if name == "jupyter_book" else real(name, *a))
    assert cli.main(["book", "--out", str(tmp_path / "site")]) == 2
    err = capsys.readouterr().err
    assert "jupyter-book" in err and book.INSTALL in err and "Traceback" not in err
    assert not (tmp_path / "site").exists()
    assert cli.main(["book"]) == 2  # with no --out either: what to install comes first
    assert book.INSTALL in capsys.readouterr().err


def test_a_lecture_that_fails_stops_the_build_naming_its_cell(tmp_path):
    require_tool(not book.missing_tools(), "Jupyter Book 1 and its tools", book.INSTALL)
    import nbformat

    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell("# Lecture 99"), nbformat.v4.new_code_cell("x = 1"),
                nbformat.v4.new_code_cell("raise ValueError('the arm is not there')")]
    note = nbformat.v4.new_markdown_cell(book.live_note("lectures/99_broken"))
    note.id = book.LIVE_NOTE_ID
    nb.cells.insert(1, note)  # as stage_sources does: the error still names the lecture's own cell number
    nbformat.write(nb, str(tmp_path / "99_broken.ipynb"))
    with pytest.raises(book.BookError, match=r"99_broken\.ipynb: cell 2 .*ValueError: the arm is not there"):
        book.execute_notebook(tmp_path / "99_broken.ipynb", timeout=60)


def test_a_cell_that_runs_too_long_is_a_timeout_the_build_retries(tmp_path):
    require_tool(not book.missing_tools(), "Jupyter Book 1 and its tools", book.INSTALL)
    import nbformat

    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell("import time\ntime.sleep(60)")]
    nbformat.write(nb, str(tmp_path / "98_slow.ipynb"))
    with pytest.raises(book.CellTimeout, match=r"98_slow\.ipynb: cell 0 .*CellTimeoutError"):
        book.execute_notebook(tmp_path / "98_slow.ipynb", timeout=2)
    assert nbformat.read(str(tmp_path / "98_slow.ipynb"), as_version=4).cells[0].outputs == []  # as staged


def test_every_lecture_has_a_page_linked_from_the_index(site):
    report, out, _ = site
    lectures = book.lecture_pages(ROOT)
    assert len([p for p in lectures if re.fullmatch(r"lectures/\d\d_\w+", p)]) == course_files.N_LECTURES
    assert any(p.startswith("lectures/on_demand/") for p in lectures)
    index = (out / "index.html").read_text(encoding="utf-8")
    for page in lectures:
        assert (out / f"{page}.html").is_file(), page
        assert f'href="{page}.html"' in index, f"the course index does not link {page}"
    # the index's other links (the assignments, in the student's workspace) are not links to missing pages
    hrefs = re.findall(r'<a[^>]+href="([^"#]+)', index)
    for href in hrefs:
        if not _outside(href) and not href.startswith("mailto:"):
            assert (out / href).exists(), f"the index links {href}, which the site does not have"
    assert "assignments/" not in " ".join(hrefs) and "(in your workspace)" in index


#: a URL of the build machine, as a page would load or link it (lecture 13's prose and `share --help` may
#: name 127.0.0.1 for the RFC 2217 tunnel: text, not a reference)
BUILD_MACHINE = re.compile(r"(?:https?|wss?)://(?:127\.0\.0\.1|localhost|\[::1\])|^\s*//(?:127\.0\.0\.1|localhost)", re.I)
HOSTS = re.compile(r"127\.0\.0\.1|localhost", re.I)


class _Attributes(HTMLParser):
    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.values: list[tuple[str, str, str]] = []

    def handle_starttag(self, tag, attrs):
        self.values += [(tag, name, value) for name, value in attrs if value]


def test_no_page_references_the_build_machine(site):
    _, out, _ = site
    pages = _pages(out)
    assert len(pages) > len(book.lecture_pages(ROOT))
    for page in pages:
        rel = page.relative_to(out).as_posix()
        text = page.read_text(encoding="utf-8")
        assert not BUILD_MACHINE.search(text) and not BUILD_MACHINE.search(html.unescape(text)), rel
        docs = [text] + _parse(text).srcdocs
        for doc in docs:  # no attribute (a src, an href, a snapshot's own) names the build machine at all
            parser = _Attributes()
            parser.feed(doc)
            named = [(t, n) for t, n, v in parser.values if n != "srcdoc" and HOSTS.search(v)]
            assert not named, f"{rel}: {named} name the build machine"


def test_no_page_loads_anything_from_outside_the_site(site):
    _, out, _ = site
    for page in _pages(out):
        rel = page.relative_to(out).as_posix()
        parsed = _parse(page.read_text(encoding="utf-8"))
        docs = [parsed] + [_parse(doc) for doc in parsed.srcdocs]  # a snapshot's own page too
        for doc in docs:
            outside = [u for u in doc.loads if _outside(u)] + [u for s in doc.styles for u in _css_outside(s)]
            assert not outside, f"{rel} loads {outside} from outside the site"
        for url in parsed.loads:  # and what it loads from inside is there
            if not _outside(url) and not url.startswith(("data:", "#")):
                target = (page.parent / url.split("?")[0].split("#")[0]).resolve()
                assert target.is_file(), f"{rel} loads {url}, which is not in the site"
    for sheet in out.rglob("*.css"):
        assert not _css_outside(sheet.read_text(encoding="utf-8", errors="replace")), sheet.relative_to(out)
    # the maths is rendered by the site's own MathJax
    lecture = (out / "lectures" / "08_dh_forward_kinematics.html").read_text(encoding="utf-8")
    assert 'src="../_static/mathjax/tex-chtml.js' in lecture
    assert (out / "_static" / "mathjax" / "output" / "chtml" / "fonts" / "woff-v2").is_dir()


def test_every_lecture_page_says_how_to_open_it_live(site):
    _, out, _ = site
    for page in book.lecture_pages(ROOT):
        text = (out / f"{page}.html").read_text(encoding="utf-8")
        found = re.search(rf'<div class="[^"]*\b{book.LIVE_NOTE_CLASS}\b[^"]*">(.*?)</div>', text, re.S)
        assert found, f"{page} has no live note"
        note = found.group(1)
        words = _text(note)
        assert "Open this lecture live" in words and "./course" in words and "py course.py" in words, (page, words)
        assert f"{page}.ipynb" in words, page
        for url in book.launch_links(REPOSITORY, "main", page).values():
            assert html.escape(url) in note, (page, url)


def test_no_executed_lecture_shows_a_display_handle(site):
    _, out, staging = site
    for page in book.lecture_pages(ROOT):
        nb = json.loads((staging / f"{page}.ipynb").read_text(encoding="utf-8"))
        outputs = [o for c in nb["cells"] if c["cell_type"] == "code" for o in c["outputs"]]
        assert outputs, f"{page} was not executed"
        assert "DisplayHandle" not in json.dumps(outputs), f"{page}: an output shows a DisplayHandle"
        assert "DisplayHandle" not in (out / f"{page}.html").read_text(encoding="utf-8"), page


def test_each_3d_view_is_a_snapshot_the_page_carries(site):
    _, out, staging = site
    with_views = set()
    for page in book.lecture_pages(ROOT):
        parsed = _parse((out / f"{page}.html").read_text(encoding="utf-8"))
        assert not parsed.iframe_srcs, f"{page} embeds {parsed.iframe_srcs}: a live server, gone after the build"
        snapshots = [doc for doc in parsed.srcdocs if "umirobot" in doc or "meshcat" in doc.lower()]
        if snapshots:
            with_views.add(page)
            for doc in snapshots:  # the whole viewer is inside: its scripts inlined, nothing fetched
                assert "<script" in doc and len(doc) > 100_000, page
    assert with_views == VIEWER_PAGES


def test_a_snapshot_draws_in_a_browser_with_no_request_leaving_the_site(site):
    """One page in Chromium from its files: the snapshot's canvas is drawn, every request stays in the site."""
    from test_lab_e2e import CHROMIUM_ARGS

    chromium, sync_playwright = require_chromium()
    _, out, _ = site
    page_file = out / "lectures" / "08_dh_forward_kinematics.html"
    requests: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page()
            page.on("request", lambda r: requests.append(r.url))
            page.goto(page_file.as_uri(), wait_until="load", timeout=60_000)
            frame = next(f for f in page.frames if f != page.main_frame)
            frame.wait_for_selector("canvas", timeout=30_000)
            size = frame.evaluate("() => { const c = document.querySelector('canvas'); return [c.width, c.height]; }")
            typeset = page.evaluate("() => document.querySelectorAll('mjx-container').length")
        finally:
            browser.close()
    leaving = [u for u in requests if not u.startswith(("file://", "data:", "blob:", "about:"))]
    assert not leaving, f"the page asked for {leaving}"
    assert size[0] > 0 and size[1] > 0
    assert typeset > 0, "MathJax typeset nothing"
