"""The serial driver: a real UMIRobot (or an emulated UNO) behind the :class:`Arm` interface.

It speaks the original protocol (see :mod:`umirobot_edu.arms.protocol`): a
background thread reads status lines and answers them with the latest target,
at most one command per status line and never two within ~one status period
(a backlog read after a hiccup gets one answer, not a burst), so even the
original firmware's 64-byte receive buffer never overflows. Angles that stop
following the commands are repaired (a pause the original firmware realigns
in), a board that restarted is never driven back to an old target silently
(:mod:`umirobot_edu.arms.serial.link`). No command is sent before
:meth:`~umirobot_edu.arms.base.Arm.set_targets` gives a target, and a command is
checked (six integers within +/-90) before it is stored.

Any pyserial port or URL works: ``/dev/ttyACM0``, ``COM3``, ``loop://``,
``socket://host:port``, ``rfc2217://host:port``.

A pulled cable (an ``OSError``/``SerialException`` in the thread) is recorded
and raised as :class:`~umirobot_edu.arms.base.ArmDisconnected` by the next call;
:meth:`SerialArm.reconnect` (or ``auto_reconnect=True``) finds the same board
again by its USB identity (:mod:`umirobot_edu.arms.serial.usb_identity`). A device is
opened exclusively; a port another program holds is refused, naming it.
Nothing the thread meets is lost: every exception is stored and re-raised in
the caller's thread.
"""
from __future__ import annotations

import threading
import time
import warnings
from typing import Callable

import numpy as np
import serial

from umirobot_edu.arms.base import Arm, ArmDisconnected, ArmError, ArmState, Inputs
from umirobot_edu.arms.firmware.board import BAUDRATE
from umirobot_edu.arms.protocol import LineSplitter, ProtocolError, Status, decode_status, encode_command
from umirobot_edu.arms.remote.token import split_token, token_line
from umirobot_edu.arms.serial import errors
from umirobot_edu.arms.serial.link import LINK_OK, ArmWarning, LinkSupervisor, Notices, SerialStats
from umirobot_edu.arms.serial.pacing import RESYNC_PAUSE_S
from umirobot_edu.arms.serial.ports import find_unos, list_serial_ports  # noqa: F401  (also here: the panel, older notebooks)
from umirobot_edu.arms.serial.usb_identity import UsbIdentity, find_same_board, identity_of

#: How long one blocking read waits, so the thread notices a close quickly.
_READ_POLL_S = 0.05


class _CallbackError(Exception):
    """Carries an exception of the user's on_status callback out of the reader loop."""


class SerialArm(Arm):
    """A UMIRobot on a serial port or pyserial URL.

    Parameters
    ----------
    port_or_url : str
        ``/dev/ttyACM0``, ``COM3``, ``loop://``, ``socket://host:port``, ...
    baudrate : int
        115200 for every UMIRobot firmware.
    reset_wait : float
        Seconds the board may take, after the port opens, to send its first
        status line (opening resets an UNO; its bootloader takes ~2 s).
    timeout : float
        Seconds without a status line after which :meth:`read` raises
        :class:`ArmDisconnected`; also added to ``reset_wait`` when opening.
    on_close : callable, optional
        Called once after the port is closed, or when opening fails (the
        emulator stops its board).
    on_status : callable, optional
        ``on_status(status, t)`` is called in the reader thread for every
        valid status line (a :class:`~umirobot_edu.arms.protocol.Status` and its
        ``time.monotonic()`` arrival), after that line's command is sent:
        record at the full line rate without polling. Keep it short; if it
        raises, reading stops and the error is raised by the next call.
    inputs : Inputs, optional
        The board's settable inputs, for a board whose inputs are simulated
        (the emulated UNO); ``None`` for a real kit (``arm.inputs is None``).
    name : str
        What the board is, for :attr:`description` (``"<name> on <port>"``).
    auto_reconnect : bool
        After an unplug, look for the same board every half second and
        reconnect to it by itself (the target is forgotten all the same).
    resync_pause_s : float
        How long commands pause to let a desynchronised original firmware
        realign (default: six ``parseInt`` timeouts and a margin, 7 s).
    """

    def __init__(
        self,
        port_or_url: str,
        baudrate: int = BAUDRATE,
        reset_wait: float = 2.0,
        timeout: float = 1.0,
        on_close: Callable[[], None] | None = None,
        on_status: Callable[[Status, float], None] | None = None,
        inputs: Inputs | None = None,
        name: str = "serial arm",
        auto_reconnect: bool = False,
        resync_pause_s: float = RESYNC_PAUSE_S,
    ) -> None:
        super().__init__()
        if inputs is not None and not isinstance(inputs, Inputs):
            raise TypeError(f"inputs must be an umirobot_edu.arms.base.Inputs or None, got {type(inputs).__name__}")
        if not isinstance(port_or_url, str) or not port_or_url:
            raise ValueError(f"SerialArm needs a port name or pyserial URL, got {port_or_url!r}")
        if timeout <= 0 or reset_wait < 0:
            raise ValueError(f"timeout must be > 0 and reset_wait >= 0, got {timeout}, {reset_wait}")
        self.port = port_or_url
        self.baudrate = int(baudrate)
        self.reset_wait = float(reset_wait)
        self.timeout = float(timeout)
        self._on_close, self._on_status = on_close, on_status
        self._inputs = inputs
        self._name = str(name)
        self._cond = threading.Condition()
        self._serial: serial.SerialBase | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._command: bytes | None = None  # the latest target, already encoded
        self._commanded: tuple[int, ...] | None = None  # the same in degrees, for the follow check
        self._resync_pause_s = float(resync_pause_s)
        self.auto_reconnect = bool(auto_reconnect)
        self._reconnecting = threading.Lock()  # one reconnect at a time (the student's or the automatic one)
        self._identity: UsbIdentity | None = None  # the board's USB identity, for finding it after a replug
        self._notices = Notices()  # what the student is told once (desync, restart, reconnect)
        try:
            self._open()
        except BaseException:
            self.close()  # runs on_close too: an emulated board is not left running
            raise

    # -- opening and closing -------------------------------------------------------
    def _reset_counters(self) -> None:
        self._status: Status | None = None
        self._status_time = 0.0
        self._error: ArmError | None = None
        self._received = bytearray()  # the first bytes, for a failed start's message
        self._link = LinkSupervisor(self._resync_pause_s)  # counters, pacing, desync repair

    def _open(self) -> None:
        with self._cond:
            self._reset_counters()
        try:
            ser = self._open_port()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise errors.open_failed(self.port, exc) from exc
        try:
            ser.reset_input_buffer()  # stale bytes from before the reset
        except (serial.SerialException, OSError):
            pass
        self._serial = ser
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._reader, args=(ser, self._stop), name=f"SerialArm reader {self.port}", daemon=True
        )
        self._thread.start()
        deadline = time.monotonic() + self.reset_wait + self.timeout
        with self._cond:
            self._cond.wait_for(
                lambda: self._status is not None or self._error is not None,
                timeout=max(0.0, deadline - time.monotonic()),
            )
            status, error, received = self._status, self._error, bytes(self._received)
        if status is None:
            self._shutdown()
            if error is not None:
                raise error
            raise errors.no_first_line(self.port, self.reset_wait + self.timeout, received, self.baudrate)

    def _open_port(self) -> serial.SerialBase:
        url, token = split_token(self.port)  # pyserial refuses the share's ?token=: it is ours to send
        device = "://" not in url
        extra = {"exclusive": True} if device else {}  # else Linux shares it silently with, e.g., a serial monitor
        ser = serial.serial_for_url(url, baudrate=self.baudrate, timeout=_READ_POLL_S, do_not_open=True, **extra)
        # a board that stops reading must not hang the thread; rfc2217:// has no write timeout
        # (trying one there would cost a second connection to the share, which serves one client)
        if not str(self.port).startswith("rfc2217://"):
            ser.write_timeout = self.timeout
        ser.open()
        if device:
            self._identity = identity_of(url) or self._identity
        if token is not None:
            ser.write(token_line(token))  # first thing: a share serves only a client with its token
        return ser

    @property
    def serial(self) -> serial.SerialBase | None:
        """The open pyserial port (for latency probes and diagnostics), or ``None`` while closed."""
        return self._serial

    def round_trip_s(self) -> float | None:
        """Median network round trip (s) to an ``rfc2217://`` share, else ``None``.

        The first call starts a ping every second on a connection of its own
        (:mod:`umirobot_edu.arms.remote.round_trip`) and waits up to 0.5 s for its
        answer; later calls never block. ``None`` also while no answer came in
        the last ~7 s (link down, or not an umirobot-edu share).
        """
        if self.closed or not str(self.port).startswith("rfc2217://"):
            return None
        from umirobot_edu.arms.remote.round_trip import probe_for_arm  # no probe machinery for local arms

        return probe_for_arm(self).median_s()

    def _shutdown(self) -> None:
        """Stop the reader thread and close the port (no callbacks)."""
        self._stop.set()
        ser, thread = self._serial, self._thread
        if ser is not None and hasattr(ser, "cancel_read"):
            try:
                ser.cancel_read()
            except Exception:  # the port may already be dead; closing below is what matters
                pass
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=5 * _READ_POLL_S + self.timeout)
        if ser is not None:
            try:
                ser.close()
            except (serial.SerialException, OSError):
                pass
        self._serial = None
        self._thread = None

    def _close(self) -> None:
        try:
            self._shutdown()
        finally:
            if self._on_close is not None:
                callback, self._on_close = self._on_close, None
                callback()

    def reconnect(self, port: str | None = None) -> None:
        """Close the port and open it again (after the cable is plugged back in).

        The board restarts, and the last target is forgotten: nothing is sent
        until :meth:`set_targets` is called again (from the pose ``read()``
        reports), so the arm does not jump to an old command by surprise. A
        USB board is found again by its USB serial number (or vendor, product
        and socket), under whatever name it has now; if that fails, ``read()``
        says so until a reconnection succeeds.

        Parameters
        ----------
        port : str, optional
            The device or URL to use instead (when several boards match).

        Raises
        ------
        ArmError
            If the board is not plugged in, several boards match, the port
            cannot be opened or it sends no status line.
        """
        self._check_open()
        with self._reconnecting:
            self._shutdown()
            with self._cond:
                self._command = self._commanded = None
            self._target_degrees = None  # Arm.target_degrees: nothing is being sent now
            try:
                if port is not None:
                    self.port = port
                elif self._identity is not None:
                    self.port = find_same_board(self._identity, prefer=self.port)
                self._open()
            except ArmError as exc:
                with self._cond:  # the port is closed: read() and stats() must not look healthy
                    self._error = errors.not_reconnected(self.port, exc)
                raise

    def _auto_reconnect(self) -> None:
        """Thread body of ``auto_reconnect=True``: try every half second until connected or closed."""
        while not self.closed:
            try:
                self.reconnect()
            except ArmError:  # recorded by reconnect(): read() tells the student
                time.sleep(0.5)
                continue
            if self.closed:  # closed while reconnecting: leave nothing running
                self._shutdown()
            else:
                self._tell("reconnected", f"Reconnected to the arm on {self.port} by itself. Its board restarted, "
                           "so nothing is sent until you give a new target: start from arm.read().")
            return

    # -- the reader thread -------------------------------------------------------------
    def _reader(self, ser: serial.SerialBase, stop: threading.Event) -> None:
        splitter = LineSplitter()
        try:
            while not stop.is_set():
                waiting = ser.in_waiting
                data = ser.read(min(max(1, waiting), 4096))
                if not data:
                    continue
                if len(self._received) < errors.SHOWN_BYTES:
                    with self._cond:
                        self._received += data[: errors.SHOWN_BYTES - len(self._received)]
                for line in splitter.feed(data):
                    self._handle_line(ser, line)
        except (serial.SerialException, OSError) as exc:
            if not stop.is_set():
                self._fail(errors.unplugged(self.port, exc), exc)
        except _CallbackError as exc:
            self._fail(ArmError(f"{exc} (reading {self.port!r} stopped; fix it, then reconnect())"), exc.__cause__)
        except Exception as exc:  # a bug: never let it vanish with the thread
            self._fail(ArmError(f"the serial reader thread for {self.port!r} failed: {exc!r}"), exc)

    def _handle_line(self, ser: serial.SerialBase, line: bytes) -> None:
        try:
            status = decode_status(line)
        except ProtocolError:
            with self._cond:
                self._link.garbage()
            return
        now = time.monotonic()
        with self._cond:
            if not self._link.accept(status, now):
                return
            self._status, self._status_time = status, now
            # at most one command per line, never a burst, nothing while resynchronising or after a restart
            write, event = self._link.on_line(status.servo_degrees, now, self._command, self._commanded)
            if event is not None and event.kind == "restarted":
                self._command = self._commanded = None
                self._target_degrees = None
            self._cond.notify_all()
        if event is not None and event.kind != "resynced":
            self._tell(event.kind, event.message)
        if write is not None:
            with self._cond:
                self._link.wrote(time.monotonic())  # the pacing counts from the write itself
            ser.write(write)
        if self._on_status is not None:
            try:
                self._on_status(status, now)
            except Exception as exc:
                raise _CallbackError(f"the on_status callback raised {exc!r}") from exc

    def _fail(self, error: ArmError, cause: BaseException) -> None:
        error.__cause__ = cause
        with self._cond:
            first = self._error is None
            if first:
                self._error = error
            self._cond.notify_all()
        if first and self.auto_reconnect and isinstance(error, ArmDisconnected) and not self.closed:
            threading.Thread(target=self._auto_reconnect, name=f"SerialArm reconnect {self.port}", daemon=True).start()

    def _tell(self, kind: str, message: str) -> None:
        """Queue a warning for the student, once per kind, raised in their thread by the next call."""
        with self._cond:
            self._notices.tell(kind, message)

    # -- the Arm interface ------------------------------------------------------------
    def _raise_if_failed(self, stacklevel: int = 3) -> None:
        self._check_open()
        with self._cond:
            error = self._error
            pending = self._notices.take()
        for message in pending:  # in the student's thread, where a notebook shows it
            warnings.warn(message, ArmWarning, stacklevel=stacklevel)
        if error is not None:
            raise error.with_traceback(None)  # raised on every call: keep its traceback short

    def _send_degrees(self, degrees: np.ndarray) -> None:
        self._raise_if_failed(stacklevel=4)  # warnings point at the student's set_targets()
        command = encode_command(degrees)  # checks: six integers within +/-90
        with self._cond:
            self._command = command
            self._commanded = tuple(int(d) for d in degrees)
            self._link.target_set()

    def read(self) -> ArmState:
        """The latest status line as an :class:`ArmState`.

        Raises
        ------
        ArmDisconnected
            If the connection was lost, or no status line came for ``timeout`` s.
        ArmError
            If the arm is closed or the reader thread failed.
        """
        self._raise_if_failed()
        with self._cond:
            status, when = self._status, self._status_time
        if status is None:
            raise errors.never_connected(self.port)
        age = time.monotonic() - when
        with self._cond:
            allowed = self._link.silence_allowed_s(self.timeout)  # longer while the firmware realigns
        if age > allowed:
            raise errors.silent(self.port, age, self.timeout)
        return ArmState.from_firmware(status.servo_degrees, status.pot_counts, status.digital, when)

    def read_status(self) -> Status:
        """The latest raw :class:`~umirobot_edu.arms.protocol.Status` (integer degrees and counts)."""
        self.read()  # same checks
        with self._cond:
            return self._status

    def wait_for_lines(self, n: int = 1, timeout: float | None = None) -> bool:
        """Block until ``n`` more status lines arrived; False on timeout or failure."""
        with self._cond:
            target = self._link.lines + int(n)
            return self._cond.wait_for(
                lambda: self._link.lines >= target or self._error is not None,
                timeout=self.timeout if timeout is None else timeout,
            ) and self._error is None

    # -- capabilities -----------------------------------------------------------------------
    @property
    def inputs(self) -> Inputs | None:
        """The emulated board's inputs (``connect("emulated")``); ``None`` on a real kit."""
        return self._inputs

    @property
    def description(self) -> str:
        """``"serial arm on /dev/ttyACM0"``, ``"emulated UNO on /dev/pts/3"``, plus the link's state when not ok."""
        state = self._link.state
        note = {LINK_OK: ""}.get(state, f" ({state}: commands paused)")
        return f"{self._name} on {self.port}{note}"

    # -- for the control panel ------------------------------------------------------------
    def stats(self) -> SerialStats:
        """Status-line rate, counters and the last error; never raises."""
        now = time.monotonic()
        with self._cond:
            thread = self._thread
            return SerialStats(
                port=self.port,
                connected=not self.closed and self._error is None and thread is not None and thread.is_alive(),
                version=None if self._status is None else self._status.version,
                last_line_age_s=None if self._status is None else now - self._status_time,
                last_error=None if self._error is None else str(self._error),
                **self._link.counters(now),
            )

    @property
    def line_rate_hz(self) -> float:
        """Valid status lines per second over the last ~2 s."""
        return self.stats().line_rate_hz

    @property
    def last_error(self) -> str | None:
        """The recorded failure of the connection, if any."""
        return self.stats().last_error

    def __repr__(self) -> str:
        state = "closed" if self.closed else "open"
        return f"SerialArm({self.port!r}, {state})"
