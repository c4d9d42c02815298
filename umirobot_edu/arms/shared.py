"""One arm, several programs on one computer: live state in shared memory.

Only one process can open a serial port. :class:`SharedArmHost` is that
process: it owns the arm (a :class:`~umirobot_edu.arms.serial_arm.SerialArm`, the
emulated board or a simulated arm), publishes every reading in a block of
``multiprocessing.shared_memory``, and forwards targets written there. Any
other program on the same computer (a second notebook, a plotting
dashboard) calls :meth:`SharedArm.attach`, gets an ordinary
:class:`~umirobot_edu.arms.base.Arm`, and reads the live state with ``read()``::

    # notebook 1: owns the port
    host = SharedArmHost(connect("/dev/ttyACM0"), name="umirobot-arm")

    # notebook 2, dashboard, ...
    arm = SharedArm.attach("umirobot-arm")
    arm.read().q
    arm.set_targets(q, gripper)     # only the one writer may do this

**One writer at a time.** Any number of processes may read. The first one
that calls ``set_targets`` becomes *the writer* and stays so until it calls
:meth:`SharedArm.release_writer`, closes its ``SharedArm``, or exits (even by
crashing: the ownership token is an operating-system file lock, released by
the kernel). Another process's ``set_targets`` is refused with an
:class:`~umirobot_edu.arms.base.ArmError` naming the writer's process id. Two
programs can therefore never fight over the arm, and the arm never receives
a mix of two students' targets. The owner process itself does not write; if
its own code wants to command the arm it attaches like everyone else.

``read()`` raises :class:`~umirobot_edu.arms.base.ArmDisconnected` when the owner
closed the share, stopped updating it (crashed, killed) or lost its arm.

How it works: the state and the target are each written under a sequence
counter (a "seqlock": odd while a write is in progress, readers retry on a
change), so a reader never sees half a reading. The owner checks every
target again (six integer degrees within +/- 90) before the arm gets it.
"""
from __future__ import annotations

import math
import os
import tempfile
import threading
import time
from multiprocessing import shared_memory
from pathlib import Path

import numpy as np

from .base import N_DIGITAL_INPUTS, N_JOINTS, N_POTENTIOMETERS, N_SERVOS, Arm, ArmDisconnected, ArmError, ArmState

__all__ = ["SharedArmHost", "SharedArm", "DEFAULT_NAME"]

DEFAULT_NAME = "umirobot-arm"
#: A share whose owner has not updated it for this long is considered dead.
STALE_AFTER_S = 2.0
_MAGIC = 0x554D4931  # "UMI1"
_LAYOUT = 1
_SIZE = 1024
_ERROR_OFFSET = 512  # bytes: the owner's error message, UTF-8, NUL-padded
_ERROR_BYTES = 256

# float64 slots
MAGIC, LAYOUT, STATE_SEQ, HOST_PID, HOST_ALIVE, HEARTBEAT, WRITER_PID, TARGET_SEQ = range(8)
TARGET = slice(8, 8 + N_SERVOS)
_s = 8 + N_SERVOS
Q = slice(_s, _s + N_JOINTS)
GRIPPER = _s + N_JOINTS
POTS = slice(GRIPPER + 1, GRIPPER + 1 + N_POTENTIOMETERS)
DIGITAL = slice(POTS.stop, POTS.stop + N_DIGITAL_INPUTS)
STATE_TIME = DIGITAL.stop
SERVO_DEG = slice(STATE_TIME + 1, STATE_TIME + 1 + N_SERVOS)
TARGETS_APPLIED = SERVO_DEG.stop
ERROR_SEQ = TARGETS_APPLIED + 1
_N_SLOTS = ERROR_SEQ + 1
assert _N_SLOTS * 8 <= _ERROR_OFFSET

_OWNED_HERE: set[str] = set()  # names this process created (no resource-tracker juggling for them)


def _open_existing(name: str) -> shared_memory.SharedMemory:
    """Attach without letting this process's resource tracker delete the block at exit."""
    try:
        return shared_memory.SharedMemory(name=name, track=False)  # Python >= 3.13
    except TypeError:
        shm = shared_memory.SharedMemory(name=name)
        if name not in _OWNED_HERE and os.name == "posix":
            from multiprocessing import resource_tracker

            resource_tracker.unregister(shm._name, "shared_memory")  # noqa: SLF001 - the documented workaround
        return shm


def _slots(shm: shared_memory.SharedMemory) -> np.ndarray:
    return np.ndarray((_N_SLOTS,), dtype=np.float64, buffer=shm.buf)


def _pid_alive(pid: int) -> bool:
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


def _lock_path(name: str) -> Path:
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
    return Path(tempfile.gettempdir()) / f"umirobot-shared-{safe}.writer.lock"


class _WriterLock:
    """An exclusive, non-blocking OS file lock: released by the kernel if the holder dies."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fh = None

    def acquire(self) -> bool:
        fh = open(self.path, "a+b")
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


class SharedArmHost:
    """Own an arm and share it: publish its state, forward the writer's targets.

    Parameters
    ----------
    arm : Arm
        The arm this process owns (its serial port, or a simulation).
    name : str
        The share's name; other processes attach with it.
    rate_hz : float
        How often the state is published and targets are looked for (the
        firmware sends ~90 status lines a second).
    close_arm : bool
        Close ``arm`` too when the host is closed.
    """

    def __init__(self, arm: Arm, name: str = DEFAULT_NAME, rate_hz: float = 200.0, close_arm: bool = False) -> None:
        if not isinstance(arm, Arm):
            raise TypeError(f"SharedArmHost shares an Arm (from connect(...)), got {type(arm).__name__}")
        if not (math.isfinite(rate_hz) and 0 < rate_hz <= 2000):
            raise ValueError(f"rate_hz must be in (0, 2000], got {rate_hz}")
        self.arm, self.name, self.rate_hz, self.close_arm = arm, str(name), float(rate_hz), close_arm
        self._shm = self._create(self.name)
        self._v = _slots(self._shm)
        self._v[:] = 0.0
        self._v[MAGIC], self._v[LAYOUT], self._v[HOST_PID] = _MAGIC, _LAYOUT, os.getpid()
        self._v[HEARTBEAT], self._v[HOST_ALIVE] = time.monotonic(), 1.0
        self._applied_seq = 0.0
        self._error_text = ""
        self.error: str | None = None
        self._publish(arm.read())
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=f"SharedArmHost {self.name}", daemon=True)
        self._thread.start()

    @staticmethod
    def _create(name: str) -> shared_memory.SharedMemory:
        try:
            shm = shared_memory.SharedMemory(name=name, create=True, size=_SIZE)
        except FileExistsError:
            old = _open_existing(name)
            v = _slots(old)
            pid = int(v[HOST_PID]) if old.size >= _N_SLOTS * 8 else 0
            alive = bool(v[HOST_ALIVE]) and _pid_alive(pid) and time.monotonic() - float(v[HEARTBEAT]) < STALE_AFTER_S
            del v
            if alive:
                old.close()
                raise ArmError(
                    f"a shared arm named {name!r} is already served by process {pid}; attach to it with "
                    f"SharedArm.attach({name!r}) or choose another name"
                ) from None
            old.close()
            try:  # left behind by an owner that crashed: replace it
                stale = shared_memory.SharedMemory(name=name)
                stale.unlink()
                stale.close()
            except FileNotFoundError:
                pass
            shm = shared_memory.SharedMemory(name=name, create=True, size=_SIZE)
        _OWNED_HERE.add(name)
        return shm

    # -- the owner's loop ------------------------------------------------------------
    def _publish(self, state: ArmState) -> None:
        v = self._v
        v[STATE_SEQ] += 1  # odd: writing
        v[Q] = state.q
        v[GRIPPER] = state.gripper
        v[POTS] = state.potentiometers
        v[DIGITAL] = state.digital_inputs
        v[STATE_TIME] = state.time
        deg = state.servo_degrees if state.servo_degrees is not None else np.rint(
            np.rad2deg(np.append(state.q, state.gripper)))
        v[SERVO_DEG] = deg
        v[STATE_SEQ] += 1  # even: consistent

    def _set_error(self, text: str) -> None:
        if text == self._error_text:
            return
        self._error_text = text
        data = text.encode("utf-8")[:_ERROR_BYTES]
        self._shm.buf[_ERROR_OFFSET:_ERROR_OFFSET + _ERROR_BYTES] = data.ljust(_ERROR_BYTES, b"\0")
        self._v[ERROR_SEQ] += 1

    def _take_target(self) -> np.ndarray | None:
        v = self._v
        for _ in range(100):
            s1 = float(v[TARGET_SEQ])
            if s1 % 2:
                continue
            deg = v[TARGET].copy()
            if float(v[TARGET_SEQ]) == s1:
                if s1 == self._applied_seq:
                    return None
                self._applied_seq = s1
                return deg
        return None

    def _loop(self) -> None:
        period = 1.0 / self.rate_hz
        while not self._stop.wait(period):
            try:
                deg = self._take_target()
                if deg is not None:
                    if not (np.all(np.isfinite(deg)) and np.all(deg == np.rint(deg)) and np.all(np.abs(deg) <= 90)):
                        raise ArmError(f"refused a target from the writer that is not six integer degrees "
                                       f"within +/-90: {deg.tolist()}")
                    rad = np.deg2rad(deg)
                    self.arm.set_targets(rad[:N_JOINTS], float(rad[N_JOINTS]))
                    self._v[TARGETS_APPLIED] += 1
                self._publish(self.arm.read())
                self._set_error("")
                self.error = None
            except Exception as exc:  # kept in the share, so every reader sees why
                self.error = f"{type(exc).__name__}: {exc}"
                self._set_error(self.error)
            self._v[HEARTBEAT] = time.monotonic()

    @property
    def targets_applied(self) -> int:
        """Targets from the writer sent to the arm so far."""
        return int(self._v[TARGETS_APPLIED])

    @property
    def writer_pid(self) -> int | None:
        pid = int(self._v[WRITER_PID])
        return pid or None

    def close(self) -> None:
        """Stop sharing (readers then get ArmDisconnected); the arm keeps its last target."""
        if self._shm is None:
            return
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self._v[HOST_ALIVE] = 0.0
        del self._v
        shm, self._shm = self._shm, None
        shm.close()
        try:
            shm.unlink()
        except FileNotFoundError:
            pass
        _OWNED_HERE.discard(self.name)
        if self.close_arm:
            self.arm.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        return f"SharedArmHost({self.name!r}, {'closed' if self._shm is None else 'serving'})"


class SharedArm(Arm):
    """An arm owned by another process, reached through its share (see the module docstring).

    Create it with :meth:`attach`. ``read()`` gives the owner's latest reading;
    ``set_targets`` works only in the one writer process (the first to call
    it); others get :class:`~umirobot_edu.arms.base.ArmError`.
    """

    def __init__(self, name: str = DEFAULT_NAME, stale_after_s: float = STALE_AFTER_S) -> None:
        super().__init__()
        self.name = str(name)
        self.stale_after_s = float(stale_after_s)
        try:
            self._shm = _open_existing(self.name)
        except FileNotFoundError:
            raise ArmError(
                f"no shared arm named {self.name!r} on this computer; start one in the process that owns the "
                f"arm with SharedArmHost(connect(...), name={self.name!r})"
            ) from None
        self._v = _slots(self._shm)
        if int(self._v[MAGIC]) != _MAGIC or int(self._v[LAYOUT]) != _LAYOUT:
            self._shm.close()
            raise ArmError(f"shared memory {self.name!r} is not a umirobot-edu shared arm (or another version)")
        self._writer = _WriterLock(_lock_path(self.name))

    @classmethod
    def attach(cls, name: str = DEFAULT_NAME, stale_after_s: float = STALE_AFTER_S) -> "SharedArm":
        """Attach to the shared arm ``name`` (served by a :class:`SharedArmHost` on this computer)."""
        return cls(name, stale_after_s)

    # -- reading -------------------------------------------------------------------
    def _check_host(self) -> None:
        v = self._v
        pid = int(v[HOST_PID])
        if not v[HOST_ALIVE]:
            raise ArmDisconnected(f"the owner of shared arm {self.name!r} (process {pid}) closed it")
        age = time.monotonic() - float(v[HEARTBEAT])
        if age > self.stale_after_s:
            raise ArmDisconnected(
                f"the owner of shared arm {self.name!r} (process {pid}) has not updated it for {age:.1f} s: "
                "it stopped or crashed"
            )
        if int(v[ERROR_SEQ]):
            text = bytes(self._shm.buf[_ERROR_OFFSET:_ERROR_OFFSET + _ERROR_BYTES]).rstrip(b"\0").decode("utf-8", "replace")
            if text:
                raise ArmDisconnected(f"the owner of shared arm {self.name!r} reports: {text}")

    def read(self) -> ArmState:
        """The owner's latest reading.

        Raises
        ------
        ArmDisconnected
            If the owner closed the share, stopped updating it, or reports an error.
        """
        self._check_open()
        self._check_host()
        v = self._v
        # an odd sequence number means the owner is mid-update; one killed mid-update leaves
        # it odd for good, so keep trying only until the share would count as stale
        deadline = time.monotonic() + self.stale_after_s
        while True:
            for _ in range(1000):
                s1 = float(v[STATE_SEQ])
                if s1 % 2:
                    continue
                snap = v.copy()
                if float(v[STATE_SEQ]) == s1:
                    return ArmState(
                        q=snap[Q].copy(), gripper=float(snap[GRIPPER]), potentiometers=snap[POTS].copy(),
                        digital_inputs=snap[DIGITAL].astype(int), time=float(snap[STATE_TIME]),
                        servo_degrees=snap[SERVO_DEG].astype(int),
                    )
            if time.monotonic() > deadline:
                self._check_host()  # raises ArmDisconnected for a dead or stalled owner
                raise ArmError(f"could not read a consistent state from shared arm {self.name!r}")
            time.sleep(0.001)

    # -- writing -------------------------------------------------------------------
    @property
    def is_writer(self) -> bool:
        return self._writer.held

    def acquire_writer(self) -> None:
        """Become the one writer now (``set_targets`` does this on first use).

        Raises
        ------
        ArmError
            If another process is the writer.
        """
        self._check_open()
        if self._writer.held:
            return
        if not self._writer.acquire():
            pid = int(self._v[WRITER_PID])
            who = f"process {pid}" if pid else "another process"
            raise ArmError(
                f"shared arm {self.name!r} already has a writer ({who}); only one process at a time may send "
                "targets. Close that SharedArm or call release_writer() there. This one can still read()."
            )
        self._v[WRITER_PID] = os.getpid()

    def release_writer(self) -> None:
        """Stop being the writer (the arm keeps the last target); another process may then write."""
        if self._writer.held:
            if int(self._v[WRITER_PID]) == os.getpid():
                self._v[WRITER_PID] = 0
            self._writer.release()

    def _send_degrees(self, degrees: np.ndarray) -> None:
        self._check_host()
        self.acquire_writer()
        v = self._v
        v[TARGET_SEQ] += 1  # odd: writing
        v[TARGET] = np.asarray(degrees, dtype=float).reshape(N_SERVOS)
        v[TARGET_SEQ] += 1  # even: the owner may take it

    def _close(self) -> None:
        try:
            self.release_writer()
        finally:
            del self._v
            self._shm.close()

    def __repr__(self) -> str:
        role = "writer" if self.is_writer else "reader"
        return f"SharedArm({self.name!r}, {role}, {'closed' if self.closed else 'attached'})"
