"""Every assignment: the instructor source earns full marks, the student version zero,
and each deliberately wrong submission in tests/grading_submissions/ fails exactly the
tests its header names (partial credit)."""
from __future__ import annotations

import json
import shutil

import nbformat
import pytest
from grading_submissions.cases import ASSIGNMENTS, FAST, build_submission, cases_for, parse_case

from umirobot_edu.instructor.grading.commands import assign, grade
from umirobot_edu.instructor.grading.runner import Assignment

NAMES = sorted(p.name for p in ASSIGNMENTS.iterdir() if (p / "manifest.json").is_file())


_GRADED: dict = {}


@pytest.fixture(scope="module", params=NAMES)
def graded(request, tmp_path_factory):
    return _grade_all(request.param, tmp_path_factory)


@pytest.fixture(scope="module")
def graded01(tmp_path_factory):
    return _grade_all("01_servo_maths", tmp_path_factory)


def _grade_all(name, tmp_path_factory):
    """Assign, then grade the instructor source, the student version and every case (once per module)."""
    if name in _GRADED:
        return _GRADED[name]
    tmp = tmp_path_factory.mktemp(name)
    written = assign(ASSIGNMENTS / name, tmp / "assigned")
    assignment = Assignment.load(written["bundle"])
    subs = tmp / "subs"
    subs.mkdir()
    shutil.copy(assignment.notebook, subs / "instructor.ipynb")
    shutil.copy(written["student"], subs / "student.ipynb")
    cases = {c["name"]: c for c in map(parse_case, cases_for(name))}
    paths = [subs / "instructor.ipynb", subs / "student.ipynb"]
    paths += [build_submission(assignment, c, subs) for c in cases.values()]
    overrides = dict(FAST)
    overrides["test_timeout"] = max(FAST["test_timeout"], assignment.test_timeout)
    # no case hangs in a cell, and importing cvxpy (06) alone takes 5-8 s on a loaded 2-core machine
    overrides["cell_timeout"] = 20.0
    overrides["similarity"] = True  # the report's pass over every assignment's bundle, handout and cases
    results = grade(written["bundle"], paths, tmp / "graded", **overrides)
    _GRADED[name] = {"assignment": assignment, "results": {r.name: r for r in results}, "cases": cases,
                     "out": tmp / "graded", "written": written}
    return _GRADED[name]


def test_instructor_source_earns_full_marks(graded):
    r = graded["results"]["instructor"]
    failing = {t.name: t.output for t in r.tests if t.status != "passed"}
    assert not failing, failing
    assert r.score == r.max_score > 0


def test_student_version_earns_zero_without_crashing(graded):
    r = graded["results"]["student"]
    assert r.score == 0
    assert len(r.tests) == len(graded["assignment"].tests)
    for t in r.tests:
        assert t.status == "failed", (t.name, t.status, t.output)
        assert "NotImplementedError" in t.output or "not defined" in t.output, t.output


def test_student_version_has_no_solutions_or_hidden_tests(graded):
    student = graded["written"]["student"]
    text = student.read_text()
    assert "BEGIN SOLUTION" not in text and "END SOLUTION" not in text
    tests_text = (ASSIGNMENTS / graded["assignment"].name / "tests_hidden.py").read_text()
    for line in tests_text.splitlines():
        if line.startswith("def test_"):
            assert line.split("(")[0][4:] not in text
    nb = nbformat.read(str(student), as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code")
    publics = [c for c in nb.cells if "public-tests" in c.metadata.get("tags", [])]
    assert publics and all("more tests are run when graded" in c.source for c in publics)


def test_wrong_submissions_fail_exactly_the_named_tests(graded):
    problems = []
    for name, case in graded["cases"].items():
        r = graded["results"][name]
        failed = {t.name for t in r.tests if t.status != "passed"}
        if failed != case["expect_fail"]:
            problems.append(f"{name}: failed {sorted(failed)}, expected {sorted(case['expect_fail'])}; "
                            + "; ".join(t.output[:300] for t in r.tests if t.name in failed ^ case["expect_fail"]))
        if case["expect_fail"]:
            assert 0 <= r.score < r.max_score
    assert not problems, "\n".join(problems)


NO_WORK = ("no_work_identity", "no_work_zeros", "no_work_raises")


def test_no_work_scores_at_most_ten_percent(graded):
    """Identity, zeros or raising everywhere: every "rejects bad input" or property test first asks
    for a correct value, so a submission that does no work earns at most 10 % of the marks."""
    missing = [n for n in NO_WORK if n not in graded["cases"]]
    assert not missing, f"{graded['assignment'].name} lacks the no-work cases {missing}"
    for name in NO_WORK:
        r = graded["results"][name]
        passed = [t.name for t in r.tests if t.status == "passed"]
        assert r.score <= 0.1 * r.max_score, (name, r.score, r.max_score, passed)


@pytest.mark.parametrize("name", ["03_forward_kinematics", "04_jacobians"])
def test_joints_counted_q0_to_q4_and_one_sign_rule(name):
    """Joints are q0..q4 (DH rows 0..4), as the library counts them; the paper's 1-based names are
    mapped once, in 03. And 03 states one rule for the quaternion's sign (either is accepted)."""
    nb = nbformat.read(str(ASSIGNMENTS / name / f"{name}.ipynb"), as_version=4)
    text = "\n".join(c.source for c in nb.cells)
    for one_based in ("q_5", "q_1, \\dots", "{i-1}", "prod_{i=1}^{5}", "| 1 | 2 | 3 | 4 | 5 |"):
        assert one_based not in text, (name, one_based)
    if name == "03_forward_kinematics":
        assert "| 0 | 1 | 2 | 3 | 4 |" in text and "its $d_1$" in text
        assert "w \\ge 0$." not in text and "either sign is accepted" in text


def test_results_and_gradebook_written(graded):
    out = graded["out"]
    for name in graded["results"]:
        data = json.loads((out / "results" / f"{name}.json").read_text())
        assert set(data) >= {"score", "tests", "output"}
        for t in data["tests"]:
            assert set(t) >= {"name", "score", "max_score", "visibility", "output"}
            assert t["visibility"] in {"visible", "hidden", "after_due_date", "after_published"}
        assert abs(data["score"] - sum(t["score"] for t in data["tests"])) < 1e-9
    rows = (out / "gradebook.csv").read_text().splitlines()
    assert len(rows) == 1 + len(graded["results"])


@pytest.mark.parametrize("name", NAMES)
def test_instructor_notebook_runs_top_to_bottom_in_jupyter(name, tmp_path):
    """The public self-checks pass on the solutions when run the way students run them."""
    from nbclient import NotebookClient

    nb = nbformat.read(str(ASSIGNMENTS / name / f"{name}.ipynb"), as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), "commit notebooks cleared"
    for provided in Assignment.load(ASSIGNMENTS / name).provided_files():  # beside the notebook, as students get it
        shutil.copy(provided, tmp_path / provided.name)
    NotebookClient(nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    printed = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    publics = sum("public-tests" in c.metadata.get("tags", []) for c in nb.cells)
    assert printed.count("public tests passed; more tests are run when graded") == publics > 0


def test_feedback_names_input_expected_and_received(graded01):
    graded = graded01
    r = graded["results"]["volts_over_1024_no_checks"]
    out = next(t.output for t in r.tests if t.name == "test_counts_to_volts")
    assert "counts_to_volts(1023): expected 5" in out and "got 4.995" in out and "random seed" in out
    crash = next(t.output for t in graded["results"]["segfault"].tests if t.status != "passed")
    assert "SIGSEGV" in crash
    hang = next(t.output for t in graded["results"]["infinite_loop"].tests if t.status != "passed")
    assert "no answer within" in hang
    missing = next(t.output for t in graded["results"]["deleted_cell"].tests if t.status != "passed")
    assert "calibration_from_samples not defined" in missing
    syntax = graded["results"]["syntax_error"]
    assert any("SyntaxError" in n for n in syntax.notes)
    # a huge print is capped: the results file stays small
    size = (graded["out"] / "results" / "huge_print.json").stat().st_size
    assert size < 50_000, size


def test_the_similarity_report_flags_the_solution_handed_in_and_not_the_handout(graded):
    """Every assignment: the instructor notebook handed in is flagged against the solution; the
    untouched handout has no code of its own (copydetect's boilerplate); no score changed. (The
    deliberately wrong cases are the solution with one function broken: flagged too, by construction.)"""
    import csv

    from umirobot_edu.instructor.grading.similarity import CSV_NAME, load_column

    with open(graded["out"] / CSV_NAME, newline="", encoding="utf-8") as fh:
        rows = {(r["submission"], r["against"]): r for r in csv.DictReader(fh)}
    solution = rows[("instructor", "solution")]
    assert solution["flagged"] == "yes" and float(solution["score"]) > 0.95, solution
    column = load_column(graded["out"])
    assert column["instructor"].startswith("FLAG 100% "), column
    assert column["student"].startswith("no code of its own"), column
    assert graded["results"]["instructor"].score == graded["results"]["instructor"].max_score
