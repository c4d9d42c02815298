"""The edition in a browser: its ``binder/`` folder, the Binder and Colab buttons, the lectures' Colab cell.

Only the edition gets these (this repository holds the solutions: it must never
be one click from a public Binder). :func:`binder_files` is what
:func:`.content.stage_edition` writes into the edition's ``binder/``; repo2docker
(mybinder.org) reads ``binder/`` instead of the top level, so ``setup.py`` there
is *not* installed by itself, and ``postBuild`` installs the course.

``binder/postBuild`` runs as the notebook user (``$NB_USER``, never root) in the
repository's folder (``$REPO_DIR``, ``$HOME`` on mybinder.org): it writes only
there and into the Python environment the user owns, never ``/opt``. The
workspace it writes is the one ``deploy/jupyterhub/image/postBuild`` writes for
the hub image (the same script, pointed at the student's own workspace).

The buttons need the edition's public GitHub repository (``release
--public-url``, kept in the edition's marker from then on); without it the
README says how to make them.
"""
from __future__ import annotations

import re
from urllib.parse import quote

import nbformat

#: the branch every release is committed on (:func:`.repo.commit_staging`)
BRANCH = "main"
#: the extras Binder installs: the whole course, as ``./course`` installs it (course.py's LAB_EXTRA)
BINDER_EXTRAS = "lab,cvxpy"
#: the Python Binder builds with: one of the versions CI tests (tests/test_pythons.py), Colab's too
BINDER_PYTHON = "3.11"
#: the workspace on Binder, under the server's root ($HOME = $REPO_DIR there): the buttons open its index
BINDER_WORKSPACE = "umirobot-course"
#: what the Colab button opens (any lecture works: each one's first cell installs the course on Colab)
COLAB_LECTURE = "lectures/01_welcome_and_the_kit.ipynb"
#: where the Colab cell copies the course (Colab's working folder is /content; its file browser shows it)
COLAB_WORKSPACE = "/content/umirobot-course"
#: the first cell's first line: how :func:`with_colab_cell` recognises a cell it added before
COLAB_CELL_MARK = "# Google Colab only"

_GITHUB = re.compile(r"^https://github\.com/(?P<owner>[A-Za-z0-9_.-]+)/(?P<repo>[A-Za-z0-9_.-]+?)(?:\.git)?/?$")

POSTBUILD = """\
#!/usr/bin/env bash
# Binder (repo2docker) runs this once, as the notebook user (not root), in the repository's folder
# ($REPO_DIR, which is $HOME on mybinder.org), after the repository is copied in. It installs the whole
# course and writes the student's workspace; it writes only here and into the user's own Python
# environment (a folder it cannot write, such as /opt, fails the build instead).
set -euo pipefail
WORKSPACE="${{UMIROBOT_WORKSPACE:-$HOME/{workspace}}}"
# first, so that a folder this user cannot write fails the build at once, not after the install
mkdir -p "$WORKSPACE"
# a normal install (not -e): the environment never points back at this folder; --no-cache-dir: no pip
# cache left in the image
python -m pip install --no-cache-dir --disable-pip-version-check ".[{extras}]"
# the workspace is what deploy/jupyterhub/image/postBuild writes for the hub image, here the student's own
# (the Binder button opens its index); quizzes as this edition ships them ({quiz_mode})
UMIROBOT_COURSE_TEMPLATE="$WORKSPACE" \\
UMIROBOT_QUIZ_MODE="${{UMIROBOT_QUIZ_MODE:-{quiz_mode}}}" \\
    bash deploy/jupyterhub/image/postBuild
"""


def binder_files(quiz_mode: str) -> dict[str, tuple[str, int]]:
    """The edition's ``binder/`` files: name -> (text, mode).

    Parameters
    ----------
    quiz_mode : str
        The edition's quiz files (``"local"`` or ``"hub"``, course.toml's
        ``quiz_mode``): the workspace installs the same kind.

    Returns
    -------
    dict
        ``runtime.txt`` (the Python) and ``postBuild`` (executable). No
        ``requirements.txt``: repo2docker would install it before the
        repository is there, and ``postBuild`` installs the course itself.
    """
    postbuild = POSTBUILD.format(extras=BINDER_EXTRAS, workspace=BINDER_WORKSPACE, quiz_mode=quiz_mode)
    return {"runtime.txt": (f"python-{BINDER_PYTHON}\n", 0o644), "postBuild": (postbuild, 0o755)}


def github_repository(url: str) -> tuple[str, str]:
    """``(owner, name)`` of a public GitHub repository's URL; ``ValueError`` for any other URL.

    >>> github_repository("https://github.com/umirobot/course-2027.git")
    ('umirobot', 'course-2027')
    """
    match = _GITHUB.match(url.strip())
    if match is None:
        raise ValueError(f"--public-url {url!r} is not a GitHub repository's URL like https://github.com/OWNER/REPO "
                         "(Binder and Colab open notebooks from GitHub)")
    return match["owner"], match["repo"]


def binder_url(public_url: str) -> str:
    """The mybinder.org link that builds the edition and opens the workspace's course index."""
    owner, repo = github_repository(public_url)
    path = quote(f"lab/tree/{BINDER_WORKSPACE}/index.ipynb", safe="/")
    return f"https://mybinder.org/v2/gh/{owner}/{repo}/{BRANCH}?urlpath={path}"


def colab_url(public_url: str, notebook: str = COLAB_LECTURE) -> str:
    """The Colab link that opens ``notebook`` of the edition straight from GitHub."""
    owner, repo = github_repository(public_url)
    return f"https://colab.research.google.com/github/{owner}/{repo}/blob/{BRANCH}/{notebook}"


def pip_requirement(public_url: str) -> str:
    """What ``pip install`` takes to install the edition's core from GitHub (what Colab runs)."""
    owner, repo = github_repository(public_url)
    return f"umirobot-edu @ git+https://github.com/{owner}/{repo}@{BRANCH}"


def colab_cell(public_url: str) -> str:
    """The lectures' first code cell in an edition with a public URL: on Colab only, install and sync the course.

    Colab opens one notebook from GitHub, without the rest of the repository
    and without the course installed: the cell installs the core (no extras,
    so Colab's own Jupyter packages stay as they are: tests/test_pythons.py),
    copies the course into :data:`COLAB_WORKSPACE` (the launcher's
    workspace sync; ``$UMIROBOT_WORKSPACE`` if set) and works from its ``lectures/`` folder, where
    ``lecture_checks`` and ``../quizzes`` are found. Anywhere else it does nothing.
    """
    return f"""\
{COLAB_CELL_MARK} (anywhere else this cell does nothing): install the course from its repository
# and work in a copy of it (/content/umirobot-course), where the exercise checks and the quizzes are.
# That copy lasts as long as this Colab session: File > Download keeps your notebook.
import sys

if "google.colab" in sys.modules:
    import importlib
    import os
    import subprocess

    subprocess.run([sys.executable, "-m", "pip", "install", "-q", {pip_requirement(public_url)!r}], check=True)
    importlib.invalidate_caches()  # the package was installed after this kernel started
    from umirobot_edu.course.launcher import sync_workspace

    workspace = os.environ.get("UMIROBOT_WORKSPACE", {COLAB_WORKSPACE!r})  # the launcher's variable
    sync_workspace(workspace)  # again after a rerun: it never overwrites what you changed
    os.chdir(os.path.join(workspace, "lectures"))
"""


def readme_section(public_url: str | None) -> str:
    """The edition README's section on Binder and Colab: the buttons, or how to get them."""
    head = "## In a browser: Binder and Colab\n\n"
    if public_url is None:
        return head + (
            "Binder (`binder/` installs the whole course and opens its index) and Google\n"
            "Colab (each lecture's first cell installs the course there) need this edition on\n"
            "GitHub. Your instructors make the buttons with `umirobot-edu release --public-url\n"
            "https://github.com/OWNER/REPO`; by hand they are\n"
            f"`https://mybinder.org/v2/gh/OWNER/REPO/{BRANCH}?urlpath=lab/tree/{BINDER_WORKSPACE}/index.ipynb`\n"
            f"and `https://colab.research.google.com/github/OWNER/REPO/blob/{BRANCH}/lectures/NN_name.ipynb`.\n")
    return head + (
        f"[![Binder](https://mybinder.org/badge_logo.svg)]({binder_url(public_url)})\n"
        f"[![Open In Colab](https://colab.research.google.com/assets/colab-badge.svg)]({colab_url(public_url)})\n\n"
        "**Binder** builds this repository with the whole course (JupyterLab and cvxpy)\n"
        f"and opens the course index in `{BINDER_WORKSPACE}/`; nothing is kept when the\n"
        "session ends (download what you changed). **Colab** opens one lecture: its first\n"
        "cell installs the course there (run it first; elsewhere it does nothing), and the\n"
        "3-D view is a static snapshot (`viewer.refresh()` redraws it). Other lectures:\n"
        f"`{colab_url(public_url, 'lectures/NN_name.ipynb')}`.\n"
        "Neither talks to a real arm over USB: use the simulator (`connect(\"sim\")`).\n")


def with_colab_cell(nb: nbformat.NotebookNode, public_url: str | None) -> nbformat.NotebookNode:
    """``nb`` with :func:`colab_cell` as its first code cell (once); unchanged without a public URL.

    Parameters
    ----------
    nb : nbformat.NotebookNode
        A lecture, changed in place (the cell goes before its first code cell,
        after the title, so the lecture's own first code cell stays second).
    public_url : str or None
        The edition's GitHub repository (:func:`github_repository`).

    Returns
    -------
    nbformat.NotebookNode
        ``nb``.
    """
    if public_url is None:
        return nb
    first = next((c for c in nb.cells if c.cell_type == "code"), None)
    if first is not None and first.source.startswith(COLAB_CELL_MARK):
        first.source = colab_cell(public_url)
        return nb
    index = next((i for i, c in enumerate(nb.cells) if c.cell_type == "code"), len(nb.cells))
    # "remove-cell": the course's website (course/book.py, Jupyter Book) leaves it out of the lecture's page;
    # a fixed id: an unchanged lecture is byte-identical between releases
    cell = nbformat.v4.new_code_cell(colab_cell(public_url), metadata={"tags": ["remove-cell"]})
    cell.id = "colab-install"
    nb.cells.insert(index, cell)
    return nb
