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

import numpy as np
import pytest
from state_checks import assert_states_cannot_be_corrupted
from fake_board import PtyBoard
from hypothesis import given, settings
from hypothesis import strategies as st
from waiting import wait_until

from umirobot_edu.arms import connect
from umirobot_edu.arms.base import ArmError
from umirobot_edu.arms.remote.cli import BUSY_MESSAGE, is_loopback
from umirobot_edu.arms.remote.guard import CommandFilter
from umirobot_edu.arms.remote.token import split_token, token_line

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


def port_of(url):
    return int(split_token(url)[0].rsplit(":", 1)[1])


def hello(url):
    """What a raw client sends first: the token line from the share's URL."""
    return token_line(split_token(url)[1])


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
    port = port_of(url)
    # a raw client (no RFC 2217 negotiation): a valid line, an out-of-range one, garbage, half a line
    with socket.create_connection(("127.0.0.1", port), timeout=DEADLINE_S) as sock:
        sock.sendall(hello(url) + b"1 2 3 4 5 6\n100 0 0 0 0 0\n1.5 2 3 4 5 6\nhello\n7 8 9")
        board.wait_for(lambda: board.target == [1, 2, 3, 4, 5, 6], "the valid command")
    line = server_err.wait_for("client 127.0.0.1")  # disconnected: the half line is forgotten
    assert "1 commands forwarded, 3 dropped" in line
    with socket.create_connection(("127.0.0.1", port), timeout=DEADLINE_S) as sock:
        sock.sendall(hello(url) + b"0 0 0 0 0 0\n")  # would read "7 8 90 0 0 0 0 0" if the half line were kept
        board.wait_for(lambda: board.target == [0] * 6, "the second client's command")
    assert board.commands == [b"1 2 3 4 5 6\n", b"0 0 0 0 0 0\n"]
    assert board.rejected == []


def test_a_clients_burst_reaches_the_original_firmware_one_command_per_status_line():
    from umirobot_edu.arms.firmware.model import ORIGINAL_FIRMWARE

    board = PtyBoard(behaviour=ORIGINAL_FIRMWARE)  # a 64-byte receive buffer that a burst overflows
    proc = python("-m", "umirobot_edu", "share", board.port, "--tcp-port", "0")
    err = Lines(proc.stderr)
    try:
        url = Lines(proc.stdout).wait_for("serving").split(" on ")[1].split(" ")[0]
        burst = b"".join(f"{k % 40} {-(k % 40)} 0 0 0 0\n".encode() for k in range(60)) + b"12 -7 3 0 0 0\n"
        assert len(burst) > 10 * 64
        with socket.create_connection(("127.0.0.1", port_of(url)), timeout=DEADLINE_S) as sock:
            sock.sendall(hello(url) + burst)  # a held-up client's backlog, all at once
            board.wait_for(lambda: board.target == [12, -7, 3, 0, 0, 0], "the burst's last command")
        line = err.wait_for("client 127.0.0.1")
        assert "61 commands forwarded, 0 dropped" in line, line
        superseded = int(re.search(r"(\d+) superseded", line).group(1))
        assert superseded > 0 and len(board.commands) == 61 - superseded  # one per status line, the latest
        assert board.firmware.lost_bytes == 0 and board.rejected == []
        gaps = [b - a for (a, _), (b, _) in zip(board.arrivals, board.arrivals[1:])]
        assert all(data.count(b"\n") <= 1 for _, data in board.arrivals), "two commands in one write"
        assert not gaps or min(gaps) > 0.5 * board.period
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(DEADLINE_S)
        board.close()


@pytest.mark.parametrize("address", ["0.0.0.0", "192.168.1.4", "::", "example.org"])
def test_bind_beyond_loopback_is_refused(board, address):
    """Loopback only: another address is refused before anything listens (SSH brings the far side in)."""
    proc = python("-m", "umirobot_edu", "share", board.port, "--tcp-port", "0", "--bind", address)
    out, err = proc.communicate(timeout=DEADLINE_S)
    assert proc.returncode == 2 and "serving" not in out
    assert "--bind must be a loopback address" in err and "SSH tunnel" in err
    from umirobot_edu.arms.remote.server import ShareServer

    with pytest.raises(ValueError, match="loopback only"):
        ShareServer(board.port, tcp_port=0, bind=address)


def test_default_bind_is_loopback_without_warning(board, server):
    url, _, server_err = server
    assert url.startswith("rfc2217://127.0.0.1:")
    assert not any(l and "WARNING" in l for l in server_err.lines)


def test_a_remote_arms_readings_cannot_be_changed_under_another_caller(board, server):
    from umirobot_edu import connect

    url, _, _ = server
    with connect(url, reset_wait=10.0) as arm:
        assert_states_cannot_be_corrupted(arm)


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
    f = CommandFilter()
    assert f.feed(b"1 2 3 4 5 6\r\n-90 90 0 0 0 0") == [b"1 2 3 4 5 6\n"]
    assert f.feed(b"\n") == [b"-90 90 0 0 0 0\n"]
    assert f.feed(b"91 0 0 0 0 0\n") == [] and f.dropped == 1
    assert f.feed(b"x" * 100) == [] and f.buffer == b""
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost") and is_loopback("127.0.0.2")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.4") and not is_loopback("::")
    assert BUSY_MESSAGE.strip().startswith(b"BUSY")


def test_help_points_at_the_one_ssh_guide():
    from pathlib import Path

    from umirobot_edu.arms.remote.cli import GUIDE

    proc = python("-m", "umirobot_edu", "share", "--help")
    out, _ = proc.communicate(timeout=DEADLINE_S)
    assert GUIDE in "".join(out.split())  # argparse may wrap the path
    guide = Path(__file__).resolve().parents[1] / GUIDE
    assert "ssh -N -L 2217:127.0.0.1:2217" in guide.read_text()  # the steps live there, once


# -- any client is dropped alone ---------------------------------------------------------------
IAC, SB, SE, WILL = 255, 250, 240, 251


def sub(*payload):
    """IAC SB payload IAC SE, with payload given as integers (0xFF already doubled where meant)."""
    return bytes([IAC, SB, *payload, IAC, SE])


#: One bad packet each. Fed to pyserial's PortManager directly, six of them raise (struct.error,
#: KeyError, TypeError), which stopped the old server for everyone.
BAD_PACKETS = {
    "SET-BAUDRATE with 1 byte": sub(44, 1, 0),
    "SET-BAUDRATE with no value": sub(44, 1),
    "SET-PARITY 9": sub(44, 3, 9),
    "SET-STOPSIZE 7": sub(44, 4, 7),
    "SET-DATASIZE 200": sub(44, 2, 200),
    "SET-MODEMSTATE-MASK without value": sub(44, 11),
    "PURGE-DATA 0": sub(44, 12, 0),
    "unknown COM-PORT-OPTION command 99": sub(44, 99, 1),
    "a server's command from a client": sub(44, 101, 0, 0, 0, 0),
    "another telnet option's subnegotiation": sub(24, 1),
    "IAC NOP inside a subnegotiation": bytes([IAC, SB, 44, 3, IAC, 241, 1, IAC, SE]),
    "over-long subnegotiation": sub(44, 1, *([7] * 100)),
    "SE without SB": bytes([IAC, SE]),
}


def raw_client_then_proper_client(url, board, server_err, payload, expect_in_log):
    port = port_of(url)
    before = server_err.count("client 127.0.0.1")
    with socket.create_connection(("127.0.0.1", port), timeout=DEADLINE_S) as sock:
        sock.sendall(hello(url) + payload)
        # the stream goes on after the packet: a command after it still reaches the arm
        sock.sendall(b"1 2 3 4 5 6\n")
        board.wait_for(lambda: board.target == [1, 2, 3, 4, 5, 6], "the command after the bad packet")
    line = server_err.wait_for("client 127.0.0.1", skip=before)
    assert expect_in_log in line, line
    arm = connect(url, reset_wait=5.0)  # the next client is served at once
    try:
        assert arm.read().servo_degrees.tolist() in ([1, 2, 3, 4, 5, 6], board.q)
        arm.set_targets(np.radians([3, 0, 0, 0, 0]), 0.0)
        board.wait_for(lambda: board.target == [3, 0, 0, 0, 0, 0], "the proper client's command")
    finally:
        arm.close()
    assert board.rejected == []


@pytest.mark.parametrize("name", list(BAD_PACKETS))
def test_a_bad_telnet_packet_is_dropped_and_the_next_client_served(board, server, name):
    url, proc, server_err = server
    raw_client_then_proper_client(url, board, server_err, BAD_PACKETS[name], "1 bad telnet packets dropped")
    assert proc.poll() is None and server_err.count("share server stopped") == 0


def test_an_option_flood_drops_that_client_only(board, server):
    url, proc, server_err = server
    port = port_of(url)
    with socket.create_connection(("127.0.0.1", port), timeout=DEADLINE_S) as sock:
        try:
            sock.sendall(bytes([IAC, WILL, 99]) * 2000)
        except OSError:
            pass  # the server may already have closed it
        line = server_err.wait_for("dropped the client 127.0.0.1")
        assert "TelnetFlood" in line
        sock.settimeout(DEADLINE_S)
        try:
            while sock.recv(4096):  # the server's answers, then the end of the connection
                pass
        except ConnectionResetError:
            pass
    arm = connect(url, reset_wait=5.0)
    arm.read()
    arm.close()
    assert proc.poll() is None


def test_an_exception_in_a_session_drops_that_client_only(board, monkeypatch):
    from umirobot_edu.arms.remote import server as share_server
    from umirobot_edu.arms.remote.server import ShareServer

    class Exploding(CommandFilter):
        def feed(self, data):
            if b"boom" in data:
                raise RuntimeError("a bug in the session")
            return super().feed(data)

    monkeypatch.setattr(share_server, "CommandFilter", Exploding)
    logs = []
    with ShareServer(board.port, tcp_port=0, log=logs.append) as srv:
        port = srv.address[1]
        with socket.create_connection(("127.0.0.1", port), timeout=DEADLINE_S) as sock:
            sock.sendall(hello(srv.url) + b"boom\n")
            sock.settimeout(DEADLINE_S)
            while sock.recv(4096):
                pass  # closed by the server
        wait_until(lambda: srv.clients_dropped == 1, "the server to drop the client")
        assert srv.error is None and not srv.stopping
        assert any("dropped the client" in l and "a bug in the session" in l for l in logs)
        arm = connect(srv.url, reset_wait=5.0)
        try:
            arm.set_targets(np.radians([0, 4, 0, 0, 0]), 0.0)
            board.wait_for(lambda: board.target == [0, 4, 0, 0, 0, 0], "the next client's command")
        finally:
            arm.close()
    srv.stop()  # twice is fine


# -- the filter, against pyserial's PortManager -----------------------------------------------------
class FakePort:
    baudrate, bytesize, parity, stopbits, xonxoff, rtscts, dsrdtr = 115200, 8, "N", 1, False, False, False
    dtr = rts = break_condition = False
    cts = dsr = ri = cd = False


class Sink:
    def __init__(self):
        self.data = bytearray()

    def write(self, data):
        self.data += data


def test_valid_packets_pass_unchanged_and_bad_ones_not_at_all():
    from serial import rfc2217

    from umirobot_edu.arms.remote.rfc2217_filter import TelnetFilter, validate_com_port_option

    good = [sub(44, 1, 0, 1, 0xC2, 0), sub(44, 2, 8), sub(44, 3, 1), sub(44, 4, 1), sub(44, 5, 1),
            sub(44, 7), sub(44, 12, 3), sub(44, 11, 255, 255), bytes([IAC, WILL, 44])]
    # SET-MODEMSTATE-MASK 0xFF travels doubled (IAC IAC) and is one value byte
    assert validate_com_port_option(bytes([44, 11, 255]))
    for packet in good:
        assert TelnetFilter().feed(packet) == packet, packet
    for name, packet in BAD_PACKETS.items():
        f = TelnetFilter()
        assert f.feed(packet + b"ok") == b"ok", name
        assert f.dropped_packets == 1, name
    # data 0xFF stays escaped; a packet split over many reads is one packet
    f = TelnetFilter()
    assert f.feed(b"a\xff\xffb") == b"a\xff\xffb"
    packet = sub(44, 1, 0, 1, 0xC2, 0)
    assert b"".join(f.feed(packet[i:i + 1]) for i in range(len(packet))) == packet
    # pyserial's own client's opening bytes pass as they are
    assert f.feed(rfc2217.IAC + rfc2217.DO + rfc2217.COM_PORT_OPTION) == b"\xff\xfd\x2c"


@given(st.binary(max_size=300), st.lists(st.sampled_from(list(BAD_PACKETS.values())), max_size=4))
@settings(max_examples=300, deadline=None)
def test_port_manager_never_raises_on_filtered_garbage(noise, packets):
    from serial import rfc2217

    from umirobot_edu.arms.remote.guard import GuardedPort
    from umirobot_edu.arms.remote.rfc2217_filter import TelnetFilter

    manager = rfc2217.PortManager(GuardedPort(FakePort()), Sink())
    f = TelnetFilter(clock=lambda: 0.0)
    stream = noise + b"".join(packets)
    try:
        for i in range(0, len(stream), 7):
            list(manager.filter(f.feed(stream[i:i + 7])))
    except Exception as exc:  # only a flood may end it, and that is the server's cue to drop the client
        from umirobot_edu.arms.remote.rfc2217_filter import TelnetFlood

        assert isinstance(exc, TelnetFlood), repr(exc)


# -- round trips -------------------------------------------------------------------------------
def test_round_trip_s_of_a_shared_arm_and_none_for_a_local_one(board):
    from umirobot_edu.arms.remote.round_trip import RoundTripProbe, share_address
    from umirobot_edu.arms.remote.server import ShareServer

    local_board = PtyBoard()
    with ShareServer(board.port, tcp_port=0) as srv:
        arm = connect(srv.url, reset_wait=5.0)
        local = connect(local_board.port, reset_wait=5.0)
        try:
            assert local.round_trip_s() is None
            rtt = arm.round_trip_s()
            for _ in range(100):  # the first call waits 0.5 s for the first answer
                if rtt is not None:
                    break
                board.wait_lines(1)
                rtt = arm.round_trip_s()
            assert rtt is not None and 0 < rtt < 1.0
            # the probe is not a client: it takes nobody's place
            assert srv.clients_served == 1 and srv.clients_refused == 0
            arm.set_targets(np.radians([0, 0, 6, 0, 0]), 0.0)
            board.wait_for(lambda: board.target == [0, 0, 6, 0, 0, 0], "commands while probing")
            probe = RoundTripProbe(srv.url)
            assert 0 < probe.measure() < 1.0
            probe.close()
            assert probe.measure() is None
        finally:
            arm.close()
            local.close()
            local_board.close()
        assert arm.round_trip_s() is None  # closed
    with pytest.raises(ValueError, match="rfc2217://HOST:PORT"):
        share_address("socket://127.0.0.1:2217")


def test_a_bad_probe_line_closes_the_probe_only(board):
    from umirobot_edu.arms.remote.round_trip import RoundTripProbe
    from umirobot_edu.arms.remote.server import ShareServer

    logs = []
    with ShareServer(board.port, tcp_port=0, log=logs.append) as srv:
        with socket.create_connection(srv.address, timeout=DEADLINE_S) as sock:
            sock.sendall(b"UMIROBOT-PROBE " + srv.token.encode() + b"\nUMIROBOT-PING 1\nUMIROBOT-PING x\n")
            sock.settimeout(DEADLINE_S)
            got = b""
            while True:
                chunk = sock.recv(256)
                if not chunk:
                    break
                got += chunk
        assert got == b"UMIROBOT-PONG 1\n"
        wait_until(lambda: any("round-trip probe sent" in l for l in logs), "the dropped probe in the log")
        assert RoundTripProbe(srv.url).measure() is not None
        assert srv.clients_served == 0 and not srv.stopping
    # a server that does not answer pings (not an umirobot-edu share): no round trip, no hang
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen(1)
        probe = RoundTripProbe(f"rfc2217://127.0.0.1:{silent.getsockname()[1]}?token=abcdefgh12", timeout_s=0.2)
        assert probe.measure() is None
        probe.close()


# -- peers on the same machine cannot lock the owner out (issue 23) ------------------------------
def _held_until_closed(sock: socket.socket) -> bytes:
    """Everything the share sends ``sock`` until it closes it (the test's DEADLINE_S at most)."""
    sock.settimeout(DEADLINE_S)
    got = b""
    while chunk := sock.recv(4096):
        got += chunk
    return got


def test_tokenless_pingers_and_silent_peers_never_take_the_owners_connection(board):
    from umirobot_edu.arms.remote.round_trip import PING_DENIED, RoundTripProbe
    from umirobot_edu.arms.remote.server import AUTH_S, MAX_PENDING, ShareServer

    with ShareServer(board.port, tcp_port=0, log=lambda _: None) as srv:
        # 8 old-style pingers (no token) and more silent peers than the unauthenticated pool holds
        pingers = []
        for i in range(8):
            pingers.append(socket.create_connection(srv.address, timeout=DEADLINE_S))
            pingers[-1].sendall(b"UMIROBOT-PING %d\n" % i)
        silent = [socket.create_connection(srv.address, timeout=DEADLINE_S) for _ in range(MAX_PENDING + 4)]
        try:
            # the owner connects three times while the peers keep reconnecting: served every time
            for degrees in (5, 6, 7):
                arm = connect(srv.url, reset_wait=5.0)
                try:
                    arm.set_targets(np.radians([0, 0, 0, degrees, 0]), 0.0)
                    board.wait_for(lambda: board.target == [0, 0, 0, degrees, 0, 0], "the owner's command")
                    assert RoundTripProbe(srv.url).measure() is not None  # the owner's own probe is answered
                finally:
                    arm.close()
                silent.append(socket.create_connection(srv.address, timeout=DEADLINE_S))
            assert srv.clients_served == 3 and board.commands  # no peer's byte reached the arm
            # every pinger was told DENIED and closed; no silent peer outlived its 2 s (or was made room for)
            for sock in pingers:
                assert _held_until_closed(sock) == PING_DENIED
            for sock in silent:
                assert b"22." not in _held_until_closed(sock)  # closed, never shown a status line
            assert srv.probes_denied == 8 and srv.connections_evicted >= 4
            assert AUTH_S <= 2.0
        finally:
            for sock in pingers + silent:
                sock.close()


def test_a_silent_connection_is_refused_two_seconds_after_it_connected(board):
    """Refused (told DENIED) at AUTH_S; then it is only the first connection closed to make room for a new one."""
    import time

    from umirobot_edu.arms.remote.server import AUTH_S, ShareServer
    from umirobot_edu.arms.remote.token import DENIED_MESSAGE

    with ShareServer(board.port, tcp_port=0, log=lambda _: None) as srv:
        with socket.create_connection(srv.address, timeout=DEADLINE_S) as sock:
            start = time.monotonic()
            sock.settimeout(DEADLINE_S)
            got = b""
            while DENIED_MESSAGE.strip() not in got and (chunk := sock.recv(4096)):
                got += chunk
            waited = time.monotonic() - start
        assert DENIED_MESSAGE.strip() in got
        # not before its 2 s (it might be a slow tunnel); not long after (the machine may be busy)
        assert AUTH_S - 0.1 <= waited < AUTH_S + 10.0, waited
        wait_until(lambda: srv.clients_denied == 1, "the silent peer counted as denied")


# -- only its owner: the token ------------------------------------------------------------------
def test_a_client_without_the_token_is_denied_and_the_next_one_served(board):
    from umirobot_edu.arms.remote.server import ShareServer
    from umirobot_edu.arms.remote.token import DENIED_MESSAGE

    logs = []
    with ShareServer(board.port, tcp_port=0, log=logs.append, token="owner-secret-1234") as srv:
        assert srv.url == srv.bare_url + "?token=owner-secret-1234"
        for first in (b"1 2 3 4 5 6\n", token_line("a-wrong-guess-0000") + b"1 2 3 4 5 6\n", b"x" * 200):
            with socket.create_connection(srv.address, timeout=DEADLINE_S) as sock:
                sock.sendall(first)
                sock.settimeout(DEADLINE_S)
                got = b""
                while DENIED_MESSAGE.strip() not in got and (chunk := sock.recv(4096)):
                    got += chunk
            assert DENIED_MESSAGE.strip() in got and b"22." not in got  # no status line, only the refusal
        wait_until(lambda: srv.clients_denied == 3, "three denied clients")
        assert board.commands == [] and srv.clients_served == 0
        assert sum("refused a client" in l and "token" in l for l in logs) == 3
        # pyserial with a wrong token: connect() names the refusal
        with pytest.raises(ArmError, match="DENIED: .*token"):
            connect(srv.bare_url, token="a-wrong-guess-0000", reset_wait=2.0)
        with pytest.raises(ArmError, match="DENIED"):
            connect(srv.bare_url, reset_wait=2.0)
        # the owner, with the token as an argument or in the URL, is served at once
        for degrees, opened in ((7, lambda: connect(srv.bare_url, token=srv.token, reset_wait=5.0)),
                                (8, lambda: connect(srv.url, reset_wait=5.0))):
            arm = opened()
            try:
                arm.set_targets(np.radians([0, 0, 0, degrees, 0]), 0.0)
                board.wait_for(lambda: board.target == [0, 0, 0, degrees, 0, 0], "the owner's command")
            finally:
                arm.close()
        assert not srv.stopping and srv.error is None


def test_token_urls_and_bad_tokens():
    from umirobot_edu.arms.remote.token import TokenCheck, TokenRefused, new_token, with_token

    assert split_token("rfc2217://127.0.0.1:2217?token=abcdefgh12") == ("rfc2217://127.0.0.1:2217", "abcdefgh12")
    assert split_token("rfc2217://h:1?logging=debug&token=abcdefgh12") == ("rfc2217://h:1?logging=debug",
                                                                          "abcdefgh12")
    assert split_token("/dev/ttyACM0") == ("/dev/ttyACM0", None) and split_token("COM3") == ("COM3", None)
    assert with_token("rfc2217://h:1?token=old-token-1", "new-token-2") == "rfc2217://h:1?token=new-token-2"
    assert len(new_token()) >= 20 and new_token() != new_token()
    for bad in ("short", "x" * 65, "has space 123", "semi;colon;12"):
        with pytest.raises(ValueError, match="8 to 64"):
            token_line(bad)
    with pytest.raises(ValueError, match="token= is for an 'rfc2217"):
        connect("/dev/ttyACM0", token="abcdefgh12")
    check = TokenCheck("abcdefgh12")
    assert check.feed(b"UMIROBOT-TOKEN abc") is None
    assert check.feed(b"defgh12\r\n1 2 3") == b"1 2 3" and check.accepted
    with pytest.raises(TokenRefused, match="wrong token"):
        TokenCheck("abcdefgh12").feed(b"UMIROBOT-TOKEN abcdefgh13\n")
