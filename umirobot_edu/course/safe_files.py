"""Writing a student's files safely: atomically, and never over an existing file silently.

Used for calibrations and teleoperation recordings. A write goes to a
temporary file in the target's folder, is flushed to disk, and is then moved
into place in one step (``os.replace``/``os.link``), so a crash or a full disk
leaves either the old file or the new one, never half of one.

An existing file is replaced only when the caller says ``overwrite=True``;
even then the old file is first kept as ``NAME.bak-YYYYmmdd-HHMMSS.SUFFIX``.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

__all__ = ["write_atomic", "write_bytes_safely", "backup_name"]


def write_atomic(path: str | os.PathLike, data: str | bytes) -> None:
    """Replace ``path`` with ``data`` in one step: temporary file, flush to disk, ``os.replace``.

    For files the caller means to replace (a response file, a course file the
    student never changed); :func:`write_bytes_safely` is for files that must
    not be replaced silently. Text is written as UTF-8 with LF line ends.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode("utf-8") if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def backup_name(path: Path) -> Path:
    """A fresh backup path next to ``path``: ``stem.bak-YYYYmmdd-HHMMSS[-n]suffix``."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    candidate = path.with_name(f"{path.stem}.bak-{stamp}{path.suffix}")
    n = 1
    while candidate.exists():
        candidate = path.with_name(f"{path.stem}.bak-{stamp}-{n}{path.suffix}")
        n += 1
    return candidate


def write_bytes_safely(path: str | os.PathLike, data: bytes, overwrite: bool = False, what: str = "file") -> Path | None:
    """Write ``data`` to ``path`` atomically; keep a backup of a file it replaces.

    Parameters
    ----------
    path : path-like
        Where to write; missing parent folders are created.
    data : bytes
        The whole new content.
    overwrite : bool
        ``False`` (default): refuse if ``path`` exists. ``True``: copy the old
        file to a backup (see :func:`backup_name`), then replace it.
    what : str
        What the file is, for the error message ("calibration", "recording").

    Returns
    -------
    Path or None
        The backup of the replaced file, or ``None`` if there was no old file.

    Raises
    ------
    FileExistsError
        If ``path`` exists and ``overwrite`` is false.
    """
    p = Path(path)
    if p.is_dir():
        raise IsADirectoryError(f"cannot write the {what} to {p}: it is a folder; give a file name")
    p.parent.mkdir(parents=True, exist_ok=True)
    if p.exists() and not overwrite:
        raise FileExistsError(_exists_message(p, what))
    fd, tmp_name = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    tmp = Path(tmp_name)
    backup = None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        if overwrite and p.exists():
            backup = backup_name(p)
            shutil.copy2(p, backup)
            os.replace(tmp, p)
        else:
            try:
                # link fails if the name appeared meanwhile: no race with another writer
                os.link(tmp, p)
            except FileExistsError:
                raise FileExistsError(_exists_message(p, what)) from None
            except OSError:  # file systems without hard links (FAT, some network drives)
                if p.exists():
                    raise FileExistsError(_exists_message(p, what)) from None
                os.replace(tmp, p)
    finally:
        tmp.unlink(missing_ok=True)
    return backup


def _exists_message(p: Path, what: str) -> str:
    return (
        f"{p} already exists; the {what} was not written so the existing one is kept. "
        "Choose another file name, or pass overwrite=True (the old file is then kept as a .bak copy)."
    )
