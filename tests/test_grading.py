"""The grading tools: student version, manifest checks, overwrite refusal, CLI, Gradescope."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile

import nbformat
import pytest

from grading_submissions.cases import ASSIGNMENTS, FAST
from umirobot_edu import cli as top_cli
from umirobot_edu.course.grading.commands import _stub_solutions, assign, grade
from umirobot_edu.course.grading.runner import Assignment, AssignmentError
from umirobot_edu.course.grading.sandbox import Limits, Sandbox, StudentCrash, StudentError, StudentTimeout

A01 = ASSIGNMENTS / "01_servo_maths"


def test_stub_replaces_solution_regions_at_their_indentation():
    src = "def f(x):\n    y = 1\n    ### BEGIN SOLUTION\n    return x + y\n    ### END SOLUTION\n"
    out = _stub_solutions(src, "cell 0")
    assert "return x + y" not in out and "y = 1" in out
    assert '    raise NotImplementedError("f: replace this line with your code")' in out
    ns = {}
    exec(out, ns)
    with pytest.raises(NotImplementedError):
        ns["f"](1)


@pytest.mark.parametrize("src, what", [
    ("### BEGIN SOLUTION\nx = 1\n", "never closed"),
    ("x = 1\n### END SOLUTION\n", "without"),
    ("### BEGIN SOLUTION\n### BEGIN SOLUTION\n", "inside another"),
    ("### BEGIN SOLUTIONS\nx = 1\n", "malformed"),
])
def test_bad_markers_are_reported_with_their_place(src, what):
    with pytest.raises(AssignmentError, match=what):
        _stub_solutions(src, "nb.ipynb, cell 3")


def test_manifest_errors_say_what_is_wrong(tmp_path):
    with pytest.raises(AssignmentError, match="no manifest.json"):
        Assignment.load(tmp_path)
    shutil.copytree(A01, tmp_path / "a")
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    manifest["tests"][0]["visibility"] = "secret"
    (tmp_path / "a" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(AssignmentError, match="visibility must be one of"):
        Assignment.load(tmp_path / "a")
    manifest["tests"][0]["visibility"] = "visible"
    manifest["tests"].pop()
    (tmp_path / "a" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(AssignmentError, match="not in the manifest"):
        Assignment.load(tmp_path / "a").load_test_functions()


def test_assign_refuses_to_overwrite_and_keeps_bundle_private(tmp_path):
    written = assign(A01, tmp_path)
    assert oct(written["bundle"].stat().st_mode & 0o777) == "0o700"
    assert sorted(p.name for p in written["bundle"].iterdir()) == \
        ["01_servo_maths.ipynb", "manifest.json", "tests_hidden.py"]
    before = written["student"].read_bytes()
    with pytest.raises(FileExistsError, match="refusing to overwrite"):
        assign(A01, tmp_path)
    assert written["student"].read_bytes() == before
    assign(A01, tmp_path, force=True)


def test_grade_refuses_to_overwrite_results_and_gradebook(tmp_path):
    sub = tmp_path / "alice.ipynb"
    shutil.copy(A01 / "01_servo_maths.ipynb", sub)
    grade(A01, [sub], tmp_path / "out", **FAST)
    gradebook = (tmp_path / "out" / "gradebook.csv").read_text()
    with pytest.raises(FileExistsError, match="refusing to overwrite"):
        grade(A01, [sub], tmp_path / "out", **FAST)
    assert (tmp_path / "out" / "gradebook.csv").read_text() == gradebook
    with pytest.raises(ValueError, match="share the name"):
        grade(A01, [sub, sub], tmp_path / "other")


def test_unreadable_submission_scores_zero_with_a_reason(tmp_path):
    bad = tmp_path / "broken.ipynb"
    bad.write_text("{ this is not json")
    (result,) = grade(A01, [bad], tmp_path / "out", **FAST)
    assert result.score == 0 and "Could not read the notebook" in " ".join(result.notes)


def test_cli_assign_and_grade(tmp_path, capsys):
    assert top_cli.main(["assign", str(A01), "--out", str(tmp_path / "a")]) == 0
    student = tmp_path / "a" / "student" / "01_servo_maths.ipynb"
    assert student.is_file()
    sub = tmp_path / "bob.ipynb"
    shutil.copy(A01 / "01_servo_maths.ipynb", sub)
    code = top_cli.main(["grade", str(tmp_path / "a" / "grading"), str(sub), str(student),
                         "--out", str(tmp_path / "g"), "--test-timeout", "2"])
    assert code == 0
    out = capsys.readouterr().out
    assert "bob: 21 / 21" in out and "01_servo_maths: 0 / 21" in out
    assert top_cli.main(["grade", str(A01), str(sub), "--out", str(tmp_path / "g")]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err


def test_sandbox_survives_each_kind_of_failure():
    cells = [(0, "import numpy as np"), (1, "def ok(x):\n    return np.asarray(x) * 2"),
             (2, "def loop():\n    while True:\n        pass"), (3, "def die():\n    import os\n    os._exit(7)"),
             (4, "def boom():\n    raise KeyError('k')"), (5, "while True:\n    pass")]
    with Sandbox(cells, ["ok", "loop", "die", "boom"], Limits(cell_timeout=2.0)) as sb:
        report = sb.start()
        assert [c.status for c in report.cells] == ["ok", "ok", "ok", "ok", "ok", "skipped"]
        with pytest.raises(StudentTimeout):
            sb.call("loop", timeout=0.5)
        assert sb.call("ok", ([1, 2],)).tolist() == [2, 4]
        with pytest.raises(StudentCrash, match="code 7"):
            sb.call("die")
        with pytest.raises(StudentError, match="KeyError"):
            sb.call("boom")
        assert sb.call("ok", (3,)) == 6


def test_gradescope_autograder_zip_runs_in_a_copy_of_the_layout(tmp_path):
    written = assign(A01, tmp_path / "assigned")
    root = tmp_path / "autograder"
    with zipfile.ZipFile(written["autograder"]) as zf:
        names = zf.namelist()
        assert {"setup.sh", "run_autograder", "grading/manifest.json", "grading/tests_hidden.py",
                "package/umirobot_edu/course/grading/commands.py", "package/pyproject.toml"} <= set(names)
        zf.extractall(root / "source")
    assert subprocess.run(["bash", "-n", str(root / "source" / "setup.sh")]).returncode == 0
    (root / "submission").mkdir()
    nb = nbformat.read(str(A01 / "01_servo_maths.ipynb"), as_version=4)
    # break one function so the score is partial
    for cell in nb.cells:
        if "def counts_to_volts" in cell.source:
            cell.source = "def counts_to_volts(counts):\n    return 0.0\n"
    nbformat.write(nb, str(root / "submission" / "my_work.ipynb"))
    env = dict(os.environ, UMIROBOT_GRADESCOPE_ROOT=str(root), UMIROBOT_PYTHON=sys.executable)
    proc = subprocess.run(["bash", str(root / "source" / "run_autograder")], env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((root / "results" / "results.json").read_text())
    by_name = {t["name"]: t for t in data["tests"]}
    assert by_name["test_counts_to_volts"]["score"] == 0
    assert by_name["test_pulse_endpoints"]["score"] == by_name["test_pulse_endpoints"]["max_score"]
    assert 0 < data["score"] < sum(t["max_score"] for t in data["tests"])
    assert "expected" in by_name["test_counts_to_volts"]["output"]
    assert "graded my_work.ipynb" in data["output"]


def test_many_hanging_cells_stop_at_the_submission_time_limit(tmp_path):
    nb = nbformat.read(str(A01 / "01_servo_maths.ipynb"), as_version=4)
    nb.cells += [nbformat.v4.new_code_cell("while True:\n    pass") for _ in range(6)]
    sub = tmp_path / "hangs.ipynb"
    nbformat.write(nb, str(sub))
    (result,) = grade(A01, [sub], tmp_path / "out", cell_timeout=1.0, submission_timeout=3.0)
    assert "total time limit" in " ".join(result.notes)
    assert result.score == 0 and all(t.status == "not run" for t in result.tests)


def test_codec_round_trips_what_notebooks_return():
    import numpy as np
    from hypothesis import given, settings
    from hypothesis import strategies as st
    from hypothesis.extra import numpy as hnp

    from umirobot_edu.course.grading.child import decode, dumps, encode

    arrays = hnp.arrays(st.sampled_from([np.float64, np.int64, np.bool_]), hnp.array_shapes(max_dims=3, max_side=4))
    leaves = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12), st.floats(allow_nan=False),
                       st.text(max_size=5), arrays)
    values = st.recursive(leaves, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                          st.tuples(inner, inner),
                                                          st.dictionaries(st.text(max_size=3), inner, max_size=3)),
                          max_leaves=8)

    def same(a, b):
        if isinstance(a, np.ndarray):
            return (isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
                    and np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))
        if isinstance(a, (list, tuple)):
            return type(a) is type(b) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
        if isinstance(a, dict):
            return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
        return a == b and type(a) is type(b)

    @settings(max_examples=150, deadline=None)
    @given(values)
    def round_trip(value):
        assert same(decode(json.loads(dumps(encode(value)))), value)

    round_trip()
    with pytest.raises(TypeError, match="cannot be sent"):
        encode(object())
    with pytest.raises(ValueError, match="refusing"):
        decode({"__ndarray__": [], "dtype": "object", "shape": [0]})


def test_gradescope_entry_reports_a_broken_bundle_in_results(tmp_path):
    from umirobot_edu.course.grading.gradescope import main

    (tmp_path / "source" / "grading").mkdir(parents=True)
    (tmp_path / "submission").mkdir()
    assert main(["--root", str(tmp_path)]) == 1
    data = json.loads((tmp_path / "results" / "results.json").read_text())
    assert data["score"] == 0 and "no manifest.json" in data["output"]


def test_gradescope_without_a_notebook_says_what_to_upload(tmp_path):
    from umirobot_edu.course.grading.gradescope import main
    from umirobot_edu.course.grading.commands import write_bundle

    write_bundle(Assignment.load(A01), tmp_path / "source" / "grading")
    (tmp_path / "submission").mkdir()
    (tmp_path / "submission" / "notes.txt").write_text("hello")
    assert main(["--root", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "results" / "results.json").read_text())
    assert data["score"] == 0 and "upload 01_servo_maths.ipynb" in data["output"]
    assert len(data["tests"]) == len(Assignment.load(A01).tests)
