"""Load an assignment (manifest, instructor notebook, hidden tests) and grade one notebook.

An assignment directory holds::

    NN_name.ipynb      the instructor source (solutions between ### BEGIN/END SOLUTION)
    tests_hidden.py    test functions ``test_x(student, ref, rng)`` (grading_checks)
    manifest.json      functions, tests (weight, visibility, timeout), limits, seed

The reference is the instructor notebook run in its own sandbox (trusted, but
kept out of the grader's process all the same); its answers are cached, so a
batch of submissions computes each reference value once.
"""
from __future__ import annotations

import importlib.util
import json
import threading
import time
import traceback
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import nbformat
import numpy as np

from umirobot_edu.instructor.grading.checks import Failure, Proxy, ReferenceFailure
from umirobot_edu.instructor.grading.sandbox import Limits, Sandbox, SandboxFailure

#: Cells with one of these tags are never run by the grader.
SKIP_TAGS = {"public-tests", "grader-skip", "instructor-only"}
VISIBILITIES = {"visible", "hidden", "after_due_date", "after_published"}


class AssignmentError(ValueError):
    """The assignment directory or its manifest is malformed (says what and where)."""


@dataclass
class TestSpec:
    name: str
    weight: float
    functions: list[str]
    visibility: str = "visible"
    timeout: float | None = None
    description: str = ""


@dataclass
class Assignment:
    root: Path
    name: str
    title: str
    notebook: Path
    tests_path: Path
    functions: list[str]
    tests: list[TestSpec]
    seed: int
    limits: dict
    forbidden_imports: list[str] = field(default_factory=list)
    #: the manifest's ``provided`` entry (see :mod:`.provided`), or None
    provided: dict | None = None
    _provided_dir: Path | None = field(default=None, repr=False, compare=False)

    @classmethod
    def load(cls, root) -> "Assignment":
        root = Path(root)
        manifest_path = root / "manifest.json"
        if not manifest_path.is_file():
            raise AssignmentError(f"{root} is not an assignment: it has no manifest.json")
        try:
            m = json.loads(manifest_path.read_text())
        except ValueError as exc:
            raise AssignmentError(f"{manifest_path}: not valid JSON ({exc})") from None
        for key in ("name", "notebook", "functions", "tests"):
            if key not in m:
                raise AssignmentError(f"{manifest_path}: missing key {key!r}")
        tests = []
        for i, t in enumerate(m["tests"]):
            if "name" not in t or "weight" not in t:
                raise AssignmentError(f"{manifest_path}: test #{i} needs 'name' and 'weight'")
            spec = TestSpec(name=t["name"], weight=float(t["weight"]), functions=list(t.get("functions", [])),
                            visibility=t.get("visibility", "visible"), timeout=t.get("timeout"),
                            description=t.get("description", ""))
            if spec.visibility not in VISIBILITIES:
                raise AssignmentError(f"{manifest_path}: test {spec.name}: visibility must be one of "
                                      f"{sorted(VISIBILITIES)}, got {spec.visibility!r}")
            unknown = set(spec.functions) - set(m["functions"])
            if unknown:
                raise AssignmentError(f"{manifest_path}: test {spec.name} uses {sorted(unknown)}, "
                                      "which are not in the manifest's 'functions'")
            tests.append(spec)
        names = [t.name for t in tests]
        if len(set(names)) != len(names):
            raise AssignmentError(f"{manifest_path}: test names must be unique")
        a = cls(root=root, name=m["name"], title=m.get("title", m["name"]), notebook=root / m["notebook"],
                tests_path=root / m.get("tests_module", "tests_hidden.py"), functions=list(m["functions"]),
                tests=tests, seed=int(m.get("seed", 0)), limits=dict(m.get("limits", {})),
                forbidden_imports=list(m.get("forbidden_imports", [])), provided=m.get("provided") or None)
        for path in (a.notebook, a.tests_path):
            if not path.is_file():
                raise AssignmentError(f"{manifest_path} names {path.name}, which does not exist in {root}")
        return a

    def provided_files(self) -> list[Path]:
        """The provided module the notebook imports (``provided_NN.py``), as the sandbox mounts it.

        A grading bundle holds it as ``assign`` wrote it; an instructor source
        folder has its recipe only, so it is built once into a folder of its own.
        """
        if not self.provided:
            return []
        built = self.root / f"{self.provided.get('module')}.py"
        if built.is_file():
            return [built]
        if self._provided_dir is None:
            import atexit
            import shutil
            import tempfile

            from umirobot_edu.instructor.grading.provided import write_provided

            folder = Path(tempfile.mkdtemp(prefix="umirobot-provided-"))
            atexit.register(shutil.rmtree, folder, True)
            write_provided(self.provided, self.root, self.title, folder)
            self._provided_dir = folder
        return sorted(self._provided_dir.glob("*.py"))

    def load_test_functions(self) -> dict:
        module_name = f"_umirobot_hidden_tests_{self.name}_{id(self)}"
        spec = importlib.util.spec_from_file_location(module_name, self.tests_path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        found = {n: f for n, f in vars(module).items() if n.startswith("test_") and callable(f)}
        listed = {t.name for t in self.tests}
        if listed - set(found):
            raise AssignmentError(f"{self.tests_path}: the manifest lists tests that are not defined: "
                                  f"{sorted(listed - set(found))}")
        if set(found) - listed:
            raise AssignmentError(f"{self.tests_path}: tests not in the manifest (give them a weight): "
                                  f"{sorted(set(found) - listed)}")
        return found

    def sandbox_limits(self, **overrides) -> Limits:
        values = {"cell_timeout": self.limits.get("cell_timeout", 30.0),
                  "memory_bytes": int(self.limits.get("memory_mb", 3072)) << 20,
                  "cpu_seconds": self.limits.get("cpu_seconds", 120.0),
                  "processes": int(self.limits.get("processes", 4)),
                  "forbidden_imports": tuple(self.forbidden_imports)}
        values.update({k: v for k, v in overrides.items() if k in Limits.__dataclass_fields__})
        # two sandboxes run at once in a batch: each may hold half the machine at most
        return Limits(**values).fitted(share=2)

    @property
    def test_timeout(self) -> float:
        return float(self.limits.get("test_timeout", 5.0))

    @property
    def submission_timeout(self) -> float:
        return float(self.limits.get("submission_timeout", 300.0))

    def test_seed(self, test: str) -> int:
        return zlib.crc32(f"{self.seed}:{test}".encode())


def read_code_cells(path) -> list[tuple[int, str]]:
    """The code cells the grader runs: (notebook index, source), skipping tagged test cells."""
    nb = nbformat.read(str(path), as_version=4)
    cells = []
    for index, cell in enumerate(nb.cells):
        if cell.get("cell_type") != "code":
            continue
        tags = set(cell.get("metadata", {}).get("tags", []))
        if tags & SKIP_TAGS:
            continue
        cells.append((index, cell.get("source", "")))
    return cells


class Reference:
    """The instructor notebook in its own sandbox, with a cache shared by all submissions."""

    def __init__(self, assignment: Assignment, limits: Limits | None = None):
        # the instructor's solution may use any library the students may not
        # trusted code: no namespaces (it may need the instructor's files), allowed to run as root
        lim = limits or assignment.sandbox_limits(nondumpable=True, forbidden_imports=(), isolate=False,
                                                  untrusted=False)
        self.sandbox = Sandbox(read_code_cells(assignment.notebook), assignment.functions, lim,
                               provided=assignment.provided_files())
        self.cache: dict = {}
        self.lock = threading.Lock()
        report = self.sandbox.start()
        problems = report.problems()
        missing = set(assignment.functions) - set(report.defined)
        if problems or missing:
            self.sandbox.close()
            raise AssignmentError(f"the instructor notebook {assignment.notebook} does not run cleanly: "
                                  f"{problems}; functions not defined: {sorted(missing)}")

    def proxy(self) -> Proxy:
        return Proxy(self.sandbox, "reference", cache=self.cache, lock=self.lock, timeout=120.0)

    def close(self) -> None:
        self.sandbox.close()


@dataclass
class TestResult:
    name: str
    score: float
    max_score: float
    visibility: str
    output: str
    status: str  # passed / failed / not run / grader error
    seconds: float = 0.0


@dataclass
class SubmissionResult:
    name: str
    path: str
    tests: list[TestResult] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def score(self) -> float:
        return round(sum(t.score for t in self.tests), 6)

    @property
    def max_score(self) -> float:
        return round(sum(t.max_score for t in self.tests), 6)

    def to_gradescope(self) -> dict:
        """The Gradescope ``results.json`` for this submission.

        While any test is not ``visible``, the top-level ``output`` (always
        shown) names only the visible tests not passed and gives no total: the
        total and the hidden tests' names would tell what the hidden tests
        check. Messages are plain text (``output_format``), so Gradescope does
        not read ``<cell 6>`` as HTML.
        """
        hidden = any(t.visibility != "visible" for t in self.tests)
        failed = [t.name for t in self.tests if t.status != "passed" and t.visibility == "visible"]
        summary = ([] if hidden else [f"Score {self.score:g} / {self.max_score:g}."]) + list(self.notes)
        if failed:
            summary.append("Tests not passed: " + ", ".join(failed))
        if hidden:
            summary.append("More tests are hidden until grades are published; your total appears then.")
        return {
            "score": self.score,
            "output": "\n".join(summary),
            "output_format": "text",
            "test_output_format": "text",
            "visibility": "visible",
            "stdout_visibility": "hidden",
            "execution_time": round(self.seconds, 2),
            "tests": [{"name": t.name, "score": t.score, "max_score": t.max_score, "status":
                       "passed" if t.status == "passed" else "failed", "visibility": t.visibility,
                       "output": t.output, "output_format": "text"} for t in self.tests],
        }


def crashed_result(assignment: Assignment, path, name: str | None, why: str) -> SubmissionResult:
    """A zero for every test, saying why: what a submission gets when grading it failed."""
    path = Path(path)
    result = SubmissionResult(name=name or path.stem, path=str(path), notes=[why])
    result.tests = [TestResult(t.name, 0.0, t.weight, t.visibility, f"not run: {why}", "not run")
                    for t in assignment.tests]
    return result


def grade_notebook(assignment: Assignment, path, reference: Reference, tests: dict | None = None,
                   name: str | None = None, **limit_overrides) -> SubmissionResult:
    """Grade one submitted notebook; never raises: a failure of the grader itself is reported
    for this submission (every test 0, "not run") so that a batch always finishes."""
    try:
        return _grade_notebook(assignment, path, reference, tests, name, **limit_overrides)
    except Exception as exc:
        return crashed_result(assignment, path, name, "the grader failed on this submission "
                              f"(not the student's fault; tell the instructor): {type(exc).__name__}: {exc}")


def _grade_notebook(assignment: Assignment, path, reference: Reference, tests: dict | None,
                    name: str | None, **limit_overrides) -> SubmissionResult:
    path = Path(path)
    result = SubmissionResult(name=name or path.stem, path=str(path))
    tests = tests if tests is not None else assignment.load_test_functions()
    start = time.monotonic()
    test_timeout = float(limit_overrides.pop("test_timeout", assignment.test_timeout))
    budget = float(limit_overrides.pop("submission_timeout", assignment.submission_timeout))
    try:
        cells = read_code_cells(path)
    except Exception as exc:  # not a notebook, or a broken one: zero with a reason
        result.notes.append(f"Could not read the notebook {path.name}: {type(exc).__name__}: {exc}")
        result.tests = [TestResult(t.name, 0.0, t.weight, t.visibility, "not run: the notebook could not be read",
                                   "not run") for t in assignment.tests]
        return result
    sandbox = Sandbox(cells, assignment.functions, assignment.sandbox_limits(**limit_overrides),
                      provided=assignment.provided_files())
    sandbox.deadline = start + budget
    try:
        try:
            report = sandbox.start()
            result.notes += [f"Note: {p}" for p in report.problems()]
            defined = set(report.defined)
        except SandboxFailure as exc:
            result.notes.append(f"The notebook could not be run: {exc}")
            defined = set()
        for spec in assignment.tests:
            result.tests.append(_run_one(assignment, spec, tests[spec.name], sandbox, reference,
                                         defined, test_timeout, start + budget))
    finally:
        sandbox.close()
        result.seconds = time.monotonic() - start
    printed = sandbox.output().strip()
    if printed:
        result.notes.append("Your notebook printed (first part):\n" + printed[:2000])
    return result


def _run_one(assignment, spec: TestSpec, fn, sandbox: Sandbox, reference: Reference, defined: set,
             test_timeout: float, submission_deadline: float) -> TestResult:
    t0 = time.monotonic()

    def result(score, output, status):
        return TestResult(spec.name, score, spec.weight, spec.visibility, output, status, time.monotonic() - t0)

    head = spec.description + "\n" if spec.description else ""
    if t0 >= submission_deadline:
        return result(0.0, head + "not run: the submission used up its total time limit", "not run")
    missing = [f for f in spec.functions if f not in defined]
    if missing:
        return result(0.0, head + f"not run: {', '.join(missing)} not defined in your notebook (was a cell "
                      "deleted or renamed, or did it fail to run?)", "failed")
    seed = assignment.test_seed(spec.name)
    timeout = min(float(spec.timeout or test_timeout), submission_deadline - t0)
    # the test's time counts the student's process's own time, so a busy neighbour never uses it up;
    # the submission's total (wall) time limit still bounds every call (Sandbox.deadline)
    student = Proxy(sandbox, "student", budget=timeout)
    try:
        fn(student, reference.proxy(), np.random.default_rng(seed))
    except Failure as exc:
        return result(0.0, head + f"{exc}\n(random seed {seed})", "failed")
    except ReferenceFailure as exc:
        return result(0.0, head + f"grader error, not your fault: {exc}", "grader error")
    except Exception as exc:  # the test tripped over what came back; still the student's value
        where = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return result(0.0, head + f"failed: a returned value could not be checked ({where})\n(random seed "
                      f"{seed})", "failed")
    return result(spec.weight, head + f"passed (random seed {seed})", "passed")
