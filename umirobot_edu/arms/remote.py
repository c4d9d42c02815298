"""Share an arm over the network: ``umirobot-edu share PORT`` serves it over RFC 2217.

The computer wired to the arm runs::

    umirobot-edu share /dev/ttyACM0            # or COM3, or "emulated"

and a notebook anywhere the TCP port can be reached opens it like a local arm::

    arm = connect("rfc2217://127.0.0.1:2217")

RFC 2217 is telnet carrying a serial port; pyserial speaks both ends (the
server side is :class:`serial.rfc2217.PortManager`).

What the server guarantees
--------------------------
* **Loopback only by default.** It binds to 127.0.0.1. Another address needs
  an explicit ``--bind ADDRESS`` and prints a warning: whoever reaches that
  address can move the arm (there is no password in RFC 2217).
* **One client at a time.** A second client is refused: it receives a line
  ``BUSY: ...`` instead of status lines (``connect`` reports it) and is
  disconnected.
* **Only complete, valid commands reach the arm.** Commands from the client
  are collected line by line and forwarded only when they are exactly six
  integers within -90..90 ending in ``\\n``; anything else is dropped. A
  client that vanishes mid-line (killed, network lost) therefore cannot leave
  half a command that would corrupt the next one.
* **A vanished client leaves the arm at its last safe target.** The firmware
  keeps its last command; the server sends nothing on a disconnect and
  accepts the next client at once. A silent network (no FIN) is noticed by
  TCP keep-alive and the send timeout within ~15 s.
* **The client cannot reconfigure or reset the board.** Baud rate, framing,
  DTR/RTS (DTR resets an UNO) and buffer purges are the server's: the client
  is told the real settings (115200 8N1), and a client asking for another
  baud rate gets an error from pyserial.

Reaching it from far away: an SSH tunnel, step by step
------------------------------------------------------
The intercontinental demo (Japan -> Bangladesh) tunnelled the commands over
SSH. The server stays bound to 127.0.0.1; SSH carries the traffic,
encrypted and authenticated by SSH keys. Roles: the *arm computer* has the
kit on USB; the *operator* runs the notebook; a *relay* is any machine both
can SSH into (a cloud VM) when neither can reach the other directly.

1. On the arm computer: ``umirobot-edu share /dev/ttyACM0`` (Windows:
   ``COM3``). It prints ``serving ... on rfc2217://127.0.0.1:2217``.
2. Direct case (the operator can SSH into the arm computer)::

       ssh -N -L 2217:127.0.0.1:2217 student@arm-computer

   ``-L`` makes port 2217 on the operator's machine lead to port 2217 on the
   arm computer's loopback. ``-N``: no remote shell, just the tunnel.
3. Relay case (both behind NAT). On the arm computer, push the port to the
   relay::

       ssh -N -R 2217:127.0.0.1:2217 student@relay.example.org

   and on the operator's machine, pull it from the relay::

       ssh -N -L 2217:127.0.0.1:2217 student@relay.example.org

   ``-R`` binds on the relay's loopback only (sshd's default
   ``GatewayPorts no``), so the arm is not exposed on the relay's public
   address.
4. On the operator's machine: ``arm = connect("rfc2217://127.0.0.1:2217")``
   and run the teleoperation loop; ``Teleoperation.latency`` shows the round
   trip through the tunnel.
5. Stop with Ctrl-C in each terminal. The arm keeps its last target.

Keep-alive for long sessions: add ``-o ServerAliveInterval=15`` to the ssh
commands. Windows 10/11 ship the same ``ssh`` client.
"""
from __future__ import annotations

import argparse
import ipaddress
import signal
import socket
import sys
import threading
import time
from typing import Callable

import serial
from serial import rfc2217

from .protocol import BAUDRATE, ProtocolError, decode_command, encode_command

__all__ = ["ShareServer", "RoundTripProbe", "round_trip_probe", "cli", "DEFAULT_TCP_PORT", "BUSY_MESSAGE"]

DEFAULT_TCP_PORT = 2217
BUSY_MESSAGE = (
    b"\r\nBUSY: this umirobot-edu share serves another client; one client at a time. Try later.\r\n"
)
#: A command line is ~25 bytes; a longer run without '\n' is garbage.
_MAX_COMMAND_BYTES = 64
#: How long a refused client is kept (receiving BUSY lines) before it is disconnected.
_REFUSE_HOLD_S = 10.0
#: A client that does not take data for this long is considered gone.
_SEND_TIMEOUT_S = 5.0
_POLL_S = 0.05
#: A new connection waits this long for the previous client to finish leaving before it is refused.
_RECONNECT_GRACE_S = 1.0


class _GuardedPort:
    """The real port as the RFC 2217 PortManager sees it: settings, lines and purges are the server's.

    Reads of the settings give the real values; writes are ignored (so the
    client is told 115200 8N1 whatever it asked). Modem lines that a device
    cannot report (ptys) read as inactive instead of raising.
    """

    _SETTINGS = ("baudrate", "bytesize", "parity", "stopbits", "xonxoff", "rtscts", "dsrdtr",
                 "dtr", "rts", "break_condition")

    def __init__(self, port: serial.SerialBase) -> None:
        object.__setattr__(self, "_port", port)

    def __getattr__(self, name):
        if name in ("cts", "dsr", "ri", "cd"):
            try:
                return bool(getattr(self._port, name))
            except (OSError, serial.SerialException, NotImplementedError, AttributeError):
                return False
        return getattr(self._port, name)

    def __setattr__(self, name, value) -> None:
        if name in self._SETTINGS:
            return  # the client does not reconfigure or reset the arm
        raise AttributeError(f"the shared port does not let clients set {name!r}")

    def reset_input_buffer(self) -> None:  # purges: the server drains the port itself
        pass

    def reset_output_buffer(self) -> None:
        pass


class _Connection:
    """What PortManager needs: a thread-safe ``write`` to the client's socket."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.lock = threading.Lock()

    def write(self, data: bytes) -> None:
        with self.lock:
            self.sock.sendall(data)


class _CommandFilter:
    """Client bytes -> complete, valid command lines (canonical encoding); the rest is dropped."""

    def __init__(self) -> None:
        self.buffer = bytearray()
        self.dropped = 0
        self.forwarded = 0

    def feed(self, data: bytes) -> list[bytes]:
        out = []
        self.buffer += data
        while True:
            end = self.buffer.find(b"\n")
            if end < 0:
                break
            line = bytes(self.buffer[: end + 1])
            del self.buffer[: end + 1]
            try:
                out.append(encode_command(decode_command(line)))  # six ints, each -90..90
                self.forwarded += 1
            except (ProtocolError, ValueError):
                self.dropped += 1
        if len(self.buffer) > _MAX_COMMAND_BYTES:
            self.buffer.clear()
            self.dropped += 1
        return out


def _is_loopback(address: str) -> bool:
    if address == "localhost":
        return True
    try:
        return ipaddress.ip_address(address).is_loopback
    except ValueError:
        return False


class ShareServer:
    """Serve one serial port to one RFC 2217 client at a time.

    Parameters
    ----------
    port : str or serial.SerialBase
        Device, pyserial URL, or an open pyserial port.
    tcp_port : int
        TCP port to listen on (0: any free port; see :attr:`address`).
    bind : str
        Address to listen on; 127.0.0.1 unless you mean otherwise.
    log : callable
        Where messages go (default: standard error).
    """

    def __init__(self, port, tcp_port: int = DEFAULT_TCP_PORT, bind: str = "127.0.0.1",
                 log: Callable[[str], None] | None = None) -> None:
        self.log = log or (lambda text: print(text, file=sys.stderr, flush=True))
        if isinstance(port, serial.SerialBase):
            self.serial, self.port_name = port, port.portstr
        else:
            try:
                self.serial = serial.serial_for_url(port, baudrate=BAUDRATE, timeout=_POLL_S)
            except (serial.SerialException, OSError, ValueError) as exc:
                raise OSError(f"cannot open the arm's serial port {port!r}: {exc}") from exc
            self.port_name = port
        self._guarded = _GuardedPort(self.serial)
        family = socket.AF_INET6 if ":" in bind else socket.AF_INET
        self._listener = socket.socket(family, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._listener.bind((bind, int(tcp_port)))
        except OSError as exc:
            self._listener.close()
            self.serial.close()
            raise OSError(f"cannot listen on {bind}:{tcp_port}: {exc} (is another share running?)") from exc
        self._listener.listen(4)
        self._listener.settimeout(_POLL_S * 4)
        self.address = self._listener.getsockname()[:2]
        self._lock = threading.Lock()
        self._client: _Connection | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.error: BaseException | None = None
        #: counters, for tests and the log
        self.clients_served = 0
        self.clients_refused = 0
        self.commands_forwarded = 0
        self.commands_dropped = 0

    @property
    def url(self) -> str:
        host, port = self.address
        return f"rfc2217://{host}:{port}"

    @property
    def client_connected(self) -> bool:
        with self._lock:
            return self._client is not None

    # -- running ---------------------------------------------------------------
    def start(self) -> "ShareServer":
        """Run the server in background threads (see :meth:`stop`)."""
        for target, name in ((self._accept_loop, "accept"), (self._serial_loop, "serial reader")):
            t = threading.Thread(target=self._guard(target), name=f"ShareServer {name}", daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def _guard(self, target):
        def run():
            try:
                target()
            except BaseException as exc:  # recorded and shown, never lost with the thread
                if not self._stop.is_set():
                    self.error = exc
                    self.log(f"share server stopped: {exc}")
                    self._stop.set()
        return run

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the server stops (Ctrl-C, :meth:`stop`, or a lost serial port)."""
        return self._stop.wait(timeout)

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=5.0)
        with self._lock:
            client, self._client = self._client, None
        if client is not None:
            _close_socket(client.sock)
        self._listener.close()
        try:
            self.serial.close()
        except (serial.SerialException, OSError):
            pass

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # -- threads -----------------------------------------------------------------
    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                sock, peer = self._listener.accept()
            except socket.timeout:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                raise
            _tune_socket(sock)
            # a client that reconnects at once (pyserial retrying an open) may still be leaving
            deadline = time.monotonic() + _RECONNECT_GRACE_S
            while self.client_connected and time.monotonic() < deadline and not self._stop.is_set():
                time.sleep(_POLL_S / 5)
            with self._lock:
                busy = self._client is not None
                if not busy:
                    self._client = _Connection(sock)
                    connection = self._client
            if busy:
                self.clients_refused += 1
                self.log(f"refused a second client from {peer[0]}:{peer[1]}: one client at a time")
                threading.Thread(target=self._refuse, args=(sock,), daemon=True, name="ShareServer refuse").start()
            else:
                self.clients_served += 1
                self.log(f"client connected from {peer[0]}:{peer[1]}")
                threading.Thread(target=self._guard(lambda: self._session(connection, peer)), daemon=True,
                                 name="ShareServer session").start()

    def _session(self, connection: _Connection, peer) -> None:
        manager = rfc2217.PortManager(self._guarded, connection)
        commands = _CommandFilter()
        try:
            while not self._stop.is_set():
                try:
                    data = connection.sock.recv(1024)
                except socket.timeout:
                    continue
                except OSError:
                    break
                if not data:
                    break
                for line in commands.feed(b"".join(manager.filter(data))):
                    self.serial.write(line)
        finally:
            # the arm keeps its last command; a half-received line is forgotten with the client
            self.commands_forwarded += commands.forwarded
            self.commands_dropped += commands.dropped
            with self._lock:
                if self._client is connection:
                    self._client = None
            _close_socket(connection.sock)
            self.log(f"client {peer[0]}:{peer[1]} disconnected ({commands.forwarded} commands forwarded, "
                     f"{commands.dropped} dropped); the arm holds its last target; ready for a new client")

    def _refuse(self, sock: socket.socket) -> None:
        """Let the client negotiate (so pyserial opens), then send BUSY lines until it leaves."""
        connection = _Connection(sock)
        try:
            manager = rfc2217.PortManager(self._guarded, connection)
            sock.settimeout(0.5)
            deadline = time.monotonic() + _REFUSE_HOLD_S
            while time.monotonic() < deadline and not self._stop.is_set():
                try:
                    data = sock.recv(1024)
                    if not data:
                        break
                    for _ in manager.filter(data):
                        pass  # a refused client's data never reaches the arm
                except socket.timeout:
                    pass
                connection.write(bytes(b"".join(manager.escape(BUSY_MESSAGE))))
        except OSError:
            pass
        finally:
            _close_socket(sock)

    def _serial_loop(self) -> None:
        """Arm -> client; runs even without a client so the port's buffer never fills."""
        while not self._stop.is_set():
            try:
                data = self.serial.read(max(1, self.serial.in_waiting))
            except (serial.SerialException, OSError) as exc:
                if self._stop.is_set():
                    return
                raise OSError(f"lost the arm's serial port {self.port_name!r}: {exc}") from exc
            if not data:
                continue
            with self._lock:
                connection = self._client
            if connection is None:
                continue
            try:
                connection.write(data.replace(rfc2217.IAC, rfc2217.IAC_DOUBLED))
            except OSError:
                _close_socket(connection.sock)  # the session thread notices and cleans up


def _tune_socket(sock: socket.socket) -> None:
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
    for name, value in (("TCP_KEEPIDLE", 5), ("TCP_KEEPINTVL", 2), ("TCP_KEEPCNT", 3)):
        if hasattr(socket, name):
            sock.setsockopt(socket.IPPROTO_TCP, getattr(socket, name), value)
    sock.settimeout(_SEND_TIMEOUT_S)


def _close_socket(sock: socket.socket) -> None:
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass
    sock.close()


# -- the client side: round-trip time ----------------------------------------------------
class RoundTripProbe:
    """Measure the network round trip of an RFC 2217 connection.

    Sends the RFC 2217 modem-state request (``NOTIFY-MODEMSTATE``), which the
    server answers at once, and times the answer. It travels the same TCP
    connection (and SSH tunnel) as the arm's commands and status lines, so it
    is the latency the operator feels, without the firmware's loop time.

    Parameters
    ----------
    arm : Arm
        An arm opened on ``rfc2217://...``; its current port is looked up at
        every :meth:`measure`, so the probe survives ``arm.reconnect()``.
    """

    def __init__(self, arm) -> None:
        self.arm = arm
        self._answered = threading.Event()
        self._lock = threading.Lock()
        self._hooked: rfc2217.Serial | None = None

    def _port(self) -> rfc2217.Serial | None:
        port = _rfc2217_port(self.arm)
        if port is not None and port is not self._hooked:
            original = port._telnet_process_subnegotiation  # pyserial 3.x reader-thread hook

            def hook(suboption, _original=original):
                if suboption[0:1] == rfc2217.COM_PORT_OPTION and suboption[1:2] == rfc2217.SERVER_NOTIFY_MODEMSTATE:
                    self._answered.set()
                return _original(suboption)

            port._telnet_process_subnegotiation = hook
            self._hooked = port
        return port

    def measure(self, timeout: float = 2.0) -> float | None:
        """One round trip in seconds, or ``None`` if there is no connection or no answer within ``timeout``."""
        with self._lock:
            port = self._port()
            if port is None:
                return None
            self._answered.clear()
            start = time.perf_counter()
            try:
                port.rfc2217_send_subnegotiation(rfc2217.NOTIFY_MODEMSTATE)
            except (OSError, AttributeError, serial.SerialException):
                return None  # closed or reconnecting; the arm itself reports the failure
            if not self._answered.wait(timeout):
                return None
            return time.perf_counter() - start


def _rfc2217_port(arm) -> rfc2217.Serial | None:
    port = getattr(arm, "serial", None) or getattr(arm, "_serial", None)
    return port if isinstance(port, rfc2217.Serial) else None


def round_trip_probe(arm) -> RoundTripProbe | None:
    """A :class:`RoundTripProbe` for an arm opened on ``rfc2217://...``; ``None`` for a local arm."""
    if _rfc2217_port(arm) is None and not str(getattr(arm, "port", "")).startswith("rfc2217://"):
        return None
    return RoundTripProbe(arm)


# -- the command ------------------------------------------------------------------------
def cli(command: str, argv: list[str]) -> int:
    """``umirobot-edu share PORT [--tcp-port N] [--bind ADDRESS]``."""
    parser = argparse.ArgumentParser(
        prog=f"umirobot-edu {command}",
        description="Serve an arm's serial port to one remote client over RFC 2217. Reach it from afar "
                    "through an SSH tunnel (see docs/remote-teleoperation.md); the client opens "
                    "connect('rfc2217://127.0.0.1:PORT').")
    parser.add_argument("port", help="the arm's serial port (/dev/ttyACM0, COM3), a pyserial URL, "
                                     "or 'emulated' for the emulated UNO")
    parser.add_argument("--tcp-port", type=int, default=DEFAULT_TCP_PORT,
                        help=f"TCP port to listen on (default {DEFAULT_TCP_PORT}; 0 = any free port)")
    parser.add_argument("--bind", default="127.0.0.1",
                        help="address to listen on (default 127.0.0.1: this computer only, use an SSH "
                             "tunnel). Anything else lets whoever reaches it move the arm.")
    args = parser.parse_args(argv)
    if not 0 <= args.tcp_port < 65536:
        parser.error(f"--tcp-port must be 0..65535, got {args.tcp_port}")

    board = None
    port = args.port
    if port == "emulated":
        from .emulator import EmulatedBoard

        try:
            board = EmulatedBoard()
        except Exception as exc:
            print(f"umirobot-edu {command}: cannot start the emulated UNO: {exc}", file=sys.stderr)
            return 1
        port = board.port
    try:
        server = ShareServer(port, tcp_port=args.tcp_port, bind=args.bind)
    except OSError as exc:
        print(f"umirobot-edu {command}: {exc}", file=sys.stderr)
        if board is not None:
            board.close()
        return 1
    # before announcing: a SIGTERM right after "serving" must stop the server cleanly
    previous = signal.signal(signal.SIGTERM, lambda *_: server._stop.set())
    if not _is_loopback(args.bind):
        print(f"WARNING: listening on {args.bind}: anyone who can reach this address and port can move "
              "the arm (RFC 2217 has no password). Prefer the default 127.0.0.1 with an SSH tunnel.",
              file=sys.stderr, flush=True)
    print(f"serving {args.port} on {server.url} (one client at a time); "
          f"connect with connect('{server.url}'); Ctrl-C to stop", flush=True)
    server.start()
    try:
        while not server.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        server.stop()
        if board is not None:
            board.close()
    if server.error is not None:
        return 1  # already logged: "share server stopped: ..."
    return 0
