"""The Gradescope autograder: build its zip, and the entry point its run_autograder calls.

Gradescope unpacks the zip into ``/autograder/source``, runs ``setup.sh`` once
when the image is built, then for each submission puts the student's files in
``/autograder/submission`` and runs ``/autograder/source/run_autograder``,
which must write ``/autograder/results/results.json``. The same grading code
runs there as locally; the root directory can be moved (``--root`` or
``UMIROBOT_GRADESCOPE_ROOT``) so tests run the real ``run_autograder`` in a
temporary copy of that layout.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import zipfile
from pathlib import Path

SETUP_SH = """#!/usr/bin/env bash
# Gradescope image set-up: install umirobot-edu (and its dependencies) from the bundled source.
set -euo pipefail
cd /autograder/source
if ! command -v python3 >/dev/null || ! python3 -m pip --version >/dev/null 2>&1; then
    apt-get update
    apt-get install -y python3 python3-pip
fi
python3 -m pip install --break-system-packages ./package 2>/dev/null || python3 -m pip install ./package
"""

RUN_AUTOGRADER = """#!/usr/bin/env bash
# Grade the submission in $ROOT/submission; write $ROOT/results/results.json.
set -uo pipefail
ROOT="${UMIROBOT_GRADESCOPE_ROOT:-/autograder}"
PY="${UMIROBOT_PYTHON:-python3}"
exec "$PY" -m umirobot_edu.course.grading.gradescope --root "$ROOT"
"""

_PACKAGE_SKIP = {"__pycache__"}


def build_autograder_zip(bundle: Path, zip_path: Path) -> Path:
    """Write the Gradescope zip: scripts at its top, ``grading/`` (the bundle), ``package/``."""
    import umirobot_edu

    package_dir = Path(umirobot_edu.__file__).parent
    project_dir = package_dir.parent
    tmp = zip_path.with_suffix(".zip.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, text in (("setup.sh", SETUP_SH), ("run_autograder", RUN_AUTOGRADER)):
            info = zipfile.ZipInfo(name)
            info.external_attr = 0o755 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, text)
        for path in sorted(Path(bundle).iterdir()):
            zf.write(path, f"grading/{path.name}")
        for path in sorted(package_dir.rglob("*")):
            if path.is_file() and not _PACKAGE_SKIP & set(path.parts) and path.suffix != ".pyc":
                zf.write(path, f"package/umirobot_edu/{path.relative_to(package_dir)}")
        pyproject = project_dir / "pyproject.toml"
        if pyproject.is_file():
            zf.write(pyproject, "package/pyproject.toml")
        readme = project_dir / "README.md"
        if readme.is_file():
            zf.write(readme, "package/README.md")
        else:
            zf.writestr("package/README.md", "umirobot-edu (bundled for the Gradescope autograder)\n")
    tmp.replace(zip_path)
    return zip_path


def find_submission(submission_dir: Path, expected_name: str) -> tuple[Path | None, str]:
    """The notebook to grade: the expected file name if present, else the only .ipynb."""
    if not submission_dir.is_dir():
        return None, f"no submission directory at {submission_dir}"
    exact = [p for p in submission_dir.rglob(expected_name) if p.is_file()]
    if exact:
        return exact[0], ""
    notebooks = sorted(p for p in submission_dir.rglob("*.ipynb")
                       if ".ipynb_checkpoints" not in p.parts)
    if len(notebooks) == 1:
        return notebooks[0], f"graded {notebooks[0].name} (expected the name {expected_name})"
    if not notebooks:
        return None, f"no notebook found: upload {expected_name}"
    return None, (f"{len(notebooks)} notebooks uploaded ({', '.join(p.name for p in notebooks)}); "
                  f"upload only {expected_name}")


def can_run_as(user: str) -> bool:
    """Whether ``user`` exists and can start this interpreter and import numpy."""
    import pwd
    import subprocess

    try:
        pwd.getpwnam(user)
        proc = subprocess.run([sys.executable, "-I", "-c", "import numpy"], user=user, cwd="/",
                              capture_output=True, timeout=60)
    except (KeyError, OSError, subprocess.SubprocessError):
        return False
    return proc.returncode == 0


def run(root: Path) -> dict:
    """Grade ``root/submission`` with the bundle in ``root/source/grading``; write the results."""
    from .runner import Assignment, Reference, grade_notebook

    bundle = root / "source" / "grading"
    results_path = root / "results" / "results.json"
    results_path.parent.mkdir(parents=True, exist_ok=True)
    assignment = Assignment.load(bundle)
    overrides = {}
    if os.geteuid() == 0:
        # Gradescope runs everything as root: student code runs as 'nobody' so it can
        # read neither the bundle (made private here) nor the grader's memory
        os.chmod(bundle, 0o700)
        if can_run_as("nobody"):
            overrides["user"] = "nobody"
        else:
            print("warning: student code runs as root: the user 'nobody' cannot run "
                  f"{sys.executable} with numpy here", file=sys.stderr)
    notebook, note = find_submission(root / "submission", assignment.notebook.name)
    if notebook is None:
        data = {"score": 0.0, "output": note, "visibility": "visible",
                "tests": [{"name": t.name, "score": 0.0, "max_score": t.weight, "status": "failed",
                           "visibility": t.visibility, "output": "not run: " + note}
                          for t in assignment.tests]}
    else:
        reference = Reference(assignment)
        try:
            result = grade_notebook(assignment, notebook, reference, **overrides)
        finally:
            reference.close()
        if note:
            result.notes.insert(0, note)
        data = result.to_gradescope()
    results_path.write_text(json.dumps(data, indent=2))
    return data


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m umirobot_edu.course.grading.gradescope")
    parser.add_argument("--root", default=os.environ.get("UMIROBOT_GRADESCOPE_ROOT", "/autograder"),
                        help="Gradescope's root directory (default /autograder)")
    args = parser.parse_args(argv)
    root = Path(args.root)
    try:
        data = run(root)
    except Exception as exc:  # the autograder itself broke: say so in the results, never leave none
        import traceback

        traceback.print_exc()
        (root / "results").mkdir(parents=True, exist_ok=True)
        data = {"score": 0.0, "visibility": "visible", "tests": [],
                "output": f"The autograder failed (not your fault; tell your instructor): "
                          f"{type(exc).__name__}: {exc}"}
        (root / "results" / "results.json").write_text(json.dumps(data, indent=2))
        return 1
    print(f"score {data['score']:g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
