"""The serial driver against the ORIGINAL firmware's model: pacing, desync repair (issue 16 items 1-3).

The board is ``fake_board.PtyBoard`` running the library's model of the
original UMIRobot firmware (``ORIGINAL_FIRMWARE``: 64-byte receive buffer,
``parseInt`` with its 1 s timeout per number; ``docs/robot-facts.md#original-firmware-quirks``).
The host is held up from inside its reader thread (the ``on_status`` callback
sleeps), stray bytes are put into the board's receive buffer as if another
program wrote them, and every wait is on a condition with a generous deadline:
nothing asserts a duration: the gaps between writes are the instants the
driver records for them (its own pacing rule), never the machine's timing.
"""
from __future__ import annotations

import dataclasses
import math
import threading
import time
import warnings

import numpy as np
import pytest
from fake_board import PtyBoard
from waiting import wait_until

from umirobot_edu.arms.firmware.model import ORIGINAL_FIRMWARE
from umirobot_edu.arms.serial.driver import SerialArm
from umirobot_edu.arms.serial.link import ArmWarning, LinkSupervisor
from umirobot_edu.arms.serial.pacing import MIN_WRITE_INTERVAL_S, RESYNC_PAUSE_S, CommandPacer, FollowMonitor

DEADLINE_S = 60.0


@pytest.fixture
def original_board():
    board = PtyBoard(behaviour=ORIGINAL_FIRMWARE)
    yield board
    board.close()


@pytest.fixture
def slow_original_board():
    """The original firmware's parser at 40 loops a second (its timeouts still 1 s).

    On a busy test machine a 75 Hz fake board's lines bunch, the driver skips
    the answer to a line that came too soon, and an out-of-step parse then
    runs dry and realigns by itself after a stall; at 40 Hz every line is
    answered, so the desync lasts until the driver repairs it.
    """
    board = PtyBoard(behaviour=dataclasses.replace(ORIGINAL_FIRMWARE, rate_hz=40.0))
    yield board
    board.close()


def record_writes(arm: SerialArm) -> list[float]:
    """The instants the driver records for its writes (``link.wrote``, taken after each write returns).

    The pacing rule holds for these exactly: the driver writes at a line's
    arrival only when that is at least ``MIN_WRITE_INTERVAL_S`` after the
    previous write's recorded instant, and records the new write after it
    returns. Comparing them is a count of the rule, not a timing of the
    machine (the syscalls' own times vary with the load by design).
    """
    times: list[float] = []
    link = arm._link
    wrote = link.wrote

    def recorded(at):
        times.append(at)
        return wrote(at)

    link.wrote = recorded
    return times


def drive_sine(arm: SerialArm, seconds: float, amplitude_deg: float = 30.0) -> None:
    """A 50 Hz stream of targets, a sine on every joint (as a student's control loop would send)."""
    start = time.monotonic()
    while (t := time.monotonic() - start) < seconds:
        q = np.deg2rad(amplitude_deg * math.sin(2 * math.pi * 0.5 * t)) * np.array([1, -1, 0.5, 1, -0.5])
        arm.set_targets(q, gripper=0.0)
        time.sleep(0.02)


def on_target(board: PtyBoard, degrees) -> bool:
    return board.q == list(degrees)


# -- the pure logic ------------------------------------------------------------------------------
def test_the_pacer_answers_a_backlog_once():
    pacer = CommandPacer()
    arrivals = [0.0, 0.0119, 0.0238] + [0.3 + 1e-4 * k for k in range(25)] + [0.3155, 0.3274]
    written = []
    for t in arrivals:
        if pacer.may_write(t):
            pacer.wrote(t)
            written.append(t)
    assert written == [0.0, 0.0119, 0.0238, 0.3, 0.3155, 0.3274]
    assert MIN_WRITE_INTERVAL_S == pytest.approx(0.9 / 84)


def test_the_follow_monitor_tells_slew_from_desync_and_restart():
    monitor = FollowMonitor()
    command = (40, 0, 0, 0, 0, 0)
    angles = [0] * 6
    for _ in range(30):  # following: one degree per line toward the command
        angles[0] += 1
        assert monitor.observe(angles, command).kind == "ok"
    verdicts = [monitor.observe(angles, (40, 50, 0, 0, 0, 0)).kind for _ in range(20)]  # joint 1 stays
    assert "desync" in verdicts and verdicts.index("desync") == monitor.desync_lines - 1
    monitor.reset()
    monitor.observe([30, 5, 0, 0, 0, 0], command)
    assert monitor.observe([0] * 6, command).kind == "restarted"  # 30 degrees in one line: a reboot
    monitor.reset()
    monitor.observe([30, 5, 0, 0, 0, 0], command)
    assert monitor.observe([28, 5, 0, 0, 0, 0], command, lost_lines=1).kind == "ok"  # a lost line explains 2


def test_the_supervisor_pauses_then_resumes_on_the_first_line_after_the_pause():
    link = LinkSupervisor(resync_pause_s=7.0)
    command, degrees = b"50 0 0 0 0 0\n", (50, 0, 0, 0, 0, 0)
    t = 0.0
    kinds, detected = [], None
    for _ in range(40):  # the firmware applies nothing: the angles stay at 0
        t += 1 / 75
        write, event = link.on_line([0] * 6, t, command, degrees)
        if write is not None:
            link.wrote(t)
        kinds.append(event and event.kind)
        if event is not None and event.kind == "desync":
            detected = t
            assert write is None
    assert kinds.count("desync") == 1 and link.state == "resynchronising" and link.resyncs == 1
    last_write = link.pacer.last_write
    assert last_write < detected
    assert link.silence_allowed_s(1.0) == pytest.approx(8.0)  # the disconnect timer waits out the stall
    write, event = link.on_line([0] * 6, last_write + 6.9, command, degrees)
    assert write is None and event is None
    write, event = link.on_line([0] * 6, last_write + 7.05, command, degrees)
    assert write == command and event.kind == "resynced" and link.state == "ok"
    assert link.last_resync_s == pytest.approx(last_write + 7.05 - detected)


# -- item 1: pacing through hiccups --------------------------------------------------------------
@pytest.mark.parametrize("hold_ms", [60, 120, 300])
def test_a_held_reader_never_bursts_and_the_arm_ends_on_target(original_board, hold_ms):
    board = original_board
    lines = [0]

    def hiccup(status, t):
        lines[0] += 1
        if lines[0] % 40 == 0:
            time.sleep(hold_ms / 1000)  # the host is busy: status lines queue up

    arm = SerialArm(board.port, timeout=5.0, on_status=hiccup)
    try:
        writes = record_writes(arm)
        drive_sine(arm, seconds=2.5)
        final = [20, -15, 10, 5, -5, 0]
        arm.set_targets(np.deg2rad(final[:5]), gripper=0.0)
        wait_until(lambda: on_target(board, final), "the arm to reach the final target", DEADLINE_S)
        stats = arm.stats()
    finally:
        arm.close()
    gaps = np.diff(writes)
    assert lines[0] >= 100 and len(writes) > lines[0] / 4  # most lines answered, each backlog once
    assert gaps.min() >= MIN_WRITE_INTERVAL_S, f"two writes {gaps.min() * 1000:.2f} ms apart"  # never a burst
    assert stats.skipped_writes > 0  # the backlogs were there, and answered once each
    assert board.firmware.lost_bytes == 0  # the 64-byte receive buffer never overflowed
    assert stats.resyncs == 0 and board.rejected == []
    assert board.firmware.accepted_commands >= len(board.commands) - 2  # every command applied


# -- items 2 and 3: a stray line desynchronises the original; the driver repairs it -------------
def test_a_stray_short_line_is_detected_repaired_and_told(slow_original_board):
    board = slow_original_board
    arm = SerialArm(board.port, timeout=1.0)
    try:
        first = [10, 0, 0, 0, 0, 0]
        arm.set_targets(np.deg2rad(first[:5]), gripper=0.0)
        wait_until(lambda: on_target(board, first), "the first target")
        # another program writes a short line to the port, just before the driver's next command. The
        # firmware stays out of step as long as every status line is answered; if the driver skips one
        # (lines bunched on a busy machine), its parse runs dry and it realigns by itself after a 4 s
        # stall, the arm reaches the target, and the test tries again with another target.
        for attempt in range(8):
            target = [-30 + attempt, 25, 40, -20, 15, 30]
            board.stray(b"10 20\n", before_next_command=True)
            arm.set_targets(np.deg2rad(target[:5]), gripper=np.deg2rad(30))
            wait_until(lambda: arm.stats().resyncs >= 1 or on_target(board, target), "a desync or the target",
                       DEADLINE_S)
            if arm.stats().resyncs:
                break
        assert arm.stats().resyncs == 1, "the stray line never threw the firmware out of step"
        detected = time.monotonic()
        silent_ok = True
        with pytest.warns(ArmWarning, match="stopped following its commands"):
            arm.read()  # the warning reaches the student's thread, once
        assert "resynchronising" in arm.description
        while arm.stats().link_state == "resynchronising":  # the disconnect timer must not fire meanwhile
            try:
                arm.read()
            except Exception:  # noqa: BLE001
                silent_ok = False
            time.sleep(0.05)
            assert time.monotonic() - detected < DEADLINE_S
        assert silent_ok
        wait_until(lambda: on_target(board, target), "the arm to reach the target after the repair", DEADLINE_S)
        stats = arm.stats()
        assert stats.link_state == "ok" and stats.resyncs == 1
        assert RESYNC_PAUSE_S - 0.5 < stats.last_resync_s < RESYNC_PAUSE_S + 5.0
        print(f"resynchronisation took {stats.last_resync_s:.2f} s")  # the measured figure (pytest -s)
        with _no_warning():
            arm.read()  # told once
    finally:
        arm.close()


def test_short_lines_and_stray_bytes_under_a_moving_target_end_on_target(slow_original_board):
    board = slow_original_board
    arm = SerialArm(board.port, timeout=1.0)
    try:
        stop = threading.Event()

        def strays():  # a short line right before a command (out of step), then junk at any time
            for junk, before in ((b"1 2 3 4 5\n", True), (b"\xff\x00 7", False),
                                 (b"1.5 2.5 3.5 4.5 5.5 6.5\n", False), (b"9 9\r\n", False)):
                if stop.wait(0.4):
                    return
                board.stray(junk, before_next_command=before)

        t = threading.Thread(target=strays, daemon=True)
        t.start()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ArmWarning)
            drive_sine(arm, seconds=2.0, amplitude_deg=20)
            target = [5, 10, -10, 0, 20, -20]
            arm.set_targets(np.deg2rad(target[:5]), gripper=np.deg2rad(-20))
            wait_until(lambda: on_target(board, target) and arm.stats().link_state == "ok",
                       "the arm on target after the strays", DEADLINE_S)
        stop.set()
        t.join(5)
        assert arm.target_degrees.tolist() == target and arm.stats().resyncs >= 1
    finally:
        arm.close()


class _no_warning:
    def __enter__(self):
        import warnings

        self._catch = warnings.catch_warnings(record=True)
        self._got = self._catch.__enter__()
        warnings.simplefilter("always")

    def __exit__(self, *exc):
        self._catch.__exit__(*exc)
        assert not [w for w in self._got if issubclass(w.category, ArmWarning)]
