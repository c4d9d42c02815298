"""The weekly quizzes' plain-text format: parsing, validation and scoring.

A quiz is one Markdown-like file per lecture, ``quizzes/NN_name.md``, that an
instructor edits by hand and reviews in a diff::

    # Servo motors
    lecture: 02 Servo motors

    ## period
    A hobby servo's signal repeats at 50 Hz. How long is one period?

    - [ ] 2 ms
    - [x] 20 ms
    - [ ] 50 ms

    > 1 / 50 Hz = 0.02 s = 20 ms.

    ## pick-all [multiple]
    Which are true? (select all that apply)

    - [x] ...
    - [x] ...
    - [ ] ...

    > Explanation shown after answering.

Rules (each broken rule is reported as ``file:line: message``):

* the first line is ``# Title``; then ``lecture: NN Lecture title`` where NN is
  the file's two-digit prefix (an on-demand lecture's quiz, ``A_name.md``, has its
  capital letter instead: ``lecture: A Inverse kinematics``); blank lines and ``<!-- ... -->`` one-line
  comments are allowed anywhere outside a question's code block;
* each question starts with ``## id`` (``[a-z0-9][a-z0-9_-]*``, unique in the
  file), optionally followed by ``[multiple]``; its stem follows (Markdown,
  fenced code blocks allowed), then 2..8 choices ``- [ ] text`` / ``- [x]
  text`` (lettered a, b, c... in order), then the explanation, lines starting
  with ``>``;
* a single-answer question has exactly one ``[x]``; a ``[multiple]`` question
  has at least two (GIFT and Moodle turn a one-correct question into a
  single-answer one anyway).

**Surveys.** A file whose header says ``survey: Intro text`` instead of
``lecture: ...`` is a survey (``quizzes/survey.md``, any lower-case name): it is
never graded, and each of its questions is a **rating question**, ``## id
[rating]``, with no correct answer: either a numeric scale on a line of its
own after the stem, ``scale: 1-5`` (integers, the first the lowest), or 2..8
choices ``- [ ] text`` none of which is marked (the i-th choice is the value
i); an explanation is optional. A weekly quiz holds no rating question (it
would count for nothing) and a survey no graded one (see
:attr:`Question.values`, :meth:`Question.rating_value`)::

    # End-of-course survey
    survey: Rate each part of the course from 1 (lowest) to 5 (highest).

    ## groupwork [rating]
    Groupwork

    scale: 1-5

Scoring is the same everywhere (in-notebook grading, Moodle, GIFT): a correct
choice is worth ``1/n_correct``, a wrong one ``-1/n_wrong``; the question's
score is the sum, floored at 0. A single-answer question is therefore 1 or 0.

This module imports none of its siblings; they import it. The rest of the
quiz tooling: :mod:`.student` (student files with salted hashes, response
files), :mod:`umirobot_edu.ui.quiz_widget` (the notebook widget) and, the
instructor's, :mod:`umirobot_edu.instructor.quiz.grade` (CSV grades and
statistics), :mod:`umirobot_edu.instructor.quiz.export` (Moodle XML, GIFT)
and :mod:`umirobot_edu.instructor.quiz.cli` (``umirobot-edu quiz ...``).
"""
from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path

#: Choice letters, in order; at most this many choices per question.
CHOICE_LETTERS = "abcdefgh"
#: A weekly quiz has at least this many questions (``check --min-questions``).
MIN_QUESTIONS = 5
QUIZ_SUFFIX = ".md"

#: the quiz files' names: a weekly lecture's two-digit number, or an on-demand lecture's capital letter
QUIZ_NAME_GLOBS = ("[0-9][0-9]_*", "[A-Z]_*")
_FILE_NAME = re.compile(r"^(\d{2}|[A-Z])_[a-z0-9_]+$")
_SURVEY_NAME = re.compile(r"^[a-z][a-z0-9_]*$")
_SCALE = re.compile(r"^scale:\s*(\d+)\s*-\s*(\d+)\s*$")
#: the widest numeric scale a rating question may have
MAX_SCALE_POINTS = 11
_QUESTION_HEAD = re.compile(r"^##\s+(\S+)(?:\s+\[(\w+)\])?\s*$")
_QUESTION_ID = re.compile(r"^[a-z0-9][a-z0-9_-]*$")
_CHOICE = re.compile(r"^- \[([ xX])\]\s+(\S.*)$")
_CHOICE_LIKE = re.compile(r"^\s*[-*]\s*\[")
_META = re.compile(r"^([a-z_]+):\s*(.*)$")
_LECTURE = re.compile(r"^(\d{2}|[A-Z])\s+\S")
_COMMENT = re.compile(r"^\s*<!--.*-->\s*$")


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a quiz or response file, with where it is."""

    path: str
    line: int | None
    message: str

    def __str__(self) -> str:
        where = f"{self.path}:{self.line}" if self.line else self.path
        return f"{where}: {self.message}"


class QuizFormatError(ValueError):
    """A quiz file breaks the format; ``problems`` lists every broken rule."""

    def __init__(self, problems: list[Problem]):
        self.problems = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))


@dataclass(frozen=True)
class Choice:
    letter: str
    text: str
    correct: bool
    line: int


@dataclass(frozen=True)
class Question:
    id: str
    text: str
    choices: tuple[Choice, ...]
    multiple: bool
    explanation: str
    line: int
    #: a rating question (a survey's): no correct answer, see :attr:`values`
    rating: bool = False
    #: a rating question's numeric scale ``(lowest, highest)``; None for listed choices
    scale: tuple[int, int] | None = None

    @property
    def values(self) -> tuple[int, ...]:
        """A rating question's values: its scale's integers, or 1..n for its n listed choices."""
        if not self.rating:
            return ()
        if self.scale is not None:
            return tuple(range(self.scale[0], self.scale[1] + 1))
        return tuple(range(1, len(self.choices) + 1))

    def expected(self) -> str:
        """What a rating question accepts, said for a message ("a whole number from 1 to 5", ...)."""
        if self.scale is not None:
            return f"a whole number from {self.scale[0]} to {self.scale[1]}"
        return (f"one of the letters {', '.join(self.letters)} or the numbers 1..{len(self.choices)} "
                f"({'; '.join(f'{i} = {c.text}' for i, c in enumerate(self.choices, 1))})")

    def rating_value(self, answer) -> int:
        """The value of ``answer`` to a rating question, or ``ValueError`` naming what it accepts.

        A scale takes an integer within it (not a float, not a bool: ``4.5`` is refused, and so is
        the string ``"4"``); listed choices take a letter or the choice's number.
        """
        if not self.rating:
            raise ValueError(f"question {self.id!r} is not a rating question; it has a correct answer")
        if self.scale is None and isinstance(answer, str) and answer.strip().lower() in self.letters:
            return self.letters.index(answer.strip().lower()) + 1
        if isinstance(answer, bool) or not isinstance(answer, int) or answer not in self.values:
            raise ValueError(f"question {self.id!r}: {answer!r} is not on its scale; expected {self.expected()}")
        return answer

    @property
    def correct_letters(self) -> tuple[str, ...]:
        return tuple(c.letter for c in self.choices if c.correct)

    @property
    def letters(self) -> tuple[str, ...]:
        return tuple(c.letter for c in self.choices)

    def score(self, selected: set[str] | list[str] | tuple[str, ...]) -> float:
        """Score a selection: ``max(0, k_right/n_correct - k_wrong/n_wrong)``.

        Letters not in the question count as wrong choices. A rating question has no score.
        """
        if self.rating:
            raise ValueError(f"question {self.id!r} is a rating question: it has no correct answer to score")
        chosen = {str(x).strip().lower() for x in selected}
        right = set(self.correct_letters)
        if not self.multiple:  # one pick: all or nothing
            return 1.0 if chosen == right else 0.0
        n_wrong = max(len(self.choices) - len(right), 1)
        value = len(chosen & right) / len(right) - len(chosen - right) / n_wrong
        return max(0.0, round(value, 6))


@dataclass(frozen=True)
class Quiz:
    name: str  # the file's stem, e.g. "02_servo_motors"
    title: str
    lecture: str  # "02 Servo motors"
    questions: tuple[Question, ...]
    path: str = ""
    source: str = field(default="", repr=False, compare=False)
    #: "quiz" (graded, ``lecture:``) or "survey" (rating questions only, ``survey:``)
    kind: str = "quiz"
    #: a survey's introduction (its ``survey:`` line)
    intro: str = ""

    @property
    def is_survey(self) -> bool:
        return self.kind == "survey"

    @property
    def number(self) -> int | str:
        """The lecture's number (``2`` for ``"02 Servo motors"``), or an on-demand lecture's letter (``"A"``)."""
        head = self.lecture.split()[0]
        return int(head) if head.isdigit() else head

    def question(self, question_id: str) -> Question:
        for q in self.questions:
            if q.id == question_id:
                return q
        raise KeyError(f"quiz {self.name} has no question {question_id!r}")

    @property
    def digest(self) -> str:
        """Hash of what students see (ids, stems, choices), not of the key.

        A response file records it so grading can say when a student answered
        an older version of the quiz.
        """
        h = hashlib.sha256(self.name.encode())
        for q in self.questions:
            h.update(b"\0" + q.id.encode() + b"\0" + q.text.encode())
            for c in q.choices:
                h.update(b"\0" + c.text.encode())
            if q.scale is not None:
                h.update(f"\0scale {q.scale[0]}-{q.scale[1]}".encode())
        return h.hexdigest()[:16]


class _Builder:
    """Accumulates one question while lines arrive."""

    def __init__(self, qid: str, multiple: bool, line: int, rating: bool = False):
        self.id, self.multiple, self.line, self.rating = qid, multiple, line, rating
        self.scale: tuple[int, int] | None = None
        self.scale_line = 0
        self.stem: list[str] = []
        self.choices: list[Choice] = []
        self.explanation: list[str] = []
        self.in_fence = False


def parse_quiz_text(text: str, path: str = "<quiz>", name: str | None = None,
                    min_questions: int = MIN_QUESTIONS) -> Quiz:
    """Parse and validate a quiz; raise :class:`QuizFormatError` listing all problems.

    Parameters
    ----------
    text : str
        The file's content.
    path : str
        Used in messages (``path:line: ...``).
    name : str, optional
        The quiz name (file stem, ``NN_name``); defaults to ``path``'s stem.
    min_questions : int
        Fewer questions than this is an error.
    """
    name = name if name is not None else Path(path).stem
    problems: list[Problem] = []

    def err(line: int | None, message: str) -> None:
        problems.append(Problem(path, line, message))

    file_match = _FILE_NAME.match(name)
    # a survey names itself in its header (before its first question); its file has no lecture number
    head_lines = text.split("\n## ", 1)[0].splitlines()
    is_survey = any(line.strip().startswith("survey:") for line in head_lines)
    if is_survey:
        file_match = None
        if not _SURVEY_NAME.match(name):
            err(None, f"file name {name!r} should be lower-case words joined by _ (e.g. survey{QUIZ_SUFFIX})")
    elif not file_match:
        err(None, f"file name {name!r} should be NN_name{QUIZ_SUFFIX} "
                  "(two-digit lecture number, lower-case words joined by _)")
    title = ""
    meta: dict[str, tuple[str, int]] = {}
    questions: list[_Builder] = []
    current: _Builder | None = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.rstrip()
        if current is not None and current.in_fence:
            current.stem.append(raw.rstrip("\n"))
            if line.strip().startswith("```"):
                current.in_fence = False
            continue
        if not line.strip() or _COMMENT.match(line):
            if current is not None and current.stem and not current.choices:
                current.stem.append("")
            continue
        head = _QUESTION_HEAD.match(line)
        if line.startswith("## ") or line == "##":
            if not head:
                err(lineno, f"bad question heading {line!r}; expected '## id', '## id [multiple]' or "
                            "'## id [rating]'")
                current = None
                continue
            qid, flag = head.group(1), head.group(2)
            if not _QUESTION_ID.match(qid):
                err(lineno, f"question id {qid!r} must match [a-z0-9][a-z0-9_-]*")
            if flag is not None and flag not in ("multiple", "rating"):
                err(lineno, f"unknown question flag [{flag}]; the flags are [multiple] and [rating]")
            current = _Builder(qid, flag == "multiple", lineno, rating=flag == "rating")
            questions.append(current)
            continue
        if line.startswith("# ") and current is None and not questions:
            if title:
                err(lineno, "second '# Title' line; a quiz has one title")
            title = line[2:].strip()
            continue
        if current is None:
            m = _META.match(line)
            if not title:
                err(lineno, "the first line must be the quiz title, '# Title'")
                title = "?"
            if m and not questions:
                key, value = m.group(1), m.group(2).strip()
                if key not in ("lecture", "survey"):
                    err(lineno, f"unknown field {key!r}; a quiz has 'lecture: NN Lecture title', a survey "
                                "'survey: introduction'")
                elif key in meta:
                    err(lineno, f"'{key}' given twice (first on line {meta[key][1]})")
                else:
                    meta[key] = (value, lineno)
            elif not questions:
                err(lineno, f"unexpected line before the first question: {line!r}")
            continue
        # Inside a question.
        choice = _CHOICE.match(line)
        scale = _SCALE.match(line.strip()) if current.rating else None
        if scale:
            lo, hi = int(scale.group(1)), int(scale.group(2))
            if current.scale is not None:
                err(lineno, f"question {current.id!r}: a second scale line (first on line {current.scale_line})")
            elif current.choices:
                err(lineno, f"question {current.id!r}: a scale and listed choices; give one of them")
            elif not lo < hi or hi - lo + 1 > MAX_SCALE_POINTS:
                err(lineno, f"question {current.id!r}: scale {lo}-{hi}; expected LOW-HIGH with LOW < HIGH and at "
                            f"most {MAX_SCALE_POINTS} points, e.g. 'scale: 1-5'")
            else:
                current.scale, current.scale_line = (lo, hi), lineno
        elif line.startswith(">"):
            if not current.choices and current.scale is None:
                err(lineno, f"question {current.id!r}: explanation before any choice")
            current.explanation.append(line[1:].strip())
        elif choice:
            if current.scale is not None:
                err(lineno, f"question {current.id!r}: listed choices after a scale line; give one of them")
            if current.explanation:
                err(lineno, f"question {current.id!r}: choice after the explanation; "
                            "choices come before the '>' lines")
            index = len(current.choices)
            letter = CHOICE_LETTERS[index] if index < len(CHOICE_LETTERS) else "?"
            current.choices.append(Choice(letter, choice.group(2).strip(),
                                          choice.group(1) in "xX", lineno))
        elif _CHOICE_LIKE.match(line):
            err(lineno, f"question {current.id!r}: malformed choice {line.strip()!r}; "
                        "write '- [ ] text' or '- [x] text'")
        elif current.choices or current.explanation or current.scale is not None:
            err(lineno, f"question {current.id!r}: unexpected text after the choices: "
                        f"{line.strip()!r} (the explanation lines start with '>')")
        else:
            current.stem.append(raw.rstrip())
            if line.strip().startswith("```"):
                current.in_fence = True

    if not title:
        err(1, "missing quiz title; the first line must be '# Title'")
    lecture = meta.get("lecture")
    survey = meta.get("survey")
    if survey is not None and lecture is not None:
        err(survey[1], "both 'lecture:' and 'survey:'; a file is a weekly quiz or a survey, not both")
    if survey is not None:
        if not survey[0]:
            err(survey[1], "'survey:' needs its introduction, e.g. 'survey: Rate each part of the course'")
    elif lecture is None:
        err(None, "missing 'lecture: NN Lecture title' line (every quiz names its lecture)")
    else:
        lm = _LECTURE.match(lecture[0])
        if not lm:
            err(lecture[1], f"lecture {lecture[0]!r} should be 'NN Lecture title', e.g. '02 Servo motors'")
        elif file_match and lm.group(1) != file_match.group(1):
            err(lecture[1], f"lecture number {lm.group(1)} does not match the file name's "
                            f"prefix {file_match.group(1)}")

    built: list[Question] = []
    seen: dict[str, int] = {}
    for b in questions:
        if b.in_fence:
            err(b.line, f"question {b.id!r}: code block opened with ``` is never closed")
        if b.id in seen:
            err(b.line, f"duplicate question id {b.id!r} (first on line {seen[b.id]})")
        else:
            seen[b.id] = b.line
        stem = "\n".join(b.stem).strip()
        if not stem:
            err(b.line, f"question {b.id!r} has no text before its choices")
        if survey is not None and not b.rating:
            err(b.line, f"question {b.id!r}: a survey's questions are rating questions ('## {b.id} [rating]')")
        if b.rating:
            if survey is None:
                err(b.line, f"question {b.id!r} is a rating question (no correct answer) in a weekly quiz, where "
                            "it would count for nothing; put it in a survey file ('survey: ...' header)")
            _check_rating(b, err)
            built.append(Question(b.id, stem, tuple(b.choices), False, "\n".join(b.explanation).strip(), b.line,
                                  rating=True, scale=b.scale))
            continue
        n_choices, n_correct = len(b.choices), sum(c.correct for c in b.choices)
        if n_choices < 2:
            err(b.line, f"question {b.id!r} has {n_choices} choice(s); it needs at least 2")
        if n_choices > len(CHOICE_LETTERS):
            err(b.choices[len(CHOICE_LETTERS)].line,
                f"question {b.id!r} has {n_choices} choices; at most {len(CHOICE_LETTERS)}")
        if b.multiple and n_choices >= 2 and n_correct < 2:
            err(b.line, f"question {b.id!r} is [multiple] but has {n_correct} correct choice(s) "
                        "marked [x]; mark at least two, or drop [multiple]")
        if not b.multiple and n_choices >= 2 and n_correct != 1:
            hint = "add [multiple] to the heading" if n_correct > 1 else "mark the right one [x]"
            err(b.line, f"question {b.id!r} needs exactly one correct choice marked [x], "
                        f"has {n_correct}; {hint}")
        if b.multiple and n_choices >= 2 and n_correct == n_choices:
            err(b.line, f"question {b.id!r}: every choice is marked correct; add a wrong one")
        texts: dict[str, int] = {}
        for c in b.choices:
            key = c.text.casefold()
            if key in texts:
                err(c.line, f"question {b.id!r}: choice repeats line {texts[key]}")
            texts.setdefault(key, c.line)
        explanation = "\n".join(b.explanation).strip()
        if not explanation:
            err(b.line, f"question {b.id!r} has no explanation; add lines starting with '>'")
        built.append(Question(b.id, stem, tuple(b.choices), b.multiple, explanation, b.line))
    if survey is not None and not built:
        err(None, "the survey has no question; add '## id [rating]' questions")
    if survey is None and len(built) < min_questions:
        err(None, f"the quiz has {len(built)} question(s); a weekly quiz needs at least {min_questions}")
    if problems:
        raise QuizFormatError(problems)
    return Quiz(name=name, title=title, lecture=lecture[0] if lecture else "",
                questions=tuple(built), path=path, source=text, kind="survey" if survey is not None else "quiz",
                intro=survey[0] if survey is not None else "")


def _check_rating(b: _Builder, err) -> None:
    """A rating question's own rules: a scale or 2..8 unmarked choices, never a correct one."""
    if b.multiple:
        err(b.line, f"question {b.id!r}: [rating] and [multiple] do not mix")
    if b.scale is None and len(b.choices) < 2:
        err(b.line, f"question {b.id!r} is a rating question with neither a scale ('scale: 1-5') nor at least 2 "
                    "listed choices")
    if len(b.choices) > len(CHOICE_LETTERS):
        err(b.choices[len(CHOICE_LETTERS)].line, f"question {b.id!r} has {len(b.choices)} choices; at most "
                                                 f"{len(CHOICE_LETTERS)}")
    for c in b.choices:
        if c.correct:
            err(c.line, f"question {b.id!r}: a rating question has no correct answer; write '- [ ] {c.text}'")


def parse_quiz(path: str | Path, min_questions: int = MIN_QUESTIONS) -> Quiz:
    """Read and validate ``path``; raise :class:`QuizFormatError` on any problem."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")  # tolerate a BOM from Windows editors
    except UnicodeDecodeError as exc:
        raise QuizFormatError([Problem(str(p), None, f"not UTF-8 text ({exc})")]) from None
    return parse_quiz_text(text, path=str(p), name=p.stem, min_questions=min_questions)


def quiz_files(paths: list[str | Path], surveys: bool = False) -> list[Path]:
    """Expand directories to their ``NN_*.md`` quiz files, sorted."""
    found: list[Path] = []
    for item in paths:
        p = Path(item)
        if p.is_dir():
            found += sorted(f for pattern in QUIZ_NAME_GLOBS for f in p.glob(f"{pattern}{QUIZ_SUFFIX}") if f.is_file())
            if surveys:  # left out unless asked for: grading, exports and student files want the weekly ones
                found += sorted(f for f in p.glob(f"survey*{QUIZ_SUFFIX}") if f.is_file())
        else:
            found.append(p)
    return found


def check_quizzes(paths: list[str | Path], min_questions: int = MIN_QUESTIONS,
                  surveys: bool = False) -> list[Problem]:
    """Validate every quiz file (and survey file, when ``surveys``); return all problems (empty = all good)."""
    problems: list[Problem] = []
    files = quiz_files(paths, surveys)
    if not files:
        problems.append(Problem(", ".join(map(str, paths)), None, "no quiz files (NN_name.md) found"))
    for f in files:
        if not f.is_file():
            problems.append(Problem(str(f), None, "no such file"))
            continue
        try:
            parse_quiz(f, min_questions=min_questions)
        except QuizFormatError as exc:
            problems += exc.problems
    return problems


def load_quizzes(paths: list[str | Path], min_questions: int = MIN_QUESTIONS) -> list[Quiz]:
    """Parse every quiz in ``paths`` (files or directories); raise on any problem."""
    problems = check_quizzes(paths, min_questions)
    if problems:
        raise QuizFormatError(problems)
    return [parse_quiz(f, min_questions) for f in quiz_files(paths)]
