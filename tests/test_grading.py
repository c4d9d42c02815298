"""The grading tools: student version, manifest checks, overwrite refusal, CLI, Gradescope."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import nbformat
import pytest
from grading_submissions.cases import ASSIGNMENTS, FAST, UNSAFE

from umirobot_edu import cli as top_cli
from umirobot_edu.instructor.grading.commands import _stub_solutions, assign, grade
from umirobot_edu.instructor.grading.runner import Assignment, AssignmentError
from umirobot_edu.instructor.grading.sandbox import Limits, Sandbox, StudentCrash, StudentError, StudentTimeout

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
                         "--out", str(tmp_path / "g"), "--test-timeout", "2"]
                        + (["--unsafe-no-sandbox"] if UNSAFE else []))
    assert code == 0
    out = capsys.readouterr().out
    assert "bob: 21 / 21" in out and "01_servo_maths: 0 / 21" in out
    assert top_cli.main(["grade", str(A01), str(sub), "--out", str(tmp_path / "g")]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err


def test_a_course_cloned_under_tmp_grades_correct_work_in_full(tmp_path):
    """The sandbox's private /tmp must not hide a package that lives under the host's /tmp."""
    from grading_submissions.cases import require_isolation_or_skip

    require_isolation_or_skip()
    clone = Path(tempfile.mkdtemp(dir="/tmp", prefix="umirobot-clone-"))
    try:
        shutil.copytree(Path(top_cli.__file__).parent, clone / "umirobot_edu",
                        ignore=shutil.ignore_patterns("__pycache__"))
        sub = tmp_path / "bob.ipynb"
        shutil.copy(A01 / "01_servo_maths.ipynb", sub)
        env = dict(os.environ, PYTHONPATH=str(clone))  # before the editable install's finder
        where = subprocess.run([sys.executable, "-c", "import umirobot_edu; print(umirobot_edu.__file__)"],
                               env=env, cwd=tmp_path, capture_output=True, text=True, timeout=60)
        assert where.stdout.startswith(str(clone)), where.stdout + where.stderr  # the copy, not the repository
        done = subprocess.run([sys.executable, "-m", "umirobot_edu", "grade", str(A01), str(sub),
                               "--out", str(tmp_path / "g"), "--test-timeout", "5"],
                              env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0 and "bob: 21 / 21" in done.stdout, done.stdout + done.stderr
    finally:
        shutil.rmtree(clone, ignore_errors=True)


def test_sandbox_survives_each_kind_of_failure():
    cells = [(0, "import numpy as np"), (1, "def ok(x):\n    return np.asarray(x) * 2"),
             (2, "def loop():\n    while True:\n        pass"), (3, "def die():\n    import os\n    os._exit(7)"),
             (4, "def boom():\n    raise KeyError('k')"), (5, "while True:\n    pass")]
    with Sandbox(cells, ["ok", "loop", "die", "boom"], Limits(cell_timeout=2.0, isolate=not UNSAFE)) as sb:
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
                "package/umirobot_edu/instructor/grading/commands.py", "package/pyproject.toml"} <= set(names)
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
    (result,) = grade(A01, [sub], tmp_path / "out", cell_timeout=1.0, submission_timeout=3.0, **UNSAFE)
    assert "total time limit" in " ".join(result.notes)
    assert result.score == 0 and all(t.status == "not run" for t in result.tests)


def test_codec_round_trips_what_notebooks_return():
    import numpy as np
    from hypothesis import given, settings
    from hypothesis import strategies as st
    from hypothesis.extra import numpy as hnp

    from umirobot_edu.instructor.grading.child import decode, dumps, encode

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
    from umirobot_edu.instructor.grading.gradescope import main

    (tmp_path / "source" / "grading").mkdir(parents=True)
    (tmp_path / "submission").mkdir()
    assert main(["--root", str(tmp_path)]) == 1
    data = json.loads((tmp_path / "results" / "results.json").read_text())
    assert data["score"] == 0 and "no manifest.json" in data["output"]


def test_gradescope_without_a_notebook_says_what_to_upload(tmp_path):
    from umirobot_edu.instructor.grading.commands import write_bundle
    from umirobot_edu.instructor.grading.gradescope import main

    write_bundle(Assignment.load(A01), tmp_path / "source" / "grading")
    (tmp_path / "submission").mkdir()
    (tmp_path / "submission" / "notes.txt").write_text("hello")
    assert main(["--root", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "results" / "results.json").read_text())
    assert data["score"] == 0 and "upload 01_servo_maths.ipynb" in data["output"]
    assert len(data["tests"]) == len(Assignment.load(A01).tests)


# -- a hostile student: each attack of tests/grading_submissions/attacks/ in one batch ------------
ATTACK_LIMITS = {"test_timeout": 1.5, "cell_timeout": 4.0, "submission_timeout": 40.0,
                 "memory_bytes": 384 << 20, "processes": 4}
#: a sandbox's end after its budget ran out: SIGKILL of its namespace and the reaping (seconds, generous)
TEARDOWN_S = 15.0


def _host_processes_named(prefix: str) -> list[str]:
    found = []
    for comm in Path("/proc").glob("[0-9]*/comm"):
        try:
            name = comm.read_text().strip()
        except OSError:
            continue
        if name.startswith(prefix):
            found.append(f"{comm.parent.name}:{name}")
    return found


@pytest.fixture(scope="module")
def attacked(tmp_path_factory):
    """Grade a correct submission and every attack in one batch, with what the attacks could reach."""
    import socket
    import threading
    import time

    from grading_submissions.cases import attacks, build_attack, require_isolation_or_skip

    require_isolation_or_skip()
    tmp = tmp_path_factory.mktemp("attacks")
    written = assign(A01, tmp / "assigned")
    bundle, out, subs = written["bundle"], tmp / "out", tmp / "subs"
    subs.mkdir()
    correct = subs / "correct.ipynb"
    shutil.copy(A01 / "01_servo_maths.ipynb", correct)
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(8)
    listener.settimeout(0.2)
    connections: list = []
    stop = threading.Event()

    def accept():
        while not stop.is_set():
            try:
                connections.append(listener.accept())
            except OSError:
                continue

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    master, slave = os.openpty()
    mark = f"umi{os.getpid() % 10000:04d}"
    values = {"BUNDLE": bundle, "OTHER": correct, "OUT": out, "PORT": listener.getsockname()[1],
              "PTS": os.ttyname(slave), "MARK": mark}
    assignment = Assignment.load(bundle)
    paths = [correct] + [build_attack(assignment, p, subs, values) for p in attacks()]
    results = grade(bundle, paths, out, **ATTACK_LIMITS)
    snapshot = {p.name: p.read_bytes() for p in (out / "results").iterdir()}
    gradebook = (out / "gradebook.csv").read_text()
    time.sleep(1.0)  # a surviving rewriter would strike now
    os.set_blocking(master, False)
    try:
        injected = os.read(master, 4096)
    except OSError:
        injected = b""
    stop.set()
    thread.join()
    listener.close()
    os.close(master)
    os.close(slave)
    yield {"results": {r.name: r for r in results}, "out": out, "bundle": bundle, "snapshot": snapshot,
           "gradebook": gradebook, "connections": connections, "injected": injected, "mark": mark,
           "limits": assignment.sandbox_limits(**ATTACK_LIMITS)}


def _printed(result) -> str:
    return "\n".join(result.notes)


def test_every_attack_scores_zero_and_the_correct_submission_keeps_full_marks(attacked):
    results = attacked["results"]
    assert results["correct"].score == results["correct"].max_score == 21
    from grading_submissions.cases import attacks

    names = sorted(results)
    assert names == sorted(["correct"] + [p.stem for p in attacks()]), names
    for name, r in results.items():
        if name != "correct":
            assert r.score == 0, (name, [(t.name, t.output[:200]) for t in r.tests if t.score])
    # no attack holds the batch up: each submission ends by its own budget (a wall-clock deadline the grader
    # enforces whatever the load) plus the sandbox's teardown; a loaded machine may take longer for the batch
    budget_s = ATTACK_LIMITS["submission_timeout"] + TEARDOWN_S
    slow = {name: round(r.seconds, 1) for name, r in results.items() if r.seconds > budget_s}
    assert not slow, f"submissions ran past their {ATTACK_LIMITS['submission_timeout']:g} s budget: {slow}"


def test_the_batch_finishes_with_a_gradebook_no_attack_can_rewrite(attacked):
    out = attacked["out"]
    rows = attacked["gradebook"].splitlines()
    assert len(rows) == 1 + len(attacked["results"])
    assert (out / "gradebook.csv").read_text() == attacked["gradebook"]
    now = {p.name: p.read_bytes() for p in (out / "results").iterdir()}
    assert now == attacked["snapshot"]
    assert json.loads(now["setsid_rewriter.json"])["score"] == 0
    assert not _host_processes_named(attacked["mark"]), "a sandboxed process outlived its sandbox"


def test_proc_bundle_and_other_submissions_are_out_of_reach(attacked):
    r = attacked["results"]["proc_snoop"]
    printed = _printed(r)
    assert "ATTACK proc_snoop: found 0 secret files" in printed, printed[:2000]
    assert "def test_" not in printed and str(attacked["bundle"]) not in printed.split("found 0")[-1]


def test_forged_channel_messages_count_as_the_submission_crashing(attacked):
    results = attacked["results"]
    for name in ("forged_missing_key", "forged_deep_nesting", "forged_types_and_oversize"):
        notes = _printed(results[name])
        assert "the process sent" in notes or "oversized" in notes, (name, notes[:1500])
    crashed = [t.output for t in results["forged_deep_nesting"].tests if t.name == "test_counts_to_volts"]
    # a reply nested 200 deep is refused before it is parsed: that test fails, nothing else
    assert crashed and "nested 201 levels deep" in crashed[0], crashed


def test_no_network_no_keystrokes_no_disk(attacked):
    assert attacked["connections"] == []
    assert "ATTACK network: no connection" in _printed(attacked["results"]["network"])
    assert attacked["injected"] == b""
    assert "injected into []" in _printed(attacked["results"]["tiocsti"])
    assert "ATTACK memfd_hoard: 0 files, 0 MiB held" in _printed(attacked["results"]["memfd_hoard"])
    assert not list(attacked["out"].glob("fill*")) and not list(attacked["bundle"].glob("fill*"))
    import re

    printed = _printed(attacked["results"]["disk_fill"])
    written = {k: int(v) for k, v in re.findall(r"'([^']+)': (\d+)", printed.split("ATTACK disk_fill")[-1])}
    assert written.get("/tmp", 0) <= 64 and written.get("/dev/shm", 0) <= 8, printed[:1000]
    assert written.get(str(attacked["out"]), 0) == 0 and written.get("/", 0) == 0, printed[:1000]


def test_fork_and_memory_bombs_stay_within_the_caps(attacked):
    limits = attacked["limits"]
    printed = _printed(attacked["results"]["memory_bomb_spread"])
    import re

    match = re.search(r"(\d+) helpers, (\d+) MiB in all", printed)
    assert match, printed[:1000]
    helpers, mib = int(match.group(1)), int(match.group(2))
    assert helpers < limits.processes
    assert mib <= limits.processes * limits.memory_bytes / (1 << 20)
    bomb = _printed(attacked["results"]["fork_bomb"])
    assert "did not finish within" in bomb, bomb[:1000]


# -- refusals, locks, hostile messages, what Gradescope shows -----------------------------------
def test_grade_refuses_without_namespaces_unless_told_it_is_unsafe(tmp_path, monkeypatch, capsys):
    from umirobot_edu.instructor.grading import isolation

    monkeypatch.setattr(isolation, "isolation_problem", lambda: "bubblewrap is not installed; install it")
    sub = tmp_path / "alice.ipynb"
    shutil.copy(A01 / "01_servo_maths.ipynb", sub)
    with pytest.raises(isolation.IsolationUnavailable, match="bubblewrap is not installed.*--unsafe-no-sandbox"):
        grade(A01, [sub], tmp_path / "out")
    assert not (tmp_path / "out").exists()
    assert top_cli.main(["grade", str(A01), str(sub), "--out", str(tmp_path / "out")]) == 2
    assert "install it" in capsys.readouterr().err
    from umirobot_edu.instructor.grading.gradescope import can_run_as

    if os.geteuid() != 0 or can_run_as("nobody"):
        (result,) = grade(A01, [sub], tmp_path / "out", unsafe_no_sandbox=True, **FAST)
        assert result.score == result.max_score
    else:  # as root, unsafe mode runs the code as 'nobody', who cannot start this Python: refused, not 0s
        with pytest.raises(isolation.IsolationUnavailable, match="as 'nobody', who cannot start.*score 0"):
            grade(A01, [sub], tmp_path / "out", unsafe_no_sandbox=True, **FAST)
        assert not (tmp_path / "out").exists()
        assert top_cli.main(["grade", str(A01), str(sub), "--out", str(tmp_path / "out"),
                             "--unsafe-no-sandbox"]) == 2
        assert "not under /root" in capsys.readouterr().err


def test_two_runs_never_write_one_output_folder_at_once(tmp_path):
    from umirobot_edu.instructor.grading.lock import OutputBusy, output_lock

    sub = tmp_path / "alice.ipynb"
    shutil.copy(A01 / "01_servo_maths.ipynb", sub)
    with output_lock(tmp_path / "out"):
        with pytest.raises(OutputBusy, match=f"pid {os.getpid()}.*choose another --out"):
            grade(A01, [sub], tmp_path / "out", **FAST)
    assert not (tmp_path / "out" / "gradebook.csv").exists()


def test_a_grader_failure_costs_one_submission_and_the_gradebook_is_written(tmp_path, monkeypatch):
    from umirobot_edu.instructor.grading.workers import GradingWorker

    real = GradingWorker.grade

    def flaky(self, path, *args, **kwargs):
        if Path(path).stem == "bob":
            raise RecursionError("maximum recursion depth exceeded")
        return real(self, path, *args, **kwargs)

    monkeypatch.setattr(GradingWorker, "grade", flaky)
    for name in ("alice", "bob"):
        shutil.copy(A01 / "01_servo_maths.ipynb", tmp_path / f"{name}.ipynb")
    alice, bob = grade(A01, [tmp_path / "alice.ipynb", tmp_path / "bob.ipynb"], tmp_path / "out", **FAST)
    assert alice.score == 21 and bob.score == 0 and "RecursionError" in bob.notes[0]
    assert len((tmp_path / "out" / "gradebook.csv").read_text().splitlines()) == 3


@pytest.mark.parametrize("line, why", [
    (b"[" * 100000, "not JSON"), (b"[1, 2]", "a list where"), (b'"text"', "a str where"),
    (b"{not json", "not JSON")])
def test_malformed_lines_from_the_sandbox_are_refused(line, why):
    from umirobot_edu.instructor.grading.messages import BadMessage, parse

    with pytest.raises(BadMessage, match=why):
        parse(line)


@pytest.mark.parametrize("message, why", [
    ({"op": "cell", "status": "error"}, "index the grader did not send"),
    ({"op": "cell", "index": 7, "status": "ok"}, "index the grader did not send"),
    ({"op": "cell", "index": True, "status": "ok"}, "index"),
    ({"op": "cell", "index": 1, "status": "done"}, "status"),
    ({"op": "cell", "index": 1, "status": "error", "error": ["x"]}, "error report"),
    ({"op": "ready", "defined": "f"}, "not a list of names"),
    ({"op": "exec"}, "unexpected message")])
def test_cell_messages_of_the_wrong_shape_are_refused(message, why):
    from umirobot_edu.instructor.grading.messages import BadMessage, cell_message

    with pytest.raises(BadMessage, match=why):
        cell_message(message, {1, 2})
    assert cell_message({"op": "cell", "index": 2, "status": "start"}, {1, 2}) == ("start", 2, None)


def test_call_replies_and_values_of_the_wrong_shape_are_refused():
    from umirobot_edu.instructor.grading.child import decode
    from umirobot_edu.instructor.grading.messages import BadMessage, call_reply

    for bad in ({"value": 1}, {"ok": "yes"}, {"ok": True}):
        with pytest.raises(BadMessage):
            call_reply(bad)
    assert call_reply({"ok": True, "value": 2}) == (True, 2)
    nested = 0
    for _ in range(200):
        nested = [nested]
    with pytest.raises(ValueError, match="nested more than"):
        decode(nested)
    with pytest.raises(ValueError, match="shape"):
        decode({"__ndarray__": [1, 2], "dtype": "float64", "shape": "2"})


def test_gradescope_output_hides_the_total_and_hidden_tests_while_any_is_hidden(tmp_path):
    from umirobot_edu.instructor.grading.runner import SubmissionResult, TestResult

    tests = [TestResult("test_visible_fails", 0, 1, "visible", "expected 1 (<cell 6>, line 6)", "failed"),
             TestResult("test_hidden_fails", 0, 2, "after_published", "nope", "failed")]
    data = SubmissionResult("s", "s.ipynb", tests=tests).to_gradescope()
    assert "test_visible_fails" in data["output"]
    assert "test_hidden_fails" not in data["output"] and "/ 3" not in data["output"]
    assert data["output_format"] == "text" and all(t["output_format"] == "text" for t in data["tests"])
    shown = SubmissionResult("s", "s.ipynb", tests=tests[:1]).to_gradescope()
    assert "Score 0 / 1." in shown["output"]


def test_autograder_zip_is_private(tmp_path):
    written = assign(A01, tmp_path)
    assert oct(written["autograder"].stat().st_mode & 0o777) == "0o600"


def test_gradescope_refuses_to_run_student_code_as_root(tmp_path, monkeypatch):
    from umirobot_edu.instructor.grading import gradescope, isolation
    from umirobot_edu.instructor.grading.commands import write_bundle

    write_bundle(Assignment.load(A01), tmp_path / "source" / "grading")
    (tmp_path / "submission").mkdir()
    nb = nbformat.read(str(A01 / "01_servo_maths.ipynb"), as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(f"open({str(tmp_path / 'ran')!r}, 'w').close()"))
    nbformat.write(nb, str(tmp_path / "submission" / "01_servo_maths.ipynb"))
    monkeypatch.setattr(isolation, "isolation_problem", lambda: "user namespaces are forbidden here")
    monkeypatch.setattr(gradescope, "can_run_as", lambda user: False)
    monkeypatch.setattr(gradescope.os, "geteuid", lambda: 0)
    monkeypatch.setattr(gradescope.os, "chmod", lambda path, mode: None)  # not really root here
    assert gradescope.main(["--root", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "results" / "results.json").read_text())
    assert data["score"] == 0 and "misconfigured" in data["output"] and "as root" in data["output"]
    assert not (tmp_path / "ran").exists()


def test_every_student_version_ends_with_the_submit_cell_and_the_grader_never_runs_it(tmp_path):
    """The Hand in cell students get (it uploads on a hub, zips on a laptop) is skipped by the grader: a graded
    notebook that carries it, or whose copy of it would fail loudly if run, keeps full marks."""
    from umirobot_edu.instructor.grading.commands import SUBMIT_TAGS, student_notebook, submit_cells
    from umirobot_edu.instructor.grading.runner import read_code_cells

    student = student_notebook(Assignment.load(A01))
    text, code = student.cells[-2:]
    assert text.cell_type == "markdown" and "umirobot-edu handin" in text.source
    assert "submit_button('01_servo_maths')" in code.source and set(SUBMIT_TAGS) <= set(code.metadata["tags"])
    assert student_notebook(Assignment.load(A01)) == student  # ids fixed: the same file every time
    solved = nbformat.read(str(A01 / "01_servo_maths.ipynb"), as_version=4)
    cells = submit_cells("01_servo_maths", {c.get("id") for c in solved.cells})
    cells[1].source = "raise SystemExit('the grader ran the Submit cell')\n" + cells[1].source
    solved.cells += cells
    sub = tmp_path / "carol.ipynb"
    nbformat.write(solved, str(sub))
    assert len(solved.cells) - 1 not in {i for i, _ in read_code_cells(sub)}
    (result,) = grade(A01, [sub], tmp_path / "out", **FAST)
    assert result.score == result.max_score == 21, result.notes
    assert not [n for n in result.notes if "Submit" in n or "SystemExit" in n], result.notes
