"""The shared arm's memory: the segment's name, its layout, and the writer token.

One block of ``multiprocessing.shared_memory`` per share and user
(:func:`segment_name`), :data:`SEGMENT_BYTES` long, written by the owner
only: float64 slots (indices below) followed by the owner's error message at
:data:`ERROR_OFFSET`. Slot ``MAGIC`` holds :data:`MAGIC_NUMBER` and ``LAYOUT``
:data:`LAYOUT_VERSION`; :func:`is_umirobot_share` checks both before anything
else is read. Readers map it read-only (:class:`ReadOnlySegment`); the
writer's targets travel in the writer's own segment
(:mod:`umirobot_edu.arms.shared.writer`). The writer token is an OS file lock
(:class:`WriterLock`), released by the kernel when its holder dies; the file
also names the holder's process and segment. Used by :mod:`umirobot_edu.arms.shared.host`.
"""
from __future__ import annotations

import getpass
import hashlib
import mmap
import os
import tempfile
from multiprocessing import shared_memory
from pathlib import Path

import numpy as np

from umirobot_edu.arms.base import N_DIGITAL_INPUTS, N_JOINTS, N_POTENTIOMETERS, N_SERVOS

__all__ = ["STALE_AFTER_S", "MAGIC_NUMBER", "LAYOUT_VERSION", "SEGMENT_BYTES", "ERROR_OFFSET", "ERROR_BYTES", "MAGIC", "LAYOUT", "STATE_SEQ", "HOST_PID", "HOST_ALIVE", "HEARTBEAT", "WRITER_PID", "Q", "GRIPPER", "POTS", "DIGITAL", "STATE_TIME", "SERVO_DEG", "TARGETS_APPLIED", "ERROR_SEQ", "N_SLOTS", "OWNED_HERE", "segment_name", "lock_path", "open_existing", "is_umirobot_share", "slots", "pid_alive", "WriterLock",
           "ReadOnlySegment", "user_name", "safe_name"]

#: A share whose owner has not updated it for this long is considered dead.
STALE_AFTER_S = 2.0
MAGIC_NUMBER = 0x554D4931  # "UMI1"
LAYOUT_VERSION = 2  # 2: the targets moved to the writer's own segment
SEGMENT_BYTES = 1024
ERROR_OFFSET = 512  # bytes: the owner's error message, UTF-8, NUL-padded
ERROR_BYTES = 256

# float64 slots; WRITER_PID: the writer whose targets the owner follows (0: none)
MAGIC, LAYOUT, STATE_SEQ, HOST_PID, HOST_ALIVE, HEARTBEAT, WRITER_PID = range(7)
Q = slice(7, 7 + N_JOINTS)
GRIPPER = Q.stop
POTS = slice(GRIPPER + 1, GRIPPER + 1 + N_POTENTIOMETERS)
DIGITAL = slice(POTS.stop, POTS.stop + N_DIGITAL_INPUTS)
STATE_TIME = DIGITAL.stop
SERVO_DEG = slice(STATE_TIME + 1, STATE_TIME + 1 + N_SERVOS)
TARGETS_APPLIED = SERVO_DEG.stop
ERROR_SEQ = TARGETS_APPLIED + 1
N_SLOTS = ERROR_SEQ + 1
assert N_SLOTS * 8 <= ERROR_OFFSET

OWNED_HERE: set[str] = set()  # names this process created (no resource-tracker juggling for them)


def destroy_own(shm: shared_memory.SharedMemory, segment: str) -> None:
    """Close and unlink a segment this process created (never call it on another program's)."""
    shm.close()
    try:
        shm.unlink()
    except FileNotFoundError:
        pass
    OWNED_HERE.discard(segment)


def safe_name(text: str) -> str:
    """``text`` with anything but letters, digits and ``-_.`` replaced by ``_`` (for file and segment names)."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text)


def user_name() -> str:
    """This user's login name (or uid), safe for names: every shared name includes it."""
    try:
        user = getpass.getuser()
    except Exception:  # no login name (some containers): the uid still separates users
        user = str(os.getuid()) if hasattr(os, "getuid") else "user"
    return safe_name(user) or "user"


def segment_name(name: str) -> str:
    """The shared-memory segment of the share ``name`` for this user.

    ``umi-USER-NAME``; a hash of both when that is longer than 30 characters
    (macOS allows 31).
    """
    user, safe = user_name(), safe_name(str(name))
    full = f"umi-{user}-{safe}"
    if len(full) <= 30:
        return full
    return "umi-" + hashlib.sha256(f"{user}\0{name}".encode()).hexdigest()[:24]


def lock_path(name: str) -> Path:
    """The writer-token file of the share ``name`` for this user."""
    return Path(tempfile.gettempdir()) / f"umirobot-shared-{user_name()}-{safe_name(str(name))}.writer.lock"


def open_existing(segment: str) -> shared_memory.SharedMemory:
    """Attach without letting this process's resource tracker delete the block at exit."""
    try:
        return shared_memory.SharedMemory(name=segment, track=False)  # Python >= 3.13
    except TypeError:
        shm = shared_memory.SharedMemory(name=segment)
        if segment not in OWNED_HERE and os.name == "posix":
            from multiprocessing import resource_tracker

            # the documented workaround before 3.13; the tracker knows POSIX names with their "/"
            resource_tracker.unregister("/" + shm.name, "shared_memory")
        return shm


def is_umirobot_share(shm) -> bool:
    """A umirobot-edu share of this layout (magic number and version), not some other program's memory.

    ``shm``: a ``SharedMemory`` or a :class:`ReadOnlySegment`.
    """
    if shm.size < SEGMENT_BYTES:
        return False
    v = shm.slots if isinstance(shm, ReadOnlySegment) else slots(shm)
    try:
        return float(v[MAGIC]) == MAGIC_NUMBER and float(v[LAYOUT]) == LAYOUT_VERSION
    finally:
        del v


class ReadOnlySegment:
    """A shared-memory segment mapped read-only: a stray write in this process raises, never reaches the owner.

    On Linux the segment is a file in ``/dev/shm``, mapped with ``PROT_READ``
    (a write is refused by the processor). Where there is no such file
    (macOS, Windows) the block is mapped as ``multiprocessing`` does and only
    the NumPy view is read-only. Either way this protects against mistakes,
    not against another program of the same user, which may open the segment
    for writing as it likes.

    Parameters
    ----------
    segment : str
        Its name (without the leading ``/``).
    n_slots : int
        How many float64 slots :attr:`slots` shows (from offset 0).

    Raises
    ------
    FileNotFoundError
        If there is no such segment.
    """

    def __init__(self, segment: str, n_slots: int) -> None:
        self._shm = self._mm = None
        path = Path("/dev/shm") / segment
        if os.name == "posix" and path.is_file():
            fd = os.open(path, os.O_RDONLY)
            try:
                self.size = os.fstat(fd).st_size
                self._mm = mmap.mmap(fd, self.size, prot=mmap.PROT_READ) if self.size else None
            finally:
                os.close(fd)
            buffer = self._mm
        else:
            self._shm = open_existing(segment)
            self.size = self._shm.size
            buffer = self._shm.buf
        count = min(int(n_slots), self.size // 8)
        self.slots = np.frombuffer(buffer, dtype=np.float64, count=count) if count else np.zeros(0)
        self.slots.flags.writeable = False

    def bytes_at(self, offset: int, n: int) -> bytes:
        buffer = self._mm if self._mm is not None else self._shm.buf
        return bytes(buffer[offset:offset + n])

    def close(self) -> None:
        self.slots = np.zeros(0)  # the view must go before its mapping can close
        mm, shm, self._mm, self._shm = self._mm, self._shm, None, None
        try:
            if mm is not None:
                mm.close()
            if shm is not None:
                shm.close()
        except BufferError:
            pass  # a view still lives (an exception's traceback keeps one): unmapped when it goes


def slots(shm: shared_memory.SharedMemory) -> np.ndarray:
    return np.ndarray((N_SLOTS,), dtype=np.float64, buffer=shm.buf)


def pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    if os.name != "posix":
        return True  # cannot check cheaply; the heartbeat decides
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class WriterLock:
    """An exclusive, non-blocking OS file lock: released by the kernel if the holder dies.

    The holder also writes who it is into the file (:meth:`announce`, read by
    :meth:`holder`): its process id and the name of its target segment.
    """

    #: The announcement sits after the locked first byte (Windows locks byte ranges against reads too).
    ANNOUNCE_OFFSET = 64
    ANNOUNCE_BYTES = 64

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fh = None

    def acquire(self) -> bool:
        # read-write, not append: the announcement is written at a fixed offset; only this user may open it
        fh = os.fdopen(os.open(self.path, os.O_RDWR | os.O_CREAT, 0o600), "r+b")
        try:
            if os.name == "nt":
                import msvcrt

                fh.seek(0)
                msvcrt.locking(fh.fileno(), msvcrt.LK_NBLCK, 1)
            else:
                import fcntl

                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            return False
        self._fh = fh
        return True

    def release(self) -> None:
        fh, self._fh = self._fh, None
        if fh is None:
            return
        try:
            if os.name == "nt":
                import msvcrt

                fh.seek(0)
                msvcrt.locking(fh.fileno(), msvcrt.LK_UNLCK, 1)
            else:
                import fcntl

                fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
        finally:
            fh.close()

    @property
    def held(self) -> bool:
        return self._fh is not None

    def announce(self, pid: int, segment: str) -> None:
        """Write ``pid segment`` (or nothing, ``pid=0``) in one fixed-width write the owner polls."""
        if self._fh is None:
            raise RuntimeError("announce() needs the lock")
        text = (f"{int(pid)} {segment}" if pid else "").encode("ascii").ljust(self.ANNOUNCE_BYTES - 1) + b"\n"
        os.pwrite(self._fh.fileno(), text, self.ANNOUNCE_OFFSET) if hasattr(os, "pwrite") else self._seek_write(text)
        self._fh.flush()

    def _seek_write(self, text: bytes) -> None:
        self._fh.seek(self.ANNOUNCE_OFFSET)
        self._fh.write(text)

    @classmethod
    def holder(cls, path: Path) -> tuple[int, str] | None:
        """``(pid, segment)`` the last holder announced; ``None`` if nobody (or unreadable, being written)."""
        try:
            with open(path, "rb") as fh:
                fh.seek(cls.ANNOUNCE_OFFSET)
                text = fh.read(cls.ANNOUNCE_BYTES)
        except OSError:
            return None
        parts = text.decode("ascii", "replace").split()
        if len(parts) != 2 or not parts[0].isdigit() or not 0 < int(parts[0]) < 2**31:
            return None
        return int(parts[0]), parts[1]
