"""The static export: a viewer's scene as one self-contained HTML file.

The page itself comes from the command sink (the meshcat server builds it
from its scene tree, three.js inlined, so it works offline); this module
only writes it safely.
"""
from __future__ import annotations

import os
from pathlib import Path

from umirobot_edu.course.safe_files import write_atomic


def save_html(page: str, path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Write ``page`` to ``path`` in one step (never a half-written file); returns the path.

    Raises
    ------
    FileExistsError
        If ``path`` exists and ``overwrite`` is false.
    IsADirectoryError
        If ``path`` is a directory.
    """
    p = Path(path)
    if p.is_dir():
        raise IsADirectoryError(f"{str(p)!r} is a directory; give a file name such as {str(p / 'arm.html')!r}")
    if p.exists() and not overwrite:
        raise FileExistsError(f"{str(p)!r} exists; pass overwrite=True to replace it")
    write_atomic(p, page)
    return p
