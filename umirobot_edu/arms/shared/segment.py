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

**Only the owner's.** Other users of the computer must not be able to plant a
lock or a segment the owner would follow (a lab PC, a hub). The lock lives in
a directory only its user can write (:func:`runtime_dir`: ``$XDG_RUNTIME_DIR``,
else ``<tmp>/umirobot-<uid>``, created ``0700`` and checked), is opened without
following symbolic links, and every lock, directory and segment is checked
after opening (``fstat``) and before use: owned by this uid, no access for
group or others (:func:`check_own`). Anything else is refused with an
:class:`~umirobot_edu.arms.base.ArmError` naming it and its owner.
"""
from __future__ import annotations

import errno
import getpass
import hashlib
import mmap
import os
import stat
import tempfile
import zlib
from multiprocessing import shared_memory
from pathlib import Path

import numpy as np

from umirobot_edu.arms.base import N_DIGITAL_INPUTS, N_JOINTS, N_POTENTIOMETERS, N_SERVOS, ArmError

__all__ = ["STALE_AFTER_S", "MAGIC_NUMBER", "LAYOUT_VERSION", "SEGMENT_BYTES", "ERROR_OFFSET", "ERROR_BYTES", "MAGIC", "LAYOUT", "STATE_SEQ", "HOST_PID", "HOST_ALIVE", "HEARTBEAT", "WRITER_PID", "Q", "GRIPPER", "POTS", "DIGITAL", "STATE_TIME", "SERVO_DEG", "TARGETS_APPLIED", "ERROR_SEQ", "STATE_PAYLOAD", "STATE_CHECK", "payload_check", "N_SLOTS", "OWNED_HERE", "segment_name", "lock_path", "open_existing", "is_umirobot_share", "slots", "pid_alive", "WriterLock",
           "ReadOnlySegment", "user_name", "safe_name", "runtime_dir", "check_own", "shm_path", "unlink_segment"]

#: A share whose owner has not updated it for this long is considered dead.
STALE_AFTER_S = 2.0
MAGIC_NUMBER = 0x554D4931  # "UMI1"
LAYOUT_VERSION = 3  # 2: the targets moved to the writer's own segment; 3: the state's checksum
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
#: the slots one state update writes, between the odd and the even sequence number
STATE_PAYLOAD = slice(Q.start, SERVO_DEG.stop)
STATE_CHECK = ERROR_SEQ + 1  # the checksum of the sequence number and the payload (see payload_check)
N_SLOTS = STATE_CHECK + 1
assert N_SLOTS * 8 <= ERROR_OFFSET


def payload_check(seq: float, payload: np.ndarray) -> float:
    """The checksum a reader compares: CRC-32 of the even sequence number and the payload's bytes.

    The sequence number alone (a seqlock) is enough only where the CPU keeps
    stores in order as another core sees them (x86). An ARM core (Apple
    silicon) may show a reader the new sequence number with part of the old
    payload, or the reverse, because NumPy's stores carry no memory barrier.
    The writer stores this checksum of the *final* (even) sequence number and
    the payload it wrote; a reader accepts a copy only when the checksum of
    what it copied matches, so a copy mixing two updates, or an old payload
    under a new number, is refused whatever the order the stores became visible
    in (a false match has probability 2**-32). As a float64 a CRC-32 is exact.

    Examples
    --------
    >>> p = np.array([0.1, 0.2])
    >>> payload_check(2.0, p) == payload_check(2.0, p.copy()), payload_check(2.0, p) == payload_check(4.0, p)
    (True, False)
    """
    head = np.float64(seq).tobytes()
    return float(zlib.crc32(np.ascontiguousarray(payload, dtype=np.float64).tobytes(), zlib.crc32(head)))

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


def _posix() -> bool:
    """Whether uids, modes and POSIX shared memory apply (a function: tests fake other systems).

    ``os.getuid`` is POSIX only: without it there are no uids to check, whatever ``os.name`` says.
    """
    return os.name == "posix" and hasattr(os, "getuid")


def _owner_name(uid: int) -> str:
    try:
        import pwd

        return f" ({pwd.getpwuid(uid).pw_name})"
    except (ImportError, KeyError):
        return ""


def check_own(st: os.stat_result, what: str, kind: str = "file") -> None:
    """Refuse ``what`` unless it is a ``kind`` (``file``/``dir``) of this uid that nobody else may access.

    ``st`` comes from ``fstat`` of the opened file (or ``lstat`` of a
    directory), so the checked object is the one used. Does nothing where
    there are no uids (Windows: the files are in the user's own profile).

    Raises
    ------
    ArmError
        Naming ``what``, its owner and its mode, and what was expected.
    """
    if not _posix():
        return
    uid = os.getuid()
    if stat.S_ISLNK(st.st_mode):
        raise ArmError(f"{what} is a symbolic link; a shared arm's files are never followed through links "
                       "(another user may have planted it). Remove it.")
    if not (stat.S_ISDIR(st.st_mode) if kind == "dir" else stat.S_ISREG(st.st_mode)):
        raise ArmError(f"{what} is not a {'directory' if kind == 'dir' else 'regular file'}; refused")
    if st.st_uid != uid:
        raise ArmError(f"{what} belongs to uid {st.st_uid}{_owner_name(st.st_uid)}, not to you (uid {uid}"
                       f"{_owner_name(uid)}): another user may have planted it to drive or spy on your arm. "
                       "It is refused and left alone; have it removed, or choose another share name.")
    if st.st_mode & 0o077:
        raise ArmError(f"{what} has mode {stat.S_IMODE(st.st_mode):04o}: other users may open it; expected "
                       f"{'0700' if kind == 'dir' else '0600'} (only you). It is refused; fix its mode "
                       f"(chmod {'700' if kind == 'dir' else '600'}) or remove it.")


def runtime_dir() -> Path:
    """This user's directory for shared-arm files: only this user can create anything in it.

    ``$XDG_RUNTIME_DIR`` when set (it must be this uid's and ``0700``); else
    ``<tmp>/umirobot-<uid>``, created with ``mkdir`` (which fails if anyone
    made it first, and then it must be this uid's and ``0700``). On Windows:
    ``umirobot`` in the user's own temporary folder.

    Raises
    ------
    ArmError
        If the directory is another user's, a symbolic link, or open to others.
    """
    if not _posix():
        path = Path(tempfile.gettempdir()) / "umirobot"
        path.mkdir(exist_ok=True)
        return path
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if xdg:
        path, what = Path(xdg), f"$XDG_RUNTIME_DIR ({xdg})"
    else:
        path = Path(tempfile.gettempdir()) / f"umirobot-{os.getuid()}"
        what = f"the shared arm's directory {path}"
        try:
            os.mkdir(path, 0o700)  # exclusive: in a world-writable /tmp, whoever creates it owns it
        except FileExistsError:
            pass  # made earlier (by us, we hope): checked below
    try:
        st = os.lstat(path)
    except OSError as exc:
        raise ArmError(f"cannot use {what}: {exc}") from exc
    check_own(st, what, kind="dir")
    return path


def lock_path(name: str) -> Path:
    """The writer-token file of the share ``name`` for this user (in :func:`runtime_dir`)."""
    return runtime_dir() / f"umirobot-shared-{user_name()}-{safe_name(str(name))}.writer.lock"


def shm_path(segment: str) -> str:
    """How messages name a segment: its file on Linux, its POSIX name elsewhere."""
    return f"/dev/shm/{segment}" if os.path.isdir("/dev/shm") else f"shared memory '/{segment}'"


def unlink_segment(segment: str) -> None:
    """Remove a segment of ours by name (after :class:`ReadOnlySegment` checked it is ours)."""
    if _posix():
        import _posixshmem  # what multiprocessing.shared_memory itself calls

        try:
            _posixshmem.shm_unlink("/" + segment)
        except FileNotFoundError:
            pass
        return
    try:  # Windows: a mapping goes with its last handle; nothing to remove
        stale = shared_memory.SharedMemory(name=segment)
        stale.close()
    except FileNotFoundError:
        pass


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

    On POSIX systems (Linux, macOS) the segment is opened read-only with
    ``shm_open``, checked with ``fstat`` (this uid's, mode ``0600``:
    :func:`check_own`) before it is mapped, and mapped with ``PROT_READ`` (a
    write is refused by the processor). On Windows the block is mapped as
    ``multiprocessing`` does (named mappings live in the user's own session)
    and only the NumPy view is read-only. Either way this protects against
    mistakes and other users, not against another program of the same user,
    which may open the segment for writing as it likes.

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
    ArmError
        If it is another user's, open to others, or a symbolic link.
    """

    def __init__(self, segment: str, n_slots: int) -> None:
        self._shm = self._mm = None
        if _posix():
            import _posixshmem  # shm_open, as multiprocessing.shared_memory calls it (glibc adds O_NOFOLLOW)

            try:
                fd = _posixshmem.shm_open("/" + segment, os.O_RDONLY, 0)
            except OSError as exc:
                if exc.errno == errno.ELOOP:
                    raise ArmError(f"{shm_path(segment)} is a symbolic link; refused") from None
                raise
            try:
                st = os.fstat(fd)
                check_own(st, shm_path(segment))  # before mapping: never read another user's memory
                self.size = st.st_size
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

    @staticmethod
    def open_checked(path: Path, flags: int) -> int:
        """A descriptor of the lock file ``path``, never through a link, checked to be ours (:func:`check_own`).

        Raises
        ------
        ArmError
            If it is a symbolic link, not a regular file, another user's, or open to others.
        """
        try:
            fd = os.open(path, flags | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0), 0o600)
        except OSError as exc:
            if exc.errno in (errno.ELOOP, errno.EMLINK):  # O_NOFOLLOW met a link (EMLINK: FreeBSD)
                raise ArmError(f"the shared arm's writer lock {path} is a symbolic link; it is refused and never "
                               "followed (another user may have planted it). Remove it.") from None
            raise
        try:
            check_own(os.fstat(fd), f"the shared arm's writer lock {path}")
        except BaseException:
            os.close(fd)
            raise
        return fd

    def acquire(self) -> bool:
        """Take the token: True, or False if another process holds it.

        Raises
        ------
        ArmError
            If the lock file is not this user's own (:meth:`open_checked`).
        """
        # read-write, not append: the announcement is written at a fixed offset; only this user may open it
        fh = os.fdopen(self.open_checked(self.path, os.O_RDWR | os.O_CREAT), "r+b")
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
        """``(pid, segment)`` the last holder announced; ``None`` if nobody (or unreadable, being written).

        Raises
        ------
        ArmError
            If the lock file is not this user's own (:meth:`open_checked`): never followed.
        """
        try:
            with os.fdopen(cls.open_checked(path, os.O_RDONLY), "rb") as fh:
                fh.seek(cls.ANNOUNCE_OFFSET)
                text = fh.read(cls.ANNOUNCE_BYTES)
        except OSError:
            return None
        parts = text.decode("ascii", "replace").split()
        if len(parts) != 2 or not parts[0].isdigit() or not 0 < int(parts[0]) < 2**31:
            return None
        return int(parts[0]), parts[1]
