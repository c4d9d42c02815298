"""Time to grade 100 submissions of one assignment (default 01_servo_maths).

    .venv/bin/python benchmarks/bench_grading.py [--assignment NAME] [-n 100] [--jobs 2]

The batch mixes correct submissions, the student version (all stubs) and the
deliberately wrong ones of tests/grading_submissions/ (each infinite loop costs
the test's timeout, 3 s in assignment 01). Printed next to it, as a reference measured
in the same process: running the same notebooks' code in-process with plain
exec (no isolation, no tests), so the ratio shows what isolation costs.
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from grading_submissions.cases import ASSIGNMENTS, build_submission, cases_for, parse_case  # noqa: E402

from umirobot_edu.instructor.grading.commands import assign, grade  # noqa: E402
from umirobot_edu.instructor.grading.runner import Assignment, read_code_cells  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--assignment", default="01_servo_maths")
    parser.add_argument("-n", type=int, default=100)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--test-timeout", type=float, default=None,
                        help="seconds per test (default: the manifest's)")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-grading-"))
    try:
        written = assign(ASSIGNMENTS / args.assignment, tmp / "assigned")
        assignment = Assignment.load(written["bundle"])
        pool = [assignment.notebook, written["student"]]
        pool += [build_submission(assignment, parse_case(p), tmp) for p in cases_for(args.assignment)]
        subs = tmp / "subs"
        subs.mkdir()
        paths = []
        for i in range(args.n):
            paths.append(subs / f"student{i:03d}.ipynb")
            shutil.copy(pool[i % len(pool)] if i % 3 else pool[0], paths[-1])  # 2/3 mixed, 1/3 correct
        t0 = time.perf_counter()
        overrides = {"test_timeout": args.test_timeout} if args.test_timeout else {}
        results = grade(written["bundle"], paths, tmp / "out", jobs=args.jobs, **overrides)
        graded = time.perf_counter() - t0
        t0 = time.perf_counter()
        for p in paths[: min(20, len(paths))]:
            ns: dict = {}
            for _, src in read_code_cells(assignment.notebook):
                exec(compile(src, "<cell>", "exec"), ns)
        plain = (time.perf_counter() - t0) / min(20, len(paths)) * len(paths)
        full = sum(r.score == r.max_score for r in results)
        print(f"{args.assignment}: graded {len(results)} submissions ({full} full marks) with {args.jobs} jobs "
              f"in {graded:.1f} s = {graded / len(results) * 1000:.0f} ms per submission")
        print(f"reference, exec of the same cells in-process without isolation or tests: {plain:.2f} s "
              f"(isolated grading costs {graded / max(plain, 1e-9):.0f}x that)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
