"""The gradebook of a real class: regrades keep rows, notes, roster, LMS layout, exports, feedback."""
from __future__ import annotations

import csv
import io
import json
import shutil
import stat
from pathlib import Path

import nbformat
import pytest
from grading_submissions.cases import ASSIGNMENTS, FAST

from umirobot_edu import cli as top_cli
from umirobot_edu.instructor.grading import gradebook as gb
from umirobot_edu.instructor.grading.commands import grade
from umirobot_edu.instructor.grading.csv_safe import csv_text, safe_cell
from umirobot_edu.instructor.grading.progress import Progress, format_duration
from umirobot_edu.instructor.grading.roster import RosterError, discover_submissions, load_roster

A01 = ASSIGNMENTS / "01_servo_maths"
SOLUTION = A01 / "01_servo_maths.ipynb"
LIMITS = dict(FAST, cell_timeout=3.0)


def with_cell(path: Path, source: str) -> Path:
    nb = nbformat.read(str(SOLUTION), as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(source))
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, str(path))
    return path


def rows_of(text: str) -> list[dict]:
    return list(csv.DictReader(io.StringIO(text.lstrip("\ufeff"))))


@pytest.fixture(scope="module")
def lms(tmp_path_factory):
    """An LMS download (a folder per student, the same file name in each), graded with a roster."""
    tmp = tmp_path_factory.mktemp("lms")
    subs = tmp / "download"
    name = SOLUTION.name
    shutil.copytree(SOLUTION.parent, subs / "Ada Lovelace_1001_assignsubmission_file_",
                    ignore=lambda d, names: [n for n in names if n != name])
    (subs / "Bob Byte_1002_assignsubmission_file_").mkdir(parents=True)
    (subs / "Bob Byte_1002_assignsubmission_file_" / name).write_text("")  # an empty file
    (subs / "Cy_1003_assignsubmission_file_").mkdir()
    (subs / "Cy_1003_assignsubmission_file_" / name).write_text("{ not a notebook")
    with_cell(subs / "Dee_1004_assignsubmission_file_" / name, "def broken(:\n    pass")
    with_cell(subs / "Eve_1005_assignsubmission_file_" / name, "import umirobot_edu")
    with_cell(subs / "Fay_1006_assignsubmission_file_" / name, "while True:\n    pass")
    (subs / "Gus_1007_assignsubmission_file_").mkdir()  # a folder without a notebook
    (subs / "Gus_1007_assignsubmission_file_" / "notes.txt").write_text("forgot")
    roster = tmp / "roster.csv"
    roster.write_text("student_id,email,name,submission,section\n"
                      "s1001,ada@uni.example,Ada Lovelace,Ada Lovelace_1001,A\n"
                      "s1002,bob@uni.example,Bob Byte,Bob Byte_1002,A\n"
                      "s1003,cy@uni.example,Cy,Cy_1003,B\n"
                      "s1004,dee@uni.example,Dee,Dee_1004,B\n"
                      "s1005,eve@uni.example,Eve,Eve_1005,B\n"
                      "s1006,fay@uni.example,Fay,Fay_1006,B\n"
                      '"=HYPERLINK(""http://evil.example"",""x"")",hal@uni.example,Hal,Hal_1008,B\n',
                      encoding="utf-8")
    out = tmp / "out"
    results = grade(A01, [subs], out, roster=roster, **LIMITS)
    return {"tmp": tmp, "subs": subs, "out": out, "roster": roster,
            "results": {r.name: r for r in results},
            "rows": {r["submission"]: r for r in rows_of((out / "gradebook.csv").read_text())}}


def test_lms_layout_one_submission_per_folder(lms):
    assert sorted(lms["results"]) == sorted(p.name.rstrip("_").replace(" ", "_") for p in lms["subs"].iterdir())
    ada = lms["results"]["Ada_Lovelace_1001_assignsubmission_file"]
    assert ada.score == ada.max_score == 21
    gus = lms["results"]["Gus_1007_assignsubmission_file"]
    assert gus.score == 0 and "holds no notebook" in gus.notes[0]


def test_roster_maps_folders_to_students_and_lists_who_did_not_submit(lms):
    rows = lms["rows"]
    ada = rows["Ada_Lovelace_1001_assignsubmission_file"]
    assert (ada["student_id"], ada["email"], ada["score"], ada["percent"]) == ("s1001", "ada@uni.example",
                                                                              "21", "100.0")
    assert "not in the roster" in rows["Gus_1007_assignsubmission_file"]["notes"]
    hal = next(r for r in rows.values() if r["name"] == "Hal")
    assert hal["score"] == "" and hal["notes"] == "no submission"
    assert stat.S_IMODE((lms["out"] / "roster.csv").stat().st_mode) == 0o600


def test_notes_say_why_a_submission_scored_zero(lms):
    notes = {k.split("_")[0]: v["notes"] for k, v in lms["rows"].items() if v["file"]}
    assert notes["Ada"] == ""
    assert notes["Bob"] == "empty file"
    assert notes["Cy"].startswith("unreadable file")
    assert "syntax error in cell" in notes["Dee"]
    assert "forbidden import: umirobot_edu" in notes["Eve"]
    assert "timeout" in notes["Fay"]
    assert all("\n" not in n for n in notes.values())


def test_formula_cells_are_escaped_everywhere(lms):
    for name in ("gradebook.csv", "gradebook-moodle.csv", "gradebook-canvas.csv"):
        text = (lms["out"] / name).read_text()
        assert "'=HYPERLINK" in text, name
        for row in csv.reader(io.StringIO(text)):
            assert not any(cell and (cell[0] in "=+@" or (cell[0] == "-" and not cell[1:2].isdigit())) for cell in row)
    assert safe_cell("-1.5") == "-1.5" and safe_cell("-cmd") == "'-cmd" and safe_cell("@SUM(A1)") == "'@SUM(A1)"
    assert safe_cell("+1+2") == "'+1+2" and safe_cell("\t=1") == "'\t=1"
    assert csv_text([["é"]], bom=True).encode("utf-8").startswith(b"\xef\xbb\xbf")


def test_moodle_and_canvas_exports_use_their_import_columns(lms):
    moodle = rows_of((lms["out"] / "gradebook-moodle.csv").read_text())
    title = "Assignment 01: servo and potentiometer maths"
    assert list(moodle[0]) == ["ID number", "Email address", "Full name", title, "Feedback"]
    assert {r["ID number"]: r[title] for r in moodle}["s1001"] == "21"
    canvas = list(csv.reader(io.StringIO((lms["out"] / "gradebook-canvas.csv").read_text())))
    assert canvas[0] == ["Student", "ID", "SIS User ID", "SIS Login ID", "Section", title]
    assert canvas[1][0] == "Points Possible" and canvas[1][-1] == "21"
    ada = next(r for r in canvas if r[2] == "s1001")
    assert ada == ["Ada Lovelace", "", "s1001", "ada@uni.example", "A", "21"]


def test_every_file_with_marks_is_private(lms):
    out = lms["out"]
    files = [p for p in out.rglob("*") if p.is_file() and p.name != ".grade.lock"]
    assert {p.name for p in out.iterdir()} >= {"gradebook.csv", "gradebook-moodle.csv", "gradebook-canvas.csv",
                                               "statistics.csv", "histogram.png", "roster.csv"}
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in files), \
        [(p.name, oct(p.stat().st_mode)) for p in files if stat.S_IMODE(p.stat().st_mode) != 0o600]
    assert (out / "histogram.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_statistics_per_test(lms):
    stats = {r["test"]: r for r in rows_of((lms["out"] / "statistics.csv").read_text())}
    first = stats["test_pulse_endpoints"]
    assert first["submissions"] == str(len(lms["results"]))
    passed = sum(1 for r in lms["results"].values() for t in r.tests
                 if t.name == "test_pulse_endpoints" and t.status == "passed")
    assert first["passed"] == str(passed) and passed >= 1
    assert float(first["pass_rate_percent"]) == pytest.approx(100.0 * passed / len(lms["results"]), abs=0.05)


def test_feedback_hides_hidden_tests_until_published(lms, capsys):
    ada = (lms["out"] / "feedback" / "s1001.md").read_text()
    assert "Ada Lovelace" in ada and "hidden until grades are published" in ada
    assert "test_pulse_matches_reference" not in ada and "Score:" not in ada
    assert "test_pulse_endpoints" in ada  # visible
    assert "No submission" in (lms["out"] / "feedback" / "HYPERLINK_http_evil.example_x.md").read_text()
    assert top_cli.main(["gradebook", str(lms["out"]), "--published"]) == 0
    capsys.readouterr()
    published = (lms["out"] / "feedback" / "s1001.md").read_text()
    assert "**Score: 21 / 21**" in published and "test_pulse_matches_reference" in published


def test_regrading_some_submissions_keeps_the_other_rows(lms, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(lms["out"], out)
    before = rows_of((out / "gradebook.csv").read_text())
    bob = lms["subs"] / "Bob Byte_1002_assignsubmission_file_"
    shutil.copy(SOLUTION, bob / SOLUTION.name)  # bob re-submits, fixed
    try:
        with pytest.raises(FileExistsError, match="refusing to overwrite"):
            grade(A01, [bob], out, **LIMITS)
        (regraded,) = grade(A01, [bob], out, overwrite=True, **LIMITS)
    finally:
        (bob / SOLUTION.name).write_text("")
    assert regraded.name == "Bob_Byte_1002_assignsubmission_file" and regraded.score == 21
    after = rows_of((out / "gradebook.csv").read_text())
    assert len(after) == len(before)
    for old, new in zip(before, after):
        if old["submission"].startswith("Bob"):
            assert (old["score"], new["score"], new["student_id"]) == ("0", "21", "s1002")
        else:
            assert old == new
    # the gradebook is derived: deleting it and rebuilding gives it back
    text = (out / "gradebook.csv").read_text()
    (out / "gradebook.csv").unlink()
    assert top_cli.main(["gradebook", str(out)]) == 0
    assert (out / "gradebook.csv").read_text() == text
    assert top_cli.main(["gradebook", str(out), "--bom"]) == 0
    assert (out / "gradebook.csv").read_bytes().startswith(b"\xef\xbb\xbf")


def test_gradebook_command_on_a_folder_without_results(tmp_path, capsys):
    assert top_cli.main(["gradebook", str(tmp_path)]) == 2
    assert "has no results/ folder" in capsys.readouterr().err


# -- small parts without grading -----------------------------------------------------------
def test_discovery_names_and_roster_errors(tmp_path):
    for who in ("alice", "bob"):
        (tmp_path / who).mkdir()
        (tmp_path / who / "nb.ipynb").write_text("{}")
    found = discover_submissions([tmp_path / "alice" / "nb.ipynb", tmp_path / "bob" / "nb.ipynb"])
    assert [s.name for s in found] == ["alice", "bob"]  # the same file name: named by their folders
    assert [s.name for s in discover_submissions([tmp_path / "alice"])] == ["alice"]  # regrade one folder
    with pytest.raises(FileNotFoundError, match="no such submission"):
        discover_submissions([tmp_path / "nobody.ipynb"])
    bad = tmp_path / "roster.csv"
    bad.write_text("email\nx@y\n")
    with pytest.raises(RosterError, match="at least 'student_id'"):
        load_roster(bad)
    bad.write_text("student_id\nAda\n ADA \n")
    with pytest.raises(RosterError, match="line 3.*same as 'Ada'"):
        load_roster(bad)


def test_short_notes_classify(tmp_path):
    assert gb.short_notes(["Note: cell 4: error: SyntaxError: invalid syntax (<cell 4>, line 1)"], []) \
        == ["syntax error in cell 4"]
    assert gb.short_notes([], ["not run: the submission used up its total time limit"]) == ["timeout (1x)"]
    assert gb.short_notes(["the grader failed on this submission: KeyError"], []) == \
        ["grader error (not the student's fault)"]


def test_progress_shows_current_done_and_eta():
    now = [0.0]
    out, bar = io.StringIO(), io.StringIO()
    p = Progress(4, out=out, bar=bar, clock=lambda: now[0])
    p.started("alice")
    p.started("bob")
    assert "0/4" in p.line() and "now: alice, bob" in p.line() and "ETA ?" in p.line()
    now[0] = 10.0
    p.finished("alice", "alice: 21 / 21")
    assert out.getvalue() == "[1/4] alice: 21 / 21  ETA 0:30\n"
    assert "now: bob" in p.line() and "1/4" in p.line()
    assert format_duration(3700) == "1:01:40"
