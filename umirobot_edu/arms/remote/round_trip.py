"""The network round trip to a shared arm (``umirobot-edu share``), as the operator feels it.

A :class:`RoundTripProbe` opens its own small TCP connection to the share's
port, presents the share's token on it (``UMIROBOT-PROBE <token>``, its first
line), and times one line, ``UMIROBOT-PING n``, that the share answers at once
with ``UMIROBOT-PONG n``. Without the token the share answers
:data:`PING_DENIED` and closes the connection: a peer that does not hold the
token cannot keep a connection to the share open (issue 23). Through an SSH tunnel the probe's connection is one
more channel of the same SSH session, so it crosses the same networks as the
arm's commands and status lines; the firmware's loop time is not in it. It
uses no RFC 2217 and no pyserial internals, and it never touches the arm's
own connection (the share serves one RFC 2217 client at a time, and the probe
is not one). A server that is not an umirobot-edu share (ser2net, ...) does
not answer: the round trip is then unknown (``None``).

:meth:`SerialArm.round_trip_s() <umirobot_edu.arms.base.Arm.round_trip_s>` starts one
probe per ``rfc2217://`` arm on its first call (:func:`probe_for_arm`), with
the token of the arm's URL; a probe whose URL carries no token does not ping
(its round trip is ``None``).
"""
from __future__ import annotations

import collections
import itertools
import socket
import threading
import time
import urllib.parse
import weakref

from umirobot_edu.arms.remote.token import split_token, token_line

__all__ = ["RoundTripProbe", "probe_for_arm", "round_trip_probe", "share_address", "PING_PREFIX", "PONG_PREFIX",
           "PROBE_PREFIX", "PING_DENIED", "MAX_PING_BYTES", "answer_pings", "PROBE_IDLE_S"]

PING_PREFIX = b"UMIROBOT-PING "
PONG_PREFIX = b"UMIROBOT-PONG "
#: A probe's first line: this prefix, the share's token, "\n" (:func:`~umirobot_edu.arms.remote.token.token_line`).
PROBE_PREFIX = b"UMIROBOT-PROBE "
#: What the share answers a probe without the right token, before closing its connection.
PING_DENIED = b"DENIED: round trips to this umirobot-edu share need its token (UMIROBOT-PROBE <token> first)\n"
#: A probe connection that sends no ping for this long is closed by the share.
PROBE_IDLE_S = 30.0
#: A ping line is the prefix, up to 20 digits and "\n"; anything longer is not one.
MAX_PING_BYTES = len(PING_PREFIX) + 21


def share_address(url: str) -> tuple[str, int]:
    """``rfc2217://host:port[?options]`` -> ``(host, port)``.

    Raises
    ------
    ValueError
        If ``url`` is not an ``rfc2217://host:port`` URL.
    """
    parts = urllib.parse.urlsplit(str(url))
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme != "rfc2217" or not parts.hostname or port is None:
        raise ValueError(f"expected a share URL 'rfc2217://HOST:PORT', got {url!r}")
    return parts.hostname, port


class RoundTripProbe:
    """Time pings to an umirobot-edu share.

    Parameters
    ----------
    url : str
        The share's ``rfc2217://host:port?token=...`` URL (the one the arm was
        opened on). Without a token the probe never connects: every
        :meth:`measure` is ``None``.
    interval_s : float
        Seconds between pings of the background thread (:meth:`start`).
    timeout_s : float
        How long one ping waits for its answer.
    samples : int
        :meth:`median_s` is the median of this many last round trips.
    """

    def __init__(self, url: str, interval_s: float = 1.0, timeout_s: float = 2.0, samples: int = 5) -> None:
        self.url = str(url)
        self.address = share_address(self.url)
        self._token = split_token(self.url)[1]  # presented first on each connection; None: no pinging
        if not (interval_s > 0 and timeout_s > 0 and samples >= 1):
            raise ValueError(f"interval_s and timeout_s must be > 0 and samples >= 1, got "
                             f"{interval_s}, {timeout_s}, {samples}")
        self.interval_s, self.timeout_s = float(interval_s), float(timeout_s)
        self._samples: collections.deque[tuple[float, float]] = collections.deque(maxlen=int(samples))
        self._lock = threading.Lock()  # one ping at a time on the one connection
        self._sock: socket.socket | None = None
        self._buffer = bytearray()
        self._counter = itertools.count(1)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._first = threading.Event()

    # -- one ping --------------------------------------------------------------------
    def measure(self, timeout: float | None = None) -> float | None:
        """One round trip in seconds, or ``None`` if the share cannot be reached, refuses, or does not answer in time."""
        timeout = self.timeout_s if timeout is None else float(timeout)
        with self._lock:
            if self._stop.is_set() or self._token is None:
                return None  # a share answers no ping without its token
            try:
                return self._ping(timeout)
            except OSError:
                self._disconnect()  # the next ping connects again (tunnel restarted, share restarted)
                return None

    def _ping(self, timeout: float) -> float | None:
        deadline = time.monotonic() + timeout
        if self._sock is None:
            sock = socket.create_connection(self.address, timeout=timeout)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._sock, self._buffer = sock, bytearray()
            sock.sendall(token_line(self._token, PROBE_PREFIX))  # first: the share serves only its token's holder
        token = str(next(self._counter)).encode()
        answer = PONG_PREFIX + token + b"\n"
        start = time.perf_counter()
        self._sock.sendall(PING_PREFIX + token + b"\n")
        while True:
            end = self._buffer.find(b"\n")
            while end >= 0:  # answers to pings that timed out earlier are skipped
                line = bytes(self._buffer[: end + 1])
                del self._buffer[: end + 1]
                if line == answer:
                    rtt = time.perf_counter() - start
                    self._record(rtt)
                    return rtt
                if line == PING_DENIED:
                    raise OSError(f"the share at {self.address[0]}:{self.address[1]} refused the probe's token")
                if not line.startswith(PONG_PREFIX):
                    raise OSError(f"{self.address[0]}:{self.address[1]} answered {line[:40]!r}: not an umirobot-edu share")
                end = self._buffer.find(b"\n")
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self._sock.settimeout(left)
            try:
                data = self._sock.recv(256)
            except socket.timeout:
                return None
            if not data:
                raise OSError(f"{self.address[0]}:{self.address[1]} closed the probe's connection")
            self._buffer += data
            if len(self._buffer) > 4 * len(PING_DENIED):
                raise OSError(f"{self.address[0]}:{self.address[1]} sends something that is not a ping answer")

    def _record(self, rtt: float) -> None:
        self._samples.append((time.monotonic(), rtt))
        self._first.set()

    def _disconnect(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()

    # -- in the background --------------------------------------------------------------
    def start(self, watch=None) -> "RoundTripProbe":
        """Ping every ``interval_s`` in a daemon thread until :meth:`close` (or ``watch`` is closed or gone).

        Parameters
        ----------
        watch : Arm, optional
            Held weakly; the thread stops when it is closed or garbage-collected.
        """
        if self._thread is None:
            ref = None if watch is None else weakref.ref(watch)
            self._thread = threading.Thread(target=self._run, args=(ref,), daemon=True,
                                            name=f"RoundTripProbe {split_token(self.url)[0]}")
            self._thread.start()
        return self

    def _run(self, ref) -> None:
        while True:
            if ref is not None:
                arm = ref()
                gone = arm is None or arm.closed
                del arm  # never keep the arm alive from this thread
                if gone:
                    break
            self.measure()
            if self._stop.wait(self.interval_s):
                break
        self.close()

    def wait_first(self, timeout: float) -> bool:
        """Block until a first round trip was measured (True) or ``timeout`` s passed (False)."""
        return self._first.wait(timeout)

    def median_s(self) -> float | None:
        """Median of the last round trips (s); ``None`` before the first or after ~5 unanswered pings."""
        fresh_after = time.monotonic() - 5 * self.interval_s - self.timeout_s
        values = sorted(rtt for when, rtt in list(self._samples) if when >= fresh_after)
        return values[len(values) // 2] if values else None

    @property
    def closed(self) -> bool:
        return self._stop.is_set()

    def close(self) -> None:
        """Stop pinging and close the probe's connection. Safe to call twice."""
        self._stop.set()
        with self._lock:
            self._disconnect()

    def __repr__(self) -> str:
        median = self.median_s()
        shown = "no answer yet" if median is None else f"{1000 * median:.1f} ms"
        return f"RoundTripProbe({split_token(self.url)[0]!r}, {shown})"  # never the token


def answer_pings(sock: socket.socket, first: bytes, stopping: threading.Event) -> None:
    """The share's side: ``UMIROBOT-PING n`` -> ``UMIROBOT-PONG n`` at once; anything else closes the probe.

    Raises
    ------
    ValueError
        If the probe sends anything but ping lines (the share then closes that connection only).
    """
    buffer = bytearray(first)
    sock.settimeout(0.2)
    idle_since = time.monotonic()
    while not stopping.is_set():
        end = buffer.find(b"\n")
        while end >= 0:
            line = bytes(buffer[: end + 1])
            del buffer[: end + 1]
            token = line[len(PING_PREFIX):-1]
            if not (line.startswith(PING_PREFIX) and token.isdigit() and len(line) <= MAX_PING_BYTES):
                raise ValueError(f"a round-trip probe sent {line[:40]!r}")
            sock.sendall(PONG_PREFIX + token + b"\n")
            idle_since = time.monotonic()
            end = buffer.find(b"\n")
        if len(buffer) > MAX_PING_BYTES:
            raise ValueError("a round-trip probe sent an over-long line")
        try:
            data = sock.recv(256)
        except socket.timeout:
            if time.monotonic() - idle_since > PROBE_IDLE_S:
                return
            continue
        if not data:
            return
        buffer += data


_PROBES: "weakref.WeakKeyDictionary[object, RoundTripProbe]" = weakref.WeakKeyDictionary()
_PROBES_LOCK = threading.Lock()
#: The first ``round_trip_s()`` call waits this long for the first answer.
FIRST_WAIT_S = 0.5


def probe_for_arm(arm) -> RoundTripProbe:
    """The running probe of an arm opened on ``rfc2217://...`` (started on first use; follows ``arm.port``)."""
    with _PROBES_LOCK:
        probe = _PROBES.get(arm)
        fresh = probe is None or probe.closed or probe.url != arm.port
        if fresh:
            if probe is not None:
                probe.close()
            probe = RoundTripProbe(arm.port).start(watch=arm)
            _PROBES[arm] = probe
    if fresh:
        probe.wait_first(FIRST_WAIT_S)
    return probe


def round_trip_probe(arm) -> RoundTripProbe | None:
    """A probe (not started) for an arm opened on ``rfc2217://...``; ``None`` for any other arm.

    Prefer ``arm.round_trip_s()``; this is for timing single pings with :meth:`RoundTripProbe.measure`.
    """
    port = getattr(arm, "port", None)
    if not isinstance(port, str) or not port.startswith("rfc2217://"):
        return None
    return RoundTripProbe(port)
