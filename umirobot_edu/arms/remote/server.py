"""The share server: one arm's serial port, one RFC 2217 client at a time, on loopback.

What it guarantees is listed in :mod:`umirobot_edu.arms.remote.cli` (the
``umirobot-edu share`` command).

Connections live in three places, so that peers without the token can never
take the token holder's place (issue 23): at most :data:`MAX_PENDING`
*unauthenticated* connections (still negotiating, or being told ``DENIED``),
each closed :data:`AUTH_S` after it connected (one told ``DENIED`` after
:data:`DENIED_HOLD_S`), the oldest closed at once to make room for a new one; the *one client*, once it presented the token; and
at most :data:`MAX_EXTRAS` other *token holders* (round-trip probes, a second
client being told ``BUSY``), the oldest closed for a new one. Each connection runs in a thread of its own
and whatever goes wrong there (a malformed packet is merely dropped by
:class:`~umirobot_edu.arms.remote.rfc2217_filter.TelnetFilter`; a telnet flood, a bug,
a vanished peer end the connection) ends that connection only; losing the
serial port stops the server.
"""
from __future__ import annotations

import ipaddress
import socket
import sys
import threading
import time
from typing import Callable

import serial
from serial import rfc2217

from umirobot_edu.arms.protocol import BAUDRATE
from umirobot_edu.arms.remote.guard import CommandFilter, GuardedPort, LatestCommand
from umirobot_edu.arms.remote.rfc2217_filter import TelnetFilter
from umirobot_edu.arms.remote.round_trip import PING_DENIED, PING_PREFIX, PROBE_PREFIX, answer_pings
from umirobot_edu.arms.remote.token import (
    DENIED_MESSAGE,
    TokenCheck,
    TokenRefused,
    check_token_text,
    new_token,
    with_token,
)

__all__ = ["ShareServer", "is_loopback", "DEFAULT_TCP_PORT", "BUSY_MESSAGE", "GUIDE", "AUTH_S", "MAX_PENDING",
           "MAX_EXTRAS"]

DEFAULT_TCP_PORT = 2217
BUSY_MESSAGE = (
    b"\r\nBUSY: this umirobot-edu share serves another client; one client at a time. Try later.\r\n"
)
#: The one place the step-by-step SSH guide lives; the command only points at it.
GUIDE = "docs/remote-teleoperation.md"
#: How long a refused second client (one with the token) is kept, receiving BUSY lines, before it is disconnected.
REFUSE_HOLD_S = 10.0
#: A client that does not take data for this long is considered gone.
SEND_TIMEOUT_S = 5.0
#: How long a client refused for a wrong or missing token is told ``DENIED`` before it is closed (longer than
#: pyserial's negotiation and its wait for the board's reset, so the refusal is what it shows); meanwhile it is the first
#: unauthenticated connection closed to make room for a new one
DENIED_HOLD_S = 10.0
#: How long a connection may take, from connecting, to present the share's token (a client after the telnet
#: negotiation, a probe as its first line); then it is closed, told ``DENIED`` or not (pyserial negotiates,
#: then sends it at once: milliseconds on loopback, a few round trips through a tunnel).
AUTH_S = 2.0
#: How long a new connection may take to say whether it is a client or a round-trip probe.
SNIFF_S = 0.5
#: Unauthenticated connections handled at once; a new one closes the oldest (holding them locks nobody out).
MAX_PENDING = 16
#: Token holders besides the client (round-trip probes, refused second clients); a new one closes the oldest.
MAX_EXTRAS = 4
_POLL_S = 0.05
#: A new connection waits this long for the previous client to finish leaving before it is refused.
_RECONNECT_GRACE_S = 1.0


def is_loopback(address: str) -> bool:
    """Whether ``address`` is this computer only (``localhost``, 127.0.0.0/8, ``::1``)."""
    if address == "localhost":
        return True
    try:
        return ipaddress.ip_address(address).is_loopback
    except ValueError:
        return False


class _Connection:
    """What PortManager needs: a thread-safe ``write`` to the client's socket."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.lock = threading.Lock()

    def write(self, data: bytes) -> None:
        with self.lock:
            self.sock.sendall(data)


class ShareServer:
    """Serve one serial port to one RFC 2217 client at a time, on loopback.

    Parameters
    ----------
    port : str or serial.SerialBase
        Device or pyserial URL (opened here at 115200 baud), or a port already open.
    tcp_port : int
        TCP port to listen on (0: any free port; see :attr:`url`).
    bind : str
        A loopback address: ``127.0.0.1`` (default), ``::1`` or ``localhost``.
    log : callable
        Where messages go (default: standard error).
    token : str, optional
        What a client must present first (:mod:`~umirobot_edu.arms.remote.token`);
        default: a fresh random one. :attr:`url` carries it.

    Raises
    ------
    ValueError
        If ``bind`` is not a loopback address.
    OSError
        If the serial port cannot be opened or the TCP port cannot be listened on.
    """

    def __init__(self, port, tcp_port: int = DEFAULT_TCP_PORT, bind: str = "127.0.0.1",
                 log: Callable[[str], None] | None = None, token: str | None = None) -> None:
        if not is_loopback(bind):
            raise ValueError(f"the share listens on loopback only (127.0.0.1, ::1, localhost), got {bind!r}: "
                             f"RFC 2217 has no password; reach it through an SSH tunnel (see {GUIDE})")
        self.log = log or (lambda text: print(text, file=sys.stderr, flush=True))
        self.token = new_token() if token is None else check_token_text(token)
        if isinstance(port, serial.SerialBase):
            self.serial, self.port_name = port, port.portstr
        else:
            try:
                self.serial = serial.serial_for_url(port, baudrate=BAUDRATE, timeout=_POLL_S)
            except (serial.SerialException, OSError, ValueError) as exc:
                raise OSError(f"cannot open the arm's serial port {port!r}: {exc}") from exc
            self.port_name = port
        self._guarded = GuardedPort(self.serial)
        family = socket.AF_INET6 if ":" in bind else socket.AF_INET
        self._listener = socket.socket(family, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._listener.bind((bind, int(tcp_port)))
        except OSError as exc:
            self._listener.close()
            self.serial.close()
            raise OSError(f"cannot listen on {bind}:{tcp_port}: {exc} (is another share running?)") from exc
        self._listener.listen(64)  # a burst of peers connecting must not make the owner wait for a SYN retry
        self._listener.settimeout(_POLL_S * 4)
        self.address = self._listener.getsockname()[:2]
        self._lock = threading.Lock()
        self._client: _Connection | None = None
        # insertion order is age: the first is the one closed to make room
        self._pending: dict[socket.socket, float] = {}  # unauthenticated -> when it connected
        self._extras: dict[socket.socket, float] = {}  # token holders other than the client
        self._evicted_logged = 0.0
        self._stopping = threading.Event()
        self._stopped = False
        self._threads: list[threading.Thread] = []
        self.error: BaseException | None = None
        #: counters, for tests and the log
        self.clients_served = 0
        self.clients_refused = 0
        self.clients_denied = 0  # without the token
        self.clients_dropped = 0
        self.connections_evicted = 0  # closed to make room for a newer one (unauthenticated, or extra)
        self.probes_denied = 0  # round-trip probes without the token
        self.commands_forwarded = 0
        self.commands_dropped = 0
        self.outbox = LatestCommand()  # what the arm gets: the latest command, one per status line
        self.telnet_packets_dropped = 0

    @property
    def url(self) -> str:
        """``rfc2217://HOST:PORT?token=...``: what a client opens (it carries the token)."""
        return with_token(self.bare_url, self.token)

    @property
    def bare_url(self) -> str:
        """``rfc2217://HOST:PORT``, without the token."""
        host, port = self.address
        return f"rfc2217://{host}:{port}"

    @property
    def client_connected(self) -> bool:
        with self._lock:
            return self._client is not None

    @property
    def stopping(self) -> bool:
        """True once :meth:`stop` was called or the server failed (lost its serial port)."""
        return self._stopping.is_set()

    # -- running ---------------------------------------------------------------
    def start(self) -> "ShareServer":
        """Run the server in background threads (see :meth:`stop`)."""
        for target, name in ((self._accept_loop, "accept"), (self._serial_loop, "serial reader")):
            t = threading.Thread(target=self._fatal_on_error(target), name=f"ShareServer {name}", daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def _fatal_on_error(self, target):
        def run():
            try:
                target()
            except BaseException as exc:  # recorded and shown, never lost with the thread
                if not self._stopping.is_set():
                    self.error = exc
                    self.log(f"share server stopped: {exc}")
                    self._stopping.set()
        return run

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the server stops (:meth:`stop`, or a lost serial port); False on timeout."""
        return self._stopping.wait(timeout)

    def stop(self) -> None:
        """Stop serving and close the serial port; the arm keeps its last target. Safe to call twice."""
        self._stopping.set()
        with self._lock:
            if self._stopped:
                return
            self._stopped = True
            client, self._client = self._client, None
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=5.0)
        if client is not None:
            _close_socket(client.sock)
        self._listener.close()
        try:
            self.serial.close()
        except (serial.SerialException, OSError):
            pass

    close = stop

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # -- connections -------------------------------------------------------------
    def _accept_loop(self) -> None:
        while not self._stopping.is_set():
            try:
                sock, peer = self._listener.accept()
            except socket.timeout:
                continue
            except OSError:
                if self._stopping.is_set():
                    return
                raise
            with self._lock:
                evicted = self._make_room(self._pending, MAX_PENDING)
                self._pending[sock] = time.monotonic()
            self._log_eviction(evicted, "unauthenticated")
            threading.Thread(target=self._handle, args=(sock, peer), daemon=True,
                             name="ShareServer connection").start()

    def _make_room(self, pool: dict, limit: int) -> socket.socket | None:
        """Take the oldest connection out of a full ``pool`` (the caller holds the lock and closes it)."""
        if len(pool) < limit:
            return None
        oldest = next(iter(pool))
        del pool[oldest]
        self.connections_evicted += 1
        return oldest

    def _log_eviction(self, sock: socket.socket | None, kind: str) -> None:
        if sock is None:
            return
        try:  # shutdown only: its own thread notices, closes it and cleans up
            sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        now = time.monotonic()
        if now - self._evicted_logged > 5.0:  # a flood must not flood the log too
            self._evicted_logged = now
            self.log(f"closed the oldest {kind} connection to make room for a new one "
                     f"({self.connections_evicted} so far): someone opens many connections to the share")

    def _promote(self, sock: socket.socket, extra: bool) -> None:
        """``sock`` presented the token: out of the unauthenticated pool (into the extras if ``extra``).

        Raises
        ------
        ConnectionResetError
            If it was closed meanwhile to make room (it then never gets anywhere).
        """
        with self._lock:
            if self._pending.pop(sock, None) is None:
                raise ConnectionResetError("closed to make room for a newer connection before presenting the token")
            evicted = self._make_room(self._extras, MAX_EXTRAS) if extra else None
            if extra:
                self._extras[sock] = time.monotonic()
        self._log_eviction(evicted, "extra (probe or refused second client)")

    def _handle(self, sock: socket.socket, peer) -> None:
        """One connection, start to end; whatever happens here ends this connection only."""
        who = f"{peer[0]}:{peer[1]}"
        deadline = time.monotonic() + AUTH_S  # to present the token, as a client or as a probe
        try:
            _tune_socket(sock)
            first = _sniff(sock, deadline)
            if first.startswith(PROBE_PREFIX) or first.startswith(PING_PREFIX):
                self._probe(sock, who, first, deadline)
                return
            connection = _Connection(sock)
            telnet = TelnetFilter()
            manager = rfc2217.PortManager(self._guarded, connection)
            try:
                rest = self._authenticate(connection, telnet, manager, first, deadline)
            except TokenRefused as exc:
                self.clients_denied += 1
                self.log(f"refused a client from {who}: it {exc}; ready for a new client")
                # told DENIED for a while, so pyserial (reading through the board's reset wait) shows it;
                # it stays in the unauthenticated pool, the first closed to make room: it holds nothing
                self._refuse(connection, telnet, manager, DENIED_MESSAGE, time.monotonic() + DENIED_HOLD_S)
                return
            self._promote(sock, extra=False)
            if not self._claim(connection):
                self.clients_refused += 1
                self.log(f"refused a second client from {who}: one client at a time")
                self._promote_extra(sock)
                self._refuse(connection, telnet, manager, BUSY_MESSAGE, time.monotonic() + REFUSE_HOLD_S)
                return
            self.clients_served += 1
            self.log(f"client connected from {who}")
            self._session(connection, telnet, manager, who, rest)
        except Exception as exc:  # this client only: the server goes on
            if not self._stopping.is_set():
                self.clients_dropped += 1
                self.log(f"dropped the client {who}: {type(exc).__name__}: {exc}; ready for a new client")
        finally:
            with self._lock:
                self._pending.pop(sock, None)
                self._extras.pop(sock, None)
                if self._client is not None and self._client.sock is sock:
                    self._client = None
            _close_socket(sock)

    def _promote_extra(self, sock: socket.socket) -> None:
        """An authenticated connection that is not the client (a refused second one): into the extras."""
        with self._lock:
            evicted = self._make_room(self._extras, MAX_EXTRAS)
            self._extras[sock] = time.monotonic()
        self._log_eviction(evicted, "extra (probe or refused second client)")

    def _probe(self, sock: socket.socket, who: str, first: bytes, deadline: float) -> None:
        """A round-trip probe: its first line must be the token (``UMIROBOT-PROBE <token>``), then pings."""
        check = TokenCheck(self.token, PROBE_PREFIX)
        data = first
        try:
            while True:
                rest = check.feed(data)
                if rest is not None:
                    break
                left = deadline - time.monotonic()
                if left <= 0 or self._stopping.is_set():
                    raise TokenRefused(f"presented no token within {AUTH_S:.0f} s")
                sock.settimeout(left)
                try:
                    data = sock.recv(256)
                except socket.timeout:
                    raise TokenRefused(f"presented no token within {AUTH_S:.0f} s") from None
                if not data:
                    return
        except TokenRefused as exc:
            self.probes_denied += 1
            self.log(f"refused a round-trip probe from {who}: it {exc}")
            try:
                sock.sendall(PING_DENIED)
            except OSError:
                pass
            return  # closed at once: a probe without the token holds nothing
        self._promote(sock, extra=True)
        answer_pings(sock, rest, self._stopping)

    def _authenticate(self, connection: _Connection, telnet: TelnetFilter, manager: rfc2217.PortManager,
                      first: bytes, deadline: float) -> bytes:
        """Negotiate telnet (settings are read-only) until the first data line; return the data after it.

        Raises
        ------
        TokenRefused
            The first line is not the token, or none came by ``deadline`` (:data:`AUTH_S` after connecting).
        """
        check = TokenCheck(self.token)
        data = first
        try:
            while True:
                if data:
                    rest = check.feed(b"".join(manager.filter(telnet.feed(data))))
                    if rest is not None:
                        return rest
                left = deadline - time.monotonic()
                if left <= 0 or self._stopping.is_set():
                    raise TokenRefused(f"presented no token within {AUTH_S:.0f} s")
                connection.sock.settimeout(left)
                try:
                    data = connection.sock.recv(1024)
                except socket.timeout:
                    raise TokenRefused(f"presented no token within {AUTH_S:.0f} s") from None
                if not data:
                    raise ConnectionResetError("closed before presenting the share's token")
        finally:
            connection.sock.settimeout(SEND_TIMEOUT_S)

    def _claim(self, connection: _Connection) -> bool:
        """Become the one client; False if another one is connected."""
        # a client that reconnects at once (pyserial retrying an open) may still be leaving
        deadline = time.monotonic() + _RECONNECT_GRACE_S
        while self.client_connected and time.monotonic() < deadline and not self._stopping.is_set():
            time.sleep(_POLL_S / 5)
        with self._lock:
            if self._client is not None or self._stopping.is_set():
                return False
            self._client = connection
            return True

    def _session(self, connection: _Connection, telnet: TelnetFilter, manager: rfc2217.PortManager,
                 who: str, rest: bytes) -> None:
        commands = CommandFilter()
        superseded_before = self.outbox.superseded
        data = b""
        try:
            for line in commands.feed(rest):  # what followed the token line
                self.outbox.offer(line)
            while not self._stopping.is_set():
                if data:
                    checked = telnet.feed(data)  # TelnetFlood ends this client's session
                    for line in commands.feed(b"".join(manager.filter(checked))):
                        self.outbox.offer(line)
                try:
                    data = connection.sock.recv(1024)
                except socket.timeout:
                    data = b""
                    continue
                except OSError:
                    break
                if not data:
                    break
        finally:
            # the arm keeps its last command; a half-received line is forgotten with the client
            self.commands_forwarded += commands.forwarded
            self.commands_dropped += commands.dropped
            self.telnet_packets_dropped += telnet.dropped_packets
            with self._lock:
                if self._client is connection:
                    self._client = None
            _close_socket(connection.sock)
            self.log(f"client {who} disconnected ({commands.forwarded} commands forwarded, "
                     f"{commands.dropped} dropped, {telnet.dropped_packets} bad telnet packets dropped; "
                     f"{self.outbox.superseded - superseded_before} superseded by a newer one before the "
                     "arm's next status line); the arm holds its last target; ready for a new client")

    def _refuse(self, connection: _Connection, telnet: TelnetFilter, manager: rfc2217.PortManager,
                message: bytes, until: float) -> None:
        """Go on negotiating (so pyserial opens and shows it), and send ``message`` until the client leaves.

        At least once; then until the client leaves or ``until`` (monotonic time).
        """
        sock = connection.sock
        data = b""
        first = True
        while first or (time.monotonic() < until and not self._stopping.is_set()):
            first = False
            sock.settimeout(max(0.01, min(0.5, until - time.monotonic())))
            for _ in manager.filter(telnet.feed(data)):
                pass  # a refused client's data never reaches the arm
            connection.write(b"".join(manager.escape(message)))
            try:
                data = sock.recv(1024)
            except socket.timeout:
                data = b""
                continue
            if not data:
                break

    def _serial_loop(self) -> None:
        """Arm -> client; runs even without a client so the port's buffer never fills."""
        while not self._stopping.is_set():
            try:
                data = self.serial.read(max(1, self.serial.in_waiting))
            except (serial.SerialException, OSError) as exc:
                if self._stopping.is_set():
                    return
                raise OSError(f"lost the arm's serial port {self.port_name!r}: {exc}") from exc
            if not data:
                continue
            command = self.outbox.take(time.monotonic()) if b"\n" in data else None  # a status line ended
            if command is not None:
                self.serial.write(command)
            with self._lock:
                connection = self._client
            if connection is None:
                continue
            try:
                connection.write(data.replace(rfc2217.IAC, rfc2217.IAC_DOUBLED))
            except OSError:
                _close_socket(connection.sock)  # the session thread notices and cleans up


def _sniff(sock: socket.socket, deadline: float) -> bytes:
    """The connection's first bytes: a round-trip probe says ``UMIROBOT-PROBE`` before anything else.

    pyserial's client speaks first (its telnet options), so a real client is
    not delayed; one that stays silent is taken for a client after ``SNIFF_S``
    (its ``deadline`` to present the token runs on).
    """
    data = b""
    deadline = min(deadline, time.monotonic() + SNIFF_S)
    # an old probe's tokenless "UMIROBOT-PING" is recognised too, to be told DENIED
    while any(p.startswith(data) and len(data) < len(p) for p in (PROBE_PREFIX, PING_PREFIX)):
        left = deadline - time.monotonic()
        if left <= 0:
            break
        sock.settimeout(left)
        try:
            chunk = sock.recv(1024)
        except socket.timeout:
            break
        if not chunk:
            raise ConnectionResetError("closed before saying anything")
        data += chunk
    sock.settimeout(SEND_TIMEOUT_S)
    return data


def _tune_socket(sock: socket.socket) -> None:
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
    for name, value in (("TCP_KEEPIDLE", 5), ("TCP_KEEPINTVL", 2), ("TCP_KEEPCNT", 3)):
        if hasattr(socket, name):
            sock.setsockopt(socket.IPPROTO_TCP, getattr(socket, name), value)
    sock.settimeout(SEND_TIMEOUT_S)


def _close_socket(sock: socket.socket) -> None:
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass
    sock.close()
