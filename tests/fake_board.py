"""A fake UMIRobot board behind a pty, for the teleoperation and remote tests.

Written from the facts page, independently of ``umirobot_edu.arms.protocol``: it
prints 22.4.x status lines by hand at ~90 Hz, slews each servo at most one
degree per loop toward its target, and accepts a command only in the
original firmware's exact shape (six integers, single spaces, ``\\n``),
clamping to +/-90 like the firmware. Everything else it receives is kept in
``rejected``. Waits are on a condition with a generous deadline, never on
timing.
"""
from __future__ import annotations

import os
import re
import select
import threading
import time
import tty

ORIGINAL_COMMAND = re.compile(rb"(-?[0-9]+) (-?[0-9]+) (-?[0-9]+) (-?[0-9]+) (-?[0-9]+) (-?[0-9]+)\n")
DEADLINE_S = 30.0


class PtyBoard:
    """The firmware's loop on the master side of a pty; open :attr:`port` with pyserial."""

    def __init__(self, pots=(100, 200, 300, 400, 500, 600), digital=(1, 1, 1, 1, 1)):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        os.set_blocking(self.master, False)
        self.cond = threading.Condition()
        self.q = [0] * 6
        self.target = [0] * 6
        self.pots = list(pots)
        self.digital = list(digital)
        self.commands: list[bytes] = []
        self.rejected: list[bytes] = []
        self.lines = 0
        self._inbox = b""
        self._running = True
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def set_pots(self, counts) -> None:
        with self.cond:
            self.pots = [int(c) for c in counts]

    def _receive(self, data: bytes) -> None:
        self._inbox += data
        while b"\n" in self._inbox:
            line, self._inbox = self._inbox.split(b"\n", 1)
            line += b"\n"
            match = ORIGINAL_COMMAND.fullmatch(line)
            with self.cond:
                if match:
                    self.commands.append(line)
                    self.target = [max(-90, min(90, int(v))) for v in match.groups()]
                else:
                    self.rejected.append(line)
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
            next_tick = time.monotonic() + 1 / 90
            with self.cond:
                self.q = [q + max(-1, min(1, t - q)) for q, t in zip(self.q, self.target)]
                fields = [6, *self.q, 6, *self.pots, 5, *self.digital]
                line = ("".join(f"{v} " for v in fields) + "UMI\r\n").encode()
                self.lines += 1
                self.cond.notify_all()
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
