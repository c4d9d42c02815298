"""Every Python the course supports (issue 24): the library's tests and lectures 08 and 12 on each; and Colab.

The full suite runs on the Python that runs it; for every other version in
:data:`SUPPORTED` (pyenv's ``~/.pyenv/versions/3.X.*`` here) this makes a venv
beside the repository (``.venv-py3.X``, kept between local runs, reinstalled
when pyproject.toml changes), installs the course with its ``[test-core]``
extra and runs :data:`LIBRARY_TESTS` with the maths' doctests and the two
lectures under nbmake, with ``CI=true`` so that nothing skips for a missing
tool; only the reference libraries of ``tests/conftest.py``
(``REFERENCE_LIBRARIES``) may skip, and the run reports it. ``pyproject.toml``'s
classifiers name exactly these versions (``tests/test_layout.py``).

Colab (issue 30): ``.venv-colab`` approximates Google Colab's Jupyter stack
(:data:`COLAB_PINS` on Python 3.11), then installs the core course into it as
a Colab student would; the pins must be unchanged afterwards, ``pip check``
clean, the panel widgets' tests must pass with ipywidgets 7, and lecture 08
must run top to bottom in a kernel that looks like Colab's (no error, not
even a display's), its widgets shown as widgets, saying which viewer mode it used.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import pytest

from conftest import IN_CI, REFERENCE_LIBRARIES, require_tool

ROOT = Path(__file__).resolve().parents[1]
#: the Pythons the course is tested on (pyproject.toml's classifiers and requires-python say the same)
SUPPORTED = ("3.10", "3.11", "3.12", "3.13")
#: the library's tests (maths, control, arms, teleop, course): no browser, hub or grading sandbox
LIBRARY_TESTS = (
    "tests/test_quaternion.py", "tests/test_kinematics.py", "tests/test_urdf.py", "tests/test_joint_names.py",
    "tests/test_control.py", "tests/test_control_fast.py", "tests/test_control_limits.py",
    "tests/test_control_cvxpy.py", "tests/test_protocol.py", "tests/test_calibration.py", "tests/test_teleop.py",
    "tests/test_recording.py", "tests/test_selfcheck.py", "tests/test_course.py", "tests/test_layout.py",
)
LECTURES = ("lectures/08_dh_forward_kinematics.ipynb", "lectures/12_constrained_control_qp.ipynb")
INSTALL_TIMEOUT_S = 900
RUN_TIMEOUT_S = 900


def _yield_the_cpu() -> None:
    """Run at a lower priority (nice 10): these installs and runs share two cores with the main suite,
    whose timing-sensitive tests (grading fairness, serial pacing) must not be starved by them."""
    os.nice(10)


#: for every subprocess of this file, on systems that have nice (the Pythons here are pyenv's, POSIX)
NICE = {"preexec_fn": _yield_the_cpu} if hasattr(os, "nice") else {}


def pyenv_python(version: str) -> Path | None:
    """The newest ``~/.pyenv/versions/<version>.*`` interpreter, or ``None``."""
    root = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"
    found = sorted(root.glob(f"{version}.*/bin/python3"),
                   key=lambda p: tuple(int(x) for x in re.findall(r"\d+", p.parent.parent.name)))
    return found[-1] if found else None


def kept_venv(name: str, python: Path, installs: list[list[str]],
              after_each: Callable[[Path, int], None] | None = None) -> Path:
    """``ROOT/name`` with each of ``installs`` pip-installed in turn (again when they or pyproject.toml changed).

    Returns the venv's Python. Kept between local runs: the stamp records
    pyproject.toml's hash and the installs, written once all of them succeeded.
    ``after_each(python, i)`` runs after install ``i`` (the Colab check records the pins' versions).
    """
    venv = ROOT / name
    vpython = venv / "bin" / "python"
    stamp = venv / ".installed"
    want = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()[:16] + " " + repr(installs)
    if vpython.exists() and stamp.is_file() and stamp.read_text().strip() == want:
        return vpython
    subprocess.run([str(python), "-m", "venv", "--clear", str(venv)], check=True, timeout=INSTALL_TIMEOUT_S, **NICE)
    for step, args in enumerate(installs):
        # --no-compile: the tests byte-compile only what they import (a third of the install's time, measured)
        subprocess.run([str(vpython), "-m", "pip", "install", "-q", "--no-compile", "--disable-pip-version-check",
                        *args], cwd=ROOT, check=True, timeout=INSTALL_TIMEOUT_S, **NICE)
        if after_each is not None:
            after_each(vpython, step)
    stamp.write_text(want + "\n")
    return vpython


def _venv(version: str, python: Path) -> Path:
    """``.venv-py<version>`` with the course and ``[test-core]`` installed (again when pyproject.toml changed)."""
    return kept_venv(f".venv-py{version}", python, [["-e", ".[test-core]"]])


@pytest.fixture(scope="module")
def venvs() -> dict[str, Path | None]:
    """Every other version's venv, made at once: the downloads and unpacking of one overlap another's."""
    from concurrent.futures import ThreadPoolExecutor

    found = {v: pyenv_python(v) for v in _other_versions()}
    with ThreadPoolExecutor(max_workers=len(found) or 1) as pool:
        made = {v: pool.submit(_venv, v, p) for v, p in found.items() if p is not None}
        return {v: made[v].result() if v in made else None for v in found}


def _other_versions() -> list[str]:
    here = f"{sys.version_info.major}.{sys.version_info.minor}"
    return [v for v in SUPPORTED if v != here]


def test_this_python_is_a_supported_one():
    assert f"{sys.version_info.major}.{sys.version_info.minor}" in SUPPORTED


@pytest.mark.parametrize("version", _other_versions())
def test_the_library_and_lectures_08_and_12_on(version, venvs):
    vpython = venvs[version]
    require_tool(vpython is not None, f"Python {version}", f"pyenv install {version}")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["CI"] = "true"  # nothing skips for a missing tool: only a reference library may (reported below)
    done = subprocess.run([str(vpython), "-m", "pytest", *LIBRARY_TESTS, *LECTURES, "umirobot_edu/maths",
                           "--doctest-modules", "--nbmake", "--nbmake-timeout=120", "-p", "no:cacheprovider",
                           "-q", "-rs", "-n", "0"], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=RUN_TIMEOUT_S, **NICE)
    tail = done.stdout[-4000:] + done.stderr[-2000:]
    assert done.returncode == 0, f"Python {version}:\n{tail}"
    summary = done.stdout.strip().splitlines()[-1]
    assert re.search(r"\d+ passed", summary), summary
    skips = [line for line in done.stdout.splitlines() if line.startswith("SKIPPED")]
    others = [s for s in skips if not any(name in s for name in REFERENCE_LIBRARIES)]
    assert not others, f"Python {version}: only a reference library may skip: {others}"
    if skips and IN_CI:  # reported, so a version without DQ Robotics or pinocchio is seen
        print(f"Python {version}: {skips}")


# -- Colab (issue 30): the course must leave Colab's Jupyter stack alone -----------------------------------
#: what Google Colab has and what resolves together on Python 3.11 (measured): installing the course must
#: change none of them (it once upgraded ipywidgets 7 -> 8, jupyter-server 1 -> 2, jupyter-client 6 -> 8)
COLAB_PINS = ("ipywidgets==7.7.1", "ipykernel==6.17.1", "notebook==6.5.7", "jupyter-client==6.1.12",
              "jupyter-server<2", "ipython==7.34.0")
COLAB_PYTHON = "3.11"
#: the check's own tool, installed last (it must not move the pins either); nbclient comes with notebook 6.5.7
COLAB_TOOLS = ("pytest",)
#: run in the Colab venv's own Python: lecture 08 with nbclient, then what ran and what the viewer said
RUN_NOTEBOOK = """
import json, sys, nbformat
from nbclient import NotebookClient
nb = nbformat.read(sys.argv[1], as_version=4)
NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": sys.argv[2]}}).execute()
code = [c for c in nb.cells if c.cell_type == "code"]
texts = [str(o.get("text", "")) + "".join(str(v) for v in o.get("data", {}).values()) for c in code for o in c.outputs]
print(json.dumps({"cells": len(code), "ran": sum(c.execution_count is not None for c in code),
                  "errors": [f"{o.ename}: {o.evalue}" for c in code for o in c.outputs if o.output_type == "error"],
                  "last_cell_mimes": [m for o in code[-1].outputs for m in o.get("data", {})],
                  "text": "\\n".join(texts)}))
"""


def _colab_versions(vpython: Path) -> dict[str, str]:
    """The installed version of every pinned distribution (importlib.metadata, in the venv)."""
    names = [re.split(r"[=<>]", pin)[0] for pin in COLAB_PINS]
    code = "import json, sys; from importlib.metadata import version; print(json.dumps({n: version(n) for n in sys.argv[1:]}))"
    out = subprocess.run([str(vpython), "-I", "-c", code, *names], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


@pytest.fixture(scope="module")
def colab_venv() -> Path:
    """``.venv-colab``: the pins first, then the core course (``-e .``, no extras), then the check's tools.

    The pins' versions right after their own install are kept in the venv (``.pins.json``), to compare with.
    """
    python = pyenv_python(COLAB_PYTHON)
    if python is None and f"{sys.version_info.major}.{sys.version_info.minor}" == COLAB_PYTHON:
        python = Path(getattr(sys, "_base_executable", sys.executable))
    require_tool(python is not None, f"Python {COLAB_PYTHON} (Colab's)", f"pyenv install {COLAB_PYTHON}")

    def record_pins(vpython: Path, step: int) -> None:
        if step == 0:  # right after the pins' own install: what "unchanged" compares with
            (vpython.parent.parent / ".pins.json").write_text(json.dumps(_colab_versions(vpython)))

    start = time.monotonic()
    vpython = kept_venv(".venv-colab", python, [list(COLAB_PINS), ["-e", "."], list(COLAB_TOOLS)], record_pins)
    print(f".venv-colab ready in {time.monotonic() - start:.0f} s")
    return vpython


def test_colab_pins_unchanged_and_pip_check_clean(colab_venv):
    before = json.loads((colab_venv.parent.parent / ".pins.json").read_text())
    after = _colab_versions(colab_venv)
    assert after == before, f"installing the course changed Colab's packages: {before} -> {after}"
    for pin in COLAB_PINS:
        if "==" in pin:
            name, version = pin.split("==")
            assert after[name] == version, pin
    assert int(after["jupyter-server"].split(".")[0]) < 2
    check = subprocess.run([str(colab_venv), "-m", "pip", "check"], capture_output=True, text=True)
    assert check.returncode == 0, check.stdout + check.stderr


def test_the_panel_widgets_work_with_colabs_ipywidgets_7(colab_venv):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    # the browser test needs JupyterLab 4 (tests/test_lab_e2e.py's fixture), not Colab's front end
    done = subprocess.run([str(colab_venv), "-m", "pytest", "tests/test_widgets.py", "tests/test_widget_view.py",
                           "-k", "not in_jupyterlab", "-p", "no:cacheprovider", "-q"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, **NICE)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    assert re.search(r"\d+ passed", done.stdout) and "skipped" not in done.stdout.splitlines()[-1], done.stdout[-500:]


def test_lecture_08_runs_in_a_colab_like_kernel_and_says_its_viewer_mode(colab_venv):
    from umirobot_edu.viz.notebook import mode_note

    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "VIRTUAL_ENV", "UMIROBOT_VIEWER_MODE", "JUPYTERHUB_SERVICE_PREFIX")}
    env["COLAB_RELEASE_TAG"] = "release-colab-like"  # what viz/notebook.py's detect_mode reads, besides google.colab
    lectures = ROOT / "lectures"
    done = subprocess.run([str(colab_venv), "-c", RUN_NOTEBOOK, str(lectures / "08_dh_forward_kinematics.ipynb"),
                           str(lectures)], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=RUN_TIMEOUT_S, **NICE)
    assert done.returncode == 0, done.stderr[-4000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["ran"] == result["cells"] > 0 and not result["errors"], result["errors"]
    # the quiz (the last cell) shows as a widget: with ipywidgets 7 a widget has no _repr_mimebundle_
    assert "application/vnd.jupyter.widget-view+json" in result["last_cell_mimes"], result["last_cell_mimes"]
    # the snapshot (Colab's default here) or the widget: never the local server, which Colab's browser cannot reach
    said = [mode for mode in ("static", "widget") if mode_note(mode, None).split(" (")[0] in result["text"]]
    assert said, "lecture 08's output does not say the viewer's mode"
    assert mode_note("local", "URL").split(", also")[0] not in result["text"]
    print(f"lecture 08 in a Colab-like kernel: viewer mode {said}")
