"""Grade quiz response files into a CSV, with statistics per question.

Tolerant by design, silent never: a malformed file, a file for another quiz,
a second file for the same student, an unknown question or letter is listed
in :attr:`GradeReport.problems` (and printed by the CLI); whatever can be
graded still is. Two files of one student (same normalised id) are merged
(union of attempts by id), so a re-sent or copied file cannot lose or double
an attempt.

With the students' keys (``keys``, from ``quiz keys``) every file's HMAC chain
is checked (:func:`.keys.verify_chain`): a forged file, an edited, removed or
reordered attempt is named in the student's notes and the attempts from it on
are not counted. Files signed by the quiz server are checked with its key
(``server_key``) and marked as vouched for. Without keys nothing is checked and
the ``verified`` column says so.

A hub-graded folder (``server_key`` without ``keys``) counts only attempts the
server signed: an unsigned file, or one signed by anyone else, is named in the
notes and not counted. A forged file (signed with one student's key, naming
another) is named in both students' notes, and the signer's row is the one
marked ``FAILED``: the key that signed it is the one to ask about.
"""
from __future__ import annotations

import json
import os
from collections import Counter
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from umirobot_edu.course.quiz.format import Problem, Quiz
from umirobot_edu.course.quiz.keys import normalise_id
from umirobot_edu.course.quiz.student import RESPONSE_FORMAT, attempt_order, parse_time, selection_key
from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.instructor.grading.csv_safe import csv_text
from umirobot_edu.instructor.quiz.keys import verify_chain


@dataclass
class StudentGrade:
    student: str
    scores: dict[str, float | None]  # question id -> score, None = not answered
    files: list[str]
    notes: list[str] = field(default_factory=list)
    selections: dict[str, str] = field(default_factory=dict)  # question id -> "a,c"
    verified: str = "not checked"  # "key", "server", "FAILED", "no key" (unsigned) or "not checked" (no keys given)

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

    def grades_csv(self, bom: bool = False) -> str:
        """One row per student; cells a student controls are escaped against formulas."""
        ids = [q.id for q in self.quiz.questions]
        rows = [["student", "score", "max_score", *ids, "verified", "files", "notes"]]
        for g in self.grades:
            cells = ["" if g.scores[i] is None else _fmt(g.scores[i]) for i in ids]
            rows.append([g.student, _fmt(g.total), len(ids), *cells, g.verified,
                         ";".join(g.files), " | ".join(g.notes)])
        return csv_text(rows, bom)

    def stats_csv(self, bom: bool = False) -> str:
        rows = [["question", "students", "answered", "correct", "percent_correct",
                 "mean_score", "most_common_wrong"]]
        n = len(self.grades)
        for s in self.stats:
            pct = f"{100.0 * s.correct / n:.1f}" if n else ""
            rows.append([s.question, n, s.answered, s.correct, pct, _fmt(s.mean_score), s.common_wrong])
        return csv_text(rows, bom)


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
        if parse_time(a.get("time")) is None:
            problems.append(Problem(str(path), None, f"{where}: time {a.get('time')!r} is not ISO 8601; "
                                    "skipped"))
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


def grade_responses(quiz: Quiz, paths, policy: str = "first", keys: dict[str, bytes] | None = None,
                    server_key: bytes | None = None) -> GradeReport:
    """Grade response files (or directories of them) against ``quiz``.

    Parameters
    ----------
    policy : {"first", "last"}
        Which attempt per question counts. ``first`` (default) suits the
        notebook widget, which gives feedback at once and lets students retry.
    keys : dict, optional
        ``{normalised student id: key}`` (:func:`.keys.load_keys`): check every
        file's chain and count only verified attempts.
    server_key : bytes, optional
        The quiz server's key: files it signed are accepted as vouched for.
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
        student = normalise_id(data["student"])
        entry = by_student.setdefault(student, _entry(data["student"].strip()))
        entry["shown"] = entry["shown"] or data["student"].strip()
        if data.get("digest") != quiz.digest:
            entry["notes"].append(f"{path.name}: older quiz version")
        if keys is not None and _unsigned(data):
            # nobody signed it: the student answered without an installed key (not a forgery: nothing to
            # blame a key for), told apart so the instructor can send the key instead of asking about fraud
            why = (f"not counted: {path.name} is unsigned (no quiz key was installed when answering; "
                   "the student installs theirs with 'umirobot-edu quiz install-key TOKEN')")
            entry["verified"].append("no key")
            entry["notes"].append(why)
            problems.append(Problem(str(path), None, f"student {data['student']!r}: {why}"))
            data = dict(data, attempts=[])
        elif server_key is not None and keys is None and data.get("signer") != "server":
            # a hub-graded folder: what the server did not sign is nobody's word but the file's
            why = (f"not counted: {path.name} is not signed by the quiz server (signer "
                   f"{data.get('signer', 'none')!r}); with --server-key only the server's attempts count")
            entry["verified"].append("FAILED")
            entry["notes"].append(why)
            problems.append(Problem(str(path), None, f"student {data['student']!r}: {why}"))
            data = dict(data, attempts=[])
        elif keys is not None or data.get("signer") == "server" and server_key is not None:
            check = verify_chain(data, quiz.name, (keys or {}).get(student), server_key, all_keys=keys)
            entry["notes"] += [f"{path.name}: {n}" for n in check.notes]
            if check.signer is not None and check.signer != student:
                # a forgery: the file is not this student's doing; the holder of the signing key is asked
                entry["verified"].append("forged")
                blamed = by_student.setdefault(check.signer, _entry(check.signer))
                blamed["verified"].append("FAILED")
                blamed["notes"].append(f"{path.name}: this key signed a file naming {data['student']!r} "
                                       "(a forgery); not counted for anyone")
                problems.append(Problem(str(path), None, f"names {data['student']!r} but is signed with the key "
                                        f"of {check.signer!r} (forged); not counted"))
            else:
                entry["verified"].append(check.verified)
                if check.verified == "FAILED":
                    problems.append(Problem(str(path), None, f"student {data['student']!r}: "
                                            + "; ".join(check.notes)))
            data = dict(data, attempts=data["attempts"][:check.counted])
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
        # a file forged by someone else does not mark its victim; with nothing else verified, FAILED
        marks = set(entry["verified"])
        own = marks - {"forged"}
        signed = own - {"no key"}
        # "no key" only when no file of theirs is signed: an unsigned file beside signed ones is not theirs
        mixed = "no key" in own and bool(signed)
        verified = ("FAILED" if "FAILED" in marks or (marks and not own) or mixed else
                    "no key" if own == {"no key"} else
                    "server" if signed == {"server"} else "key" if signed else "not checked")
        grades.append(StudentGrade(entry["shown"], scores, entry["files"], notes, selections, verified))
    return GradeReport(quiz, grades, problems, _statistics(quiz, grades))


def _unsigned(data: dict) -> bool:
    """A file no key touched: no signer, no seal, no attempt with a MAC (the widget without a key)."""
    attempts = data.get("attempts") or []
    return ("signer" not in data and "chain" not in data
            and not any(isinstance(a, dict) and "mac" in a for a in attempts))


def _entry(shown: str) -> dict:
    """One student's collected files, attempts, notes and verification marks."""
    return {"files": [], "attempts": {}, "notes": [], "verified": [], "shown": shown}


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


def keep_previous(path: Path, data: str | bytes) -> Path | None:
    """Rename an existing ``path`` whose bytes differ from ``data``'s (text: as UTF-8) to ``path.bak-TIMESTAMP``.

    Returns the backup's path, or ``None`` when there was nothing to keep
    (no file, or the same bytes): grades are never lost to a re-run. Bytes, not
    text, are compared: a file saved again by a spreadsheet (CRLF line ends, another
    encoding) is a different file, and is kept.
    """
    new = data.encode("utf-8") if isinstance(data, str) else data
    if not path.exists() or path.read_bytes() == new:
        return None
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S%f")
    backup = path.with_name(f"{path.name}.bak-{stamp}")
    os.replace(path, backup)
    return backup


def save_report(report: GradeReport, grades_path: str | Path,
                stats_path: str | Path, bom: bool = False) -> dict[Path, Path | None]:
    """Write the grades CSV and the statistics CSV, each atomically.

    A previous file with different content is kept first (see
    :func:`keep_previous`). Returns ``{written path: its backup or None}``.
    """
    kept: dict[Path, Path | None] = {}
    for path, text in ((Path(grades_path), report.grades_csv(bom)), (Path(stats_path), report.stats_csv(bom))):
        kept[path] = keep_previous(path, text)
        write_atomic(path, text)
    return kept
