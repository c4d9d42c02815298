"""Which notebook of a student's folder is graded, and what its results file is called (issue 23, item 6).

A folder of an LMS download holding several notebooks is graded only when
exactly one of them differs from the untouched handout (a student's real
``_final`` notebook beside the handout was once graded 0/21 without a word);
otherwise it scores 0 with a note naming every notebook. Submission names keep
letters of any script (NFC, so macOS's NFD "José" is Windows's "José"), and
two names one case-insensitive disk would store as one file are refused.
"""
from __future__ import annotations

import csv
import io
import shutil
import unicodedata
from pathlib import Path

import nbformat
import pytest
from grading_submissions.cases import ASSIGNMENTS, FAST

from umirobot_edu.instructor.grading import similarity
from umirobot_edu.instructor.grading.commands import grade, student_notebook
from umirobot_edu.instructor.grading.roster import discover_submissions, is_result_name, result_name
from umirobot_edu.instructor.grading.runner import Assignment

A01 = ASSIGNMENTS / "01_servo_maths"
SOLUTION = A01 / "01_servo_maths.ipynb"
HANDOUT_NAME = SOLUTION.name


@pytest.fixture(scope="module")
def handout() -> nbformat.NotebookNode:
    return student_notebook(Assignment.load(A01))


@pytest.fixture(scope="module")
def handout_cells(handout) -> list[str]:
    return [c.source for c in handout.cells if c.cell_type == "code"]


def _write(nb, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, str(path))
    return path


def _run_handout(handout) -> nbformat.NotebookNode:
    """The handout as a student saves it after running it: outputs, counts, trailing spaces; no edit."""
    nb = nbformat.from_dict(handout)
    for n, cell in enumerate(c for c in nb.cells if c.cell_type == "code"):
        cell.execution_count = n + 1
        cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text="ran\n")]
        cell.source = "\n" + cell.source + "  \n"
    nb.cells.append(nbformat.v4.new_code_cell("   "))  # the empty cell Jupyter leaves at the end
    return nb


def _with_cell(source: str) -> nbformat.NotebookNode:
    nb = nbformat.read(str(SOLUTION), as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(source))
    return nb


@pytest.fixture(scope="module")
def download(tmp_path_factory, handout) -> Path:
    """An LMS download: (a) handout + _final, (b) three notebooks two changed, (c) handouts only."""
    subs = tmp_path_factory.mktemp("download")
    a = subs / "Ana_1001_assignsubmission_file_"
    _write(handout, a / HANDOUT_NAME)
    _write(nbformat.read(str(SOLUTION), as_version=4), a / "01_servo_maths_final.ipynb")
    # Jupyter's autosave copy never counts, even though it differs from the handout
    _write(_with_cell("x = 1"), a / ".ipynb_checkpoints" / "01_servo_maths_final-checkpoint.ipynb")
    b = subs / "Ben_1002_assignsubmission_file_"
    _write(handout, b / HANDOUT_NAME)
    _write(nbformat.read(str(SOLUTION), as_version=4), b / "01_servo_maths_final.ipynb")
    _write(_with_cell("print('second try')"), b / "try2" / "01_servo_maths_v2.ipynb")
    c = subs / "Cy_1003_assignsubmission_file_"
    _write(handout, c / HANDOUT_NAME)
    _write(_run_handout(handout), c / "01_servo_maths (1).ipynb")
    return subs


def _by_name(found) -> dict:
    return {s.name: s for s in found}


def test_handout_beside_a_changed_notebook_grades_the_changed_one(download, handout_cells):
    found = _by_name(discover_submissions([download], expected=HANDOUT_NAME, handout_cells=handout_cells))
    ana = found["Ana_1001_assignsubmission_file"]
    assert ana.problem is None and ana.path.name == "01_servo_maths_final.ipynb"
    (note,) = ana.notes
    assert note.startswith("the folder Ana_1001_assignsubmission_file_ ")
    assert "graded 01_servo_maths_final.ipynb" in note and "not graded" in note and HANDOUT_NAME in note
    assert "checkpoint" not in note


def test_several_changed_notebooks_or_none_changed_grade_nothing_and_name_them_all(download, handout_cells):
    found = _by_name(discover_submissions([download], expected=HANDOUT_NAME, handout_cells=handout_cells))
    ben = found["Ben_1002_assignsubmission_file"]
    assert ben.path == download / "Ben_1002_assignsubmission_file_" and ben.problem.startswith("the folder ")
    for name in (HANDOUT_NAME, "01_servo_maths_final.ipynb", "try2/01_servo_maths_v2.ipynb"):
        assert name in ben.problem, ben.problem
    assert "3 notebooks" in ben.problem and "2 of them" in ben.problem
    cy = found["Cy_1003_assignsubmission_file"]
    assert cy.path == download / "Cy_1003_assignsubmission_file_"
    assert HANDOUT_NAME in cy.problem and "01_servo_maths (1).ipynb" in cy.problem and "unchanged" in cy.problem


def test_without_the_handout_a_folder_of_several_notebooks_says_which_one_was_graded(download):
    found = _by_name(discover_submissions([download], expected=HANDOUT_NAME))
    ana = found["Ana_1001_assignsubmission_file"]
    assert ana.path.name == HANDOUT_NAME and "01_servo_maths_final.ipynb" in ana.notes[0]  # never silent
    assert found["Ben_1002_assignsubmission_file"].path.name == HANDOUT_NAME


def test_one_untouched_handout_is_graded_with_a_note(tmp_path, handout, handout_cells):
    _write(_run_handout(handout), tmp_path / "Dee" / HANDOUT_NAME)
    (dee,) = discover_submissions([tmp_path / "Dee"], expected=HANDOUT_NAME, handout_cells=handout_cells)
    assert dee.problem is None and dee.path.name == HANDOUT_NAME
    assert dee.notes == [f"the folder Dee holds only the handout, unchanged ({HANDOUT_NAME})"]
    _write(_with_cell("x = 1"), tmp_path / "Eve" / HANDOUT_NAME)
    (eve,) = discover_submissions([tmp_path / "Eve"], expected=HANDOUT_NAME, handout_cells=handout_cells)
    assert eve.notes == []


def test_a_real_grade_of_the_download_scores_and_notes_each_folder(download, tmp_path):
    out = tmp_path / "out"
    results = {r.name: r for r in grade(A01, [download], out, **FAST)}
    ana = results["Ana_1001_assignsubmission_file"]
    assert ana.score == ana.max_score == 21, ana.notes
    assert ana.path.endswith("01_servo_maths_final.ipynb")
    assert HANDOUT_NAME in ana.notes[0] and "not graded" in ana.notes[0]
    ben, cy = results["Ben_1002_assignsubmission_file"], results["Cy_1003_assignsubmission_file"]
    assert ben.score == 0 and cy.score == 0
    assert "try2/01_servo_maths_v2.ipynb" in ben.notes[0] and "01_servo_maths (1).ipynb" in cy.notes[0]
    rows = {r["submission"]: r for r in csv.DictReader(io.StringIO((out / "gradebook.csv").read_text()))}
    assert rows["Ana_1001_assignsubmission_file"]["score"] == "21"
    assert HANDOUT_NAME in rows["Ana_1001_assignsubmission_file"]["notes"]  # the notes column says it
    assert "01_servo_maths_final.ipynb" in rows["Ben_1002_assignsubmission_file"]["notes"]
    assert rows["Cy_1003_assignsubmission_file"]["score"] == "0" and "unchanged" in rows["Cy_1003_assignsubmission_file"]["notes"]


# -- names -----------------------------------------------------------------------------------------
NFC = unicodedata.normalize("NFC", "José Muñoz")
NFD = unicodedata.normalize("NFD", "José Muñoz")


def test_nfc_and_nfd_names_are_one_name_with_their_letters(tmp_path):
    assert NFC != NFD and result_name(NFC) == result_name(NFD) == "José_Muñoz"
    shutil.copy(SOLUTION, tmp_path / f"{NFD}.ipynb")
    (sub,) = discover_submissions([tmp_path / f"{NFD}.ipynb"])
    assert sub.name == "José_Muñoz" and unicodedata.is_normalized("NFC", sub.name)
    shutil.copy(SOLUTION, tmp_path / f"{NFC}.ipynb")  # the same student twice, once from each system
    with pytest.raises(ValueError, match="share the name") as caught:
        discover_submissions([tmp_path])
    assert str(tmp_path / f"{NFC}.ipynb") in str(caught.value) and str(tmp_path / f"{NFD}.ipynb") in str(caught.value)


@pytest.mark.parametrize("raw, expected", [
    ("李小龙", "李小龙"), ("Σωκράτης", "Σωκράτης"), ("हिन्दी", "हिन्दी"), ("Zoë O'Brien", "Zoë_O_Brien"),
    ("../../etc/passwd", "etc_passwd"), ("a\\b", "a_b"), ("a/b", "a_b"), ("tab\there\nnew", "tab_here_new"),
    ("\u202eevil", "evil"), ("a\u200bb", "a_b"), (".", "submission"), ("..", "submission"), ("", "submission"),
    ("con", "_con"), ("NUL.txt", "_NUL.txt"), ("<script>", "script"), ("Ana_1001_assign_", "Ana_1001_assign"),
])
def test_result_names_keep_letters_of_any_script_and_nothing_a_path_or_page_could_misread(raw, expected):
    assert result_name(raw) == expected
    assert result_name(expected) == expected and is_result_name(expected)  # a safe name stays as it is
    assert is_result_name(raw) == (raw == expected)


def test_a_long_name_fits_a_file_name():
    name = result_name("学" * 300)
    assert len(name.encode("utf-8")) <= 200 and set(name) == {"学"} and is_result_name(name)


def test_names_equal_but_for_case_are_refused_naming_both(tmp_path):
    batch = tmp_path / "batch"
    batch.mkdir()
    for stem in ("Ana", "ana"):
        shutil.copy(SOLUTION, batch / f"{stem}.ipynb")
    with pytest.raises(ValueError, match="share the name") as caught:
        discover_submissions([batch])
    message = str(caught.value)
    assert str(batch / "Ana.ipynb") in message and str(batch / "ana.ipynb") in message and "rename" in message
    with pytest.raises(ValueError, match="share the name"):
        grade(A01, [batch], tmp_path / "out", **FAST)
    assert not (tmp_path / "out").exists()  # refused before anything was graded or written


def test_equal_file_names_in_two_folders_take_their_folders_names_whatever_the_case(tmp_path):
    for who, stem in (("alice", "NB"), ("bob", "nb")):
        (tmp_path / who).mkdir()
        shutil.copy(SOLUTION, tmp_path / who / f"{stem}.ipynb")
    found = discover_submissions([tmp_path / "alice" / "NB.ipynb", tmp_path / "bob" / "nb.ipynb"])
    assert [s.name for s in found] == ["alice", "bob"]


def test_similarity_keeps_code_under_the_same_names(tmp_path):
    notebook = shutil.copy(SOLUTION, tmp_path / "José.ipynb")
    similarity.store_code(tmp_path / "out", "José_Muñoz", notebook)
    assert (tmp_path / "out" / "similarity" / "José_Muñoz.py").is_file()
    for bad in ("../x", "a/b", "Jose\u0301", "", ".."):
        with pytest.raises(ValueError, match="submission name"):
            similarity.store_code(tmp_path / "out", bad, notebook)
