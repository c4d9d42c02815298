"""One arm, several programs on one computer: live state in shared memory.

Only one process can open a serial port. :class:`SharedArmHost` is that
process: it owns the arm (a :class:`~umirobot_edu.arms.serial.driver.SerialArm`, the
emulated board or a simulated arm), publishes every reading in a block of
``multiprocessing.shared_memory``, and forwards the one writer's targets. Any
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

How it works: the owner writes the state into its segment, which every
other process maps read-only; the writer posts its targets in a segment of
its own (:mod:`umirobot_edu.arms.shared.writer`), created fresh each time it
takes the token and announced in the token's file. Both are written under a
sequence counter (a "seqlock": odd while a write is in progress, readers
retry on a change), so nobody sees half a reading or half a target. The owner
checks every target again (six integer degrees within +/- 90) before the arm
gets it.

Robustness: segment names include the user (:func:`segment_name`), so two
users' shares never meet; they start with a magic number and a layout
version, checked before use, and a segment that is not a umirobot-edu share
is never destroyed. A reader's stray write cannot move the arm (its mapping
is read-only and the targets are not in it). A writer killed at any point of
an update leaves at most a torn target behind an odd counter in its own
segment; the owner never takes it and follows the next writer's fresh
segment, so later writers are never frozen out. Garbage in any field gives
:class:`~umirobot_edu.arms.base.ArmError`.

**No protection between processes of the same user.** Shared memory and the
token's file belong to the user who started them: another program of that
user can open them for writing, take the token or post any target. The
checks above guard against mistakes and crashes, not against code of your
own account; other users cannot open them (each user's names differ, and the
files are the user's).
"""
from __future__ import annotations

import math
import os
import threading
import time
from multiprocessing import shared_memory

import numpy as np

from umirobot_edu.arms.base import N_JOINTS, Arm, ArmDisconnected, ArmError, ArmState
from umirobot_edu.arms.shared.segment import (
    DIGITAL,
    ERROR_BYTES,
    ERROR_OFFSET,
    ERROR_SEQ,
    GRIPPER,
    HEARTBEAT,
    HOST_ALIVE,
    HOST_PID,
    LAYOUT,
    LAYOUT_VERSION,
    MAGIC,
    MAGIC_NUMBER,
    N_SLOTS,
    OWNED_HERE,
    POTS,
    SEGMENT_BYTES,
    SERVO_DEG,
    STALE_AFTER_S,
    STATE_CHECK,
    STATE_PAYLOAD,
    STATE_SEQ,
    STATE_TIME,
    TARGETS_APPLIED,
    WRITER_PID,
    Q,
    ReadOnlySegment,
    WriterLock,
    destroy_own,
    is_umirobot_share,
    lock_path,
    payload_check,
    pid_alive,
    segment_name,
    slots,
    unlink_segment,
)
from umirobot_edu.arms.shared.writer import TargetInbox, TargetOutbox
from umirobot_edu.maths.description import JOINT_LIMIT_RAD

__all__ = ["SharedArmHost", "SharedArm", "DEFAULT_NAME", "STALE_AFTER_S", "segment_name", "lock_path"]

DEFAULT_NAME = "umirobot-arm"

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
        firmware sends ~84 status lines a second, the original ~75).
    close_arm : bool
        Close ``arm`` too when the host is closed.
    """

    def __init__(self, arm: Arm, name: str = DEFAULT_NAME, rate_hz: float = 200.0, close_arm: bool = False) -> None:
        if not isinstance(arm, Arm):
            raise TypeError(f"SharedArmHost shares an Arm (from connect(...)), got {type(arm).__name__}")
        if not (math.isfinite(rate_hz) and 0 < rate_hz <= 2000):
            raise ValueError(f"rate_hz must be in (0, 2000], got {rate_hz}")
        self.arm, self.name, self.rate_hz, self.close_arm = arm, str(name), float(rate_hz), close_arm
        self.segment = segment_name(self.name)
        self._shm = None
        lock_file = lock_path(self.name)  # ArmError for a directory that is not ours alone
        WriterLock.holder(lock_file)  # ArmError at once for a lock that is a link or not ours
        self._shm = self._create(self.name, self.segment)
        self._v = slots(self._shm)
        self._v[:] = 0.0
        self._v[MAGIC], self._v[LAYOUT], self._v[HOST_PID] = MAGIC_NUMBER, LAYOUT_VERSION, os.getpid()
        self._v[HEARTBEAT], self._v[HOST_ALIVE] = time.monotonic(), 1.0
        self._inbox = TargetInbox(self.name, lock_file)
        self._error_text = ""
        self.error: str | None = None
        self._publish(arm.read())
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=f"SharedArmHost {self.name}", daemon=True)
        self._thread.start()

    @staticmethod
    def _create(name: str, segment: str) -> shared_memory.SharedMemory:
        for _ in range(2):  # a second time only if someone re-created the name between our unlink and create
            try:  # O_CREAT | O_EXCL: a segment created here is ours by construction
                shm = shared_memory.SharedMemory(name=segment, create=True, size=SEGMENT_BYTES)
            except FileExistsError:
                SharedArmHost._remove_stale(name, segment)
                continue
            OWNED_HERE.add(segment)
            return shm
        raise ArmError(f"the shared memory {segment!r} (share {name!r}) keeps being re-created by another "
                       "process as soon as it is removed; choose another name")

    @staticmethod
    def _remove_stale(name: str, segment: str) -> None:
        """Unlink a segment of our own kind left behind by a crashed owner; refuse anything else (ArmError)."""
        try:
            # read-only and checked before mapping: another user's segment is refused here, naming it
            old = ReadOnlySegment(segment, N_SLOTS)
        except FileNotFoundError:
            return  # gone meanwhile
        try:
            if not is_umirobot_share(old):
                raise ArmError(
                    f"the shared memory {segment!r} (share {name!r}) exists but is not a umirobot-edu shared arm "
                    "of this version; it is left alone. Choose another name, or remove it if you know whose it is")
            v = old.slots
            pid = int(v[HOST_PID]) if math.isfinite(v[HOST_PID]) else 0
            beat = float(v[HEARTBEAT])
            alive = bool(v[HOST_ALIVE]) and pid_alive(pid) and time.monotonic() - beat < STALE_AFTER_S
            del v
        finally:
            old.close()
        if alive:
            raise ArmError(
                f"a shared arm named {name!r} is already served by process {pid}; attach to it with "
                f"SharedArm.attach({name!r}) or choose another name")
        unlink_segment(segment)  # ours (checked above), left behind by an owner that crashed: replace it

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
        v[STATE_CHECK] = payload_check(v[STATE_SEQ] + 1, v[STATE_PAYLOAD])  # readers' test of a whole copy
        v[STATE_SEQ] += 1  # even: consistent

    def _set_error(self, text: str) -> None:
        if text == self._error_text:
            return
        self._error_text = text
        data = text.encode("utf-8")[:ERROR_BYTES]
        self._shm.buf[ERROR_OFFSET:ERROR_OFFSET + ERROR_BYTES] = data.ljust(ERROR_BYTES, b"\0")
        self._v[ERROR_SEQ] += 1

    def _loop(self) -> None:
        period = 1.0 / self.rate_hz
        while not self._stop.wait(period):
            try:
                deg = self._inbox.take()
                self._v[WRITER_PID] = self._inbox.writer_pid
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
        """The process whose targets the owner follows, if any."""
        return self._inbox.writer_pid or None

    def close(self) -> None:
        """Stop sharing (readers then get ArmDisconnected); the arm keeps its last target."""
        if self._shm is None:
            return
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self._v[HOST_ALIVE] = 0.0
        self._inbox.close()
        del self._v
        shm, self._shm = self._shm, None
        destroy_own(shm, self.segment)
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
        self.segment = segment_name(self.name)
        self._writer = WriterLock(lock_path(self.name))  # first: ArmError for a directory that is not ours alone
        try:
            self._shm = ReadOnlySegment(self.segment, N_SLOTS)  # a stray write here raises, never moves the arm
        except FileNotFoundError:
            raise ArmError(
                f"no shared arm named {self.name!r} on this computer; start one in the process that owns the "
                f"arm with SharedArmHost(connect(...), name={self.name!r})"
            ) from None
        if not is_umirobot_share(self._shm):
            self._shm.close()
            raise ArmError(f"shared memory {self.segment!r} is not a umirobot-edu shared arm (or another version)")
        self._v = self._shm.slots
        self._outbox: TargetOutbox | None = None

    @classmethod
    def attach(cls, name: str = DEFAULT_NAME, stale_after_s: float = STALE_AFTER_S) -> "SharedArm":
        """Attach to the shared arm ``name`` (served by a :class:`SharedArmHost` on this computer)."""
        return cls(name, stale_after_s)

    # -- reading -------------------------------------------------------------------
    def _garbage(self, field: str, value) -> ArmError:
        return ArmError(f"shared arm {self.name!r} holds garbage in {field}: {value!r}; it is not (or no longer) "
                        "written by a umirobot-edu SharedArmHost of this version")

    def _check_host(self) -> None:
        v = self._v
        if float(v[MAGIC]) != MAGIC_NUMBER or float(v[LAYOUT]) != LAYOUT_VERSION:
            raise self._garbage("its magic number and version", (float(v[MAGIC]), float(v[LAYOUT])))
        for slot, field in ((HOST_PID, "the owner's process id"), (HOST_ALIVE, "the owner's alive flag"),
                            (ERROR_SEQ, "the error counter"), (WRITER_PID, "the writer's process id")):
            x = float(v[slot])
            if not (math.isfinite(x) and x >= 0 and x == int(x)):
                raise self._garbage(field, x)
        if not math.isfinite(float(v[HEARTBEAT])):
            raise self._garbage("the heartbeat", float(v[HEARTBEAT]))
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
            text = self._shm.bytes_at(ERROR_OFFSET, ERROR_BYTES).rstrip(b"\0").decode("utf-8", "replace")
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
                # the sequence number says no update overlapped the copy (on x86); the checksum says the copy
                # is one update's on any CPU, whatever order another core's stores became visible in
                if float(v[STATE_SEQ]) == s1 and snap[STATE_SEQ] == s1 \
                        and snap[STATE_CHECK] == payload_check(s1, snap[STATE_PAYLOAD]):
                    self._check_state(snap)
                    return ArmState(
                        q=snap[Q].copy(), gripper=float(snap[GRIPPER]), potentiometers=snap[POTS].copy(),
                        digital_inputs=snap[DIGITAL].astype(int), time=float(snap[STATE_TIME]),
                        servo_degrees=snap[SERVO_DEG].astype(int),
                    )
            if time.monotonic() > deadline:
                self._check_host()  # raises ArmDisconnected for a dead or stalled owner
                raise ArmError(f"could not read a consistent state from shared arm {self.name!r}")
            time.sleep(0.001)

    def _check_state(self, snap: np.ndarray) -> None:
        """Every field of a consistent snapshot within what an arm can report, else ArmError."""
        deg, digital, pots = snap[SERVO_DEG], snap[DIGITAL], snap[POTS]
        angles = np.append(snap[Q], snap[GRIPPER])
        checks = (
            ("the servo degrees", deg, np.all(np.isfinite(deg)) and np.all(deg == np.rint(deg))
             and np.all(np.abs(deg) <= 90)),
            ("the joint angles", angles, np.all(np.isfinite(angles)) and np.all(np.abs(angles) <= JOINT_LIMIT_RAD + 1e-6)),
            ("the potentiometers", pots, np.all(np.isfinite(pots)) and np.all((pots >= 0) & (pots <= 5.0 + 1e-9))),
            ("the digital inputs", digital, np.all((digital == 0) | (digital == 1))),
            ("the time", snap[STATE_TIME], math.isfinite(float(snap[STATE_TIME]))),
        )
        for field, values, ok in checks:
            if not ok:
                raise self._garbage(field, np.asarray(values).tolist())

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
            holder = WriterLock.holder(self._writer.path)
            who = f"process {holder[0]}" if holder else "another process"
            raise ArmError(
                f"shared arm {self.name!r} already has a writer ({who}); only one process at a time may send "
                "targets. Close that SharedArm or call release_writer() there. This one can still read()."
            )
        try:  # a fresh segment of our own: whatever a killed writer left behind is not followed again
            self._outbox = TargetOutbox(self.name, self._writer)
        except BaseException:
            self._writer.release()
            raise

    def release_writer(self) -> None:
        """Stop being the writer (the arm keeps the last target); another process may then write."""
        if self._writer.held:
            try:
                self._writer.announce(0, "")
                if self._outbox is not None:
                    self._outbox.close()
            finally:
                self._outbox = None
                self._writer.release()

    def _send_degrees(self, degrees: np.ndarray) -> None:
        self._check_host()
        self.acquire_writer()
        self._outbox.post(degrees)

    def _close(self) -> None:
        try:
            self.release_writer()
        finally:
            del self._v
            self._shm.close()

    def __repr__(self) -> str:
        role = "writer" if self.is_writer else "reader"
        return f"SharedArm({self.name!r}, {role}, {'closed' if self.closed else 'attached'})"
