"""Which file is whose: the submissions of a batch, and the class roster.

Submissions come as notebooks, or as folders in the layout LMSs download
(Moodle's "Download all submissions", a folder per student with the same file
name in each). :func:`discover_submissions` turns the command line into one
:class:`Submission` per student. A folder of several notebooks is graded when
exactly one of them is not the untouched handout (the others are named in its
notes); a folder without a notebook, or whose notebooks leave unclear which is
the work, is still a submission, graded 0 with the reason, so the batch finishes.

A submission's name names its results file, ``results/<name>.json``
(:func:`result_name`): letters of any script, NFC; two names equal but for
case are refused, since Windows and macOS disks store them as one file.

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
import unicodedata
from dataclasses import dataclass, field
from pathlib import Path

import nbformat

from umirobot_edu.course.quiz.keys import normalise_id

__all__ = ["Submission", "RosterEntry", "Roster", "RosterError", "discover_submissions",
           "load_roster", "result_name", "is_result_name"]

OPTIONAL = ("email", "name", "section", "canvas_id", "sis_login_id", "submission")


class RosterError(ValueError):
    """The roster file is malformed; ``str()`` names the file, the row and what was expected."""


@dataclass
class Submission:
    name: str  # unique in the batch: names results/<name>.json
    path: Path  # the notebook, or the folder when ``problem`` is set
    problem: str | None = None  # why it cannot be graded (graded 0 with this note)
    notes: list[str] = field(default_factory=list)  # put before the grader's notes, e.g. notebooks not graded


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
    """Compare names as results files are named: NFC, unsafe characters to ``_``, case folded."""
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


#: a results name is at most this many bytes of UTF-8: ``results/<name>.json``,
#: ``similarity/<name>.note`` and ``feedback/<name>-N.md`` stay under the 255-byte file-name limit
MAX_NAME_BYTES = 200
#: device names Windows reserves whatever the extension (``CON.json`` cannot be created there)
_WINDOWS_DEVICES = frozenset({"con", "prn", "aux", "nul", *(f"com{i}" for i in range(1, 10)),
                              *(f"lpt{i}" for i in range(1, 10))})
#: a notebook larger than this is not read to compare it with the handout: it counts as changed
MAX_COMPARED_BYTES = 50_000_000


def _kept(ch: str) -> bool:
    """A letter, combining mark or digit of any script, or ``.``, ``_``, ``-``.

    Everything else (path separators, spaces, control and format characters such
    as bidi overrides, punctuation and symbols such as ``<``) becomes ``_``: the name
    is safe in a path on any system and in HTML.
    """
    return ch in "._-" or unicodedata.category(ch)[0] in "LMN"


def result_name(name: str) -> str:
    """A file-name-safe version of a submission name (for ``results/<name>.json``).

    Letters of any script are kept, normalised to NFC (macOS writes "José" as
    NFD, Windows as NFC: one student, one name); each run of other characters
    becomes one ``_``; leading and trailing ``.``/``_`` go (no ``.``, ``..`` or
    hidden file); a Windows device name (``CON``, ``NUL``...) gets a leading
    ``_``; the name is cut to :data:`MAX_NAME_BYTES` bytes of UTF-8. An empty
    result is ``submission``. ``result_name(result_name(x)) == result_name(x)``.

    Examples
    --------
    >>> result_name("Ana Lima_1001_assignsubmission_file_")
    'Ana_Lima_1001_assignsubmission_file'
    >>> result_name("../José/李")
    'José_李'
    """
    text = unicodedata.normalize("NFC", str(name))
    out: list[str] = []
    for ch in text:
        if _kept(ch):
            out.append(ch)
        elif not out or out[-1] != "\0":
            out.append("\0")  # a run of unsafe characters: one "_"
    safe = "".join(out).replace("\0", "_").strip("._")
    prefix = "_" if safe.split(".", 1)[0].casefold() in _WINDOWS_DEVICES else ""
    limit = MAX_NAME_BYTES - len(prefix)
    if len(safe.encode("utf-8")) > limit:  # cut on a character boundary, and tidy the new end
        safe = unicodedata.normalize("NFC", safe.encode("utf-8")[:limit].decode("utf-8", "ignore")).strip("._")
    return prefix + safe if safe else "submission"


def is_result_name(name: str) -> bool:
    """True when ``name`` is already a results name (what :func:`result_name` leaves unchanged)."""
    return isinstance(name, str) and bool(name) and result_name(name) == name


def _normalised(sources) -> list[str]:
    """Code cells as compared with the handout: each stripped, the empty ones dropped."""
    return [s.strip() for s in sources if s.strip()]


def _code_cells(path: Path) -> list[str] | None:
    """The normalised code cells of the notebook at ``path``; None when it cannot be read as one."""
    try:
        if path.stat().st_size > MAX_COMPARED_BYTES:
            return None
        nb = nbformat.read(str(path), as_version=4)
        return _normalised(c.get("source", "") for c in nb.get("cells", []) if c.get("cell_type") == "code")
    except Exception:  # noqa: BLE001 - a file that is not a readable notebook is not the handout;
        return None  # grading it says what is wrong with it


def _listed(folder: Path, paths: list[Path], limit: int = 20) -> str:
    shown = ", ".join(p.relative_to(folder).as_posix() for p in paths[:limit])
    return shown + (f" and {len(paths) - limit} more" if len(paths) > limit else "")


def _folder_submission(folder: Path, expected: str | None, handout: list[str] | None) -> Submission:
    """One student's folder: its one notebook, or the one of several that is not the untouched handout."""
    notebooks = sorted(p for p in folder.rglob("*.ipynb")
                       if ".ipynb_checkpoints" not in p.relative_to(folder).parts and p.is_file())
    name, where = result_name(folder.name), f"the folder {folder.name}"
    if not notebooks:
        return Submission(name, folder, f"{where} holds no notebook (.ipynb)")
    if len(notebooks) == 1:
        sub = Submission(name, notebooks[0])
        if handout is not None and _code_cells(notebooks[0]) == handout:
            sub.notes.append(f"{where} holds only the handout, unchanged ({_listed(folder, notebooks)})")
        return sub
    count = f"{where} holds {len(notebooks)} notebooks"
    regrade = "keep only the one to grade in the folder and regrade (--overwrite)"
    if handout is None:  # nothing to compare with: the assignment's file name, saying which others were left
        named = [p for p in notebooks if p.name == expected] if expected else []
        if len(named) == 1:
            others = [p for p in notebooks if p != named[0]]
            return Submission(name, named[0], notes=[f"{count}: graded {_listed(folder, named)}, the "
                                                     f"assignment's name; not graded: {_listed(folder, others)}"])
        return Submission(name, folder, f"{count} ({_listed(folder, notebooks)}); {regrade}")
    changed = [p for p in notebooks if _code_cells(p) != handout]
    if len(changed) == 1:
        others = [p for p in notebooks if p != changed[0]]
        return Submission(name, changed[0], notes=[
            f"{count}: graded {_listed(folder, changed)}, the only one changed from the handout; "
            f"not graded (the handout, unchanged): {_listed(folder, others)}"])
    if not changed:
        return Submission(name, folder, f"{count} ({_listed(folder, notebooks)}), each the handout unchanged: "
                          "no work to grade")
    return Submission(name, folder, f"{count} ({_listed(folder, notebooks)}); {len(changed)} of them are changed "
                      f"from the handout ({_listed(folder, changed)}), so which to grade is unclear: {regrade}")


def _clash_groups(found: list[Submission]) -> list[list[Submission]]:
    """Submissions whose names are one file on a case-insensitive disk (Windows, macOS): equal once casefolded."""
    groups: dict[str, list[Submission]] = {}
    for s in found:
        groups.setdefault(s.name.casefold(), []).append(s)
    return [g for g in groups.values() if len(g) > 1]


def discover_submissions(items, expected: str | None = None,
                         handout_cells: list[str] | None = None) -> list[Submission]:
    """One :class:`Submission` per notebook or per student folder named in ``items``.

    Parameters
    ----------
    items : iterable of path
        Notebooks, students' folders, or folders of those (the LMS download):
        notebooks directly in such a folder are submissions by their stem, each
        subfolder a submission by its folder name.
    expected : str, optional
        The assignment's notebook name: graded, with a note naming the others,
        in a folder of several notebooks when ``handout_cells`` is not given.
    handout_cells : list of str, optional
        The code cells of the student version (the handout). A folder of
        several notebooks is then graded only when exactly one differs from it
        (code compared cell by cell, each stripped, empty cells, outputs and
        markdown ignored; the others are named in its notes); otherwise it is a
        zero whose note names them all. Jupyter's ``.ipynb_checkpoints`` never count.

    Returns
    -------
    list of Submission
        In the order found; names unique even ignoring case. When two notebooks
        given directly share a stem (``alice/nb.ipynb``, ``bob/NB.ipynb``), their
        folder names are used.

    Raises
    ------
    FileNotFoundError
        An item does not exist.
    ValueError
        Two submissions would write one results file (names equal, or equal but
        for case, which Windows and macOS disks store as one file), naming both.
    """
    handout = None if handout_cells is None else _normalised(handout_cells)
    found: list[Submission] = []
    for item in map(Path, items):
        if item.is_file():
            found.append(Submission(result_name(item.stem), item))
        elif item.is_dir():
            files = sorted(p for p in item.iterdir() if p.is_file() and p.suffix == ".ipynb")
            dirs = sorted(p for p in item.iterdir() if p.is_dir() and not p.name.startswith("."))
            if len(files) <= 1 and not dirs:  # one student's folder (a regrade of one LMS folder)
                found.append(_folder_submission(item, expected, handout))
            else:  # a batch: loose notebooks by their stem, each subfolder one student
                found += [Submission(result_name(p.stem), p) for p in files]
                found += [_folder_submission(d, expected, handout) for d in dirs]
        else:
            raise FileNotFoundError(f"no such submission: {item}")
    for group in _clash_groups(found):  # alice/nb.ipynb, bob/nb.ipynb: named by their folders, if that tells them apart
        folders = [result_name(s.path.parent.name) for s in group]
        if all(s.problem is None and s.path.parent.name for s in group) and \
                len({f.casefold() for f in folders}) == len(group):
            for s, folder_name in zip(group, folders):
                s.name = folder_name
    clashes = _clash_groups(found)
    if clashes:
        shown = "; ".join(" and ".join(f"{s.path} (as {s.name!r})" for s in g) for g in clashes)
        raise ValueError(f"submissions share the name of a results file (results/<name>.json; names that differ "
                         f"only in case are one file on Windows and macOS disks): {shown}. Nothing was graded: "
                         "rename one of each (or grade them into separate --out folders)")
    return found
