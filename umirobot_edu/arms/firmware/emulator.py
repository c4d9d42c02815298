"""An emulated Arduino UNO running the UMIRobot firmware (simavr), on a pty.

:class:`EmulatedBoard` builds and starts ``firmware/emulator/umirobot_sim.c``,
a small harness on libsimavr that runs the firmware ELF on an ATmega328P at
16 MHz in real time, connects its UART to a pseudo-terminal, measures the
servo pulses on pins 3, 5, 6, 9, 10, 11 and lets you turn the
potentiometers and press the digital inputs::

    with EmulatedBoard() as board:            # builds firmware/UMIRobot if needed
        print(board.port)                     # /dev/pts/3: open it with pyserial
        board.set_potentiometer_volts(0, 1.25)
        print(board.pulse_widths_us())        # six pulse widths in microseconds

``connect("emulated")`` (:func:`connect_emulated`) starts one and returns the
serial driver on it, so code written for the kit runs unchanged.

Command line: ``umirobot-edu board --emulate [--elf PATH]`` prints the serial
device alone on the first line of standard output, then runs until
interrupted.

Linux and macOS only (ptys); Debian packages ``simavr libsimavr-dev`` plus
the AVR toolchain of :mod:`umirobot_edu.arms.firmware.build`.
"""
from __future__ import annotations

import argparse
import atexit
import math
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import weakref
from pathlib import Path

import numpy as np

from umirobot_edu.arms.base import Inputs
from umirobot_edu.arms.firmware import build as firmware
from umirobot_edu.arms.firmware.board import (
    ADC_MAX_COUNTS,
    ADC_REFERENCE_V,
    N_DIGITAL_INPUTS,
    N_POTENTIOMETERS,
    N_SERVOS,
)

HARNESS_SOURCE = firmware.FIRMWARE_DIR / "emulator" / "umirobot_sim.c"
HARNESS_DIR = firmware.BUILD_DIR / "emulator"
#: Where simavr's headers live: Debian/Ubuntu, /usr/local builds, Homebrew.
SIMAVR_PREFIXES = [Path("/usr"), Path("/usr/local"), Path("/opt/homebrew")]
SIMAVR_HINT = ("install simavr: sudo apt-get install -y simavr libsimavr-dev "
               "(macOS: brew install simavr)")


def _simavr_prefix() -> Path | None:
    for prefix in SIMAVR_PREFIXES:
        if (prefix / "include" / "simavr" / "sim_avr.h").is_file():
            return prefix
    return None


def missing_requirements() -> str | None:
    """What this computer lacks to run the emulated UNO (a message saying what to install), or ``None``.

    Checks what :class:`EmulatedBoard` needs: a C compiler and simavr's
    headers for the harness, the AVR toolchain for the firmware.
    """
    if not (shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")):
        return "no C compiler (cc) on PATH; install one: sudo apt-get install -y gcc"
    if _simavr_prefix() is None:
        return f"simavr is not installed; {SIMAVR_HINT}"
    if shutil.which("avr-gcc") is None or shutil.which("avr-g++") is None:
        return f"the AVR compiler is not installed; {firmware.toolchain_hint()}"
    return None


class EmulatorError(RuntimeError):
    """The emulated board could not start, or stopped answering."""


def build_harness(out_dir: str | Path = HARNESS_DIR) -> Path:
    """Compile the simavr harness with the system C compiler, unless it is up to date.

    ``cc -O2 -I/usr/include/simavr umirobot_sim.c -lsimavr -lutil -lm``
    (the include directory is looked up in /usr, /usr/local and /opt/homebrew)
    """
    out_dir = Path(out_dir)
    exe = out_dir / "umirobot_sim"
    if exe.is_file() and exe.stat().st_mtime_ns > HARNESS_SOURCE.stat().st_mtime_ns:
        return exe
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        raise firmware.ToolMissing("no C compiler (cc) on PATH; install one: sudo apt-get install -y gcc")
    prefix = _simavr_prefix()
    if prefix is None:
        where = ", ".join(str(p / "include" / "simavr") for p in SIMAVR_PREFIXES)
        raise firmware.ToolMissing(f"simavr's headers are in none of {where}; {SIMAVR_HINT}")
    with firmware.build_lock(out_dir):
        if exe.is_file() and exe.stat().st_mtime_ns > HARNESS_SOURCE.stat().st_mtime_ns:
            return exe
        tmp = out_dir / f"umirobot_sim.{os.getpid()}.tmp"
        cmd = [cc, "-O2", "-std=gnu11", "-Wall", f"-I{prefix / 'include' / 'simavr'}", str(HARNESS_SOURCE),
               "-o", str(tmp), f"-L{prefix / 'lib'}", "-lsimavr", "-lutil", "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            tmp.unlink(missing_ok=True)
            raise firmware.FirmwareError(f"compiling the simavr harness failed ({SIMAVR_HINT}):\n"
                                         f"$ {' '.join(cmd)}\n{proc.stderr}")
        os.replace(tmp, exe)  # atomic: a running harness is never half written
    return exe


# Every live board, so the interpreter's exit stops them all.
_LIVE: "weakref.WeakSet[EmulatedBoard]" = weakref.WeakSet()


@atexit.register
def _close_all() -> None:
    for board in list(_LIVE):
        board.close()


class EmulatedBoard:
    """A simavr-emulated UNO running a firmware ELF, its UART on a pty.

    Parameters
    ----------
    elf : path, optional
        The firmware to run; by default ``firmware/UMIRobot`` is built (only
        when its sources changed) and run.
    speed : float
        1.0 runs in real time, like a board (the firmware's 10 ms delays and
        the 115200 baud line take their real time); 0 runs as fast as the
        host can.
    startup_timeout : float
        Seconds to wait for the harness to report its pty.

    The harness process never outlives this object: :meth:`close` (also on
    ``with`` exit, garbage collection and interpreter exit) stops it, and the
    harness itself exits when its standard input closes or its parent dies,
    which covers a Python killed by a signal.
    """

    def __init__(self, elf: str | Path | None = None, *, speed: float = 1.0, startup_timeout: float = 10.0):
        if not math.isfinite(speed) or speed < 0:
            raise ValueError(f"speed must be >= 0 (1 = real time, 0 = unthrottled), got {speed!r}")
        if elf is None:
            elf = firmware.build_if_needed().elf
        self.elf = Path(elf)
        if not self.elf.is_file():
            raise FileNotFoundError(f"no firmware ELF at {self.elf}; build one with 'umirobot-edu firmware build'")
        exe = build_harness()
        self._lock = threading.Lock()
        self._buffer = b""
        self._stderr = tempfile.TemporaryFile()
        self._closed = False
        self._proc = subprocess.Popen(
            [str(exe), str(self.elf), "--speed", repr(float(speed))],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr,
            start_new_session=True,  # a Ctrl-C in a terminal reaches us, and we stop it cleanly
        )
        _LIVE.add(self)
        try:
            first = self._read_line(startup_timeout)
            if not first.startswith("pty "):
                raise EmulatorError(f"the harness said {first!r}, expected 'pty /dev/...'")
        except BaseException:
            self.close()
            raise
        self.port: str = first[4:]

    # -- talking to the harness ------------------------------------------------
    def _harness_error(self, what: str) -> EmulatorError:
        self._stderr.seek(0)
        err = self._stderr.read().decode(errors="replace").strip()
        code = self._proc.poll()
        state = f"exited with code {code}" if code is not None else "is still running"
        return EmulatorError(f"{what}; the simavr harness {state}" + (f":\n{err[-2000:]}" if err else ""))

    def _read_line(self, timeout: float) -> str:
        fd = self._proc.stdout.fileno()
        deadline = time.monotonic() + timeout
        while b"\n" not in self._buffer:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise self._harness_error(f"no answer from the emulated board within {timeout:.1f} s")
            ready, _, _ = select.select([fd], [], [], remaining)
            if ready:
                chunk = os.read(fd, 4096)
                if not chunk:
                    raise self._harness_error("the emulated board stopped")
                self._buffer += chunk
        line, self._buffer = self._buffer.split(b"\n", 1)
        return line.decode().strip()

    def _request(self, command: str, timeout: float = 5.0) -> str:
        with self._lock:
            if self._closed:
                raise EmulatorError("the emulated board is closed; start a new EmulatedBoard()")
            try:
                self._proc.stdin.write(command.encode() + b"\n")
                self._proc.stdin.flush()
            except (BrokenPipeError, OSError) as exc:
                raise self._harness_error(f"cannot send {command!r}") from exc
            answer = self._read_line(timeout)
        if answer.startswith("error"):
            raise ValueError(f"emulated board refused {command!r}: {answer[6:]}")
        return answer

    def _array(self, command: str) -> np.ndarray:
        words = self._request(command).split()
        if words[0] != command or len(words) != N_SERVOS + 1:
            raise EmulatorError(f"unexpected answer to {command!r}: {' '.join(words)!r}")
        return np.array([float(w) for w in words[1:]])

    # -- inputs ----------------------------------------------------------------
    def set_potentiometer_volts(self, index: int, volts: float) -> None:
        """Turn potentiometer ``index`` (0..5, on A0..A5) to ``volts`` (0..5 V).

        The firmware reads ``floor(1023 * mV / 5000)`` counts (simavr's ADC, mV
        resolution).
        """
        index = self._check_index(index, N_POTENTIOMETERS, "potentiometer")
        v = float(volts)
        if not math.isfinite(v) or not 0.0 <= v <= ADC_REFERENCE_V:
            raise ValueError(f"potentiometer voltage must be within 0..{ADC_REFERENCE_V} V, got {volts!r}")
        self._request(f"pot {index} {v:.4f}")

    def set_potentiometer_counts(self, index: int, counts: int) -> None:
        """Set potentiometer ``index`` so that ``analogRead`` returns exactly ``counts`` (0..1023)."""
        index = self._check_index(index, N_POTENTIOMETERS, "potentiometer")
        if isinstance(counts, bool) or int(counts) != counts or not 0 <= counts <= ADC_MAX_COUNTS:
            raise ValueError(f"ADC counts must be an integer 0..{ADC_MAX_COUNTS}, got {counts!r}")
        self._request(f"adc {index} {int(counts)}")

    def set_digital_input(self, index: int, value: int | bool) -> None:
        """Set digital input ``index`` (0..4, pins 2, 4, 7, 8, 12): 1 = open (pull-up), 0 = pressed."""
        index = self._check_index(index, N_DIGITAL_INPUTS, "digital input")
        if value not in (0, 1):
            raise ValueError(f"a digital input is 0 (pressed) or 1 (open), got {value!r}")
        self._request(f"din {index} {int(value)}")

    @staticmethod
    def _check_index(index: int, n: int, what: str) -> int:
        if isinstance(index, bool) or int(index) != index or not 0 <= index < n:
            raise ValueError(f"{what} index must be an integer 0..{n - 1}, got {index!r}")
        return int(index)

    # -- outputs ---------------------------------------------------------------
    def pulse_widths_us(self) -> np.ndarray:
        """The latest pulse width on each servo pin (``board.SERVO_PINS``), microseconds, (6,).

        NaN for a pin that has not pulsed yet. The firmware maps command c
        degrees to ``544 + 1856 * (c + 90) / 180`` us (``board.pulse_width_us``).
        """
        w = self._array("pulses")
        return np.where(w < 0, np.nan, w)

    def pulse_periods_us(self) -> np.ndarray:
        """The latest rising-edge-to-rising-edge period on each servo pin, microseconds (20000 at 50 Hz)."""
        p = self._array("periods")
        return np.where(p < 0, np.nan, p)

    def pulse_counts(self) -> np.ndarray:
        """How many pulses each servo pin has produced since start, (6,) int."""
        return self._array("counts").astype(int)

    def times(self) -> tuple[float, float]:
        """(simulated seconds since power-on, wall-clock seconds since start)."""
        words = self._request("time").split()
        return float(words[1]), float(words[2])

    def reset(self) -> None:
        """Reset the MCU, as the DTR pulse does when a host opens a real UNO's port."""
        self._request("reset")

    # -- lifetime --------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def pid(self) -> int:
        """The harness process id."""
        return self._proc.pid

    def close(self) -> None:
        """Stop the harness (quit, then kill after 2 s). Safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        proc = self._proc
        try:
            if proc.poll() is None:
                try:
                    proc.stdin.write(b"quit\n")
                    proc.stdin.flush()
                except (BrokenPipeError, OSError, ValueError):
                    pass
                try:
                    proc.wait(timeout=2.0)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=5.0)
        finally:
            for stream in (proc.stdin, proc.stdout):
                try:
                    stream.close()
                except OSError:
                    pass
            self._stderr.close()
            _LIVE.discard(self)

    def __enter__(self) -> "EmulatedBoard":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        state = "closed" if self._closed else f"on {self.port}"
        return f"EmulatedBoard({self.elf.name}, {state})"


class EmulatedInputs(Inputs):
    """``arm.inputs`` of an emulated UNO: turns its potentiometers and sets its digital pins.

    Parameters
    ----------
    board : EmulatedBoard
        The board whose ADC and pins are set.
    """

    def __init__(self, board: EmulatedBoard) -> None:
        self.board = board

    def set_potentiometer(self, index: int, volts: float) -> None:
        """Set potentiometer ``index`` (0..5, A0..A5) to ``volts`` (0..5 V); see
        :meth:`EmulatedBoard.set_potentiometer_volts`."""
        self.board.set_potentiometer_volts(index, volts)

    def set_digital_input(self, index: int, value: int) -> None:
        """Set digital input ``index`` (0..4) to 1 (open) or 0 (pressed)."""
        self.board.set_digital_input(index, value)


def connect_emulated(elf: str | Path | None = None, *, speed: float = 1.0, **options):
    """Start an :class:`EmulatedBoard` and return the serial driver on its pty.

    ``connect("emulated")`` lands here. The board stops when the arm is closed.
    ``options`` go to :class:`umirobot_edu.arms.serial.driver.SerialArm` (``timeout``,
    ``reset_wait``, ...). ``arm.inputs`` sets the board's potentiometers and
    digital inputs (an :class:`EmulatedInputs`); the board itself is
    ``arm.board`` (to read its servo pulses).
    """
    from umirobot_edu.arms.serial.driver import SerialArm

    board = EmulatedBoard(elf, speed=speed)
    try:
        arm = SerialArm(board.port, on_close=board.close, inputs=EmulatedInputs(board), name="emulated UNO",
                        **options)
    except BaseException:
        board.close()
        raise
    arm.board = board
    return arm


def cli(command: str, argv: list[str]) -> int:
    """``umirobot-edu board --emulate [--elf PATH]``."""
    parser = argparse.ArgumentParser(
        prog=f"umirobot-edu {command}",
        description="Run the UMIRobot firmware on an emulated Arduino UNO (simavr). The serial device "
                    "is printed alone on the first line; connect to it like to a kit. Ctrl-C stops it.")
    parser.add_argument("--emulate", action="store_true", required=True,
                        help="emulate the UNO (a real kit is reached with connect(PORT), e.g. "
                             "connect('/dev/ttyACM0'), connect('/dev/cu.usbmodem1101'), connect('COM3'))")
    parser.add_argument("--elf", default=None, help="firmware ELF to run (default: build firmware/UMIRobot)")
    parser.add_argument("--speed", type=float, default=1.0, help="1 = real time (default), 0 = unthrottled")
    args = parser.parse_args(argv)
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        try:
            board = EmulatedBoard(args.elf, speed=args.speed)
        except (firmware.FirmwareError, EmulatorError, FileNotFoundError, ValueError) as exc:
            print(f"umirobot-edu {command}: {exc}", file=sys.stderr)
            return 1
        with board:
            print(board.port, flush=True)
            print(f"emulated UNO running {board.elf} on {board.port}; Ctrl-C to stop", file=sys.stderr, flush=True)
            try:
                while not stop.wait(0.25):
                    if board._proc.poll() is not None:
                        print(f"umirobot-edu {command}: {board._harness_error('the emulated board stopped')}",
                              file=sys.stderr)
                        return 1
            except KeyboardInterrupt:
                pass
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0
