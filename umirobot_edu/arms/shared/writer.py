"""The writer's targets: a segment of the writer's own, which only the owner reads.

The writer (the one :class:`~umirobot_edu.arms.shared.host.SharedArm` holding the
writer token) creates a fresh :class:`TargetOutbox` each time it takes the
token, announces its name in the token's file, and posts every target there
under a sequence counter (odd while it writes). The owner's
:class:`TargetInbox` follows the announcement, maps the announced segment
read-only, checks its magic number and version, and takes a target only when
the counter is even and unchanged across the copy.

So a reader cannot move the arm by writing into the owner's segment (it maps
that read-only, and targets are not there), and a writer killed at any point
of an update never freezes the next one: its torn target stays behind an odd
counter in its own segment, which the owner stops following as soon as the
next writer announces a new segment whose counter starts at zero.
"""
from __future__ import annotations

import hashlib
import math
import os
import secrets
import time
from multiprocessing import shared_memory

import numpy as np

from umirobot_edu.arms.base import N_SERVOS, ArmError
from umirobot_edu.arms.shared.segment import (
    OWNED_HERE,
    ReadOnlySegment,
    WriterLock,
    destroy_own,
    payload_check,
    user_name,
)

__all__ = ["TargetOutbox", "TargetInbox", "writer_segment_name", "W_MAGIC_NUMBER", "W_LAYOUT_VERSION", "W_BYTES",
           "W_MAGIC", "W_LAYOUT", "W_PID", "W_SEQ", "W_TARGET", "W_CHECK", "W_SLOTS"]

W_MAGIC_NUMBER = 0x554D4957  # "UMIW"
W_LAYOUT_VERSION = 2  # 2: the target's checksum (segment.payload_check)
W_BYTES = 128
W_MAGIC, W_LAYOUT, W_PID, W_SEQ = range(4)
W_TARGET = slice(4, 4 + N_SERVOS)
W_CHECK = W_TARGET.stop
W_SLOTS = W_CHECK + 1
#: How often the owner looks at the token file for a new writer.
FOLLOW_PERIOD_S = 0.02


def writer_segment_name(name: str, nonce: str) -> str:
    """``umw-`` and a hash of the user, the share and this writer's nonce (30 characters: macOS allows 31)."""
    return "umw-" + hashlib.sha256(f"{user_name()}\0{name}\0{nonce}".encode()).hexdigest()[:26]


class TargetOutbox:
    """The writer's side: its own segment, created fresh when it takes the writer token.

    Parameters
    ----------
    name : str
        The share's name.
    lock : WriterLock
        The writer token, already held; the outbox is announced in its file.
    """

    def __init__(self, name: str, lock: WriterLock) -> None:
        if not lock.held:
            raise RuntimeError("a TargetOutbox needs the writer token")
        self.segment = writer_segment_name(name, secrets.token_hex(8))
        self._shm = shared_memory.SharedMemory(name=self.segment, create=True, size=W_BYTES)
        OWNED_HERE.add(self.segment)
        self._w = np.ndarray((W_SLOTS,), dtype=np.float64, buffer=self._shm.buf)
        self._w[:] = 0.0
        self._w[W_MAGIC], self._w[W_LAYOUT], self._w[W_PID] = W_MAGIC_NUMBER, W_LAYOUT_VERSION, os.getpid()
        lock.announce(os.getpid(), self.segment)

    def post(self, degrees: np.ndarray) -> None:
        """Publish six integer degrees (checked by the caller and again by the owner)."""
        w = self._w
        w[W_SEQ] += 1  # odd: writing
        w[W_TARGET] = np.asarray(degrees, dtype=float).reshape(N_SERVOS)
        w[W_CHECK] = payload_check(w[W_SEQ] + 1, w[W_TARGET])  # so a torn copy is refused on any CPU
        w[W_SEQ] += 1  # even: the owner may take it

    def close(self) -> None:
        if self._shm is None:
            return
        del self._w
        shm, self._shm = self._shm, None
        destroy_own(shm, self.segment)


class TargetInbox:
    """The owner's side: follow the announced writer and take its complete, new targets.

    Parameters
    ----------
    name : str
        The share's name (for messages).
    lock_file : pathlib.Path
        The writer token's file, where writers announce their segment.
    """

    def __init__(self, name: str, lock_file) -> None:
        self.name, self.lock_file = name, lock_file
        self._holder: tuple[int, str] | None = None
        self._segment: ReadOnlySegment | None = None
        self._taken_seq = 0.0
        self._next_look = 0.0

    @property
    def writer_pid(self) -> int:
        """The writer followed now (0: none)."""
        return self._holder[0] if self._holder and self._segment is not None else 0

    def _follow(self) -> None:
        now = time.monotonic()
        if now < self._next_look:
            return
        self._next_look = now + FOLLOW_PERIOD_S
        holder = WriterLock.holder(self.lock_file)
        if holder == self._holder and (holder is None or self._segment is not None):
            return
        self._drop()
        self._holder = holder
        if holder is None or not holder[1].startswith("umw-"):
            return
        try:
            segment = ReadOnlySegment(holder[1], W_SLOTS)  # another user's segment: ArmError, never mapped
        except ArmError as exc:
            raise ArmError(f"the writer of shared arm {self.name!r} announced a segment that is refused: {exc}") \
                from None
        except (FileNotFoundError, OSError, ValueError):
            return  # not created yet, or already gone: look again soon
        w = segment.slots
        if not (segment.size >= W_BYTES and w.size == W_SLOTS and float(w[W_MAGIC]) == W_MAGIC_NUMBER
                and float(w[W_LAYOUT]) == W_LAYOUT_VERSION and float(w[W_PID]) == holder[0]):
            segment.close()  # not a writer's segment of this version: never used, never touched
            raise ArmError(f"the writer of shared arm {self.name!r} announced segment {holder[1]!r}, which is "
                           "not a umirobot-edu writer segment of this version (or names another process)")
        del w
        self._segment, self._taken_seq = segment, 0.0

    def _drop(self) -> None:
        if self._segment is not None:
            self._segment.close()
        self._segment, self._holder = None, None

    def take(self) -> np.ndarray | None:
        """The writer's newest complete target (six floats, to be checked), or ``None`` if nothing new."""
        self._follow()
        if self._segment is None:
            return None
        w = self._segment.slots
        for _ in range(100):
            s1 = float(w[W_SEQ])
            if not (math.isfinite(s1) and s1 >= 0 and s1 == int(s1)):
                raise ArmError(f"the writer of shared arm {self.name!r} holds garbage in its target counter: {s1!r}")
            if s1 % 2:
                continue  # mid-update (or killed mid-update: the torn target is never taken)
            if s1 == self._taken_seq:
                return None  # nothing new since the last target taken
            copy = w.copy()
            deg = copy[W_TARGET]
            if float(w[W_SEQ]) == s1 and copy[W_SEQ] == s1 and copy[W_CHECK] == payload_check(s1, deg):
                self._taken_seq = s1
                return deg
        return None

    def close(self) -> None:
        self._drop()
