"""The serial driver: a real UMIRobot (or an emulated UNO) behind the :class:`Arm` interface.

It speaks the original protocol (see :mod:`umirobot_edu.arms.protocol`) the way the
original host did: a background thread reads status lines, and right after
each valid one it sends the latest target, one command per status line. No
command is sent before :meth:`~umirobot_edu.arms.base.Arm.set_targets` gives a
target, and a command is checked (six integers within +/-90) before it is
stored, so the board never receives ``None``, NaN or an out-of-range value.

Any pyserial port or URL works: ``/dev/ttyACM0``, ``COM3``, ``loop://``,
``socket://host:port``, ``rfc2217://host:port``.

A pulled cable (an ``OSError``/``SerialException`` in the thread) is recorded
and raised as :class:`~umirobot_edu.arms.base.ArmDisconnected` by the next call;
:meth:`SerialArm.reconnect` opens the port again. Nothing the thread meets is
lost: every exception is stored and re-raised in the caller's thread.
"""
from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import serial
from serial.tools import list_ports

from .base import Arm, ArmDisconnected, ArmError, ArmState
from .protocol import (
    BAUDRATE,
    VERSION_CURRENT,
    VERSION_OLD,
    LineSplitter,
    ProtocolError,
    Status,
    decode_status,
    encode_command,
)

#: How long one blocking read waits, so the thread notices a close quickly.
_READ_POLL_S = 0.05
#: Status-line rate is measured over the lines of this last stretch of time.
_RATE_WINDOW_S = 2.0
#: Bytes of a failed start kept for the error message.
_SHOWN_BYTES = 120

# USB vendor ids of UNOs and their usual clones' USB-serial chips
_UNO_VENDORS = {
    0x2341: "Arduino",
    0x2A03: "Arduino (arduino.org)",
    0x1A86: "CH340 clone",
    0x0403: "FTDI clone",
}


class _CallbackError(Exception):
    """Carries an exception of the user's on_status callback out of the reader loop."""


@dataclass(frozen=True)
class SerialStats:
    """What the control panel's status line shows about a serial arm.

    Attributes
    ----------
    port : str
        The device or URL.
    connected : bool
        The reader thread is running and no error has been recorded.
    version : str or None
        Status-line format seen, ``"22.4"`` or ``"21.4"``.
    line_rate_hz : float
        Valid status lines per second over the last ~2 s,
        ``(n - 1) / (t_n - t_1)`` over the arrival times ``t_1..t_n`` of
        those lines (0 with fewer than two).
    lines : int
        Valid status lines since the port was (re)opened.
    garbage_lines : int
        Lines that were not valid status lines (boot noise, corruption).
    commands_sent : int
        Commands written since the port was (re)opened.
    last_line_age_s : float or None
        Seconds since the last valid status line.
    last_error : str or None
        The recorded failure, if any.
    """

    port: str
    connected: bool
    version: str | None
    line_rate_hz: float
    lines: int
    garbage_lines: int
    commands_sent: int
    last_line_age_s: float | None
    last_error: str | None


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
    """

    def __init__(
        self,
        port_or_url: str,
        baudrate: int = BAUDRATE,
        reset_wait: float = 2.0,
        timeout: float = 1.0,
        on_close: Callable[[], None] | None = None,
        on_status: Callable[[Status, float], None] | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(port_or_url, str) or not port_or_url:
            raise ValueError(f"SerialArm needs a port name or pyserial URL, got {port_or_url!r}")
        if timeout <= 0 or reset_wait < 0:
            raise ValueError(f"timeout must be > 0 and reset_wait >= 0, got {timeout}, {reset_wait}")
        self.port = port_or_url
        self.baudrate = int(baudrate)
        self.reset_wait = float(reset_wait)
        self.timeout = float(timeout)
        self._on_close = on_close
        self._on_status = on_status
        self._cond = threading.Condition()
        self._serial: serial.SerialBase | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._command: bytes | None = None  # the latest target, already encoded
        try:
            self._open()
        except BaseException:
            self.close()  # runs on_close too: an emulated board is not left running
            raise

    # -- opening and closing -------------------------------------------------------
    def _reset_counters(self) -> None:
        self._status: Status | None = None
        self._status_time = 0.0
        self._line_times: collections.deque[float] = collections.deque()
        self._lines = 0
        self._seen_current = False  # a 22.4.x line arrived since (re)opening
        self._garbage = 0
        self._commands_sent = 0
        self._error: ArmError | None = None
        self._received = bytearray()  # the first bytes, for a failed start's message

    def _open(self) -> None:
        with self._cond:
            self._reset_counters()
        try:
            ser = self._open_port()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise ArmError(f"cannot open the serial port {self.port!r}: {exc}{_port_hint()}") from exc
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
            shown = repr(received[:_SHOWN_BYTES]) + ("..." if len(received) > _SHOWN_BYTES else "")
            raise ArmError(
                f"no UMIRobot status line from {self.port!r} within {self.reset_wait + self.timeout:.1f} s "
                f"(received {len(received)} bytes: {shown}). Is the UMIRobot firmware flashed, "
                f"and is this the arm's port (baud {self.baudrate})?{_port_hint()}"
            )

    def _open_port(self) -> serial.SerialBase:
        ser = serial.serial_for_url(self.port, baudrate=self.baudrate, timeout=_READ_POLL_S, do_not_open=True)
        # a board that stops reading must not hang the thread; rfc2217:// has no write timeout
        # (trying one there would cost a second connection to the share, which serves one client)
        if not str(self.port).startswith("rfc2217://"):
            ser.write_timeout = self.timeout
        ser.open()
        return ser

    @property
    def serial(self) -> serial.SerialBase | None:
        """The open pyserial port (for latency probes and diagnostics), or ``None`` while closed."""
        return self._serial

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
        until :meth:`set_targets` is called again, so the arm does not jump
        to an old command by surprise.

        Parameters
        ----------
        port : str, optional
            A new device or URL (a replugged board may get another name).

        Raises
        ------
        ArmError
            If the port cannot be opened or sends no status line.
        """
        self._check_open()
        self._shutdown()
        if port is not None:
            self.port = port
        with self._cond:
            self._command = None
        self._target_degrees = None  # Arm.target_degrees: nothing is being sent now
        self._open()

    # -- the reader thread -------------------------------------------------------------
    def _reader(self, ser: serial.SerialBase, stop: threading.Event) -> None:
        splitter = LineSplitter()
        try:
            while not stop.is_set():
                waiting = ser.in_waiting
                data = ser.read(min(max(1, waiting), 4096))
                if not data:
                    continue
                if len(self._received) < _SHOWN_BYTES:
                    with self._cond:
                        self._received += data[: _SHOWN_BYTES - len(self._received)]
                for line in splitter.feed(data):
                    self._handle_line(ser, line)
        except (serial.SerialException, OSError) as exc:
            if not stop.is_set():
                self._fail(
                    ArmDisconnected(
                        f"lost the connection to the arm on {self.port!r} ({exc}). "
                        "Check the USB cable and the power, then call arm.reconnect()."
                    ),
                    exc,
                )
        except _CallbackError as exc:
            self._fail(ArmError(f"{exc} (reading {self.port!r} stopped; fix it, then reconnect())"), exc.__cause__)
        except Exception as exc:  # a bug: never let it vanish with the thread
            self._fail(ArmError(f"the serial reader thread for {self.port!r} failed: {exc!r}"), exc)

    def _handle_line(self, ser: serial.SerialBase, line: bytes) -> None:
        try:
            status = decode_status(line)
        except ProtocolError:
            with self._cond:
                self._garbage += 1
            return
        now = time.monotonic()
        with self._cond:
            if status.version == VERSION_OLD and self._seen_current:
                # a 22.4 board never sends 21.4 lines, but the tail of a 22.4
                # line cut by noise parses as one: garbage
                self._garbage += 1
                return
            self._seen_current = self._seen_current or status.version == VERSION_CURRENT
            self._status, self._status_time = status, now
            self._lines += 1
            self._line_times.append(now)
            while self._line_times and now - self._line_times[0] > _RATE_WINDOW_S:
                self._line_times.popleft()
            command = self._command
            self._cond.notify_all()
        if command is not None:  # one command right after each status line
            ser.write(command)
            with self._cond:
                self._commands_sent += 1
        if self._on_status is not None:
            try:
                self._on_status(status, now)
            except Exception as exc:
                raise _CallbackError(f"the on_status callback raised {exc!r}") from exc

    def _fail(self, error: ArmError, cause: BaseException) -> None:
        error.__cause__ = cause
        with self._cond:
            if self._error is None:
                self._error = error
            self._cond.notify_all()

    # -- the Arm interface ------------------------------------------------------------
    def _raise_if_failed(self) -> None:
        self._check_open()
        with self._cond:
            error = self._error
        if error is not None:
            raise error.with_traceback(None)  # raised on every call: keep its traceback short

    def _send_degrees(self, degrees: np.ndarray) -> None:
        self._raise_if_failed()
        command = encode_command(degrees)  # checks: six integers within +/-90
        with self._cond:
            self._command = command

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
            raise ArmDisconnected(
                f"no status line from the arm on {self.port!r} since the last (re)connection failed; "
                "call arm.reconnect()"
            )
        age = time.monotonic() - when
        if age > self.timeout:
            raise ArmDisconnected(
                f"no status line from the arm on {self.port!r} for {age:.1f} s "
                f"(timeout {self.timeout} s): the board stopped sending. "
                "Check the cable and the power, then call arm.reconnect()."
            )
        return ArmState.from_firmware(status.servo_degrees, status.pot_counts, status.digital, when)

    def read_status(self) -> Status:
        """The latest raw :class:`~umirobot_edu.arms.protocol.Status` (integer degrees and counts)."""
        self.read()  # same checks
        with self._cond:
            return self._status

    def wait_for_lines(self, n: int = 1, timeout: float | None = None) -> bool:
        """Block until ``n`` more status lines arrived; False on timeout or failure."""
        with self._cond:
            target = self._lines + int(n)
            return self._cond.wait_for(
                lambda: self._lines >= target or self._error is not None,
                timeout=self.timeout if timeout is None else timeout,
            ) and self._error is None

    # -- for the control panel ------------------------------------------------------------
    def stats(self) -> SerialStats:
        """Status-line rate, counters and the last error; never raises."""
        now = time.monotonic()
        with self._cond:
            times = [t for t in self._line_times if now - t <= _RATE_WINDOW_S]
            rate = (len(times) - 1) / (times[-1] - times[0]) if len(times) >= 2 and times[-1] > times[0] else 0.0
            thread = self._thread
            return SerialStats(
                port=self.port,
                connected=(
                    not self.closed and self._error is None and thread is not None and thread.is_alive()
                ),
                version=None if self._status is None else self._status.version,
                line_rate_hz=float(rate),
                lines=self._lines,
                garbage_lines=self._garbage,
                commands_sent=self._commands_sent,
                last_line_age_s=None if self._status is None else now - self._status_time,
                last_error=None if self._error is None else str(self._error),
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


# -- finding the arm -------------------------------------------------------------------------
@dataclass(frozen=True)
class SerialPortInfo:
    """One serial port as :func:`serial.tools.list_ports.comports` describes it."""

    device: str
    description: str
    vid: int | None
    pid: int | None
    manufacturer: str | None
    serial_number: str | None
    kind: str  # "Arduino", "CH340 clone", "FTDI clone", ... or "" if not an UNO suspect

    @property
    def likely_uno(self) -> bool:
        return bool(self.kind)


def list_serial_ports() -> list[SerialPortInfo]:
    """Every serial port of this computer (Linux, macOS, Windows), sorted by device name."""
    ports = []
    for p in list_ports.comports():
        ports.append(
            SerialPortInfo(
                device=p.device,
                description=p.description,
                vid=p.vid,
                pid=p.pid,
                manufacturer=p.manufacturer,
                serial_number=p.serial_number,
                kind=_UNO_VENDORS.get(p.vid, "") if p.vid is not None else "",
            )
        )
    return sorted(ports, key=lambda p: p.device)


def find_unos() -> list[str]:
    """Device names of the ports that look like an Arduino UNO, genuine boards first.

    Genuine Arduino boards (USB vendor 0x2341, 0x2A03) come before the usual
    clones' USB-serial chips (CH340 0x1A86, FTDI 0x0403).
    """
    order = list(_UNO_VENDORS)
    unos = [p for p in list_serial_ports() if p.likely_uno]
    unos.sort(key=lambda p: (order.index(p.vid), p.device))
    return [p.device for p in unos]


def _port_hint() -> str:
    """A hint naming the ports that look like an UNO (for error messages)."""
    try:
        unos = find_unos()
    except Exception:  # listing ports must never hide the real error
        return ""
    if unos:
        return f" Ports that look like an Arduino: {', '.join(unos)}."
    return " No Arduino-like USB port is visible (umirobot_edu.arms.serial_arm.list_serial_ports() lists all)."
