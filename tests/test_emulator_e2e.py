"""End to end: our firmware on the emulated UNO (simavr), talked to over its pty.

An independent implementation of the original UMIRobot host protocol lives in
this file (:class:`OriginalHost`: read a status line, answer with
``"a b c d e f\\n"``), so these tests do not depend on our own serial driver;
the last tests go through ``connect("emulated")`` as a student would.

Assertions count status lines (firmware loops) and simulated time, never
wall-clock time.
"""
from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from state_checks import assert_states_cannot_be_corrupted
import serial
from conftest import require_tool

from umirobot_edu.arms.firmware import build as firmware

APT = "apt-get install -y gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev"
STATUS = re.compile(rb"^6 ((?:-?\d+ ){6})6 ((?:\d+ ){6})5 ((?:[01] ){5})UMI\r\n$")


def expected_pulse_us(degrees) -> np.ndarray:
    """The mapping of docs/robot-facts.md#servo-pulses: c degrees -> Servo angle c + 90 -> 544..2400 us."""
    c = np.clip(np.asarray(degrees, dtype=float), -90, 90)
    return 544.0 + (2400.0 - 544.0) * (c + 90.0) / 180.0


class OriginalHost:
    """The original host program's side of the 22.4.x protocol, written from docs/robot-facts.md#serial-protocol."""

    def __init__(self, port: str):
        self.ser = serial.Serial(port, 115200, timeout=2.0)
        self.ser.reset_input_buffer()
        self.ser.readline()  # most likely the tail of a line

    def status(self) -> tuple[list[int], list[int], list[int]]:
        for _ in range(20):
            line = self.ser.readline()
            m = STATUS.match(line)
            if m:
                return tuple([int(v) for v in g.split()] for g in m.groups())
        raise AssertionError(f"no valid status line; last was {line!r}")

    def status_until(self, done, what: str, max_lines: int = 400):
        """Read status lines until ``done(q, pots, din)`` holds: the harness applies an input between two
        of the firmware's loops, and a loaded machine may report a few lines from before it."""
        for _ in range(max_lines):
            got = self.status()
            if done(*got):
                return got
        raise AssertionError(f"{what} never came back in {max_lines} status lines; the last was {got}")

    def send(self, targets) -> None:
        self.ser.write((" ".join(str(int(t)) for t in targets) + "\n").encode())

    def drive_to(self, targets, max_lines: int = 400):
        """Send the targets after every status line until the board reports them."""
        for _ in range(max_lines):
            q, pots, din = self.status()
            if q == list(targets):
                return q, pots, din
            self.send(targets)
        raise AssertionError(f"the board never reached {targets}, last q={q}")

    def close(self) -> None:
        self.ser.close()


def _require_emulator() -> None:
    require_tool(shutil.which("avr-g++") is not None and Path("/usr/include/simavr/sim_avr.h").is_file()
                 and shutil.which("cc") is not None, "the AVR toolchain and simavr", APT)


@pytest.fixture(scope="module")
def elf(tmp_path_factory) -> Path:
    _require_emulator()
    return firmware.build(out_dir=tmp_path_factory.mktemp("e2e_build")).elf


@pytest.fixture(scope="module")
def board(elf):
    from umirobot_edu.arms.firmware.emulator import EmulatedBoard

    with EmulatedBoard(elf) as b:
        yield b


@pytest.fixture
def host(board):
    h = OriginalHost(board.port)
    yield h
    h.close()


def _wait_frames(host: OriginalHost, board, frames: int = 2) -> None:
    """Let every servo pin produce `frames` more pulses (reading status lines meanwhile)."""
    start = board.pulse_counts()
    for _ in range(200):
        host.status()
        if np.all(board.pulse_counts() >= start + frames):
            return
    raise AssertionError(f"servo pins stopped pulsing: counts {board.pulse_counts()} (were {start})")


def test_status_lines_have_the_22_4_format(host):
    for _ in range(30):
        line = host.ser.readline()
        assert STATUS.match(line), line
    # LF only from the host and CRLF from the board: the line ends exactly so.
    assert line.endswith(b" UMI\r\n")


def test_targets_come_out_as_pulse_widths_on_the_right_pins(host, board):
    targets = [-80, -45, -10, 25, 60, 85]  # far apart: a swapped pin cannot pass
    host.drive_to(targets)
    _wait_frames(host, board)
    widths = board.pulse_widths_us()
    np.testing.assert_allclose(widths, expected_pulse_us(targets), atol=1.5)
    # Each pin's width is closest to its own servo's target.
    nearest = [int(np.argmin(np.abs(expected_pulse_us(targets) - w))) for w in widths]
    assert nearest == list(range(6))
    np.testing.assert_allclose(board.pulse_periods_us(), 20000.0, atol=2.0)  # 50 Hz


def test_extremes_are_544_and_2400_us(host, board):
    host.drive_to([-90, 90, 0, -90, 90, 0])
    _wait_frames(host, board)
    np.testing.assert_allclose(board.pulse_widths_us(), [544, 2400, 1472, 544, 2400, 1472], atol=1.5)


def test_slew_moves_one_degree_per_loop(host):
    host.drive_to([0, 0, 0, 0, 0, 0])
    host.send([30, -30, 5, 0, 0, -3])
    history = []
    for _ in range(60):
        history.append(host.status()[0])
    q = np.array(history)
    steps = np.abs(np.diff(q, axis=0))
    assert steps.max() <= 1  # never more than one degree per status line (= per loop)
    # Every servo moves at exactly one degree per loop until it arrives.
    final = np.array([30, -30, 5, 0, 0, -3])
    assert np.array_equal(q[-1], final)
    first_move = int(np.argmax(np.any(q != 0, axis=1)))
    for i in range(6):
        arrived = first_move + abs(final[i]) - 1  # index of the line where servo i reaches its target
        assert q[arrived, i] == final[i]
        if final[i]:
            assert q[arrived - 1, i] == final[i] - np.sign(final[i])


def test_targets_are_clamped_to_90_degrees(host, board):
    q, _, _ = host.drive_to([0] * 6)
    host.send([200, -200, 95, -95, 99999, 0])
    for _ in range(120):
        q = host.status()[0]
    assert q == [90, -90, 90, -90, 90, 0]
    _wait_frames(host, board)
    np.testing.assert_allclose(board.pulse_widths_us()[:5], [2400, 544, 2400, 544, 2400], atol=1.5)


MALFORMED = [
    b"1.5 0 0 0 0 0\n",  # a float
    b"20 20 20\n",  # short: the original stalls ~1 s on this
    b"20 20 20 20 20 20 20\n",  # seven numbers
    b"None None None None None None\n",
    b"20 20 20 20 20 x\n",
    b"20,20,20,20,20,20\n",
    b"20 " * 80 + b"\n",  # over-long
    b"\x00\xff\xfe garbage\n",
]


def test_malformed_commands_are_dropped_without_stalling(host, board):
    host.drive_to([10] * 6)
    sim_start, _ = board.times()
    lines = 0
    for bad in MALFORMED:
        host.ser.write(bad)
        for _ in range(4):
            q, _, _ = host.status()
            lines += 1
            assert q == [10] * 6, f"{bad!r} moved the servos: {q}"
    sim_elapsed = board.times()[0] - sim_start
    # ~12 ms of simulated time per loop; a 1 s stall would blow this bound.
    assert sim_elapsed < lines * 0.025 + 0.1, f"{lines} lines took {sim_elapsed:.3f} s of board time"
    # And the very next good command (CRLF this time) is applied at once.
    host.ser.write(b"11 9 11 9 11 9\r\n")
    for _ in range(3):
        q = host.status()[0]
    assert q == [11, 9, 11, 9, 11, 9]


def test_potentiometer_voltages_come_back_in_the_status_line(host, board):
    volts = [0.0, 1.0, 2.5, 3.3, 4.2, 5.0]
    for i, v in enumerate(volts):
        board.set_potentiometer_volts(i, v)
    exact = [int(round(v * 1000)) * 1023 // 5000 for v in volts]
    _, pots, _ = host.status_until(lambda q, p, d: p == exact, f"the voltages {volts}")
    np.testing.assert_allclose(np.array(pots) * 5.0 / 1023, volts, atol=5.0 / 1023)
    assert pots == exact  # simavr's ADC, exactly
    counts = [0, 1, 511, 512, 1022, 1023]
    for i, c in enumerate(counts):
        board.set_potentiometer_counts(i, c)
    _, pots, _ = host.status_until(lambda q, p, d: p == counts, f"the counts {counts}")
    assert pots == counts


def test_digital_inputs_come_back_in_the_status_line(host, board):
    for pattern in ([1, 1, 1, 1, 1], [0, 1, 0, 1, 0], [1, 0, 1, 0, 1], [0, 0, 0, 0, 0], [1, 1, 1, 1, 1]):
        for i, v in enumerate(pattern):
            board.set_digital_input(i, v)
        _, _, din = host.status_until(lambda q, p, d: d == pattern, f"the inputs {pattern}")
        assert din == pattern


def test_reset_restarts_the_firmware_like_opening_a_real_uno(host, board):
    host.drive_to([30, 30, 30, 30, 30, 30])
    board.reset()
    for _ in range(5):
        q, _, _ = host.status()  # garbage at the restart is skipped by status()
    assert q == [0] * 6  # a fresh firmware: servos centred, no target yet
    host.drive_to([1, 2, 3, 4, 5, 6])


def test_board_rejects_bad_inputs_clearly(board):
    with pytest.raises(ValueError, match="potentiometer index"):
        board.set_potentiometer_volts(6, 1.0)
    with pytest.raises(ValueError, match="0..5.0 V"):
        board.set_potentiometer_volts(0, 7.5)
    with pytest.raises(ValueError, match="0..5.0 V"):
        board.set_potentiometer_volts(0, float("nan"))
    with pytest.raises(ValueError, match="0 .pressed. or 1"):
        board.set_digital_input(0, 2)
    with pytest.raises(ValueError, match="integer 0..1023"):
        board.set_potentiometer_counts(0, 1024)


def test_the_harness_never_runs_ahead_of_the_wall_clock(board):
    """Real-time pacing: the simulated clock may fall behind on a loaded machine, never ahead.

    Measured from a reset, where the harness restarts its pacing. Increments over an arbitrary
    window prove nothing: a harness that was late when the window opened catches up by design
    (up to 0.25 s, ``throttle`` in ``firmware/emulator/umirobot_sim.c``), which a loaded machine
    once turned into a failure of 8 ms here.
    """
    before_reset = time.monotonic()
    board.reset()  # the pacing's origin: simulated and wall-clock seconds both count from here
    sim_at_reset, _ = board.times()  # at least the cycle count the reset recorded
    time.sleep(0.5)
    sim, harness_wall = board.times()  # the harness's own seconds since the reset
    real = time.monotonic() - before_reset
    assert 0 < harness_wall <= real  # CLOCK_MONOTONIC, less any lateness the harness gave up on
    assert 0 < sim - sim_at_reset <= harness_wall + 0.005


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    # a zombie of ours would still exist; only children can be zombies
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split()[2] == "Z"


def _wait_gone(pid: int, seconds: float = 10.0) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if _gone(pid):
            return True
        time.sleep(0.05)
    return False


def test_a_bad_elf_is_a_clear_error(tmp_path, elf):
    from umirobot_edu.arms.firmware.emulator import EmulatedBoard, EmulatorError

    with pytest.raises(FileNotFoundError, match="no firmware ELF"):
        EmulatedBoard(tmp_path / "missing.elf")
    junk = tmp_path / "junk.elf"
    junk.write_bytes(b"this is not an ELF file")
    with pytest.raises(EmulatorError, match="cannot read the firmware ELF"):
        EmulatedBoard(junk)


def test_close_stops_the_harness(elf):
    from umirobot_edu.arms.firmware.emulator import EmulatedBoard, EmulatorError

    b = EmulatedBoard(elf)
    pid = b.pid
    b.close()
    b.close()  # twice is fine
    assert _gone(pid)
    with pytest.raises(EmulatorError, match="closed"):
        b.pulse_widths_us()


def test_a_killed_python_leaves_no_orphan(elf):
    code = ("import sys, time\nfrom umirobot_edu.arms.firmware.emulator import EmulatedBoard\n"
            f"b = EmulatedBoard({str(elf)!r})\nprint(b.pid, flush=True)\ntime.sleep(60)\n")
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        harness = int(child.stdout.readline())
        assert not _gone(harness)
        child.send_signal(signal.SIGKILL)
        child.wait()
        assert _wait_gone(harness), f"harness {harness} outlived its killed parent"
    finally:
        child.kill()
        child.wait()


def test_cli_board_emulate_prints_the_port_first_and_stops_on_ctrl_c(elf):
    proc = subprocess.Popen([sys.executable, "-m", "umirobot_edu", "board", "--emulate", "--elf", str(elf)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        port = proc.stdout.readline().strip()
        assert port.startswith("/dev/") and os.path.exists(port), port
        host = OriginalHost(port)
        q, _, _ = host.drive_to([7, -7, 7, -7, 7, -7])
        host.close()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0
        deadline = time.monotonic() + 10
        while os.path.exists(port) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not os.path.exists(port), "the pty (and so the harness) is still there"
    finally:
        proc.kill()
        proc.wait()
        proc.stdout.close()
        proc.stderr.close()


def test_cli_board_without_emulate_is_an_error(capsys):
    from umirobot_edu import cli

    with pytest.raises(SystemExit):
        cli.main(["board"])
    assert "--emulate" in capsys.readouterr().err


# -- through our own serial driver, as a student would ---------------------------------
def test_connect_emulated_drives_the_virtual_arm(elf):
    """connect("emulated") with no ELF builds firmware/UMIRobot into firmware/build (when needed) and runs it."""
    from umirobot_edu import connect

    arm = connect("emulated")
    assert arm.board.elf == firmware.BUILD_DIR / "UMIRobot.elf"
    assert_states_cannot_be_corrupted(arm)
    board = arm.board
    pid = board.pid
    try:
        q = np.deg2rad([20, -30, 40, -50, 10])
        arm.set_targets(q, gripper=np.deg2rad(-60))
        for _ in range(400):
            arm.wait_for_lines(1, timeout=2.0)
            state = arm.read()
            if np.allclose(state.q, q) and np.isclose(state.gripper, np.deg2rad(-60)):
                break
        np.testing.assert_allclose(state.q, q, atol=1e-9)
        start = board.pulse_counts()
        while not np.all(board.pulse_counts() >= start + 2):
            arm.wait_for_lines(1, timeout=2.0)
        np.testing.assert_allclose(board.pulse_widths_us(), expected_pulse_us([20, -30, 40, -50, 10, -60]),
                                   atol=1.5)
        board.set_potentiometer_volts(2, 1.75)
        board.set_digital_input(3, 0)
        arm.wait_for_lines(3, timeout=2.0)
        state = arm.read()
        assert abs(state.potentiometers[2] - 1.75) <= 5.0 / 1023
        assert state.digital_inputs.tolist() == [1, 1, 1, 0, 1]
        # the same through the arm's Inputs capability, as the panel and teleoperation use it
        assert arm.stepping is None and arm.description == f"emulated UNO on {board.port}"
        arm.inputs.set_potentiometers([0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
        arm.inputs.set_digital_inputs([0, 1, 0, 1, 1])
        arm.wait_for_lines(3, timeout=2.0)
        state = arm.read()
        assert np.all(np.abs(state.potentiometers - [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]) <= 5.0 / 1023)
        assert state.digital_inputs.tolist() == [0, 1, 0, 1, 1]
        with pytest.raises(ValueError, match="0..5"):
            arm.inputs.set_potentiometer(0, 7.5)
    finally:
        arm.close()
    assert board.closed and _gone(pid)


def test_connect_emulated_on_a_students_own_build(tmp_path):
    """A student's changed firmware (slew of 3 degrees per loop) runs in the emulator."""
    _require_emulator()
    from umirobot_edu import connect

    sketch = tmp_path / "MyArm"
    shutil.copytree(firmware.SKETCH_DIR, sketch)
    (sketch / "UMIRobot.ino").rename(sketch / "MyArm.ino")
    ino = (sketch / "MyArm.ino").read_text()
    assert "  slew.step();\n" in ino
    (sketch / "MyArm.ino").write_text(ino.replace("  slew.step();\n", "  slew.step();\n  slew.step();\n  slew.step();\n"))
    result = firmware.build(sketch, tmp_path / "build")
    seen: list[int] = []  # every status line, recorded in the driver's reader thread
    with connect("emulated", elf=result.elf, on_status=lambda status, t: seen.append(status.servo_degrees[0])) as arm:
        arm.set_targets(np.deg2rad([60, 0, 0, 0, 0]), gripper=0.0)
        for _ in range(400):
            arm.wait_for_lines(1, timeout=2.0)
            if seen and seen[-1] == 60:
                break
        arm.wait_for_lines(5, timeout=2.0)
    steps = set(np.diff(seen).tolist())
    assert 3 in steps and max(steps) <= 3 and seen[-1] == 60
