"""The course launcher never overwrites a student's work; doctor says what to fix."""
import json

import nbformat
import pytest

from umirobot_edu.course import launcher as course


def make_course(root, lectures):
    (root / "lectures").mkdir(parents=True, exist_ok=True)
    for name, text in lectures.items():
        nb = nbformat.v4.new_notebook()
        nb.cells = [nbformat.v4.new_markdown_cell(text)]
        nbformat.write(nb, root / "lectures" / name)


def test_first_run_copies_and_later_runs_keep_student_changes(tmp_path):
    root, ws = tmp_path / "course", tmp_path / "ws"
    make_course(root, {"01_welcome_and_the_kit.ipynb": "v1", "02_servo_motors.ipynb": "v1"})
    first = course.sync_workspace(ws, root)
    assert sorted(first.added) == ["index.ipynb", "lectures/01_welcome_and_the_kit.ipynb", "lectures/02_servo_motors.ipynb"]

    # the student edits lecture 01; the course then ships new versions of both and a new lecture
    mine = ws / "lectures" / "01_welcome_and_the_kit.ipynb"
    mine.write_text(mine.read_text().replace('"v1"', '"my notes"'))
    student_bytes = mine.read_bytes()
    make_course(root, {"01_welcome_and_the_kit.ipynb": "v2", "02_servo_motors.ipynb": "v2", "03_electronics_and_arduino.ipynb": "v1"})
    second = course.sync_workspace(ws, root)

    assert mine.read_bytes() == student_bytes, "a student's change was overwritten"
    assert second.kept == ["lectures/01_welcome_and_the_kit.ipynb"]
    assert "lectures/02_servo_motors.ipynb" in second.updated
    assert "v2" in (ws / "lectures" / "02_servo_motors.ipynb").read_text()
    assert "lectures/03_electronics_and_arduino.ipynb" in second.added
    assert "kept (yours): lectures/01_welcome_and_the_kit.ipynb" in second.summary()

    # and a third run with nothing new changes nothing, still keeping the student's file
    third = course.sync_workspace(ws, root)
    assert third.added == [] and third.updated == [] and third.kept == ["lectures/01_welcome_and_the_kit.ipynb"]
    assert mine.read_bytes() == student_bytes


def test_a_file_the_student_created_with_a_course_name_is_kept(tmp_path):
    root, ws = tmp_path / "course", tmp_path / "ws"
    make_course(root, {"01_welcome_and_the_kit.ipynb": "v1"})
    (ws / "lectures").mkdir(parents=True)
    (ws / "lectures" / "01_welcome_and_the_kit.ipynb").write_text("my own file")
    report = course.sync_workspace(ws, root)
    assert report.kept == ["lectures/01_welcome_and_the_kit.ipynb"]
    assert (ws / "lectures" / "01_welcome_and_the_kit.ipynb").read_text() == "my own file"


def test_damaged_manifest_is_reported_not_ignored(tmp_path):
    root, ws = tmp_path / "course", tmp_path / "ws"
    make_course(root, {"01_welcome_and_the_kit.ipynb": "v1"})
    course.sync_workspace(ws, root)
    (ws / course.MANIFEST).write_text("{not json")
    with pytest.raises(ValueError, match="damaged"):
        course.sync_workspace(ws, root)


def test_real_course_gives_students_no_solutions_or_answer_keys(tmp_path):
    report = course.sync_workspace(tmp_path / "ws", course.course_root())
    assert "index.ipynb" in report.added
    installed = [p for p in (tmp_path / "ws").rglob("*") if p.is_file()]
    assert not any("hidden" in p.name or "grading" in p.parts for p in installed)
    for p in installed:
        text = p.read_text(errors="replace")
        assert "### BEGIN SOLUTION" not in text, p
    index = nbformat.read(tmp_path / "ws" / "index.ipynb", as_version=4)
    source = index.cells[0].source
    for number, stem, title, _ in course.LECTURES:
        assert title in source
    manifest = json.loads((tmp_path / "ws" / course.MANIFEST).read_text())
    assert set(manifest["files"]) == set(report.added)


def test_doctor_reports_versions_and_ports(capsys):
    checks = course.doctor_checks(start_viewer=False)
    names = [c[0] for c in checks]
    assert "python" in names and "numpy" in names and "serial" in names
    assert all(isinstance(msg, str) and msg for _, _, msg in checks)
    code = course.cli("doctor", ["--no-viewer"])
    out = capsys.readouterr().out
    assert "numpy" in out and code in (0, 1)


def test_doctor_starts_the_viewer():
    name, ok, message = course._check_viewer()
    assert ok, message
    assert "http://127.0.0.1:" in message
