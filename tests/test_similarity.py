"""The similarity report of ``grade``: copydetect against the library, the solution and the batch.

A flag for the instructor, never a score change (issue 22, item 4). The honest
submissions are tests/grading_submissions/honest/ (written independently, see
its README); the copy is the library's quaternion module with its names changed.
"""
from __future__ import annotations

import csv
import json
import shutil
import stat
from pathlib import Path

import pytest

from grading_submissions.cases import ASSIGNMENTS, CASES, FAST, build_submission, parse_case, require_isolation_or_skip
from umirobot_edu.instructor.grading import similarity
from umirobot_edu.instructor.grading.commands import grade, similarity_cli, student_notebook
from umirobot_edu.instructor.grading.runner import Assignment

A02 = ASSIGNMENTS / "02_quaternions"
HONEST = CASES / "honest" / "02_quaternions"
QUATERNION = "library:umirobot_edu/maths/quaternion.py"


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    """The honest submissions and the library copy, graded in one batch (with the similarity pass)."""
    require_isolation_or_skip()
    assignment = Assignment.load(A02)
    work = tmp_path_factory.mktemp("similarity")
    subs = work / "submissions"
    subs.mkdir()
    paths = [build_submission(assignment, parse_case(case), subs) for case in sorted(HONEST.glob("*.py"))]
    out = work / "out"
    results = grade(A02, paths, out, **dict(FAST, similarity=True))
    return out, {r.name: r for r in results}


def test_every_submission_keeps_its_marks_the_report_only_flags(graded):
    out, results = graded
    assert set(results) == {"ana", "ben", "chen", "copied_library"}
    for name, res in results.items():  # the copy too: similarity is a flag for a person, never a mark
        assert res.score == res.max_score, (name, res.notes, [(t.name, t.output) for t in res.tests])
    saved = json.loads((out / "results" / "copied_library.json").read_text())
    assert saved["score"] == results["copied_library"].max_score
    assert "FLAG" not in json.dumps(saved) and "library:" not in json.dumps(saved)  # nothing of the report there


def test_a_library_copy_with_renamed_variables_is_flagged(graded):
    out, _ = graded
    rows = read_csv(out / similarity.CSV_NAME)
    flagged = [(r["submission"], r["against"]) for r in rows if r["flagged"] == "yes"]
    assert flagged == [("copied_library", QUATERNION)], rows
    (copy,) = [r for r in rows if r["flagged"] == "yes"]
    assert float(copy["score"]) > similarity.DEFAULT_THRESHOLD and int(copy["matched"]) >= similarity.MIN_MATCHED
    assert copy["cells"], "the report names the notebook cells holding the copied code"
    book = {r["submission"]: r for r in read_csv(out / "gradebook.csv")}
    assert book["copied_library"]["similarity"].startswith("FLAG ") and QUATERNION in book["copied_library"]["similarity"]
    html = (out / similarity.HTML_NAME).read_text()
    assert "copied_library" in html and "quaternion.py" in html
    for path in (out / similarity.CSV_NAME, out / similarity.JSON_NAME, out / similarity.HTML_NAME):
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, path  # students' code and names
    assert stat.S_IMODE((out / similarity.DIR_NAME).stat().st_mode) == 0o700


def test_honest_submissions_stay_below_the_threshold_pairwise_and_against_every_source(graded):
    out, _ = graded
    rows = read_csv(out / similarity.CSV_NAME)
    honest = {"ana", "ben", "chen"}
    for row in rows:
        if row["submission"] in honest and row["against"]:
            assert row["flagged"] == "" and float(row["score"]) < similarity.DEFAULT_THRESHOLD, row
    book = {r["submission"]: r for r in read_csv(out / "gradebook.csv")}
    for name in honest:
        assert not book[name]["similarity"].startswith("FLAG"), book[name]
    # the column is the instructor's only: not in the LMS exports, not in the students' feedback
    for export in ("gradebook-moodle.csv", "gradebook-canvas.csv"):
        text = (out / export).read_text()
        assert "FLAG" not in text and "similarity" not in text.lower(), export
    for feedback in (out / "feedback").rglob("*"):
        if feedback.is_file():
            assert "FLAG" not in feedback.read_text(errors="replace") and "similarity" not in feedback.read_text(
                errors="replace").lower(), feedback


def _fake_batch(tmp_path: Path, cases: dict[str, str]) -> Path:
    """An OUT folder whose results/ names the submissions and whose kept code is each case's cells."""
    assignment = Assignment.load(A02)
    out = tmp_path / "out"
    (out / "results").mkdir(parents=True)
    for name, text in cases.items():
        case = dict(parse_case(HONEST / "ana.py"), name=name, cells=[text]) if text else \
            {"name": name, "base": "student", "delete": [], "expect_fail": set(), "cells": []}
        notebook = build_submission(assignment, case, tmp_path)
        (out / "results" / f"{name}.json").write_text("{}")
        similarity.store_code(out, name, notebook)
    return out


def test_a_copy_between_two_students_is_flagged_and_the_untouched_handout_is_no_one_s_code(tmp_path):
    ana = (HONEST / "ana.py").read_text()
    renamed = (ana.replace("p0", "u0").replace("q0", "w0").replace("real", "scal").replace("out", "res")
               .replace("turned", "spun").replace("size", "length"))
    out = _fake_batch(tmp_path, {"ana": ana, "dan": renamed, "eve": "", "fay": ""})
    assignment = Assignment.load(A02)
    report = similarity.compute(assignment, out, similarity.handout_code(student_notebook(assignment)))
    flagged = {(p.submission, p.against) for p in report.flagged()}
    assert flagged == {("ana", "submission:dan"), ("dan", "submission:ana")}, flagged
    # eve and fay handed in the student version untouched: the handout is boilerplate, never shared code
    assert report.best["eve"] is None and report.best["fay"] is None
    column = similarity.load_column(out)
    assert column["eve"].startswith("no code of its own") and column["dan"].startswith("FLAG ")
    # a submission regraded without the pass reads "not checked", never an old verdict
    (out / similarity.DIR_NAME / "dan.py").write_text("x = 1\n")
    assert similarity.load_column(out)["dan"].startswith("not checked")


def test_bad_thresholds_and_a_missing_out_folder_are_refused_with_what_was_expected(tmp_path, capsys):
    for bad in ("high", -0.1, 1.5):
        with pytest.raises(ValueError, match="between 0 and 1"):
            similarity.check_threshold(bad)
    assert similarity_cli("similarity", [str(A02), str(tmp_path / "nothing")]) == 2
    assert "no results/ folder" in capsys.readouterr().err


def test_the_command_reruns_the_pass_with_another_threshold(tmp_path, capsys):
    ana = (HONEST / "ana.py").read_text()
    out = _fake_batch(tmp_path, {"ana": ana, "ben": (HONEST / "ben.py").read_text()})
    assert similarity_cli("similarity", [str(A02), str(out), "--similarity-threshold", "0.01"]) == 0
    printed = capsys.readouterr().out
    assert "pair(s) at or above 0.01" in printed
    params = json.loads((out / similarity.JSON_NAME).read_text())["parameters"]
    assert params["threshold"] == 0.01 and params["copydetect"]


def test_grade_refuses_before_grading_when_copydetect_is_missing(tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_copydetect(name, *args, **kwargs):
        if name == "copydetect" or name.startswith("copydetect."):
            raise ImportError("No module named 'copydetect'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_copydetect)
    nb = tmp_path / "s.ipynb"
    shutil.copy(A02 / "02_quaternions.ipynb", nb)
    with pytest.raises(similarity.SimilarityUnavailable, match="no-similarity"):
        grade(A02, [nb], tmp_path / "out", **dict(FAST, similarity=True))
    assert not (tmp_path / "out" / "results").exists()  # nothing ran, nothing written
