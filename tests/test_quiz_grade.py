"""Grading: CSV and statistics; duplicate and malformed response files are reported."""
from __future__ import annotations

import csv
import io
import json
import shutil
from datetime import datetime, timedelta, timezone
from pathlib import Path

import pytest

from umirobot_edu.course.quiz import format as qz
from umirobot_edu.course.quiz import student as qs
from umirobot_edu.instructor.quiz import cli as quiz_cli
from umirobot_edu.instructor.quiz import grade as qg

REPO = Path(__file__).resolve().parents[1]
QUIZ_PATH = REPO / "quizzes" / "02_servo_motors.md"
T0 = datetime(2026, 12, 1, 9, 0, tzinfo=timezone.utc)


@pytest.fixture(scope="module")
def quiz():
    return qz.parse_quiz(QUIZ_PATH)


def wrong_of(q):
    return next(x for x in q.letters if x not in q.correct_letters)


def write_response(path, quiz, student, answers, start=T0):
    """answers: list of (question id, letters) in order of answering."""
    attempts = [qs.new_attempt(qid, letters, when=start + timedelta(seconds=i))
                for i, (qid, letters) in enumerate(answers)]
    qs.save_responses(path, quiz.name, quiz.digest, student, attempts)
    return attempts


@pytest.fixture()
def class_dir(tmp_path, quiz):
    """Three good students, one duplicate copy, one re-sent file, five broken files."""
    d = tmp_path / "responses"
    every = [(q.id, q.correct_letters) for q in quiz.questions]
    write_response(d / "ada.json", quiz, "ada", every)  # full marks
    period = quiz.question("period")
    # bob: wrong first, then right: the first attempt counts.
    write_response(d / "bob.json", quiz, "bob", [("period", [wrong_of(period)]), ("period", ["b"])])
    write_response(d / "cy.json", quiz, "cy", [("why-slew", ["a"])])  # half of a multiple
    shutil.copy(d / "ada.json", d / "ada-copy.json")  # exact duplicate
    # cy re-sends from another machine with one more attempt: merged, reported.
    write_response(d / "cy-laptop.json", quiz, "cy", [("period", ["b"])], start=T0 + timedelta(hours=1))
    (d / "broken.json").write_text('{"format": "umirobot-edu-quiz-responses", "student": ', encoding="utf-8")
    (d / "notes.json").write_text('{"hello": "world"}', encoding="utf-8")
    (d / "nobody.json").write_text(json.dumps({"format": qs.RESPONSE_FORMAT, "quiz": quiz.name,
                                               "attempts": []}), encoding="utf-8")
    other = qz.parse_quiz(REPO / "quizzes" / "03_electronics_and_arduino.md")
    write_response(d / "dee-wrong-quiz.json", other, "dee", [("pull-up", ["a"])])
    write_response(d / "eve.json", quiz, "eve", [("no-such-question", ["a"]), ("period", ["z"])])
    return d


def test_grades_and_problems(class_dir, quiz):
    report = qg.grade_responses(quiz, [class_dir])
    by_student = {g.student: g for g in report.grades}
    assert sorted(by_student) == ["ada", "bob", "cy", "eve"]
    n = len(quiz.questions)
    assert by_student["ada"].total == n
    assert by_student["bob"].scores["period"] == 0.0  # first attempt was wrong
    assert by_student["bob"].scores["pulse-at-zero"] is None
    # cy: "a" is one of two correct choices in why-slew, no wrong one: 1/2. Plus period from laptop.
    assert by_student["cy"].scores["why-slew"] == pytest.approx(0.5)
    assert by_student["cy"].scores["period"] == 1.0
    assert by_student["cy"].total == pytest.approx(1.5)
    assert by_student["eve"].scores["period"] == 0.0  # letter z is counted wrong
    assert "2 files merged" in by_student["cy"].notes[0]

    text = "\n".join(str(p) for p in report.problems)
    for name, words in [("broken.json", "not valid JSON"), ("notes.json", "not a quiz response file"),
                        ("nobody.json", "no student id"), ("dee-wrong-quiz.json", "answers quiz"),
                        ("ada-copy.json", "exact duplicate"), ("cy-laptop.json", "merged (1 new"),
                        ("eve.json", "unknown question 'no-such-question'"),
                        ("eve.json", "has no choice z")]:
        # The path or, for a duplicate, the message names the file (sort order decides which is second).
        assert any(name in str(p) and words in p.message for p in report.problems), (name, words, text)
    # Every file given is accounted for: graded for a student or named in a problem.
    graded = {Path(f).name for g in report.grades for f in g.files}
    reported = {Path(p.path).name for p in report.problems}
    assert {f.name for f in class_dir.iterdir()} <= graded | reported


def test_csv_and_statistics(class_dir, quiz):
    report = qg.grade_responses(quiz, [class_dir])
    rows = list(csv.DictReader(io.StringIO(report.grades_csv())))
    assert [r["student"] for r in rows] == ["ada", "bob", "cy", "eve"]
    assert rows[0]["score"] == str(len(quiz.questions)) and rows[0]["max_score"] == str(len(quiz.questions))
    assert rows[2]["why-slew"] == "0.5" and rows[1]["pulse-at-zero"] == ""
    assert "ada-copy.json" in rows[0]["files"]
    stats = {r["question"]: r for r in csv.DictReader(io.StringIO(report.stats_csv()))}
    # period: ada right, bob wrong (first), cy right, eve wrong -> 2 of 4.
    assert stats["period"]["answered"] == "4" and stats["period"]["correct"] == "2"
    assert stats["period"]["percent_correct"] == "50.0"
    assert stats["period"]["most_common_wrong"] in {wrong_of(quiz.question("period")), "z"}
    assert stats["why-slew"]["correct"] == "1" and stats["why-slew"]["mean_score"] == "0.75"
    assert stats["pulse-at-zero"]["answered"] == "1"


def test_policy_last(class_dir, quiz):
    report = qg.grade_responses(quiz, [class_dir], policy="last")
    bob = next(g for g in report.grades if g.student == "bob")
    assert bob.scores["period"] == 1.0
    with pytest.raises(ValueError, match="policy"):
        qg.grade_responses(quiz, [class_dir], policy="best")


def test_older_quiz_version_is_reported(tmp_path, quiz):
    path = tmp_path / "old.json"
    qs.save_responses(path, quiz.name, "0000", "fay", [qs.new_attempt("period", ["b"])])
    report = qg.grade_responses(quiz, [path])
    assert report.grades[0].scores["period"] == 1.0
    assert any("another version" in p.message for p in report.problems)
    assert "old.json: older quiz version" in report.grades_csv()


def test_missing_inputs_are_reported(tmp_path, quiz):
    report = qg.grade_responses(quiz, [tmp_path / "nothing-here.json"])
    assert report.grades == [] and "no such file" in report.problems[0].message
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no response files" in qg.grade_responses(quiz, [empty]).problems[0].message


def test_cli_grade(class_dir, tmp_path, capsys, quiz):
    out = tmp_path / "week02-grades.csv"
    code = quiz_cli.cli("quiz", ["grade", str(QUIZ_PATH), str(class_dir), "-o", str(out)])
    captured = capsys.readouterr()
    assert code == 1  # problems were reported
    assert "broken.json" in captured.err and "nothing was dropped silently" in captured.err
    assert out.is_file() and (tmp_path / "week02-stats.csv").is_file()
    assert "ada" in out.read_text()
    clean = tmp_path / "clean"
    write_response(clean / "ada.json", quiz, "ada", [("period", ["b"])])
    assert quiz_cli.cli("quiz", ["grade", str(QUIZ_PATH), str(clean / "ada.json"),
                           "-o", str(tmp_path / "g.csv"), "--stats", str(tmp_path / "s.csv")]) == 0
    assert (tmp_path / "s.csv").read_text().startswith("question,")
    # Re-grading after an edit of the CSV keeps the edited file as a backup.
    (tmp_path / "g.csv").write_text("hand-edited\n")
    quiz_cli.cli("quiz", ["grade", str(QUIZ_PATH), str(clean), "-o", str(tmp_path / "g.csv"),
                    "--stats", str(tmp_path / "s.csv")])
    backups = list(tmp_path.glob("g.csv.bak-*"))
    assert len(backups) == 1 and backups[0].read_text() == "hand-edited\n"
    assert "kept as" in capsys.readouterr().out
    # the same grades saved again by a spreadsheet (CRLF line ends): another file, kept too
    graded = (tmp_path / "g.csv").read_bytes()
    (tmp_path / "g.csv").write_bytes(graded.replace(b"\n", b"\r\n"))
    quiz_cli.cli("quiz", ["grade", str(QUIZ_PATH), str(clean), "-o", str(tmp_path / "g.csv"),
                    "--stats", str(tmp_path / "s.csv")])
    assert sorted(b.read_bytes() for b in tmp_path.glob("g.csv.bak-*")) == sorted(
        [b"hand-edited\n", graded.replace(b"\n", b"\r\n")])
    assert (tmp_path / "g.csv").read_bytes() == graded
    # and grading once more with nothing changed keeps no copy
    quiz_cli.cli("quiz", ["grade", str(QUIZ_PATH), str(clean), "-o", str(tmp_path / "g.csv"),
                    "--stats", str(tmp_path / "s.csv")])
    assert len(list(tmp_path.glob("g.csv.bak-*"))) == 2
