"""``umirobot-edu share``: an arm served over RFC 2217, tested with separate processes on loopback.

The arm is the fake firmware of ``fake_board`` on a pty (in this process);
the share server runs as ``python -m umirobot_edu share PTY`` in a second
process, and clients in third processes use ``connect("rfc2217://...")``.
Every wait is on a condition with a generous deadline, never on timing.
"""
from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import textwrap
import threading

import pytest

from fake_board import PtyBoard
from umirobot_edu.arms import connect
from umirobot_edu.arms.base import ArmError
from umirobot_edu.arms.remote import BUSY_MESSAGE, _CommandFilter, _is_loopback

DEADLINE_S = 60

CLIENT = textwrap.dedent("""
    import sys, numpy as np
    from umirobot_edu import connect
    arm = connect(sys.argv[1], reset_wait=10.0)
    print("STATE", " ".join(str(v) for v in arm.read().servo_degrees), flush=True)
    if len(sys.argv) > 2:
        deg = [int(v) for v in sys.argv[2].split(",")]
        arm.set_targets(np.radians(deg[:5]), np.radians(deg[5]))
        while arm.read().servo_degrees.tolist() != deg:
            arm.wait_for_lines(1, timeout=5)
        print("AT TARGET", flush=True)
    sys.stdin.readline()   # keep sending (one command per status line) until killed or told
    arm.close()
    print("CLOSED", flush=True)
""")


class Lines:
    """Collects a process's output lines in a thread; wait for one with a deadline."""

    def __init__(self, stream):
        self.lines, self.cond = [], threading.Condition()
        threading.Thread(target=self._pump, args=(stream,), daemon=True).start()

    def _pump(self, stream):
        for line in stream:
            with self.cond:
                self.lines.append(line.rstrip("\n"))
                self.cond.notify_all()
        with self.cond:
            self.lines.append(None)  # end of stream
            self.cond.notify_all()

    def count(self, text):
        with self.cond:
            return sum(1 for l in self.lines if l and text in l)

    def wait_for(self, prefix, timeout=DEADLINE_S, skip=0):
        """The first line starting with ``prefix`` (after ``skip`` such lines); None if the stream ended."""
        def found():
            hits = [l for l in self.lines if l is not None and l.startswith(prefix)][skip:]
            if hits:
                return hits[0]
            return None if None in self.lines else False  # None: the stream ended without it

        with self.cond:
            line = self.cond.wait_for(lambda: found() is not False, timeout) and found()
        if line is False:
            raise AssertionError(f"no line starting with {prefix!r} within {timeout} s; got {self.lines}")
        return line


def python(*args, **kw):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, **kw)


@pytest.fixture
def board():
    b = PtyBoard()
    yield b
    b.close()


@pytest.fixture
def server(board):
    proc = python("-m", "umirobot_edu", "share", board.port, "--tcp-port", "0")
    out, err = Lines(proc.stdout), Lines(proc.stderr)
    line = out.wait_for("serving")
    assert line is not None, f"share server did not start: {err.lines}"
    url = line.split(" on ")[1].split(" ")[0]
    yield url, proc, err
    proc.send_signal(signal.SIGTERM)
    proc.wait(DEADLINE_S)


def client(url, degrees=None):
    args = ["-c", CLIENT, url] + ([",".join(str(d) for d in degrees)] if degrees else [])
    proc = python(*args)
    return proc, Lines(proc.stdout), Lines(proc.stderr)


def test_remote_client_second_client_refused_and_vanishing_client(board, server):
    url, server_proc, server_err = server
    assert url.startswith("rfc2217://127.0.0.1:")
    first = [10, -20, 30, -40, 50, 15]
    proc, out, err = client(url, first)
    assert out.wait_for("AT TARGET") is not None, err.lines
    assert board.target == first

    # a second client, while the first is connected, is refused with a message
    with pytest.raises(ArmError, match="BUSY: .*one client at a time"):
        connect(url, reset_wait=1.0)
    assert server_err.wait_for("refused a second client") is not None

    # the first client vanishes mid-session (it was sending a command per status line)
    gone_before = server_err.count("disconnected")
    proc.kill()
    proc.wait(DEADLINE_S)
    line = server_err.wait_for("client 127.0.0.1", skip=gone_before)  # the server noticed
    assert "disconnected" in line and "holds its last target" in line
    assert int(re.search(r"\((\d+) commands forwarded", line).group(1)) > 0
    board.wait_lines(30)
    assert board.target == first and board.q == first  # the arm holds its last target
    assert board.rejected == []  # no half-sent command reached the firmware

    # the server is ready for a new client at once; it sees the held pose
    second = [-5, 5, -5, 5, -5, 5]
    proc2, out2, err2 = client(url, second)
    state = out2.wait_for("STATE")
    assert state is not None, err2.lines
    assert [int(v) for v in state.split()[1:]] == first
    assert out2.wait_for("AT TARGET") is not None, err2.lines
    proc2.stdin.write("\n")
    proc2.stdin.flush()
    assert out2.wait_for("CLOSED") is not None
    proc2.wait(DEADLINE_S)
    assert board.target == second and board.rejected == []
    assert server_proc.poll() is None


def test_partial_and_invalid_commands_never_reach_the_arm(board, server):
    url, _, server_err = server
    port = int(url.rsplit(":", 1)[1])
    # a raw client (no RFC 2217 negotiation): a valid line, an out-of-range one, garbage, half a line
    with socket.create_connection(("127.0.0.1", port), timeout=DEADLINE_S) as sock:
        sock.sendall(b"1 2 3 4 5 6\n100 0 0 0 0 0\n1.5 2 3 4 5 6\nhello\n7 8 9")
        board.wait_for(lambda: board.target == [1, 2, 3, 4, 5, 6], "the valid command")
    line = server_err.wait_for("client 127.0.0.1")  # disconnected: the half line is forgotten
    assert "1 commands forwarded, 3 dropped" in line
    with socket.create_connection(("127.0.0.1", port), timeout=DEADLINE_S) as sock:
        sock.sendall(b"0 0 0 0 0 0\n")  # would read "7 8 90 0 0 0 0 0" if the half line were kept
        board.wait_for(lambda: board.target == [0] * 6, "the second client's command")
    assert board.commands == [b"1 2 3 4 5 6\n", b"0 0 0 0 0 0\n"]
    assert board.rejected == []


def test_bind_beyond_loopback_warns(board):
    proc = python("-m", "umirobot_edu", "share", board.port, "--tcp-port", "0", "--bind", "0.0.0.0")
    out, err = Lines(proc.stdout), Lines(proc.stderr)
    try:
        assert out.wait_for("serving") is not None, err.lines
        warning = err.wait_for("WARNING")
        assert "anyone who can reach this address" in warning and "move the arm" in warning
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(DEADLINE_S)
    assert proc.returncode == 0


def test_default_bind_is_loopback_without_warning(board, server):
    url, _, server_err = server
    assert "127.0.0.1" in url
    assert not any(l and "WARNING" in l for l in server_err.lines)


def test_lost_serial_port_stops_the_server_with_a_message(board, server):
    url, proc, err = server
    board.close()  # the pty's board side goes away: like a pulled USB cable
    assert proc.wait(DEADLINE_S) == 1
    assert err.wait_for("share server stopped: lost the arm's serial port") is not None


def test_share_the_emulated_board_and_a_client_that_vanishes():
    """Our firmware on the emulated UNO behind the share: the held target is the firmware's own."""
    import shutil
    from pathlib import Path

    from conftest import require_tool

    require_tool(shutil.which("avr-g++") is not None and Path("/usr/include/simavr/sim_avr.h").is_file()
                 and shutil.which("cc") is not None, "the AVR toolchain and simavr",
                 "apt-get install -y gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev")
    proc = python("-m", "umirobot_edu", "share", "emulated", "--tcp-port", "0")
    out, err = Lines(proc.stdout), Lines(proc.stderr)
    try:
        line = out.wait_for("serving", timeout=300)  # may build the firmware first
        assert line is not None, err.lines
        url = line.split(" on ")[1].split(" ")[0]
        target = [12, -7, 20, 0, -30, 40]
        c1, out1, err1 = client(url, target)
        assert out1.wait_for("AT TARGET") is not None, err1.lines
        c1.kill()
        c1.wait(DEADLINE_S)
        c2, out2, err2 = client(url)
        state = out2.wait_for("STATE")
        assert state is not None, err2.lines
        assert [int(v) for v in state.split()[1:]] == target  # the firmware held the last command
        c2.stdin.write("\n")
        c2.stdin.flush()
        assert out2.wait_for("CLOSED") is not None
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(DEADLINE_S)


def test_missing_port_is_reported():
    proc = python("-m", "umirobot_edu", "share", "/dev/does-not-exist", "--tcp-port", "0")
    _, err = proc.communicate(timeout=DEADLINE_S)
    assert proc.returncode == 1 and "cannot open the arm's serial port" in err


def test_command_filter_and_loopback_check():
    f = _CommandFilter()
    assert f.feed(b"1 2 3 4 5 6\r\n-90 90 0 0 0 0") == [b"1 2 3 4 5 6\n"]
    assert f.feed(b"\n") == [b"-90 90 0 0 0 0\n"]
    assert f.feed(b"91 0 0 0 0 0\n") == [] and f.dropped == 1
    assert f.feed(b"x" * 100) == [] and f.buffer == b""
    assert _is_loopback("127.0.0.1") and _is_loopback("::1") and _is_loopback("localhost")
    assert not _is_loopback("0.0.0.0") and not _is_loopback("192.168.1.4")
    assert BUSY_MESSAGE.strip().startswith(b"BUSY")
