"""What must never reach students, read from the instructor's sources, and a scan for it.

:func:`instructor_secrets` collects, straight from the instructor tree (not
from what the release machinery produced, so a bug there cannot hide itself):

* every line of every solution region (``### BEGIN SOLUTION`` ... ``### END
  SOLUTION``) and of every ``instructor-only`` cell of each assignment
  notebook, and every line of every hidden test file (``tests_hidden.py``).
  Such a line is secret *wherever else it appears*: pasting it into a lecture,
  a doc or the library does not make it public. The only exceptions are
  lines of fewer than :data:`MIN_TOKENS` tokens (``return x``), lines the
  assignment's student version holds anyway (its handout code, the ``def``
  lines), lines its manifest lists under ``"public_lines"`` (on purpose, with
  a reason), and the solutions of assignments already due when the release
  is made (``due``; ``assignments/README.md`` states the rule);
* every line of every quiz explanation and every correct choice as written in
  the quiz source (``- [x] text``), unless the course publishes it anyway;
* the raw bytes of those secret files (notebook, hidden tests, manifest, quiz
  source), as git blob ids, so not even a copy under another name passes.

Lines are compared token by token (:func:`normalise`: ``a*b`` is ``a * b``).
:func:`scan` looks for those lines (in a notebook, line by line of each cell,
named by cell and line; in a JSON file, of every string in it; elsewhere, by
line number) and for the files the edition must not hold (hidden tests,
manifests, grading bundles, autograder zips, quiz sources) in any set of
files: the staging folder before a release commits it, every blob of the
edition's whole history, and every wheel or sdist built from it.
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
#: quiz lines shorter than this (``- [x] 2``) say nothing and appear everywhere
MIN_CHARS = 16
#: code lines of fewer tokens (``return x``, ``)``, ``else:``) say nothing about an answer
MIN_TOKENS = 4
_TOKEN = re.compile(r"[A-Za-z_]\w*|\d+(?:\.\d*)?(?:[eE][-+]?\d+)?|\.\d+|\S")
#: what the course publishes anyway (as the edition copies it): a secret line found there is no secret
PUBLIC_GLOBS = ("umirobot_edu/**/*.py", "lectures/*.ipynb", "lectures/lecture_checks/*.py",
                "firmware/*/*.*", "firmware/*.md", "docs/*.md")


@dataclass(frozen=True)
class Leak:
    """One secret found: where (``path``, a blob's path in the edition; ``line``, where in it) and what."""

    path: str
    what: str
    line: str = ""

    def __str__(self) -> str:
        return f"{self.path}{', ' + self.line if self.line else ''}: {self.what}"


@dataclass
class Secrets:
    """Secret lines (normalised line -> where it comes from) and secret files' git blob ids."""

    lines: dict[str, str] = field(default_factory=dict)
    blob_ids: dict[str, str] = field(default_factory=dict)


def normalise(line: str) -> str:
    """A line as its tokens joined by single spaces, so spacing cannot hide a copy.

    Examples
    --------
    >>> normalise("w = a[0]*b[0]  -  a[1:] @ b[1:]")
    'w = a [ 0 ] * b [ 0 ] - a [ 1 : ] @ b [ 1 : ]'
    """
    return " ".join(_TOKEN.findall(line))


def tokens(normalised: str) -> int:
    """How many tokens a :func:`normalise` d line has."""
    return normalised.count(" ") + 1 if normalised else 0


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


def instructor_secrets(root: Path, due: Iterable[str] = ()) -> Secrets:
    """Everything of the instructor tree ``root`` that students must never get (see the module doc).

    ``due`` names the assignment folders already due at the release: their
    solution lines may ship (in a later assignment's provided module); their
    hidden tests, manifests and notebooks as files never do.
    """
    root = Path(root)
    due = set(due)
    assignments = []
    for manifest in sorted((root / "assignments").glob("*/manifest.json")):
        data = json.loads(manifest.read_text())
        assignments.append((manifest, data, manifest.parent / data["notebook"],
                            manifest.parent / data.get("tests_module", "tests_hidden.py")))
    quiz_public = _public_lines(root, [notebook for _, _, notebook, _ in assignments])
    found = Secrets()

    for manifest, data, notebook, tests in assignments:
        folder = manifest.parent.name
        secret, student = _split_notebook(notebook)
        exempt = {normalise(line) for line in student + list(data.get("public_lines", []))}

        def add(lines: Iterable[str], origin: str) -> None:
            for line in lines:
                norm = normalise(line)
                if tokens(norm) >= MIN_TOKENS and norm not in exempt:
                    found.lines.setdefault(norm, origin)

        if folder not in due:
            add(secret, f"a solution or instructor-only line of {folder}/{notebook.name}")
        add(tests.read_text(encoding="utf-8").splitlines(), f"a line of {folder}/{tests.name}")
        for path in (manifest, notebook, tests):
            found.blob_ids[blob_id(path.read_bytes())] = f"{folder}/{path.name}"
    for quiz in sorted([*(root / "quizzes").glob("[0-9][0-9]_*.md"), *(root / "quizzes").glob("[A-Z]_*.md")]):
        for line in _quiz_secrets(quiz):
            norm = normalise(line)
            if len(" ".join(line.split())) >= MIN_CHARS and norm not in quiz_public:
                found.lines.setdefault(norm, f"a quiz key line (answer or explanation) of quizzes/{quiz.name}")
        found.blob_ids[blob_id(quiz.read_bytes())] = f"quizzes/{quiz.name}"
    return found


def text_lines(name: str, data: bytes) -> list[str]:
    """The lines of a file as a reader sees them: a notebook's or JSON file's strings, split into lines."""
    return [line for _, line in located_lines(name, data)]


def located_lines(name: str, data: bytes) -> list[tuple[str, str]]:
    """``(where, line)`` for every line a reader sees in a file: ``"line 12"``, or ``"cell 3, line 2"``.

    A notebook is read cell by cell (source and outputs); any other JSON file
    string by string; every file also line by line as raw text, so a secret
    in a JSON file that does not parse is still found.
    """
    text = data.decode("utf-8", errors="replace")
    out: list[tuple[str, str]] = []
    if name.endswith((".ipynb", ".json")) or text.lstrip()[:1] in ("{", "["):  # JSON under any name
        try:
            parsed = json.loads(text)
        except ValueError:
            parsed = None
        if isinstance(parsed, dict) and isinstance(parsed.get("cells"), list):
            for index, cell in enumerate(parsed["cells"]):
                strings: list[str] = []
                _strings(cell, strings)
                out += [(f"cell {index}, line {n}", line)
                        for n, line in enumerate("\n".join(strings).splitlines(), 1)]
        elif parsed is not None:
            strings = []
            _strings(parsed, strings)
            out += [("in a JSON string", line) for line in "\n".join(strings).splitlines()]
    return out + [(f"line {n}", line) for n, line in enumerate(text.splitlines(), 1)]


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
        inner = path.rsplit("!", 1)[-1]  # a file in an archive is named "ARCHIVE!member" (archive_files)
        for pattern, what in _FORBIDDEN_PATHS:
            if pattern.search(inner):
                leaks.append(Leak(path, what))
        if data.startswith(b"PK\x03\x04"):
            leaks.append(Leak(path, "a zip archive (a grading bundle or autograder?)"))
        if blob_id(data) in secrets.blob_ids:
            leaks.append(Leak(path, f"a copy of the instructor's {secrets.blob_ids[blob_id(data)]}"))
        seen = set()
        for where, line in located_lines(path, data):
            norm = normalise(line)
            if norm in secrets.lines and norm not in seen:
                seen.add(norm)
                leaks.append(Leak(path, f"{secrets.lines[norm]}: {' '.join(line.split())[:80]!r}", where))
    return leaks


#: the archives a build makes, scanned member by member (:func:`archive_files`)
ARCHIVE_SUFFIXES = (".whl", ".zip", ".tar.gz", ".tgz", ".tar")


def archive_files(path: Path) -> Iterator[tuple[str, bytes]]:
    """``("NAME!member", content)`` for every file in the wheel, zip or (compressed) tar ``path``.

    What :func:`scan` reads for a wheel or an sdist: the files a student who
    installs it gets, each named after the archive. A member that is itself an
    archive is read too (one level: an sdist inside a zip).
    """
    import tarfile
    import zipfile

    path = Path(path)
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as archive:
            for info in archive.infolist():
                if not info.is_dir():
                    yield f"{path.name}!{info.filename}", archive.read(info)
        return
    try:
        archive = tarfile.open(path)  # gzip, bz2, xz or plain: tarfile detects it
    except tarfile.TarError as exc:
        raise ValueError(f"{path}: not a wheel, zip or tar archive ({exc})") from None
    with archive:
        for member in archive.getmembers():
            if member.isfile():
                fh = archive.extractfile(member)
                if fh is not None:  # an sdist's files are under NAME-VERSION/: named as in the project
                    yield f"{path.name}!{member.name.split('/', 1)[-1]}", fh.read()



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
