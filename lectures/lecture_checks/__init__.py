"""The lectures' exercise catalogues, and the one ``check`` every lecture uses.

Each ``lecture_NN.py`` beside this file defines ``EXERCISES = (Exercise(...), ...)``
(see ``umirobot_edu.course.selfcheck``); every such module found here joins
automatically, in name order. A lecture's first code cell does
``from lecture_checks import check`` (a notebook runs with its own folder as the
working directory; the course workspace holds a copy of this folder).

Catalogues may import any ``umirobot_edu`` layer; import heavy modules inside the
reference functions, since every lecture imports every catalogue.
"""
from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path

from umirobot_edu.course.selfcheck import Checker, Exercise

__all__ = ["CATALOGUES", "EXERCISES", "checker", "check"]

CATALOGUES = tuple(
    importlib.import_module(f"{__name__}.{info.name}")
    for info in sorted(pkgutil.iter_modules([str(Path(__file__).parent)]), key=lambda info: info.name)
    if info.name.startswith("lecture_")
)
EXERCISES: tuple[Exercise, ...] = tuple(ex for module in CATALOGUES for ex in module.EXERCISES)

checker = Checker(EXERCISES)
check = checker.check
