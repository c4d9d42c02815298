"""The edition on Binder (issue 30): repo2docker renders its ``binder/``, and its postBuild runs as Binder runs it.

There is no Docker here, so the image is never built: ``repo2docker
--no-build`` renders the Dockerfile (checked: the repository copied in owned
by the notebook user, ``binder/postBuild`` run as that user, Python 3.11,
nothing about ``/opt``), and the postBuild itself runs as a second, non-root
user (uid :data:`UID`, through ``setpriv``; as the current user on a laptop)
in a fresh venv that user owns, from a copy of the edition that user owns, as
Binder's ``$HOME`` = ``$REPO_DIR``. Its packages come from a wheelhouse made
first (that user cannot read root's pip cache), offline.
"""
from __future__ import annotations

import os
import re
import shutil
import stat
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from conftest import require_tool

try:
    import tomllib
except ImportError:  # Python 3.10: the instructor extra's tomli
    import tomli as tomllib
from umirobot_edu.instructor.release.binder import BINDER_EXTRAS, BINDER_PYTHON, BINDER_WORKSPACE
from umirobot_edu.instructor.release.content import BINDER_DIR, stage_edition

ROOT = Path(__file__).resolve().parents[1]
#: the second user the postBuild runs as when the tests run as root (CI): no account needed; the last uid
#: of this run's own range (tests/conftest.py), so another run on the machine never has the same one
UID = int(os.environ["UMIROBOT_HUB_UID_BASE"]) + 999
#: repo2docker's notebook user on mybinder.org
BINDER_UID, BINDER_USER = 1000, "jovyan"
RELEASE = {"release": 1, "quiz_mode": "local", "public_url": "https://github.com/example/umirobot-course"}
TIMEOUT_S = 900
AS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


@pytest.fixture(scope="module")
def base():
    """A folder every user can traverse (pytest's tmp folders are 0700 to root), removed at the end."""
    path = Path(tempfile.mkdtemp(prefix="umirobot-binder-"))
    path.chmod(0o755)
    yield path
    shutil.rmtree(path, ignore_errors=True)


@pytest.fixture(scope="module")
def edition(base) -> Path:
    """The staged edition (the files a release commits; no git, no scan: tests/test_release.py has those)."""
    out = base / "edition"
    out.mkdir()
    stage_edition(ROOT, out, RELEASE)
    return out


def test_the_edition_has_a_binder_folder_and_this_repository_none(edition):
    assert not (ROOT / BINDER_DIR).exists(), "binder/ would put the solutions one click from a public Binder"
    postbuild = edition / BINDER_DIR / "postBuild"
    assert postbuild.stat().st_mode & stat.S_IXUSR
    assert (edition / BINDER_DIR / "runtime.txt").read_text().strip() == f"python-{BINDER_PYTHON}"
    text = postbuild.read_text()
    assert f'pip install --no-cache-dir --disable-pip-version-check ".[{BINDER_EXTRAS}]"' in text
    assert "deploy/jupyterhub/image/postBuild" in text  # reused, not a copy of its sync
    for path in (edition / BINDER_DIR).iterdir():
        lowered = path.read_text().lower()
        for word in ("instructor", "solution", "hidden", "manifest", "/opt/"):
            assert word not in lowered, f"{path.name} names {word!r}"


def _repo2docker() -> str | None:
    here = Path(sys.executable).parent / "repo2docker"  # the venv's, when the venv is not on PATH
    return str(here) if here.is_file() else shutil.which("repo2docker")


def test_repo2docker_renders_an_image_whose_postbuild_installs_the_course(edition, record_property):
    tool = _repo2docker()
    require_tool(tool is not None, "repo2docker", "pip install -e '.[test]' (jupyter-repo2docker)")
    start = time.monotonic()
    done = subprocess.run([tool, "--no-build", "--debug", "--user-id", str(BINDER_UID), "--user-name", BINDER_USER,
                           str(edition)], capture_output=True, text=True, timeout=300)
    record_property("timing: repo2docker --no-build (s)", round(time.monotonic() - start, 1))
    assert done.returncode == 0, done.stderr[-3000:]
    log = done.stdout + done.stderr
    dockerfile = log[log.index("FROM "):]
    assert f"python={BINDER_PYTHON}" in log, "binder/runtime.txt's Python"
    copy = dockerfile.index(f"COPY --chown={BINDER_UID}:{BINDER_UID} src/ ${{REPO_DIR}}/")
    user = dockerfile.index("USER ${NB_USER}", copy)
    run = dockerfile.index("RUN ./binder/postBuild", user)  # as the notebook user, with the repository there
    assert copy < user < run
    assert "/opt" not in dockerfile
    # repo2docker installs nothing of the course by itself: binder/ has no requirements.txt and the top
    # level's setup.py is ignored when binder/ exists; postBuild is what installs it (the test below)
    assert not re.search(r"pip install[^\n]*(-r|\s\.)", dockerfile), "only postBuild installs the course"


def _python_for_anyone() -> Path | None:
    """A Python 3.10-3.13 with venv that another user can run (pyenv's under /root is not one)."""
    candidates = [Path(getattr(sys, "_base_executable", sys.executable)), Path("/usr/bin/python3")]
    for python in candidates:
        python = python.resolve()
        if not python.is_file():
            continue
        if AS_ROOT and not all(p.stat().st_mode & stat.S_IXOTH for p in [python, *python.parents]):
            continue
        probe = subprocess.run([str(python), "-c", "import sys, ensurepip, venv; print(sys.version_info[1])"],
                               capture_output=True, text=True)
        if probe.returncode == 0 and 10 <= int(probe.stdout) <= 13:
            return python
    return None


def _wheelhouse(base: Path, python: Path) -> Path:
    """Wheels of everything ``.[lab,cvxpy]`` needs and its build backend, for ``python``, made by this user.

    This user's pip (and its cache) downloads them for ``python``'s exact version (a wheel may require a
    newer micro version than, say, Debian's 3.11.2).
    """
    version = subprocess.run([str(python), "-c", "import platform; print(platform.python_version())"],
                             capture_output=True, text=True, check=True).stdout.strip()
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    wanted = [*project["dependencies"], "setuptools>=77"]
    for extra in BINDER_EXTRAS.split(","):
        wanted += project["optional-dependencies"][extra]
    wheels = base / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "download", "-q", "--disable-pip-version-check",
                    "--only-binary=:all:", "--python-version", version, "-d", str(wheels), *wanted], check=True, timeout=TIMEOUT_S)
    return wheels


def _as_user(argv: list[str], **kwargs) -> subprocess.CompletedProcess:
    """Run ``argv`` as :data:`UID` (root) or as this user, capturing its output."""
    if AS_ROOT:
        argv = ["setpriv", f"--reuid={UID}", f"--regid={UID}", "--clear-groups", *argv]
    return subprocess.run(argv, capture_output=True, text=True, timeout=TIMEOUT_S, **kwargs)


def _owned(path: Path) -> Path:
    if AS_ROOT:
        os.chown(path, UID, UID)
    return path


def test_the_postbuild_installs_the_course_as_a_non_root_user_writing_only_its_own_paths(edition, base,
                                                                                         record_property):
    require_tool(not AS_ROOT or shutil.which("setpriv") is not None, "setpriv", "apt-get install util-linux")
    python = _python_for_anyone()
    require_tool(python is not None, "a Python 3.10-3.13 with venv that another user can run",
                 "apt-get install python3-venv")
    start = time.monotonic()
    wheels = _wheelhouse(base, python)
    made = time.monotonic()
    # Binder's layout: the repository is the user's $HOME (= $REPO_DIR), owned by the user; the environment
    # is a folder of its own the user owns; nothing else is theirs
    home = base / "home"
    shutil.copytree(edition, home, symlinks=True)
    if AS_ROOT:
        for path in [home, *home.rglob("*")]:
            os.lchown(path, UID, UID)
    env_dir = base / "env"
    env_dir.mkdir()
    _owned(env_dir)
    created = _as_user([str(python), "-m", "venv", str(env_dir)], cwd=home)
    assert created.returncode == 0, created.stderr
    env = {"PATH": f"{env_dir / 'bin'}:/usr/local/bin:/usr/bin:/bin", "HOME": str(home), "LANG": "C.UTF-8",
           "PIP_NO_INDEX": "1", "PIP_FIND_LINKS": str(wheels),
           # no byte-compiling of the ~20k installed files: it is a third of the install and tests nothing here
           "PIP_NO_COMPILE": "1"}
    before = {p for p in Path(tempfile.gettempdir()).iterdir()}
    ran = _as_user(["./binder/postBuild"], cwd=home, env=env)
    installed = time.monotonic()
    record_property("timing: binder wheelhouse (s)", round(made - start))
    record_property("timing: binder postBuild as a second user (s)", round(installed - made))
    assert ran.returncode == 0, ran.stdout[-3000:] + ran.stderr[-3000:]
    assert f"course workspace template in {home / BINDER_WORKSPACE}" in ran.stdout
    # the course imports from the user's environment, not from the folder it was installed from
    where = _as_user([str(env_dir / "bin" / "python"), "-I", "-c",
                      "import umirobot_edu, jupyterlab, cvxpy; print(umirobot_edu.__file__)"], cwd=home, env=env)
    assert where.returncode == 0, where.stderr
    assert Path(where.stdout.strip()).is_relative_to(env_dir), where.stdout
    workspace = home / BINDER_WORKSPACE
    assert (workspace / "index.ipynb").is_file()
    assert (workspace / "lectures" / "08_dh_forward_kinematics.ipynb").is_file()
    assert (workspace / "lectures" / "lecture_checks" / "__init__.py").is_file()
    # nothing of the user's was left in the shared temporary folder
    left = [p for p in set(Path(tempfile.gettempdir()).iterdir()) - before if AS_ROOT and p.lstat().st_uid == UID]
    assert not left, left
    # pointed at a folder the user cannot write (as /opt on Binder), it fails loudly, not quietly elsewhere
    locked = base / "locked"
    locked.mkdir(mode=0o555)
    try:
        refused = _as_user(["./binder/postBuild"], cwd=home, env={**env, "UMIROBOT_WORKSPACE": str(locked / "ws")})
    finally:
        locked.chmod(0o755)
    assert refused.returncode != 0
    assert "Permission denied" in refused.stderr or "PermissionError" in refused.stderr, refused.stderr[-2000:]
    assert not (locked / "ws").exists()
