"""``%%needs``: a lecture cell that runs only when an optional package is installed.

The core install has no cvxpy (``pip install "umirobot-edu[cvxpy]"`` adds it,
the course's launcher installs it); lecture 12 writes its QP in cvxpy as well
as in quadprog. A cell that needs cvxpy starts with ``%%needs cvxpy``: with
cvxpy it runs as any cell (an error in it fails it as usual), without it it
prints what it needs and how to add it, and "Run All" goes on to the next
cell, so every quadprog part of the lecture still runs. Load it in a notebook
with ``%load_ext umirobot_edu.course.optional`` (an IPython extension).

>>> missing_packages(["json", "no_such_package_here"])
['no_such_package_here']
"""
from __future__ import annotations

import importlib

__all__ = ["HOW_TO_INSTALL", "missing_packages", "needs", "load_ipython_extension"]

#: how to add each optional package the lectures use
HOW_TO_INSTALL: dict[str, str] = {
    "cvxpy": "pip install \"umirobot-edu[cvxpy]\" (or run the course's launcher again: python course.py), "
             "then restart the kernel",
}


def missing_packages(names) -> list[str]:
    """The names among ``names`` that cannot be imported here (in their order)."""
    missing = []
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError:
            missing.append(name)
    return missing


def needs(line: str, cell: str, shell=None) -> None:
    """The ``%%needs NAME ...`` cell magic: run ``cell`` if every package named is importable, else say so."""
    names = line.split()
    if not names:
        raise ValueError("%%needs takes the packages the cell needs, e.g. %%needs cvxpy")
    missing = missing_packages(names)
    if missing:
        how = "; ".join(HOW_TO_INSTALL.get(n, f"pip install {n}") for n in missing)
        print(f"skipped: this cell needs {', '.join(missing)}, which is not installed. To add it: {how}")
        return
    if shell is None:
        from IPython import get_ipython

        shell = get_ipython()
    result = shell.run_cell(cell)
    result.raise_error()  # an error inside fails this cell, as it would without the magic


def load_ipython_extension(ipython) -> None:
    """Register ``%%needs`` (``%load_ext umirobot_edu.course.optional``)."""
    ipython.register_magic_function(lambda line, cell: needs(line, cell, ipython), magic_kind="cell",
                                    magic_name="needs")
