"""A progress line for long batches: current submission(s), done / total, ETA.

On a terminal it redraws one line on stderr (``\\r``); elsewhere (a log, CI)
it prints nothing itself and only prefixes each finished submission's line
with ``[done/total]`` and the ETA, so logs stay readable.
"""
from __future__ import annotations

import sys
import threading
import time
from typing import TextIO

__all__ = ["Progress", "format_duration"]


def format_duration(seconds: float) -> str:
    """``75`` -> ``"1:15"``, ``3700`` -> ``"1:01:40"``."""
    s = max(0, int(round(seconds)))
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """Tracks a batch of ``total`` submissions; thread-safe (a batch grades two at once).

    ``started(name)`` when a submission starts, ``finished(name, text)`` when it
    is done (prints ``[3/15] text  ETA 1:20`` to ``out``).
    """

    def __init__(self, total: int, out: TextIO | None = None, bar: TextIO | None = None,
                 clock=time.monotonic):
        self.total, self.done, self.clock = total, 0, clock
        self.out = out or sys.stdout
        self.bar = bar if bar is not None else (sys.stderr if sys.stderr.isatty() else None)
        self.running: list[str] = []
        self.start = clock()
        self._lock = threading.Lock()

    def eta_s(self) -> float | None:
        """Seconds left, from the mean time per finished submission so far (None before the first)."""
        if not self.done:
            return None
        return (self.clock() - self.start) / self.done * (self.total - self.done)

    def line(self) -> str:
        width = 24
        filled = int(width * self.done / self.total) if self.total else width
        eta = self.eta_s()
        current = ", ".join(self.running) or "-"
        return (f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total}  now: {current}  "
                f"ETA {format_duration(eta) if eta is not None else '?'}")

    def _draw(self) -> None:
        if self.bar is not None:
            self.bar.write("\r" + self.line()[:150].ljust(150))
            self.bar.flush()

    def started(self, name: str) -> None:
        with self._lock:
            self.running.append(name)
            self._draw()

    def finished(self, name: str, text: str) -> None:
        with self._lock:
            if name in self.running:
                self.running.remove(name)
            self.done += 1
            eta = self.eta_s()
            if self.bar is not None:
                self.bar.write("\r" + " " * 150 + "\r")
            self.out.write(f"[{self.done}/{self.total}] {text}"
                           + (f"  ETA {format_duration(eta)}" if eta and self.done < self.total else "") + "\n")
            self.out.flush()
            self._draw()
            if self.done == self.total and self.bar is not None:
                self.bar.write("\n")
