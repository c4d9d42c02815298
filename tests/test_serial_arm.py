"""The serial driver against fake boards written here: a pty pair and a loopback TCP socket.

The fake board runs the library's one firmware model
(``umirobot_edu.arms.firmware.model``, checked against the C++ core in
test_firmware_core.py) and adds only the transports. What the driver sends is
checked by a probe written from docs/robot-facts.md#serial-protocol,
independently of the library: a command must have the original firmware's
exact shape (six integers, single spaces, then ``\\n``), and the values the
assertions expect are literals. The board starts "booting" when the port is
opened (the pty's speed is set to 115200, or a TCP client connects), like an
UNO reset by DTR. No assertion depends on timing: every wait is on a
condition, with a generous deadline.
"""
from __future__ import annotations

import os
import random
import re
import select
import socket
import termios
import threading
import time
import tty

import numpy as np
import pytest
from state_checks import assert_states_cannot_be_corrupted
import serial
import serial.rfc2217
import serial.tools.list_ports
from fake_board import ORIGINAL_COMMAND  # the original command shape (docs/robot-facts.md)
from waiting import wait_until

from umirobot_edu.arms import connect
from umirobot_edu.arms.base import ArmDisconnected, ArmError
from umirobot_edu.arms.firmware.board import FIRMWARE_RATE_HZ
from umirobot_edu.arms.firmware.model import OUR_FIRMWARE, OUR_FIRMWARE_OLD_STATUS, FirmwareModel
from umirobot_edu.arms.serial import driver as serial_arm_module
from umirobot_edu.arms.serial.driver import SerialArm
from umirobot_edu.arms.serial.ports import find_unos, list_serial_ports

# pyserial 3.5's rfc2217 client still calls Thread.setDaemon/setName
pytestmark = pytest.mark.filterwarnings("ignore:set(Daemon|Name)\\(\\) is deprecated:DeprecationWarning")

DEADLINE_S = 15.0
BOOT_GARBAGE = b"\x00\xf0\xff\xfe\r\n?\x1b junk 6 1 2 UMI\r\n 512 3 UMI\r\n"
POTS = (0, 100, 512, 1023, 7, 900)
DIGITAL = (1, 0, 1, 1, 0)


class FakeFirmware:
    """The firmware model plus a probe of what the host sent; ``budget`` pauses its status lines."""

    def __init__(self, version: str = "22.4"):
        self.behaviour = {"22.4": OUR_FIRMWARE, "21.4": OUR_FIRMWARE_OLD_STATUS}[version]
        self.version = version
        self.lock = threading.Lock()
        self.commands: list[bytes] = []  # every command line received, raw
        self.rejected: list[bytes] = []  # lines not in the original command shape
        self.lines_sent = 0
        self.budget: int | None = None  # None: send forever; n: n more lines, then pause
        self.reset()

    def reset(self):
        """Power on: servos at 0, nothing received."""
        with self.lock:
            self.model = FirmwareModel(self.behaviour, pot_counts=POTS, digital=DIGITAL)
            self._inbox = b""

    @property
    def q(self) -> list[int]:
        return list(self.model.angles)

    def pots(self):
        return POTS

    def status_line(self) -> bytes:
        return self.model.status_line()

    def receive(self, data: bytes):
        with self.lock:
            self.model.receive(data)
            self._inbox += data
            while b"\n" in self._inbox:
                line, self._inbox = self._inbox.split(b"\n", 1)
                line += b"\n"
                (self.commands if ORIGINAL_COMMAND.fullmatch(line) else self.rejected).append(line)

    def loop_once(self) -> bytes | None:
        """One firmware loop (slew, inputs, parse), then its status line; ``None`` when paused."""
        with self.lock:
            if self.budget is not None:
                if self.budget <= 0:
                    return None
                self.budget -= 1
            self.lines_sent += 1
            self.model.set_potentiometer_counts(self.pots())
            self.model.loop()
            return self.status_line()


class NoisyFirmware(FakeFirmware):
    """Status lines with unique potentiometer values and seeded random noise.

    Noise goes before a line (bytes from an alphabet of digits, spaces, CR,
    LF, "UMI" and 0xFF, see below how it ends), or a line is cut in two by a CRLF right before its
    potentiometer group: the tail of a 22.4 line then looks like a valid
    21.4 line, which the driver must not take. ``intact`` lists the
    ``(q, pots)`` of every line that arrived whole.
    """

    ALPHABET = b"0123456789   -\r\nUMI\xff"

    def __init__(self, version, seed=5):
        super().__init__(version)
        self.rng = random.Random(seed)
        self.noisy = False
        self.intact: list[tuple[tuple[int, ...], tuple[int, ...]]] = []
        self.cut = 0

    def pots(self):
        n = self.lines_sent  # values within +/-90 so that a cut tail parses as a 21.4 line
        return (n % 91, (n // 91) % 91, 1, 2, 3, 4)

    def status_line(self) -> bytes:
        line = super().status_line()
        if not self.noisy:
            return line
        if self.version == "22.4" and self.rng.random() < 0.15:
            at = line.index(b" 6 ") + 3  # "6 q0..q5 6 " | "p0..p5 5 d0..d4 UMI"
            self.cut += 1
            return line[:at] + b"\r\n" + line[at:]
        noise = bytes(self.rng.choice(self.ALPHABET) for _ in range(self.rng.randrange(0, 20)))
        # the noise ends in a line break (the line arrives whole), or in a byte
        # that spoils the line's first field (a digit could merge into it and
        # make a wrong but valid value: the protocol has no checksum)
        if self.rng.random() < 0.5:
            self.intact.append((tuple(self.q), tuple(self.pots())))
            return noise + b"\n" + line
        return noise + bytes([self.rng.choice(b"Ux\xff")]) + line


class FakeBoard:
    """Runs a :class:`FakeFirmware` at the firmware's rate on some transport (in a thread)."""

    period = 1 / FIRMWARE_RATE_HZ
    boot_s = 0.2  # an UNO's bootloader takes ~2 s; the driver must wait, however long

    def __init__(self, firmware: FakeFirmware, send_status: bool = True):
        self.fw = firmware
        self.send_status = send_status
        self._requests: list[str] = []
        self._done = threading.Event()
        self._running = True
        self._setup()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    # transport hooks: _setup, _connected() -> bool, _fds(), _read(), _write(b), _unplug(), _replug()
    def _run(self):
        booted_at = None
        garbage_due = False
        next_tick = time.monotonic()
        while self._running:
            if self._requests:
                request = self._requests.pop(0)
                getattr(self, "_" + request)()
                if request != "inject":  # unplugged or replugged: boot again on the next open
                    booted_at = None
                self._done.set()
                continue
            if booted_at is None and self._connected():
                booted_at = time.monotonic()
                self.fw.reset()
                garbage_due = True
            fds = self._fds()
            r, _, _ = select.select(fds, [], [], max(0.0, next_tick - time.monotonic())) if fds else ([], [], [])
            if r:
                self._read(r)
                continue
            next_tick = time.monotonic() + self.period
            if booted_at is None or time.monotonic() - booted_at < self.boot_s:
                continue
            if garbage_due:
                self._write(BOOT_GARBAGE)
                garbage_due = False
            line = self.fw.loop_once() if self.send_status else b"\xfe noise\r\n"
            if line:
                self._write(line)

    def request(self, what: str):
        self._done.clear()
        self._requests.append(what)
        assert self._done.wait(DEADLINE_S), f"fake board did not {what}"

    def unplug(self):
        self.request("unplug")

    def replug(self):
        self.request("replug")

    def inject(self, data: bytes):
        self._injected = data
        self.request("inject")

    def _inject(self):
        self._write(self._injected)

    def stop(self):
        self._running = False
        self._thread.join(DEADLINE_S)
        self._teardown()


class PtyBoard(FakeBoard):
    """The board behind a pty; ``port`` is a symlink (like /dev/serial/by-id) that survives a replug."""

    def __init__(self, firmware, tmp_path, **kw):
        self.port = str(tmp_path / "ttyUMI")
        super().__init__(firmware, **kw)

    def _setup(self):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo before the driver opens its side
        termios.tcsetattr(self.slave, termios.TCSANOW, self._speed(termios.B9600))
        os.set_blocking(self.master, False)
        tmp_link = self.port + ".new"
        os.symlink(os.ttyname(self.slave), tmp_link)
        os.replace(tmp_link, self.port)

    def _speed(self, speed):
        attrs = termios.tcgetattr(self.slave)
        attrs[4] = attrs[5] = speed
        return attrs

    def _connected(self):
        # pyserial sets 115200 baud on open: our "DTR reset"
        return self.master is not None and termios.tcgetattr(self.slave)[4] == termios.B115200

    def _fds(self):
        return [self.master] if self.master is not None else []

    def _read(self, ready):
        try:
            self.fw.receive(os.read(self.master, 4096))
        except OSError:
            pass

    def _write(self, data):
        if self.master is not None:
            try:
                os.write(self.master, data)
            except BlockingIOError:
                pass  # nobody reading: a UART drops bytes

    def _unplug(self):
        os.close(self.master)
        os.close(self.slave)
        self.master = self.slave = None

    def _replug(self):
        self._setup()

    def _teardown(self):
        if self.master is not None:
            self._unplug()


class TcpBoard(FakeBoard):
    """The board behind a loopback TCP server; ``port`` is a ``socket://`` URL."""

    def _setup(self):
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = f"socket://127.0.0.1:{self.server.getsockname()[1]}"
        self.client = None

    def _connected(self):
        return self.client is not None

    def _fds(self):
        return [self.client] if self.client is not None else [self.server]

    def _read(self, ready):
        if self.client is None:
            self.client, _ = self.server.accept()
            self.client.setblocking(False)
            return
        try:
            data = self.client.recv(4096)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if data:
            self.fw.receive(data)
        else:  # the driver went away; wait for the next one
            self.client.close()
            self.client = None

    def _write(self, data):
        if self.client is not None:
            try:
                self.client.sendall(data)
            except OSError:
                pass

    def _unplug(self):
        if self.client is not None:
            self.client.close()
        self.client = None

    def _replug(self):
        pass  # the server keeps listening

    def _teardown(self):
        self._unplug()
        self.server.close()


class Rfc2217Bridge:
    """An RFC 2217 server (pyserial's ``PortManager``) in front of a :class:`PtyBoard`.

    Each client connection opens the pty (the board boots); ``unplug`` drops
    the connection and the pty, like a remote kit losing its cable.
    """

    def __init__(self, board: PtyBoard):
        self.board, self.fw = board, board.fw
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = f"rfc2217://127.0.0.1:{self.server.getsockname()[1]}"
        self._unplug_request = threading.Event()
        self._unplugged = threading.Event()
        self._running = True
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self):
        while self._running:
            if not select.select([self.server], [], [], 0.05)[0]:
                continue
            conn, _ = self.server.accept()
            ser = _PtySerial(self.board.port, 115200, timeout=0)
            try:
                self._pump(conn, ser)
            finally:
                conn.close()
                ser.close()
            if self._unplug_request.is_set():
                self.board.unplug()
                self.board.replug()
                self._unplug_request.clear()
                self._unplugged.set()

    def _pump(self, conn, ser):
        class Connection:
            def write(self, data):
                conn.sendall(data)

        manager = serial.rfc2217.PortManager(ser, Connection())
        while self._running and not self._unplug_request.is_set():
            ready = select.select([conn, ser.fileno()], [], [], 0.05)[0]
            if conn in ready:
                data = conn.recv(4096)
                if not data:
                    return
                ser.write(b"".join(manager.filter(data)))
            if ser.fileno() in ready:
                data = ser.read(4096)
                if data:
                    conn.sendall(b"".join(manager.escape(data)))

    def unplug(self):
        self._unplugged.clear()
        self._unplug_request.set()
        assert self._unplugged.wait(DEADLINE_S), "the bridge did not unplug"

    def replug(self):
        pass  # the bridge reopened the board when it unplugged; it accepts the next client

    def inject(self, data):
        self.board.inject(data)

    def stop(self):
        self._running = False
        self._thread.join(DEADLINE_S)
        self.server.close()
        self.board.stop()


class _PtySerial(serial.Serial):
    """A pty has no modem lines: ignore DTR/RTS requests, report the inputs as idle."""

    def _update_dtr_state(self):
        pass

    def _update_rts_state(self):
        pass

    cts = dsr = cd = property(lambda self: True)
    ri = property(lambda self: False)


@pytest.fixture(params=["pty", "socket", "rfc2217"])
def make_board(request, tmp_path):
    boards = []

    def make(version="22.4", firmware=FakeFirmware, **kw):
        fw = firmware(version)
        if request.param == "pty":
            board = PtyBoard(fw, tmp_path, **kw)
        elif request.param == "socket":
            board = TcpBoard(fw, **kw)
        else:
            board = Rfc2217Bridge(PtyBoard(fw, tmp_path, **kw))
        boards.append(board)
        return board

    yield make
    for b in boards:
        b.stop()


@pytest.fixture
def arms():
    opened = []
    yield opened
    for a in opened:
        a.close()


def open_arm(board, arms, **kw) -> SerialArm:
    kw.setdefault("timeout", 5.0)  # a loaded CI machine must not look like a silent board
    arm = SerialArm(board.port, **kw)
    arms.append(arm)
    return arm


# -- opening ------------------------------------------------------------------------------------
def test_waits_out_reset_and_skips_boot_garbage(make_board, arms):
    board = make_board()
    arm = open_arm(board, arms)
    state = arm.read()  # at once: the constructor waited for the first valid line
    assert board.fw.lines_sent >= 1
    np.testing.assert_array_equal(state.servo_degrees, [0] * 6)
    np.testing.assert_allclose(state.potentiometers, 5.0 * np.array(POTS) / 1023)
    np.testing.assert_array_equal(state.digital_inputs, DIGITAL)
    stats = arm.stats()
    assert stats.version == "22.4" and stats.connected and stats.last_error is None
    assert arm.wait_for_lines(20, timeout=DEADLINE_S)
    assert arm.stats().line_rate_hz > 0


def test_garbage_mid_stream_is_counted_and_skipped(make_board, arms):
    board = make_board()
    arm = open_arm(board, arms)
    assert arm.wait_for_lines(3, timeout=DEADLINE_S)
    before = arm.stats().garbage_lines
    # a status line cut short, one out of range, an old-format line amid new ones, noise
    board.inject(
        b"6 1 2 3 UMI\r\n"
        b"6 0 0 0 0 0 0 6 0 0 0 0 0 2000 5 1 1 1 1 1 UMI\r\n"
        b"0 0 0 0 0 0 1 1 1 1 1 1 UMI\r\n"
        b"\xff\xfe\x00\r\n"
    )
    wait_until(lambda: arm.stats().garbage_lines >= before + 4, "the four garbage lines")
    assert arm.wait_for_lines(3, timeout=DEADLINE_S)
    np.testing.assert_allclose(arm.read().potentiometers, 5.0 * np.array(POTS) / 1023)
    assert arm.stats().garbage_lines == before + 4


@pytest.mark.parametrize("make_board", ["pty"], indirect=True)  # parsing does not depend on the transport
@pytest.mark.parametrize("version", ["22.4", "21.4"])
def test_noisy_line_takes_exactly_the_intact_lines(make_board, arms, version):
    board = make_board(version, firmware=NoisyFirmware)
    accepted = []
    arm = open_arm(board, arms, on_status=lambda status, t: accepted.append(status))
    arm.set_targets(np.deg2rad([20, -20, 0, 0, 0]), gripper=0.0)
    wait_until(lambda: board.fw.commands, "a first command")
    with board.fw.lock:
        board.fw.budget = 0  # quiet, then a clean marker line so we know all was read
    marker_pots = (90,) * 6  # never among the noisy lines' values

    def flush_with_marker():
        q, p = " ".join(map(str, board.fw.q)), "90 90 90 90 90 90"
        line = f"6 {q} 6 {p} 5 1 0 1 1 0 UMI\r\n" if version == "22.4" else f"{q} {p} UMI\r\n"
        board.inject(line.encode())
        wait_until(lambda: accepted and accepted[-1].pot_counts == marker_pots, "the marker line")
        return len(accepted)

    start = flush_with_marker()
    before = arm.stats()
    with board.fw.lock:
        board.fw.noisy = True
        board.fw.budget = 200
    wait_until(lambda: board.fw.budget == 0, "200 noisy lines")
    end = flush_with_marker()

    got = [(s.servo_degrees, s.pot_counts) for s in accepted[start : end - 1]]
    assert got == board.fw.intact  # every whole line, in order, and nothing else
    assert len(got) > 40  # (the seeded noise is the same on every run)
    if version == "22.4":
        assert board.fw.cut > 5  # the 21.4-looking tails were there, and refused
    after = arm.stats()
    # each accepted line answered once, or skipped by the pacing rule (it came too soon after the last write)
    assert (after.commands_sent - before.commands_sent) + (after.skipped_writes - before.skipped_writes) == end - start
    assert after.commands_sent - before.commands_sent > 0
    wait_until(lambda: len(board.fw.commands) == arm.stats().commands_sent, "every command to arrive")
    assert set(board.fw.commands) == {b"20 -20 0 0 0 0\n"} and board.fw.rejected == []


def test_a_failing_on_status_callback_is_raised(make_board, arms):
    board = make_board()

    def callback(status, t):
        raise KeyError("recorder full")

    with pytest.raises(ArmError, match="on_status callback raised KeyError"):
        arm = open_arm(board, arms, on_status=callback)
        wait_until(lambda: arm.stats().last_error, "the failure")
        arm.read()


def test_no_status_line_gives_a_clear_error(make_board):
    board = make_board(send_status=False)
    closed = []
    with pytest.raises(ArmError) as info:
        SerialArm(board.port, reset_wait=0.5, timeout=0.5, on_close=lambda: closed.append(1))
    assert closed == [1]  # an emulated board behind it would be stopped
    message = str(info.value)
    assert board.port in message and "no UMIRobot status line" in message
    assert "received" in message and "firmware" in message


def test_connect_dispatches_to_the_serial_driver(make_board, arms):
    board = make_board()
    arm = connect(board.port)
    arms.append(arm)
    assert isinstance(arm, SerialArm)
    arm.read()
    assert_states_cannot_be_corrupted(arm)  # every transport: pty, socket, RFC 2217


@pytest.mark.parametrize("make_board", ["pty"], indirect=True)
def test_a_real_boards_capabilities(make_board, arms):
    board = make_board()
    arm = open_arm(board, arms)
    assert arm.inputs is None and arm.stepping is None  # a kit's knobs are physical; it runs on the wall clock
    assert arm.description == f"serial arm on {board.port}"
    with pytest.raises(TypeError, match="Inputs"):
        SerialArm(board.port, inputs=object())


# -- commands ----------------------------------------------------------------------------------
def test_never_sends_before_a_target(make_board, arms):
    board = make_board()
    arm = open_arm(board, arms)
    assert arm.wait_for_lines(30, timeout=DEADLINE_S)
    assert arm.stats().commands_sent == 0
    assert board.fw.commands == [] and board.fw.rejected == []


@pytest.mark.parametrize("version", ["22.4", "21.4"])
def test_one_command_per_status_line_in_original_format(make_board, arms, version):
    board = make_board(version)
    arm = open_arm(board, arms)
    with board.fw.lock:
        board.fw.budget = 0  # the board goes quiet...
    # ...after one last, recognisable line: once the driver has it, it has read every line
    marker_pots = [1, 2, 3, 4, 5, 6]
    zeros = "0 0 0 0 0 0"
    board.inject(
        f"6 {zeros} 6 1 2 3 4 5 6 5 1 1 1 1 1 UMI\r\n".encode()
        if version == "22.4"
        else f"{zeros} 1 2 3 4 5 6 UMI\r\n".encode()
    )
    wait_until(
        lambda: np.allclose(arm.read().potentiometers, 5.0 * np.array(marker_pots) / 1023), "the last line"
    )
    lines_before = arm.stats().lines

    target_deg = np.array([10, -20, 30, 0, 45, -90])
    arm.set_targets(np.deg2rad(target_deg[:5]), gripper=np.deg2rad(target_deg[5]))
    with board.fw.lock:
        board.fw.budget = 25  # exactly 25 more status lines
    wait_until(lambda: arm.stats().lines == lines_before + 25, "25 status lines")
    # the driver counts a command just after writing it (or a skip, when the line came too soon after
    # the last write): wait for the 25 decisions, then check them
    wait_until(lambda: (s := arm.stats()).commands_sent + s.skipped_writes >= 25, "25 answers")
    stats = arm.stats()
    # (over the RFC 2217 bridge on a busy machine lines come in bunches: one answer per bunch)
    assert stats.commands_sent + stats.skipped_writes == 25 and stats.commands_sent >= 1
    wait_until(lambda: len(board.fw.commands) >= stats.commands_sent, "the commands to arrive")
    assert board.fw.commands == [b"10 -20 30 0 45 -90\n"] * stats.commands_sent
    assert board.fw.rejected == []

    with board.fw.lock:
        board.fw.budget = None  # let it run and slew to the target
    final = wait_until(
        lambda: (s := arm.read()).servo_degrees.tolist() == target_deg.tolist() and s, "the slew to the target"
    )
    assert final.digital_inputs.tolist() == (list(DIGITAL) if version == "22.4" else [1] * 5)
    assert arm.stats().version == version
    np.testing.assert_allclose(final.q, np.deg2rad(target_deg[:5]))


def test_bad_targets_never_reach_the_board(make_board, arms):
    board = make_board()
    arm = open_arm(board, arms)
    for bad in ([0, 0, 0, 0, np.nan], [0, 0, 0, 0, 2.0], [0, 0, 0, 0]):
        with pytest.raises(ValueError):
            arm.set_targets(bad)
    assert arm.wait_for_lines(10, timeout=DEADLINE_S)
    assert board.fw.commands == [] and arm.stats().commands_sent == 0
    arm.set_targets([0.1, 0, 0, 0, 0])
    wait_until(lambda: board.fw.commands, "a command")
    assert board.fw.commands[0] == b"6 0 0 0 0 0\n"


# -- losing the cable ----------------------------------------------------------------------------
def test_unplug_then_reconnect(make_board, arms):
    board = make_board()
    arm = open_arm(board, arms)
    arm.set_targets([0, 0, 0, 0, 0])
    wait_until(lambda: board.fw.commands, "a command before the unplug")

    board.unplug()
    wait_until(lambda: arm.stats().last_error, "the driver to notice the unplug")
    assert not arm.stats().connected
    with pytest.raises(ArmDisconnected, match="reconnect"):
        arm.read()
    with pytest.raises(ArmDisconnected, match=re.escape(board.port)):
        arm.set_targets([0, 0, 0, 0, 0])
    with pytest.raises(ArmDisconnected):  # sticky until reconnect
        arm.read()

    if isinstance(board, PtyBoard):  # the device is gone until it is plugged back in
        with pytest.raises(ArmError, match="cannot open"):
            arm.reconnect()
        with pytest.raises(ArmDisconnected, match="reconnect"):
            arm.read()

    board.replug()
    sent_before = len(board.fw.commands)
    arm.reconnect()
    assert arm.stats().connected and arm.stats().last_error is None
    arm.read()
    assert arm.wait_for_lines(10, timeout=DEADLINE_S)
    assert len(board.fw.commands) == sent_before  # the old target is not replayed
    assert arm.target_degrees is None
    arm.set_targets(np.deg2rad([5, 0, 0, 0, 0]))
    wait_until(lambda: arm.read().servo_degrees[0] == 5, "the arm to follow after reconnecting")
    assert board.fw.commands[-1] == b"5 0 0 0 0 0\n"


def test_silent_board_makes_read_fail_then_recover(make_board, arms):
    board = make_board()
    arm = open_arm(board, arms, timeout=0.3)
    with board.fw.lock:
        board.fw.budget = 0
    with pytest.raises(ArmDisconnected, match="no status line"):
        wait_until(lambda: arm.read() and False, "read() to give up", timeout=DEADLINE_S)
    with board.fw.lock:
        board.fw.budget = None
    def reads():
        try:
            return arm.read()
        except ArmDisconnected:
            return None

    wait_until(reads, "read() to work again")
    # not treated as an unplug: nothing recorded
    assert arm.stats().last_error is None


def test_close_is_final_and_calls_on_close(make_board):
    board = make_board()
    calls = []
    arm = SerialArm(board.port, on_close=lambda: calls.append(1))
    arm.close()
    arm.close()
    assert calls == [1]
    with pytest.raises(ArmError, match="closed"):
        arm.read()
    with pytest.raises(ArmError, match="closed"):
        arm.set_targets([0, 0, 0, 0, 0])


def test_a_bug_in_the_thread_is_raised_not_lost(make_board, arms, monkeypatch):
    board = make_board()
    arm = open_arm(board, arms)

    def broken(line):
        raise ZeroDivisionError("boom")

    monkeypatch.setattr(serial_arm_module, "decode_status", broken)
    wait_until(lambda: arm.stats().last_error, "the thread's failure to be recorded")
    with pytest.raises(ArmError, match="boom") as info:
        arm.read()
    assert isinstance(info.value.__cause__, ZeroDivisionError)


# -- URLs and port discovery ------------------------------------------------------------------
def test_loop_url_opens(monkeypatch):
    # Nothing answers on loop:// but ourselves: the driver opens it and says what it got.
    with pytest.raises(ArmError, match=r"no UMIRobot status line from 'loop://'.*received 0 bytes"):
        SerialArm("loop://", reset_wait=0.2, timeout=0.2)

    # A status line written into the loop by a "board" thread is read like any other.
    real = serial.serial_for_url
    writers = []

    def with_board(url, **kw):
        port = real(url, **kw)
        stop = threading.Event()

        def board():
            while not stop.wait(0.01):
                if port.is_open:
                    try:
                        port.write(b"6 1 2 3 4 5 6 6 10 20 30 40 50 60 5 1 1 0 1 1 UMI\r\n")
                    except serial.SerialException:  # closed meanwhile
                        pass

        t = threading.Thread(target=board, daemon=True)
        t.start()
        writers.append((stop, t))
        return port

    monkeypatch.setattr(serial_arm_module.serial, "serial_for_url", with_board)
    try:
        with SerialArm("loop://") as arm:
            assert arm.read().servo_degrees.tolist() == [1, 2, 3, 4, 5, 6]
            assert arm.read().digital_inputs.tolist() == [1, 1, 0, 1, 1]
    finally:
        for stop, t in writers:
            stop.set()
            t.join(DEADLINE_S)


def test_unopenable_port_says_which(tmp_path):
    missing = str(tmp_path / "ttyNOPE")
    with pytest.raises(ArmError, match=re.escape(missing)):
        SerialArm(missing)


def test_find_unos_uses_list_ports_fields(monkeypatch):
    from serial.tools.list_ports_common import ListPortInfo

    def port(device, vid=None, pid=None, description="n/a"):
        p = ListPortInfo(device, skip_link_detection=True)
        p.vid, p.pid, p.description = vid, pid, description
        return p

    fake = [
        port("/dev/ttyS0"),
        port("/dev/ttyUSB0", 0x1A86, 0x7523, "USB2.0-Serial"),
        port("COM7", 0x0403, 0x6001, "FT232R USB UART"),
        port("/dev/cu.usbmodem1101", 0x2341, 0x0043, "Arduino Uno"),
        port("/dev/ttyACM1", 0x2A03, 0x0043, "Arduino Uno"),
        port("/dev/ttyACM9", 0x046D, 0xC52B, "a mouse receiver"),
    ]
    monkeypatch.setattr(serial.tools.list_ports, "comports", lambda: list(fake))
    assert find_unos() == ["/dev/cu.usbmodem1101", "/dev/ttyACM1", "/dev/ttyUSB0", "COM7"]
    listed = list_serial_ports()
    assert [p.device for p in listed] == sorted(p.device for p in fake)
    kinds = {p.device: p.kind for p in listed}
    assert kinds["/dev/ttyUSB0"] == "CH340 clone" and kinds["/dev/ttyS0"] == "" and kinds["/dev/ttyACM9"] == ""
    # the hint in an open error names the likely ports
    with pytest.raises(ArmError, match="cu.usbmodem1101"):
        SerialArm("/nonexistent/ttyACM0")


def test_open_errors_name_the_ports_of_the_students_system(monkeypatch):
    """Students use Linux, macOS and Windows: a failed open names that system's ports and its usual fix."""
    import sys

    from umirobot_edu.arms.serial import errors

    monkeypatch.setattr(serial.tools.list_ports, "comports", lambda: [])  # no UNO visible

    def message(platform, port, exc):
        monkeypatch.setattr(sys, "platform", platform)
        return str(errors.open_failed(port, exc))

    missing = FileNotFoundError(2, "No such file or directory")
    mac = message("darwin", "/dev/ttyACM0", missing)  # the lectures' example, copied on a Mac
    assert "/dev/ttyACM0 is a Linux name; on macOS" in mac
    assert all(name in mac for name in ("/dev/cu.usbmodem", "/dev/cu.usbserial-", "/dev/cu.wchusbserial",
                                        "WCH's driver", "docs/serial-ports.md"))
    assert "'/dev/cu.usbmodem1101', not the tty. one" in message("darwin", "/dev/tty.usbmodem1101", missing)

    # pyserial's words on Windows for a port another program has open
    held = serial.SerialException("could not open port 'COM3': PermissionError(13, 'Access is denied.', None, 5)")
    win = message("win32", "COM3", held)
    assert "one program at a time" in win and "Serial Monitor" in win
    assert "Device Manager" in win and "Ports (COM & LPT)" in win and "CH340 driver" in win
    assert "is a Linux name; on Windows" in message("win32", "/dev/ttyUSB0", missing)

    denied = serial.SerialException(13, "could not open port /dev/ttyACM0: [Errno 13] Permission denied")
    linux = message("linux", "/dev/ttyACM0", denied)
    assert "sudo usermod -aG dialout $USER" in linux and "/dev/ttyACM0" in linux and "/dev/ttyUSB0" in linux
    assert "Linux name" not in message("linux", "/dev/ttyUSB0", missing)
    assert "usermod" not in message("linux", "socket://localhost:1", denied)  # a URL: no device advice
    # an UNO in sight: its name, whatever the system
    monkeypatch.setattr(serial.tools.list_ports, "comports", lambda: [_uno("/dev/cu.usbmodem1101")])
    assert "Ports that look like an Arduino: /dev/cu.usbmodem1101." in message("darwin", "/dev/ttyACM0", missing)


def _uno(device):
    from serial.tools.list_ports_common import ListPortInfo

    p = ListPortInfo(device, skip_link_detection=True)
    p.vid, p.pid, p.description = 0x2341, 0x0043, "Arduino Uno"
    return p


def test_connect_without_a_target_names_each_systems_port():
    with pytest.raises(ValueError, match=r"/dev/ttyACM0.*/dev/cu\.usbmodem1101.*COM3"):
        connect("")


def test_list_serial_ports_runs_on_this_machine():
    for p in list_serial_ports():
        assert isinstance(p.device, str)
