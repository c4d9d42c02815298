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
  the file's two-digit prefix; blank lines and ``<!-- ... -->`` one-line
  comments are allowed anywhere outside a question's code block;
* each question starts with ``## id`` (``[a-z0-9][a-z0-9_-]*``, unique in the
  file), optionally followed by ``[multiple]``; its stem follows (Markdown,
  fenced code blocks allowed), then 2..8 choices ``- [ ] text`` / ``- [x]
  text`` (lettered a, b, c... in order), then the explanation, lines starting
  with ``>``;
* a single-answer question has exactly one ``[x]``; a ``[multiple]`` question
  has at least two (GIFT and Moodle turn a one-correct question into a
  single-answer one anyway).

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

_FILE_NAME = re.compile(r"^(\d{2})_[a-z0-9_]+$")
_QUESTION_HEAD = re.compile(r"^##\s+(\S+)(?:\s+\[(\w+)\])?\s*$")
_QUESTION_ID = re.compile(r"^[a-z0-9][a-z0-9_-]*$")
_CHOICE = re.compile(r"^- \[([ xX])\]\s+(\S.*)$")
_CHOICE_LIKE = re.compile(r"^\s*[-*]\s*\[")
_META = re.compile(r"^([a-z_]+):\s*(.*)$")
_LECTURE = re.compile(r"^(\d{2})\s+\S")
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

    @property
    def correct_letters(self) -> tuple[str, ...]:
        return tuple(c.letter for c in self.choices if c.correct)

    @property
    def letters(self) -> tuple[str, ...]:
        return tuple(c.letter for c in self.choices)

    def score(self, selected: set[str] | list[str] | tuple[str, ...]) -> float:
        """Score a selection: ``max(0, k_right/n_correct - k_wrong/n_wrong)``.

        Letters not in the question count as wrong choices.
        """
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

    @property
    def number(self) -> int:
        return int(self.lecture[:2])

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
        return h.hexdigest()[:16]


class _Builder:
    """Accumulates one question while lines arrive."""

    def __init__(self, qid: str, multiple: bool, line: int):
        self.id, self.multiple, self.line = qid, multiple, line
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
    if not file_match:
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
                err(lineno, f"bad question heading {line!r}; expected '## id' or '## id [multiple]'")
                current = None
                continue
            qid, flag = head.group(1), head.group(2)
            if not _QUESTION_ID.match(qid):
                err(lineno, f"question id {qid!r} must match [a-z0-9][a-z0-9_-]*")
            if flag is not None and flag != "multiple":
                err(lineno, f"unknown question flag [{flag}]; the only flag is [multiple]")
            current = _Builder(qid, flag == "multiple", lineno)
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
                if key != "lecture":
                    err(lineno, f"unknown field {key!r}; the only field is 'lecture: NN Lecture title'")
                elif key in meta:
                    err(lineno, f"'{key}' given twice (first on line {meta[key][1]})")
                else:
                    meta[key] = (value, lineno)
            elif not questions:
                err(lineno, f"unexpected line before the first question: {line!r}")
            continue
        # Inside a question.
        choice = _CHOICE.match(line)
        if line.startswith(">"):
            if not current.choices:
                err(lineno, f"question {current.id!r}: explanation before any choice")
            current.explanation.append(line[1:].strip())
        elif choice:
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
        elif current.choices or current.explanation:
            err(lineno, f"question {current.id!r}: unexpected text after the choices: "
                        f"{line.strip()!r} (the explanation lines start with '>')")
        else:
            current.stem.append(raw.rstrip())
            if line.strip().startswith("```"):
                current.in_fence = True

    if not title:
        err(1, "missing quiz title; the first line must be '# Title'")
    lecture = meta.get("lecture")
    if lecture is None:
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
    if len(built) < min_questions:
        err(None, f"the quiz has {len(built)} question(s); a weekly quiz needs at least {min_questions}")
    if problems:
        raise QuizFormatError(problems)
    return Quiz(name=name, title=title, lecture=lecture[0] if lecture else "",
                questions=tuple(built), path=path, source=text)


def parse_quiz(path: str | Path, min_questions: int = MIN_QUESTIONS) -> Quiz:
    """Read and validate ``path``; raise :class:`QuizFormatError` on any problem."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")  # tolerate a BOM from Windows editors
    except UnicodeDecodeError as exc:
        raise QuizFormatError([Problem(str(p), None, f"not UTF-8 text ({exc})")]) from None
    return parse_quiz_text(text, path=str(p), name=p.stem, min_questions=min_questions)


def quiz_files(paths: list[str | Path]) -> list[Path]:
    """Expand directories to their ``NN_*.md`` quiz files, sorted."""
    found: list[Path] = []
    for item in paths:
        p = Path(item)
        if p.is_dir():
            found += sorted(f for f in p.glob(f"[0-9][0-9]_*{QUIZ_SUFFIX}") if f.is_file())
        else:
            found.append(p)
    return found


def check_quizzes(paths: list[str | Path], min_questions: int = MIN_QUESTIONS) -> list[Problem]:
    """Validate every quiz file; return all problems (empty = all good)."""
    problems: list[Problem] = []
    files = quiz_files(paths)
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
