"""Which file is whose: the submissions of a batch, and the class roster.

Submissions come as notebooks, or as folders in the layout LMSs download
(Moodle's "Download all submissions", a folder per student with the same file
name in each). :func:`discover_submissions` turns the command line into one
:class:`Submission` per student; a folder without exactly one notebook is still
a submission, graded 0 with the reason, so the batch finishes.

A roster (``roster.csv``) maps submissions to students::

    student_id,email,name,submission
    s001,ada@uni.example,Ada Lovelace,Ada Lovelace_1234_assignsubmission_file_
    s002,bob@uni.example,Bob,bob.ipynb

``student_id`` is required; ``submission`` (a file or folder name, or the
start of a folder name followed by ``_``) defaults to the student id. Optional
columns used by the exports: ``email``, ``name``, ``section``, ``canvas_id``,
``sis_login_id``. Two rows whose ids differ only in case or spaces are refused.
"""
from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field
from pathlib import Path

from umirobot_edu.course.quiz.keys import normalise_id

__all__ = ["Submission", "RosterEntry", "Roster", "RosterError", "discover_submissions",
           "load_roster", "result_name"]

OPTIONAL = ("email", "name", "section", "canvas_id", "sis_login_id", "submission")


class RosterError(ValueError):
    """The roster file is malformed; ``str()`` names the file, the row and what was expected."""


@dataclass
class Submission:
    name: str  # unique in the batch: names results/<name>.json
    path: Path  # the notebook, or the folder when ``problem`` is set
    problem: str | None = None  # why it cannot be graded (graded 0 with this note)


@dataclass
class RosterEntry:
    student_id: str
    email: str = ""
    name: str = ""
    section: str = ""
    canvas_id: str = ""
    sis_login_id: str = ""
    submission: str = ""

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("student_id",) + OPTIONAL}


@dataclass
class Roster:
    entries: list[RosterEntry] = field(default_factory=list)

    def match(self, name: str, file: str = "") -> tuple[RosterEntry | None, str | None]:
        """The roster row of a submission, and a problem if none or several match."""
        f = Path(file) if file else None
        candidates = {name} | ({f.name, f.stem, f.parent.name} if f else set())
        names = {_fold(n) for n in candidates if n}
        hits = [e for e in self.entries if _fold(e.submission) in names]
        if not hits:
            hits = [e for e in self.entries if any(n.startswith(_fold(e.submission) + "_") for n in names)]
        if len(hits) == 1:
            return hits[0], None
        if not hits:
            return None, "not in the roster"
        return None, "matches several roster rows: " + ", ".join(e.student_id for e in hits)


def _fold(name: str) -> str:
    """Compare names as results files are named: unsafe characters to ``_``, case folded."""
    return result_name(name).casefold()


def load_roster(path: str | Path) -> Roster:
    """Read ``roster.csv`` (UTF-8, with or without BOM); raise :class:`RosterError` if malformed."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise RosterError(f"{p}: cannot read the roster ({exc})") from None
    reader = csv.DictReader(text.splitlines())
    header = [h.strip().lower() for h in (reader.fieldnames or [])]
    if "student_id" not in header:
        raise RosterError(f"{p}: the first line must name the columns, with at least 'student_id' "
                          f"(optional: {', '.join(OPTIONAL)}); found {header or 'nothing'}")
    roster, seen = Roster(), {}
    for lineno, raw in enumerate(reader, start=2):
        row = {(k or "").strip().lower(): (v or "").strip() for k, v in raw.items() if k}
        sid = row.get("student_id", "")
        if not sid:
            raise RosterError(f"{p}, line {lineno}: empty student_id")
        key = normalise_id(sid)
        if key in seen:
            raise RosterError(f"{p}, line {lineno}: student id {sid!r} is the same as {seen[key]!r} on "
                              "another line once case and spaces are folded; give each student one id")
        seen[key] = sid
        entry = RosterEntry(sid, **{k: row.get(k, "") for k in OPTIONAL})
        entry.submission = entry.submission or sid
        roster.entries.append(entry)
    return roster


_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def result_name(name: str) -> str:
    """A file-name-safe version of a submission name (for ``results/<name>.json``)."""
    return _UNSAFE.sub("_", name).strip("._") or "submission"


def _folder_submission(folder: Path, expected: str | None) -> Submission:
    notebooks = sorted(p for p in folder.rglob("*.ipynb") if ".ipynb_checkpoints" not in p.parts)
    name = result_name(folder.name)
    if len(notebooks) > 1 and expected:
        named = [p for p in notebooks if p.name == expected]
        notebooks = named or notebooks
    if len(notebooks) == 1:
        return Submission(name, notebooks[0])
    if not notebooks:
        return Submission(name, folder, f"the folder {folder.name} holds no notebook (.ipynb)")
    return Submission(name, folder, f"the folder {folder.name} holds {len(notebooks)} notebooks ("
                      + ", ".join(p.name for p in notebooks[:5]) + "); submit one")


def discover_submissions(items, expected: str | None = None) -> list[Submission]:
    """One :class:`Submission` per notebook or per student folder named in ``items``.

    An item is a notebook, a student's folder (its one notebook, ``expected``
    preferred if it holds several), or a folder of those (the LMS download):
    notebooks directly in it are submissions by their stem, each subfolder a
    submission by its folder name. When two notebooks given directly share a
    stem (``alice/nb.ipynb``, ``bob/nb.ipynb``), their folder names are used.
    Raises ``FileNotFoundError`` for a missing item and ``ValueError`` when two
    submissions would share a name.
    """
    found: list[Submission] = []
    for item in map(Path, items):
        if item.is_file():
            found.append(Submission(result_name(item.stem), item))
        elif item.is_dir():
            files = sorted(p for p in item.iterdir() if p.is_file() and p.suffix == ".ipynb")
            dirs = sorted(p for p in item.iterdir() if p.is_dir() and not p.name.startswith("."))
            if len(files) <= 1 and not dirs:  # one student's folder (a regrade of one LMS folder)
                found.append(_folder_submission(item, expected))
            else:  # a batch: loose notebooks by their stem, each subfolder one student
                found += [Submission(result_name(p.stem), p) for p in files]
                found += [_folder_submission(d, expected) for d in dirs]
        else:
            raise FileNotFoundError(f"no such submission: {item}")
    stems = [s.name for s in found]
    clash = {n for n in stems if stems.count(n) > 1}
    for s in found:
        if s.name in clash and s.problem is None and s.path.parent.name:
            s.name = result_name(s.path.parent.name)
    names = [s.name for s in found]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"two submissions share the name(s) {dupes}; rename them so each result has its own file")
    return found
