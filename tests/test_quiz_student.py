"""Student files hide the key; responses are saved atomically; the widget works."""
from __future__ import annotations

import hashlib
import itertools
import json
import os
from pathlib import Path

import pytest

from umirobot_edu.course.quiz import format as qz
from umirobot_edu.course.quiz import student as qs
from umirobot_edu.instructor.quiz import cli as quiz_cli

REPO = Path(__file__).resolve().parents[1]
QUIZ_DIR = REPO / "quizzes"


@pytest.fixture(autouse=True)
def private_key_dir(tmp_path, monkeypatch):
    """The widget looks for an installed quiz key: never in the real ~/.config here."""
    from umirobot_edu.course.quiz.keys import ENV_KEY_DIR
    monkeypatch.setenv(ENV_KEY_DIR, str(tmp_path / "no-keys"))


@pytest.fixture(scope="module")
def quizzes():
    return qz.load_quizzes([QUIZ_DIR])


def all_selections(letters):
    for n in range(1, len(letters) + 1):
        yield from itertools.combinations(letters, n)


def test_student_file_has_no_key_in_plain_form(quizzes):
    for quiz in quizzes:
        text = qs.student_text(quiz)
        data = json.loads(text)
        assert "[x]" not in text and "[X]" not in text
        keys = set(data) | {k for q in data["questions"] for k in q} | \
            {k for q in data["questions"] for c in q["choices"] for k in c}
        assert not keys & {"correct", "answer", "answers", "key", "answer_key", "explanation",
                           "correct_letters", "fraction"}, keys
        for q, sq in zip(quiz.questions, data["questions"]):
            # The explanation is nowhere in clear (first and last 20 characters).
            assert q.explanation[:20] not in text and q.explanation[-20:] not in text
            # No choice carries a marker; the only trace of the key is the salted hash.
            assert all(set(c) == {"letter", "text"} for c in sq["choices"])
            right = qs.selection_key(q.correct_letters)
            for field in ("answer_hash", "explanation_sealed"):
                assert sq[field] != right
            unsalted = hashlib.sha256(f"{q.id}:{right}".encode()).hexdigest()
            assert sq["answer_hash"] != unsalted
            assert sq["answer_hash"] != hashlib.sha256(right.encode()).hexdigest()


def test_hash_identifies_exactly_the_correct_selection(quizzes):
    for quiz in quizzes:
        data = qs.student_version(quiz)
        for q, sq in zip(quiz.questions, data["questions"]):
            matches = [sel for sel in all_selections(q.letters)
                       if qs.answer_hash(data["salt"], q.id, sel) == sq["answer_hash"]]
            assert matches == [q.correct_letters], (quiz.name, q.id)
            assert qs.unseal(sq["explanation_sealed"], data["salt"], q.id, q.correct_letters) \
                == q.explanation
            wrong = next(s for s in all_selections(q.letters) if s != q.correct_letters)
            assert qs.unseal(sq["explanation_sealed"], data["salt"], q.id, wrong) != q.explanation


def test_salts_differ_between_quizzes_and_are_stable(quizzes):
    salts = [qs.quiz_salt(q) for q in quizzes]
    assert len(set(salts)) == len(salts)
    assert qs.student_text(quizzes[0]) == qs.student_text(qz.parse_quiz(quizzes[0].path))


def test_write_student_quizzes_never_overwrites(tmp_path):
    first = qs.write_student_quizzes(QUIZ_DIR, tmp_path)
    assert len(first.written) == 15 and not first.kept_modified  # 13 weekly + 2 on-demand
    changed = tmp_path / "03_electronics_and_arduino.quiz.json"
    changed.write_text('{"my": "notes"}\n', encoding="utf-8")
    (tmp_path / "04_master_interfaces.quiz.json").unlink()
    second = qs.write_student_quizzes(QUIZ_DIR, tmp_path)
    assert second.written == [tmp_path / "04_master_interfaces.quiz.json"]
    assert second.kept_modified == [changed]
    assert len(second.unchanged) == 13  # 15 less the two changed
    assert changed.read_text(encoding="utf-8") == '{"my": "notes"}\n'
    assert str(changed) in second.summary()


def test_save_responses_merges_and_keeps_everything(tmp_path):
    path = qs.response_path(tmp_path, "02_servo_motors", "Ada Lovelace/1")
    assert path.name == "02_servo_motors__ada_20lovelace_2f1.json"  # the normalised id, escaped
    a1 = qs.new_attempt("period", ["b"])
    qs.save_responses(path, "02_servo_motors", "d", "Ada", [a1])
    # A second notebook (or a double submit) saves its own attempt list.
    a2 = qs.new_attempt("period", ["a"])
    qs.save_responses(path, "02_servo_motors", "d", "Ada", [a2])
    qs.save_responses(path, "02_servo_motors", "d", "Ada", [a1, a2])  # same attempts again
    data = json.loads(path.read_text(encoding="utf-8"))
    assert [a["id"] for a in data["attempts"]] == [a1["id"], a2["id"]]
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_unreadable_response_file_is_moved_aside_not_lost(tmp_path):
    path = tmp_path / "02_servo_motors__ada.json"
    path.write_text("{ half a file", encoding="utf-8")
    result = qs.save_responses(path, "02_servo_motors", "d", "ada", [qs.new_attempt("period", ["b"])])
    assert result.moved_aside is not None
    assert result.moved_aside.read_text(encoding="utf-8") == "{ half a file"
    assert json.loads(path.read_text(encoding="utf-8"))["attempts"][0]["choices"] == ["b"]


def test_crash_during_write_leaves_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "r.json"
    qs.save_responses(path, "q", "d", "ada", [qs.new_attempt("period", ["b"])])
    before = path.read_text(encoding="utf-8")

    def crash(src, dst):
        raise OSError("disk full")
    monkeypatch.setattr(qs.os, "replace", crash)
    with pytest.raises(OSError):
        qs.save_responses(path, "q", "d", "ada", [qs.new_attempt("period", ["c"])])
    monkeypatch.undo()
    assert path.read_text(encoding="utf-8") == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_cli_student_writes_files(tmp_path, capsys):
    assert quiz_cli.cli("quiz", ["student", str(QUIZ_DIR), "-o", str(tmp_path)]) == 0
    assert "wrote 15" in capsys.readouterr().out
    data = qs.load_student_quiz(tmp_path / "07_quaternions.quiz.json")
    assert data["quiz"] == "07_quaternions"


# ------------------------------------------------------------------ widget
@pytest.fixture()
def widget_env(tmp_path):
    from umirobot_edu.ui import quiz_widget
    qs.write_student_quizzes(QUIZ_DIR, tmp_path / "quizzes")
    widget = quiz_widget.show_quiz("02_servo_motors", student="s042",
                                   quizzes_dir=tmp_path / "quizzes", responses_dir=tmp_path / "responses")
    return widget, tmp_path


def test_widget_feedback_and_saved_responses(widget_env):
    widget, tmp_path = widget_env
    quiz = qz.parse_quiz(QUIZ_DIR / "02_servo_motors.md")
    period = quiz.question("period")
    wrong = next(x for x in period.letters if x not in period.correct_letters)
    widget.select("period", [wrong])
    assert widget.check("period") is False
    assert "Not quite" in widget.feedback["period"].value
    assert period.explanation[:15] not in widget.feedback["period"].value
    widget.select("period", period.correct_letters)
    assert widget.check("period") is True
    assert "Correct" in widget.feedback["period"].value
    assert "first answer is the one graded" in widget.feedback["period"].value
    assert "1 / 50 Hz" in widget.feedback["period"].value  # the explanation, unsealed
    multi = quiz.question("why-slew")
    widget.select("why-slew", multi.correct_letters)
    assert widget.selection("why-slew") == list(multi.correct_letters)
    assert widget.check("why-slew") is True
    saved = tmp_path / "responses" / "02_servo_motors__s042.json"
    data = json.loads(saved.read_text(encoding="utf-8"))
    assert data["student"] == "s042" and data["digest"] == quiz.digest
    assert [(a["question"], a["choices"]) for a in data["attempts"]] == [
        ("period", [wrong]), ("period", list(period.correct_letters)),
        ("why-slew", sorted(multi.correct_letters))]
    assert "Saved 3 attempt(s)" in widget.status.value


def test_widget_needs_student_and_answer(widget_env, monkeypatch):
    from umirobot_edu.ui import quiz_widget
    widget, tmp_path = widget_env
    monkeypatch.delenv(quiz_widget.ENV_STUDENT, raising=False)
    anon = quiz_widget.show_quiz("02_servo_motors", quizzes_dir=tmp_path / "quizzes",
                                 responses_dir=tmp_path / "anon")
    anon.select("period", ["b"])
    assert anon.check("period") is None and "student id" in anon.feedback["period"].value
    assert widget.check("pulse-at-zero") is None  # nothing selected
    assert "Pick an answer" in widget.feedback["pulse-at-zero"].value
    assert not (tmp_path / "anon").exists()


def test_widget_double_submit_keeps_both(widget_env):
    widget, tmp_path = widget_env
    widget.select("period", ["b"])
    widget.check("period")
    widget.check("period")
    data = json.loads((tmp_path / "responses" / "02_servo_motors__s042.json").read_text())
    assert len(data["attempts"]) == 2 and data["attempts"][0]["id"] != data["attempts"][1]["id"]


def test_find_quiz_errors_say_where_it_looked(tmp_path, monkeypatch):
    from umirobot_edu.ui import quiz_widget
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FileNotFoundError, match="looked for"):
        quiz_widget.find_quiz("02_servo_motors")
    # Instructor side: the Markdown source is accepted and converted in memory.
    data = quiz_widget.find_quiz("02_servo_motors", quizzes_dir=QUIZ_DIR)
    assert data["format"] == qs.STUDENT_FORMAT


def test_widget_tree_and_single_answer_exclusivity(widget_env):
    import ipywidgets as w
    widget, _ = widget_env
    assert isinstance(widget.widget, w.VBox)
    boxes = widget.inputs["period"]
    boxes[0].value = True
    boxes[2].value = True  # clicking another choice of a single-answer question
    assert widget.selection("period") == ["c"]
    multi = widget.inputs["why-slew"]
    multi[0].value = multi[1].value = True
    assert widget.selection("why-slew") == ["a", "b"]
    assert os.fspath(widget.responses_dir).endswith("responses")


def test_widget_save_failure_is_shown_and_retried(widget_env, monkeypatch):
    widget, tmp_path = widget_env
    real = qs.write_atomic

    def refuse(path, text):
        raise PermissionError("read-only folder")
    monkeypatch.setattr(qs, "write_atomic", refuse)  # save_responses looks it up in the student module
    widget.select("period", ["a"])
    widget.check("period")
    assert "Could not save" in widget.status.value and "NOT saved" in widget.feedback["period"].value
    monkeypatch.setattr(qs, "write_atomic", real)
    widget.select("period", ["b"])
    widget.check("period")
    data = json.loads((tmp_path / "responses" / "02_servo_motors__s042.json").read_text())
    assert [a["choices"] for a in data["attempts"]] == [["a"], ["b"]]  # the failed one was kept


def test_widget_switching_student_keeps_attempts_apart(widget_env):
    widget, tmp_path = widget_env
    widget.select("period", ["a"])
    widget.check("period")
    widget.student_box.value = "s043"
    widget.select("period", ["b"])
    widget.check("period")
    a = json.loads((tmp_path / "responses" / "02_servo_motors__s042.json").read_text())
    b = json.loads((tmp_path / "responses" / "02_servo_motors__s043.json").read_text())
    assert [x["choices"] for x in a["attempts"]] == [["a"]]
    assert [x["choices"] for x in b["attempts"]] == [["b"]]


def test_widget_after_kernel_restart_knows_earlier_attempts(widget_env):
    from umirobot_edu.ui import quiz_widget
    widget, tmp_path = widget_env
    widget.select("period", ["a"])
    widget.check("period")
    again = quiz_widget.show_quiz("02_servo_motors", student="s042", quizzes_dir=tmp_path / "quizzes",
                                  responses_dir=tmp_path / "responses")
    again.select("period", ["a"])
    assert again.check("period") is False
    assert "Your answer is recorded" not in again.feedback["period"].value  # not the first any more
    data = json.loads((tmp_path / "responses" / "02_servo_motors__s042.json").read_text())
    assert len(data["attempts"]) == 2


def test_default_responses_folder_is_next_to_the_quiz(tmp_path, monkeypatch):
    from umirobot_edu.ui import quiz_widget
    monkeypatch.delenv(quiz_widget.ENV_RESPONSES_DIR, raising=False)
    qs.write_student_quizzes(QUIZ_DIR, tmp_path / "ws" / "quizzes")
    (tmp_path / "ws" / "lectures").mkdir()
    monkeypatch.chdir(tmp_path / "ws" / "lectures")  # a notebook in another folder
    widget = quiz_widget.show_quiz("06_rotations", student="s1")
    widget.select("rz-90", ["b"])
    assert widget.check("rz-90") is True
    assert (tmp_path / "ws" / "quizzes" / "responses" / "06_rotations__s1.json").is_file()


def test_cli_student_keeps_changed_files_unless_forced(tmp_path, capsys):
    target = tmp_path / "01_welcome_and_the_kit.quiz.json"
    target.write_text("old\n", encoding="utf-8")
    assert quiz_cli.cli("quiz", ["student", str(QUIZ_DIR), "-o", str(tmp_path)]) == 0
    assert "kept (differs from the course version, not overwritten)" in capsys.readouterr().out
    assert target.read_text(encoding="utf-8") == "old\n"
    assert quiz_cli.cli("quiz", ["student", str(QUIZ_DIR), "-o", str(tmp_path), "--force"]) == 0
    assert "replaced (--force)" in capsys.readouterr().out
    assert qs.load_student_quiz(target)["quiz"] == "01_welcome_and_the_kit"
