"""Grade quiz response files into a CSV, with statistics per question.

Tolerant by design, silent never: a malformed file, a file for another quiz,
a second file for the same student, an unknown question or letter is listed
in :attr:`GradeReport.problems` (and printed by the CLI); whatever can be
graded still is. Two files of one student are merged (union of attempts by
id), so a re-sent or copied file cannot lose or double an attempt.
"""
from __future__ import annotations

import csv
import io
import json
import os
import sys
from collections import Counter
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from .format import Problem, Quiz, parse_quiz
from .student import RESPONSE_FORMAT, attempt_order, selection_key, write_atomic


@dataclass
class StudentGrade:
    student: str
    scores: dict[str, float | None]  # question id -> score, None = not answered
    files: list[str]
    notes: list[str] = field(default_factory=list)
    selections: dict[str, str] = field(default_factory=dict)  # question id -> "a,c"

    @property
    def total(self) -> float:
        return round(sum(s for s in self.scores.values() if s is not None), 6)


@dataclass
class QuestionStats:
    question: str
    answered: int
    correct: int  # full marks
    mean_score: float  # over students who answered
    common_wrong: str  # most frequent wrong selection, e.g. "b" or "a,c"


@dataclass
class GradeReport:
    quiz: Quiz
    grades: list[StudentGrade]
    problems: list[Problem]
    stats: list[QuestionStats]

    def grades_csv(self) -> str:
        out = io.StringIO()
        w = csv.writer(out, lineterminator="\n")
        ids = [q.id for q in self.quiz.questions]
        w.writerow(["student", "score", "max_score", *ids, "files", "notes"])
        for g in self.grades:
            cells = ["" if g.scores[i] is None else _fmt(g.scores[i]) for i in ids]
            w.writerow([g.student, _fmt(g.total), len(ids), *cells,
                        ";".join(g.files), " | ".join(g.notes)])
        return out.getvalue()

    def stats_csv(self) -> str:
        out = io.StringIO()
        w = csv.writer(out, lineterminator="\n")
        w.writerow(["question", "students", "answered", "correct", "percent_correct",
                    "mean_score", "most_common_wrong"])
        n = len(self.grades)
        for s in self.stats:
            pct = f"{100.0 * s.correct / n:.1f}" if n else ""
            w.writerow([s.question, n, s.answered, s.correct, pct, _fmt(s.mean_score), s.common_wrong])
        return out.getvalue()


def _fmt(x: float) -> str:
    return f"{x:.4f}".rstrip("0").rstrip(".") if x != int(x) else str(int(x))


def _response_files(paths) -> list[Path]:
    files: list[Path] = []
    for item in paths:
        p = Path(item)
        files += sorted(f for f in p.glob("*.json") if f.is_file()) if p.is_dir() else [p]
    return files


def _read_response(path: Path, quiz: Quiz, problems: list[Problem]) -> dict | None:
    """Load one response file, or record why not and return None."""
    def bad(msg: str) -> None:
        problems.append(Problem(str(path), None, f"{msg}; file not graded"))

    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        bad("no such file")
        return None
    except (OSError, UnicodeDecodeError) as exc:
        bad(f"cannot read ({exc})")
        return None
    except json.JSONDecodeError as exc:
        problems.append(Problem(str(path), exc.lineno, f"not valid JSON ({exc.msg}); file not graded"))
        return None
    if not isinstance(data, dict) or data.get("format") != RESPONSE_FORMAT:
        bad(f"not a quiz response file (expected \"format\": \"{RESPONSE_FORMAT}\")")
        return None
    student = data.get("student")
    if not isinstance(student, str) or not student.strip():
        bad("no student id in the file")
        return None
    if data.get("quiz") != quiz.name:
        bad(f"answers quiz {data.get('quiz')!r}, not {quiz.name!r}")
        return None
    if not isinstance(data.get("attempts"), list):
        bad("'attempts' is missing or not a list")
        return None
    if data.get("digest") != quiz.digest:
        problems.append(Problem(str(path), None, f"student {student!r} answered another version of "
                                "this quiz (digest differs); graded against the current one"))
    return data


def _valid_attempts(path: Path, data: dict, quiz: Quiz, problems: list[Problem]) -> list[dict]:
    ids = {q.id for q in quiz.questions}
    kept = []
    for i, a in enumerate(data["attempts"]):
        where = f"attempt {i + 1}"
        if not isinstance(a, dict) or not isinstance(a.get("id"), str):
            problems.append(Problem(str(path), None, f"{where}: not an attempt object with an id; skipped"))
            continue
        if a.get("question") not in ids:
            problems.append(Problem(str(path), None,
                                    f"{where}: unknown question {a.get('question')!r}; skipped"))
            continue
        choices = a.get("choices")
        if not isinstance(choices, list) or not all(isinstance(c, str) for c in choices):
            problems.append(Problem(str(path), None, f"{where}: 'choices' is not a list of letters; skipped"))
            continue
        letters = set(quiz.question(a["question"]).letters)
        unknown = sorted(set(c.lower() for c in choices) - letters)
        if unknown:
            problems.append(Problem(str(path), None, f"{where}: question {a['question']!r} has no "
                                    f"choice {', '.join(unknown)}; counted as wrong"))
        kept.append(a)
    return kept


def grade_responses(quiz: Quiz, paths, policy: str = "first") -> GradeReport:
    """Grade response files (or directories of them) against ``quiz``.

    Parameters
    ----------
    policy : {"first", "last"}
        Which attempt per question counts. ``first`` (default) suits the
        notebook widget, which gives feedback at once and lets students retry.
    """
    if policy not in ("first", "last"):
        raise ValueError(f"policy must be 'first' or 'last', not {policy!r}")
    problems: list[Problem] = []
    by_student: dict[str, dict] = {}
    files = _response_files(paths)
    if not files:
        problems.append(Problem(", ".join(map(str, paths)), None, "no response files found"))
    for path in files:
        data = _read_response(path, quiz, problems)
        if data is None:
            continue
        student = data["student"].strip()
        entry = by_student.setdefault(student, {"files": [], "attempts": {}, "notes": []})
        if data.get("digest") != quiz.digest:
            entry["notes"].append(f"{path.name}: older quiz version")
        attempts = _valid_attempts(path, data, quiz, problems)
        if entry["files"]:
            new = [a for a in attempts if a["id"] not in entry["attempts"]]
            kind = "an exact duplicate" if not new else f"merged ({len(new)} new attempt(s))"
            problems.append(Problem(str(path), None, f"second response file for student {student!r} "
                                    f"(also {', '.join(entry['files'])}): {kind}"))
        entry["files"].append(str(path))
        for a in attempts:
            entry["attempts"].setdefault(a["id"], a)

    grades = []
    for student in sorted(by_student):
        entry = by_student[student]
        ordered = sorted(entry["attempts"].values(), key=attempt_order)
        chosen: dict[str, dict] = {}
        for a in ordered:
            if policy == "last" or a["question"] not in chosen:
                chosen[a["question"]] = a
        scores = {q.id: (q.score(chosen[q.id]["choices"]) if q.id in chosen else None)
                  for q in quiz.questions}
        notes = ([f"{len(entry['files'])} files merged"] if len(entry["files"]) > 1 else []) + entry["notes"]
        selections = {qid: selection_key(a["choices"]) for qid, a in chosen.items()}
        grades.append(StudentGrade(student, scores, entry["files"], notes, selections))
    return GradeReport(quiz, grades, problems, _statistics(quiz, grades))


def _statistics(quiz: Quiz, grades: list[StudentGrade]) -> list[QuestionStats]:
    stats = []
    for q in quiz.questions:
        answered = [g for g in grades if g.scores[q.id] is not None]
        correct = sum(1 for g in answered if g.scores[q.id] == 1.0)
        mean = sum(g.scores[q.id] for g in answered) / len(answered) if answered else 0.0
        wrong = Counter(g.selections[q.id] for g in answered if g.scores[q.id] != 1.0)
        common = wrong.most_common(1)[0][0] if wrong else ""
        stats.append(QuestionStats(q.id, len(answered), correct, round(mean, 4), common))
    return stats


def _keep_previous(path: Path, text: str) -> Path | None:
    """Rename an existing, different ``path`` to ``path.bak-TIMESTAMP`` (grades are never lost)."""
    if not path.exists() or path.read_text(encoding="utf-8", errors="replace") == text:
        return None
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S%f")
    backup = path.with_name(f"{path.name}.bak-{stamp}")
    os.replace(path, backup)
    return backup


def grade_cli(args) -> int:
    """Body of ``umirobot-edu quiz grade``; exit 1 when problems were reported."""
    quiz = parse_quiz(args.quiz, min_questions=1)
    report = grade_responses(quiz, args.responses, policy=args.policy)
    out = Path(args.output or f"{quiz.name}-grades.csv")
    stats = Path(args.stats or out.with_name(out.stem.removesuffix("-grades") + "-stats.csv"))
    for path, text in ((out, report.grades_csv()), (stats, report.stats_csv())):
        kept = _keep_previous(path, text)
        if kept:
            print(f"previous {path.name} differed; kept as {kept}")
        write_atomic(path, text)
    print(f"graded {len(report.grades)} student(s) -> {out}; statistics -> {stats}")
    for s in report.stats:
        print(f"  {s.question:<24} {s.correct}/{len(report.grades)} correct")
    for prob in report.problems:
        print(f"problem: {prob}", file=sys.stderr)
    if report.problems:
        print(f"{len(report.problems)} problem(s) reported above; nothing was dropped silently",
              file=sys.stderr)
        return 1
    return 0

