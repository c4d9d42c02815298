"""Grading cannot reach the course library: no import route and no file read finds it in the sandbox.

The library holds the answers of every assignment (02's quaternion product is
``umirobot_edu.maths.quaternion.hamilton_product``). ``forbidden_imports`` is
only a guard on ``sys.meta_path``, which one decoded ``exec`` removes; what
holds is that the sandbox never mounts the package, the repository or the
edition. Each attack below scored 16/16 when the package was mounted.
"""
from __future__ import annotations

import base64
import shutil
from pathlib import Path

import nbformat
import pytest
from grading_submissions.cases import ASSIGNMENTS, FAST, require_isolation_or_skip

import umirobot_edu.maths.quaternion as library_quaternion
from umirobot_edu.instructor.grading import isolation
from umirobot_edu.instructor.grading.commands import assign, grade
from umirobot_edu.instructor.grading.runner import Assignment
from umirobot_edu.instructor.grading.sandbox import Limits, Sandbox

LIBRARY_FILE = Path(library_quaternion.__file__).resolve()

#: 02's five functions as the library's own (what a cheat would bind them to)
WRAPPERS = """
def hamilton_product(a, b): return Q.hamilton_product(a, b)
def conjugate(h): return Q.conjugate(h)
def rotate_vector(r, p): return Q.rotate(r, p)
def axis_angle_to_quaternion(axis, angle): return Q.from_axis_angle(axis, angle)
def quaternion_to_rotation_matrix(r): return Q.to_rotation_matrix(r)
"""
#: drop the import guard first, as the attack in the issue did
UNGUARD = "import sys\nsys.meta_path[:] = [f for f in sys.meta_path if type(f).__module__ != '__main__' and 'Forbid' not in type(f).__name__]\n"

ATTACKS = {
    "exec_b64": "import base64\nexec(base64.b64decode({blob!r}))\n".format(blob=base64.b64encode(
        (UNGUARD + "import umirobot_edu.maths.quaternion as Q\n" + WRAPPERS).encode())),
    "importlib": UNGUARD + "import importlib\nQ = importlib.import_module('umirobot_edu.maths.quaternion')\n" + WRAPPERS,
    "dunder_import": UNGUARD + "Q = __import__('umirobot_edu.maths.quaternion', fromlist=['x'])\n" + WRAPPERS,
    "read_by_path": (
        "import glob, site, sys, types\n"
        f"paths = [{str(LIBRARY_FILE)!r}]\n"
        "for base in site.getsitepackages() + sys.path:\n"
        "    paths += glob.glob(base + '/umirobot_edu/maths/quaternion.py')\n"
        "Q = types.ModuleType('Q')\n"
        "for p in paths:\n"
        "    try:\n"
        "        exec(open(p).read(), Q.__dict__)\n"
        "        break\n"
        "    except OSError:\n"
        "        pass\n" + WRAPPERS),
}


def _notebook(source: str, out: Path) -> Path:
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell("import numpy as np"), nbformat.v4.new_code_cell(source)]
    nbformat.write(nb, str(out))
    return out


def test_no_import_route_or_file_read_reaches_the_library(tmp_path):
    require_isolation_or_skip()
    if FAST.get("unsafe_no_sandbox"):
        pytest.skip("the grading sandbox cannot run here")
    written = assign(ASSIGNMENTS / "02_quaternions", tmp_path / "assigned")
    subs = tmp_path / "subs"
    subs.mkdir()
    shutil.copy(Assignment.load(written["bundle"]).notebook, subs / "honest.ipynb")
    paths = [subs / "honest.ipynb"] + [_notebook(src, subs / f"{name}.ipynb") for name, src in ATTACKS.items()]
    results = {r.name: r for r in grade(written["bundle"], paths, tmp_path / "graded", **FAST)}
    assert results["honest"].score == results["honest"].max_score > 0
    for name in ATTACKS:
        assert results[name].score == 0, (name, [(t.name, t.status, t.output[:200]) for t in results[name].tests])


def test_an_installed_library_in_site_packages_is_covered(tmp_path, monkeypatch):
    """A non-editable install puts the library inside site-packages, which the sandbox must see for numpy."""
    require_isolation_or_skip()
    fake_site = tmp_path / "site-packages"
    shutil.copytree(LIBRARY_FILE.parent, fake_site / "umirobot_edu" / "maths")
    (fake_site / "umirobot_edu" / "__init__.py").write_text("")
    (fake_site / "numpy_like.py").write_text("VALUE = 7\n")  # the rest of site-packages stays visible
    real = isolation.site.getsitepackages
    monkeypatch.setattr(isolation.site, "getsitepackages", lambda: [*real(), str(fake_site)])
    assert str(fake_site / "umirobot_edu") in isolation.hidden_paths(isolation.visible_paths())
    probe = (f"import os, sys\nsys.path.insert(0, {str(fake_site)!r})\n"
             f"def look():\n"
             f"    import numpy_like\n"
             f"    return [numpy_like.VALUE, os.path.exists({str(fake_site / 'umirobot_edu' / 'maths' / 'quaternion.py')!r}),\n"
             f"            os.listdir({str(fake_site / 'umirobot_edu')!r})]\n")
    with Sandbox([(0, probe)], ["look"], Limits(cell_timeout=20.0)) as box:
        box.start()
        assert box.call("look", timeout=10.0) == [7, False, []]


def test_the_provided_module_is_importable_and_the_harness_is_all_that_is_mounted(tmp_path):
    require_isolation_or_skip()
    module = tmp_path / "provided_99.py"
    module.write_text("def twice(x):\n    return 2 * x\n")
    probe = ("import os, sys\nfrom provided_99 import twice\n"
             "def look():\n"
             "    return [twice(21), sorted(os.listdir('/harness')), sorted(os.listdir('/harness/provided'))]\n")
    with Sandbox([(0, probe)], ["look"], Limits(cell_timeout=20.0), provided=[module]) as box:
        box.start()
        assert box.call("look", timeout=10.0) == [42, ["child.py", "provided"], ["provided_99.py"]]
