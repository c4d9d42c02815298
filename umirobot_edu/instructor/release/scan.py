"""What must never reach students, read from the instructor's sources, and a scan for it.

:func:`instructor_secrets` collects, straight from the instructor tree (not
from what the release machinery produced, so a bug there cannot hide itself):

* every line of every solution region (``### BEGIN SOLUTION`` ... ``### END
  SOLUTION``) and of every ``instructor-only`` cell of each assignment notebook;
* every line of every hidden test file (``tests_hidden.py``);
* every line of every quiz explanation and every correct choice as written in
  the quiz source (``- [x] text``);
* the raw bytes of those secret files (notebook, hidden tests, manifest, quiz
  source), as git blob ids, so not even a copy under another name passes.

A line counts only when it is long enough to mean something
(:data:`MIN_CHARS`) and does not also appear in what the course publishes
anyway: the library, the lectures, the shipped tests and the assignment
notebook outside its solution regions (``import numpy as np`` is no secret).

:func:`scan` looks for those lines (whitespace-normalised, line by line; in a
notebook or JSON file, line by line of every string in it) and for the files
the edition must not hold (hidden tests, manifests, grading bundles,
autograder zips, quiz sources) in any set of files: the staging folder before
a release commits it, and every blob of the edition's whole history.
"""
from __future__ import annotations

import hashlib
import json
import re
import subprocess
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

BEGIN, END = "### BEGIN SOLUTION", "### END SOLUTION"
#: shorter lines (``return x``, ``)``) say nothing about an answer and appear everywhere
MIN_CHARS = 16
#: what the course publishes anyway (as the edition copies it): a secret line found there is no secret
PUBLIC_GLOBS = ("umirobot_edu/**/*.py", "lectures/*.ipynb", "lectures/lecture_checks/*.py",
                "firmware/*/*.*", "firmware/*.md", "docs/*.md")


@dataclass(frozen=True)
class Leak:
    """One secret found: where (``path``, a blob's path in the edition) and what (``what``)."""

    path: str
    what: str

    def __str__(self) -> str:
        return f"{self.path}: {self.what}"


@dataclass
class Secrets:
    """Secret lines (normalised line -> where it comes from) and secret files' git blob ids."""

    lines: dict[str, str] = field(default_factory=dict)
    blob_ids: dict[str, str] = field(default_factory=dict)


def normalise(line: str) -> str:
    return " ".join(line.split())


def blob_id(data: bytes) -> str:
    """The git object id of a blob with this content (what ``git hash-object`` prints)."""
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()


def _cells(path: Path) -> list[dict]:
    return json.loads(path.read_text(encoding="utf-8")).get("cells", [])


def _source(cell: dict) -> str:
    src = cell.get("source", "")
    return "".join(src) if isinstance(src, list) else src


def _split_notebook(path: Path) -> tuple[list[str], list[str]]:
    """(secret lines, public lines) of an instructor notebook, read with a parser of its own."""
    secret, public = [], []
    for cell in _cells(path):
        if "instructor-only" in cell.get("metadata", {}).get("tags", []):
            secret += _source(cell).splitlines()
            continue
        inside = False
        for line in _source(cell).splitlines():
            if line.strip() == BEGIN:
                inside = True
            elif line.strip() == END:
                inside = False
            else:
                (secret if inside else public).append(line)
    return secret, public


def _quiz_secrets(path: Path) -> list[str]:
    """The explanation lines (``> ...``) and the correct choices (``- [x] ...``) of a quiz source."""
    lines = path.read_text(encoding="utf-8").splitlines()
    return [l[1:] for l in lines if l.startswith(">")] + [l for l in lines if l.lstrip().startswith("- [x]")]


def _public_lines(root: Path, notebooks: list[Path]) -> set[str]:
    from umirobot_edu.instructor.release.content import STUDENT_TESTS, TEST_HELPERS

    paths = [p for pattern in PUBLIC_GLOBS for p in root.glob(pattern)]
    paths += [root / "tests" / name for name in STUDENT_TESTS + TEST_HELPERS]
    found: set[str] = set()
    for path in paths:
        if path.is_file() and not {"__pycache__", "build"} & set(path.relative_to(root).parts):
            found |= {normalise(l) for l in text_lines(path.name, path.read_bytes())}
    for notebook in notebooks:  # an assignment outside its solution regions is what students get
        found |= {normalise(l) for l in _split_notebook(notebook)[1]}
    return found


def instructor_secrets(root: Path) -> Secrets:
    """Everything of the instructor tree ``root`` that students must never get (see the module doc)."""
    root = Path(root)
    assignments = []
    for manifest in sorted((root / "assignments").glob("*/manifest.json")):
        data = json.loads(manifest.read_text())
        assignments.append((manifest, manifest.parent / data["notebook"],
                            manifest.parent / data.get("tests_module", "tests_hidden.py")))
    public = _public_lines(root, [notebook for _, notebook, _ in assignments])
    found = Secrets()

    def add(lines: Iterable[str], origin: str) -> None:
        for line in lines:
            norm = normalise(line)
            if len(norm) >= MIN_CHARS and norm not in public:
                found.lines.setdefault(norm, origin)

    for manifest, notebook, tests in assignments:
        folder = manifest.parent.name
        add(_split_notebook(notebook)[0], f"a solution or instructor-only line of {folder}/{notebook.name}")
        add(tests.read_text(encoding="utf-8").splitlines(), f"a line of {folder}/{tests.name}")
        for path in (manifest, notebook, tests):
            found.blob_ids[blob_id(path.read_bytes())] = f"{folder}/{path.name}"
    for quiz in sorted((root / "quizzes").glob("[0-9][0-9]_*.md")):
        add(_quiz_secrets(quiz), f"a quiz key line (answer or explanation) of quizzes/{quiz.name}")
        found.blob_ids[blob_id(quiz.read_bytes())] = f"quizzes/{quiz.name}"
    return found


def text_lines(name: str, data: bytes) -> list[str]:
    """The lines of a file as a reader sees them: a notebook's or JSON file's strings, split into lines."""
    text = data.decode("utf-8", errors="replace")
    if name.endswith((".ipynb", ".json")) or text.lstrip()[:1] in ("{", "["):  # JSON under any name
        try:
            strings: list[str] = []
            _strings(json.loads(text), strings)
            return "\n".join(strings).splitlines() + text.splitlines()
        except ValueError:
            pass
    return text.splitlines()


def _strings(value, out: list[str]) -> None:
    if isinstance(value, str):
        out.append(value)
    elif isinstance(value, list):
        if value and all(isinstance(v, str) for v in value):
            out.append("".join(value))  # a notebook's source/text: lines split across list items
        else:
            for v in value:
                _strings(v, out)
    elif isinstance(value, dict):
        for v in value.values():
            _strings(v, out)


_FORBIDDEN_PATHS = (
    (re.compile(r"(^|/)tests_hidden\.py$"), "a hidden test file"),
    (re.compile(r"^assignments/[^/]+/manifest\.json$"), "an assignment manifest (seed, hidden tests)"),
    (re.compile(r"^(?!umirobot_edu/)(.*/)?grading/[^/]+\.(ipynb|json|py)$"), "a grading bundle's file"),
    (re.compile(r"_autograder\.zip$"), "a Gradescope autograder zip (it holds the solution)"),
    (re.compile(r"^quizzes/(?!README\.md$)[^/]+\.md$"), "a quiz source (it holds the key)"),
)


def scan(files: Iterable[tuple[str, bytes]], secrets: Secrets) -> list[Leak]:
    """Every secret in ``files`` (pairs of path and content), as :class:`Leak` s (empty: none)."""
    leaks = []
    for path, data in files:
        for pattern, what in _FORBIDDEN_PATHS:
            if pattern.search(path):
                leaks.append(Leak(path, what))
        if data.startswith(b"PK\x03\x04"):
            leaks.append(Leak(path, "a zip archive (a grading bundle or autograder?)"))
        if blob_id(data) in secrets.blob_ids:
            leaks.append(Leak(path, f"a copy of the instructor's {secrets.blob_ids[blob_id(data)]}"))
        seen = set()
        for line in text_lines(path, data):
            norm = normalise(line)
            if norm in secrets.lines and norm not in seen:
                seen.add(norm)
                leaks.append(Leak(path, f"{secrets.lines[norm]}: {norm[:80]!r}"))
    return leaks


def folder_files(folder: Path) -> Iterator[tuple[str, bytes]]:
    """(relative path, content) of every file under ``folder`` except ``.git``."""
    for path in sorted(Path(folder).rglob("*")):
        if path.is_file() and ".git" not in path.relative_to(folder).parts:
            yield path.relative_to(folder).as_posix(), path.read_bytes()


def history_blobs(repo: Path) -> Iterator[tuple[str, bytes]]:
    """(path, content) of every blob reachable from any ref of ``repo`` (``git rev-list --objects --all``)."""
    listing = subprocess.run(["git", "-C", str(repo), "rev-list", "--objects", "--all"],
                             capture_output=True, text=True, check=True).stdout.splitlines()
    named = {}
    for row in listing:
        oid, _, path = row.partition(" ")
        named.setdefault(oid, path)
    kinds = subprocess.run(["git", "-C", str(repo), "cat-file", "--batch-check"], input="\n".join(named) + "\n",
                           capture_output=True, text=True, check=True).stdout.splitlines()
    blobs = [row.split()[0] for row in kinds if row.split()[1:2] == ["blob"]]
    raw = subprocess.run(["git", "-C", str(repo), "cat-file", "--batch"], input="\n".join(blobs).encode() + b"\n",
                         capture_output=True, check=True).stdout
    at = 0
    for oid in blobs:  # each: "<oid> blob <size>\n<content>\n"
        header_end = raw.index(b"\n", at)
        size = int(raw[at:header_end].split()[2])
        yield named[oid], raw[header_end + 1: header_end + 1 + size]
        at = header_end + 1 + size + 1
