"""One ``grade`` run at a time per output folder (``fcntl.flock`` on ``OUT/.grade.lock``)."""
from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Iterator

LOCK_NAME = ".grade.lock"


class OutputBusy(RuntimeError):
    """Another ``grade`` run holds the output folder's lock; ``str()`` says which and what to do."""


@contextlib.contextmanager
def output_lock(out_dir: str | os.PathLike) -> Iterator[Path]:
    """Hold ``OUT/.grade.lock`` for the ``with`` block, or raise :class:`OutputBusy` at once.

    The lock dies with its process (the kernel drops a ``flock`` when the file
    is closed), so a crashed run never leaves the folder locked.
    """
    import fcntl

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode("ascii", "replace").strip() or "another process"
            raise OutputBusy(f"another grade run (pid {holder}) is writing {out}; wait for it to finish, "
                             "or choose another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield path
    finally:
        os.close(fd)  # releases the lock
