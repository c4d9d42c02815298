"""The build hook that makes the wheel the course (issue 24); everything else is in pyproject.toml.

setuptools builds the package from pyproject.toml; this adds one step to
``build_py``: the course's student files (the lectures and their checks, the
quizzes' student files, the firmware sketch and the emulator's harness) are
staged into the built package's ``_course`` folder by
:func:`umirobot_edu.course.course_files.stage_course`, so
``pip install umirobot_edu-*.whl`` installs the whole course and
``umirobot-edu lab`` finds it there.

The build's environment has setuptools only, no numpy: the package's
``__init__`` (which imports the robot layers) is not run; the course modules
used here import only the standard library.
"""
import sys
import types
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent


def _course_modules():
    """``umirobot_edu.course.course_files`` from this tree, without running ``umirobot_edu/__init__.py``."""
    package = types.ModuleType("umirobot_edu")
    package.__path__ = [str(HERE / "umirobot_edu")]  # this tree's package, whatever else is installed
    sys.modules["umirobot_edu"] = package
    from umirobot_edu.course import course_files

    return course_files


class BuildPyWithCourse(build_py):
    """``build_py``, then the course's files into the built package."""

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):  # pip install -e: the course is found in the tree itself
            return
        course_files = _course_modules()
        out = Path(self.build_lib) / "umirobot_edu" / course_files.PACKAGED_DIR
        if out.exists():  # a build folder left from an earlier build: staged again from this tree
            import shutil

            shutil.rmtree(out)
        written = course_files.stage_course(HERE, out)
        self.announce(f"staged {len(written)} course files into {out}", level=2)


setup(cmdclass={"build_py": BuildPyWithCourse})
