"""The student edition (``umirobot-edu release``): what it holds, the scan for leaks, its own git history.

:mod:`.edition` is the command and :func:`~umirobot_edu.instructor.release.edition.build_edition`;
:mod:`.content` stages the allow-listed files and the student versions,
:mod:`.docs` writes the edition's own README, :mod:`.scan` reads every secret
from the instructor's sources and scans the staging folder for them, and
:mod:`.repo` commits the staging tree on top of the edition's previous commit.
"""
