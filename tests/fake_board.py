"""A fake UMIRobot board behind a pty, for the teleoperation and remote tests.

The board's behaviour is the library's one firmware model
(``umirobot_edu.arms.firmware.model``, itself checked against the C++ core in
test_firmware_core.py): it slews each servo at most one degree per loop toward
its target, parses what it receives like our firmware and prints a 22.4.x
status line per loop. This file adds only the transport (the master side of a
pty, a loop at about the firmware's rate) and a probe of what the host sent,
written from docs/robot-facts.md#command-line independently of the library: a command line in
the original firmware's exact shape (six integers, single spaces, ``\\n``) is
kept in ``commands``, anything else in ``rejected``. Waits are on a condition
with a generous deadline, never on timing.

``PtyBoard(behaviour=ORIGINAL_FIRMWARE)`` runs the original firmware's model
instead (~75 loops a second, ``parseInt`` stalls print nothing);
``stray(data)`` puts bytes into its receive buffer as if another program
wrote them to the port; ``arrivals`` keeps when each chunk from the host came.
"""
from __future__ import annotations

import os
import re
import select
import threading
import time
import tty

from umirobot_edu.arms.firmware.model import OUR_FIRMWARE, FirmwareModel

ORIGINAL_COMMAND = re.compile(rb"(-?[0-9]+) (-?[0-9]+) (-?[0-9]+) (-?[0-9]+) (-?[0-9]+) (-?[0-9]+)\n")
DEADLINE_S = 30.0


class PtyBoard:
    """The firmware's loop on the master side of a pty; open :attr:`port` with pyserial."""

    def __init__(self, pots=(100, 200, 300, 400, 500, 600), digital=(1, 1, 1, 1, 1), behaviour=OUR_FIRMWARE):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        os.set_blocking(self.master, False)
        self.cond = threading.Condition(threading.RLock())  # re-entrant: wait_for's predicates read q, target
        self.firmware = FirmwareModel(behaviour, pot_counts=pots, digital=digital)
        self.period = 1 / behaviour.rate_hz
        self.arrivals: list[tuple[float, bytes]] = []  # (time.monotonic(), bytes) of every chunk received
        self.commands: list[bytes] = []
        self.rejected: list[bytes] = []
        self.lines = 0
        self._inbox = b""
        self._stray_pending = b""
        self._running = True
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def q(self) -> list[int]:
        """The six slewed servo angles (degrees), as the last status line reported them."""
        with self.cond:
            return list(self.firmware.angles)

    @property
    def target(self) -> list[int]:
        """The six targets (degrees) the firmware is slewing to."""
        with self.cond:
            return list(self.firmware.targets)

    def set_pots(self, counts) -> None:
        with self.cond:
            self.firmware.set_potentiometer_counts([int(c) for c in counts])

    def stray(self, data: bytes, before_next_command: bool = False) -> None:
        """Bytes from another program writing to the port: they reach the firmware, not the probe.

        ``before_next_command``: they arrive right before the host's next bytes
        (the case that throws the original firmware's parser out of step).
        """
        with self.cond:
            if before_next_command:
                self._stray_pending += data
            else:
                self.firmware.receive(data)

    def _receive(self, data: bytes) -> None:
        with self.cond:
            self.arrivals.append((time.monotonic(), data))
            stray, self._stray_pending = self._stray_pending, b""
            self.firmware.receive(stray + data)  # parsed by the next loops, as on the board
        self._inbox += data
        while b"\n" in self._inbox:
            line, self._inbox = self._inbox.split(b"\n", 1)
            line += b"\n"
            with self.cond:
                (self.commands if ORIGINAL_COMMAND.fullmatch(line) else self.rejected).append(line)
                self.cond.notify_all()

    def _run(self) -> None:
        next_tick = time.monotonic()
        while self._running:
            r, _, _ = select.select([self.master], [], [], max(0.0, next_tick - time.monotonic()))
            if r:
                try:
                    self._receive(os.read(self.master, 4096))
                except (BlockingIOError, OSError):
                    pass
                continue
            next_tick = time.monotonic() + self.period
            with self.cond:
                printed = self.firmware.loop()
                line = self.firmware.status_line()
                self.lines += printed
                self.cond.notify_all()
            if not printed:
                continue  # the original firmware waits inside parseInt: no status line
            try:
                os.write(self.master, line)
            except (BlockingIOError, OSError):
                pass  # nobody reads the pty: the line is lost, as on a board with no host

    def wait_for(self, predicate, what: str, timeout: float = DEADLINE_S):
        with self.cond:
            if not self.cond.wait_for(predicate, timeout=timeout):
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def wait_lines(self, n: int) -> None:
        with self.cond:
            goal = self.lines + n
        self.wait_for(lambda: self.lines >= goal, f"{n} more status lines")

    def close(self) -> None:
        self._running = False
        self._thread.join(DEADLINE_S)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass
