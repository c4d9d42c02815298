"""A real board's habits (issue 16 item 4): resets, unplug and replug, a port held by another program.

The boards are the pty fakes of test_serial_arm.py (they boot when the port is
opened at 115200 baud, like an UNO reset by DTR). USB identities come from a
fake ``serial.tools.list_ports.comports`` (``ListPortInfo`` entries with the
fields a genuine UNO or a CH340 clone reports); the held port is held by a
second Python process. Every wait is on a condition with a generous deadline.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest
import serial.tools.list_ports
from serial.tools.list_ports_common import ListPortInfo
from test_serial_arm import FakeFirmware, PtyBoard
from waiting import wait_until

from umirobot_edu.arms.base import ArmDisconnected, ArmError
from umirobot_edu.arms.serial.driver import SerialArm
from umirobot_edu.arms.serial.link import ArmWarning
from umirobot_edu.arms.serial.usb_identity import UsbIdentity, find_same_board

DEADLINE_S = 30.0


@pytest.fixture
def board(tmp_path):
    b = PtyBoard(FakeFirmware("22.4"), tmp_path)
    yield b
    b.stop()


@pytest.fixture
def arms():
    opened = []
    yield opened
    for a in opened:
        a.close()


def usb_port(device, vid=0x2341, pid=0x0043, serial_number="8573531393035", location="1-1.2:1.0"):
    p = ListPortInfo(device, skip_link_detection=True)
    p.vid, p.pid, p.serial_number, p.location, p.description = vid, pid, serial_number, location, "Arduino Uno"
    return p


def fake_usb(monkeypatch, ports):
    """``list_ports.comports()`` returns ``ports()`` (a callable, so a test can change them)."""
    monkeypatch.setattr(serial.tools.list_ports, "comports", lambda: list(ports()))


def reads(arm):
    try:
        return arm.read()
    except ArmDisconnected:
        return None


# -- resets --------------------------------------------------------------------------------------
def test_a_board_that_restarts_is_never_driven_back_to_the_old_target(board, arms):
    arm = SerialArm(board.port, timeout=5.0)
    arms.append(arm)
    arm.set_targets(np.deg2rad([30, 0, 0, 0, 0]))
    wait_until(lambda: arm.read().servo_degrees[0] == 30, "the first target")
    with board.fw.lock:
        board.fw.budget = 0  # the board goes quiet (a reset's bootloader), and what was sent arrives
    wait_until(lambda: len(board.fw.commands) == arm.stats().commands_sent, "the commands in flight")
    board.fw.reset()  # a power dip: the firmware restarts, servos at the boot pose (0)
    with board.fw.lock:
        board.fw.budget = None
    wait_until(lambda: arm.stats().link_state == "board restarted", "the restart to be noticed")
    sent = arm.stats().commands_sent
    assert arm.target_degrees is None and "board restarted" in arm.description
    with pytest.warns(ArmWarning, match="restarted.*arm.read"):
        state = arm.read()
    assert state.servo_degrees[0] < 5
    assert arm.wait_for_lines(30, timeout=DEADLINE_S)
    assert arm.stats().commands_sent == sent  # nothing sent since: the arm stays at its boot pose
    assert arm.read().servo_degrees.tolist() == [0] * 6
    arm.set_targets(np.deg2rad([-10, 0, 0, 0, 0]))  # the student resumes, explicitly
    wait_until(lambda: arm.read().servo_degrees[0] == -10, "the new target")
    assert arm.stats().link_state == "ok"


def test_the_first_line_timeout_names_the_bootloader(tmp_path):
    b = PtyBoard(FakeFirmware("22.4"), tmp_path, send_status=False)
    try:
        with pytest.raises(ArmError, match="bootloader"):
            SerialArm(b.port, reset_wait=0.3, timeout=0.3)
    finally:
        b.stop()


# -- unplug and replug: the same board by its USB identity -------------------------------------------
def test_reconnect_finds_the_same_board_under_a_new_name(board, arms, monkeypatch):
    device = os.path.realpath(board.port)  # /dev/pts/N: the name it has now
    other = usb_port("/dev/ttyACM7", serial_number="OTHER")  # another UNO, plugged in all along
    current = {"ports": [usb_port(device), other]}
    fake_usb(monkeypatch, lambda: current["ports"])
    arm = SerialArm(device, timeout=5.0)
    arms.append(arm)
    arm.set_targets(np.deg2rad([5, 0, 0, 0, 0]))
    wait_until(lambda: arm.read().servo_degrees[0] == 5, "the first target")

    board.unplug()
    current["ports"] = [other]
    wait_until(lambda: arm.stats().last_error, "the unplug to be noticed")
    with pytest.raises(ArmDisconnected, match="reconnect"):
        arm.read()
    with pytest.raises(ArmError, match="not plugged in"):
        arm.reconnect()

    spare = os.openpty()  # takes the freed pty number, so the board comes back under another name
    try:
        board.replug()
    finally:
        for fd in spare:
            os.close(fd)
    new_device = os.path.realpath(board.port)
    assert new_device != device
    current["ports"] = [usb_port(new_device), other]
    arm.reconnect()
    assert arm.port == new_device and arm.stats().connected
    assert arm.target_degrees is None  # resumed by the student only
    assert arm.wait_for_lines(10, timeout=DEADLINE_S) and arm.stats().commands_sent == 0


def test_a_clone_without_serial_number_is_found_by_its_usb_socket_and_never_guessed(monkeypatch):
    ch340 = UsbIdentity("/dev/ttyUSB0", 0x1A86, 0x7523, None, "1-1.3:1.0")
    ports = [usb_port("/dev/ttyUSB1", 0x1A86, 0x7523, None, "1-1.3:1.0"),
             usb_port("/dev/ttyUSB2", 0x1A86, 0x7523, None, "1-1.4:1.0")]  # an identical clone elsewhere
    fake_usb(monkeypatch, lambda: ports)
    assert find_same_board(ch340) == "/dev/ttyUSB1"
    ports.append(usb_port("/dev/ttyUSB3", 0x1A86, 0x7523, None, "1-1.3:1.0"))
    with pytest.raises(ArmError, match=r"several ports match.*ttyUSB1, /dev/ttyUSB3.*reconnect\(port="):
        find_same_board(ch340)
    genuine = UsbIdentity("/dev/ttyACM0", 0x2341, 0x0043, "SN1", "1-1.2:1.0")
    ports[:] = [usb_port("/dev/ttyACM3", serial_number="SN1", location="2-1:1.0")]  # another socket
    assert find_same_board(genuine) == "/dev/ttyACM3"  # the serial number decides, not the socket


def test_auto_reconnect_comes_back_by_itself_and_waits_for_a_new_target(board, arms, monkeypatch):
    current = {"ports": []}
    fake_usb(monkeypatch, lambda: current["ports"])
    device = os.path.realpath(board.port)
    current["ports"] = [usb_port(device)]
    arm = SerialArm(device, timeout=5.0, auto_reconnect=True, reset_wait=1.0)
    arms.append(arm)
    arm.set_targets(np.deg2rad([5, 0, 0, 0, 0]))
    wait_until(lambda: arm.read().servo_degrees[0] == 5, "the first target")
    board.unplug()
    current["ports"] = []
    wait_until(lambda: arm.stats().last_error, "the unplug to be noticed")
    board.replug()
    current["ports"] = [usb_port(os.path.realpath(board.port))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ArmWarning)
        wait_until(lambda: reads(arm), "the automatic reconnection", DEADLINE_S)
    assert arm.port == os.path.realpath(board.port)
    assert arm.target_degrees is None and arm.stats().commands_sent == 0


def test_a_failed_automatic_reconnection_is_reported_not_hidden(board, arms, monkeypatch):
    # the board is still listed (a USB hub that is slow to notice) while its port no longer opens:
    # every automatic attempt fails inside the reopening, and the arm must keep saying it is disconnected
    device = os.path.realpath(board.port)
    fake_usb(monkeypatch, lambda: [usb_port(device)])
    arm = SerialArm(device, timeout=5.0, auto_reconnect=True, reset_wait=0.3)
    arms.append(arm)
    arm.read()
    board.unplug()
    wait_until(lambda: arm.stats().last_error, "the unplug to be noticed")
    time.sleep(1.5)  # several failed attempts, each reopening the (gone) port
    error = arm.stats().last_error
    assert error and ("not connected" in error or "lost the connection" in error), error
    assert not arm.stats().connected
    with pytest.raises(ArmDisconnected, match=r"reconnect"):
        arm.read()


# -- a port another program holds ------------------------------------------------------------------
HOLDER = """
import sys, time, serial
port = serial.Serial(sys.argv[1], 115200, exclusive=True)
print("holding", flush=True)
sys.stdin.read()
"""


def test_a_held_port_is_refused_naming_the_holder(board):
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, board.port], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "holding"
        with pytest.raises(ArmError) as info:
            SerialArm(board.port, reset_wait=0.5, timeout=0.5)
        message = str(info.value)
        assert "in use by" in message and f"pid {holder.pid}" in message and "python" in message
    finally:
        holder.stdin.close()
        holder.wait(DEADLINE_S)
    arm = SerialArm(board.port, timeout=5.0)  # free again: it opens
    try:
        arm.read()
    finally:
        arm.close()
