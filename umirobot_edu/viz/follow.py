"""Drawing an arm live: a background thread that reads the arm and draws what it read."""
from __future__ import annotations

import math
import threading
import time
from typing import Callable


class Follower:
    """Call ``draw(arm.read())`` at ``rate_hz`` on a daemon thread until :meth:`stop`.

    A failing read or draw ends the thread; the exception is kept in :attr:`error`.
    """

    def __init__(self, arm, draw: Callable[[object], None], rate_hz: float = 30.0):
        self.check(arm, rate_hz)
        self.arm, self.draw, self.period_s = arm, draw, 1.0 / rate_hz
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="umirobot-viewer-follow", daemon=True)
        self._thread.start()

    @staticmethod
    def check(arm, rate_hz: float) -> None:
        """Refuse what cannot be followed: no ``read()``, or a rate that is not a positive number."""
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be a positive number, got {rate_hz}")
        if not callable(getattr(arm, "read", None)):
            raise TypeError(f"follow() needs an arm with read() (e.g. connect('sim')), got {type(arm).__name__}")

    def _loop(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                self.draw(self.arm.read())
            except Exception as exc:  # noqa: BLE001 - reported through .error
                self.error = exc
                return
            # keep the rate without catching up in a burst after a slow read
            next_t = max(next_t + self.period_s, time.monotonic())
            self._stop.wait(next_t - time.monotonic())

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Ask the thread to end and wait for it (not when called from the thread itself)."""
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=timeout_s)
