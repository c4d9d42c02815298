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

The term's grading, for ``umirobot-edu gradebook --course``::

    lms = "moodle"             # or "canvas": which grade imports to write (both are always possible)
    roster = "roster.csv"      # the class roster, relative to this file (see grading/roster.py)
    semester = "2027-spring"   # names this term's survey responses (the survey is collected per semester)

    [categories]               # each category's weight in the course total; only listed ones count
    assignments = 40
    quizzes = 60

    [[team]]                   # the challenge's teams: ids from the roster, each student in one team
    id = "red"
    members = ["s001", "s002", "s003"]

    [[assessment]]
    id = "01_welcome_and_the_kit"   # a quiz: the name of quizzes/<id>.md
    kind = "quiz"
    release = 2027-02-01
    due = 2027-02-07
    weight = 1                 # within its category (default 1)
    category = "quizzes"       # default: the kind's (assignment -> assignments, quiz -> quizzes, ...)

Kinds: ``assignment`` (a folder under ``assignments/``), ``quiz`` (a file
``quizzes/<id>.md``), ``challenge`` (the teleoperation challenge: its ``due`` is
the ballots' deadline) and ``survey`` (the end-of-course survey, a quiz file of
rating questions). The paper grades only the quizzes individually and says the
challenge does not affect grades: a ``challenge`` or ``survey`` counts only when
its category is listed under ``[categories]``; an assignment or quiz whose
category is not listed is an error (it would silently count for nothing).
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from datetime import date, datetime, time, timedelta, timezone
from pathlib import Path

from umirobot_edu.course.challenge import TeamInfo

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: the course file's name, at the top of the instructor's repository
COURSE_FILE = "course.toml"
#: the kinds of assessment this file knows, each with its default category
KINDS = ("assignment", "quiz", "challenge", "survey")
DEFAULT_CATEGORY = {"assignment": "assignments", "quiz": "quizzes", "challenge": "challenge", "survey": "survey"}
#: kinds that count toward the total only when their category is listed (the paper: the challenge does not)
UNGRADED_BY_DEFAULT = ("challenge", "survey")
#: the learning-management systems whose grade imports the gradebook writes
LMS_CHOICES = ("moodle", "canvas")
#: the top-level keys of the file
TOP_KEYS = ("assessment", "quiz_mode", "lms", "roster", "semester", "categories", "team")


class CourseFileError(ValueError):
    """``course.toml`` is malformed; ``str()`` names the file, the entry and what was expected."""


@dataclass(frozen=True)
class Assessment:
    """One assessment of the term: ``release`` and ``due`` as UTC instants."""

    id: str
    kind: str
    release: datetime
    due: datetime
    #: the weight within its category (the category's items are averaged with these weights)
    weight: float = 1.0
    #: its category; "" means the kind's default (see :data:`DEFAULT_CATEGORY`)
    category: str = ""

    @property
    def category_name(self) -> str:
        """The category it counts in: its own, else its kind's default."""
        return self.category or DEFAULT_CATEGORY[self.kind]

    def released_by(self, when: datetime) -> bool:
        """True when the assessment is out at ``when`` (its release instant has come)."""
        return self.release <= when

    def due_by(self, when: datetime) -> bool:
        """True when the assessment's due instant has passed at ``when``."""
        return self.due <= when


#: one team of the challenge: its id (used in ballots and results), members' ids, display name; the
#: students' side defines it (``umirobot-edu challenge`` reads the published teams), the course file fills it
Team = TeamInfo


def _fold(student_id: str) -> str:
    """A student id as the roster compares them (case and spaces do not matter)."""
    from umirobot_edu.course.quiz.keys import normalise_id

    return normalise_id(student_id)


@dataclass(frozen=True)
class Course:
    """The course file's content: assessments in the file's order."""

    path: Path
    assessments: tuple[Assessment, ...]
    #: how the quizzes count: "hub" (through the hub's quiz service) or "local" (formative)
    quiz_mode: str = "local"
    #: which grade imports the gradebook writes by default
    lms: str = "moodle"
    #: the roster file, resolved against the course file's folder (None: not named)
    roster: Path | None = None
    #: this term's name for the survey (responses are collected per semester)
    semester: str = ""
    #: category -> weight in the course total, in the file's order
    categories: dict[str, float] = field(default_factory=dict)
    #: the challenge's teams, in the file's order
    teams: tuple["Team", ...] = ()

    def graded(self, a: Assessment) -> bool:
        """Whether ``a`` counts toward the total (its category has a weight)."""
        return a.category_name in self.categories

    def team_of(self, student_id: str) -> "Team | None":
        """The team whose members include ``student_id`` (ids compared as the roster does)."""
        key = _fold(student_id)
        return next((t for t in self.teams if key in {_fold(m) for m in t.members}), None)

    def of_kind(self, kind: str) -> list[Assessment]:
        """The assessments of ``kind``, in the file's order."""
        return [a for a in self.assessments if a.kind == kind]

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
    unknown = sorted(set(data) - set(TOP_KEYS))
    if unknown:
        raise CourseFileError(f"{path}: unknown key(s) {unknown}; expected {list(TOP_KEYS)}")
    lms = data.get("lms", "moodle")
    if lms not in LMS_CHOICES:
        raise CourseFileError(f"{path}: lms is {lms!r}; expected one of {list(LMS_CHOICES)}")
    roster = data.get("roster")
    if roster is not None and (not isinstance(roster, str) or not roster):
        raise CourseFileError(f"{path}: roster must be a file name (a string), got {roster!r}")
    semester = data.get("semester", "")
    if not isinstance(semester, str):
        raise CourseFileError(f"{path}: semester must be a string (e.g. \"2027-spring\"), got {semester!r}")
    categories = _categories(data.get("categories", {}), path)
    entries = data.get("assessment", [])
    if not isinstance(entries, list):
        raise CourseFileError(f"{path}: 'assessment' must be an array of tables ([[assessment]])")
    found: list[Assessment] = []
    for i, entry in enumerate(entries, 1):
        where = f"{path}: assessment #{i}"
        if not isinstance(entry, dict):
            raise CourseFileError(f"{where}: expected a table ([[assessment]]), got {entry!r}")
        missing = [k for k in ("id", "kind", "release", "due") if k not in entry]
        if missing:
            raise CourseFileError(f"{where}: missing {missing} (each assessment needs id, kind, release, due)")
        if not isinstance(entry["id"], str) or not entry["id"]:
            raise CourseFileError(f"{where}: id must be a non-empty string, got {entry['id']!r}")
        where = f"{path}: assessment {entry['id']!r}"
        extra = sorted(set(entry) - {"id", "kind", "release", "due", "weight", "category"})
        if extra:
            raise CourseFileError(f"{where}: unknown key(s) {extra}; expected id, kind, release, due, weight, "
                                  "category")
        if entry["kind"] not in KINDS:
            raise CourseFileError(f"{where}: kind {entry['kind']!r} is not one of {list(KINDS)}")
        release = instant(entry["release"], where=f"{where} release")
        due = instant(entry["due"], end_of_day=True, where=f"{where} due")
        if due <= release:
            raise CourseFileError(f"{where}: due ({entry['due']}) must come after release ({entry['release']})")
        if any(a.id == entry["id"] for a in found):
            raise CourseFileError(f"{where}: listed twice")
        weight = entry.get("weight", 1.0)
        if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not math.isfinite(weight) \
                or weight <= 0:
            raise CourseFileError(f"{where}: weight must be a positive number, got {weight!r}")
        category = entry.get("category", "")
        if not isinstance(category, str):
            raise CourseFileError(f"{where}: category must be a string, got {category!r}")
        a = Assessment(entry["id"], entry["kind"], release, due, float(weight), category)
        if categories and a.category_name not in categories and a.kind not in UNGRADED_BY_DEFAULT:
            raise CourseFileError(f"{where}: category {a.category_name!r} is not under [categories] "
                                  f"({list(categories)}); it would count for nothing")
        found.append(a)
    teams = _teams(data.get("team", []), path)
    folder = path.parent
    return Course(path, tuple(found), quiz_mode, lms, (folder / roster) if roster else None, semester,
                  categories, teams)


def _categories(table, path: Path) -> dict[str, float]:
    if not isinstance(table, dict):
        raise CourseFileError(f"{path}: [categories] must be a table of name = weight, got {table!r}")
    out: dict[str, float] = {}
    for name, weight in table.items():
        if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not math.isfinite(weight) \
                or weight < 0:
            raise CourseFileError(f"{path}: [categories] {name} = {weight!r}; expected a weight >= 0")
        out[name] = float(weight)
    if out and sum(out.values()) <= 0:
        raise CourseFileError(f"{path}: [categories] weights sum to 0; at least one must be positive")
    return out


def _teams(entries, path: Path) -> tuple[Team, ...]:
    if not isinstance(entries, list):
        raise CourseFileError(f"{path}: 'team' must be an array of tables ([[team]])")
    teams: list[Team] = []
    seen: dict[str, str] = {}
    for i, entry in enumerate(entries, 1):
        where = f"{path}: team #{i}"
        if not isinstance(entry, dict) or not isinstance(entry.get("id"), str) or not entry["id"].strip():
            raise CourseFileError(f"{where}: each [[team]] needs an id (a non-empty string)")
        where = f"{path}: team {entry['id']!r}"
        extra = sorted(set(entry) - {"id", "name", "members"})
        if extra:
            raise CourseFileError(f"{where}: unknown key(s) {extra}; expected id, name, members")
        members = entry.get("members")
        if not isinstance(members, list) or not members or not all(isinstance(m, str) and m.strip()
                                                                    for m in members):
            raise CourseFileError(f"{where}: members must be a non-empty list of student ids, got {members!r}")
        if any(t.id == entry["id"] for t in teams):
            raise CourseFileError(f"{where}: listed twice")
        for m in members:
            key = _fold(m)
            if key in seen:
                raise CourseFileError(f"{where}: {m!r} is already in team {seen[key]!r}; a student is in one team")
            seen[key] = entry["id"]
        name = entry.get("name", "")
        if not isinstance(name, str):
            raise CourseFileError(f"{where}: name must be a string, got {name!r}")
        teams.append(Team(entry["id"], tuple(m.strip() for m in members), name))
    return tuple(teams)


def check_against(course: Course, root: str | Path, roster_ids: list[str] | None = None) -> list[str]:
    """What the course file names that ``root`` or the roster does not have, one message each.

    An assignment needs ``assignments/<id>/``, a quiz or survey ``quizzes/<id>.md``;
    every team member must be on the roster (when ``roster_ids`` is given).
    """
    root = Path(root)
    problems = []
    for a in course.assessments:
        if a.kind == "assignment" and not (root / "assignments" / a.id).is_dir():
            problems.append(f"{course.path}: assessment {a.id!r} (assignment) has no folder assignments/{a.id}/")
        if a.kind in ("quiz", "survey") and not (root / "quizzes" / f"{a.id}.md").is_file():
            problems.append(f"{course.path}: assessment {a.id!r} ({a.kind}) has no file quizzes/{a.id}.md")
    if roster_ids is not None:
        known = {_fold(s) for s in roster_ids}
        for t in course.teams:
            for m in t.members:
                if _fold(m) not in known:
                    problems.append(f"{course.path}: team {t.id!r} names {m!r}, who is not on the roster")
    return problems


def load_course(root: str | Path) -> Course | None:
    """The course file of the instructor tree ``root``, or ``None`` when it has none."""
    path = Path(root) / COURSE_FILE
    if not path.is_file():
        return None
    return parse_course(path.read_text(encoding="utf-8"), path)
