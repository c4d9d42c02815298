"""A small term, end to end on this machine: 6 students, two assignments, two quizzes, one course gradebook.

The instructor's week as the docs give it: issue quiz keys, grade each
assignment's download with the roster, grade the quizzes of the course file
for every roster student (``quiz term``), combine everything
(``gradebook --course``), and return feedback as Moodle's zip
(``feedback --moodle``). Every number checked here is computed by hand from
the submissions made below.
"""
from __future__ import annotations

import csv
import io
import json
import re
import shutil
import zipfile
from datetime import datetime, timedelta, timezone
from pathlib import Path

import nbformat
import pytest
from grading_submissions.cases import ASSIGNMENTS, FAST

from umirobot_edu import cli as top_cli
from umirobot_edu.course.quiz import format as qz
from umirobot_edu.course.quiz import student as qs
from umirobot_edu.instructor.course_file import CourseFileError, parse_course
from umirobot_edu.instructor.grading.commands import grade
from umirobot_edu.instructor.quiz import keys as ik
from umirobot_edu.instructor.term import moodle_feedback as mf

REPO = Path(__file__).resolve().parents[1]
QUIZZES = ("01_welcome_and_the_kit", "02_servo_motors")
T0 = datetime(2027, 2, 2, 9, 0, tzinfo=timezone.utc)
ROSTER = ("student_id,email,name,submission\n"
          "s1,ada@uni.example,Ada Lovelace,Ada Lovelace_101\n"
          "s2,bo@uni.example,Bo Chen,Bo Chen_102\n"
          "s3,cy@uni.example,Cy Diaz,Cy Diaz_103\n"
          "s4,dee@uni.example,Dee Evans,Dee Evans_104\n"
          "s5,eli@uni.example,Eli Fox,Eli Fox_105\n"
          "s6,fay@uni.example,Fay Gupta,Fay Gupta_106\n")
COURSE = """
lms = "moodle"
roster = "roster.csv"
semester = "2027-spring"

[categories]
assignments = 40
quizzes = 60

[[team]]
id = "red"
members = ["s1", "s2", "s3"]

[[team]]
id = "blue"
members = ["s4", "s5", "s6"]

[[assessment]]
id = "01_servo_maths"
kind = "assignment"
release = 2027-02-01
due = 2027-02-14

[[assessment]]
id = "02_quaternions"
kind = "assignment"
release = 2027-02-15
due = 2027-02-28
weight = 3

[[assessment]]
id = "01_welcome_and_the_kit"
kind = "quiz"
release = 2027-02-01
due = 2027-02-07

[[assessment]]
id = "02_servo_motors"
kind = "quiz"
release = 2027-02-08
due = 2027-02-14

[[assessment]]
id = "challenge"
kind = "challenge"
release = 2027-05-10
due = 2027-05-24
"""


def rows_of(path: Path) -> list[dict]:
    return list(csv.DictReader(io.StringIO(path.read_text(encoding="utf-8").lstrip("\ufeff"))))


def solution(assignment: str) -> Path:
    return ASSIGNMENTS / assignment / f"{assignment}.ipynb"


def lms_download(folder: Path, assignment: str, who: dict[str, str]) -> Path:
    """Moodle's "Download all submissions": a folder per student; ``who`` maps folder to "solution"/"handout"."""
    name = solution(assignment).name
    for student, what in who.items():
        target = folder / f"{student}_assignsubmission_file_" / name
        target.parent.mkdir(parents=True)
        nb = nbformat.read(str(solution(assignment)), as_version=4)
        if what == "empty":
            for cell in nb.cells:
                if cell.cell_type == "code":
                    cell.source = ""
        nbformat.write(nb, str(target))
    return folder


def answer(path: Path, quiz, student: str, right: int, key: bytes | None, start: datetime = T0) -> None:
    """``student`` answers the first ``right`` questions right and the rest wrong, signed with ``key``."""
    attempts = []
    for i, q in enumerate(quiz.questions):
        letters = q.correct_letters if i < right else [next(x for x in q.letters if x not in q.correct_letters)]
        attempts.append(qs.new_attempt(q.id, letters, when=start + timedelta(seconds=i), seq=i))
    qs.save_responses(path, quiz.name, quiz.digest, student, attempts, key=key)


@pytest.fixture(scope="module")
def term(tmp_path_factory):
    root = tmp_path_factory.mktemp("term")
    for folder in ("quizzes",):
        (root / folder).mkdir()
    for q in QUIZZES:
        shutil.copy(REPO / "quizzes" / f"{q}.md", root / "quizzes" / f"{q}.md")
    for a in ("01_servo_maths", "02_quaternions"):
        shutil.copytree(ASSIGNMENTS / a, root / "assignments" / a)
    (root / "roster.csv").write_text(ROSTER, encoding="utf-8")
    (root / "course.toml").write_text(COURSE, encoding="utf-8")

    # assignments: 01 from everyone but Fay, one a stranger's folder; 02 from Ada, Bo (an untouched handout), Eli
    d1 = lms_download(root / "downloads" / "01", "01_servo_maths",
                      {"Ada Lovelace_101": "solution", "Bo Chen_102": "solution", "Cy Diaz_103": "solution",
                       "Dee Evans_104": "empty", "Eli Fox_105": "solution", "Zed Stranger_199": "solution"})
    d2 = lms_download(root / "downloads" / "02", "02_quaternions",
                      {"Ada Lovelace_101": "solution", "Bo Chen_102": "empty", "Eli Fox_105": "solution"})
    for a, d in (("01_servo_maths", d1), ("02_quaternions", d2)):
        grade(root / "assignments" / a, [d], root / "grading" / a, roster=root / "roster.csv", **FAST)
    # the hub's late mark for Eli's 01 (what 'collect' writes beside the notebooks)
    (root / "grading" / "01_servo_maths" / "submissions.csv").write_text(
        "student,time,due,late,uploads,sha256\nEli Fox_105,2027-02-15T10:00:00+00:00,2027-02-15,late,1,x\n")

    # quizzes: keys issued from the roster; Ada and Bo answer signed, Cy without an installed key,
    # Eli forges a perfect file for Dee with his own key, Fay never answers, and "zed" is on no roster row
    ik.issue_keys(root / "roster.csv", root / "keys.csv")
    keys = ik.load_keys(root / "keys.csv")
    responses = root / "responses"
    quizzes = {q: qz.parse_quiz(root / "quizzes" / f"{q}.md", min_questions=1) for q in QUIZZES}
    for q, quiz in quizzes.items():
        n = len(quiz.questions)
        answer(qs.response_path(responses, q, "s1"), quiz, "s1", n, keys["s1"])
        answer(qs.response_path(responses, q, "s2"), quiz, "s2", n - 1, keys["s2"])
        answer(qs.response_path(responses, q, "s3"), quiz, "s3", n, None)
        answer(qs.response_path(responses, q, "s5"), quiz, "s5", 2, keys["s5"])
        answer(responses / f"{q}__s4-by-eli.json", quiz, "s4", n, keys["s5"])
        answer(qs.response_path(responses, q, "zed"), quiz, "zed", n, None)
    return {"root": root, "quizzes": quizzes, "responses": responses}


def run(*argv) -> int:
    return top_cli.main([str(a) for a in argv])


@pytest.fixture(scope="module")
def book(term):
    root = term["root"]
    assert run("quiz", "term", term["responses"], "--course", root / "course.toml", "--keys", root / "keys.csv",
               "-o", root / "grading") == 1  # 1: problems reported (no key, the forgery, zed), nothing dropped
    assert run("gradebook", "--course", root / "course.toml") == 1  # 1: Zed's folder and zed's quiz are unmatched
    out = root / "grading" / "course"
    return {"rows": {r["student_id"]: r for r in rows_of(out / "gradebook.csv")},
            "moodle": rows_of(out / "gradebook-moodle.csv"), "canvas": rows_of(out / "gradebook-canvas.csv"),
            "unmatched": rows_of(out / "unmatched.csv"), "out": out}


def test_the_quiz_term_has_every_roster_student_and_tells_no_key_from_forged(term, book):
    root = term["root"]
    for q, quiz in term["quizzes"].items():
        n = len(quiz.questions)
        rows = {r["student_id"]: r for r in rows_of(root / "grading" / "quizzes" / f"{q}-grades.csv")}
        assert list(rows) == ["s1", "s2", "s3", "s4", "s5", "s6"]  # the roster, absent Fay included
        assert (rows["s1"]["verified"], rows["s1"]["percent"]) == ("key", "100.0")
        assert rows["s2"]["percent"] == f"{100 * (n - 1) / n:.1f}"
        assert rows["s3"]["verified"] == "no key" and rows["s3"]["score"] == "0"  # unsigned: not counted
        assert "install-key" in rows["s3"]["notes"]
        assert rows["s4"]["verified"] == "FAILED"  # the victim: nothing counted, the signer named
        assert "signed with the key of 's5'" in rows["s4"]["notes"]
        assert rows["s5"]["verified"] == "FAILED" and "a forgery" in rows["s5"]["notes"]
        assert (rows["s6"]["verified"], rows["s6"]["score"], rows["s6"]["notes"]) == ("absent", "0", "absent")
    term_rows = {r["student_id"]: r for r in rows_of(root / "grading" / "quiz-term.csv")}
    n1, n2 = (len(term["quizzes"][q].questions) for q in QUIZZES)
    assert term_rows["s2"]["quizzes"] == f"{(100 * (n1 - 1) / n1 + 100 * (n2 - 1) / n2) / 2:.1f}"
    moodle = rows_of(root / "grading" / "quiz-term-moodle.csv")
    assert [r["ID number"] for r in moodle] == ["s1", "s2", "s3", "s4", "s5", "s6"]
    stray = rows_of(root / "grading" / "unmatched.csv")
    assert {r["name"] for r in stray} == {"zed"} and len(stray) == 2  # once per quiz, never in an LMS file


def test_the_course_gradebook_combines_items_categories_and_the_total(term, book):
    rows = book["rows"]
    assert list(rows) == ["s1", "s2", "s3", "s4", "s5", "s6"]
    ada = rows["s1"]
    assert (ada["01_servo_maths"], ada["02_quaternions"], ada["assignments"]) == ("100.0", "100.0", "100.0")
    assert (ada["quizzes"], ada["total"]) == ("100.0", "100.0")
    n1, n2 = (len(term["quizzes"][q].questions) for q in QUIZZES)
    # Bo: 01 right, 02 an untouched handout (weight 3), quizzes one wrong each
    bo = rows["s2"]
    a2 = float(bo["02_quaternions"])
    assert a2 < 100.0
    assignments = (100.0 * 1 + a2 * 3) / 4
    quizzes = (100 * (n1 - 1) / n1 + 100 * (n2 - 1) / n2) / 2
    assert bo["assignments"] == f"{assignments:.1f}" and bo["quizzes"] == f"{quizzes:.1f}"
    assert bo["total"] == f"{(40 * assignments + 60 * quizzes) / 100:.1f}"
    # Fay: absent everywhere, 0 with --missing zero (the default), and said so
    fay = rows["s6"]
    assert fay["total"] == "0.0" and "01_servo_maths: absent" in fay["notes"]
    assert "01_welcome_and_the_kit: absent" in fay["notes"]
    assert "01_servo_maths: late" in rows["s5"]["notes"]
    assert "no key (not counted)" in rows["s3"]["notes"]
    assert "FAILED" in rows["s4"]["notes"] and "signed with the key of 's5'" in rows["s4"]["notes"]
    assert "challenge" not in ada  # the challenge's category is not under [categories]: not graded


def test_the_lms_files_hold_roster_students_only_and_unmatched_go_apart(book):
    assert [r["ID number"] for r in book["moodle"]] == ["s1", "s2", "s3", "s4", "s5", "s6"]
    assert "Course total (gradebook)" in book["moodle"][0] and "Quizzes total" in book["moodle"][0]
    assert book["canvas"][0]["Student"] == "Points Possible"
    assert [r["SIS User ID"] for r in book["canvas"][1:]] == ["s1", "s2", "s3", "s4", "s5", "s6"]
    stray = {(r["assessment"], r["name"]) for r in book["unmatched"]}
    assert ("01_servo_maths", "Zed_Stranger_199_assignsubmission_file") in stray
    assert {a for a, name in stray if name == "zed"} == set(QUIZZES)
    assert not any("Zed" in json.dumps(r) for r in book["moodle"] + book["canvas"])


def test_blank_missing_leaves_absent_items_out_of_the_means(term, book):
    root = term["root"]
    out = root / "blank"
    assert run("gradebook", "--course", root / "course.toml", "--missing", "blank", "--out", out) == 1
    fay = {r["student_id"]: r for r in rows_of(out / "gradebook.csv")}["s6"]
    assert fay["01_servo_maths"] == fay["assignments"] == fay["total"] == ""
    dee = {r["student_id"]: r for r in rows_of(out / "gradebook.csv")}["s4"]
    assert dee["02_quaternions"] == "" and dee["assignments"] == dee["01_servo_maths"]  # only 01 counts


def test_a_rebuild_keeps_the_previous_gradebook_when_it_differs(term, book):
    root = term["root"]
    before = (book["out"] / "gradebook.csv").read_text()
    text = (root / "course.toml").read_text().replace("quizzes = 60", "quizzes = 50")
    (root / "course2.toml").write_text(text)
    shutil.copy(root / "roster.csv", root / "roster2.csv")
    assert run("gradebook", "--course", root / "course2.toml", "--out", book["out"]) == 1
    kept = sorted(book["out"].glob("gradebook.csv.bak-*"))
    assert kept and kept[-1].read_text() == before  # never overwritten silently


def test_moodle_feedback_zip_has_one_folder_per_participant(term, book, tmp_path):
    root = term["root"]
    worksheet = tmp_path / "worksheet.csv"
    worksheet.write_text("Identifier,Full name,Email address,Status,Grade,Maximum Grade\n"
                         "Participant 5001,Ada Lovelace,ada@uni.example,Submitted,,100\n"
                         "Participant 5002,Bo Chen,BO@uni.example,Submitted,,100\n"
                         "Participant 5003,Cy  Diaz,,Submitted,,100\n", encoding="utf-8")
    out = root / "grading" / "01_servo_maths"
    assert run("feedback", out, "--moodle", worksheet) == 0
    with zipfile.ZipFile(out / "feedback-moodle.zip") as zf:
        names = sorted(zf.namelist())
        assert names == ["Ada Lovelace_5001_assignsubmission_file_/feedback.md",
                         "Bo Chen_5002_assignsubmission_file_/feedback.md",
                         "Cy  Diaz_5003_assignsubmission_file_/feedback.md"]  # by name; Moodle's spelling kept
        assert "Ada Lovelace" in zf.read(names[0]).decode() and "Bo Chen" in zf.read(names[1]).decode()
    # a worksheet line that matches nobody is refused with its line, and the zip already written is kept
    bad = tmp_path / "bad.csv"
    bad.write_text(worksheet.read_text() + "Participant 5009,Nobody Known,nobody@x.org,Submitted,,100\n")
    with pytest.raises(mf.WorksheetError, match=r"line 5: 'Nobody Known'.*matches no roster row"):
        mf.write_zip(out, bad)
    assert zipfile.ZipFile(out / "feedback-moodle.zip").namelist()
    for text, message in {"Identifier,Name\n": "no ['full name'] column",
                          "Identifier,Full name\nStudent 1,Ada\n": "line 2: Identifier 'Student 1' is not"}.items():
        bad.write_text(text)
        with pytest.raises(mf.WorksheetError, match=re.escape(message)):
            mf.read_worksheet(bad)


def test_bad_course_files_and_rosters_are_refused_naming_the_line(term, tmp_path):
    root = term["root"]
    good = (root / "course.toml").read_text()
    bad = {good.replace("due = 2027-02-14", "due = 2027-02-30", 1): "Invalid date",
           good.replace('members = ["s4", "s5", "s6"]', 'members = ["s4", "s5", "s1"]', 1):
               "'s1' is already in team 'red'",
           good.replace("weight = 3", "weight = -1", 1): "weight must be a positive number",
           good.replace('kind = "quiz"', 'kind = "quiz"\ncategory = "labs"', 1): "category 'labs' is not under",
           good.replace("[categories]", "[categories]\nextra = \"x\"", 1): "expected a weight >= 0"}
    for text, message in bad.items():
        with pytest.raises(CourseFileError, match=re.escape(message)):
            parse_course(text, Path("course.toml"))
    # an assessment the course tree lacks, a team member not on the roster: the CLI says which, writes nothing
    (tmp_path / "roster.csv").write_text(ROSTER.replace("s6,fay", "s7,fay"))
    (tmp_path / "course.toml").write_text(good)
    assert run("gradebook", "--course", tmp_path / "course.toml", "--out", tmp_path / "out") == 2
    assert not (tmp_path / "out").exists()
    (tmp_path / "roster.csv").write_text(ROSTER + "S1 ,x@y.org,Dup,Dup\n")
    assert run("gradebook", "--course", tmp_path / "course.toml", "--out", tmp_path / "out") == 2
    (tmp_path / "course.toml").write_text(good.replace('id = "02_servo_motors"', 'id = "99_nope"'))
    (tmp_path / "roster.csv").write_text(ROSTER)
    (tmp_path / "quizzes").mkdir()
    assert run("quiz", "term", term["responses"], "--course", tmp_path / "course.toml", "-o", tmp_path / "q") == 2
    assert not (tmp_path / "q").exists()


def test_a_quiz_graded_with_a_roster_lists_the_absent(term, tmp_path):
    root, q = term["root"], QUIZZES[1]
    out = tmp_path / "g.csv"
    assert run("quiz", "grade", root / "quizzes" / f"{q}.md", term["responses"], "--keys", root / "keys.csv",
               "--roster", root / "roster.csv", "--missing", "blank", "-o", out) == 1
    rows = {r["student_id"]: r for r in rows_of(out)}
    assert list(rows) == ["s1", "s2", "s3", "s4", "s5", "s6"] and rows["s6"]["score"] == ""



def test_the_challenge_counts_only_when_the_course_file_grades_it(term, book, tmp_path):
    """The paper: the challenge's results do not affect grades (the default). Listed under [categories],
    each member gets the team's overall peer score as a percent of 5."""
    root = term["root"]
    results = tmp_path / "results.json"
    results.write_text(json.dumps({"teams": [{"id": "red", "members": ["s1", "s2", "s3"], "overall": 4.5},
                                             {"id": "blue", "members": ["s4", "s5", "s6"], "overall": None}]}))
    graded = (root / "course.toml").read_text().replace("quizzes = 60", "quizzes = 50\nchallenge = 10")
    (root / "graded.toml").write_text(graded)
    out = tmp_path / "out"
    assert run("gradebook", "--course", root / "graded.toml", "--challenge-results", results, "--out", out,
               "--results", root / "grading") == 1
    rows = {r["student_id"]: r for r in rows_of(out / "gradebook.csv")}
    assert rows["s1"]["challenge"] == "90.0" and rows["s4"]["challenge"] == ""
    assert "no ballots for the team" in rows["s4"]["notes"]
    ada = rows["s1"]
    assert ada["total"] == f"{(40 * 100 + 50 * 100 + 10 * 90) / 100:.1f}"
    assert "challenge" not in book["rows"]["s1"]  # the repo's default: not graded
    survey = graded.replace("challenge = 10", "challenge = 10\nsurvey = 1") + (
        '\n[[assessment]]\nid = "survey"\nkind = "survey"\nrelease = 2027-05-17\ndue = 2027-05-31\n')
    (root / "survey.toml").write_text(survey)
    assert run("gradebook", "--course", root / "survey.toml", "--out", tmp_path / "o2") == 2  # anonymous: refused


# -- laptop hand-ins: the LMS download of students' zips, unpacked for grade and quiz term -----------
def laptop_workspace(root: Path, student: str, notebook_source: str | None, quiz=None, right: int = 0,
                     start: datetime = T0) -> Path:
    """A student's workspace as the launcher leaves it, with one assignment notebook and one quiz answered."""
    from umirobot_edu.course.handin import WORKSPACE_MANIFEST

    ws = root / student
    (ws / "assignments" / "01_servo_maths").mkdir(parents=True)
    (ws / WORKSPACE_MANIFEST).write_text(json.dumps({"files": {}, "sources": {}}))
    if notebook_source is not None:
        nb = nbformat.read(str(solution("01_servo_maths")), as_version=4)
        nb.cells.append(nbformat.v4.new_markdown_cell(notebook_source))
        nbformat.write(nb, str(ws / "assignments" / "01_servo_maths" / "01_servo_maths.ipynb"))
    if quiz is not None:
        answer(qs.response_path(ws / "quizzes" / "responses", quiz.name, student), quiz, student, right, None, start)
    return ws


def test_laptop_hand_ins_are_unpacked_for_grading_and_hostile_zips_refused(term, tmp_path):
    from umirobot_edu.course.handin import make_handin

    quiz = term["quizzes"]["02_servo_motors"]
    download = tmp_path / "download"
    t = datetime(2027, 2, 10, 12, tzinfo=timezone.utc)
    # Ada hands in twice (the second a later version), Bo once; each zip in its LMS folder
    for student, folder, versions in (("s1", "Ada Lovelace_101_assignsubmission_file_", ("v1", "v2")),
                                      ("s2", "Bo Chen_102_assignsubmission_file_", ("only",))):
        for i, version in enumerate(versions):
            # the later hand-in answered later: its second right answer is a retry, the first attempt counts
            ws = laptop_workspace(tmp_path / "laptops" / version, student, f"version {version}", quiz, right=i + 1,
                                  start=T0 + timedelta(days=i))
            made = make_handin(ws, student=student, now=t + timedelta(hours=i))
            (download / folder).mkdir(parents=True, exist_ok=True)
            shutil.copy(made.path, download / folder / made.path.name)
    # hostile: a zip-slip member, a member edited after the hand-in, a zip that is not one
    evil = download / "Eve_105_assignsubmission_file_"
    evil.mkdir()
    ws = laptop_workspace(tmp_path / "laptops" / "eve", "s5", "eve's", quiz, right=1)
    made = make_handin(ws, student="s5", now=t)
    with zipfile.ZipFile(made.path) as src, zipfile.ZipFile(evil / "handin-s5-edited.zip", "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename.endswith(".ipynb"):
                data = data.replace(b"eve's", b"EVE'S")  # edited after handin.json was written
            dst.writestr(info.filename, data)
        dst.writestr("../../escape.json", b"{}")
    (evil / "broken.zip").write_bytes(b"PK\x03\x04 not really")
    out = tmp_path / "grading"
    assert run("handins", download, "--out", out) == 1  # 1: the hostile ones are listed
    assert not (tmp_path / "escape.json").exists() and not list(tmp_path.rglob("escape.json"))
    ada = out / "01_servo_maths" / "submissions" / "Ada_Lovelace_101_assignsubmission_file" / "01_servo_maths.ipynb"
    assert "version v2" in ada.read_text()  # the newest hand-in's notebook
    assert not (out / "01_servo_maths" / "submissions" / "Eve_105_assignsubmission_file").exists()
    responses = sorted(p.name for p in (out / "responses").iterdir())
    assert len([r for r in responses if "__s1--" in r]) == 2  # both of Ada's kept: quiz grading merges them
    report = {r["zip"]: r for r in rows_of(out / "handins.csv")}
    assert "SHA-256 differs" in report["Eve_105_assignsubmission_file_/handin-s5-edited.zip"]["problems"]
    assert "'../../escape.json'" in report["Eve_105_assignsubmission_file_/handin-s5-edited.zip"]["problems"]
    assert "not a readable zip" in report["Eve_105_assignsubmission_file_/broken.zip"]["problems"]
    # what was unpacked grades as a download does, and the quiz answers merge per student
    roster = tmp_path / "roster.csv"
    roster.write_text(ROSTER)
    graded = grade(term["root"] / "assignments" / "01_servo_maths", [out / "01_servo_maths" / "submissions"],
                   out / "01_servo_maths", roster=roster, **FAST)
    assert sorted(r.name for r in graded) == ["Ada_Lovelace_101_assignsubmission_file",
                                              "Bo_Chen_102_assignsubmission_file"]
    assert run("quiz", "grade", term["root"] / "quizzes" / "02_servo_motors.md", out / "responses", "--roster",
               roster, "-o", tmp_path / "q.csv") == 1  # 1: the files are unsigned (graded without --keys: 0 here)
    rows = {r["student_id"]: r for r in rows_of(tmp_path / "q.csv")}
    assert rows["s1"]["score"] == "1" and rows["s2"]["score"] == "1" and rows["s3"]["score"] == "0"
    # a second unpack of the same download changes nothing and loses nothing
    before = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert run("handins", download, "--out", out) == 1
    after = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert after == before
