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
# the namespace sandbox; where the image forbids namespaces, student code runs as 'nobody'
command -v bwrap >/dev/null || { apt-get update && apt-get install -y bubblewrap; } || true
python3 -m pip install --break-system-packages ./package 2>/dev/null || python3 -m pip install ./package
"""

RUN_AUTOGRADER = """#!/usr/bin/env bash
# Grade the submission in $ROOT/submission; write $ROOT/results/results.json.
set -uo pipefail
ROOT="${UMIROBOT_GRADESCOPE_ROOT:-/autograder}"
PY="${UMIROBOT_PYTHON:-python3}"
exec "$PY" -m umirobot_edu.instructor.grading.gradescope --root "$ROOT"
"""

_PACKAGE_SKIP = {"__pycache__"}


def build_autograder_zip(bundle: Path, zip_path: Path) -> Path:
    """Write the Gradescope zip: scripts at its top, ``grading/`` (the bundle), ``package/``."""
    package_dir = Path(__file__).resolve().parents[2]  # umirobot_edu/ (grading -> instructor -> package)
    project_dir = package_dir.parent
    tmp = zip_path.with_suffix(".zip.tmp")
    # it holds the solution notebook: 0600 from its first byte, like the bundle's 0700
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.fchmod(fd, 0o600)
    with os.fdopen(fd, "wb") as raw, zipfile.ZipFile(raw, "w", zipfile.ZIP_DEFLATED) as zf:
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
    from umirobot_edu.instructor.grading.isolation import run_as_problem

    return run_as_problem(user) is None


def _misconfigured(assignment, why: str) -> dict:
    return {"score": 0.0, "visibility": "visible", "output_format": "text",
            "output": "The autograder is misconfigured, so nothing was graded (not your fault; tell your "
                      f"instructor): {why}",
            "tests": [{"name": t.name, "score": 0.0, "max_score": t.weight, "status": "failed",
                       "visibility": t.visibility, "output": "not run: the autograder is misconfigured"}
                      for t in assignment.tests]}


def _euid() -> int | None:
    """This process's effective uid, or ``None`` where there are no uids (``os.geteuid`` is POSIX only)."""
    geteuid = getattr(os, "geteuid", None)
    return None if geteuid is None else geteuid()


def sandbox_overrides() -> tuple[dict | None, str]:
    """How student code runs here: ``(limit overrides, "")``, or ``(None, why it cannot run)``.

    Namespaces (bubblewrap) when they work; else, as root, the account
    ``nobody`` (Gradescope runs one submission per container); never as root.
    """
    from umirobot_edu.instructor.grading.isolation import isolation_problem

    problem = isolation_problem()
    if problem is None:
        return {}, ""
    euid = _euid()
    if euid is None:  # not POSIX: the grading child cannot be limited here at all (Gradescope runs Linux)
        from umirobot_edu.instructor.grading.child import not_posix_message

        return None, f"the namespace sandbox is unavailable ({problem}), and {not_posix_message()}"
    if euid != 0:
        return {"isolate": False}, ""
    if can_run_as("nobody"):
        return {"isolate": False, "user": "nobody"}, ""
    return None, (f"student code would run as root: the namespace sandbox is unavailable ({problem}) and "
                  f"the user 'nobody' cannot run {sys.executable} with numpy")


def run(root: Path) -> dict:
    """Grade ``root/submission`` with the bundle in ``root/source/grading``; write the results."""
    from umirobot_edu.instructor.grading.runner import Assignment, Reference, grade_notebook

    source, bundle = root / "source", root / "source" / "grading"
    if _euid() == 0 and source.is_dir():  # no uids (not POSIX): no root, nothing to hide from other users
        # before any student code runs: the bundle (solutions, hidden tests) is root's alone
        os.chmod(source, 0o700)
        if bundle.is_dir():
            os.chmod(bundle, 0o700)
    results_path = root / "results" / "results.json"
    results_path.parent.mkdir(parents=True, exist_ok=True)
    assignment = Assignment.load(bundle)
    overrides, refusal = sandbox_overrides()
    notebook, note = find_submission(root / "submission", assignment.notebook.name)
    if overrides is None:
        print(f"refusing to grade: {refusal}", file=sys.stderr)
        data = _misconfigured(assignment, refusal)
    elif notebook is None:
        data = {"score": 0.0, "output": note, "visibility": "visible", "output_format": "text",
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
    parser = argparse.ArgumentParser(prog="python -m umirobot_edu.instructor.grading.gradescope")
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
        data = {"score": 0.0, "visibility": "visible", "tests": [], "output_format": "text",
                "output": f"The autograder failed (not your fault; tell your instructor): "
                          f"{type(exc).__name__}: {exc}"}
        (root / "results" / "results.json").write_text(json.dumps(data, indent=2))
        return 1
    print(f"score {data['score']:g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
