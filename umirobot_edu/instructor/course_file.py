"""The course file, ``course.toml``: the term's assessments, when each is released and when it is due.

It lives at the top of the instructor's repository and drives
``umirobot-edu release`` (only the assignments released by the release's date
ship) and the rule of ``assignments/README.md``: a file shipped with
assignment N may hold assignment M's solution only if M was due when N is
released. Its minimal schema, one table per assessment::

    [[assessment]]
    id = "01_servo_maths"      # the folder under assignments/
    kind = "assignment"
    release = 2027-02-01       # a TOML date (from 00:00 UTC) or an offset date-time
    due = 2027-02-14           # a date (until 24:00 UTC, i.e. the next day's 00:00) or a date-time

One key at the top says how the quizzes count::

    quiz_mode = "hub"          # or "local" (the default)

``"hub"``: the quizzes are graded through the course hub's quiz service, so
the quiz files students receive (the edition, the hub's workspaces) hold
nothing from which an answer follows; ``"local"``: formative quizzes checked
in the notebook from salted hashes (anyone can recover the answers).

Dates are compared as UTC instants: a release *date* starts at that day's
00:00 UTC, a due *date* ends at the next day's 00:00 UTC, so an assignment due
on the 14th is "due" when another is released on the 15th. A date-time
without an offset is read as UTC.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from datetime import date, datetime, time, timedelta, timezone
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: the course file's name, at the top of the instructor's repository
COURSE_FILE = "course.toml"
#: the kinds of assessment this file knows (the instructor's-term issue adds quizzes and the challenge)
KINDS = ("assignment",)


class CourseFileError(ValueError):
    """``course.toml`` is malformed; ``str()`` names the file, the entry and what was expected."""


@dataclass(frozen=True)
class Assessment:
    """One assessment of the term: ``release`` and ``due`` as UTC instants."""

    id: str
    kind: str
    release: datetime
    due: datetime

    def released_by(self, when: datetime) -> bool:
        """True when the assessment is out at ``when`` (its release instant has come)."""
        return self.release <= when

    def due_by(self, when: datetime) -> bool:
        """True when the assessment's due instant has passed at ``when``."""
        return self.due <= when


@dataclass(frozen=True)
class Course:
    """The course file's content: assessments in the file's order."""

    path: Path
    assessments: tuple[Assessment, ...]
    #: how the quizzes count: "hub" (through the hub's quiz service) or "local" (formative)
    quiz_mode: str = "local"

    def get(self, assessment_id: str) -> Assessment:
        for a in self.assessments:
            if a.id == assessment_id:
                return a
        raise KeyError(f"{self.path} has no assessment {assessment_id!r}; it has "
                       f"{[a.id for a in self.assessments]}")

    def released(self, when: datetime, kind: str = "assignment") -> list[str]:
        """Ids of the assessments of ``kind`` released by ``when``, in the file's order."""
        return [a.id for a in self.assessments if a.kind == kind and a.released_by(when)]


def instant(value, end_of_day: bool = False, where: str = "") -> datetime:
    """A TOML date or date-time as an aware UTC datetime (see the module doc for dates).

    Examples
    --------
    >>> instant(date(2027, 2, 14), end_of_day=True).isoformat()
    '2027-02-15T00:00:00+00:00'
    >>> instant(datetime(2027, 2, 1, 9, 30)).isoformat()
    '2027-02-01T09:30:00+00:00'
    """
    if isinstance(value, datetime):
        return value.replace(tzinfo=timezone.utc) if value.tzinfo is None else value.astimezone(timezone.utc)
    if isinstance(value, date):
        start = datetime.combine(value, time(0), tzinfo=timezone.utc)
        return start + timedelta(days=1) if end_of_day else start
    raise CourseFileError(f"{where}: expected a TOML date (2027-02-14) or date-time, got {value!r}")


def parse_course(text: str, path: Path = Path(COURSE_FILE)) -> Course:
    """Parse the course file's text; raise :class:`CourseFileError` saying what is wrong and where."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CourseFileError(f"{path}: not valid TOML ({exc})") from None
    from umirobot_edu.course.quiz.student import QUIZ_MODES

    quiz_mode = data.get("quiz_mode", "local")
    if quiz_mode not in QUIZ_MODES:
        raise CourseFileError(f"{path}: quiz_mode is {quiz_mode!r}; expected one of {list(QUIZ_MODES)} "
                              "(hub: graded through the hub's quiz service; local: formative)")
    unknown = sorted(set(data) - {"assessment", "quiz_mode"})
    if unknown:
        raise CourseFileError(f"{path}: unknown key(s) {unknown}; expected [[assessment]] tables and quiz_mode")
    entries = data.get("assessment", [])
    if not isinstance(entries, list):
        raise CourseFileError(f"{path}: 'assessment' must be an array of tables ([[assessment]])")
    found: list[Assessment] = []
    for i, entry in enumerate(entries, 1):
        where = f"{path}: assessment #{i}"
        missing = [k for k in ("id", "kind", "release", "due") if k not in entry]
        if missing:
            raise CourseFileError(f"{where}: missing {missing} (each assessment needs id, kind, release, due)")
        if not isinstance(entry["id"], str) or not entry["id"]:
            raise CourseFileError(f"{where}: id must be a non-empty string, got {entry['id']!r}")
        where = f"{path}: assessment {entry['id']!r}"
        if entry["kind"] not in KINDS:
            raise CourseFileError(f"{where}: kind {entry['kind']!r} is not one of {list(KINDS)}")
        release = instant(entry["release"], where=f"{where} release")
        due = instant(entry["due"], end_of_day=True, where=f"{where} due")
        if due <= release:
            raise CourseFileError(f"{where}: due ({entry['due']}) must come after release ({entry['release']})")
        if any(a.id == entry["id"] for a in found):
            raise CourseFileError(f"{where}: listed twice")
        found.append(Assessment(entry["id"], entry["kind"], release, due))
    return Course(path, tuple(found), quiz_mode)


def load_course(root: str | Path) -> Course | None:
    """The course file of the instructor tree ``root``, or ``None`` when it has none."""
    path = Path(root) / COURSE_FILE
    if not path.is_file():
        return None
    return parse_course(path.read_text(encoding="utf-8"), path)
